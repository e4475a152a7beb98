"""RINCF gain design (thesis §4.3.5): DARE solution, stability, sign of the linearisation,
selective blocks, and a reproduction of the thesis' §4.4.3 tuning parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from relloc_filters.core.attitude.gains import (
    apply_selective_update,
    rincf_design,
    rincf_gains,
    rincf_matrices,
    steady_state_gain,
)
from relloc_filters.core.attitude.model import AttitudeNoise, attitude_noise_from_mapping
from relloc_filters.geometry import quat_wxyz_from_rpy, quat_wxyz_multiply, quat_wxyz_to_rotmat

NOISES = {
    "default": AttitudeNoise(),
    "100Hz_noisy_acc": AttitudeNoise(sample_rate=100.0, acc_noise_density=0.05),
    "1kHz_quiet": AttitudeNoise(sample_rate=1000.0, gyro_noise_density=5e-5, mag_dip=0.2),
    "high_dip": AttitudeNoise(mag_dip=math.radians(80.0), gyro_bias_random_walk=1e-3),
}


def _closed_loop(noise: AttitudeNoise, K: np.ndarray) -> np.ndarray:
    g_e, b_e = noise.reference_vectors()
    A, C, _, _ = rincf_matrices(g_e, b_e)
    F = np.eye(6) + A * noise.dt
    return F @ (np.eye(6) - K @ C)


@pytest.mark.parametrize("noise", NOISES.values(), ids=NOISES.keys())
def test_dare_solution_satisfies_riccati_equation(noise: AttitudeNoise) -> None:
    g_e, b_e = noise.reference_vectors()
    A, C, M, N = rincf_matrices(g_e, b_e)
    Q, R, dt = noise.process_covariance(), noise.measurement_covariance(), noise.dt
    K, P = steady_state_gain(A, C, M, N, Q, R, dt)
    F = np.eye(6) + A * dt
    Q_d = M @ Q @ M.T * dt**2
    R_d = N @ R @ N.T
    S = C @ P @ C.T + R_d
    rhs = F @ P @ F.T - F @ P @ C.T @ np.linalg.solve(S, C @ P @ F.T) + Q_d
    assert np.allclose(P, rhs, rtol=1e-6, atol=1e-12 * np.abs(P).max())
    assert np.all(np.linalg.eigvalsh(P) > 0.0)
    assert np.allclose(K, P @ C.T @ np.linalg.inv(S), rtol=1e-6, atol=1e-14)


@pytest.mark.parametrize("selective", [False, True], ids=["full", "selective"])
@pytest.mark.parametrize("noise", NOISES.values(), ids=NOISES.keys())
def test_gain_is_stabilising(noise: AttitudeNoise, selective: bool) -> None:
    """Eigenvalues of the discrete closed loop F(I − KC) strictly inside the unit circle."""
    K = rincf_gains(noise, selective=selective)
    rho = np.abs(np.linalg.eigvals(_closed_loop(noise, K))).max()
    assert rho < 1.0 - 1e-6


def test_acc_only_gain_stabilises_tilt_subsystem() -> None:
    noise = AttitudeNoise()
    d = rincf_design(noise)
    assert np.all(d.K_acc[[2, 5], :] == 0.0)
    g_e, b_e = noise.reference_vectors()
    A, C, _, _ = rincf_matrices(g_e, b_e)
    F = np.eye(6) + A * noise.dt
    idx = [0, 1, 3, 4]
    cl = (F @ (np.eye(6) - d.K_acc @ C[:3]))[np.ix_(idx, idx)]
    assert np.abs(np.linalg.eigvals(cl)).max() < 1.0 - 1e-6


def test_output_error_linearisation_matches_C() -> None:
    """𝓔 of the filter equations equals −C x to first order (the sign convention of K)."""
    noise = AttitudeNoise(mag_dip=math.radians(55.0))
    g_e, b_e = noise.reference_vectors()
    _, C, _, _ = rincf_matrices(g_e, b_e)
    q = quat_wxyz_from_rpy(0.4, -0.3, 2.0)
    R = quat_wxyz_to_rotmat(q)
    y_a, y_b = R.T @ -g_e, R.T @ b_e
    rng = np.random.default_rng(7)
    for _ in range(5):
        d_mu = 1e-5 * rng.standard_normal(3)
        mu = np.concatenate([[math.sqrt(1.0 - d_mu @ d_mu)], d_mu])
        R_hat = quat_wxyz_to_rotmat(quat_wxyz_multiply(mu, q))  # μ = q̂ ⊗ q⁻¹
        E_a = R_hat @ np.cross(R_hat.T @ -g_e, y_a)
        E_b = R_hat @ np.cross(R_hat.T @ b_e, y_b)
        E = np.concatenate([E_a, E_b])
        assert np.allclose(E, -C[:, :3] @ d_mu, atol=1e-9)


def test_selective_update_zeroes_cross_blocks() -> None:
    K = rincf_gains(AttitudeNoise(), selective=False)
    Ks = apply_selective_update(K)
    assert np.abs(K[np.ix_([0, 1, 3, 4], [3, 4, 5])]).max() > 0.0  # there is coupling to remove
    assert np.all(Ks[np.ix_([0, 1, 3, 4], [3, 4, 5])] == 0.0)
    assert np.all(Ks[np.ix_([2, 5], [0, 1, 2])] == 0.0)
    keep = np.ones((6, 6), dtype=bool)
    keep[np.ix_([0, 1, 3, 4], [3, 4, 5])] = False
    keep[np.ix_([2, 5], [0, 1, 2])] = False
    assert np.array_equal(Ks[keep], K[keep])


def test_gain_decreases_with_measurement_noise() -> None:
    k = [abs(rincf_gains(AttitudeNoise(acc_noise_density=s))[0, 0]) for s in (1e-3, 3e-3, 1e-2)]
    assert k[0] > k[1] > k[2] > 0.0


THESIS_GAINS = np.array([0.3326, 0.2517, 0.1511, 0.2630, 0.5666, 0.4412, 0.2648, 0.4332]) * 1e-3
"""(a1, a2, b2, b3, c1, c2, d2, d3) of §4.4.3 (Table 4.3 row 1)."""


def _thesis_case_gain(b_e: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Steady-state gain K (6×6) for the §4.4.3 tuning, field b_e and rate w (rad/s)."""
    g_e = np.array([0.0, 0.0, -9.81])
    Q, R, dt = 0.1 * np.eye(6), np.diag([0.3] * 3 + [0.5] * 3), 0.01
    A, C, M, N = rincf_matrices(g_e, b_e) if w is None else rincf_matrices(g_e, b_e, w)
    return steady_state_gain(A, C, M, N, Q, R, dt)[0]


def _printed_entries(K: np.ndarray) -> np.ndarray:
    """|K| at the places of (a1, a2, b2, b3, c1, c2, d2, d3)."""
    return np.abs([K[0, 0], K[1, 1], K[1, 4], K[2, 5], K[3, 0], K[4, 1], K[4, 4], K[5, 5]])


def test_reproduces_thesis_tuning_parameters() -> None:
    """§4.4.3: Q = 0.1 I6, R = diag(0.3 I6, 0.5 I6), Δt = 0.01 s (Table 4.3 row 1) give
    (a1, a2, b2, b3, c1, c2, d2, d3) = (0.3326, 0.2517, 0.1511, 0.2630, 0.5666, 0.4412,
    0.2648, 0.4332)e-3 and p1 = 6.643e-5. The thesis does not state g_e and b_e; we take
    g_e = (0, 0, −9.81) (unnormalised, as the numbers imply) and fit b_e = (b_x, 0, b_z)
    to four of the gains only (a2, b3, c2, d3, from a generic start). The other four
    (a1, b2, c1, d2) and p1 are then out-of-sample checks of the A, C, M, N and DARE
    arguments: they agree within 2 % (measured 0.2-1.0 %) and 10 % (p1). p2 does not
    (6.8e-5 against the printed 3.99e-5), see the report."""
    fit, held_out = [1, 3, 5, 7], [0, 2, 4, 6]

    def residual(b: np.ndarray) -> np.ndarray:
        g = _printed_entries(_thesis_case_gain(np.array([b[0], 0.0, b[1]])))
        return g[fit] / THESIS_GAINS[fit] - 1.0

    sol = least_squares(residual, x0=[-5.0, 5.0])
    b_e = np.array([sol.x[0], 0.0, sol.x[1]])
    assert np.allclose(
        _printed_entries(_thesis_case_gain(b_e))[held_out], THESIS_GAINS[held_out], rtol=0.02
    )
    K_w = _thesis_case_gain(b_e, np.array([5.0, 0.0, 0.0]))
    assert K_w[5, 1] / 5.0 == pytest.approx(6.643e-5, rel=0.10)


def test_design_rejects_bad_noise() -> None:
    with pytest.raises(ValueError):
        AttitudeNoise(gyro_noise_density=0.0)
    with pytest.raises(ValueError):
        AttitudeNoise(mag_dip=math.pi / 2)


def test_noise_from_mapping() -> None:
    n = attitude_noise_from_mapping({"sample_rate": 200, "mag_dip_deg": 45.0})
    assert n.sample_rate == 200.0 and n.mag_dip == pytest.approx(math.pi / 4)
    assert n.gyro_noise_density == AttitudeNoise().gyro_noise_density
    with pytest.raises(ValueError, match="unknown noise figure"):
        attitude_noise_from_mapping({"gyro_noise": 1e-3})
