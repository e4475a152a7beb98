"""Partial covariance intersection of velocity-only lists (FuserParams.ci_partial).

Eq. (5.10) scales the whole track covariance by 1/ω before the correction. For
the navigation fusion (eq. 5.8, j = i*: i's own velocity, H = [0 I_4]) that
multiplies the variance of the unobserved heading and position by 1/ω at every
list: with sparse sightings (MRCLAM) a converged heading was lost within
seconds while the 1 Hz velocity lists kept arriving. ``ci_update_partial``
CI-fuses the observed rows and keeps the others as consider (Schmidt) states.
"""

from __future__ import annotations

import numpy as np

from relloc_fuser.core import models
from relloc_fuser.core.equivalent import navigation_fusion
from relloc_fuser.core.fuser import Fuser, FuseReport
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.tracks import Track
from relloc_fuser.core.update import ci_update, ci_update_partial


def _random_spd(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + 0.1 * np.eye(n))


def test_full_rank_measurement_is_plain_ci() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=8)
    P = _random_spd(rng, 8)
    R = _random_spd(rng, 8)
    z = rng.normal(size=8)
    a = ci_update(x, P, z, R, np.eye(8), 3)
    b = ci_update_partial(x, P, z, R, np.eye(8), 3)
    np.testing.assert_allclose(a[0], b[0])
    np.testing.assert_allclose(a[1], b[1])


def test_velocity_only_leaves_the_pose_rows_alone() -> None:
    rng = np.random.default_rng(1)
    H = models.H_VELOCITY
    u, o = np.arange(4), np.arange(4, 8)
    for _ in range(50):
        x = rng.normal(size=8)
        P = _random_spd(rng, 8)
        R = _random_spd(rng, 4, 0.3)
        z = H @ x + rng.normal(size=4) * 0.3
        xn, Pn, w = ci_update_partial(x, P, z, R, H, None)
        assert 0.0 < w <= 1.0
        assert np.all(np.linalg.eigvalsh(Pn) > 0.0)
        np.testing.assert_allclose(xn[u], x[u], atol=1e-12)
        np.testing.assert_allclose(Pn[np.ix_(u, u)], P[np.ix_(u, u)], atol=1e-12)
        # the velocity block is the CI of its marginal
        _, Pm, _ = ci_update(x[o], P[np.ix_(o, o)], z, R, np.eye(4), None, None)
        np.testing.assert_allclose(Pn[np.ix_(o, o)], Pm, rtol=1e-9, atol=1e-12)
        # plain CI inflates what the list does not observe: the part of the pose
        # rows not explained by the velocity rows (Schur complement) grows by 1/ω
        _, Pc, wc = ci_update(x, P, z, R, H, None)

        def schur(M: np.ndarray) -> np.ndarray:
            Muo = M[np.ix_(u, o)]
            return M[np.ix_(u, u)] - Muo @ np.linalg.solve(M[np.ix_(o, o)], Muo.T)

        np.testing.assert_allclose(schur(Pc), schur(P) / wc, rtol=1e-6, atol=1e-9)


def test_partial_ci_is_consistent_for_an_independent_measurement() -> None:
    """Monte Carlo: prior error ~ N(0, P), measurement error ~ N(0, R): mean NEES ≤ 8."""
    rng = np.random.default_rng(2)
    H = models.H_VELOCITY
    P = _random_spd(rng, 8)
    R = _random_spd(rng, 4, 0.5)
    Lp, Lr = np.linalg.cholesky(P), np.linalg.cholesky(R)
    nees = []
    for _ in range(2000):
        truth = rng.normal(size=8)
        truth[3] = 0.1 * truth[3]
        x = truth + Lp @ rng.normal(size=8)
        z = H @ truth + Lr @ rng.normal(size=4)
        xn, Pn, _ = ci_update_partial(x, P, z, R, H, None, None)
        e = xn - truth
        nees.append(float(e @ np.linalg.solve(Pn, e)))
    assert np.mean(nees) < 8.0


def _fuser_with_converged_track(ci_partial: bool, handover: bool = True) -> tuple[Fuser, Track]:
    params = FuserParams(ci_partial=ci_partial, ci_partial_handover=handover)
    f = Fuser(1, params, seed=0, team=(1, 2))
    f.max_position_std = 100.0  # no sighting in this test: keep the track
    f.advance(0.0)
    x = np.array([2.0, 1.0, 0.0, 0.5, 0.1, 0.0, 0.0, 0.05])
    P = np.diag([0.01, 0.01, 1e-4, 0.002, 1e-3, 1e-3, 1e-4, 1e-4])
    tr = Track(2, x, P, 1.0)
    f.mixtures[2] = [tr]
    return f, tr


def test_velocity_lists_alone_do_not_erase_a_converged_heading() -> None:
    """20 s of 1 Hz velocity lists, no sighting: P_θθ grows by the turn-rate noise only."""
    out = {}
    for cp in (True, False):
        f, _ = _fuser_with_converged_track(cp)
        nav_x = np.array([0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.05])
        nav_P = np.diag([1e-6] * 4 + [1e-4, 1e-4, 1e-6, 1e-5])
        for k in range(1, 21):
            f.advance(float(k))
            em = navigation_fusion(nav_x, nav_P, 2)
            f._fuse_equivalent(em, FuseReport(True), birth=None)
        # eq. (5.10) may inflate the position beyond the drop limit: lost track
        out[cp] = float(f.mixtures[2][0].P[3, 3]) if 2 in f.mixtures else np.inf
    only_prediction, _ = _fuser_with_converged_track(True)
    only_prediction.advance(20.0)
    grown = float(only_prediction.mixtures[2][0].P[3, 3])
    assert out[True] <= grown
    assert out[False] > 10.0 * out[True]


def test_handover_first_velocity_list_does_not_touch_the_pose_rows() -> None:
    """ci_partial off, ci_partial_handover on: the first list is partial, later ones eq. 5.10."""
    f, tr = _fuser_with_converged_track(False)
    assert not f._velocity_known(tr, 0.0)
    P0 = tr.P[:4, :4].copy()
    nav_x = np.array([0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.05])
    nav_P = np.diag([1e-6] * 4 + [1e-4, 1e-4, 1e-6, 1e-5])
    f._fuse_equivalent(navigation_fusion(nav_x, nav_P, 2), FuseReport(True), birth=None)
    tr = f.mixtures[2][0]
    np.testing.assert_allclose(tr.P[:4, :4], P0, atol=1e-12)
    assert f._velocity_known(tr, 0.0)
    f._fuse_equivalent(navigation_fusion(nav_x, nav_P, 2), FuseReport(True), birth=None)
    assert f.mixtures[2][0].P[3, 3] > P0[3, 3]  # eq. (5.10) scales the heading by 1/ω
    g, _ = _fuser_with_converged_track(False, handover=False)
    g._fuse_equivalent(navigation_fusion(nav_x, nav_P, 2), FuseReport(True), birth=None)
    assert g.mixtures[2][0].P[3, 3] > P0[3, 3]
