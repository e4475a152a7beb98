"""Clock jump (issue 8 item 5): time going back in the own inputs resets the fuser cleanly.

A three-robot team runs 14 s, then the same scenario is fed again from t = 0
into the same fusers (a bag loop / simulator reset). Each fuser must reset
once (counted), after rejecting the first few old-timeline inputs, and
re-converge as well as fresh fusers do on the replayed run.
"""

from __future__ import annotations

import numpy as np

from relloc_fuser.core.fuser import Fuser
from relloc_fuser.synthetic import RobotSpec, Scenario, oscillating, run


def _scenario() -> Scenario:
    robots = [
        RobotSpec(1, (0.0, 0.0, 0.0, 0.0), oscillating(0.3, 0.2, 12.0)),
        RobotSpec(2, (2.0, 1.0, 0.0, 1.0), oscillating(0.25, -0.15, 10.0)),
        RobotSpec(3, (-1.0, 2.5, 0.0, -2.0), oscillating(0.2, 0.1, 9.0)),
    ]
    return Scenario(robots, t_end=14.0, broadcast_start=0.5)


def _final_errors(res) -> list[float]:
    last = [s for s in res.samples if s.t >= 12.0]
    assert {(s.l, s.i) for s in last} == {(l, i) for l in (1, 2, 3) for i in (1, 2, 3) if l != i}
    return [float(np.linalg.norm(s.err[:2])) + abs(float(s.err[3])) for s in last]


def test_time_jump_back_resets_and_reconverges() -> None:
    first = run(_scenario(), 6)
    assert all(f.resets == 0 for f in first.fusers.values())
    again = run(_scenario(), 7, fusers=first.fusers)  # time starts again at 0
    fresh = run(_scenario(), 7)
    for f in again.fusers.values():
        assert f.resets == 1 and f.rejected["time_jump_reset"] == 1, f.rejected
        assert f.rejected["odom_stale"] == 2  # the two inputs before the jump was confirmed
    e_again, e_fresh = _final_errors(again), _final_errors(fresh)
    assert max(e_again) < 0.1, e_again
    assert max(e_again) < 2.0 * max(e_fresh) + 0.02


def test_small_step_back_is_not_a_reset() -> None:
    f = Fuser(1)
    for k in range(20):
        f.odometry(0.1 * k, np.array([0.2, 0.0, 0.0]), 0.0)
    for _ in range(5):
        assert not f.odometry(1.0, np.zeros(3), 0.0)  # 0.9 s back: stale, not a jump
    assert f.resets == 0 and f.rejected["odom_stale"] == 5
    assert f.t is not None and abs(f.t - 1.9) < 1e-9
