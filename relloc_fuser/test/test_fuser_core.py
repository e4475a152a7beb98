"""Unit tests of the fuser's steps (thesis §5.2-5.3), seeded, against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relloc_filters.geometry import pose_compose, pose_inverse, rot_z, track_compose, wrap_angle
from relloc_fuser.core import models
from relloc_fuser.core.equivalent import indirect_fusion, mutual_fusion, navigation_fusion
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.registration import RegPoint, ransac_register
from relloc_fuser.core.tracks import (
    KIND_NAVIGATION,
    Track,
    TrackData,
    TrackList,
    merge,
    prune,
)
from relloc_fuser.core.update import (
    ci_posterior_logdet,
    ci_update,
    ci_weight,
    innovation,
    kalman_update,
    sd_decorrelate,
)


def _spd(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + 0.05 * np.eye(n))


# -- covariance intersection, eq. (5.10) -------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ci_weight_minimises_determinant(seed: int) -> None:
    rng = np.random.default_rng(seed)
    P, R = _spd(rng, 8), _spd(rng, 4, 0.3)
    w = ci_weight(P, R, models.H_POSE)
    grid = np.linspace(0.002, 0.998, 499)
    f = np.array([ci_posterior_logdet(P, R, models.H_POSE, g) for g in grid])
    assert ci_posterior_logdet(P, R, models.H_POSE, w) <= f.min() + 1e-6
    assert abs(w - grid[int(np.argmin(f))]) < 0.005


def test_ci_is_consistent_where_naive_kalman_is_not() -> None:
    """Two estimates of the same 4-D state with strong unknown correlation (ρ = 0.9)."""
    rng = np.random.default_rng(7)
    n = 4
    Pa = np.diag([1.0, 2.0, 0.5, 0.3])
    Pb = np.diag([2.0, 0.5, 1.0, 0.3])
    rho = 0.9
    C = np.block([[Pa, rho * np.sqrt(Pa) @ np.sqrt(Pb)], [rho * np.sqrt(Pb) @ np.sqrt(Pa), Pb]])
    L = np.linalg.cholesky(C)
    H = np.eye(n)
    e_ci, e_kf = [], []
    for _ in range(3000):
        e = L @ rng.normal(size=2 * n)
        xa, zb = e[:n], e[n:]  # truth is 0
        x_ci, P_ci, _ = ci_update(xa, Pa, zb, Pb, H, None, None)
        x_kf, P_kf = kalman_update(xa, Pa, zb, Pb, H, None, None)
        e_ci.append(x_ci @ np.linalg.solve(P_ci, x_ci))
        e_kf.append(x_kf @ np.linalg.solve(P_kf, x_kf))
    # NEES: mean n for a consistent estimator; CI must not exceed it, naive KF does
    assert np.mean(e_ci) < n * 1.05
    assert np.mean(e_kf) > n * 1.3


# -- Kalman / SD ----------------------------------------------------------------------


def test_sd_decorrelation_removes_common_information() -> None:
    """If z carries (x_c, P_c) fused with an independent (z_n, R_n), SD recovers (z_n, R_n)."""
    rng = np.random.default_rng(3)
    Pc, Rn = _spd(rng, 4), _spd(rng, 4, 0.5)
    xc, zn = rng.normal(size=4), rng.normal(size=4)
    Ic, In = np.linalg.inv(Pc), np.linalg.inv(Rn)
    R = np.linalg.inv(Ic + In)
    z = R @ (Ic @ xc + In @ zn)
    out = sd_decorrelate(z, R, xc, Pc)
    assert out is not None
    np.testing.assert_allclose(out[0], zn, atol=1e-8)
    np.testing.assert_allclose(out[1], Rn, atol=1e-8)
    assert sd_decorrelate(xc, Pc, xc, Pc * 0.5) is None  # less information than the common part


def test_innovation_likelihood_matches_closed_form() -> None:
    rng = np.random.default_rng(4)
    P, R = _spd(rng, 8), _spd(rng, 3, 0.1)
    x, z = rng.normal(size=8), rng.normal(size=3)
    inn = innovation(x, P, z, R, models.H_POSITION)
    S = models.H_POSITION @ P @ models.H_POSITION.T + R
    nu = z - x[:3]
    ll = -0.5 * (nu @ np.linalg.solve(S, nu) + np.log(np.linalg.det(2 * np.pi * S)))
    assert inn.log_likelihood == pytest.approx(ll, rel=1e-10)


# -- prediction, eq. (5.5) -------------------------------------------------------------


def test_prediction_mean_matches_closed_form_constant_velocity() -> None:
    """Static observer, target on a circle (v, ω): the exact arc after 1 s."""
    x = np.array([1.0, 2.0, 0.5, 0.3, 0.4, 0.0, 0.1, 0.2, 0.0][:8])
    x = np.array([1.0, 2.0, 0.5, 0.3, 0.4, 0.0, 0.1, 0.2])
    P = np.eye(8) * 1e-3
    Q = models.noise_psd(np.zeros(4), 0.0, 0.0)
    for _ in range(10):
        x, P = models.predict(x, P, np.zeros(4), Q, 0.1)
    v, w, th0 = 0.4, 0.2, 0.3
    exp_xy = np.array([1.0, 2.0]) + v / w * np.array(
        [math.sin(th0 + w) - math.sin(th0), -math.cos(th0 + w) + math.cos(th0)]
    )
    np.testing.assert_allclose(x[:2], exp_xy, atol=1e-7)
    assert x[2] == pytest.approx(0.6)
    assert x[3] == pytest.approx(0.5)


def test_prediction_observer_motion_and_jacobian() -> None:
    rng = np.random.default_rng(5)
    x, u = rng.normal(size=8), rng.normal(size=4)
    F, _ = models.jacobians(x, u)
    Fn = np.zeros((8, 8))
    for k in range(8):
        d = np.zeros(8)
        d[k] = 1e-6
        Fn[:, k] = (models.f_continuous(x + d, u) - models.f_continuous(x - d, u)) / 2e-6
    np.testing.assert_allclose(F, Fn, atol=1e-7)


def test_prediction_covariance_independent_of_step_split() -> None:
    x = np.array([2.0, -1.0, 0.0, 0.7, 0.5, 0.0, 0.0, 0.1])
    P = np.diag([1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2, 1e-3])
    u = np.array([0.3, 0.0, 0.0, -0.1])
    Q = models.noise_psd(np.array([1e-5, 1e-5, 1e-5, 1e-7]), 0.05, 0.01)
    xa, Pa = x, P
    for _ in range(10):
        xa, Pa = models.predict(xa, Pa, u, Q, 0.1)
    xb, Pb = x, P
    for _ in range(40):
        xb, Pb = models.predict(xb, Pb, u, Q, 0.025)
    np.testing.assert_allclose(xa, xb, atol=1e-6)
    np.testing.assert_allclose(Pa, Pb, rtol=0.02, atol=1e-6)


# -- equivalent measurements, eq. (5.8): Jacobians by finite differences -------------------


def _numjac(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    y0 = f(x)
    J = np.zeros((len(y0), len(x)))
    for k in range(len(x)):
        d = np.zeros(len(x))
        d[k] = h
        diff = f(x + d) - f(x - d)
        diff[3] = wrap_angle(diff[3])
        J[:, k] = diff / (2 * h)
    return J


def test_mutual_equivalent_measurement_covariance() -> None:
    rng = np.random.default_rng(8)
    x_il = np.concatenate([rng.normal(size=3) * 3, [0.8], rng.normal(size=4)])
    P_il = _spd(rng, 8, 0.01)
    em = mutual_fusion(x_il, P_il, sender=2)
    np.testing.assert_allclose(em.z, pose_inverse(x_il[:4]))
    J = _numjac(lambda g: pose_inverse(g[:4]), x_il)
    np.testing.assert_allclose(em.R, J @ P_il @ J.T, atol=1e-8)


def test_indirect_equivalent_measurement_covariance() -> None:
    rng = np.random.default_rng(9)
    x_li = np.concatenate([rng.normal(size=3) * 3, [1.1], rng.normal(size=4)])
    x_ij = np.concatenate([rng.normal(size=3) * 3, [-2.0], rng.normal(size=4)])
    P_li, P_ij = _spd(rng, 8, 0.01), _spd(rng, 8, 0.01)
    em = indirect_fusion(x_li, P_li, x_ij, P_ij, target=3, sender=2)
    np.testing.assert_allclose(em.z, track_compose(x_li, x_ij)[:4])
    J1 = _numjac(lambda a: track_compose(a, x_ij)[:4], x_li)
    J2 = _numjac(lambda b: track_compose(x_li, b)[:4], x_ij)
    np.testing.assert_allclose(em.R, J1 @ P_li @ J1.T + J2 @ P_ij @ J2.T, atol=1e-8)
    # and Monte Carlo agrees to first order for small covariance
    L1, L2 = np.linalg.cholesky(P_li * 1e-2), np.linalg.cholesky(P_ij * 1e-2)
    zs = []
    for _ in range(4000):
        a = x_li + L1 @ rng.normal(size=8)
        b = x_ij + L2 @ rng.normal(size=8)
        d = track_compose(a, b)[:4] - em.z
        d[3] = wrap_angle(d[3])
        zs.append(d)
    C = np.cov(np.array(zs).T)
    np.testing.assert_allclose(C, em.R * 1e-2, atol=0.1 * np.abs(em.R * 1e-2).max())


def test_navigation_equivalent_measurement_is_velocity_rows() -> None:
    x = np.arange(8.0)
    P = np.diag(np.arange(1.0, 9.0))
    em = navigation_fusion(x, P, sender=4)
    np.testing.assert_allclose(em.z, x[4:])
    np.testing.assert_allclose(em.R, np.diag([5.0, 6.0, 7.0, 8.0]))


# -- pruning, §5.3.4 ---------------------------------------------------------------------


def test_prune_kills_merges_and_normalises() -> None:
    P = np.eye(8) * 0.01
    a = Track(2, np.r_[1.0, 0, 0, 0.1, 0, 0, 0, 0], P, 0.6)
    b = Track(2, np.r_[1.02, 0, 0, 0.12, 0, 0, 0, 0], P, 0.3)  # close to a: merged
    c = Track(2, np.r_[3.0, 1, 0, 2.0, 0, 0, 0, 0], P, 0.0995)  # far: kept
    d = Track(2, np.r_[-3.0, 1, 0, 2.0, 0, 0, 0, 0], P, 0.0005)  # below P_K: killed
    out = prune([a, b, c, d], p_k=0.001, merge_distance2=1.0, max_components=8)
    assert len(out) == 2
    assert sum(t.w for t in out) == pytest.approx(1.0)
    m = out[0]
    assert m.w == pytest.approx(0.9 / 0.9995)
    assert m.x[0] == pytest.approx((0.6 * 1.0 + 0.3 * 1.02) / 0.9)
    # merged covariance = mean covariance + spread of the means
    spread = 0.6 * 0.3 / 0.81 * 0.02**2
    assert m.P[0, 0] == pytest.approx(0.01 + spread)


def test_merge_heading_across_pi() -> None:
    P = np.eye(8) * 0.01
    a = Track(2, np.r_[0, 0, 0, math.pi - 0.05, 0, 0, 0, 0], P, 0.5)
    b = Track(2, np.r_[0, 0, 0, -math.pi + 0.05, 0, 0, 0, 0], P, 0.5)
    m = merge([a, b])
    assert abs(wrap_angle(m.x[3] - math.pi)) < 1e-9


# -- correction and weight rules 5.6/5.7 -----------------------------------------------------


def test_weight_rules_and_birth() -> None:
    p = FuserParams(merge_distance2=0.01)
    f = Fuser(1, p, seed=0)
    f.advance(0.0)
    R = np.eye(3) * 1e-4
    f.correct(0.0, [Measurement(2, np.array([2.0, 0.0, 0.0]), R)])
    assert len(f.mixtures[2]) == 1 and f.mixtures[2][0].w == pytest.approx(1.0)
    # a second hypothesis far away, weight 0.5/0.5
    t2 = f.mixtures[2][0].copy()
    t2.x[:3] = [0.0, 3.0, 0.0]
    f.mixtures[2][0].w = 0.5
    t2.w = 0.5
    f.mixtures[2].append(t2)
    z = np.array([2.001, 0.0, 0.0])
    a = f.mixtures[2][0]
    inn = innovation(a.x, a.P, z, R, models.H_POSITION)
    f.correct(0.0, [Measurement(2, z, R)])
    w_in = 0.5 * p.p_d * math.exp(inn.log_likelihood) / p.clutter_density  # eq. 5.7
    w_out = 0.5 * (1 - p.p_d * p.p_g)  # eq. 5.6
    ws = sorted((t.w for t in f.mixtures[2]), reverse=True)
    if len(ws) == 1:  # the out-of-gate one fell below P_K
        assert w_out / (w_in + w_out) < p.p_k
    else:
        assert ws[1] / ws[0] == pytest.approx(w_out / w_in, rel=1e-6)
    # an unabsorbed measurement of a new scan gives birth with P_B * max w (the weights
    # before the scan), random heading, uniform-like variance
    w_before = max(t.w for t in f.mixtures[2])
    f.correct(0.1, [Measurement(2, np.array([-4.0, -4.0, 0.0]), R)])
    born = [t for t in f.mixtures[2] if t.x[0] < -3.0]
    assert len(born) == 1
    assert born[0].P[3, 3] == pytest.approx(math.pi**2 / 3)
    kept = [t for t in f.mixtures[2] if t is not born[0]]
    w_kept = sum(t.w for t in kept)  # all missed in this scan: (1 - P_D P_G) each
    assert born[0].w / w_kept == pytest.approx(p.p_b * w_before / (1 - p.p_d * p.p_g), rel=1e-6)


@pytest.mark.parametrize("clutter_first", [False, True])
def test_clutter_fix_in_the_same_scan_as_the_true_fix_is_not_born_heavy(
    clutter_first: bool,
) -> None:
    """Fixes of one target with one stamp are one scan (§5.3.3), whether they come in
    one call or one call each (the sensor publishes each fix as its own message).

    Demo (robot 2, t = 2.46 s): the true fix of robot 1 at 4 m and a clutter fix
    attributed to robot 1 at 8 m in the same slot. Processed as two scans the clutter
    took the miss factor off the confirmed track and was born with 83 % of the weight,
    then published 2.8 m off. As one scan its birth weight is P_B / (P_D N / λ): pruned.
    """
    R = np.eye(3) * 1e-4
    true_z, clutter_z = np.array([4.0, 0.0, 0.0]), np.array([-3.0, -6.0, -4.5])
    results = []
    for split in (False, True):
        f = Fuser(1, seed=0)
        f.advance(0.0)
        f.correct(0.0, [Measurement(2, true_z, R)])
        f.correct(0.3, [Measurement(2, true_z + 0.002, R)])
        ms = [Measurement(2, true_z + 0.001, R), Measurement(2, clutter_z, R)]
        if clutter_first:
            ms.reverse()
        if split:
            for m in ms:
                f.correct(0.6, [m])
        else:
            f.correct(0.6, ms)
        results.append(f.mixtures[2])
    for mix in results:
        assert len(mix) == 1, [(t.x[:3], t.w) for t in mix]
        assert np.linalg.norm(mix[0].x[:3] - true_z) < 0.01
    # a clutter fix in a later scan is a hypothesis again (P_B * max w)
    f.correct(0.9, [Measurement(2, clutter_z, R)])
    assert len(f.mixtures[2]) == 2


def test_fuser_rejects_bad_inputs_and_peer_lists() -> None:
    f = Fuser(1, seed=0)
    f.odometry(1.0, np.zeros(3), 0.0)
    assert not f.odometry(0.5, np.zeros(3), 0.0)
    assert not f.odometry(1.1, np.array([np.nan, 0, 0]), 0.0)
    f.correct(1.2, [Measurement(2, np.array([1.0, 0, 0]), -np.eye(3))])
    assert f.rejected["odom_stale"] == 1 and f.rejected["odom_nan"] == 1
    assert f.rejected["measurement_invalid"] == 1 and 2 not in f.mixtures
    g = Fuser(2, seed=1)
    g.advance(1.2)
    lst = g.track_list()
    assert f.fuse(lst).accepted
    assert f.fuse(lst).reason == "out_of_order"  # replay
    own = f.track_list()
    assert f.fuse(own).reason == "own"
    bad = TrackList(2, 99, 1.2, (TrackData(3, 0, 0.5, (0.0,) * 8, (0.0,) * 64, False),))
    assert f.fuse(bad).reason == "bad_covariance"
    g.advance(10.0)
    f.advance(10.0)
    old = TrackList(2, 200, 5.0, lst.tracks)
    assert f.fuse(old).reason == "stale"
    # a restarted peer: sequence starts again at 1 but with a newer stamp
    h = Fuser(2, seed=2)
    h.advance(10.0)
    assert f.fuse(h.track_list()).accepted
    assert f.rejected["peer_restarted"] == 1


def test_track_list_roundtrip() -> None:
    f = Fuser(3, seed=0)
    f.correct(0.5, [Measurement(1, np.array([1.0, 2.0, 0.1]), np.eye(3) * 1e-3)])
    # born from one fix: tentative, not sent (it may be clutter; a receiver registers on it)
    assert f.track_list().robot_tracks() == []
    f.correct(0.6, [Measurement(1, np.array([1.0, 2.0, 0.1]), np.eye(3) * 1e-3)])
    lst = f.track_list()
    again = TrackList.from_dict(lst.to_dict())
    assert again == lst
    assert lst.validate() is None
    nav = lst.navigation_track()
    assert nav is not None and nav.kind == KIND_NAVIGATION and nav.robot_id == 3
    assert len(lst.robot_tracks()) == 1


# -- global registration, Algorithm 1 --------------------------------------------------------


def test_ransac_recovers_transform_with_outliers() -> None:
    rng = np.random.default_rng(11)
    g = np.array([2.0, -1.0, 0.3, 2.2])  # pose of {I} in {L}
    R = rot_z(g[3])
    C = np.eye(3) * 1e-4
    pts_i = {r: rng.uniform(-5, 5, 3) * [1, 1, 0.2] for r in range(3, 9)}
    local = [RegPoint(1, np.zeros(3), C * 1e-4, -1), RegPoint(2, g[:3], C, 0)]
    comm = [RegPoint(2, np.zeros(3), C * 1e-4, -1), RegPoint(1, pose_inverse(g)[:3], C, 0)]
    for k, (r, p) in enumerate(pts_i.items()):
        comm.append(RegPoint(r, p, C, k + 1))
        p_l = g[:3] + R @ p + rng.normal(0, 0.005, 3)
        if r in (5, 7):  # outliers: the local robot's hypothesis is elsewhere
            p_l = p_l + np.array([1.5, -2.0, 0.0])
        local.append(RegPoint(r, p_l, C, k + 1))
        if r == 6:  # plus a second (wrong) local hypothesis for robot 6
            local.append(RegPoint(r, p_l + np.array([-3.0, 1.0, 0.0]), C, 50))
    sols = ransac_register(local, comm, rng, max_iterations=200)
    assert sols
    best = sols[0]
    np.testing.assert_allclose(best.pose[:3], g[:3], atol=0.03)
    assert abs(wrap_angle(best.pose[3] - g[3])) < 0.01
    assert best.inlier_robots == frozenset({1, 2, 3, 4, 6, 8})
    assert np.all(np.linalg.eigvalsh(best.P) > 0)


def test_ransac_two_robots_mutual_only() -> None:
    g = np.array([3.0, 1.0, 0.0, -1.0])
    C = np.eye(3) * 1e-4
    local = [RegPoint(1, np.zeros(3), C, -1), RegPoint(2, g[:3], C, 0)]
    comm = [RegPoint(2, np.zeros(3), C, -1), RegPoint(1, pose_inverse(g)[:3], C, 0)]
    sols = ransac_register(local, comm, np.random.default_rng(0))
    assert len(sols) == 1
    np.testing.assert_allclose(sols[0].pose, g, atol=1e-9)


def test_registration_initialises_heading_through_fusion() -> None:
    """Two stationary robots: local-only heading is unobservable; one exchange fixes it."""
    g12 = np.array([3.0, 1.0, 0.0, 2.5])  # robot 2 in robot 1's frame
    g21 = pose_inverse(g12)
    rng = np.random.default_rng(0)
    f1, f2 = Fuser(1, seed=1), Fuser(2, seed=2)
    R = np.eye(3) * 1e-4
    for k in range(20):
        t = 0.1 * k
        for f, g in ((f1, g12), (f2, g21)):
            f.odometry(t, np.zeros(3), 0.0)
            f.correct(t, [Measurement(3 - f.id, g[:3] + rng.normal(0, 0.01, 3), R)])
    assert f1.mixtures[2][0].heading_var > 0.1  # not initialized: unobservable locally
    rep = f1.fuse(f2.track_list())
    assert rep.registered
    e = f1.estimates()[2]
    assert e.heading_initialized
    assert abs(wrap_angle(e.x[3] - g12[3])) < 3.0 * math.sqrt(e.P[3, 3])
    assert abs(wrap_angle(e.x[3] - g12[3])) < 0.02


def test_registration_hysteresis_keeps_converged_headings() -> None:
    """§5.3.5 trigger with hysteresis (Fuser._registered): once a track's heading variance
    fell below heading_init_var it is not re-registered while it stays below
    trust_heading_var, although the prediction lifts it above heading_init_var between
    1 Hz exchanges; above trust_heading_var it is registered again."""
    g12 = np.array([3.0, 1.0, 0.0, 2.5])
    g21 = pose_inverse(g12)
    rng = np.random.default_rng(3)
    f1, f2 = Fuser(1, seed=1), Fuser(2, seed=2)
    R = np.eye(3) * 1e-4
    registered, var_at_fuse = [], []
    for k in range(100):
        t = 0.1 * k
        for f, g in ((f1, g12), (f2, g21)):
            f.odometry(t, np.zeros(3), 0.0)
            f.correct(t, [Measurement(3 - f.id, g[:3] + rng.normal(0, 0.01, 3), R)])
        if k % 10 == 9:
            lst2, lst1 = f2.track_list(t), f1.track_list(t)
            var_at_fuse.append(f1.mixtures[2][0].heading_var)
            registered.append(f1.fuse(lst2).registered)
            f2.fuse(lst1)
    p = f1.params
    assert any(registered[:2]) and not any(registered[3:])
    # the situation of the soak: above the thesis threshold at every exchange
    assert min(var_at_fuse[3:]) > p.heading_init_var
    assert max(var_at_fuse[3:]) < p.trust_heading_var
    e = f1.estimates()[2]
    assert abs(wrap_angle(e.x[3] - g12[3])) < 0.03
    # a lost heading (variance above trust_heading_var) is registered again
    tr = f1.mixtures[2][0]
    tr.P[3, 3] = 2.0 * p.trust_heading_var
    tr.x[3] = wrap_angle(g12[3] + 1.0)
    f2.odometry(10.0, np.zeros(3), 0.0)
    rep = f1.fuse(f2.track_list(10.0))
    assert rep.registered
    assert abs(wrap_angle(f1.estimates()[2].x[3] - g12[3])) < 0.05


def test_register_platform_equivalent_measurement() -> None:
    """z_eq^{l,i} = ⊖x^{l*,l} ⊕ x^{l*,i*} ⊕ x^{i*,i} equals the true pose of i in l."""
    g_ll = np.array([1.0, 2.0, 0.0, 0.4])  # l in {L*}
    g_li = np.array([2.0, -1.0, 0.1, -0.7])  # i in {L}
    g_ii = np.array([-0.5, 0.3, 0.0, 1.9])  # i in {I*}
    g_lsis = pose_compose(pose_compose(g_ll, g_li), pose_inverse(g_ii))
    z = pose_compose(pose_compose(pose_inverse(g_ll), g_lsis), g_ii)
    np.testing.assert_allclose(z, g_li, atol=1e-12)


@pytest.mark.parametrize("update", ["ekf", "iekf"])
def test_local_update_variants_converge(update: str) -> None:
    """§5.1's note: the IEKF correction can replace the EKF one; both track a moving robot."""
    from relloc_fuser.synthetic import RobotSpec, Scenario, oscillating, run

    robots = [
        RobotSpec(1, (0.0, 0.0, 0.0, 0.0), oscillating(0.3, 0.3, 12.0)),
        RobotSpec(2, (3.0, 1.0, 0.0, 2.0), oscillating(0.25, 0.25, 9.0)),
    ]
    res = run(
        Scenario(robots, t_end=12.0, broadcast_start=0.5),
        seed=4,
        params=FuserParams(local_update=update),
        record_all=False,
    )
    late = [s for s in res.samples if s.t >= 6.0]
    assert max(np.linalg.norm(s.err[:2]) for s in late) < 0.05
    assert max(abs(s.err[3]) for s in late) < 0.05


def test_iekf_and_ekf_updates_agree_for_small_heading_uncertainty() -> None:
    from relloc_filters.core.relpose.iekf import Iekf25

    x = np.array([2.0, 1.0, 0.2, 0.7, 0.3, 0.0, 0.0, 0.1])
    P = np.diag([1e-2, 1e-2, 1e-2, 1e-6, 1e-3, 1e-3, 1e-3, 1e-4])
    z, R = np.array([2.05, 0.98, 0.21]), np.eye(3) * 1e-4
    xe, Pe = kalman_update(x, P, z, R, models.H_POSITION)
    f = Iekf25(0.0, x, P)
    f.update_position(0.0, z, R)
    np.testing.assert_allclose(f.state()[:4], xe[:4], atol=2e-4)
    np.testing.assert_allclose(f.covariance()[:3, :3], Pe[:3, :3], atol=1e-6)


def test_anonymous_rejects_invalid_detections() -> None:
    f = Fuser(1, seed=0, team=(2, 3))
    bad = Measurement(0, np.array([np.nan, 0.0, 0.0]), np.eye(3) * 1e-4)
    good = Measurement(0, np.array([2.0, 0.0, 0.0]), np.eye(3) * 1e-4)
    f.correct_anonymous(0.0, [bad, good])
    assert f.rejected["measurement_invalid"] == 1
    assert set(f.mixtures) == {2, 3}  # rule 6: one track per team member for the good one
    assert all(np.all(np.isfinite(t.x)) for m in f.mixtures.values() for t in m)


def test_a_tentative_birth_is_not_published_over_a_confirmed_track() -> None:
    """A clutter fix attributed to robot 2 in a slot where its true fix was missed is
    born heavier than the confirmed track (P_B against 1 - P_D P_G, §5.3.1/eq. 5.6);
    the estimate stays on the confirmed track until the newcomer is seen again."""
    R = np.eye(3) * 1e-4
    true_z, clutter_z = np.array([4.0, 0.0, 0.0]), np.array([-3.0, -6.0, -4.5])
    f = Fuser(1, seed=0)
    f.advance(0.0)
    f.correct(0.0, [Measurement(2, true_z, R)])
    assert 2 not in f.estimates()  # one fix, maybe clutter: not yet published
    f.correct(0.3, [Measurement(2, true_z, R)])
    assert f.estimates()[2].x[0] == pytest.approx(4.0, abs=0.01)
    f.correct(0.6, [Measurement(2, clutter_z, R)])  # true fix missed, clutter instead
    mix = f.mixtures[2]
    assert len(mix) == 2 and max(mix, key=lambda t: t.w).x[0] < 0.0  # heavier newcomer
    assert np.linalg.norm(f.estimates()[2].x[:3] - true_z) < 0.05
    # seen again in a later scan, it is confirmed and may win
    f.correct(0.9, [Measurement(2, clutter_z, R)])
    assert f.estimates()[2].x[0] < 0.0


def test_a_late_fix_is_applied_at_its_own_stamp() -> None:
    """An identified fix that arrives after odometry stamped 0.2 s later (a loaded
    computer) updates the track as the fix at its stamp would (out-of-sequence update,
    Fuser._late_model). Robot 2 moves at 0.8 m/s: applied as a fix of its position
    now (what fuser_node did), the fix is 16 cm off a track known to 2 cm, falls out
    of the gate, counts as a miss and starts a clutter-like component."""
    rng = np.random.default_rng(3)
    R = np.eye(3) * 1e-4
    v = np.array([0.0, 0.8, 0.0])  # robot 2's velocity in robot 1's (static) frame

    def truth(t: float) -> np.ndarray:
        return np.array([3.0, -4.0, 0.0]) + v * t

    fixes = [(0.1 * k, truth(0.1 * k) + rng.normal(0.0, 0.01, 3)) for k in range(101)]
    # velocity learned from the fixes themselves (no consider states) so that the
    # track knows where robot 2 goes
    params = FuserParams(consider_heading=False)
    in_order, late, clamped = (Fuser(1, params, seed=0) for _ in range(3))
    for t, z in fixes[:-1]:  # 10 s at 10 Hz
        for f in (in_order, late, clamped):
            f.odometry(t, np.zeros(3), 0.0)
            f.correct(t, [Measurement(2, z, R)])
    t_fix, z = fixes[-1]
    t_now = t_fix + 0.2
    in_order.odometry(t_fix, np.zeros(3), 0.0)
    in_order.correct(t_fix, [Measurement(2, z, R)])
    in_order.odometry(t_now, np.zeros(3), 0.0)
    late.odometry(t_now, np.zeros(3), 0.0)  # odometry first, then the fix of t_fix
    assert late.correct(t_fix, [Measurement(2, z, R)])
    assert late.rejected["measurement_late"] == 1
    clamped.odometry(t_now, np.zeros(3), 0.0)
    clamped.correct(t_now, [Measurement(2, z, R)])
    assert len(in_order.mixtures[2]) == len(late.mixtures[2]) == 1
    assert len(clamped.mixtures[2]) == 2  # gated out: a miss and a birth
    e_in, e_late = in_order.estimates()[2], late.estimates()[2]
    sd = np.sqrt(np.diag(e_in.P)[:3])
    assert np.all(np.abs(e_late.x[:3] - e_in.x[:3]) < 0.2 * sd)
    for e in (e_in, e_late):
        err = e.x[:3] - truth(t_now)
        assert float(err @ np.linalg.solve(e.P[:3, :3], err)) < 16.3  # χ²_3, 0.999
    # beyond max_list_age it is refused
    assert not late.correct(t_now - 3.0, [Measurement(2, z, R)])
    assert late.rejected["measurement_stale"] == 1
