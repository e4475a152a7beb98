"""RelPoseTracker (the node's core): levelling, validation counters, status, lifetime."""

from __future__ import annotations

import numpy as np
import pytest

from relloc_filters.core.relpose.scenarios import generate_case
from relloc_filters.core.relpose.tracker import (
    STATUS_LOST,
    STATUS_TRACKING,
    STATUS_UNOBSERVABLE,
    RelPoseTracker,
    TrackerConfig,
)
from relloc_filters.geometry import (
    cartesian_to_polar,
    quat_wxyz_from_rpy,
    quat_wxyz_to_rotmat,
)


def _feed(tr, data, t0=0.0, q_wxyz=None, seed=0, until=None):
    rng = np.random.default_rng(seed)
    R_body = np.eye(3) if q_wxyz is None else quat_wxyz_to_rotmat(q_wxyz) @ np.eye(3)
    # body = R_lev^T * level  (the body is tilted, yaw 0)
    for k, t in enumerate(data.t):
        if until is not None and t > until:
            break
        if q_wxyz is not None:
            tr.on_attitude(t0 + t, q_wxyz)
        tr.on_odom(t0 + t, R_body.T @ data.u[k, :3], R_body.T @ np.array([0, 0, data.u[k, 3]]))
        y_body = R_body.T @ (data.x[k, :3] + rng.normal(0.0, 0.02, 3))
        tr.on_range_bearing(t0 + t, 2, *cartesian_to_polar(y_body), 1e-4, 3e-4, 3e-4)


def test_tilted_observer_is_levelled_with_the_attitude():
    data = generate_case(1, 15.0)
    q = quat_wxyz_from_rpy(0.2, -0.15, 0.0)
    tr = RelPoseTracker(TrackerConfig(initial_speed=0.5, initial_speed_variance=0.1))
    _feed(tr, data, q_wxyz=q)
    (e,) = tr.estimates()
    assert tr.attitude_source == "imu/data"
    np.testing.assert_allclose(e.x[:3], data.x[-1, :3], atol=0.05)
    assert abs(e.x[3] - data.x[-1, 3]) < 0.15
    assert e.status == STATUS_TRACKING
    # the same data without the attitude: positions are wrong by the tilt
    tr2 = RelPoseTracker(TrackerConfig(initial_speed=0.5, initial_speed_variance=0.1))
    rng = np.random.default_rng(0)
    Rb = quat_wxyz_to_rotmat(q)
    for k, t in enumerate(data.t):
        tr2.on_odom(t, Rb.T @ data.u[k, :3], Rb.T @ np.array([0, 0, data.u[k, 3]]))
        y = Rb.T @ (data.x[k, :3] + rng.normal(0.0, 0.02, 3))
        tr2.on_range_bearing(t, 2, *cartesian_to_polar(y), 1e-4, 3e-4, 3e-4)
    (e2,) = tr2.estimates()
    assert tr2.attitude_source.startswith("assumed level")
    assert np.linalg.norm(e2.x[:3] - data.x[-1, :3]) > 0.3


def test_invalid_inputs_are_counted_and_never_reach_the_filter():
    data = generate_case(1, 3.0)
    tr = RelPoseTracker()
    _feed(tr, data)
    before = tr.estimates()[0].x.copy()
    t = float(data.t[-1])
    assert not tr.on_range_bearing(t, 2, float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0)
    assert not tr.on_range_bearing(t, 2, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert not tr.on_range_bearing(t, 2, 3.0, 0.0, 0.0, -1e-4, 0.0, 0.0)
    assert not tr.on_range_bearing(t, 0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert not tr.on_range_bearing(t - 2.0, 2, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert not tr.on_attitude(t, [0.0, 0.0, 0.0, 0.0])
    assert not tr.on_odom(t - 1.0, [0.1, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert not tr.on_odom(t + 1.0, [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert not tr.on_target_velocity(t, 2, [1.0, 0.0, 0.0], 0.1, np.eye(3), 0.0)
    assert not tr.on_target_velocity(t, 9, [1.0, 0.0, 0.0], 0.1, np.eye(3), 0.01)
    c = tr.counters()
    for key in (
        "rejected_range_bearing_non_finite",
        "rejected_non_positive_range",
        "rejected_negative_variance",
        "rejected_anonymous_target",
        "rejected_range_bearing_too_old",
        "rejected_attitude_zero_quaternion",
        "rejected_odom_time_backwards",
        "rejected_odom_non_finite",
        "rejected_target_velocity_bad_value",
        "rejected_target_velocity_unknown_target",
    ):
        assert c[key] == 1, key
    np.testing.assert_array_equal(tr.estimates()[0].x, before)


def test_stationary_target_is_reported_unobservable():
    def still(t):
        return np.zeros(3), 0.0

    data = generate_case(0, 6.0, target=still)
    tr = RelPoseTracker()
    _feed(tr, data)
    (e,) = tr.estimates()
    assert e.status == STATUS_UNOBSERVABLE
    assert e.report.configuration == "S2-Star"
    assert any("v_ix = 0" in r for r in e.report.reasons)


def test_lost_after_silence_and_dropped_later():
    data = generate_case(1, 4.0)
    tr = RelPoseTracker(TrackerConfig(lost_after=1.0, drop_after=3.0))
    _feed(tr, data, until=2.0)
    assert tr.estimates(2.5)[0].status != STATUS_LOST
    assert tr.estimates(3.5)[0].status == STATUS_LOST
    assert 2 in tr.tracks
    assert tr.estimates(5.5)[0].status == STATUS_LOST  # reported once more, then dropped
    assert 2 not in tr.tracks and tr.estimates(6.0) == []


def test_communicated_velocity_makes_it_s1():
    data = generate_case(1, 6.0)
    tr = RelPoseTracker(TrackerConfig(nonholonomic=False))
    _feed(tr, data, until=1.0)
    (e,) = tr.estimates()
    assert e.report.configuration == "S2-Star" and e.status == STATUS_UNOBSERVABLE
    t = 1.0
    assert tr.on_target_velocity(
        t, 2, data.x[20, 4:7], float(data.x[20, 7]), 1e-3 * np.eye(3), 1e-4
    )
    (e,) = tr.estimates()
    assert e.report.configuration == "S1-Star" and e.report.observable


def test_ssiekf_without_communicated_velocities_is_unobservable():
    data = generate_case(1, 4.0)
    tr = RelPoseTracker(TrackerConfig(filter_type="ssiekf"))
    _feed(tr, data)
    (e,) = tr.estimates()
    assert e.status == STATUS_UNOBSERVABLE
    assert "ssIEKF" in e.report.reasons[0]


@pytest.mark.parametrize("kind", ["bogus"])
def test_unknown_filter_type_is_refused(kind):
    with pytest.raises(ValueError):
        TrackerConfig(filter_type=kind)


@pytest.mark.parametrize("kind", ["iekf", "ekf", "ssiekf", "se3"])
def test_every_filter_type_tracks_case_1(kind):
    data = generate_case(1, 10.0)
    tr = RelPoseTracker(
        TrackerConfig(filter_type=kind, initial_speed=0.5, initial_speed_variance=0.1)
    )
    rng = np.random.default_rng(0)
    for k, t in enumerate(data.t):
        tr.on_odom(t, data.u[k, :3], [0.0, 0.0, data.u[k, 3]])
        y = data.x[k, :3] + rng.normal(0.0, 0.02, 3)
        tr.on_range_bearing(t, 2, *cartesian_to_polar(y), 1e-4, 3e-4, 3e-4)
        if k % 5 == 0:  # communicated velocities (the ssIEKF needs them)
            tr.on_target_velocity(t, 2, data.x[k, 4:7], data.x[k, 7], 1e-3 * np.eye(3), 1e-4)
    (e,) = tr.estimates()
    assert np.linalg.norm(e.x[:3] - data.x[-1, :3]) < 0.05
    assert abs(e.x[3] - data.x[-1, 3]) < 0.1
    assert e.status == STATUS_TRACKING
    assert e.report.configuration == "S1-Star"
    assert np.all(np.linalg.eigvalsh(e.pose_cov6) >= -1e-12) and e.pose_cov6[5, 5] > 0.0
    np.testing.assert_allclose(np.linalg.norm(e.q_wxyz), 1.0)


def test_slow_start_gets_its_heading_from_the_fixes_that_follow():
    """A target still over its first window starts at θ = 0 (uniform variance); once it
    drives, a fit over the following fixes restarts it with its heading (issue 14)."""

    def still_then_drive(t):
        return (np.zeros(3) if t < 2.0 else np.array([0.4, 0.0, 0.0])), 0.0

    data = generate_case(0, 8.0, target=still_then_drive, target_start=(3.0, 1.0, 0.0, 2.5))
    tr = RelPoseTracker()
    _feed(tr, data, until=1.9)
    (e,) = tr.estimates()
    assert tr.accepted["lemma3_initialisations"] == 0
    assert e.P[3, 3] == pytest.approx(np.pi**2 / 3.0, rel=0.2) and e.status != STATUS_TRACKING
    _feed(tr, data, seed=1)
    (e,) = tr.estimates()
    assert tr.accepted["heading_reinitialisations"] == 1
    err = abs((e.x[3] - data.x[-1, 3] + np.pi) % (2 * np.pi) - np.pi)
    assert err < 3.0 * np.sqrt(e.P[3, 3]) and err < 0.3
    assert e.status == STATUS_TRACKING


def test_tracking_needs_a_forward_speed_beyond_its_uncertainty():
    """S2-Star (no target velocity) counts as observable only when the estimated forward
    speed exceeds twice its σ: an unknown speed does not make the heading observable."""
    data = generate_case(1, 0.0)  # one fix: the prior speed 0.5 ± 1 m/s
    tr = RelPoseTracker(TrackerConfig(init_window=0.0, initial_speed=0.5))
    _feed(tr, data)
    (e,) = tr.estimates()
    # forward speed above speed_eps (the unshrunk estimate counted as observable before)
    # but within twice its σ
    assert 0.05 < e.x[4] < 2.0 * np.sqrt(e.P[4, 4])
    assert e.status == STATUS_UNOBSERVABLE
    assert any("v_ix = 0" in r for r in e.report.reasons)


def _own_poses_by_steps(hist, ts):
    """Independent reference: integrate the own motion from ts[0] sample by sample with
    gamma_matrix (the input of sample k from its stamp on; before the first, the first)."""
    from relloc_filters.core.relpose.model import E3, gamma_matrix
    from relloc_filters.geometry import rot_z

    def u_at(t):
        u = hist[0][1]
        for tu, uu in hist:
            if tu <= t:
                u = uu
        return u

    p, psi, a = np.zeros(3), 0.0, float(ts[0])
    out = []
    for t in ts:
        for b in [*(tu for tu, _ in hist if a < tu < t), float(t)]:
            u, dt = u_at(a), b - a
            if dt > 0.0:
                p = p + rot_z(psi) @ gamma_matrix(u[3] * E3, dt) @ u[:3]
                psi += float(u[3]) * dt
            a = b
        out.append((p.copy(), psi))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_own_poses_equal_step_by_step_integration(seed):
    """The own poses of an initialisation/heading window (one step from the stored pose
    of the sample before each time) equal integrating the odometry from the window's
    first time sample by sample, also for times before the first or after the last sample
    and with repeated stamps."""
    rng = np.random.default_rng(seed)
    tr = RelPoseTracker()
    hist = []
    t = 50.0
    for _ in range(40):
        t += float(rng.choice([0.0, 0.01, 0.05, 0.12]))
        v, w = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 0.8, 3)
        assert tr.on_odom(t, v, w)
        hist.append((t, tr.u.copy()))
    ts = np.sort(rng.uniform(t - 3.5, t + 0.3, 25))
    ref = _own_poses_by_steps(hist[-len(tr._u_hist) :], ts)
    for (p, psi), (p_ref, psi_ref) in zip(tr._own_poses(ts), ref, strict=True):
        np.testing.assert_allclose(p, p_ref, atol=1e-12)
        assert abs(psi - psi_ref) < 1e-12


@pytest.mark.parametrize("kind", ["iekf", "ekf", "ssiekf", "se3"])
def test_filter_copy_is_independent(kind):
    """RelPoseFilter.copy (arrays copied, numbers shared, the rest deep-copied): the
    copy evolves like the original would and leaves the original untouched."""
    from relloc_filters.core.relpose.base import initial_state
    from relloc_filters.core.relpose.tracker import make_filter

    x0, P0 = initial_state([3.0, 1.0, 0.2], 1e-2 * np.eye(3), theta0=0.4, var_theta=0.1)
    f = make_filter(TrackerConfig(filter_type=kind), 0.0, x0, P0)
    f.set_input([0.3, 0.0, 0.0, 0.1])
    before = (f.state().copy(), f.covariance().copy(), f.t)
    c = f.copy()
    c.set_input([0.5, 0.1, 0.0, -0.2])
    c.predict(0.5)
    c.update_position(0.5, [3.1, 1.2, 0.2], 1e-3 * np.eye(3))
    np.testing.assert_array_equal(f.state(), before[0])
    np.testing.assert_array_equal(f.covariance(), before[1])
    assert f.t == before[2]
    g = f.copy()
    for h in (f, g):
        h.set_input([0.5, 0.1, 0.0, -0.2])
        h.predict(0.5)
        h.update_position(0.5, [3.1, 1.2, 0.2], 1e-3 * np.eye(3))
    np.testing.assert_array_equal(f.state(), g.state())
    np.testing.assert_array_equal(f.covariance(), g.covariance())
