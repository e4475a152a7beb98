"""Fuzzing the receiving side of the track exchange (issue 8 item 7), seeded and bounded.

Random relloc_msgs/TrackList contents — NaN/inf/huge floats, asymmetric or
indefinite covariances, wrong array lengths, unknown/duplicate/zero robot
ids, oversized lists, random sequences and stamps — go through message
conversion (signed_list_to_msg / signed_list_from_msg), the node's intake
(authentication, validation) and Fuser.fuse of a converged fuser. Asserted:
nothing raises out of the intake, every rejection is counted by its reason,
and an accepted list never makes an estimate non-finite.
"""

from __future__ import annotations

import copy
import math
from collections import Counter, defaultdict
from datetime import timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("rclpy")

from relloc_fuser.auth import TeamKey, sign
from relloc_fuser.core.fuser import Fuser
from relloc_fuser.core.intake import SignedList, TrackListIntake
from relloc_fuser.core.tracks import KIND_NAVIGATION, TrackData
from relloc_fuser.msg_conv import signed_list_from_msg, signed_list_to_msg
from relloc_fuser.synthetic import RobotSpec, Scenario, oscillating, run

KEY = TeamKey(bytes(range(32)))
#: the receiving intake's session; most fuzzed lists echo it (the others: unconfirmed_session)
SESSION = 0x5EED
T_NOW = 12.0
SETTINGS = settings(
    max_examples=120,
    deadline=timedelta(seconds=2),
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

_wild = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3),
    st.sampled_from([0.0, 1e300, -1e300, 1e-300, math.nan, math.inf]),
)


@st.composite
def _covariance(draw) -> tuple[float, ...]:
    kind = draw(st.sampled_from(["spd", "asym", "indef", "wild", "len", "tiny"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    A = rng.normal(size=(8, 8))
    if kind == "spd":
        P = A @ A.T * draw(st.floats(1e-6, 10.0)) + 1e-6 * np.eye(8)
    elif kind == "asym":
        P = A @ A.T + np.triu(A, 1)
    elif kind == "indef":
        P = A + A.T
    elif kind == "tiny":
        P = np.eye(8) * 1e-20
    elif kind == "len":
        return tuple(draw(st.lists(_wild, min_size=0, max_size=70)))
    else:
        P = A @ A.T
        P[draw(st.integers(0, 7)), draw(st.integers(0, 7))] = draw(_wild)
    return tuple(float(v) for v in P.reshape(-1))


@st.composite
def _track(draw) -> TrackData:
    state = draw(
        st.one_of(
            st.lists(st.floats(-20.0, 20.0), min_size=8, max_size=8),
            st.lists(_wild, min_size=8, max_size=8),
            st.lists(_wild, min_size=0, max_size=12),
        )
    )
    return TrackData(
        draw(st.one_of(st.integers(0, 5), st.integers(0, 65535))),
        draw(st.sampled_from([0, 0, 0, 1, 2, 255])),
        draw(st.one_of(st.floats(0.0, 1.0), _wild)),
        tuple(state),
        draw(_covariance()),
        draw(st.booleans()),
    )


@st.composite
def _list(draw) -> SignedList:
    sender = draw(st.one_of(st.sampled_from([2, 3]), st.integers(0, 65535)))
    tracks = draw(st.lists(_track(), min_size=0, max_size=6))
    if draw(st.booleans()):
        tracks = tracks * draw(st.integers(1, 120))  # duplicates and oversized lists
    sec = draw(st.one_of(st.integers(11, 13), st.integers(-(2**31), 2**31 - 1)))
    nsec = draw(st.integers(0, 2**32 - 1))
    seq = draw(st.integers(0, 2**32 - 1))
    session = draw(st.sampled_from([1, 2**64 - 1, SESSION]))
    heard = draw(st.sampled_from([(SESSION,), (SESSION, 3), (), (4,)]))
    tag = b""
    key_id = 0
    if draw(st.booleans()):
        try:
            tag = sign(KEY, sender, seq, sec, nsec, tracks, session=session, heard=heard)
            key_id = KEY.key_id
        except ValueError:
            tag, key_id = bytes(32), KEY.key_id
    return SignedList(
        key_id, tag, sender, seq, sec, nsec, tuple(tracks), session=session, heard=heard
    )


@pytest.fixture(scope="module")
def converged() -> Fuser:
    robots = [
        RobotSpec(1, (0.0, 0.0, 0.0, 0.0), oscillating(0.3, 0.2, 12.0)),
        RobotSpec(2, (2.0, 1.0, 0.0, 1.0), oscillating(0.25, -0.15, 10.0)),
        RobotSpec(3, (-1.0, 2.5, 0.0, -2.0), oscillating(0.2, 0.1, 9.0)),
    ]
    f = run(Scenario(robots, t_end=T_NOW, broadcast_start=0.5), 11).fusers[1]
    assert set(f.estimates()) == {2, 3}
    return f


#: outcomes (reason, or "accepted") of the fuzzed lists, per fuzz test of this module
OUTCOMES: defaultdict[str, Counter[str]] = defaultdict(Counter)


def _check(base: Fuser, env: SignedList, key: TeamKey | None, outcomes: Counter[str]) -> None:
    f = copy.deepcopy(base)
    intake = TrackListIntake(f, key, max_age=2.0, max_tracks=64)
    intake.verifier.session = SESSION
    msg = signed_list_to_msg(env, "robot2/base_stabilized")
    res = intake.receive(signed_list_from_msg(msg), T_NOW)
    outcomes[res.reason or "accepted"] += 1
    if res.accepted:
        assert intake.accepted.total() == 1 and intake.rejected.total() == 0
        for e in f.estimates().values():
            assert np.all(np.isfinite(e.x)) and np.all(np.isfinite(e.P)), e
            assert math.isfinite(e.w)
        assert f.t is not None and math.isfinite(f.t)
    elif res.reason != "own":
        assert intake.rejected == {res.reason: 1}, (res, intake.rejected)


@SETTINGS
@given(env=_list())
def test_fuzz_unsigned_team(converged: Fuser, env: SignedList) -> None:
    _check(converged, env, None, OUTCOMES["unsigned_team"])


@SETTINGS
@given(env=_list())
def test_fuzz_signed_team(converged: Fuser, env: SignedList) -> None:
    _check(converged, env, KEY, OUTCOMES["signed_team"])


@SETTINGS
@given(data=st.data())
def test_fuzz_plausible_lists_keep_estimates_finite(converged: Fuser, data) -> None:
    """Well-formed lists with random (finite, PD) contents: accepted or not, never non-finite."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    n = data.draw(st.integers(1, 8))
    tracks = []
    for k in range(n):
        A = rng.normal(size=(8, 8)) * 10.0 ** data.draw(st.integers(-3, 1))
        P = A @ A.T + 1e-6 * np.eye(8)
        x = rng.normal(size=8) * 10.0 ** data.draw(st.integers(-1, 3))
        rid = data.draw(st.sampled_from([1, 3, 4, 9]))
        kind = KIND_NAVIGATION if k == 0 else 0
        tracks.append(
            TrackData(
                2 if kind else rid,
                kind,
                float(rng.uniform()),
                tuple(x),
                tuple(P.reshape(-1)),
                bool(k % 2),
            )
        )
    sec = data.draw(st.integers(10, 12))
    seq = data.draw(st.integers(0, 10**6))
    env = SignedList(0, b"", 2, seq, sec, 0, tuple(tracks), session=1, heard=(SESSION,))
    _check(converged, env, None, OUTCOMES["plausible"])


def test_fuzz_reached_every_stage(converged: Fuser) -> None:
    """The generators are not all rejected at the door: lists reach the fuser and are fused.

    Uses the outcomes of the three fuzz tests above; one that has not run in this session
    (this test selected alone, another order) runs here (derandomized: same examples)."""
    fuzz_tests = {
        "unsigned_team": test_fuzz_unsigned_team,
        "signed_team": test_fuzz_signed_team,
        "plausible": test_fuzz_plausible_lists_keep_estimates_finite,
    }
    for name, fuzz in fuzz_tests.items():
        if not OUTCOMES[name]:
            fuzz(converged)
    total: Counter[str] = sum(OUTCOMES.values(), Counter())
    assert total["accepted"] >= 10, total
    for reason in ("too_many", "unsigned", "forged", "bad_shape", "bad_value", "stale", "future"):
        assert total[reason] > 0, total
