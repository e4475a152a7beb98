"""Health check of the known-map filter: a pose wrong beyond its covariance is down-weighted."""

from __future__ import annotations

import numpy as np

from relloc_filters.geometry import wrap_angle
from relloc_fuser.selfloc.ekf import LandmarkEKF, SelfLocParams
from relloc_fuser.selfloc.synthetic import make_scenario


def _nees(sigma_bearing_true: float, seed: int) -> tuple[float, float, float]:
    """(mean NEES with the reported P, with the filter's own P, fraction of samples inflated)."""
    sc = make_scenario(seed, duration=40.0, sigma_bearing=sigma_bearing_true)
    p = SelfLocParams(q_v=1e-4, q_omega=1e-4, sigma_range=0.05, sigma_bearing=0.01)
    f = LandmarkEKF(sc.landmarks, p)
    rep, own, inflated = [], [], []
    for t, kind, k in sc.events():
        if kind == 0:
            f.odometry(t, sc.odom_v[k], sc.odom_w[k])
            if k % 25 == 0 and f.initialized and t > 5.0:
                g, P = f.pose()
                e = g - sc.truth[k]
                e[2] = float(wrap_angle(e[2]))
                rep.append(float(e @ np.linalg.solve(P, e)))
                own.append(float(e @ np.linalg.solve(f.P[:3, :3], e)))
                inflated.append(f.health_factor > 1.0)
        else:
            f.sighting(t, int(sc.sight_id[k]), sc.sight_r[k], sc.sight_a[k])
    return float(np.mean(rep)), float(np.mean(own)), float(np.mean(inflated))


def test_healthy_filter_is_not_inflated():
    fractions = [_nees(0.01, seed)[2] for seed in range(3)]
    assert max(fractions) < 0.1


def test_overconfident_filter_is_inflated_towards_consistency():
    for seed in range(3):
        rep, own, frac = _nees(0.04, seed)  # bearings 4x noisier than the filter assumes
        assert frac > 0.5
        assert rep < 0.6 * own
