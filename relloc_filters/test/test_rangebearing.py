"""The shared RangeBearing conversion (frames, mounting, levelling, unknown variances)
and the static transform buffer behind the sensor-mount lookup (no ROS)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relloc_filters import validation
from relloc_filters.core.relpose.tracker import RelPoseTracker, TrackerConfig
from relloc_filters.geometry import (
    leveling_rotation,
    polar_to_cartesian,
    quat_wxyz_from_rpy,
    quat_wxyz_to_rotmat,
    rot_z,
)
from relloc_filters.rangebearing import (
    DEFAULT_AZIMUTH_VARIANCE,
    DEFAULT_ELEVATION_VARIANCE,
    DEFAULT_RANGE_VARIANCE,
    AttitudeLevel,
    FrameNames,
    RangeBearingConverter,
    SensorMount,
    UnknownVariances,
    orientation_covariance,
    tilt_covariance,
)
from relloc_filters.tfbuffer import StaticTfBuffer, Transform

FRAMES = FrameNames.for_robot(3)
Q_TILT = quat_wxyz_from_rpy(0.2, -0.1, 0.7)
L_TILT = leveling_rotation(Q_TILT)
UNK = UnknownVariances()


def test_frame_names_from_patterns_and_unknown_frames_rejected():
    assert FRAMES == FrameNames(
        "robot3/base_link", "robot3/base_stabilized", "robot3/relloc_sensor"
    )
    conv = RangeBearingConverter(FRAMES)
    with pytest.raises(validation.Rejected) as e:
        conv.to_stabilized("robot4/base_link", 2.0, 0.0, 0.0, 0, 0, 0, UNK, np.eye(3))
    assert e.value.reason == "unknown_frame"


def test_base_frame_is_levelled_stabilized_is_not_sensor_gets_mounting_first():
    mount = SensorMount.from_xyz_rpy(0.2, -0.05, 0.3, 0.0, 0.0, math.pi / 2)
    conv = RangeBearingConverter(FRAMES, mount)
    r, az, el = 3.0, 0.4, 0.1
    p = polar_to_cartesian(r, az, el)
    y_base, _ = conv.to_stabilized("robot3/base_link", r, az, el, 1e-4, 1e-4, 1e-4, UNK, L_TILT)
    np.testing.assert_allclose(y_base, L_TILT @ p, atol=1e-12)
    y_empty, _ = conv.to_stabilized("", r, az, el, 1e-4, 1e-4, 1e-4, UNK, L_TILT)
    np.testing.assert_allclose(y_empty, y_base, atol=1e-12)  # no frame = the body frame
    y_st, _ = conv.to_stabilized("robot3/base_stabilized", r, az, el, 1e-4, 1e-4, 1e-4, UNK, L_TILT)
    np.testing.assert_allclose(y_st, p, atol=1e-12)
    y_s, R_s = conv.to_stabilized("robot3/relloc_sensor", r, az, el, 1e-4, 1e-4, 1e-4, UNK, L_TILT)
    Rm = quat_wxyz_to_rotmat(quat_wxyz_from_rpy(0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(y_s, L_TILT @ (Rm @ p + [0.2, -0.05, 0.3]), atol=1e-12)
    # a rotation changes the covariance's orientation, not its size
    assert np.trace(R_s) == pytest.approx(
        np.trace(conv.to_stabilized("", r, az, el, 1e-4, 1e-4, 1e-4, UNK, L_TILT)[1])
    )


def test_unknown_variances_are_the_sensors_measured_figures():
    assert DEFAULT_RANGE_VARIANCE == pytest.approx(0.0097**2, rel=0.07)  # σ_r 9.7 mm → 10 mm
    assert math.degrees(math.sqrt(DEFAULT_AZIMUTH_VARIANCE)) == pytest.approx(5.8)
    assert math.degrees(math.sqrt(DEFAULT_ELEVATION_VARIANCE)) == pytest.approx(25.0)
    conv = RangeBearingConverter(FRAMES)
    r = 2.0
    _, R0 = conv.to_stabilized("", r, 0.0, 0.0, 0.0, 0.0, 0.0, UNK, np.eye(3))
    # at azimuth 0 the covariance is diag(var_r, r² var_az, r² var_el)
    np.testing.assert_allclose(
        np.diag(R0),
        [
            DEFAULT_RANGE_VARIANCE,
            r**2 * DEFAULT_AZIMUTH_VARIANCE,
            r**2 * DEFAULT_ELEVATION_VARIANCE,
        ],
        rtol=1e-12,
    )
    with pytest.raises(ValueError):
        UnknownVariances(range_variance=0.0)


def test_attitude_level_times_out():
    a = AttitudeLevel()
    assert a.state(0.0, 1.0) == "none"
    a.update(10.0, L_TILT)
    assert a.state(10.5, 1.0) == "imu/data"
    np.testing.assert_array_equal(a.rotation(10.5, 1.0), L_TILT)
    assert a.state(11.5, 1.0) == "stale"
    np.testing.assert_array_equal(a.rotation(11.5, 1.0), np.eye(3))
    a.update(9.0, np.eye(3))  # an older attitude never replaces a newer one
    np.testing.assert_array_equal(a.rotation(10.5, 1.0), L_TILT)


def test_tracker_uses_the_frame_of_each_fix():
    conv = RangeBearingConverter(FRAMES, SensorMount.from_xyz_rpy(1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    cfg = TrackerConfig(init_window=0.0)
    for frame, expect_x in (("robot3/relloc_sensor", 3.0), ("robot3/base_link", 2.0)):
        tr = RelPoseTracker(cfg, conv)
        assert tr.on_range_bearing(1.0, 5, 2.0, 0.0, 0.0, 1e-4, 1e-4, 1e-4, frame_id=frame)
        (est,) = tr.estimates(1.0)
        assert est.x[0] == pytest.approx(expect_x)
    tr = RelPoseTracker(cfg, conv)
    assert not tr.on_range_bearing(1.0, 5, 2.0, 0.0, 0.0, 0, 0, 0, frame_id="map")
    assert tr.rejected["range_bearing_unknown_frame"] == 1


def test_reconfigure_changes_live_fields_and_refuses_the_rest():
    tr = RelPoseTracker(TrackerConfig(init_window=0.0))
    assert tr.on_range_bearing(1.0, 2, 2.0, 0.0, 0.0, 1e-4, 1e-4, 1e-4)
    tr.reconfigure(gate_chi2=1e-9, lost_after=0.5)
    assert tr.cfg.gate_chi2 == 1e-9 and tr.tracks[2].buf.filter.gate == 1e-9
    assert not tr.on_range_bearing(1.1, 2, 2.02, 0.01, 0.0, 1e-4, 1e-4, 1e-4)
    assert tr.rejected["gate"] == 1
    with pytest.raises(ValueError, match="filter_type"):
        tr.reconfigure(filter_type="ekf")
    with pytest.raises(ValueError):
        tr.reconfigure(default_range_variance=-1.0)
    assert tr.cfg.default_range_variance > 0.0 and tr.cfg.gate_chi2 == 1e-9


def test_static_buffer_chains_and_inverts():
    buf = StaticTfBuffer()
    q_mast = quat_wxyz_from_rpy(0.0, 0.0, math.pi / 2)
    buf.set("robot1/base_link", "robot1/mast", Transform.of([0.1, 0.0, 0.5], q_mast))
    buf.set("robot1/mast", "robot1/relloc_sensor", Transform.of([0.2, 0.0, 0.0], [1, 0, 0, 0]))
    buf.set("robot2/base_link", "robot2/relloc_sensor", Transform())
    tf = buf.lookup("robot1/base_link", "robot1/relloc_sensor")
    assert tf is not None
    # the sensor origin is 0.2 m along the mast's x, which points along base_link's y
    np.testing.assert_allclose(tf.translation, [0.1, 0.2, 0.5], atol=1e-12)
    back = buf.lookup("robot1/relloc_sensor", "robot1/base_link")
    assert back is not None
    both = tf.compose(back)
    np.testing.assert_allclose(both.translation, 0.0, atol=1e-12)
    assert abs(both.q_wxyz[0]) == pytest.approx(1.0)
    assert buf.lookup("robot1/base_link", "robot2/relloc_sensor") is None  # other tree
    with pytest.raises(ValueError):
        buf.set("a", "a", Transform())


def _exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    a = float(np.linalg.norm(phi))
    if a < 1e-15:
        return np.eye(3)
    k = phi / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def test_tilt_error_of_a_levelled_fix_matches_monte_carlo():
    """Attitude errors δφ ~ N(0, C) about the earth axes (attitude_node's convention)
    move a levelled fix by the spread the converter adds, [y*]x Σ_tilt [y*]xᵀ: sample
    covariance of 20 000 perturbed levellings within 5 % (the sampling error of a
    variance from 20 000 draws is 1 %), on a body tilted by 12 deg."""
    rng = np.random.default_rng(3)
    C = np.array([[4e-5, 1e-5, 2e-5], [1e-5, 9e-5, -1e-5], [2e-5, -1e-5, 4e-4]])
    y_b = np.array([4.0, -2.0, 0.5])
    R_wb = quat_wxyz_to_rotmat(Q_TILT)
    y_star = L_TILT @ y_b
    conv = RangeBearingConverter(FRAMES)
    r, az, el = (
        float(np.linalg.norm(y_b)),
        math.atan2(y_b[1], y_b[0]),
        math.asin(y_b[2] / np.linalg.norm(y_b)),
    )
    var = (1e-6, 1e-8, 1e-8)
    y0, R0 = conv.to_stabilized("robot3/base_link", r, az, el, *var, UNK, L_TILT)
    y1, R1 = conv.to_stabilized(
        "robot3/base_link", r, az, el, *var, UNK, L_TILT, tilt_covariance(Q_TILT, C)
    )
    np.testing.assert_allclose(y0, y1)
    np.testing.assert_allclose(y0, y_star, atol=1e-12)
    dy = []
    for phi in rng.multivariate_normal(np.zeros(3), C, size=20000):
        R_hat = _exp(phi) @ R_wb
        psi_hat = math.atan2(R_hat[1, 0], R_hat[0, 0])
        dy.append(rot_z(psi_hat).T @ R_hat @ y_b - y_star)
    S = np.cov(np.array(dy).T)
    np.testing.assert_allclose(R1 - R0, S, rtol=0.05, atol=0.05 * np.max(np.abs(S)))
    # the heading error turns {L*} with the body: alone it adds nothing
    Cz = np.zeros((3, 3))
    Cz[2, 2] = 1e-2
    assert np.allclose(tilt_covariance(Q_TILT, Cz), 0.0, atol=1e-18)


def test_tilt_covariance_leaves_stabilized_fixes_and_unknown_attitudes_alone():
    C = np.diag([1e-4, 1e-4, 1e-2])
    conv = RangeBearingConverter(FRAMES)
    tilt = tilt_covariance(Q_TILT, C)
    args = (3.0, 0.3, 0.1, 1e-4, 1e-3, 1e-3, UNK, L_TILT)
    _, R_st = conv.to_stabilized("robot3/base_stabilized", *args)
    _, R_st2 = conv.to_stabilized("robot3/base_stabilized", *args, tilt)
    np.testing.assert_array_equal(R_st, R_st2)
    assert not np.any(tilt_covariance(Q_TILT, np.zeros((3, 3))))  # 0 = unknown: exact
    a = AttitudeLevel()
    a.update(1.0, L_TILT, tilt)
    np.testing.assert_array_equal(a.tilt(1.5, 1.0), tilt)
    assert not np.any(a.tilt(2.5, 1.0))  # stale: assumed level, no tilt figure either


@pytest.mark.parametrize(
    "cov, reason",
    [
        ([-1.0] + [0.0] * 8, "bad_value"),
        ([1.0, 2.0, 0, 0, 1.0, 0, 0, 0, 1.0], "not_symmetric"),
        ([1.0, 0, 0, 0, -1.0, 0, 0, 0, 1.0], "not_positive_definite"),
        ([math.nan] + [0.0] * 8, "non_finite"),
    ],
)
def test_orientation_covariance_rejects_what_cannot_be_used(cov, reason):
    with pytest.raises(validation.Rejected) as e:
        orientation_covariance(cov)
    assert e.value.reason == reason
    assert not np.any(orientation_covariance([0.0] * 9))


def test_a_fix_without_elevation_is_placed_at_the_predicted_elevation():
    """A MAV 2 m above a ground robot 9 m away measures the slant range and the azimuth
    only (elevation reported 0 with the driver's (25 deg)^2): at elevation 0 the point is
    0.22 m too far horizontally and 2 m too high; at the prediction's elevation it is
    near the target (the prediction itself 0.5 m off). A measured elevation is kept."""
    mount = SensorMount.from_xyz_rpy(0.1, 0.0, 0.05, 0.0, 0.0, 0.3)
    conv = RangeBearingConverter(FRAMES, mount)
    target = np.array([8.8, 1.0, -2.0])  # in {L*} = {L} here (level body)
    in_s = mount.rotation.T @ (target - mount.translation)
    r, az = float(np.linalg.norm(in_s)), math.atan2(in_s[1], in_s[0])
    args = ("robot3/relloc_sensor", r, az, 0.0, 1e-4, 1e-4, DEFAULT_ELEVATION_VARIANCE, UNK)
    y0, _ = conv.to_stabilized(*args, np.eye(3))
    assert np.linalg.norm(y0[:2]) - np.linalg.norm(target[:2]) > 0.2
    prediction = target + np.array([0.3, -0.2, 0.35])
    y1, R1 = conv.to_stabilized(*args, np.eye(3), None, (prediction, 0.01 * np.eye(3)))
    # horizontally off by r sin(el) * (the prediction's elevation error, 0.04 rad): 7 cm
    assert abs(np.linalg.norm(y1[:2]) - np.linalg.norm(target[:2])) < 0.1
    assert abs(y1[2] - target[2]) < 0.5
    # and it says nothing about the height: r x 1 rad of spread across the line of sight
    assert math.sqrt(np.linalg.eigvalsh(R1)[-1]) == pytest.approx(r, rel=0.02)
    measured = ("robot3/relloc_sensor", r, az, 0.0, 1e-4, 1e-4, 1e-5, UNK)
    y2, _ = conv.to_stabilized(*measured, np.eye(3), None, (target, np.eye(3)))
    np.testing.assert_allclose(y2, conv.to_stabilized(*measured, np.eye(3))[0])


def test_an_unknown_height_leaves_a_slant_range_uncertain_along_the_line_of_sight():
    """The prediction's elevation error δ splits the slant range wrongly by ~rδ²/2: a
    prediction whose height is known to 4 m at 9 m (σ_el ≈ 0.44 rad) gives the fix
    (r σ²/√2) ≈ 1.2 m of spread along the line of sight; known to 1 cm, nothing."""
    conv = RangeBearingConverter(FRAMES)
    r, az = 9.0, 0.2
    args = ("robot3/base_stabilized", r, az, 0.0, 1e-4, 1e-4, DEFAULT_ELEVATION_VARIANCE, UNK)
    p = np.array([9.0 * math.cos(az), 9.0 * math.sin(az), 0.0])
    u = p / np.linalg.norm(p)
    _, R_known = conv.to_stabilized(*args, np.eye(3), None, (p, np.diag([1e-4, 1e-4, 1e-4])))
    _, R_unknown = conv.to_stabilized(*args, np.eye(3), None, (p, np.diag([1e-4, 1e-4, 16.0])))
    assert u @ R_known @ u == pytest.approx(1e-4, rel=0.01)
    s2 = 16.0 / r**2
    assert math.sqrt(u @ R_unknown @ u - 1e-4) == pytest.approx(r * s2 / math.sqrt(2), rel=0.01)


# ------------------------------------------------------------- relative height (issue 15)


@pytest.mark.parametrize(
    "frame,mount,q_body",
    [
        ("robot3/base_link", None, (1.0, 0.0, 0.0, 0.0)),
        ("robot3/base_link", None, tuple(Q_TILT)),
        ("robot3/relloc_sensor", SensorMount.from_xyz_rpy(0.1, 0.02, 0.05, 0.0, 0.05, 0.3), None),
    ],
)
def test_a_fix_without_elevation_is_placed_exactly_at_a_known_relative_height(frame, mount, q_body):
    """A MAV 1.4 m above a ground robot (the hardware-emulation demo's 3->1: IR marker out
    of the camera's image, ultrasonic azimuth only, elevation reported 0 with (25 deg)^2):
    with the relative height from the exchanged altitudes the noise-free fix lands on the
    target in {L*} whatever the tilt and mounting; at elevation 0 it is 0.3 m too far and
    1.4 m too high, at a prediction 0.3 m too low it is 0.1 m off horizontally."""
    conv = RangeBearingConverter(FRAMES, mount or SensorMount())
    q = q_body if q_body is not None else quat_wxyz_from_rpy(0.03, -0.02, 0.0)
    L = leveling_rotation(np.asarray(q))  # R_{l*,l}
    target = np.array([3.0, -1.2, -1.4])  # in {L*}
    m = mount or SensorMount()
    in_f = m.rotation.T @ (L.T @ target - m.translation)
    r, az = float(np.linalg.norm(in_f)), math.atan2(in_f[1], in_f[0])
    args = (frame, r, az, 0.0, 1e-4, DEFAULT_AZIMUTH_VARIANCE, DEFAULT_ELEVATION_VARIANCE, UNK, L)
    y, R = conv.to_stabilized(*args, None, None, (-1.4, 1e-4))
    np.testing.assert_allclose(y, target, atol=1e-9)
    # the relative height's variance is the z variance; the azimuth's 5.8 deg across
    assert math.sqrt(R[2, 2]) == pytest.approx(0.01, rel=0.05)
    across = np.array([-target[1], target[0], 0.0]) / np.linalg.norm(target[:2])
    assert math.sqrt(across @ R @ across) == pytest.approx(
        np.linalg.norm(target[:2]) * math.sqrt(DEFAULT_AZIMUTH_VARIANCE), rel=0.05
    )
    y0, _ = conv.to_stabilized(*args)
    assert np.linalg.norm(y0[:2]) - np.linalg.norm(target[:2]) > 0.25
    low = target + np.array([0.0, 0.0, -0.3])
    y1, _ = conv.to_stabilized(*args, None, (low, 0.01 * np.eye(3)))
    assert abs(np.linalg.norm(y1[:2]) - np.linalg.norm(target[:2])) > 0.08
    # a measured elevation is kept as it is: the height is not used
    measured = (frame, r, az, 0.3, 1e-4, 1e-4, 1e-5, UNK, L)
    np.testing.assert_allclose(
        conv.to_stabilized(*measured, None, None, (-1.4, 1e-4))[0],
        conv.to_stabilized(*measured)[0],
    )


def test_relative_height_fix_covariance_matches_monte_carlo():
    """R = J diag(σ_r², σ_az², σ_Δz²) Jᵀ against 4000 noisy (r, az, Δz) draws (5 % on the
    standard deviations; the point is implicit in the elevation)."""
    conv = RangeBearingConverter(FRAMES)
    target = np.array([2.0, 0.8, -1.5])
    r, az = float(np.linalg.norm(target)), math.atan2(target[1], target[0])
    s = (0.01, math.radians(5.8), 0.05)
    _, R = conv.to_stabilized(
        "", r, az, 0.0, s[0] ** 2, s[1] ** 2, DEFAULT_ELEVATION_VARIANCE, UNK, np.eye(3),
        None, None, (target[2], s[2] ** 2),
    )  # fmt: skip
    rng = np.random.default_rng(5)
    ys = np.array(
        [
            conv.to_stabilized(
                "", r + s[0] * a, az + s[1] * b, 0.0, 1e-4, 1e-4, DEFAULT_ELEVATION_VARIANCE,
                UNK, np.eye(3), None, None, (target[2] + s[2] * c, 1e-4),
            )[0]
            for a, b, c in rng.standard_normal((4000, 3))
        ]
    )  # fmt: skip
    np.testing.assert_allclose(np.sqrt(np.diag(np.cov(ys.T))), np.sqrt(np.diag(R)), rtol=0.05)


def test_altitude_book_interpolates_and_knows_ground_robots():
    from relloc_filters.rangebearing import MIN_HEIGHT_VARIANCE, AltitudeBook

    book = AltitudeBook(altitude_ids=[3, 0], ground_ids=[1, 2], ground_height=0.1, timeout=0.2)
    assert book.relative_height(3, 1, 1.0) is None  # the MAV's altitude not yet known
    assert book.relative_height(1, 2, 1.0) == (0.0, 2e-4)  # both on the ground
    assert not book.update(1, 1.0, 5.0, 1e-4)  # a ground robot reports no altitude
    book.update(3, 1.0, 1.5, 1e-4)
    book.update(3, 1.1, 1.7, 4e-4)
    dz, var = book.relative_height(3, 1, 1.05)  # type: ignore[misc]
    assert dz == pytest.approx(0.1 - 1.6) and var == pytest.approx(5e-4)
    assert book.relative_height(1, 3, 1.25)[0] == pytest.approx(1.6)  # type: ignore[index]
    assert book.relative_height(1, 3, 1.35) is None  # 0.25 s past the newest: too old
    assert book.relative_height(3, 4, 1.05) is None  # robot 4: unknown
    zero = AltitudeBook(ground_ids=[1, 2], ground_variance=0.0)
    assert zero.relative_height(1, 2, 0.0) == (0.0, MIN_HEIGHT_VARIANCE)
    with pytest.raises(ValueError):
        AltitudeBook(altitude_ids=[3], ground_ids=[3])


def test_tracker_places_ultrasonic_fixes_at_the_exchanged_relative_height():
    """The tracker of a MAV (robot 3) hovering 1.5 m above a still ground robot (1) that it
    sees by ultrasound alone (elevation unmeasured, σ_az 5.8°): with its own altitude and
    the ground robot's known height the estimate's z is the relative height to 1 cm and the
    position is within 5 cm after 10 s; placed at the prediction's elevation instead, the
    height is never found (0.7 m off: the start at elevation 0 is kept) and the position
    is 0.5 m off."""
    target = np.array([3.0, 1.0, -1.5])
    r0 = float(np.linalg.norm(target))
    az0 = math.atan2(target[1], target[0])
    errors = {}
    for with_altitude in (True, False):
        cfg = TrackerConfig(
            nonholonomic=False,
            init_window=0.0,
            altitude_ids=(3,),
            ground_ids=(1, 2),
        )
        trk = RelPoseTracker(cfg, observer_id=3 if with_altitude else 0)
        rng = np.random.default_rng(1)
        for k in range(101):
            t = 0.1 * k
            trk.on_odom(t, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
            trk.on_altitude(t, 3, 1.5 + 0.01 * rng.standard_normal(), 1e-4)
            trk.on_range_bearing(
                t, 1, r0 + 0.01 * rng.standard_normal(),
                az0 + math.radians(5.8) * rng.standard_normal(), 0.0,
                1e-4, math.radians(5.8) ** 2, DEFAULT_ELEVATION_VARIANCE,
            )  # fmt: skip
        (est,) = trk.estimates(10.0)
        e = est.x[:3] - target
        # height error and horizontal error along the line of sight (across it the 5.8°
        # azimuth of the ultrasonic array limits both alike)
        errors[with_altitude] = (e[2], e[:2] @ target[:2] / np.linalg.norm(target[:2]))
        print(with_altitude, e, errors[with_altitude])
    assert abs(errors[True][0]) < 0.02 and abs(errors[True][1]) < 0.03
    assert abs(errors[False][0]) > 0.3 or abs(errors[False][1]) > 0.1
