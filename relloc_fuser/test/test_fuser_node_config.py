"""The evaluations' fuser settings are the node's (relloc_fuser.node_config, issue 14).

``fuser_node`` builds its FuserParams and SharedFrameParams with
:func:`relloc_fuser.node_config.fuser_params` / ``shared_params``; an offline
evaluation calls them on the shipped YAML. A node constructed with no overrides
and the YAML read without rclpy give the same estimator settings (relay fusion
included), and a node parameter given to the node changes the same field.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import fields

import pytest

from relloc_fuser.core.params import FuserParams
from relloc_fuser.node_config import (
    FUSER_FIELDS,
    SHARED_FIELDS,
    fuser_params,
    load_node_params,
    node_yaml_path,
    shared_params,
)

rclpy = pytest.importorskip("rclpy")


@pytest.fixture
def ros() -> Iterator[None]:
    rclpy.init(args=["--ros-args", "-p", "robot_id:=2", "-p", "fusion:=ci"])
    try:
        yield
    finally:
        rclpy.try_shutdown()


def test_mapped_names_are_fields() -> None:
    names = {f.name for f in fields(FuserParams)}
    assert set(FUSER_FIELDS) <= names and "neighbourhood_keep" in names


def test_shipped_yaml_gives_the_node_defaults(ros: None) -> None:
    from relloc_fuser.fuser_node import FuserNode

    assert node_yaml_path().is_file()
    values = load_node_params()
    fp, sp = fuser_params(values), shared_params(values)
    assert fp.fusion == "relay"  # the node's shipped mode (issue 16), not the library's ci
    assert fp.consistency_check  # on in the node, off in the library
    node = FuserNode(parameter_overrides=[])  # robot_id 2, fusion ci from the command line
    try:
        assert node.params == fuser_params({**values, "fusion": "ci"})
        assert node.fuser.shared.params == sp
    finally:
        node.destroy_node()
    for k, (f, _) in SHARED_FIELDS.items():
        assert getattr(sp, f) == values[k]


@pytest.mark.parametrize(
    ("window", "max_delay", "ok"), [(4.0, 0.5, True), (4.0, 5.0, False), (0.2, 0.1, False)]
)
def test_relay_bounds_are_node_parameters(window: float, max_delay: float, ok: bool) -> None:
    """relay_window / relay_max_delay reach the relay filter; a replay bound beyond the
    window (or a window out of range) stops the node at construction."""
    from relloc_fuser.fuser_node import FuserNode

    args = ["-p", f"relay_window:={window}", "-p", f"relay_max_delay:={max_delay}"]
    rclpy.init(args=["--ros-args", *args])
    try:
        if not ok:
            with pytest.raises(Exception, match="relay_"):
                FuserNode(parameter_overrides=[]).destroy_node()
            return
        node = FuserNode(parameter_overrides=[])
        try:
            assert node.params.relay_window == window
            assert node.params.relay_max_delay == max_delay
            relay = node.fuser.relay
            assert relay is not None and relay.window == window and relay.max_delay == max_delay
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
