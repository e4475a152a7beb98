"""Parameters of every relloc node mean what they say (issue 17).

* each node's ``config/<node>.yaml`` lists exactly its declared parameters, with the
  values the running node declares as defaults (read from a node constructed with no
  overrides, in an isolated rclpy context);
* every declared parameter is read-only or live: the only writable ones are the
  documented live ones (relative_pose_node: the tracker's LIVE_FIELDS and
  publish_rate), and a node with writable parameters has a set-parameters callback;
* over ROS (the SetParameters service, called from another node): a live parameter of
  relative_pose_node changes the tracker's behaviour (gate_chi2 gates the next fixes,
  seen in /diagnostics), a bad value and read-only parameters are refused, and a
  read-only fuser_node parameter is refused.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from relloc_filters.attitude_node import AttitudeNode  # noqa: E402
from relloc_filters.core.relpose.tracker import LIVE_FIELDS  # noqa: E402
from relloc_filters.relative_pose_node import RelativePoseNode  # noqa: E402
from relloc_fuser.fuser_node import FuserNode  # noqa: E402
from relloc_fuser.selfloc_node import SelfLocNode  # noqa: E402
from relloc_msgs.msg import RangeBearing  # noqa: E402
from relloc_sensor_driver.sensor_node import PARAMS as SENSOR_PARAMS  # noqa: E402
from relloc_sensor_driver.sensor_node import SensorNode  # noqa: E402
from relloc_sim.procs import ros_context, spin_until  # noqa: E402
from relloc_sim.sim_node import SimNode  # noqa: E402

DOMAIN = 58
ROOT = Path(__file__).resolve().parents[2]

#: node class, its YAML, the parameters the node may leave writable (live)
NODES: dict[str, tuple[Any, Path, frozenset[str]]] = {
    "attitude_node": (AttitudeNode, ROOT / "relloc_filters/config/attitude_node.yaml", frozenset()),
    "relative_pose_node": (
        RelativePoseNode,
        ROOT / "relloc_filters/config/relative_pose_node.yaml",
        frozenset(LIVE_FIELDS) | {"publish_rate"},
    ),
    "fuser_node": (FuserNode, ROOT / "relloc_fuser/config/fuser_node.yaml", frozenset()),
    "selfloc_node": (SelfLocNode, ROOT / "relloc_fuser/config/selfloc_node.yaml", frozenset()),
    "sim_node": (SimNode, ROOT / "relloc_sim/config/sim_node.yaml", frozenset()),
}

#: rclpy's own parameters (use_sim_time: live, handled by its time source)
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}


def _yaml(path: Path) -> dict[str, Any]:
    return yaml.safe_load(path.read_text())["/**"]["ros__parameters"]


def _declared(node: Any) -> dict[str, Any]:
    """name -> value of every initialised declared parameter, except rclpy's own."""
    out = {}
    for name, p in node._parameters.items():
        if name in RCLPY_OWN or p.type_ == Parameter.Type.NOT_SET:
            continue
        out[name] = p.value
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list | tuple) or isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    return bool(a == b)


@pytest.mark.parametrize("name", sorted(NODES))
def test_yaml_equals_declared_defaults_and_every_parameter_is_read_only_or_live(name):
    cls, path, live = NODES[name]
    cfg = _yaml(path)
    with ros_context(DOMAIN) as ctx:
        node = cls(context=ctx)
        try:
            declared = _declared(node)
            assert set(cfg) == set(declared), (
                f"{path.name}: only in yaml {sorted(set(cfg) - set(declared))}, "
                f"only declared {sorted(set(declared) - set(cfg))}"
            )
            wrong = {k: (cfg[k], declared[k]) for k in cfg if not _same(cfg[k], declared[k])}
            assert not wrong, f"{path.name} (yaml, declared): {wrong}"
            writable = {
                n
                for n in node._parameters
                if n not in RCLPY_OWN and not node.describe_parameter(n).read_only
            }
            assert writable == set(live), f"writable without being live: {writable - live}"
            if live:
                assert node._on_set_parameters_callbacks, "live parameters need a callback"
        finally:
            node.destroy_node()


def test_sensor_node_yaml_equals_declared_defaults_and_all_read_only(tmp_path):
    cfg = _yaml(ROOT / "relloc_sensor_driver/config/sensor_node.yaml")
    assert set(cfg) == {n for n, _, _ in SENSOR_PARAMS}
    assert all(_same(cfg[n], d) for n, d, _ in SENSOR_PARAMS)
    with ros_context(DOMAIN) as ctx:
        # the serial port must be absent (no device is opened in a test)
        node = SensorNode(
            context=ctx, parameter_overrides=[Parameter("port", value=str(tmp_path / "no_tty"))]
        )
        try:
            declared = _declared(node)
            assert set(declared) == set(cfg)
            assert all(_same(cfg[n], declared[n]) for n in cfg if n != "port")
            assert all(node.describe_parameter(n).read_only for n in declared)
        finally:
            node.stop()
            node.destroy_node()


# ------------------------------------------------------------- over ROS


def _value(v: Any) -> ParameterValue:
    if isinstance(v, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
    if isinstance(v, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    if isinstance(v, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(v))


def _set_remote(client_node, ex, service: str, **values: Any) -> list[Any]:
    """Call ``service`` (rcl_interfaces/SetParameters) from ``client_node``; the results."""
    cli = client_node.create_client(SetParameters, service)
    assert spin_until(client_node, cli.service_is_ready, 10.0, executor=ex), service
    req = SetParameters.Request()
    req.parameters = [ParameterMsg(name=k, value=_value(v)) for k, v in values.items()]
    fut = cli.call_async(req)
    assert spin_until(client_node, fut.done, 10.0, executor=ex), f"{service} did not answer"
    client_node.destroy_client(cli)
    return list(fut.result().results)


def _fix(t: float, k: int) -> RangeBearing:
    m = RangeBearing()
    sec = math.floor(t)
    m.header.stamp.sec, m.header.stamp.nanosec = sec, round((t - sec) * 1e9)
    m.header.frame_id = "robot1/base_link"
    m.observer_id, m.target_id = 1, 2
    # a static target 2 m ahead, alternating 1 cm / 0.5 deg (within the stated noise)
    m.range = 2.0 + (0.01 if k % 2 else -0.01)
    m.azimuth = math.radians(0.5 if k % 2 else -0.5)
    m.range_variance = 0.01**2
    m.azimuth_variance = math.radians(0.5) ** 2
    m.elevation_variance = math.radians(1.0) ** 2
    return m


def test_live_parameter_over_ros_changes_the_tracker_and_read_only_ones_are_refused():
    with ros_context(DOMAIN + 1) as ctx:
        node = RelativePoseNode(
            context=ctx,
            namespace="/robot1",
            parameter_overrides=[Parameter("init_window", value=0.0)],
        )
        fuser = FuserNode(context=ctx, namespace="/robot1")
        client = rclpy.create_node("param_client", context=ctx)
        diags: list[dict[str, str]] = []

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if "relative pose" in st.name:
                    diags.append({kv.key: kv.value for kv in st.values})

        client.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        pub = client.create_publisher(RangeBearing, "/robot1/relloc/range_bearing", 10)
        ex = SingleThreadedExecutor(context=ctx)
        for n in (node, fuser, client):
            ex.add_node(n)
        k = 0

        def feed(count: int) -> None:
            # one fix at a time, each until the tracker took it (best-effort subscription)
            nonlocal k
            for _ in range(count):
                seen = node.tracker.accepted["range_bearing"] + node.tracker.rejected["gate"]
                # stamped now: the node checks stamps against its clock
                pub.publish(_fix(client.get_clock().now().nanoseconds * 1e-9, k))
                k += 1
                spin_until(
                    client,
                    lambda seen=seen: (
                        node.tracker.accepted["range_bearing"] + node.tracker.rejected["gate"]
                        > seen
                    ),
                    1.0,
                    executor=ex,
                )

        def gated() -> int:
            return int(diags[-1].get("rejected_gate", 0)) if diags else -1

        try:
            feed(20)
            n0 = node.tracker.accepted["range_bearing"]
            assert n0 >= 10, dict(node.tracker.accepted)
            assert spin_until(client, lambda: len(diags) >= 1, 5.0, executor=ex)
            assert gated() == 0  # the default gate (NIS 100) passes fixes within their noise

            # live: accepted over ROS, and the next fixes are gated (NIS of a 1-sigma fix >> 1e-6)
            (res,) = _set_remote(
                client, ex, "/robot1/relative_pose_node/set_parameters", gate_chi2=1e-6
            )
            assert res.successful, res.reason
            assert node.tracker.cfg.gate_chi2 == 1e-6
            assert node.get_parameter("gate_chi2").value == 1e-6
            before = len(diags)
            feed(10)
            assert spin_until(client, lambda: len(diags) > before + 1, 5.0, executor=ex)
            assert gated() >= 3, diags[-1]

            # a value the configuration refuses (negative variance) changes nothing
            (res,) = _set_remote(
                client, ex, "/robot1/relative_pose_node/set_parameters", default_range_variance=-1.0
            )
            assert not res.successful
            assert node.tracker.cfg.default_range_variance > 0.0

            # read-only parameters are refused, on both nodes
            (res,) = _set_remote(
                client, ex, "/robot1/relative_pose_node/set_parameters", filter_type="ekf"
            )
            assert not res.successful and node.tracker.cfg.filter_type == "iekf"
            (res,) = _set_remote(client, ex, "/robot1/fuser_node/set_parameters", p_d=0.5)
            assert not res.successful and fuser.params.p_d == 0.9
            assert fuser.get_parameter("p_d").value == 0.9
        finally:
            for n in (client, fuser, node):
                ex.remove_node(n)
                n.destroy_node()
            ex.shutdown()
