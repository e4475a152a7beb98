"""AttitudeService against implausible values and degenerate magnetometer geometry
(issue 20): attitude_node died with ``ValueError: magnetometer parallel to gravity``
when it (re)started on such a sample."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relloc_filters.core.attitude.service import (
    HEADING_UNKNOWN_VAR,
    AttitudeService,
    AttitudeServiceConfig,
)
from relloc_filters.geometry import quat_wxyz_from_rpy, quat_wxyz_to_rotmat

G = 9.81


def _field_body(yaw: float, dip: float = math.radians(60.0)) -> np.ndarray:
    b_e = 50.0 * np.array([0.0, math.cos(dip), -math.sin(dip)])  # ENU: north and down
    return quat_wxyz_to_rotmat(quat_wxyz_from_rpy(0.0, 0.0, yaw)).T @ b_e


def _yaw(q: np.ndarray) -> float:
    R = quat_wxyz_to_rotmat(q)
    return math.atan2(R[1, 0], R[0, 0])


@pytest.mark.parametrize("filter_type", ["rincf", "ekf", "ncf"])
def test_start_on_a_magnetometer_parallel_to_gravity_then_heading_acquired(filter_type):
    svc = AttitudeService(AttitudeServiceConfig(filter_type=filter_type))
    acc = np.array([0.0, 0.0, G])
    svc.on_mag(0.0, [0.0, 0.0, -50.0])  # straight down: no horizontal part
    est = svc.on_imu(0.0, np.zeros(3), acc)
    assert est is not None and svc.heading_unknown
    assert svc.status()["init_gravity_only"] == "1"
    if est.covariance is not None:
        assert est.covariance[2, 2] >= HEADING_UNKNOWN_VAR
    yaw_true = 1.2
    for k in range(1, 200):  # then a good magnetometer: heading picked up at once
        t = 0.01 * k
        svc.on_mag(t, _field_body(yaw_true))
        est = svc.on_imu(t, np.zeros(3), acc)
    assert est is not None and not svc.heading_unknown
    assert svc.status()["heading_acquired"] == "1"
    assert abs(math.remainder(_yaw(est.q_wxyz) - yaw_true, 2 * math.pi)) < 0.05
    if est.covariance is not None:
        assert est.covariance[2, 2] < 0.1


def test_implausible_magnitudes_are_rejected_and_counted():
    svc = AttitudeService(AttitudeServiceConfig(use_mag=False))
    assert svc.on_imu(0.0, np.zeros(3), [0.0, 0.0, G]) is not None
    assert svc.on_imu(0.01, [0.0, 0.0, 1e150], [0.0, 0.0, G]) is None
    assert svc.on_imu(0.02, np.zeros(3), [0.0, 0.0, 1e300]) is None
    assert not svc.on_mag(0.02, [1e200, 0.0, 0.0])
    assert not svc.on_odom(0.02, [1e308, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert not svc.on_odom(0.02, [0.0, 0.0, 0.0], [0.0, 0.0, math.inf])
    st = svc.status()
    assert st["rejected_imu_implausible"] == "2"
    assert st["rejected_mag_implausible"] == "1"
    assert st["rejected_odom_implausible"] == "1" and st["rejected_odom_non_finite"] == "1"
    est = svc.on_imu(0.03, np.zeros(3), [0.0, 0.0, G])
    assert est is not None and np.all(np.isfinite(est.q_wxyz))
