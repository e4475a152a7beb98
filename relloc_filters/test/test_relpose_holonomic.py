"""Per-target motion model of RelPoseTracker: a holonomic target (MAV) with communicated
velocity (thesis Table 3.3, S1-Star) gets no v_iy = 0 and a velocity-based initialisation."""

from __future__ import annotations

import math

import numpy as np

from relloc_filters.core.relpose.buffer import TimeOrderedFilter
from relloc_filters.core.relpose.scenarios import generate_case
from relloc_filters.core.relpose.tracker import RelPoseTracker, TrackerConfig
from relloc_filters.geometry import cartesian_to_polar, wrap_angle


def _sideways(t: float) -> tuple[np.ndarray, float]:
    """A multirotor flying forwards and sideways while it yaws (v_iy = 0.3 m/s)."""
    return np.array([0.4, 0.3, 0.05 * math.cos(0.3 * t)]), 0.15


def _run(cfg: TrackerConfig, velocities: bool, t_end: float = 20.0, seed: int = 3):
    data = generate_case(0, t_end, target=_sideways, target_start=(3.0, -1.0, 1.0, 2.0))
    rng = np.random.default_rng(seed)
    tr = RelPoseTracker(cfg)
    nees, err = [], []
    for k, t in enumerate(data.t):
        tr.on_odom(t, data.u[k, :3], np.array([0.0, 0.0, data.u[k, 3]]))
        if velocities:
            v = data.x[k, 4:7] + rng.normal(0.0, 0.01, 3)
            w = float(data.x[k, 7]) + rng.normal(0.0, 0.001)
            tr.on_target_velocity(t, 3, v, w, 1e-4 * np.eye(3), 1e-6)
        y = data.x[k, :3] + rng.normal(0.0, 0.01, 3)
        tr.on_range_bearing(t, 3, *cartesian_to_polar(y), 1e-4, 4e-6, 4e-6)
        if 3 in tr.tracks and t > 0.5 * t_end:
            (e,) = tr.estimates(t)
            d = e.x - data.x[k]
            d[3] = wrap_angle(d[3])
            nees.append(float(d @ np.linalg.solve(e.P, d)))
            err.append(d)
    return tr, data, np.array(nees), np.array(err)


def test_holonomic_target_with_velocity_converges_and_is_consistent():
    cfg = TrackerConfig(holonomic_target_ids=(3,))
    tr, _, nees, err = _run(cfg, velocities=True)
    assert tr.accepted["velocity_initialisations"] == 1
    assert tr.accepted["lemma3_initialisations"] == 0
    (e,) = tr.estimates()
    assert e.report.configuration == "S1-Star" and e.report.observable
    # heading and position after convergence, transverse velocity kept
    assert np.sqrt(np.mean(err[:, 3] ** 2)) < 0.03
    assert np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1))) < 0.05
    assert abs(e.x[5] - 0.3) < 0.03
    # ANEES of the 8-D state over the second half: within a factor 2 of the dof
    assert 2.0 < float(np.mean(nees)) < 16.0, float(np.mean(nees))


def test_nonholonomic_constraint_is_not_applied_to_a_holonomic_id(monkeypatch):
    calls: list[float] = []
    orig = TimeOrderedFilter.add_nonholonomic

    def spy(self: TimeOrderedFilter, t: float, var: float) -> bool:
        calls.append(t)
        return orig(self, t, var)

    monkeypatch.setattr(TimeOrderedFilter, "add_nonholonomic", spy)
    tr, _, _, _ = _run(TrackerConfig(holonomic_target_ids=(3,)), velocities=True)
    assert calls == []
    assert tr.cfg.nonholonomic_for(2) and not tr.cfg.nonholonomic_for(3)
    # the same target treated as a differential drive (the old behaviour): v_iy = 0 with
    # every fix and, without communicated velocity, a heading off by atan(0.3/0.4)
    _, _, nees, err = _run(TrackerConfig(), velocities=False)
    assert len(calls) > 300
    assert np.sqrt(np.mean(err[:, 3] ** 2)) > 0.3
    assert np.mean(np.abs(err[:, 5])) > 0.25
    assert float(np.mean(nees)) > 100.0


def test_holonomic_target_without_velocity_is_s2_unobservable_and_thesis_initialised():
    tr, _, _, _ = _run(TrackerConfig(holonomic_target_ids=(3,)), velocities=False, t_end=4.0)
    (e,) = tr.estimates()
    assert e.report.configuration == "S2-Star" and not e.report.observable
    assert "transverse velocity unconstrained" in e.report.reasons[0]
    assert tr.accepted["lemma3_initialisations"] == tr.accepted["velocity_initialisations"] == 0
    # default config: the constraint holds and S2-Star is observable (Lemma 3)
    tr2, _, _, _ = _run(TrackerConfig(), velocities=False, t_end=4.0)
    (e2,) = tr2.estimates()
    assert e2.report.configuration == "S2-Star" and e2.report.observable


def test_velocities_before_the_first_fix_are_held_only_for_holonomic_ids():
    tr = RelPoseTracker(TrackerConfig(holonomic_target_ids=(0, 3)))
    assert tr.cfg.holonomic_target_ids == (3,)  # [0] = none, as the node's parameter
    assert tr.on_target_velocity(0.0, 3, [0.4, 0.3, 0.0], 0.1, 1e-4 * np.eye(3), 1e-6)
    assert not tr.on_target_velocity(0.0, 2, [0.4, 0.3, 0.0], 0.1, 1e-4 * np.eye(3), 1e-6)
    c = tr.counters()
    assert c["accepted_target_velocity_held"] == 1
    assert c["rejected_target_velocity_unknown_target"] == 1


def test_body_frame_velocity_is_levelled_with_the_target_attitude():
    from relloc_filters.geometry import quat_wxyz_from_rpy, quat_wxyz_to_rotmat

    tr = RelPoseTracker(TrackerConfig(holonomic_target_ids=(3,)))
    q = quat_wxyz_from_rpy(0.1, -0.2, 0.7)
    L = quat_wxyz_to_rotmat(quat_wxyz_from_rpy(0.1, -0.2, 0.0))
    v_level = np.array([0.4, 0.3, 0.1])
    v_body = L.T @ v_level
    assert tr.on_target_velocity(
        0.0, 3, v_body, 0.0, 1e-4 * np.eye(3), 1e-6, q_wxyz=q, w_body=L.T @ [0, 0, 0.2]
    )
    _, v, w, _ = tr._v_hist[3][-1]
    np.testing.assert_allclose(v, v_level, atol=1e-12)
    assert abs(w - 0.2) < 1e-12
    assert not tr.on_target_velocity(
        0.1, 3, v_body, 0.0, 1e-4 * np.eye(3), 1e-6, q_wxyz=[0.0, 0.0, 0.0, 0.0]
    )
