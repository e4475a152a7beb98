"""Node emulator: injected noise statistics, faults, geometry sources, pty semantics."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from relloc_sensor_driver.core.calibration import DEG, MeasurementModel
from relloc_sensor_driver.core.emulator import (
    EmulatedNode,
    Faults,
    Noise,
    PtyLink,
    geometry_from_dict,
    relative_polar,
    relative_position,
)
from relloc_sensor_driver.core.protocol import Status, decode_stream, encode


def run_node(node: EmulatedNode, rel, n: int, model: MeasurementModel | None = None):
    model = model or MeasurementModel()
    truth = [float(v) for v in relative_polar({1: (rel, 0.0), 2: ((0, 0, 0), 0.0)}, 2, 1)]
    out = []
    for k in range(n):
        rep, _ = node.measure(np.asarray(rel, dtype=float), k, 0, 1, 0.1 * k)
        if rep is None:
            continue
        rep = decode_stream(encode(rep))[0].msg  # through the wire quantisation
        m, _ = model.process(rep, 0.1 * k)
        if m is not None:
            out.append(m)
    return out, truth


def test_injected_noise_is_recovered_by_the_forward_models():
    node = EmulatedNode(2, rng=np.random.default_rng(42))
    ms, (r, az, el) = run_node(node, (2.0, 1.2, 0.15), 4000)
    assert len(ms) == 4000
    e_r = np.array([m.range - r for m in ms])
    e_az = np.array([math.remainder(m.azimuth - az, 2 * math.pi) for m in ms])
    e_el = np.array([m.elevation - el for m in ms])
    e_us = np.array([math.remainder(m.us_azimuth - az, 2 * math.pi) for m in ms])
    # 4000 draws: relative std error 1.1 %; ±6 % bands
    assert np.std(e_r) == pytest.approx(0.0096978, rel=0.06)
    assert np.std(e_az) == pytest.approx(0.3 * DEG, rel=0.06)
    assert np.std(e_el) == pytest.approx(0.2 * DEG, rel=0.06)
    assert np.std(e_us) == pytest.approx(5.8005 * DEG, rel=0.06)
    assert abs(np.mean(e_r)) < 4 * 0.0097 / math.sqrt(4000)
    assert all(m.bearing_source == 1 for m in ms)


def test_zero_noise_is_exact_up_to_quantisation():
    node = EmulatedNode(2, noise=Noise.zero(), rng=np.random.default_rng(0))
    ms, (r, az, el) = run_node(node, (3.0, -0.8, -0.1), 20)
    for m in ms:
        assert m.range == pytest.approx(r, abs=1e-5)
        assert m.azimuth == pytest.approx(az, abs=1e-4)
        assert m.elevation == pytest.approx(el, abs=1e-4)
        assert m.us_azimuth == pytest.approx(az, abs=1e-3)


def test_fault_rates_and_their_rejection():
    f = Faults(p_dropout=0.1, p_ir_miss=0.2, p_outlier=0.05, p_interference=0.05)
    node = EmulatedNode(2, faults=f, rng=np.random.default_rng(7))
    kinds, dropped, saturated, seen = {}, 0, 0, 0
    n = 4000
    for k in range(n):
        rep, truth = node.measure(np.array([2.0, 0.5, 0.1]), k, 0, 1)
        if rep is None:
            dropped += 1
            continue
        kinds[truth.kind] = kinds.get(truth.kind, 0) + 1
        saturated += bool(rep.status & Status.US_SATURATED)
        seen += rep.ir_seen
    assert dropped / n == pytest.approx(0.1, abs=0.02)
    assert seen / (n - dropped) == pytest.approx(0.8, abs=0.03)
    assert kinds["outlier"] / (n - dropped) == pytest.approx(0.05, abs=0.015)
    assert kinds["interference_flagged"] == saturated
    # the gates reject almost every gross error
    model = MeasurementModel()
    node = EmulatedNode(
        2, faults=Faults(p_outlier=0.1, p_interference=0.1), rng=np.random.default_rng(8)
    )
    ms, (r, _, _) = run_node(node, (2.0, 0.5, 0.1), 2000, model)
    err = np.abs(np.array([m.range - r for m in ms]))
    assert np.mean(err > 0.1) < 0.01  # < 1 % of published ranges are gross errors
    assert sum(model.rejected.values()) > 200


def test_ir_not_seen_outside_field_of_view_uses_ultrasound():
    node = EmulatedNode(2, noise=Noise.zero(), rng=np.random.default_rng(0))
    ms, _ = run_node(node, (2.0, 0.0, 1.5), 5)  # 37 deg above: outside the camera's view
    assert ms and all(m.bearing_source == 2 for m in ms)


def test_geometry_sources():
    geo = geometry_from_dict(
        {
            "robots": {
                1: {"position": [1, 2, 3], "yaw_deg": 90},
                2: {"circle": {"center": [0, 0, 1], "radius": 2.0, "period_s": 8.0}},
                3: {"line": {"start": [0, 0, 0], "velocity": [0.5, 0, 0]}},
            }
        }
    )
    p = geo(2.0)
    assert p[1] == ((1.0, 2.0, 3.0), pytest.approx(math.pi / 2))
    assert p[2][0] == pytest.approx((0.0, 2.0, 1.0), abs=1e-12)  # quarter turn
    assert p[2][1] == pytest.approx(math.pi)  # heading along the tangent
    assert p[3][0] == pytest.approx((1.0, 0.0, 0.0))
    # robot 1 at (1, 2, 3) faces +y: robot 3 at (1, 0, 0) is 2 m behind it, 3 m below
    assert relative_position(p, 1, 3) == pytest.approx([-2.0, 0.0, -3.0], abs=1e-12)


def test_a_tilted_observer_measures_in_its_body_frame():
    """A pose with a quaternion: the array is the body frame (a MAV pitched 2 deg sees a
    target 4 m ahead 14 cm off its level line of sight, as the real one does); the driver's
    base_link fix is levelled downstream. A yaw alone keeps the array level."""
    from relloc_filters.geometry import quat_wxyz_from_rpy, quat_wxyz_to_rotmat

    q = quat_wxyz_from_rpy(0.01, 2.0 * DEG, 0.5)
    poses = {1: ((0.0, 0.0, 1.5), tuple(q)), 2: ((4.0, 1.0, 0.0), 0.0)}
    rel = relative_position(poses, 1, 2)
    R = quat_wxyz_to_rotmat(q)
    np.testing.assert_allclose(R @ rel, [4.0, 1.0, -1.5], atol=1e-12)
    level = relative_position({1: ((0.0, 0.0, 1.5), 0.5), 2: poses[2]}, 1, 2)
    assert np.linalg.norm(rel - level) > 0.1


def test_pty_link_unplug_replaces_the_device(tmp_path):
    link = PtyLink(tmp_path / "tty0")
    path = link.plug()
    first = os.readlink(path)
    host = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(host, b"\xa5\x5a hello")
        assert link.read() == b"\xa5\x5a hello"  # raw: no echo, no translation
        link.write(b"\x00\x0d\x0a\xff")
        assert os.read(host, 16) == b"\x00\x0d\x0a\xff"
        link.unplug()
        assert not os.path.lexists(path)
        # hang-up, as a pulled USB adapter: EOF or EIO (pyserial raises on both)
        try:
            assert os.read(host, 1) == b""
        except OSError:
            pass
    finally:
        os.close(host)
    link.plug()
    assert os.path.islink(path) and os.path.exists(os.readlink(path))
    assert isinstance(first, str)
    link.close()


def test_bridge_geometry_extrapolates_past_the_newest_truth_at_its_twist():
    """emulator_bridge measures at its clock's time, which runs up to one /truth period
    (20 ms in the demo) ahead of the newest /truth sample: the pose there is extrapolated
    at that sample's body twist (holding it put a UGV turning at 0.8 rad/s 0.9° and
    1.2 cm off), exact for the heading of a constant-rate turn, second order in the
    position; between samples it interpolates; at most MAX_EXTRAPOLATION_S ahead."""
    from types import SimpleNamespace

    from relloc_sensor_driver.emulator_bridge import (
        MAX_EXTRAPOLATION_S,
        EmulatorBridge,
        TruthSample,
    )

    v, w, radius = 0.6, 0.8, 0.6 / 0.8  # [m/s], [rad/s]: a circle of 0.75 m

    def exact(t: float) -> tuple[np.ndarray, float]:
        return radius * np.array([math.sin(w * t), 1.0 - math.cos(w * t), 0.0]), w * t

    def sample(t: float) -> TruthSample:
        p, yaw = exact(t)
        q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        return TruthSample(t, tuple(p), q, (v, 0.0, 0.0), (0.0, 0.0, w))

    history = {1: [sample(0.02 * k) for k in range(10)]}  # 50 Hz up to t = 0.18 s
    bridge = SimpleNamespace(history=history)
    for t, tol in ((0.05, 1e-3), (0.18 + 0.015, 0.5 * v * w * 0.015**2 + 1e-12)):
        ((xyz, q),) = EmulatorBridge._geometry(bridge, t).values()  # type: ignore[arg-type]
        p, yaw = exact(t)
        assert np.linalg.norm(np.asarray(xyz) - p) <= tol
        assert abs(math.remainder(2 * math.atan2(q[3], q[0]) - yaw, math.tau)) < 1e-4
    ((xyz, _),) = EmulatorBridge._geometry(bridge, 5.0).values()  # type: ignore[arg-type]
    p_cap, _ = exact(0.18 + MAX_EXTRAPOLATION_S)
    assert np.linalg.norm(np.asarray(xyz) - p_cap) < 0.5 * v * w * MAX_EXTRAPOLATION_S**2
