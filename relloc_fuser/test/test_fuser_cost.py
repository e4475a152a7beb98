"""The cheap internals of the fuser agree with the straightforward forms they replaced.

* :func:`relloc_fuser.core.update.ci_weight` (eq. 5.10, safeguarded Newton on f′)
  against scipy's bounded Brent minimiser of the same objective;
* the vectorised closed form of Algorithm 1 and its covariance against the
  per-hypothesis loop with a numerical Jacobian.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from relloc_filters.geometry import rot_z, wrap_angle
from relloc_fuser.core import models
from relloc_fuser.core.registration import RegPoint, _closed_form, _closed_form_cov
from relloc_fuser.core.update import ci_posterior_logdet, ci_update, ci_weight, kalman_update


def _scipy_weight(P: np.ndarray, R: np.ndarray, H: np.ndarray, eps: float = 1e-4) -> float:
    """The former ci_weight: eigenvalues of (HL)ᵀR⁻¹(HL), bounded Brent, xatol 1e-10."""
    L = np.linalg.cholesky(0.5 * (P + P.T))
    HL = H @ L
    M = HL.T @ np.linalg.solve(R, HL)
    lam = np.clip(np.linalg.eigvalsh(0.5 * (M + M.T)), 0.0, None)

    def f(w: float) -> float:
        return -float(np.sum(np.log(w + (1.0 - w) * lam)))

    res = minimize_scalar(f, bounds=(eps, 1.0 - eps), method="bounded", options={"xatol": 1e-10})
    return float(res.x)


def _random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    """SPD matrix with eigenvalue scales spread over five decades."""
    A = rng.normal(size=(n, n)) * np.exp(rng.uniform(-3.0, 2.0, size=n))
    return A @ A.T + 1e-6 * np.eye(n)


_H = {3: models.H_POSITION, 4: models.H_POSE, 8: np.eye(8)}


def test_ci_weight_matches_scipy_on_random_cases() -> None:
    rng = np.random.default_rng(20261213)
    at_bound = 0
    for _ in range(1500):
        m = int(rng.choice([3, 4, 8]))
        P, R, H = _random_spd(rng, 8), _random_spd(rng, m), _H[m]
        w = ci_weight(P, R, H)
        w_ref = _scipy_weight(P, R, H)
        assert abs(w - w_ref) < 1e-6
        # no worse objective than the reference (up to the rounding of the log-determinant)
        f, f_ref = ci_posterior_logdet(P, R, H, w), ci_posterior_logdet(P, R, H, w_ref)
        assert f <= f_ref + 1e-7 * (1.0 + abs(f_ref))
        at_bound += int(min(w, 1.0 - w) < 1.1e-4)
    assert 0 < at_bound < 1500  # both interior minima and minima at a bound were exercised


def test_ci_update_estimate_unchanged_by_the_new_weight() -> None:
    """x and P of the CI update with the new ω equal those with scipy's ω to ~1e-6."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        P, R = _random_spd(rng, 8), _random_spd(rng, 4)
        x, z = rng.normal(size=8), rng.normal(size=4)
        x1, P1, _ = ci_update(x, P, z, R, models.H_POSE, 3)
        w0 = _scipy_weight(P, R, models.H_POSE)
        x0, P0 = kalman_update(x, P / w0, z, R / (1.0 - w0), models.H_POSE, 3)
        scale = 1.0 + np.abs(x0).max()
        assert np.abs(x1 - x0).max() < 1e-6 * scale
        assert np.abs(P1 - P0).max() < 1e-6 * (1.0 + np.abs(P0).max())


def test_ci_weight_edge_cases() -> None:
    eps = 1e-4
    P = np.diag([0.2, 0.3, 0.1, 0.05, 1.0, 1.0, 1.0, 0.25])
    H = models.H_POSE
    # a measurement with (almost) no information: λ ≈ 0, keep the track, ω at the upper bound
    assert ci_weight(P, 1e12 * np.eye(4), H) == pytest.approx(1.0 - eps, abs=1e-12)
    # all λ = 0 exactly: H = 0
    assert ci_weight(P, np.eye(4), np.zeros((4, 8))) == pytest.approx(1.0 - eps, abs=1e-12)
    # a perfect measurement of the full state: ω at the lower bound (trust the measurement)
    assert ci_weight(P, 1e-9 * np.eye(8), np.eye(8)) == pytest.approx(eps, abs=1e-12)
    # all λ = 1 (R = HPHᵀ, H = I): the objective is flat, any ω is optimal
    w = ci_weight(P, P.copy(), np.eye(8))
    assert eps <= w <= 1.0 - eps
    f = [ci_posterior_logdet(P, P, np.eye(8), g) for g in (0.1, 0.5, 0.9, w)]
    assert max(f) - min(f) < 1e-9
    # equal information in track and measurement along a full-rank H: ω = 1/2 by symmetry
    assert ci_weight(np.eye(4), 2.0 * np.eye(4), math.sqrt(2.0) * np.eye(4)) == pytest.approx(
        0.5, abs=1e-9
    )
    # an R that is not numerically positive definite falls back to the n×n form
    R = np.diag([0.1, 0.1, 0.1, 1e-3])
    R[3, 3] = -1e-18
    w_a = ci_weight(P, R, H)
    assert eps <= w_a <= 1.0 - eps


# -- Algorithm 1: closed form and its covariance -----------------------------------------


def _numerical_cov(pts: list[RegPoint], pose: np.ndarray) -> np.ndarray:
    """The former _closed_form_cov: forward differences (h = 1e-6) of the closed form."""
    v = np.concatenate([q.p for q in pts])
    J = np.zeros((4, 12))
    h = 1e-6
    for k in range(12):
        dv = v.copy()
        dv[k] += h
        d = _closed_form(dv[0:3], dv[3:6], dv[6:9], dv[9:12]) - pose
        d[3] = wrap_angle(d[3])
        J[:, k] = d / h
    Pin = np.zeros((12, 12))
    for n, q in enumerate(pts):
        Pin[3 * n : 3 * n + 3, 3 * n : 3 * n + 3] = q.P
    P = J @ Pin @ J.T
    return 0.5 * (P + P.T) + 1e-9 * np.eye(4)


def test_closed_form_covariance_matches_numerical_jacobian() -> None:
    rng = np.random.default_rng(11)
    for _ in range(300):
        th, t = rng.uniform(-math.pi, math.pi), rng.normal(size=3) * 3.0
        p1, p2 = rng.normal(size=3) * 4.0, rng.normal(size=3) * 4.0
        Ri = rot_z(-th)
        p3, p4 = Ri @ (p1 - t), Ri @ (p2 - t)
        pts = [
            RegPoint(k, q, 0.01 * (np.eye(3) + 0.5 * np.diag(rng.uniform(size=3))))
            for k, q in enumerate((p1, p2, p3, p4))
        ]
        pose = _closed_form(p1, p2, p3, p4)
        assert np.allclose(pose[:3], t) and abs(wrap_angle(pose[3] - th)) < 1e-9
        P, P_num = _closed_form_cov(pts, pose), _numerical_cov(pts, pose)
        assert np.abs(P - P_num).max() < 1e-5 * np.abs(P_num).max()
