"""Misread identities are rejected, counted and never fused (known map, SLAM, robot sightings)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relloc_filters.geometry import wrap_angle
from relloc_fuser.core.tracks import Track
from relloc_fuser.selfloc import calibration as cal
from relloc_fuser.selfloc.ekf import EkfSlam, LandmarkEKF, SelfLocParams
from relloc_fuser.selfloc.screening import RobotSightingScreen
from relloc_fuser.selfloc.synthetic import make_scenario

Q_V, Q_W, S_R, S_A = 1e-4, 1e-4, 0.05, 0.01


def _params(**kw):
    base = dict(q_v=Q_V, q_omega=Q_W, sigma_range=S_R, sigma_bearing=S_A, scale_prior_std=0.0)
    base.update(kw)
    return SelfLocParams(**base)


def _run(sc, f):
    fused_misreads = 0
    rejected_misreads = 0
    errs = []
    for t, kind, k in sc.events():
        if kind == 0:
            f.odometry(t, sc.odom_v[k], sc.odom_w[k])
            if k % 25 == 0 and f.initialized:
                g, _ = f.pose()
                errs.append(np.hypot(*(g[:2] - sc.truth[k, :2])))
        else:
            out = f.sighting(t, int(sc.sight_id[k]), sc.sight_r[k], sc.sight_a[k])
            if sc.misread[k]:
                if out.status == "fused":
                    fused_misreads += 1
                elif out.reason == "gate":
                    rejected_misreads += 1
    return fused_misreads, rejected_misreads, np.array(errs)


def test_known_map_rejects_injected_misreads():
    clean = make_scenario(seed=21, duration=60.0, q_v=Q_V, q_omega=Q_W)
    dirty = make_scenario(seed=21, duration=60.0, q_v=Q_V, q_omega=Q_W, misread=0.1)
    n_bad = int(dirty.misread.sum())
    assert n_bad > 50
    f_clean = LandmarkEKF(clean.landmarks, _params())
    f_dirty = LandmarkEKF(dirty.landmarks, _params())
    _, _, e_clean = _run(clean, f_clean)
    fused, rejected, e_dirty = _run(dirty, f_dirty)
    # a misread lands on a landmark metres away: the χ² gate catches (almost) all
    assert fused <= 0.03 * n_bad
    assert rejected >= 0.9 * n_bad
    assert f_dirty.rejected["gate"] >= rejected
    # and accuracy does not suffer
    assert np.sqrt(np.mean(e_dirty**2)) < 1.5 * np.sqrt(np.mean(e_clean**2)) + 0.01


class _Ungated(SelfLocParams):
    @property
    def gate(self) -> float:
        return math.inf


def test_without_gate_misreads_would_hurt():
    """The same run with the gate opened (P_G → 1) is clearly worse: the test can fail."""
    dirty = make_scenario(seed=21, duration=60.0, q_v=Q_V, q_omega=Q_W, misread=0.1)
    gated = LandmarkEKF(dirty.landmarks, _params())
    open_ = LandmarkEKF(dirty.landmarks, _Ungated(**_params(reinit_after=0).as_dict()))
    _, _, e_g = _run(dirty, gated)
    fused, _, e_o = _run(dirty, open_)
    assert fused > 10
    assert np.sqrt(np.mean(e_o**2)) > 3.0 * np.sqrt(np.mean(e_g**2))


def test_slam_rejects_injected_misreads():
    dirty = make_scenario(seed=22, duration=60.0, q_v=Q_V, q_omega=Q_W, misread=0.05)
    f = EkfSlam(_params())
    fused, rejected, _ = _run(dirty, f)
    n_bad = int(dirty.misread.sum())
    assert n_bad > 20
    assert rejected + f.rejected["candidate_replaced"] >= 0.8 * n_bad
    assert fused <= 0.05 * n_bad
    assert len(f.map_estimate()) == len(dirty.landmarks)


def _track(x, y, var=0.01, heading_var=1e-4):
    P = np.eye(8) * 0.1
    P[:3, :3] = np.eye(3) * var
    P[3, 3] = heading_var
    return Track(2, np.array([x, y, 0.0, 0.0, 0, 0, 0, 0]), P, 1.0)


def test_robot_sighting_at_a_landmark_is_rejected():
    s = RobotSightingScreen()
    R = np.diag([0.01, 0.01, 0.01])
    lms = {7: (np.array([3.0, 1.0]), 0.01 * np.eye(2))}
    # no track of robot 2 yet and the "robot" is where landmark 7 is: misread
    assert s.check(2, np.array([3.05, 0.98, 0.0]), R, [], lms) == "at_landmark"
    # elsewhere: passes
    assert s.check(2, np.array([1.0, -2.0, 0.0]), R, [], lms) is None
    # a confident track explains a robot standing next to the landmark: passes
    assert s.check(2, np.array([3.05, 0.98, 0.0]), R, [_track(3.0, 1.0)], lms) is None
    assert s.rejected["at_landmark"] == 1 and s.passed == 2


def test_robot_sighting_far_from_a_confident_track_is_rejected_until_persistent():
    s = RobotSightingScreen()
    R = np.diag([0.01, 0.01, 0.01])
    tr = [_track(1.0, 1.0)]
    assert s.check(2, np.array([1.05, 1.0, 0.0]), R, tr) is None
    reasons = [s.check(2, np.array([4.0, -1.0, 0.0]), R, tr) for _ in range(12)]
    assert reasons[:10] == ["off_track"] * 10
    assert reasons[10] is None  # persistent: let the fuser re-register
    # an unconfident track (position σ 1 m) does not reject
    s2 = RobotSightingScreen()
    assert s2.check(2, np.array([4.0, -1.0, 0.0]), R, [_track(1.0, 1.0, var=1.0)]) is None


def test_calibration_recovers_latency_noise_and_correlation():
    rng = np.random.default_rng(0)
    dt = 0.01
    t = np.arange(0.0, 300.0, dt)
    w_true = 0.4 * np.sin(2 * np.pi * t / 7.0)
    v_true = 0.2 + 0.05 * np.sin(2 * np.pi * t / 11.0)
    th = np.cumsum(w_true) * dt
    x = np.cumsum(v_true * np.cos(th)) * dt
    y = np.cumsum(v_true * np.sin(th)) * dt
    lat = 0.2
    # odometry leads the motion by `lat`: sample at t describes the motion at t + lat
    n = round(lat / dt)
    q = 2e-4
    ov = np.concatenate([v_true[n:], np.full(n, v_true[-1])]) + rng.normal(
        0, math.sqrt(q / dt), t.size
    )
    ow = np.concatenate([w_true[n:], np.full(n, w_true[-1])]) + rng.normal(
        0, math.sqrt(q / dt), t.size
    )
    rec = cal.OdometryRecord(t, ov, ow, t, np.column_stack([x, y]), np.asarray(wrap_angle(th)))
    assert cal.odometry_latency([rec]) == pytest.approx(lat, abs=0.05)
    q_v, q_w = cal.odometry_psd([rec], window=1.0, latency=lat)  # 300 windows
    assert q_v == pytest.approx(q, rel=0.25) and q_w == pytest.approx(q, rel=0.25)
    # range noise model σ_r² = σ0² + (k r)²
    r = rng.uniform(0.5, 7.0, 20000)
    e = rng.normal(0.0, np.sqrt(0.05**2 + (0.03 * r) ** 2))
    s0, k = cal.range_noise_model(r, e)
    assert s0 == pytest.approx(0.05, rel=0.2) and k == pytest.approx(0.03, rel=0.1)
    # AR(1) lag-1 correlation and the inflation of its variance
    a = np.zeros(5000)
    for i in range(1, a.size):
        a[i] = 0.9 * a[i - 1] + rng.normal()
    tt = np.arange(a.size) * 0.25
    rho = cal.lag1_correlation(tt, np.zeros(a.size, dtype=int), a)
    assert rho == pytest.approx(0.9, abs=0.03)
    assert cal.ar1_inflation(rho) == pytest.approx(19.0, rel=0.3)
    assert cal.ar1_inflation(-0.5) == 1.0


def test_motion_dependent_odometry_noise_is_recovered():
    """E[e²] = q₀ T + α ∫|u| dt: the odometry is the commanded input (as on
    MRCLAM), the robot follows it with a rate error whose PSD grows with |u|
    (turns in place, straight runs); the fit recovers both terms."""
    rng = np.random.default_rng(1)
    dt = 0.01
    t = np.arange(0.0, 1200.0, dt)
    turning = (np.floor(t / 4.0) % 3) == 0  # 4 s turns at 0.4 rad/s, 8 s straight
    w_cmd = np.where(turning, 0.4, 0.0)
    v_cmd = np.where(turning, 0.0, 0.1)
    q0, alpha = 2e-4, 7e-3  # [rad²/s], [rad²/rad]
    qv0, av = 1e-5, 5e-3  # [m²/s], [m²/m]
    w_true = w_cmd + rng.normal(0.0, 1.0, t.size) * np.sqrt((q0 + alpha * np.abs(w_cmd)) / dt)
    v_true = v_cmd + rng.normal(0.0, 1.0, t.size) * np.sqrt((qv0 + av * np.abs(v_cmd)) / dt)
    th = np.concatenate([[0.0], np.cumsum(w_true[:-1]) * dt])
    x = np.concatenate([[0.0], np.cumsum(v_true[:-1] * np.cos(th[:-1])) * dt])
    y = np.concatenate([[0.0], np.cumsum(v_true[:-1] * np.sin(th[:-1])) * dt])
    rec = cal.OdometryRecord(
        t, v_cmd, w_cmd, t, np.column_stack([x, y]), np.asarray(wrap_angle(th))
    )
    m = cal.odometry_noise_model([rec], window=2.0)  # 600 windows
    assert m.q_omega_per_rad == pytest.approx(alpha, rel=0.25)
    assert m.q_omega0 == pytest.approx(q0, rel=0.5)
    assert m.q_v_per_m == pytest.approx(av, rel=0.25)
    # a constant PSD (odometry_psd) lies between the two regimes
    _, q_w = cal.odometry_psd([rec], window=2.0)
    assert q0 < q_w < q0 + alpha * 0.4
    p = SelfLocParams(q_v=qv0, q_omega=q0, q_v_per_m=av, q_omega_per_rad=alpha)
    assert p.psd(0.1, -0.4) == pytest.approx((qv0 + av * 0.1, q0 + alpha * 0.4))
    with pytest.raises(ValueError):
        SelfLocParams(q_omega_per_rad=-1.0)
