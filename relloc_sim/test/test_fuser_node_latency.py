"""fuser_node latency: an estimate published at a tick includes every input received before it.

rclpy's executor runs a ready timer before the ready subscriptions of the same wait and
takes one message per subscription per wait, so a publishing tick that finds inputs
queued (node busy or descheduled, a burst of fixes) would publish without them, and they
would wait one whole period (in bench/latency_dds.py's 50 Hz set-up on 2 loaded cores,
20-50 % of the fixes were queued at a tick). The node drains its input subscriptions at
the start of each tick. Here a FuserNode runs in this process, its executor is not spun
while inputs are queued, then one ``spin_once`` runs the publish timer: the estimate it
publishes must contain them. The drained inputs go through the normal callbacks in
stamp order (late fixes applied at their stamp by the fuser, late odometry clamped,
stale inputs rejected). With ``publish_rate``
0 an estimate is published from the callback that applied a fix, with no timer.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

pytest.importorskip("rclpy")
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data

from relloc_fuser.fuser_node import FuserNode
from relloc_fuser.msg_conv import sec_to_stamp, stamp_to_sec
from relloc_msgs.msg import RangeBearing, RelativePoseArray

procs = pytest.importorskip("relloc_sim.procs")

DOMAIN = 163


class Rig:
    """A FuserNode (robot 1, 10 Hz estimates) and a probe node feeding and watching it."""

    def __init__(self, publish_rate: float = 10.0) -> None:
        self.node = FuserNode(
            parameter_overrides=[Parameter("publish_rate", Parameter.Type.DOUBLE, publish_rate)]
        )
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self.node)
        self.probe = rclpy.create_node("latency_probe")
        self.pex = SingleThreadedExecutor()
        self.pex.add_node(self.probe)
        q = qos_profile_sensor_data
        self.rb_pub = self.probe.create_publisher(RangeBearing, "relloc/range_bearing", q)
        self.odom_pub = self.probe.create_publisher(Odometry, "odom", q)
        self.t0 = 0.0
        self.seen: list[float] = []
        self.probe.create_subscription(
            RangeBearing, "relloc/range_bearing", lambda m: self.seen.append(1.0), q
        )
        self.seen_odom: list[float] = []
        self.probe.create_subscription(Odometry, "odom", lambda m: self.seen_odom.append(1.0), q)
        self.est: list[RelativePoseArray] = []
        self.probe.create_subscription(
            RelativePoseArray, "relloc/estimates", lambda m: self.est.append(m), 10
        )
        assert procs.wait_for(
            lambda: (
                self.rb_pub.get_subscription_count() >= 2
                and self.odom_pub.get_subscription_count() >= 2
            ),
            timeout=10.0,
        )

    def start_at(self, t: float) -> None:
        """Stamps below are ``t0 + t``; t0 puts the test's stamps near t just behind the
        node clock (the node rejects inputs stamped far from it, issue 20)."""
        self.t0 = self.node.get_clock().now().nanoseconds * 1e-9 - t

    def fix(self, t: float, target: int) -> None:
        m = RangeBearing()
        m.header.stamp = sec_to_stamp(self.t0 + t)
        m.header.frame_id = "robot1/base_stabilized"
        m.observer_id, m.target_id = 1, target
        m.range, m.azimuth, m.elevation = 2.0 + 0.5 * target, 0.3 * target, 0.0
        m.range_variance, m.azimuth_variance, m.elevation_variance = 1e-4, 4e-6, 4e-6
        self.rb_pub.publish(m)

    def odom(self, t: float) -> None:
        m = Odometry()
        m.header.stamp = sec_to_stamp(self.t0 + t)
        m.header.frame_id = "robot1/odom"
        self.odom_pub.publish(m)

    def queued(self, n_fix: int, n_odom: int) -> None:
        """Wait until the probe has received them (the node's readers have them too)."""
        assert procs.spin_until(
            self.probe,
            lambda: len(self.seen) >= n_fix and len(self.seen_odom) >= n_odom,
            timeout=5.0,
            executor=self.pex,
        )
        time.sleep(0.15)  # also lets the 10 Hz publish timer become due

    def tick(self) -> RelativePoseArray:
        """One executor step of the node: the due publish timer runs first."""
        n = len(self.est)
        self.ex.spin_once(timeout_sec=0.0)
        for _ in range(10):  # a step that ran another handler (the 1 Hz broadcast tick,
            # a subscription whose message a drain took): the publish tick is one of the next
            if procs.spin_until(
                self.probe, lambda: len(self.est) > n, timeout=0.3, executor=self.pex
            ):
                break
            self.ex.spin_once(timeout_sec=0.2)
        assert procs.spin_until(
            self.probe, lambda: len(self.est) > n, timeout=5.0, executor=self.pex
        ), "no estimate published at the tick"
        return self.est[-1]

    def close(self) -> None:
        self.ex.shutdown()
        self.pex.shutdown()
        self.probe.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def rig() -> Iterator[Rig]:
    rclpy.init(domain_id=DOMAIN)
    r = Rig()
    try:
        yield r
    finally:
        r.close()
        rclpy.try_shutdown()


def test_tick_includes_inputs_queued_before_it(rig: Rig) -> None:
    rig.start_at(101.0)
    rig.odom(100.0)
    # two fixes (two scans) per robot: the fuser publishes a robot once seen twice
    for t in (100.02, 100.05):
        rig.fix(t, 2)
        rig.fix(t + 0.01, 3)
    rig.queued(4, 1)
    est = rig.tick()
    # without the drain the timer runs before the queued inputs: nothing to publish yet
    assert sorted(p.target_id for p in est.poses) == [2, 3]
    assert abs(stamp_to_sec(est.header.stamp) - rig.t0 - 100.06) < 1e-5
    assert rig.node.inputs_applied_at_tick == 5
    # then spinning as usual: the executor's handlers that find their message taken do
    # nothing, and later fixes reach an estimate
    rig.fix(100.2, 4)
    rig.fix(100.25, 4)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and 4 not in {p.target_id for p in rig.est[-1].poses}:
        rig.ex.spin_once(timeout_sec=0.02)
        rig.pex.spin_once(timeout_sec=0.0)
    assert sorted(p.target_id for p in rig.est[-1].poses) == [2, 3, 4]
    assert rig.node.fuser.rejected.total() == 0
    assert sum(rig.node.rejected.values()) == 0


def test_drained_inputs_apply_in_stamp_order_and_stamp_checks(rig: Rig) -> None:
    rig.start_at(201.0)
    rig.fix(200.0, 2)  # first sightings (a robot is published once seen in two scans)
    rig.fix(200.01, 3)
    rig.odom(200.2)
    rig.fix(200.1, 2)  # received after the odometry, stamped before it
    rig.fix(200.05, 3)  # received last, stamped first
    rig.queued(4, 1)
    est = rig.tick()
    # taken together and applied in stamp order: nothing is late, nothing clamped
    assert sorted(p.target_id for p in est.poses) == [2, 3]
    assert abs(stamp_to_sec(est.header.stamp) - rig.t0 - 200.2) < 1e-5
    assert rig.node.rejected["late_clamped"] == 0
    assert rig.node.fuser.rejected["measurement_late"] == 0
    assert rig.node.inputs_applied_at_tick == 5
    # arriving after the fuser moved on: within reorder_tolerance (0.2 s) applied at
    # their own stamps (the fuser's out-of-sequence update), older ones rejected
    rig.fix(200.08, 4)
    rig.fix(200.1, 4)
    rig.fix(199.5, 5)
    rig.queued(7, 1)
    est = rig.tick()
    assert sorted(p.target_id for p in est.poses) == [2, 3, 4]
    assert rig.node.fuser.rejected["measurement_late"] == 2
    assert rig.node.rejected["late_clamped"] == 0
    assert rig.node.rejected["measurement_stale"] == 1


def test_publish_rate_zero_publishes_from_the_fix_callback() -> None:
    rclpy.init(domain_id=DOMAIN)
    r = Rig(publish_rate=0.0)
    try:
        r.start_at(301.0)
        r.odom(300.0)
        r.queued(0, 1)
        r.ex.spin_once(timeout_sec=0.5)  # odometry alone changes no estimate: none
        assert not procs.spin_until(r.probe, lambda: bool(r.est), timeout=0.3, executor=r.pex)
        for k, target in enumerate((2, 3)):
            r.fix(300.02 + 0.01 * k, target)  # a robot is published once seen twice
            r.fix(300.05 + 0.01 * k, target)
            r.queued(2 * (k + 1), 1)
            # the subscription callback (not a timer: there is none) publishes
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and not (
                r.est and target in {p.target_id for p in r.est[-1].poses}
            ):
                r.ex.spin_once(timeout_sec=0.05)
                r.pex.spin_once(timeout_sec=0.0)
            assert r.est and target in {p.target_id for p in r.est[-1].poses}
            assert abs(stamp_to_sec(r.est[-1].header.stamp) - r.t0 - 300.05 - 0.01 * k) < 1e-5
    finally:
        r.close()
        rclpy.try_shutdown()
