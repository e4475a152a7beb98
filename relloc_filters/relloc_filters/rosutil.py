"""Boilerplate shared by every relloc node: the ``main()`` spin loop and diagnostics.

Each executable's ``main()`` is ``spin(NodeClass, args)`` (docs/DEVELOPING.md,
"Nodes"): ``rclpy.init``, construct, spin until SIGINT/SIGTERM, then
``destroy_node()`` and ``rclpy.try_shutdown()``. Diagnostics callbacks build
their ``DiagnosticStatus`` entries and hand them to :func:`publish_diagnostics`,
which stamps them with the node clock (sim time when ``use_sim_time``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher

N = TypeVar("N", bound=Node)


def spin(
    node_factory: Callable[[], N],
    args: list[str] | None = None,
    on_exit: Callable[[N], None] | None = None,
    on_error: Callable[[BaseException], int] | None = None,
) -> int:
    """Run one node until shutdown and clean up; the body of every node's ``main()``.

    ``rclpy.init(args=args)``, ``node = node_factory()``, ``rclpy.spin(node)``.
    ``KeyboardInterrupt`` (SIGINT) and ``ExternalShutdownException`` (SIGTERM,
    another thread shutting the context down) are a clean stop. Whatever happens,
    a constructed node gets ``on_exit(node)`` (stop worker threads, print a
    summary) and ``destroy_node()``, then ``rclpy.try_shutdown()``.

    Any other exception from construction or spinning is re-raised unless
    ``on_error`` is given: it is then called with the exception (before the node
    is destroyed, so ``rclpy.ok()`` still tells a signal-induced failure apart)
    and returns the exit code, or raises to propagate.

    Returns the exit code: 0 unless ``on_error`` returned another; a ``main()``
    that has an ``on_error`` passes a non-zero code to ``sys.exit``.
    """
    rclpy.init(args=args)
    node: N | None = None
    code = 0
    try:
        node = node_factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BaseException as exc:
        if on_error is None:
            raise
        code = on_error(exc)
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def publish_diagnostics(
    node: Node, publisher: Publisher, *statuses: DiagnosticStatus
) -> DiagnosticArray:
    """Publish ``statuses`` as one ``DiagnosticArray`` stamped with ``node``'s clock now.

    ``publisher`` is the node's ``/diagnostics`` publisher (type
    ``diagnostic_msgs/DiagnosticArray``). Returns the published message.
    """
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    arr.status = list(statuses)
    publisher.publish(arr)
    return arr


def declare_read_only(node: Node, table: Iterable[tuple[str, Any, str, Any]]) -> None:
    """Declare read-only parameters from ``(name, default, description, range)`` rows.

    ``range`` is a ``FloatingPointRange``, an ``IntegerRange`` or None; the
    descriptor carries the description and the range, so ``ros2 param describe``
    shows both and out-of-range overrides are refused at start-up.
    """
    for name, default, text, rng in table:
        desc = ParameterDescriptor(description=text, read_only=True)
        if isinstance(rng, FloatingPointRange):
            desc.floating_point_range = [rng]
        elif isinstance(rng, IntegerRange):
            desc.integer_range = [rng]
        node.declare_parameter(name, default, desc)
