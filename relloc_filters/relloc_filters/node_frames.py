"""Frame parameters of the estimator nodes and their range/bearing conversion (rclpy glue).

relative_pose_node and fuser_node declare the same frame parameters with
:func:`declare_frame_parameters` and convert ``relloc_msgs/RangeBearing`` with the
same :class:`~relloc_filters.rangebearing.RangeBearingConverter`
(:mod:`relloc_filters.rangebearing` has the frames and the unknown-variance
defaults). Names are ``{id}`` patterns, ``{id}`` = this robot's id, ``{target}``
= the neighbour's id:

``base_frame`` (``robot{id}/base_link``), ``stabilized_frame``
(``robot{id}/base_stabilized``), ``sensor_frame`` (``robot{id}/relloc_sensor``)
    frames a fix may arrive in (others are rejected, ``unknown_frame``);
``sensor_mount`` [x, y, z, roll, pitch, yaw] ([m], [rad], Z-Y-X)
    pose of ``sensor_frame`` in ``base_frame``, used while ``/tf_static`` has none
    (diagnostics ``sensor_mount_source`` says which one is in use);
``neighbour_frame``
    child frame of each neighbour's transform on ``/tf`` (with ``publish_tf``), and
    of its ``nav_msgs/Odometry``; the two nodes default to different names so that
    both can run at once (a TF frame has one parent publisher);
``neighbour_odom_topic``
    the per-neighbour ``nav_msgs/Odometry`` topic (relative name), different per node
    for the same reason (fuser_node ``relloc/neighbours/robot{target}/odom``,
    relative_pose_node ``relloc/relative_poses/robot{target}/odom``).

All read-only: the frames name the node's outputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import TransformStamped
from numpy.typing import ArrayLike
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from relloc_filters.rangebearing import (
    DEFAULT_BASE_FRAME,
    DEFAULT_SENSOR_FRAME,
    DEFAULT_STABILIZED_FRAME,
    FrameNames,
    RangeBearingConverter,
    SensorMount,
    frame_name,
)
from relloc_filters.tfbuffer import StaticTfBuffer, Transform

#: neighbour frame of fuser_node's estimates (robot_localization-like: the estimator's name)
FUSER_NEIGHBOUR_FRAME = "robot{id}/relloc/robot{target}"
#: neighbour frame of relative_pose_node's estimates
RELPOSE_NEIGHBOUR_FRAME = "robot{id}/relloc_iekf/robot{target}"
#: per-neighbour odometry topics (relative; two nodes in one namespace must differ)
FUSER_NEIGHBOUR_ODOM = "relloc/neighbours/robot{target}/odom"
RELPOSE_NEIGHBOUR_ODOM = "relloc/relative_poses/robot{target}/odom"


def frame_parameter_table(
    neighbour_frame: str, neighbour_odom: str
) -> list[tuple[str, object, str, ParameterType]]:
    """(name, default, description, type) of the frame parameters (all read-only)."""
    s, da, b = (
        ParameterType.PARAMETER_STRING,
        ParameterType.PARAMETER_DOUBLE_ARRAY,
        ParameterType.PARAMETER_BOOL,
    )
    return [
        ("base_frame", DEFAULT_BASE_FRAME, "body frame {L} ({id} = robot_id)", s),
        (
            "stabilized_frame",
            DEFAULT_STABILIZED_FRAME,
            "zero-roll-pitch frame {L*} of the estimates (thesis §3.3.4)",
            s,
        ),
        ("sensor_frame", DEFAULT_SENSOR_FRAME, "relloc sensor array frame {S}", s),
        (
            "sensor_mount",
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            "[m, rad] x y z roll pitch yaw of sensor_frame in base_frame (Z-Y-X); "
            "used while /tf_static has no sensor_frame -> base_frame",
            da,
        ),
        (
            "neighbour_frame",
            neighbour_frame,
            "child frame of each neighbour on /tf and its odometry ({target} = its id)",
            s,
        ),
        (
            "neighbour_odom_topic",
            neighbour_odom,
            "nav_msgs/Odometry topic of each neighbour ({target} = its id)",
            s,
        ),
        ("publish_tf", False, "broadcast neighbour transforms on /tf", b),
    ]


@dataclass(frozen=True)
class FrameConfig:
    """The frame parameters of one node, with the robot id substituted."""

    robot_id: int
    names: FrameNames
    mount: SensorMount
    neighbour_pattern: str
    publish_tf: bool
    odom_pattern: str

    def neighbour(self, target_id: int) -> str:
        """Frame of neighbour ``target_id`` (``robot1/relloc/robot2``)."""
        return frame_name(self.neighbour_pattern, self.robot_id).replace(
            "{target}", str(int(target_id))
        )

    def odom_topic(self, target_id: int) -> str:
        """Odometry topic of neighbour ``target_id`` (``relloc/neighbours/robot2/odom``)."""
        return frame_name(self.odom_pattern, self.robot_id).replace("{target}", str(int(target_id)))

    def converter(self) -> RangeBearingConverter:
        """A converter for these frames with the parameter mounting."""
        return RangeBearingConverter(self.names, self.mount)


def declare_frame_parameters(
    node: Node, robot_id: int, neighbour_frame: str, neighbour_odom: str
) -> FrameConfig:
    """Declare the frame parameters on ``node`` (read-only) and read them."""
    for name, default, text, ptype in frame_parameter_table(neighbour_frame, neighbour_odom):
        node.declare_parameter(
            name, default, ParameterDescriptor(type=ptype, description=text, read_only=True)
        )
    g = node.get_parameter
    mount = [float(v) for v in g("sensor_mount").value]
    if len(mount) != 6:
        raise ValueError(f"sensor_mount needs 6 values (x y z roll pitch yaw), got {len(mount)}")
    names = FrameNames.for_robot(
        robot_id,
        str(g("base_frame").value),
        str(g("stabilized_frame").value),
        str(g("sensor_frame").value),
    )
    if len({names.base, names.stabilized, names.sensor}) != 3:
        raise ValueError(f"base, stabilized and sensor frames must differ: {names}")
    pattern = str(g("neighbour_frame").value)
    odom = str(g("neighbour_odom_topic").value)
    for name, value in (("neighbour_frame", pattern), ("neighbour_odom_topic", odom)):
        if "{target}" not in value:
            raise ValueError(f"{name} must contain {{target}}: {value!r}")
    return FrameConfig(
        robot_id,
        names,
        SensorMount.from_xyz_rpy(
            mount[0], mount[1], mount[2], mount[3], mount[4], mount[5], source="parameters"
        ),
        pattern,
        bool(g("publish_tf").value),
        odom,
    )


# ------------------------------------------------------------------ TF (REP 105)

#: QoS of /tf (tf2_ros' TransformBroadcaster: reliable, volatile, depth 100)
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: QoS of /tf_static (tf2_ros' StaticTransformBroadcaster: reliable, transient local)
TF_STATIC_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def tf_message_type() -> Any:
    """``tf2_msgs/msg/TFMessage``; RuntimeError naming the fix when it is not installed."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError as exc:
        raise RuntimeError(
            "tf2_msgs is not installed: run scripts/setup.sh (it builds compat/tf2_msgs "
            "when the ROS installation has none)"
        ) from exc
    return TFMessage


def transform_stamped(
    t: float, parent: str, child: str, translation: ArrayLike, q_wxyz: ArrayLike
) -> TransformStamped:
    """geometry_msgs/TransformStamped: pose of ``child`` in ``parent`` at time ``t`` [s]."""
    m = TransformStamped()
    sec = math.floor(t)
    m.header.stamp.sec = int(sec)
    m.header.stamp.nanosec = min(round((t - sec) * 1e9), 999_999_999)
    m.header.frame_id = parent
    m.child_frame_id = child
    x, y, z = (float(v) for v in np.asarray(translation, dtype=float).reshape(3))
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = x, y, z
    w, qx, qy, qz = (float(v) for v in np.asarray(q_wxyz, dtype=float).reshape(4))
    r = m.transform.rotation
    r.w, r.x, r.y, r.z = w, qx, qy, qz
    return m


class TfBroadcaster:
    """Publishes ``tf2_msgs/TFMessage`` on ``/tf`` (tf2_ros is not in the wheels)."""

    def __init__(self, node: Node) -> None:
        self._pub = node.create_publisher(tf_message_type(), "/tf", TF_QOS)

    def send(self, transforms: list[TransformStamped]) -> None:
        if transforms:
            self._pub.publish(tf_message_type()(transforms=transforms))


class SensorMountFromTf:
    """Keeps ``/tf_static`` in a :class:`~relloc_filters.tfbuffer.StaticTfBuffer` and
    hands the ``sensor_frame → base_frame`` mounting to ``on_mount`` when it appears or
    changes. Without tf2_msgs the parameter mounting stays (logged once)."""

    def __init__(
        self, node: Node, names: FrameNames, on_mount: Callable[[SensorMount], None]
    ) -> None:
        self.buffer = StaticTfBuffer()
        self._names = names
        self._on_mount = on_mount
        self._node = node
        self._last: Transform | None = None
        node.get_logger().info(
            f"sensor mounting {names.sensor} in {names.base}: parameter sensor_mount until "
            "/tf_static has it (diagnostics: sensor_mount_source)"
        )
        try:
            msg_type = tf_message_type()
        except RuntimeError as exc:
            node.get_logger().warning(f"{exc}; sensor mounting from parameters only")
            return
        node.create_subscription(msg_type, "/tf_static", self._on_static, TF_STATIC_QOS)

    def _on_static(self, msg: Any) -> None:
        for ts in msg.transforms:
            tr, q = ts.transform.translation, ts.transform.rotation
            try:
                tf = Transform.of([tr.x, tr.y, tr.z], [q.w, q.x, q.y, q.z])
                self.buffer.set(ts.header.frame_id, ts.child_frame_id, tf)
            except ValueError:
                continue  # a malformed transform names no usable frame pair
        found = self.buffer.lookup(self._names.base, self._names.sensor)
        if found is None or (
            self._last is not None
            and np.allclose(found.translation, self._last.translation)
            and np.allclose(found.q_wxyz, self._last.q_wxyz)
        ):
            return
        self._last = found
        mount = SensorMount.from_quaternion(found.translation, found.q_wxyz, source="tf")
        self._node.get_logger().info(
            f"sensor mounting {self._names.sensor} in {self._names.base} from /tf_static: "
            f"t = {np.round(found.translation, 4).tolist()} m"
        )
        self._on_mount(mount)


# ------------------------------------------------------- standard neighbour outputs


class NeighbourOutputs:
    """The estimates as ROS users plug them in, beside the relloc arrays.

    From each published ``relloc_msgs/RelativePoseArray``:

    * ``neighbour_odom_topic`` (nav_msgs/Odometry) per neighbour M:
      header = the array's (stamp, ``stabilized_frame``), child_frame_id =
      ``neighbour_frame``; pose with covariance = the relative pose in
      ``stabilized_frame`` (6x6 over x, y, z, roll, pitch, yaw); twist with
      covariance = the neighbour's own velocity and turn rate in its frame
      (the thesis state v_i, ω_i), as nav_msgs expects the twist in child_frame_id;
    * with ``publish_tf``, one ``/tf`` message with ``stabilized_frame →
      neighbour_frame`` for every neighbour not LOST (robot_localization style).
    """

    def __init__(self, node: Node, frames: FrameConfig, lost_status: int) -> None:
        self._node = node
        self._frames = frames
        self._lost = lost_status
        self._odom: dict[int, Any] = {}
        self.tf = TfBroadcaster(node) if frames.publish_tf else None

    def publish(self, msg: Any) -> None:
        """Publish the outputs of one RelativePoseArray ``msg``."""
        from nav_msgs.msg import Odometry

        transforms = []
        for rp in msg.poses:
            tid = int(rp.target_id)
            pub = self._odom.get(tid)
            if pub is None:
                pub = self._node.create_publisher(Odometry, self._frames.odom_topic(tid), 10)
                self._odom[tid] = pub
            child = self._frames.neighbour(tid)
            od = Odometry()
            od.header = msg.header
            od.child_frame_id = child
            od.pose = rp.pose
            od.twist = rp.twist
            pub.publish(od)
            if self.tf is not None and rp.status != self._lost:
                ts = TransformStamped()
                ts.header = msg.header
                ts.child_frame_id = child
                p = rp.pose.pose.position
                ts.transform.translation.x = p.x
                ts.transform.translation.y = p.y
                ts.transform.translation.z = p.z
                ts.transform.rotation = rp.pose.pose.orientation
                transforms.append(ts)
        if self.tf is not None:
            self.tf.send(transforms)
