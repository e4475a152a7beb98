"""Time guards of the fuser and self-localization (issue 20 item 1), library level.

Repros of the issue: an input stamped 0 or 2^31-1 s or 1 h ahead used to make
``Fuser.advance`` / the selfloc prediction integrate the gap in 0.1 s steps
(hours of CPU); a reset whose confirming input was then rejected left the
fuser's time unset; peer lists moved the receiver's clock. Each is asserted
here with a cost bound that a loaded machine meets with a wide margin.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.guard import Plausibility, check_stamp
from relloc_fuser.core.models import predict, retrodict
from relloc_fuser.core.tracks import KIND_NAVIGATION, TrackData, TrackList
from relloc_fuser.selfloc.ekf import EkfSlam, LandmarkEKF, SelfLocParams


def test_check_stamp_reasons() -> None:
    now = 1000.0
    assert check_stamp(0, 0, now, 0.1, 10.0) == "stamp_unset"
    assert check_stamp(999, 1_000_000_000, now, 0.1, 10.0) == "stamp_bad"
    assert check_stamp(-5, 0, now, 0.1, 10.0) == "stamp_bad"
    assert check_stamp(999, 0, 0.0, 0.1, 10.0) == "clock_unset"
    assert check_stamp(2**31 - 1, 0, now, 0.1, 10.0) == "stamp_future"
    assert check_stamp(1000 + 3600, 0, now, 0.1, 10.0) == "stamp_future"
    assert check_stamp(980, 0, now, 0.1, 10.0) == "stamp_too_old"
    assert check_stamp(1000, 50_000_000, now, 0.1, 10.0) is None
    assert check_stamp(995, 0, now, 0.1, 10.0) is None


def test_plausibility_bounds() -> None:
    g = Plausibility()
    assert g.values([1e308], g.max_speed) == "implausible"
    assert g.values([float("inf")], g.max_speed) == "non_finite"
    assert g.variance(1e300) == "implausible_variance"
    assert g.variance(0.0) is None
    C = np.eye(6) * 1e-3
    assert g.covariance(C, 6) is None
    C[0, 1] = C[1, 0] = 1.0  # |C01| > sqrt(C00 C11)
    assert g.covariance(C, 6) == "not_positive_semidefinite"
    C = np.eye(6)
    C[2, 2] = np.inf
    assert g.covariance(C, 6) == "non_finite"
    assert g.quaternion([1.0, 0.0, 0.0, 0.0]) is None
    assert g.quaternion([10.0, 0.0, 0.0, 0.0]) == "bad_quaternion"


def _tracking_fuser() -> Fuser:
    f = Fuser(1)
    for k in range(20):
        t = 100.0 + 0.1 * k
        f.odometry(t, np.array([0.2, 0.0, 0.0]), 0.05)
        f.correct(t, [Measurement(2, np.array([2.0, 0.5, 0.0]), 1e-4 * np.eye(3))])
    assert 2 in f.mixtures
    return f


@pytest.mark.parametrize("gap", [3.0, 25.0, 3600.0, 2.0**31])
def test_advance_cost_bounded_over_any_gap(gap: float) -> None:
    f = _tracking_fuser()
    t0 = f.t
    assert t0 is not None
    c0 = time.process_time()
    assert f.odometry(t0 + gap, np.zeros(3), 0.0)
    cost = time.process_time() - c0
    assert cost < 0.5, cost  # 50 steps of a few tracks: milliseconds
    assert f.t == t0 + gap
    if gap > f.params.max_predict_gap:
        assert f.rejected["gap_reset"] == 1 and not f.mixtures
    for e in f.estimates().values():
        assert np.all(np.isfinite(e.x)) and np.all(np.isfinite(e.P))


def test_reset_never_leaves_time_unset() -> None:
    f = _tracking_fuser()
    # three consecutive stamps 50 s back confirm a jump; the third resets the fuser
    for k in range(3):
        f.check_clock(50.0 + 0.1 * k)
    assert f.resets == 1
    assert f.t == pytest.approx(50.2)  # the confirming stamp, not None
    # a far-future input afterwards is no "first stamp": it is a gap, reset again, bounded
    assert not f.correct(10.0, [])  # older than the fuser's time: rejected, time unchanged
    assert f.t == pytest.approx(50.2)


def _peer_list(stamp: float, seq: int = 1) -> TrackList:
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    P = np.diag([1e-4] * 4 + [1e-3] * 4)
    nav = TrackData(2, KIND_NAVIGATION, 1.0, tuple(x), tuple(P.reshape(-1)), True)
    x1 = np.array([-2.0, -0.5, 0.0, 0.0, 0.2, 0.0, 0.0, 0.05])
    mutual = TrackData(1, 0, 1.0, tuple(x1), tuple(P.reshape(-1)), True)
    return TrackList(2, seq, stamp, (nav, mutual))


def test_peer_lists_never_move_the_clock() -> None:
    f = _tracking_fuser()
    t = f.t
    assert t is not None
    rep = f.fuse(_peer_list(t + 0.9))  # a peer whose clock is 0.9 s ahead
    assert rep.accepted, rep
    assert f.t == t  # predicted back, the receiver's time stays
    # own odometry right after is not stale
    assert f.odometry(t + 0.05, np.array([0.2, 0.0, 0.0]), 0.05)
    assert f.rejected["odom_stale"] == 0
    # a list far ahead of the own latest input is not predicted back
    assert f.fuse(_peer_list(t + 3.0, seq=2)).reason == "ahead"
    # no own input yet: no list starts the clock
    g = Fuser(3)
    assert g.fuse(_peer_list(100.0)).reason == "no_local_time" and g.t is None


def test_retrodict_inverts_the_mean_and_adds_noise() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=8)
    A = rng.normal(size=(8, 8))
    P = A @ A.T * 1e-2 + 1e-3 * np.eye(8)
    u = np.array([0.3, 0.0, 0.0, 0.1])
    Q = np.diag([1e-4] * 3 + [1e-6] + [0.01] * 4)
    xf, Pf = predict(x, P, u, Q, 0.1)
    xb, Pb = retrodict(xf, Pf, u, Q, 0.1)
    d = xb - x
    d[3] = (d[3] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(d)) < 1e-6
    _, Pb0 = retrodict(xf, Pf, u, np.zeros((8, 8)), 0.1)
    assert np.all(np.linalg.eigvalsh(Pb - Pb0) > -1e-12)  # process noise added, never removed
    assert np.all(np.linalg.eigvalsh(Pb) > 0.0)


@pytest.mark.parametrize("cls", ["map", "slam"])
def test_selfloc_prediction_bounded_and_magnitudes_rejected(cls: str) -> None:
    p = SelfLocParams()
    f = LandmarkEKF({1: (1.0, 0.0), 2: (0.0, 1.0)}, p) if cls == "map" else EkfSlam(p)
    assert f.odometry(10.0, 0.3, 0.1)
    assert not f.odometry(10.1, 1e308, 0.0)  # the repro: x = 9.8e306 before
    assert f.rejected["odom_implausible"] == 1
    c0 = time.process_time()
    assert f.odometry(10.0 + 3600.0, 0.3, 0.1)  # 1 h gap: hold 5 s, then stopped
    assert time.process_time() - c0 < 0.5
    assert f.rejected["odom_hold_limit"] == 1
    assert np.all(np.isfinite(f.x)) and np.all(np.isfinite(f.P))
    assert f.sighting(f.t, 1, 1e300, 0.0).reason == "bad_range"
