"""Neighbours in a shared navigation frame (relloc_fuser.core.shared_frame, issue 14).

Monte Carlo over static robots whose self-localization errors are constant
during a run (the hardest case for the Gauss-Markov model: fully correlated
in time), with the covariances the self-localization reports: the refined
composition must be consistent, never worse than the composition alone, and
better where sightings arrive; a self-pose that is wrong beyond its
covariance must be detected (inflation) and the output must follow the
sightings.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.shared_frame import SharedFrame, SharedFrameParams, compose_planar
from relloc_fuser.core.tracks import KIND_NAVIGATION, Track

P_SELF = np.diag([0.05**2, 0.05**2, 0.05**2])  # [m², m², rad²] reported by self-localization
R_SIGHT = np.diag([0.05**2, 0.05**2, 1e-4])  # [m²] robot-to-robot sighting


def _nav(robot: int, g: np.ndarray, P3: np.ndarray) -> Track:
    x = np.zeros(8)
    x[[0, 1, 3]] = g
    P = 1e-6 * np.eye(8)
    P[np.ix_([0, 1, 3], [0, 1, 3])] = P3
    return Track(robot, x, P, 1.0, KIND_NAVIGATION)


def _run(rng: np.random.Generator, sight_until: float, bias_theta: float = 0.0) -> list:
    gl_true = np.array([0.0, 0.0, 0.3])
    gi_true = np.array([3.0, 1.0, -0.5])
    el = rng.multivariate_normal(np.zeros(3), P_SELF)
    ei = rng.multivariate_normal(np.zeros(3), P_SELF)
    el[2] += bias_theta
    nav_l = _nav(1, gl_true + el, P_SELF)
    nav_i = _nav(2, gi_true + ei, P_SELF)
    sh = SharedFrame(SharedFrameParams(correlation_time=1e6))
    sh.frame = "map"
    truth, _ = compose_planar(gl_true, gi_true)
    composed, _ = compose_planar(gl_true + el, gi_true + ei)
    e_comp = composed - truth
    out = []
    for k in range(20):
        t = float(k)
        sh.receive(2, nav_i, t)
        if t < sight_until:
            z = np.zeros(3)
            z[:2] = truth[:2] + rng.multivariate_normal(np.zeros(2), R_SIGHT[:2, :2])
            sh.sighting(nav_l, 2, z, R_SIGHT, t)
        est = sh.estimate(nav_l, 2, t)
        assert est is not None
        x, P = est
        e = x[[0, 1, 3]] - truth
        out.append((e, P[np.ix_([0, 1, 3], [0, 1, 3])], sh.counters["inflated"], e_comp))
    return out


def test_without_sightings_output_is_the_composition():
    rng = np.random.default_rng(1)
    for e, P, _, e_comp in _run(rng, sight_until=-1.0):
        assert np.allclose(e, e_comp)
        J = compose_planar(np.array([0.0, 0.0, 0.3]), np.array([3.0, 1.0, -0.5]))[1]
        # (the Jacobian at the estimated poses differs by the 5 cm / 0.05 rad errors)
        assert np.allclose(P, J @ np.kron(np.eye(2), P_SELF) @ J.T, rtol=0.1, atol=1e-3)


def test_refined_is_consistent_and_better_than_composed():
    rng = np.random.default_rng(2)
    n_runs = 300
    nees, err2, err2_comp = [], [], []
    for _ in range(n_runs):
        res = _run(rng, sight_until=10.0)
        e, P, _, e_comp = res[9]  # after 10 sightings
        nees.append(float(e @ np.linalg.solve(P, e)))
        err2.append(float(e[:2] @ e[:2]))
        err2_comp.append(float(e_comp[:2] @ e_comp[:2]))
    anees = float(np.mean(nees))
    lo, hi = chi2.ppf([0.005, 0.995], 3 * n_runs) / n_runs
    assert lo <= anees <= hi, anees
    # the observer's heading error (0.05 rad at 3.2 m) dominates the composed position
    # error; ten 5 cm sightings remove most of it
    assert np.sqrt(np.mean(err2)) < 0.7 * np.sqrt(np.mean(err2_comp))


def test_wrong_self_pose_is_inflated_not_passed_on():
    rng = np.random.default_rng(3)
    res = _run(rng, sight_until=20.0, bias_theta=0.5)  # heading 10 σ off
    e, P, inflated, _ = res[-1]
    assert inflated >= 1
    assert float(np.hypot(e[0], e[1])) < 0.3  # the composed error is ≈ 1.6 m
    assert float(e @ np.linalg.solve(P, e)) < chi2.ppf(0.999, 3)


def test_fuser_uses_shared_frame_from_lists():
    """Two fusers localized in "map": lists carry the frame, the estimate is the composition."""
    f1, f2 = Fuser(1), Fuser(2)
    f1.await_navigation_pose = f2.await_navigation_pose = True
    assert f1.track_list(0.0).navigation_track() is None  # not localized yet
    g1, g2 = np.array([0.0, 0.0, 0.0]), np.array([2.0, 0.0, np.pi / 2])
    for t in np.arange(0.1, 3.0, 0.1):
        for f, g in ((f1, g1), (f2, g2)):
            f.odometry(t, np.zeros(3), 0.0, 1e-4, 1e-4)
            assert f.set_navigation_pose(t, g, P_SELF, "map")
        if abs(t - round(t)) < 1e-6:
            l1, l2 = f1.track_list(t), f2.track_list(t)
            assert l1.navigation_frame == "map" and l1.navigation_track() is not None
            f1.fuse(l2)
            f2.fuse(l1)
    f1.correct(2.95, [Measurement(2, np.array([2.0, 0.0, 0.0]), 1e-4 * np.eye(3))])
    est = f1.estimates()[2]
    assert np.allclose(est.x[:2], [2.0, 0.0], atol=0.02)
    assert abs(est.x[3] - np.pi / 2) < 0.02
    assert est.heading_initialized and f1.shared.counters["fused"] == 1
    # f2 leaves the shared frame: f1 forgets the identity register entry
    f2.set_navigation_pose(3.0, g2, P_SELF, "")
    f1.fuse(f2.track_list(3.0))
    assert 2 not in f1.shared.peers and 2 not in f1.register


def _overconfident(rng: np.random.Generator, scale: float, nis_memory: float) -> tuple:
    """Static pair for 300 s whose self-pose errors are `scale` × the reported σ, drawn
    afresh every 10 s (τ); in even 10 s episodes a sighting every second of the first 4,
    odd episodes without sightings. Returns (ANEES of the output in the odd episodes after
    100 s — the composition, as the fuser reports it —, final mean-NIS floor)."""
    gl_true = np.array([0.0, 0.0, 0.3])
    gi_true = np.array([3.0, 1.0, -0.5])
    sh = SharedFrame(SharedFrameParams(correlation_time=10.0, nis_memory=nis_memory))
    sh.frame = "map"
    truth, _ = compose_planar(gl_true, gi_true)
    nees = []
    for k in range(300):
        t = float(k)
        if k % 10 == 0:
            el = scale * rng.multivariate_normal(np.zeros(3), P_SELF)
            ei = scale * rng.multivariate_normal(np.zeros(3), P_SELF)
            nav_l = _nav(1, gl_true + el, P_SELF)
            nav_i = _nav(2, gi_true + ei, P_SELF)
        sh.receive(2, nav_i, t)
        if (k // 10) % 2 == 0 and k % 10 < 4:
            z = np.zeros(3)
            z[:2] = truth[:2] + rng.multivariate_normal(np.zeros(2), R_SIGHT[:2, :2])
            sh.sighting(nav_l, 2, z, R_SIGHT, t)
        elif (k // 10) % 2 == 1 and k >= 100:
            est = sh.estimate(nav_l, 2, t)
            assert est is not None
            x, P = est
            e = x[[0, 1, 3]] - truth
            nees.append(float(e @ np.linalg.solve(P[np.ix_([0, 1, 3], [0, 1, 3])], e)))
    return float(np.mean(nees)), sh.nis_factor(sh.peers[2])


def test_overconfident_self_poses_are_inflated_by_the_nis_floor():
    """Self-poses 2.5× worse than reported (the known-map filters on MRCLAM report up to
    1.3-2.5× too small σ): the sightings' mean NIS against the composition raises the
    pair's floor and the output ANEES falls to the 3-dof band; with self-poses as good as
    reported the floor stays near 1 and the output is the same as without it."""
    on, f_on = _overconfident(np.random.default_rng(5), 2.5, 300.0)
    off, _ = _overconfident(np.random.default_rng(5), 2.5, 0.0)
    # measured: off 14.9, on 5.6, floor 3.4 (seeds 6, 7: 9.8 / 3.5 / 3.8, 12.1 / 4.0 / 3.8)
    assert off > 8.0 and f_on > 2.5
    assert on < 0.5 * off and on < 7.0
    good, f_good = _overconfident(np.random.default_rng(6), 1.0, 300.0)
    good_off, _ = _overconfident(np.random.default_rng(6), 1.0, 0.0)
    assert f_good < 1.6 and good == pytest.approx(good_off, rel=0.2)  # measured 1.84 / 1.87
