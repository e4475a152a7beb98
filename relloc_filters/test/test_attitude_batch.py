"""attitude_node's batch path (the IMU samples of one poll through the compiled RINCF in
one loop, the covariance in one pass, the messages from one array) against one sample
at a time: the same messages, byte for byte, and the same counters.

Two nodes in a private rclpy context (no DDS traffic) get the same 1 kHz IMU and
100 Hz magnetometer buffers through their input layer in 10 ms drains; one with the
batch callback, one with it removed (every message to ``_on_imu``, the code before the
batch path). The recording has the start-up (raised heading gain), a magnetic
disturbance and its recovery, rejected samples of every kind inside drains, a repeated
stamp, a time jump back (reset) and odometry at the end (per-sample path).
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pytest
import rclpy
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, MagneticField

from relloc_filters.attitude_node import AttitudeNode
from relloc_filters.core.attitude import rincf_fast
from relloc_filters.core.attitude.service import AttitudeService
from relloc_filters.geometry import quat_wxyz_exp, quat_wxyz_multiply, quat_wxyz_to_rotmat
from relloc_filters.rosutil import callback_guard

DOMAIN = 78
G = 9.81
B_EARTH = 50e-6 * np.array([0.0, 0.5, -math.sqrt(0.75)])  # [T] dip 60°

pytestmark = pytest.mark.skipif(
    not rincf_fast.BATCH_HGAIN, reason="compiled RINCF step not built (no batch path)"
)


class _Capture:
    """Stands for the imu/data publisher: Publisher.publish, and its handle's publish_raw
    (the node's path for a compiled run), both record the bytes."""

    def __init__(self) -> None:
        self.msgs: list[bytes] = []
        self.raw = 0  # messages given to handle.publish_raw

    def publish(self, msg: Any) -> None:
        assert isinstance(msg, bytes)
        self.msgs.append(msg)

    @property
    def handle(self) -> _Capture:
        return self

    def __enter__(self) -> None:
        pass

    def __exit__(self, *exc: object) -> None:
        pass

    def publish_raw(self, msg: bytes) -> None:
        self.raw += 1
        self.publish(msg)


@pytest.fixture(scope="module")
def ctx():
    c = Context()
    rclpy.init(context=c, domain_id=DOMAIN)
    yield c
    rclpy.try_shutdown(context=c)


def _stamp(msg: Any, t: float) -> Any:
    sec = math.floor(t)
    msg.header.stamp.sec = int(sec)
    msg.header.stamp.nanosec = min(round((t - sec) * 1e9), 999_999_999)
    msg.header.frame_id = "robot1/imu"
    return msg


def _recording(seed: int = 3) -> list[tuple[str, float, Any]]:
    """(kind, stamp, message or bytes) of a turning, wobbling IMU, in stamp order
    (faults where they would arrive)."""
    rng = np.random.default_rng(seed)
    t0 = 1000.0
    q = np.array([1.0, 0.0, 0.0, 0.0])
    out: list[tuple[str, float, Any]] = []
    n = 7000
    for k in range(n):
        t = t0 + 1e-3 * k
        if k >= 5000:  # time jump back by 10 s (bag loop): a reset after 3 stamps
            t -= 10.0
        w = np.array([0.3 * math.sin(0.7 * k * 1e-3), 0.2, 0.4 * math.cos(0.3 * k * 1e-3)])
        q = quat_wxyz_multiply(q, quat_wxyz_exp(w * 1e-3))
        R = quat_wxyz_to_rotmat(q)
        gyro = w + 0.002 * rng.standard_normal(3) + [0.004, -0.003, 0.002]
        acc = R.T @ [0.0, 0.0, G] + 0.05 * rng.standard_normal(3)
        if k % 10 == 3:
            b = R.T @ B_EARTH + 0.3e-6 * rng.standard_normal(3)
            if 2500 <= k < 3200:
                b = 1.6 * b  # a magnet nearby: disturbed, then the recovery
            m = _stamp(MagneticField(), t - 2e-4)
            m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z = map(float, b)
            out.append(("mag", t - 2e-4, serialize_message(m)))
        if k == 1500:
            gyro = np.array([math.nan, 0.0, 0.0])
        if k == 1700:
            acc = np.zeros(3)
        if k == 1900:
            gyro = np.array([1e3, 0.0, 0.0])  # implausible
        ts = t
        if k == 2001:
            ts = t0 + 1e-3 * 2000  # repeated stamp
        if k == 2203:
            ts = t - 0.5  # late: out of order
        msg = _stamp(Imu(), ts)
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(float, gyro)
        a = msg.linear_acceleration
        a.x, a.y, a.z = map(float, acc)
        buf = serialize_message(msg)
        if k == 1800:
            buf = b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 3)  # malformed
        out.append(("imu", ts, buf))
        if k >= 6500 and k % 20 == 0:  # odometry at the end: compensation, per sample
            o = _stamp(Odometry(), t - 1e-4)
            o.twist.twist.linear.x = 0.5
            out.append(("odom", t - 1e-4, o))
    return out


def _node(ctx: Context) -> AttitudeNode:
    node = AttitudeNode(
        context=ctx,
        namespace="/robot1",
        cli_args=[
            "--ros-args",
            "-p",
            "check_stamps_against_clock:=false",
            "-p",
            "input_poll_period:=0.0",
            "-p",
            "max_input_rate:=1000000.0",  # fed faster than real time: no flood budget
        ],
    )
    node.pub = _Capture()  # type: ignore[assignment]
    return node


def _feed(node: AttitudeNode, rec: list[tuple[str, float, Any]], per_drain_s: float) -> None:
    """The recording through the node's input layer, one drain per ``per_drain_s`` of
    arrival (the order of the recording), as InputStreams takes them."""
    inputs = node.inputs
    by_topic = {e.topic.rsplit("/", 1)[-1]: e for e in inputs._inputs}
    entries = {"imu": by_topic["data_raw"], "mag": by_topic["mag"], "odom": by_topic["odom"]}
    drain: list[Any] = []
    n_per = max(1, round(per_drain_s * 1000))
    imu_count = 0
    for kind, _, msg in rec:
        e = entries[kind]
        got, parsed = inputs._parsed(e, msg)
        key = inputs._record(e, parsed, None, 0.0)
        drain.append((key, (0, len(drain)), e, got))
        imu_count += kind == "imu"
        if imu_count == n_per:
            with inputs.lock:
                inputs._apply(drain)
            drain, imu_count = [], 0
    if drain:
        with inputs.lock:
            inputs._apply(drain)


def _run(ctx: Context, batch: bool, per_drain_s: float = 0.01, spoil: int | None = None):
    node = _node(ctx)
    runs = []
    try:
        if not batch:
            for e in node.inputs._inputs:
                e.batch = None
        else:
            orig = AttitudeService._run_compiled

            def counted(self: AttitudeService, *a: Any) -> Any:
                r = orig(self, *a)
                runs.append(0 if r is None else len(r.indices))
                return r

            node.service._run_compiled = counted.__get__(node.service)  # type: ignore[method-assign]
            if spoil is not None:  # one run's filter output not finite: restored, redone
                f_steps = rincf_fast.RincfFast.steps
                calls = [0]

                def steps(self: rincf_fast.RincfFast, *a: Any) -> Any:
                    q, b, fl, hg = f_steps(self, *a)
                    calls[0] += 1
                    if calls[0] == spoil:
                        q = q.copy()
                        q[len(q) // 2, 0] = math.nan
                    return q, b, fl, hg

                rincf_fast.RincfFast.steps = steps  # type: ignore[method-assign]
        try:
            _feed(node, _recording(), per_drain_s)
        finally:
            if spoil is not None:
                rincf_fast.RincfFast.steps = f_steps  # type: ignore[method-assign]
        # a compiled run publishes through the handle's publish_raw, one message through
        # Publisher.publish
        assert (node.pub.raw > 0) == batch
        status = node.service.status()
        guard = dict(callback_guard(node).counter.counts)
        return list(node.pub.msgs), status, guard, runs, node.service.resets
    finally:
        node.destroy_node()


@pytest.mark.parametrize("per_drain_s", [0.01, 0.003])
def test_batch_path_publishes_what_one_sample_at_a_time_does(ctx, per_drain_s):
    ref, st_ref, g_ref, _, resets = _run(ctx, batch=False, per_drain_s=per_drain_s)
    out, st, g, runs, _ = _run(ctx, batch=True, per_drain_s=per_drain_s)
    assert resets == 1 and int(st_ref["mag_disturbed_samples"]) > 20
    # repeated, late (and the next at the same stamp), 2 before the reset confirms it
    assert st_ref["rejected_imu_time_backwards"] == "4"
    assert g_ref[("imu", "malformed")] == 1
    assert len(out) == len(ref) > 6000
    assert out == ref  # byte for byte: header, estimate, covariance, rates
    assert st == st_ref and g == g_ref
    # most samples went through the compiled runs (not through the per-sample fallback)
    assert sum(runs) > 0.8 * len(ref)
    # and the orientation is right to within 1e-9 rad (what "identical" is held to)
    q_ref = np.array([_quat(m) for m in ref])
    q = np.array([_quat(m) for m in out])
    sign = np.sign(np.sum(q * q_ref, axis=1))[:, None]
    assert 2.0 * np.linalg.norm(q * sign - q_ref, axis=1).max() < 1e-9  # [rad]
    assert np.array_equal(q, q_ref)


def test_a_non_finite_run_is_redone_one_sample_at_a_time(ctx):
    ref, st_ref, g_ref, _, _ = _run(ctx, batch=False)
    out, st, g, runs, _ = _run(ctx, batch=True, spoil=40)
    assert 0 in runs  # the spoiled run was refused and redone
    assert out == ref and st == st_ref and g == g_ref


def _quat(buf: bytes) -> tuple[float, float, float, float]:
    o = deserialize_message(buf, Imu).orientation
    return (o.x, o.y, o.z, o.w)
