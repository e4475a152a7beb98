"""attitude_node and relative_pose_node against hostile messages, in-process (issue 20).

The nodes are built in a private rclpy context and their callbacks are called with
constructed messages (no DDS): the repros of issue 20 as regression tests (the node
survives, publishes only finite values, and recovers when good data returns), and a
hypothesis run (derandomized, bounded) that drives every callback with extreme floats,
stamps and ids. "Survives" is checked strictly: no callback may end in the last-resort
guard with an unforeseen exception (``exception_*``); every rejection must carry a
validation reason.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
import rclpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, MagneticField

from relloc_filters.attitude_node import AttitudeNode
from relloc_filters.relative_pose_node import RelativePoseNode
from relloc_filters.rosutil import callback_guard, check_finite_message
from relloc_msgs.msg import RangeBearing

DOMAIN = 79
G = 9.81
B_BODY = 50e-6 * np.array([0.0, 0.5, -math.sqrt(0.75)])  # [T] dip 60°, heading 0


class _Capture:
    """Stands in for a node's publisher: keeps what the node publishes (attitude_node
    publishes serialized sensor_msgs/Imu: kept deserialized by rclpy)."""

    def __init__(self) -> None:
        self.msgs: list[Any] = []

    def publish(self, msg: Any) -> None:
        if isinstance(msg, bytes):
            msg = deserialize_message(msg, Imu)
        self.msgs.append(msg)


@pytest.fixture(scope="module")
def ctx():
    c = Context()
    rclpy.init(context=c, domain_id=DOMAIN)
    yield c
    rclpy.try_shutdown(context=c)


def _now(node) -> float:
    return 1e-9 * node.get_clock().now().nanoseconds


def _stamp(msg: Any, t: float) -> Any:
    sec = math.floor(t)
    msg.header.stamp.sec = int(sec)
    msg.header.stamp.nanosec = min(round((t - sec) * 1e9), 999_999_999)
    return msg


def _imu(t, gyro=(0.0, 0.0, 0.0), acc=(0.0, 0.0, G)) -> Imu:
    m = _stamp(Imu(), t)
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, gyro)
    a = m.linear_acceleration
    a.x, a.y, a.z = map(float, acc)
    return m


def _mag(t, b=B_BODY) -> MagneticField:
    m = _stamp(MagneticField(), t)
    m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z = map(float, b)
    return m


def _odom(t, v=(0.3, 0.0, 0.0), w=(0.0, 0.0, 0.1)) -> Odometry:
    m = _stamp(Odometry(), t)
    tw = m.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = map(float, v)
    tw.angular.x, tw.angular.y, tw.angular.z = map(float, w)
    return m


def _rb(t, tid=2, r=3.0, az=0.3, el=0.0, var=(0.0, 0.0, 0.0)) -> RangeBearing:
    m = _stamp(RangeBearing(), t)
    m.target_id, m.range, m.azimuth, m.elevation = int(tid), float(r), float(az), float(el)
    m.range_variance, m.azimuth_variance, m.elevation_variance = map(float, var)
    return m


def _unforeseen(node) -> dict[tuple[str, str], int]:
    return {k: n for k, n in callback_guard(node).counter.counts.items() if "exception" in k[1]}


def _all_finite(msgs) -> bool:
    for m in msgs:
        try:
            check_finite_message(m)
        except Exception:
            return False
    return True


@pytest.fixture
def att(ctx):
    node = AttitudeNode(context=ctx, namespace="/robot9")
    node.pub = _Capture()
    yield node
    node.destroy_node()


@pytest.fixture
def rel(ctx):
    node = RelativePoseNode(
        context=ctx,
        namespace="/robot9",
        cli_args=["--ros-args", "-p", "target_odom_ids:=[3]", "-p", "init_window:=0.0"],
    )
    node.pub = _Capture()
    yield node
    node.destroy_node()


def _good_attitude(node, t0, n=30):
    for k in range(n):
        t = t0 + 0.01 * k
        node._on_mag(_mag(t))
        node._on_imu(_imu(t))


def _good_relpose(node, t0, n=20):
    for k in range(n):
        t = t0 + 0.05 * k
        node._on_odom(_odom(t))
        node._on_rb(_rb(t, r=3.0 + 0.01 * k))


# ------------------------------------------------------------------ repros
def test_relpose_survives_huge_odometry_rate_and_recovers(rel):
    t0 = _now(rel)
    _good_relpose(rel, t0 - 2.0)
    rel._on_odom(_odom(t0 - 0.9, w=(0.0, 0.0, 1e150)))  # OverflowError in gamma_matrix
    rel._on_odom(_odom(t0 - 0.85, v=(1e308, 0.0, 0.0)))
    _good_relpose(rel, t0 - 0.8, n=10)
    rel._publish()
    assert not _unforeseen(rel)
    assert rel.tracker.rejected["odom_implausible"] == 2
    assert rel.pub.msgs and _all_finite(rel.pub.msgs)
    assert [p.target_id for p in rel.pub.msgs[-1].poses] == [2]


def test_attitude_starts_on_a_degenerate_magnetometer_sample_and_recovers(att):
    t0 = _now(att)
    att._on_mag(_mag(t0 - 1.0, b=(0.0, 0.0, -50e-6)))  # parallel to gravity
    att._on_imu(_imu(t0 - 1.0))
    assert att.service.heading_unknown and len(att.pub.msgs) == 1
    assert att.pub.msgs[0].orientation_covariance[8] >= 3.0  # heading unknown: ~π²/3
    _good_attitude(att, t0 - 0.9)
    assert not att.service.heading_unknown and not _unforeseen(att)
    assert _all_finite(att.pub.msgs) and len(att.pub.msgs) == 31


@pytest.mark.parametrize(
    ("sec", "nanosec", "reason"),
    [
        (0, 0, "stamp_unset"),
        (5, 1_000_000_000, "bad_stamp"),
        (2**31 - 1, 0, "stamp_in_future"),
        (None, 3600, "stamp_in_future"),  # one hour ahead of the clock
        (None, -3600, "stamp_too_old"),
        (100, 0, "stamp_too_old"),
    ],
)
def test_stamps_checked_against_the_clock_before_any_filter(att, rel, sec, nanosec, reason):
    t0 = _now(att)
    _good_attitude(att, t0 - 0.5)
    _good_relpose(rel, t0 - 1.0)
    n_att, q_before = len(att.pub.msgs), att.service.filter.q_wxyz.copy()
    latest = rel.tracker.latest_t
    for node, msgs in (
        (att, (_imu(0.0), _mag(0.0), _odom(0.0))),
        (rel, (_rb(0.0), _odom(0.0), _imu(0.0))),
    ):
        for m in msgs:
            if sec is None:
                _stamp(m, t0 + nanosec)
            else:
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
            cb = {
                Imu: node._on_imu,
                MagneticField: getattr(node, "_on_mag", None),
                Odometry: node._on_odom,
                RangeBearing: getattr(node, "_on_rb", None),
            }[type(m)]
            cb(m)
    assert len(att.pub.msgs) == n_att
    np.testing.assert_array_equal(att.service.filter.q_wxyz, q_before)
    assert rel.tracker.latest_t == latest
    for node, core in ((att, att.service.rejected), (rel, rel.tracker.rejected)):
        reasons = [r for (_, r) in callback_guard(node).counter.counts] + list(core)
        assert any(reason in r for r in reasons), (node.get_name(), reasons)
    _good_attitude(att, _now(att) - 0.05, n=3)  # and good data goes on
    assert len(att.pub.msgs) == n_att + 3


def test_flood_is_rate_limited_per_topic(ctx):
    node = AttitudeNode(
        context=ctx, namespace="/robot8", cli_args=["--ros-args", "-p", "max_input_rate:=100.0"]
    )
    node.pub = _Capture()
    try:
        t0 = _now(node) - 0.5
        for k in range(500):  # 500 messages at once, 5 s of data for a 100 Hz budget
            node._on_imu(_imu(t0 + 1e-4 * k))
        limited = callback_guard(node).counter.counts[("imu", "rate_exceeded")]
        assert 400 <= limited <= 490  # burst of 0.2 s = 20 messages, plus refill
        node._on_mag(_mag(t0 + 0.06))  # another topic is not starved
        assert node.service.mag_accepted + int(node.service._mag is not None) >= 1
    finally:
        node.destroy_node()


# --------------------------------------------------------------- hypothesis
SETTINGS = settings(
    derandomize=True,
    max_examples=40,
    deadline=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.function_scoped_fixture,
    ],
)
wild = st.one_of(
    st.floats(-5.0, 5.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e150, -1e300, 1e308, math.nan, math.inf, -math.inf]),
)
vec3 = st.tuples(wild, wild, wild)
# stamps: near the clock (the usual case), far off, or raw extreme (sec, nanosec) pairs
stamp = st.one_of(
    st.tuples(st.just("rel"), st.floats(-0.3, 0.05)),
    st.tuples(st.just("rel"), st.sampled_from([-3600.0, 3600.0, -6.0, 0.6, 1e6])),
    st.tuples(
        st.just("raw"),
        st.tuples(
            st.sampled_from([0, 1, -1, 2**31 - 1, -(2**31)]),
            st.sampled_from([0, 999_999_999, 1_000_000_000, 2**32 - 1]),
        ),
    ),
)
ident = st.one_of(st.integers(1, 4), st.integers(0, 65535))


def _apply_stamp(m: Any, s: Any, now: float) -> Any:
    kind, v = s
    if kind == "rel":
        return _stamp(m, now + v)
    m.header.stamp.sec, m.header.stamp.nanosec = v
    return m


att_op = st.one_of(
    st.tuples(st.just("imu"), stamp, vec3, vec3),
    st.tuples(st.just("mag"), stamp, vec3),
    st.tuples(st.just("odom"), stamp, vec3, vec3),
    st.tuples(
        st.just("diag"),
    ),
)


@SETTINGS
@given(ops=st.lists(att_op, min_size=1, max_size=25))
def test_attitude_callbacks_with_extreme_inputs(att, ops):
    att.pub.msgs.clear()
    now = _now(att)
    for op in ops:
        if op[0] == "imu":
            att._on_imu(_apply_stamp(_imu(0.0, op[2], op[3]), op[1], now))
        elif op[0] == "mag":
            att._on_mag(_apply_stamp(_mag(0.0, op[2]), op[1], now))
        elif op[0] == "odom":
            att._on_odom(_apply_stamp(_odom(0.0, op[2], op[3]), op[1], now))
        else:
            att._diagnostics()
    assert not _unforeseen(att)
    assert _all_finite(att.pub.msgs)


rel_op = st.one_of(
    st.tuples(st.just("rb"), stamp, ident, wild, wild, wild, vec3),
    st.tuples(st.just("odom"), stamp, vec3, vec3, wild),
    st.tuples(st.just("imu"), stamp, st.tuples(wild, wild, wild, wild), wild),
    st.tuples(st.just("tv"), stamp, vec3, vec3, wild),
    st.tuples(
        st.just("publish"),
    ),
)


@SETTINGS
@given(ops=st.lists(rel_op, min_size=1, max_size=25))
def test_relative_pose_callbacks_with_extreme_inputs(rel, ops):
    rel.pub.msgs.clear()
    now = _now(rel)
    for op in ops:
        if op[0] == "rb":
            _, s, tid, r, az, el, var = op
            rel._on_rb(_apply_stamp(_rb(0.0, tid, r, az, el, var), s, now))
        elif op[0] in ("odom", "tv"):
            m = _apply_stamp(_odom(0.0, op[2], op[3]), op[1], now)
            m.twist.covariance[0] = m.twist.covariance[35] = float(op[4])
            (rel._on_odom if op[0] == "odom" else lambda x: rel._on_target_odom(3, x))(m)
        elif op[0] == "imu":
            m = _apply_stamp(_imu(0.0), op[1], now)
            o = m.orientation
            o.x, o.y, o.z, o.w = map(float, op[2])
            m.orientation_covariance[0] = float(op[3])
            rel._on_imu(m)
        else:
            rel._publish()
            rel._diagnostics()
    rel._publish()
    assert not _unforeseen(rel)
    assert _all_finite(rel.pub.msgs)


def test_after_the_hypothesis_runs_good_data_still_flows(att, rel):
    time.sleep(0.6)  # past any stamp the runs may have accepted (max_stamp_future 0.5)
    _good_attitude(att, _now(att) - 0.35)
    assert len(att.pub.msgs) >= 25
    _good_relpose(rel, _now(rel) - 1.0)
    rel._publish()
    assert rel.pub.msgs and rel.pub.msgs[-1].poses


def test_id_flood_is_reported_in_diagnostics(ctx):
    node = RelativePoseNode(
        context=ctx, namespace="/robot7", cli_args=["--ros-args", "-p", "max_pending:=4"]
    )
    node.diag_pub = _Capture()
    try:
        t0 = _now(node) - 0.5
        node._on_odom(_odom(t0))
        for tid in range(10, 30):
            node._on_rb(_rb(t0 + 0.001 * tid, tid=tid))
        assert len(node.tracker._pending) == 4
        node._diagnostics()
        st, inputs = node.diag_pub.msgs[-1].status  # the node's entry, then its inputs'
        values = {kv.key: kv.value for kv in st.values}
        assert st.level == st.WARN and "id tables full" in st.message
        assert values["accepted_pending_evicted"] == "16"
        assert inputs.name.endswith(": inputs")
    finally:
        node.destroy_node()
