"""Inverse covariance intersection (``fusion="ici"``, :func:`relloc_fuser.core.update.ici_update`).

The true statements about ICI (Noack et al. 2017), checked in the measurement
form used by the fuser: its formula, its weight, its bound on the true error
covariance for every admissible common information, that it is never looser
than CI, its end points, and a Monte Carlo echo case (the same information
over two paths) that breaks naive fusion.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.update import ci_update, ici_update, ici_weight, kalman_update

H_POSE = np.hstack([np.eye(4), np.zeros((4, 4))])
H_VEL = np.hstack([np.zeros((4, 4)), np.eye(4)])


def _spd(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    A = rng.normal(size=(n, n)) * scale
    return A @ A.T + 0.05 * scale**2 * np.eye(n)


def _psd(rng: np.random.Generator, n: int, rank: int) -> np.ndarray:
    A = rng.normal(size=(n, rank))
    return A @ A.T


def _min_eig(A: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(0.5 * (A + A.T)).min())


def test_ici_is_noacks_formula_for_full_state() -> None:
    """H = I: P⁻¹ = P_a⁻¹ + P_b⁻¹ − Γ⁻¹, x = K x_a + L x_b with K + L = I."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        Pa, Pb = _spd(rng, 4), _spd(rng, 4)
        xa, xb = rng.normal(size=4), rng.normal(size=4)
        w = float(rng.uniform(0.05, 0.95))
        G = w * Pa + (1 - w) * Pb
        Pai, Pbi, Gi = np.linalg.inv(Pa), np.linalg.inv(Pb), np.linalg.inv(G)
        P = np.linalg.inv(Pai + Pbi - Gi)
        K, L = P @ (Pai - w * Gi), P @ (Pbi - (1 - w) * Gi)
        x, P_ici, _ = ici_update(xa, Pa, xb, Pb, np.eye(4), None, None, w=w)
        np.testing.assert_allclose(P_ici, P, atol=1e-9 * np.abs(P).max())
        np.testing.assert_allclose(x, K @ xa + L @ xb, atol=1e-9)
        np.testing.assert_allclose(K + L, np.eye(4), atol=1e-9)


@pytest.mark.parametrize("H", [np.eye(8), H_POSE, H_VEL])
def test_ici_weight_minimises_logdet(H: np.ndarray) -> None:
    """ici_weight agrees with a grid search of log|P_ICI(ω)|."""
    rng = np.random.default_rng(2)
    ws = np.linspace(1e-4, 1 - 1e-4, 201)
    for _ in range(3):
        P = _spd(rng, 8)
        R = _spd(rng, H.shape[0], scale=float(rng.uniform(0.3, 3.0)))
        z = np.zeros(H.shape[0])

        def ld(w: float, P: np.ndarray = P, R: np.ndarray = R, z: np.ndarray = z) -> float:
            P_w = ici_update(np.zeros(8), P, z, R, H, None, None, w=w)[1]
            return float(np.linalg.slogdet(P_w)[1])

        w_grid = float(ws[int(np.argmin([ld(w) for w in ws]))])
        w = ici_weight(P, R, H)
        assert ld(w) <= ld(w_grid) + 1e-9
        # and a local minimum at the grid's resolution's finer scale
        assert ld(w) <= min(ld(max(w - 1e-3, 1e-4)), ld(min(w + 1e-3, 1 - 1e-4))) + 1e-12


@pytest.mark.parametrize("H", [np.eye(8), H_POSE, H_VEL])
def test_ici_bounds_true_covariance_for_random_common_information(H: np.ndarray) -> None:
    """P_ICI(ω) ⪰ true error covariance for random admissible correlations, every ω.

    Track information P⁻¹ = A + HᵀCH, measurement R⁻¹ = B + C, the common part C
    with the same error in both (cross-covariance P Hᵀ C R); A, B, C random PSD
    of random rank (C = 0: independent; A = 0, B = 0: one is the other).
    """
    rng = np.random.default_rng(3)
    n, m = H.shape[1], H.shape[0]
    for trial in range(80):
        A = _psd(rng, n, int(rng.integers(0, n + 1))) + 1e-3 * np.eye(n)
        B = _psd(rng, m, int(rng.integers(0, m + 1)))
        C = _psd(rng, m, int(rng.integers(0, m + 1))) * float(rng.uniform(0.1, 10.0))
        if trial % 10 == 0:
            C = np.zeros((m, m))
        if np.linalg.matrix_rank(B + C) < m:
            B = B + 1e-3 * np.eye(m)
        P = np.linalg.inv(A + H.T @ C @ H)
        R = np.linalg.inv(B + C)
        X = P @ H.T @ C @ R  # cov(track error, measurement error)
        for w in (None, 0.01, 0.3, 0.7, 0.99):
            _, P_ici, wu = ici_update(np.zeros(n), P, np.zeros(m), R, H, None, None, w=w)
            # the estimator is x + K ν with K its gain: true cov of (I − KH)e + Kv
            Gi = np.linalg.inv(wu * H @ P @ H.T + (1 - wu) * R)
            K = P_ici @ H.T @ (np.linalg.inv(R) - (1 - wu) * Gi)
            F = np.eye(n) - K @ H
            T = F @ P @ F.T + K @ R @ K.T + F @ X @ K.T + K @ X.T @ F.T
            assert _min_eig(P_ici - T) >= -1e-8 * np.abs(P_ici).max(), (trial, w)


@pytest.mark.parametrize("H", [np.eye(8), H_POSE, H_VEL])
def test_ici_never_looser_than_ci(H: np.ndarray) -> None:
    """P_ICI(ω) ⪯ P_CI(1−ω) for every ω, and the optimised ICI has the smaller determinant."""
    rng = np.random.default_rng(4)
    for _ in range(30):
        P = _spd(rng, 8)
        R = _spd(rng, H.shape[0], scale=float(rng.uniform(0.3, 3.0)))
        x, z = np.zeros(8), np.zeros(H.shape[0])
        for w in (0.1, 0.5, 0.9):
            _, P_ici, _ = ici_update(x, P, z, R, H, None, None, w=w)
            P_ci = kalman_update(x, P / (1 - w), z, R / w, H, None, None)[1]
            assert _min_eig(P_ci - P_ici) >= -1e-9 * np.abs(P_ci).max()
        ld_ici = np.linalg.slogdet(ici_update(x, P, z, R, H, None, None)[1])[1]
        ld_ci = np.linalg.slogdet(ci_update(x, P, z, R, H, None, None)[1])[1]
        assert ld_ici <= ld_ci + 1e-9


@pytest.mark.parametrize("H", [np.eye(8), H_POSE])
def test_ici_end_points(H: np.ndarray) -> None:
    """ω → 0 keeps the track (the measurement is discarded); ω → 1 takes Hx from z, covariance R.

    CI's end points with the weight reversed (CI ω = 1 keeps the track).
    """
    rng = np.random.default_rng(5)
    P, R = _spd(rng, 8), _spd(rng, H.shape[0])
    x, z = rng.normal(size=8), rng.normal(size=H.shape[0])
    x0, P0, _ = ici_update(x, P, z, R, H, None, None, w=0.0)
    np.testing.assert_allclose(P0, P, atol=1e-9)
    np.testing.assert_allclose(x0, x, atol=1e-9)
    x1, P1, _ = ici_update(x, P, z, R, H, None, None, w=1.0)
    np.testing.assert_allclose(H @ P1 @ H.T, R, atol=1e-8)
    np.testing.assert_allclose(H @ x1, z, atol=1e-8)
    # equal covariances (the same estimate twice): ICI returns it unchanged
    _, Pe, we = ici_update(x, P, H @ x, H @ P @ H.T, H, None, None)
    np.testing.assert_allclose(Pe, P, atol=1e-9)
    assert we == 0.5


def test_ici_echo_stays_consistent_where_naive_fusion_does_not() -> None:
    """Robot 1's estimate echoed back inside a relay's: NEES in band for ICI, not for the KF.

    Robot 1 holds x̂₁ (information I₁); the relay fuses it with its own
    independent information I₂ and sends the result back. The optimum is
    I₁ + I₂; a Kalman update counts I₁ twice. Seeded Monte Carlo, 4-D pose
    rows of an 8-D track (H = [I 0], the mutual fusion's form).
    """
    rng = np.random.default_rng(6)
    N, n, m = 1000, 8, 4
    hi = chi2.ppf(0.975, n * N) / N
    nees: dict[str, list[float]] = {"kf": [], "ici": [], "ci": []}
    for _ in range(N // 100):
        P1 = _spd(rng, n, 0.3)
        I1 = np.linalg.inv(P1)
        I2 = np.linalg.inv(_spd(rng, m, 0.3))
        I1m = np.linalg.inv(H_POSE @ P1 @ H_POSE.T)  # 1's information on the pose rows
        R = np.linalg.inv(I1m + I2)
        # exact fused covariance of the optimum, as a sanity anchor for ICI's bound
        P_opt = np.linalg.inv(I1 + H_POSE.T @ I2 @ H_POSE)
        L1, L2 = np.linalg.cholesky(P1), np.linalg.cholesky(np.linalg.inv(I2))
        for _ in range(100):
            truth = rng.normal(size=n)
            x1 = truth + L1 @ rng.normal(size=n)
            y2 = truth[:m] + L2 @ rng.normal(size=m)  # relay's own measurement
            z = R @ (I1m @ x1[:m] + I2 @ y2)  # relay's estimate: 1's pose rows + its own
            fused = {
                "kf": kalman_update(x1, P1, z, R, H_POSE, None, None),
                "ici": ici_update(x1, P1, z, R, H_POSE, None, None)[:2],
                "ci": ci_update(x1, P1, z, R, H_POSE, None, None)[:2],
            }
            for name, (x, P) in fused.items():
                e = x - truth
                nees[name].append(float(e @ np.linalg.solve(P, e)))
        _, P_ici, _ = ici_update(np.zeros(n), P1, np.zeros(m), R, H_POSE, None, None)
        assert _min_eig(P_ici - P_opt) >= -1e-9 * np.abs(P_ici).max()
    anees = {k: float(np.mean(v)) for k, v in nees.items()}
    assert anees["kf"] > hi, anees  # naive fusion double counts: over-confident
    assert anees["ici"] <= hi, anees  # ICI does not
    assert anees["ci"] <= anees["ici"], anees  # and CI is the more cautious of the two


def test_params_accept_ici() -> None:
    assert FuserParams(fusion="ici").fusion == "ici"
    with pytest.raises(ValueError):
        FuserParams(fusion="ic")
