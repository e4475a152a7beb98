"""Odometry compensation of the accelerometer (ω × v + v̇) in the attitude service.

Measured on the UGVs of ``demo_3robots`` (offline, relloc_sim Simulator, seed 0, the
node's default RINCF "robust" preset, error after 10 s): without odometry the
centripetal acceleration of the turns is read as tilt (robot 1, 2 m circle at
0.4 m/s: roll +0.41° mean; robot 2, figure-eight: roll std 1.0°, |max| 2.3°); with it
every UGV axis is below 0.05° mean and 0.12° std.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from relloc_filters.core.attitude.compensation import (
    STATE_ACTIVE,
    STATE_NO_ODOM,
    STATE_STALE,
    OdomCompensator,
)
from relloc_filters.core.attitude.model import AttitudeNoise
from relloc_filters.core.attitude.service import (
    AttitudeService,
    AttitudeServiceConfig,
    make_filter,
)
from relloc_filters.geometry import quat_wxyz_to_rpy

# the node's defaults (config/attitude_node.yaml)
NOISE = AttitudeNoise(
    gyro_noise_density=5e-4,
    gyro_bias_random_walk=1e-4,
    acc_noise_density=5e-3,
    mag_noise_density=0.05,
    sample_rate=100.0,
    mag_field_norm=50.0,
)


def _demo_errors(t_end: float = 30.0, t_skip: float = 10.0) -> dict[str, dict[int, np.ndarray]]:
    """Roll/pitch errors [deg] (n, 2) per UGV, without and with odometry, one sim run."""
    from relloc_sim.core.events import ImuEvent, MagEvent, OdomEvent, TruthEvent
    from relloc_sim.core.scenario import load_scenario
    from relloc_sim.core.world import Simulator

    sc = load_scenario("demo_3robots")
    ugvs = [r.id for r in sc.robots if r.type == "ugv"]
    assert len(ugvs) == 2
    svc = {
        mode: {rid: AttitudeService(AttitudeServiceConfig(noise=NOISE)) for rid in ugvs}
        for mode in ("without", "with")
    }
    truth: dict[int, TruthEvent] = {}
    err: dict[str, dict[int, list[tuple[float, float]]]] = {
        m: {rid: [] for rid in ugvs} for m in svc
    }
    for ev in Simulator(sc, seed=0).run(t_end):
        rid = getattr(ev, "robot_id", 0)
        if rid not in ugvs:
            continue
        if isinstance(ev, TruthEvent):
            truth[rid] = ev
        elif isinstance(ev, MagEvent):
            for m in svc:
                svc[m][rid].on_mag(ev.t, 1e6 * np.asarray(ev.field))
        elif isinstance(ev, OdomEvent):
            svc["with"][rid].on_odom(ev.t, ev.v_body, ev.omega_body)
        elif isinstance(ev, ImuEvent):
            for m in svc:
                est = svc[m][rid].on_imu(ev.t, ev.gyro, ev.accel)
                if est is None or rid not in truth or ev.t < t_skip:
                    continue
                r, p, _ = quat_wxyz_to_rpy(est.q_wxyz)
                rt, pt, _ = quat_wxyz_to_rpy(truth[rid].q_wxyz)
                err[m][rid].append((math.degrees(r - rt), math.degrees(p - pt)))
    for rid in ugvs:
        assert svc["with"][rid].compensator.state == STATE_ACTIVE
        assert svc["without"][rid].compensator.state == STATE_NO_ODOM
        assert svc["with"][rid].status()["odom_compensation_state"] == STATE_ACTIVE
    return {m: {rid: np.array(e) for rid, e in d.items()} for m, d in err.items()}


@pytest.fixture(scope="module")
def demo_errors() -> dict[str, dict[int, np.ndarray]]:
    return _demo_errors()


def test_odometry_removes_the_centripetal_tilt_error_of_demo_ugvs(demo_errors) -> None:
    for rid, e in demo_errors["with"].items():
        assert len(e) > 1500
        for axis, name in enumerate(("roll", "pitch")):
            mean, std = abs(float(e[:, axis].mean())), float(e[:, axis].std())
            assert mean < 0.2 and std < 0.2, (rid, name, mean, std)


def test_without_odometry_the_turns_read_as_tilt(demo_errors) -> None:
    """The uncompensated filter (thesis form of eq. 4.16) shows the error being fixed."""
    circle = demo_errors["without"][1]
    assert float(circle[:, 0].mean()) > 0.2  # ω v = 0.08 m/s² to the left: up to +0.47° roll
    eight = demo_errors["without"][2]
    assert float(eight[:, 0].std()) > 0.5
    for rid in (1, 2):
        worse = np.abs(demo_errors["without"][rid]).mean()
        better = np.abs(demo_errors["with"][rid]).mean()
        assert better < 0.5 * worse, (rid, better, worse)


def _level_turn(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Level robot turning at 0.3 rad/s with 1 m/s forward (ω v = 0.3 m/s² lateral)."""
    rng = np.random.default_rng(seed)
    w = np.array([0.0, 0.0, 0.3])
    v = np.array([1.0, 0.0, 0.0])
    gyro = w + 0.005 * rng.standard_normal((n, 3))
    acc = np.cross(w, v) + np.array([0.0, 0.0, 9.81]) + 0.05 * rng.standard_normal((n, 3))
    psi = 0.3 * 0.01 * np.arange(n)
    b_e = 50.0 * np.array([0.0, math.cos(math.radians(60)), -math.sin(math.radians(60))])
    mag = np.stack(
        [
            [
                math.cos(p) * b_e[0] + math.sin(p) * b_e[1],
                -math.sin(p) * b_e[0] + math.cos(p) * b_e[1],
                b_e[2],
            ]
            for p in psi
        ]
    )
    return gyro, acc, mag + 0.5 * rng.standard_normal((n, 3)), v


def test_stale_odometry_falls_back_to_uncompensated_and_says_so() -> None:
    gyro, acc, mag, v = _level_turn(3000, 4)
    svc = AttitudeService(AttitudeServiceConfig(noise=NOISE, odom_timeout=0.25))
    roll: list[float] = []
    for k in range(3000):
        t = 0.01 * k
        svc.on_mag(t, mag[k])
        if k % 5 == 0 and t < 15.0:  # 20 Hz odometry that stops at 15 s
            svc.on_odom(t, v, [0.0, 0.0, 0.3])
        est = svc.on_imu(t, gyro[k], acc[k])
        assert est is not None
        roll.append(math.degrees(quat_wxyz_to_rpy(est.q_wxyz)[0]))
        if 5.0 < t < 15.0:
            assert svc.compensator.state == STATE_ACTIVE
        if t > 15.3:
            assert svc.compensator.state == STATE_STALE
    st = svc.status()
    assert st["odom_compensation_state"] == STATE_STALE
    assert int(st["odom_stale_samples"]) == pytest.approx(1475, abs=5)
    # compensated: level; stale: drifts towards the centripetal tilt atan(0.3 / 9.81) = 1.75°
    assert abs(np.mean(roll[1000:1500])) < 0.15
    assert np.mean(roll[2500:]) > 1.0


def test_no_odometry_is_the_unchanged_filter() -> None:
    """Without odometry messages the service runs exactly the configured filter."""
    gyro, acc, mag, _ = _level_turn(500, 5)
    cfg = AttitudeServiceConfig(noise=NOISE)
    svc = AttitudeService(cfg)
    f = make_filter(cfg)
    for k in range(500):
        t = 0.01 * k
        svc.on_mag(t, mag[k])
        a = svc.on_imu(t, gyro[k], acc[k])
        b = f.update(t, gyro[k], acc[k], mag[k])
        assert a is not None
        np.testing.assert_array_equal(a.q_wxyz, b.q_wxyz)


def test_compensator_full_mode_differentiates_odometry() -> None:
    c = OdomCompensator("full", timeout=0.25, accel_tau=0.05)
    for k in range(40):  # v_x ramps at 0.5 m/s² at 20 Hz
        c.on_odom(0.05 * k, np.array([0.5 * 0.05 * k, 0.0, 0.0]))
    a = c.platform_acceleration(1.96, np.array([0.0, 0.0, 0.2]))
    assert a is not None
    np.testing.assert_allclose(a, [0.5, 0.2 * 0.5 * 1.95, 0.0], atol=1e-6)
    assert c.platform_acceleration(2.5, np.zeros(3)) is None and c.state == STATE_STALE
    assert OdomCompensator("off").platform_acceleration(0.0, np.zeros(3)) is None
    with pytest.raises(ValueError):
        OdomCompensator("magic")
