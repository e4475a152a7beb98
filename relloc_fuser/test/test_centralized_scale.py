"""CentralizedEKF with odometry scale states (issue 14: real odometry is off by 5-13 %)."""

from __future__ import annotations

import numpy as np

from relloc_filters.geometry import pose_compose, pose_inverse, wrap_angle
from relloc_fuser.core.centralized import CentralizedEKF


def _ekf(scales: bool) -> CentralizedEKF:
    x0 = {2: np.array([1.0, 0.5, 0.0, 0.3]), 3: np.array([-0.5, 2.0, 0.0, -1.0])}
    sc = {r: (np.array([0.05, -0.1]), np.diag([0.01, 0.02])) for r in (1, 2, 3)}
    ekf = CentralizedEKF(1, [1, 2, 3], x0, np.eye(4) * 1e-2, scales=sc if scales else None)
    for r, (v, w) in {1: (0.3, 0.2), 2: (0.2, -0.4), 3: (0.25, 0.1)}.items():
        ekf.set_input(r, np.array([v, 0.0, 0.0]), w, np.array([1e-4, 1e-6, 1e-10, 1e-4]))
    return ekf


def test_scale_jacobian_matches_finite_differences() -> None:
    ekf = _ekf(True)
    f0, F, _, _ = ekf._f_F_G()
    for r, k in ekf.scale_index.items():
        for j in (0, 1):
            x = ekf.x.copy()
            ekf.x[k + j] += 1e-6
            f1, _, _, _ = ekf._f_F_G()
            ekf.x = x
            np.testing.assert_allclose((f1 - f0) / 1e-6, F[:, k + j], atol=1e-6, err_msg=f"{r}")
    plain = _ekf(False)
    assert plain.x.size == 12 and not plain.scale_index
    assert ekf.x.size == 12 + 6
    # joint initial covariance of the pose blocks, scales kept over a re-initialization
    d, _ = ekf.scale(2)
    ekf.reinitialize({2: np.zeros(4), 3: np.ones(4)}, np.eye(8) * 0.5)
    np.testing.assert_allclose(ekf.scale(2)[0], d)
    np.testing.assert_allclose(ekf.P[4:12, 4:12], np.eye(8) * 0.5)
    assert np.all(ekf.P[4:12, 12:] == 0.0)


def _run(scales: bool, seed: int = 3) -> tuple[float, float, float]:
    """Robot 2's yaw rate is 12 % below its odometry; robot 1 sights it every 2 s."""
    rng = np.random.default_rng(seed)
    true = {1: np.array([0.0, 0.0, 0.0]), 2: np.array([2.0, 0.0, 1.0])}
    u_odom = {1: (0.15, 0.1), 2: (0.2, 0.35)}
    gain = {1: (1.0, 1.0), 2: (1.0, 0.88)}
    x0 = {2: np.array([2.0, 0.0, 0.0, 1.0])}
    sc = {r: (np.zeros(2), np.diag([0.01, 0.04])) for r in (1, 2)}
    ekf = CentralizedEKF(
        1, [1, 2], x0, np.diag([1e-4, 1e-4, 1e-6, 1e-4]), scales=sc if scales else None
    )
    q = np.array([1e-4, 1e-6, 1e-10, 1e-4])
    for r, (v, w) in u_odom.items():
        ekf.set_input(r, np.array([v, 0.0, 0.0]), w, q)
    ekf.predict(0.0)
    dt, nees, err = 0.1, [], []
    R = np.diag([0.05**2, 0.05**2, 1e-6])
    for n in range(1, 1201):
        t = n * dt
        for r, g in true.items():
            v, w = u_odom[r][0] * gain[r][0], u_odom[r][1] * gain[r][1]
            g[0] += v * dt * np.cos(g[2] + 0.5 * w * dt)
            g[1] += v * dt * np.sin(g[2] + 0.5 * w * dt)
            g[2] = wrap_angle(g[2] + w * dt)
        ekf.predict(t)
        a, b = (np.array([g[0], g[1], 0.0, g[2]]) for g in (true[1], true[2]))
        rel = pose_compose(pose_inverse(a), b)
        if n % 20 == 0:
            z = rel[:3] + rng.normal(0.0, 0.05, 3) * np.array([1.0, 1.0, 0.0])
            ekf.correct(1, 2, z, R, gate=50.0)
        if n > 600:
            x, P = ekf.estimate(2)
            e = x - rel
            e[3] = wrap_angle(e[3])
            idx = [0, 1, 3]
            nees.append(float(e[idx] @ np.linalg.solve(P[np.ix_(idx, idx)], e[idx])))
            err.append(abs(e[3]))
    d = ekf.scale(2)[0][1] if scales else float("nan")
    return float(np.mean(nees)), float(np.sqrt(np.mean(np.square(err)))), d


def test_scale_states_make_a_biased_yaw_rate_consistent() -> None:
    anees_plain, head_plain, _ = _run(False)
    anees, head, d_omega = _run(True)
    assert anees_plain > 10.0  # white input noise cannot explain a 12 % yaw-rate bias
    assert anees < 6.0 and head < head_plain
    assert abs(d_omega - (-0.12)) < 0.04
