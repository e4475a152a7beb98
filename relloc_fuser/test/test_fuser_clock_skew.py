"""0.25 s of clock skew on one honest robot (issue 20): its receivers keep their accuracy.

Three robots exchange signed lists through the node's intake (sessions,
echo, every check). Robot 3's clock runs 0.25 s ahead: its own inputs, the
stamps of its lists and its view of "now" are all 0.25 s ahead. Before issue
20 its lists moved every receiver's clock ahead (176 own odometry messages
dropped as stale, the honest pair's error × 17); with lists predicted back
instead, they were used 0.25 s off (×7 on the pairs with robot 3). The
intake now estimates each sender's clock lead from causality (a list cannot
be valid after it arrived) and corrects for it.

Asserted (seeded, 20 s, errors after 8 s): the honest pair (1, 2) and the receivers' estimates
of robot 3 cost at most 10 % over the run without skew; without the lead
correction the estimates of robot 3 are worse than twice (so the test can
fail). Measured (seeds 1, 2, 40 s): (1,2) 6.7 mm in both runs; (1,3)
13.5 → 13.5 mm with the correction, 98.8 mm without; what remains: robot 3's
own view of the others, 12.6 → 13.9 mm (its clock makes every list look
0.25 s old, which it cannot tell from latency).
"""

from __future__ import annotations

import numpy as np

from relloc_fuser.auth import TeamKey
from relloc_fuser.core.fuser import Fuser
from relloc_fuser.core.intake import TrackListIntake, seal
from relloc_fuser.synthetic import RobotSpec, Scenario, oscillating, run

KEY = TeamKey(bytes(range(1, 33)))
SKEW = 0.25


class SkewedFuser(Fuser):
    """A fuser on a robot whose clock reads ``skew`` seconds ahead of the true time."""

    skew = 0.0

    def odometry(self, t, *args, **kw):  # type: ignore[no-untyped-def]
        return super().odometry(t + self.skew, *args, **kw)

    def correct(self, t, *args, **kw):  # type: ignore[no-untyped-def]
        return super().correct(t + self.skew, *args, **kw)

    def track_list(self, t=None):  # type: ignore[no-untyped-def]
        return super().track_list(None if t is None else t + self.skew)


def _scenario() -> Scenario:
    robots = [
        RobotSpec(1, (0.0, 0.0, 0.0, 0.0), oscillating(0.3, 0.2, 12.0)),
        RobotSpec(2, (2.0, 1.0, 0.0, 1.0), oscillating(0.25, -0.15, 10.0)),
        RobotSpec(3, (-1.0, 2.5, 0.0, -2.0), oscillating(0.2, 0.1, 9.0)),
    ]
    return Scenario(robots, t_end=20.0, broadcast_start=0.5)


def _run(skew: float, correct: bool = True, seed: int = 1) -> dict[tuple[int, int], float]:
    """Position RMSE [m] per (observer, target) after 10 s."""
    ids = (1, 2, 3)
    fusers: dict[int, Fuser] = {}
    for r in ids:
        f = SkewedFuser(r, seed=seed * 1000 + r, team=ids)
        f.skew = skew if r == 3 else 0.0
        fusers[r] = f
    intakes = {r: TrackListIntake(fusers[r], KEY, max_age=2.0) for r in ids}
    if not correct:
        for i in intakes.values():
            i.verifier.clock_offset = lambda *a, **k: 0.0  # type: ignore[method-assign]

    def deliver(f: Fuser, lst, t: float) -> None:
        tx = intakes[lst.sender_id]
        t_tx = t + fusers[lst.sender_id].skew  # type: ignore[attr-defined]
        env = seal(lst, KEY, session=tx.session, heard=tx.heard(t_tx))
        intakes[f.id].receive(env, t + f.skew)  # type: ignore[attr-defined]

    res = run(_scenario(), seed, deliver=deliver, fusers=fusers)
    err: dict[tuple[int, int], list[float]] = {}
    for s in res.samples:
        if s.t >= 8.0:
            err.setdefault((s.l, s.i), []).append(float(np.linalg.norm(s.err[:2])))
    assert len(err) == 6, err.keys()
    return {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err.items()}


def test_clock_skew_of_one_robot_costs_its_receivers_at_most_10_percent() -> None:
    base = _run(0.0)
    skewed = _run(SKEW)
    for pair in ((1, 2), (2, 1), (1, 3), (2, 3)):
        assert skewed[pair] <= 1.10 * base[pair], (pair, base, skewed)
    uncorrected = _run(SKEW, correct=False)
    assert uncorrected[(1, 3)] > 2.0 * base[(1, 3)], (base, uncorrected)
