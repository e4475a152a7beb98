"""The receiving side of the track exchange (relloc_fuser.core.intake), as fuser_node runs it.

A forged, replayed, unsigned, stale or malformed TrackList never changes any
estimate: the same simulated team is run twice through the node's intake,
once clean and once with attacker lists interleaved before every genuine
delivery, and every fuser ends with bit-identical estimates, while every
attack is counted by its reason. Lists carry the sender's session and the
sessions it heard (the echo that confirms a session, relloc_fuser.auth): a
sender's first lists, sent before it heard a receiver, are refused as
``unconfirmed_session`` in both runs alike.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

import numpy as np

from relloc_fuser.auth import TeamKey, sign
from relloc_fuser.core.fuser import Fuser
from relloc_fuser.core.intake import SignedList, TrackListIntake, seal, split_stamp
from relloc_fuser.core.tracks import KIND_ROBOT, TrackData, TrackList
from relloc_fuser.synthetic import RobotSpec, Scenario, oscillating, run

KEY = TeamKey(bytes(range(32)))
WRONG = TeamKey(b"not-the-team-key-at-all, 32 bytes")
FALSE_POS = (7.5, -6.0, 0.0)  # where the attacker claims robot 9 / the victims' peers are


def _scenario() -> Scenario:
    robots = [
        RobotSpec(1, (0.0, 0.0, 0.0, 0.0), oscillating(0.3, 0.2, 12.0)),
        RobotSpec(2, (2.0, 1.0, 0.0, 1.0), oscillating(0.25, -0.15, 10.0)),
        RobotSpec(3, (-1.0, 2.5, 0.0, -2.0), oscillating(0.2, 0.1, 9.0)),
    ]
    return Scenario(robots, t_end=16.0, broadcast_start=0.5)


def _fake_track(robot_id: int) -> TrackData:
    x = np.array([*FALSE_POS, 0.3, 0.0, 0.0, 0.0, 0.0])
    P = np.diag([1e-3] * 3 + [1e-3] + [1e-2] * 3 + [1e-3])
    return TrackData(robot_id, KIND_ROBOT, 1.0, tuple(x), tuple(P.reshape(-1)), True)


class Team:
    """One intake per receiving fuser; optionally an attacker before every delivery."""

    def __init__(self, attack: bool) -> None:
        self.attack = attack
        self.intakes: dict[int, TrackListIntake] = {}
        self.captured: dict[int, list[SignedList]] = {}  # genuine lists each receiver fused
        self.results: Counter[str] = Counter()
        self.k = 0

    def intake(self, f: Fuser) -> TrackListIntake:
        if f.id not in self.intakes:
            self.intakes[f.id] = TrackListIntake(f, KEY, max_age=2.0)
        return self.intakes[f.id]

    def deliver(self, f: Fuser, lst: TrackList, t: float) -> None:
        intake = self.intake(f)
        sender = self.intakes.get(lst.sender_id)
        session = sender.session if sender is not None else 0
        heard = sender.heard(t) if sender is not None else ()
        env = seal(lst, KEY, session=session, heard=heard)
        if self.attack:
            for bad in self._attacks(env, t, self.captured.setdefault(f.id, [])):
                res = intake.receive(bad, t)
                assert not res.accepted, res
                self.results[res.reason] += 1
        res = intake.receive(env, t)
        self.results["genuine_" + (res.reason or "accepted")] += 1
        if res.reason == "unconfirmed_session":  # sent before the sender heard us
            assert t < 2.6, res
            return
        assert res.accepted, res
        self.captured.setdefault(f.id, []).append(env)

    def _attacks(self, env: SignedList, t: float, seen: list[SignedList]) -> list[SignedList]:
        self.k += 1
        fake = (*env.tracks, _fake_track(9))
        moved = tuple(
            replace(d, state=(*FALSE_POS, *d.state[3:])) if d.kind == KIND_ROBOT else d
            for d in env.tracks
        )
        sec, nsec = env.stamp_sec, env.stamp_nanosec
        out = [
            # a stranger with its own key, claiming robot 9 at a false position
            _sign(WRONG, env.sender_id, env.sequence + 1, sec, nsec, fake),
            # the team's key id, a made-up tag, every peer moved to a false position
            replace(env, tracks=moved, tag=bytes(32)),
            # a genuine list with a track added after signing
            replace(env, tracks=fake),
            # the same list without a tag
            replace(env, key_id=0, tag=b""),
            # a stamp moved by 0.5 s (tag no longer matches)
            replace(env, stamp_nanosec=(nsec + 500_000_000) % 1_000_000_000),
            # a state of 7 values (the Track message does not check lengths)
            replace(env, tracks=(replace(env.tracks[0], state=env.tracks[0].state[:7]),)),
        ]
        if seen:  # replays of genuine lists this receiver fused before
            out.append(seen[self.k % len(seen)])
            out.append(seen[-1])
        # authentic (team key) but old: a delayed list of a member heard for the first time
        s_old, n_old = split_stamp(t - 3.0)
        out.append(_sign(KEY, 7, 1, s_old, n_old, (_fake_track(9),)))
        # authentic, from a member whose clock runs 10 s ahead
        s_new, n_new = split_stamp(t + 10.0)
        out.append(_sign(KEY, 8, 1, s_new, n_new, (_fake_track(9),)))
        return out


def _sign(key: TeamKey, sender: int, seq: int, sec: int, nsec: int, tracks) -> SignedList:
    return SignedList(
        key.key_id, sign(key, sender, seq, sec, nsec, tracks), sender, seq, sec, nsec, tuple(tracks)
    )


def _estimates(fusers: dict[int, Fuser]) -> dict[tuple[int, int], np.ndarray]:
    out = {}
    for l, f in fusers.items():
        for i, e in f.estimates().items():
            out[(l, i)] = np.concatenate([e.x, e.P.reshape(-1), [e.w, e.n_components]])
    return out


def test_attacks_never_change_any_estimate() -> None:
    clean, attacked = Team(False), Team(True)
    res_clean = run(_scenario(), 3, deliver=clean.deliver)
    res_att = run(_scenario(), 3, deliver=attacked.deliver)
    a, b = _estimates(res_clean.fusers), _estimates(res_att.fusers)
    assert set(a) == {(l, i) for l in (1, 2, 3) for i in (1, 2, 3) if l != i}
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=str(k))
    # the team converged (so the comparison is not between two empty filters) ...
    for s in res_clean.samples[-6:]:
        assert abs(s.err[3]) < 0.05 and float(np.linalg.norm(s.err[:2])) < 0.1, s
    # ... never heard of the attacker's robot 9, and counted every attack by reason
    assert all(9 not in f.mixtures and 9 not in f.team for f in res_att.fusers.values())
    n = sum(attacked.intakes[r].accepted.total() for r in attacked.intakes)
    assert n == sum(clean.intakes[r].accepted.total() for r in clean.intakes) > 60
    rej = Counter()
    for r in attacked.intakes.values():
        rej.update(r.rejected)
    unconfirmed = clean.results["genuine_unconfirmed_session"]
    assert 0 < unconfirmed == attacked.results["genuine_unconfirmed_session"] <= 12
    attacks = Counter({k: v for k, v in attacked.results.items() if not k.startswith("genuine")})
    rej["unconfirmed_session"] -= unconfirmed
    assert +rej == attacks
    assert rej["wrong_key"] == n + unconfirmed
    # made-up tag, added track, 7-value state; the moved stamp: forged, or replayed
    # when moved back behind the last accepted list (checked first, no HMAC needed)
    assert rej["forged"] + rej["replayed"] >= 4 * n
    assert rej["unsigned"] == n + unconfirmed
    # replays (each receiver's first delivery has nothing to replay): refused as replayed,
    # or as stale first when older than the freshness window
    assert rej["replayed"] + rej["stale"] >= 2 * (n - 3)
    assert rej["stale"] >= 1 and rej["future"] >= 1
    assert sum(clean.intakes[r].rejected.total() for r in clean.intakes) == unconfirmed


def test_intake_rejects_oversized_and_invalid_lists_before_the_fuser() -> None:
    f = Fuser(1)
    f.odometry(0.0, np.zeros(3), 0.0)
    intake = TrackListIntake(f, None, max_tracks=4, require_echo=False)
    good = _fake_track(2)
    base = TrackList(5, 1, 0.5, (good,))
    assert intake.receive(seal(base, None), 0.5).accepted
    big = TrackList(5, 2, 0.6, tuple(_fake_track(10 + k) for k in range(5)))
    assert intake.receive(seal(big, None), 0.6).reason == "too_many"
    nan = replace(good, state=(math.nan,) * 8)
    assert intake.receive(seal(TrackList(5, 3, 0.7, (nan,)), None), 0.7).reason == "bad_covariance"
    huge = replace(good, state=(1e9, 0, 0, 0, 0, 0, 0, 0))
    assert intake.receive(seal(TrackList(5, 4, 0.8, (huge,)), None), 0.8).reason == "bad_value"
    self_track = replace(good, robot_id=5)
    assert (
        intake.receive(seal(TrackList(5, 5, 0.9, (self_track,)), None), 0.9).reason
        == "bad_robot_id"
    )
    assert intake.receive(seal(TrackList(1, 6, 1.0, (good,)), None), 1.0).reason == "own"
    assert dict(intake.rejected) == {
        "too_many": 1,
        "bad_covariance": 1,
        "bad_value": 1,
        "bad_robot_id": 1,
    }
    assert intake.accepted == Counter({5: 1})


def test_freshness_is_judged_against_the_receivers_data_time_when_it_lags_its_clock() -> None:
    """A receiver whose own inputs lag its clock by 6 s (a stalled process; in test_partition
    three simulators at 0.7-0.8x real time) judges a peer's list against its data time, as
    the fuser fuses it: a list stamped at that time is accepted (it was refused as stale,
    64 lists of robot 1 in one run, so the team never converged); one older than
    ``max_age`` before the data time is still stale, and a future stamp is judged
    against the clock."""
    f1, f2 = Fuser(1), Fuser(2)
    for k in range(21):
        for f in (f1, f2):
            f.odometry(9.0 + 0.05 * k, np.array([0.1, 0.0, 0.0]), 0.0)
    intake = TrackListIntake(f1, KEY, max_age=2.0, require_echo=False)
    clock = 16.0  # the receiver's clock; its data time f1.t is 10.0
    assert f1.t == 10.0
    lst = f2.track_list(10.0)
    assert intake.receive(seal(replace(lst, stamp=7.5), KEY), clock).reason == "stale"
    assert intake.receive(seal(replace(lst, stamp=17.5), KEY), clock).reason == "future"
    assert intake.receive(seal(lst, KEY), clock).accepted
