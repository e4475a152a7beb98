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
    both can run at once (a TF frame has one parent publisher).

All read-only: the frames name the node's outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node

from relloc_filters.rangebearing import (
    DEFAULT_BASE_FRAME,
    DEFAULT_SENSOR_FRAME,
    DEFAULT_STABILIZED_FRAME,
    FrameNames,
    RangeBearingConverter,
    SensorMount,
    frame_name,
)

#: neighbour frame of fuser_node's estimates (robot_localization-like: the estimator's name)
FUSER_NEIGHBOUR_FRAME = "robot{id}/relloc/robot{target}"
#: neighbour frame of relative_pose_node's estimates
RELPOSE_NEIGHBOUR_FRAME = "robot{id}/relloc_iekf/robot{target}"


def frame_parameter_table(neighbour_frame: str) -> list[tuple[str, object, str, ParameterType]]:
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

    def neighbour(self, target_id: int) -> str:
        """Frame of neighbour ``target_id`` (``robot1/relloc/robot2``)."""
        return frame_name(self.neighbour_pattern, self.robot_id).replace(
            "{target}", str(int(target_id))
        )

    def converter(self) -> RangeBearingConverter:
        """A converter for these frames with the parameter mounting."""
        return RangeBearingConverter(self.names, self.mount)


def declare_frame_parameters(node: Node, robot_id: int, neighbour_frame: str) -> FrameConfig:
    """Declare the frame parameters on ``node`` (read-only) and read them."""
    for name, default, text, ptype in frame_parameter_table(neighbour_frame):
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
    if "{target}" not in pattern:
        raise ValueError(f"neighbour_frame must contain {{target}}: {pattern!r}")
    return FrameConfig(
        robot_id,
        names,
        SensorMount.from_xyz_rpy(
            mount[0], mount[1], mount[2], mount[3], mount[4], mount[5], source="parameters"
        ),
        pattern,
        bool(g("publish_tf").value),
    )
