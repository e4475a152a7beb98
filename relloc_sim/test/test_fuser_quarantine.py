"""Peer consistency check (issue 8 item 2): a lying team member is quarantined.

Robot 3 holds the team key and signs its lists, but from t = 8 s shifts
every robot track it reports by 0.5 m (a biased or compromised member; the
signature cannot catch it). Robots 1 and 2 must quarantine it within a few
lists and end with estimates bit-identical to a run where robot 3 went silent
at 8 s; honest peers are never quarantined over the §5.4.3 study runs.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from relloc_fuser.core.fuser import Fuser
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.tracks import KIND_ROBOT, TrackList
from relloc_fuser.synthetic import RobotSpec, Scenario, oscillating, run

T_LIE = 8.0
SHIFT = 0.5  # [m] along x of the liar's frame


def _scenario() -> Scenario:
    robots = [
        RobotSpec(1, (0.0, 0.0, 0.0, 0.0), oscillating(0.3, 0.2, 12.0)),
        RobotSpec(2, (2.0, 1.0, 0.0, 1.0), oscillating(0.25, -0.15, 10.0)),
        RobotSpec(3, (-1.0, 2.5, 0.0, -2.0), oscillating(0.2, 0.1, 9.0)),
    ]
    return Scenario(
        robots, t_end=20.0, broadcast_start=0.5, broadcast_rate={1: 2.0, 2: 2.0, 3: 2.0}
    )


def _lie(lst: TrackList) -> TrackList:
    tracks = tuple(
        replace(d, state=(d.state[0] + SHIFT, *d.state[1:])) if d.kind == KIND_ROBOT else d
        for d in lst.tracks
    )
    return replace(lst, tracks=tracks)


class Delivery:
    def __init__(self, liar: bool) -> None:
        self.liar = liar
        self.first_quarantine: dict[int, float] = {}

    def __call__(self, f: Fuser, lst: TrackList, t: float) -> None:
        if lst.sender_id == 3 and t >= T_LIE:
            if not self.liar:
                return  # robot 3 silent from T_LIE on
            lst = _lie(lst)
        rep = f.fuse(lst)
        if lst.sender_id == 3 and t >= T_LIE:
            assert not rep.accepted and rep.reason in ("inconsistent", "quarantined"), (t, rep)
        if f.quarantines[3] and f.id not in self.first_quarantine:
            self.first_quarantine[f.id] = t


def test_lying_peer_is_quarantined_and_moves_no_estimate() -> None:
    lying, silent = Delivery(True), Delivery(False)
    params = FuserParams(consistency_check=True)
    a = run(_scenario(), 4, params=params, deliver=lying)
    b = run(_scenario(), 4, params=params, deliver=silent)
    for l in (1, 2):
        fa, fb = a.fusers[l], b.fusers[l]
        assert fa.quarantined_peers() == [3], (l, fa.verdicts, fa.rejected)
        assert fa.quarantines == {3: 1}
        assert fb.quarantines == {} and fa.rejected["consistency_local_suspect"] == 0
        # quarantined by the third lying list (2 Hz: within 1.5 s of the first lie)
        assert lying.first_quarantine[l] <= T_LIE + 1.0 + 1e-9, lying.first_quarantine
        ea, eb = fa.estimates(), fb.estimates()
        assert set(ea) == set(eb) == {1, 2, 3} - {l}
        for i in ea:
            np.testing.assert_array_equal(ea[i].x, eb[i].x)
            np.testing.assert_array_equal(ea[i].P, eb[i].P)
    # the honest pair never blamed each other
    assert a.fusers[1].quarantines[2] == a.fusers[2].quarantines[1] == 0
    # and the estimates are right (the comparison is between converged filters)
    last = [s for s in a.samples if s.t >= 18.0 and s.l in (1, 2)]
    assert last and all(float(np.linalg.norm(s.err[:2])) < 0.1 for s in last)


def test_quarantine_released_when_lists_agree_again() -> None:
    """A peer that lied for 3 s and then tells the truth is released after 3 agreeing lists."""
    params = FuserParams(consistency_check=True, quarantine_time=60.0)

    def deliver(f: Fuser, lst: TrackList, t: float) -> None:
        if lst.sender_id == 3 and T_LIE <= t < T_LIE + 3.0:
            lst = _lie(lst)
        f.fuse(lst)

    res = run(_scenario(), 5, params=params, deliver=deliver)
    for l in (1, 2):
        f = res.fusers[l]
        assert f.quarantines[3] == 1 and f.quarantined_peers() == []
        assert f.rejected["quarantine_released"] == 1


def test_no_quarantine_while_local_heading_unconverged() -> None:
    """The same lie from the start: local tracks are not heading-initialized, nothing is tested."""
    f = Fuser(1, FuserParams(consistency_check=True))
    f.odometry(0.0, np.zeros(3), 0.0)
    other = Fuser(2)
    other.odometry(0.0, np.zeros(3), 0.0)
    lst = other.track_list(0.0)
    assert f._peer_verdict(2, [d.to_track() for d in lst.robot_tracks()]) == "unknown"


@pytest.mark.parametrize("seed", [2])
def test_honest_team_never_quarantined_5_4_3(seed: int) -> None:
    """§5.4.3 small (6 robots, 2 Hz, 10 s): no honest list is refused by the check."""
    pytest.importorskip("relloc_sim.core.world")
    from relloc_sim.studies.simrun import Exchange, run_scenario

    res = run_scenario(
        "thesis_5_4_3_repeatability",
        seed,
        Exchange(default_rate=2.0, start=0.5),
        params=FuserParams(consistency_check=True),
        t_end=10.0,
    )
    verdicts: Counter = Counter()
    for f in res.fusers.values():
        verdicts.update(f.verdicts)
    assert verdicts["pass"] > 200, verdicts
    for f in res.fusers.values():
        assert f.quarantines == {} and f.rejected["inconsistent"] == 0, (f.id, f.verdicts)
