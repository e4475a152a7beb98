"""``record``: record topics of a live DDS run into a rosbag2 (MCAP), like ``ros2 bag record``.

Subscribes with ``raw=True`` and writes the serialized CDR as received. Topics are
subscribed as soon as discovery shows a publisher (so the recorder may start
first); QoS follows the publishers (reliable only if every publisher is reliable,
TRANSIENT_LOCAL if every publisher is latched), depth ``--depth``.

Log time of each message (``--timestamps``):

* ``receive`` (default): the reception time DDS reports (system clock) [ns];
* ``header``: the message's own ``header.stamp`` (``rosgraph_msgs/Clock``: its
  ``clock``), falling back to the reception time for types without one — keeps
  the simulator's or the played bag's times exactly.

Stops on SIGINT/SIGTERM, after ``--duration`` seconds, or after ``--max-messages``.

Examples::

    record /robot1/relloc/range_bearing /robot1/odom -o /tmp/run1
    record --all --exclude '^/rosout' -o /tmp/run2 --duration 30 --timestamps header
"""

from __future__ import annotations

import argparse
import re
import signal
import struct
import sys
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosReliability

from relloc_sim.bag.play_cli import message_class
from relloc_sim.bag.writer import BagWriter, qos_profile

#: topics never recorded with --all (ROS infrastructure)
DEFAULT_EXCLUDE = r'^/(rosout|parameter_events)$'


def starts_with_stamp(typestore: Any, msgtype: str) -> bool:
    """True if ``msgtype``'s first field is a std_msgs/Header or builtin_interfaces/Time.

    Its CDR then begins (after the 4-byte encapsulation) with sec int32, nanosec uint32.
    """
    fields = typestore.fielddefs.get(msgtype)
    if not fields or not fields[1]:
        return False
    _name, (_kind, sub) = fields[1][0]
    return sub in ('std_msgs/msg/Header', 'builtin_interfaces/msg/Time')


#: types that are a sequence of header-first messages (``/tf``): their log time with
#: ``--timestamps header`` is the first element's stamp, behind the uint32 length
SEQUENCES_OF_STAMPED = ('tf2_msgs/msg/TFMessage',)


def stamp_offset(typestore: Any, msgtype: str) -> int | None:
    """CDR byte offset of the message's leading stamp (4, or 8 for a sequence of stamped
    messages such as tf2_msgs/TFMessage), or None when it has none."""
    if msgtype in SEQUENCES_OF_STAMPED:
        return 8
    return 4 if starts_with_stamp(typestore, msgtype) else None


def cdr_stamp_ns(data: bytes, offset: int = 4) -> int | None:
    """The Time (sec int32, nanosec uint32) at CDR byte ``offset`` (4: leading), or None."""
    if len(data) < offset + 8:
        return None
    little = data[1] & 1 == 1  # encapsulation: 0x0001 CDR_LE, 0x0000 CDR_BE
    sec, nsec = struct.unpack_from('<iI' if little else '>iI', data, offset)
    if nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


class RecorderNode(Node):
    """Discovers and subscribes the requested topics, writes every message to ``writer``."""

    def __init__(
        self,
        writer: BagWriter,
        topics: list[str],
        *,
        record_all: bool,
        exclude: str | None,
        timestamps: str,
        depth: int,
        discovery_period: float,
    ):
        super().__init__('relloc_record')
        self.writer = writer
        self.wanted = set(topics)
        self.record_all = record_all
        self.exclude = re.compile(exclude) if exclude else None
        self.timestamps = timestamps
        self.depth = depth
        self.subs: dict[str, Any] = {}
        self.types: dict[str, str] = {}
        self.header_stamped: dict[str, int | None] = {}
        self.count = 0
        self._discover()
        self.timer = self.create_timer(discovery_period, self._discover)

    def _want(self, topic: str) -> bool:
        if topic in self.subs:
            return False
        if self.record_all:
            return not (self.exclude and self.exclude.search(topic))
        return topic in self.wanted

    def _qos(self, topic: str) -> tuple[QoSProfile, Any]:
        infos = self.get_publishers_info_by_topic(topic)
        reliable = bool(infos) and all(
            i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos
        )
        latched = bool(infos) and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
        )
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        offered = qos_profile(reliable=reliable, latched=latched, depth=self.depth)
        assert (offered.reliability == QosReliability.RELIABLE) == reliable
        assert (offered.durability == QosDurability.TRANSIENT_LOCAL) == latched
        return qos, offered

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if not self._want(topic) or not types:
                continue
            if not self.get_publishers_info_by_topic(topic):
                continue
            msgtype = types[0]
            if msgtype not in self.writer.typestore.fielddefs:
                self.get_logger().warning(
                    f'{topic}: type {msgtype} unknown to the typestore, skipped'
                )
                self.wanted.discard(topic)
                continue
            qos, offered = self._qos(topic)
            self.writer.add_topic(topic, msgtype, [offered])
            self.types[topic] = msgtype
            self.header_stamped[topic] = stamp_offset(self.writer.typestore, msgtype)

            # two parameters: rclpy passes (serialized bytes, MessageInfo)
            self.subs[topic] = self.create_subscription(
                message_class(msgtype),
                topic,
                self._callback(topic),  # type: ignore[arg-type]
                qos,
                raw=True,
            )
            print(f'record: subscribed {topic} [{msgtype}]', flush=True)

    def _callback(self, topic: str) -> Callable[[bytes, Any], None]:
        def callback(data: bytes, info: Any) -> None:
            self._on_message(topic, data, info)

        return callback

    def _on_message(self, topic: str, data: bytes, info: Any) -> None:
        t_ns = None
        offset = self.header_stamped[topic]
        if self.timestamps == 'header' and offset is not None:
            t_ns = cdr_stamp_ns(data, offset)
        if t_ns is None:
            t_ns = int(info['received_timestamp'])
        self.writer.write_raw(topic, self.types[topic], t_ns, data)
        self.count += 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='record', description=__doc__.split('\n\n')[0])
    p.add_argument('topics', nargs='*', help='topics to record')
    p.add_argument('-o', '--output', required=True, help='bag directory to create')
    p.add_argument('-a', '--all', action='store_true', help='record every discovered topic')
    p.add_argument('--exclude', default=DEFAULT_EXCLUDE, help='regex of topics --all leaves out')
    p.add_argument('--timestamps', choices=('receive', 'header'), default='receive')
    p.add_argument('--duration', type=float, default=None, help='[s] wall time, then stop')
    p.add_argument('--max-messages', type=int, default=None, help='stop after this many')
    p.add_argument('--depth', type=int, default=1000, help='subscription KEEP_LAST depth')
    p.add_argument('--discovery-period', type=float, default=0.1, help='[s] between topic scans')
    p.add_argument('--compress', action='store_true', help='zstd-compress MCAP chunks')
    return p


def main(argv: list[str] | None = None) -> int:
    args, ros_argv = build_parser().parse_known_args(argv)
    if not args.topics and not args.all:
        build_parser().error('name topics or use --all')
    rclpy.init(args=[sys.argv[0], *ros_argv])
    stop = {'flag': False}

    def on_signal(signum: int, frame: Any) -> None:
        stop['flag'] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    writer = BagWriter(args.output, compress=args.compress).open()
    try:
        node = RecorderNode(
            writer,
            list(args.topics),
            record_all=args.all,
            exclude=args.exclude,
            timestamps=args.timestamps,
            depth=args.depth,
            discovery_period=args.discovery_period,
        )
        print('record: ready', flush=True)
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + args.duration if args.duration else float('inf')
        while not stop['flag'] and rclpy.ok() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if args.max_messages is not None and node.count >= args.max_messages:
                break
        executor.remove_node(node)
    finally:
        writer.close()
        n = node.count if node is not None else 0
        print(f'record: wrote {n} messages to {args.output}', flush=True)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
