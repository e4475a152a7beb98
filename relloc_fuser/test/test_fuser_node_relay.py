"""fuser_node with fusion:=relay in-process: increment packets out and in (issue 16).

Robot 1's node publishes its own increments on /relloc/increments (captured
here), signed with the team key; a packet of library peer robot 2 is logged
once (a repeated copy is a duplicate); unsigned and forged packets are refused
and counted by reason.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from nav_msgs.msg import Odometry  # noqa: E402

from relloc_fuser.auth import TeamKey  # noqa: E402
from relloc_fuser.core.relay import IncrementPacket, RelayFilter  # noqa: E402
from relloc_fuser.fuser_node import FuserNode  # noqa: E402
from relloc_fuser.msg_conv import increments_from_msg, increments_to_msg, sec_to_stamp  # noqa: E402

SECRET = bytes(range(11, 43))
KEY = TeamKey(SECRET)


@pytest.fixture
def node(tmp_path: Path) -> Iterator[FuserNode]:
    p = tmp_path / "team.key"
    p.write_text(SECRET.hex() + "\n")
    os.chmod(p, 0o600)
    args = ["-p", "robot_id:=1", "-p", f"team_key_file:={p}", "-p", "fusion:=relay"]
    rclpy.init(args=["--ros-args", *args])
    n = FuserNode()
    try:
        yield n
    finally:
        n.destroy_node()
        rclpy.try_shutdown()


def test_relay_packets_out_and_in(node: FuserNode) -> None:
    sent: list[Any] = []
    node.inc_pub.publish = sent.append  # type: ignore[method-assign]
    t0 = node.get_clock().now().nanoseconds * 1e-9
    for k in range(4):
        o = Odometry()
        o.header.stamp = sec_to_stamp(t0 + 0.05 * k)
        o.twist.twist.linear.x = 0.2
        node._on_odom(o)
    node._release_odometry(t0 + 10.0)
    node._broadcast()  # the list must not take the queued increments (TrackList has no field)
    node._send_increments()
    assert sent, "no increment packet published"
    out = increments_from_msg(sent[-1], SECRET, KEY.key_id)
    assert isinstance(out, IncrementPacket) and out.sender_id == 1
    assert all(i.origin == 1 for i in out.increments) and len(out.increments) >= 1

    peer = RelayFilter(2)
    t = node.fuser.t or t0
    for k in range(3):
        peer.own_odometry(t - 0.1 + 0.05 * k, np.array([0.1, 0.0, 0.0, 0.0]), np.full(4, 1e-6))
    pkt = IncrementPacket(2, t, peer.take_outgoing(), (1,))
    msg = increments_to_msg(pkt, "robot2/base_stabilized", SECRET, KEY.key_id)
    node._on_increments(msg)
    relay = node.fuser.relay
    assert relay is not None and relay.counters["increment_fused"] == 3
    node._on_increments(msg)  # the same packet again (second path, or a replay)
    assert relay.counters["increment_fused"] == 3 and relay.counters["increment_duplicate"] == 3
    diags: list[Any] = []
    node.diag_pub.publish = diags.append  # type: ignore[method-assign]
    node._diagnostics()
    kv = {v.key: v.value for st in diags[-1].status for v in st.values}
    assert kv["relay_increment_fused"] == "3" and kv["relay_increment_duplicate"] == "3"
    node._on_increments(increments_to_msg(pkt, "robot2/base_stabilized"))
    forged = increments_to_msg(pkt, "robot2/base_stabilized", SECRET, KEY.key_id)
    forged.values[0] = 9.0
    node._on_increments(forged)
    rej = node.intake.rejected
    assert rej["increments_unsigned"] == 1 and rej["increments_forged"] == 1


def test_relayed_fix_bounds_the_levelling_error(node: FuserNode) -> None:
    """A fix in base_link levelled with an attitude of known tilt covariance: the local
    fuser gets R with the tilt share and the bearing bias once (rangebearing.to_stabilized,
    relay.bearing_bias_covariance), the relayed increment R + (n − 1)·R_c
    (relay.SharedErrorBound); a fix already in base_stabilized has no levelling error
    and shares only the bearing bias."""
    from sensor_msgs.msg import Imu

    from relloc_filters.geometry import skew
    from relloc_filters.rangebearing import tilt_covariance
    from relloc_fuser.core.relay import bearing_bias_covariance, sight_R
    from relloc_msgs.msg import RangeBearing

    t0 = node.get_clock().now().nanoseconds * 1e-9
    imu = Imu()
    imu.header.stamp = sec_to_stamp(t0)
    imu.orientation.w = 1.0
    imu.orientation_covariance = [1e-5, 0, 0, 0, 1e-5, 0, 0, 0, 1e-3]
    node._on_imu(imu)
    o = Odometry()
    o.header.stamp = sec_to_stamp(t0)
    node._on_odom(o)
    m = RangeBearing()
    m.header.stamp = sec_to_stamp(t0 + 0.01)
    m.header.frame_id = "robot1/base_link"
    m.observer_id, m.target_id, m.range, m.azimuth = 1, 2, 5.0, 0.3
    m.range_variance, m.azimuth_variance, m.elevation_variance = 1e-4, 4e-6, 4e-6
    meas = node._measurement(m, t0 + 0.01)
    assert meas is not None and meas.R_correlated is not None
    Y = skew(meas.z)
    B = bearing_bias_covariance(meas.z, node.bearing_bias_sigma)
    assert node.bearing_bias_sigma == pytest.approx(np.radians(0.1))  # the shipped default
    Rt = Y @ tilt_covariance([1.0, 0, 0, 0], np.array(imu.orientation_covariance)) @ Y.T
    Rc = Rt + B
    np.testing.assert_allclose(meas.R_correlated, Rc, atol=1e-15)
    assert Rt[2, 2] == pytest.approx(25.0 * 1e-5, rel=1e-6)  # (r σ_tilt)² along z
    # the bias: (r σ_b)² across the line of sight, nothing along it
    u = meas.z / np.linalg.norm(meas.z)
    assert u @ B @ u == pytest.approx(0.0, abs=1e-15)
    assert np.trace(B) == pytest.approx(2.0 * 25.0 * node.bearing_bias_sigma**2, rel=1e-9)
    relay = node.fuser.relay
    assert relay is not None
    relay.take_outgoing()
    node._on_rb(m)
    (inc,) = relay.take_outgoing()
    n = 40.0  # one fix in 1 s of assumed history, 2τ = 40 s
    np.testing.assert_allclose(sight_R(inc), meas.R + (n - 1.0) * Rc, rtol=1e-5, atol=1e-12)
    m.header.frame_id = "robot1/base_stabilized"
    m.header.stamp = sec_to_stamp(t0 + 0.02)
    stab = node._measurement(m, t0 + 0.02)
    assert stab is not None and stab.R_correlated is not None
    np.testing.assert_allclose(stab.R_correlated, B, atol=1e-15)
    node._on_rb(m)
    (inc,) = relay.take_outgoing()
    n = 2.0 * 20.0 * 2.0  # two fixes in the 1 s of assumed history
    np.testing.assert_allclose(sight_R(inc), stab.R + (n - 1.0) * B, rtol=1e-5, atol=1e-12)
