"""sensor_node in-process (isolated rclpy Context): parameters, descriptors, diagnostics."""

from __future__ import annotations

from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from relloc_sensor_driver.sensor_node import PARAMS, SensorNode  # noqa: E402
from relloc_sim.procs import ros_context, spin_until  # noqa: E402

DOMAIN = 25


def make(ctx, tmp_path, **over):
    params = {"port": str(tmp_path / "absent_tty"), "diagnostics_period": 0.2, **over}
    return SensorNode(
        context=ctx,
        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
    )


def test_parameters_declared_with_descriptors_and_yaml_defaults(tmp_path):
    import yaml

    path = (
        Path(__file__).resolve().parents[2] / "relloc_sensor_driver" / "config" / "sensor_node.yaml"
    )
    cfg = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    # the YAML lists exactly the declared parameters, with the same defaults
    assert set(cfg) == {name for name, _, _ in PARAMS}
    for name, default, _ in PARAMS:
        assert cfg[name] == default, name
    with ros_context(DOMAIN) as ctx:
        node = make(ctx, tmp_path)
        try:
            for name, _, desc in PARAMS:
                d = node.describe_parameter(name)
                assert d.description and d.read_only == desc.read_only
            assert node.describe_parameter("slot_period").floating_point_range[0].from_value == 0.01
            res = node.set_parameters([Parameter("slot_period", value=0.2)])
            assert not res[0].successful  # read-only at run time
        finally:
            node.stop()
            node.destroy_node()


def test_invalid_configuration_rejected(tmp_path):
    with ros_context(DOMAIN) as ctx:
        with pytest.raises(ValueError):
            make(ctx, tmp_path, configuration="ring")
        with pytest.raises(ValueError):
            make(ctx, tmp_path, calibration_files=["two=/x.yaml"])


def test_missing_port_reported_in_diagnostics_and_node_keeps_running(tmp_path):
    with ros_context(DOMAIN) as ctx:
        node = make(ctx, tmp_path)
        sub = rclpy.create_node("diag_listener", context=ctx)
        got: list[DiagnosticArray] = []
        sub.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(sub)
        try:
            assert spin_until(sub, lambda: len(got) >= 3, 15.0, executor=ex)
            link = next(s for s in got[-1].status if s.name.endswith(": link"))
            level = link.level if isinstance(link.level, int) else ord(link.level)
            assert level == 2  # DiagnosticStatus.ERROR (a bytes constant in rclpy)
            values = {kv.key: kv.value for kv in link.values}
            assert values["link_state"] == "down" and int(values["open_failures"]) >= 1
            names = {s.name.rsplit(": ", 1)[-1] for s in got[-1].status}
            assert {"link", "parser", "tdma", "measurements", "node 1", "node 2"} <= names
            parser = next(s for s in got[-1].status if s.name.endswith(": parser"))
            keys = {kv.key for kv in parser.values}
            for reason in ("bad_crc", "bad_length", "unknown_type", "bad_version", "truncated"):
                assert f"rejected_{reason}" in keys
        finally:
            ex.shutdown()
            sub.destroy_node()
            node.stop()
            node.destroy_node()
