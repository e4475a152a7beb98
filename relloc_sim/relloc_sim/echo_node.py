"""echo_node: subscribe to one robot's relative measurements and log them.

A small diagnostic tool (and the consumer of the first end-to-end DDS test):
in namespace ``/robotN`` it subscribes ``relloc/range_bearing``
(relloc_msgs/RangeBearing, best-effort sensor QoS) and logs, once per
``report_period`` seconds, how many measurements arrived per target and the
latest one. On shutdown it prints a final line
``echo_node summary: <count> RangeBearing on <topic> from targets [...]``.
"""

from __future__ import annotations

import collections

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from relloc_filters.rosutil import spin
from relloc_msgs.msg import RangeBearing


class EchoNode(Node):
    """Counts and logs RangeBearing messages; keeps no other state."""

    def __init__(self) -> None:
        super().__init__("echo_node")
        self.declare_parameter(
            "report_period",
            1.0,
            ParameterDescriptor(description="Seconds between log lines (> 0)."),
        )
        period = float(self.get_parameter("report_period").value)
        if period <= 0.0:
            raise ValueError(f"report_period must be > 0, got {period}")
        self.counts: collections.Counter[int] = collections.Counter()
        self.last: RangeBearing | None = None
        self.sub = self.create_subscription(
            RangeBearing, "relloc/range_bearing", self._on_measurement, qos_profile_sensor_data
        )
        self.timer = self.create_timer(period, self._report)

    def _on_measurement(self, msg: RangeBearing) -> None:
        self.counts[int(msg.target_id)] += 1
        self.last = msg

    def _report(self) -> None:
        if self.last is None:
            return
        m = self.last
        self.get_logger().info(
            f"{sum(self.counts.values())} RangeBearing so far; latest {m.observer_id}->"
            f"{m.target_id}: r={m.range:.3f} m az={m.azimuth:.3f} rad el={m.elevation:.3f} rad "
            f"frame={m.header.frame_id}"
        )

    def summary(self) -> str:
        return (
            f"echo_node summary: {sum(self.counts.values())} RangeBearing on "
            f"{self.sub.topic_name} from targets {sorted(self.counts)}"
        )


def _print_summary(node: EchoNode) -> None:
    print(node.summary(), flush=True)


def main(args: list[str] | None = None) -> None:
    spin(EchoNode, args, on_exit=_print_summary)


if __name__ == "__main__":
    main()
