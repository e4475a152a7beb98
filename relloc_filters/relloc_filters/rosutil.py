"""Boilerplate shared by every relloc node: the ``main()`` spin loop and diagnostics.

Each executable's ``main()`` is ``spin(NodeClass, args)`` (docs/DEVELOPING.md,
"Nodes"): ``rclpy.init``, construct, spin until SIGINT/SIGTERM, then
``destroy_node()`` and ``rclpy.try_shutdown()``. Diagnostics callbacks build
their ``DiagnosticStatus`` entries and hand them to :func:`publish_diagnostics`,
which stamps them with the node clock (sim time when ``use_sim_time``).

Last-resort input guard (issue 20): every subscription and timer callback of a relloc
node is decorated with :func:`guarded`. A :class:`~relloc_filters.validation.Rejected`
or any other ``Exception`` escaping the callback rejects that message: it is counted by
``(source, reason)`` in the node's :class:`CallbackGuard` (reported through
:meth:`CallbackGuard.diagnostic_values`), logged at most once per ``log_period`` per
reason with sanitised text, and the node keeps spinning. Outputs go through
:func:`publish_finite`, which refuses a message carrying NaN or inf.
"""

from __future__ import annotations

import array
import functools
import math
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from typing import Any, TypeVar, cast

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher

from relloc_filters import validation

N = TypeVar("N", bound=Node)
F = TypeVar("F", bound=Callable[..., Any])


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


class CallbackGuard:
    """Rejection counter and rate-limited logger of one node's callbacks.

    ``counter`` counts by ``(source, reason)``: the reason of a
    :class:`~relloc_filters.validation.Rejected`, or ``exception_<Type>`` for any other
    exception (a bug or an input no check foresaw; logged as an error with the raising
    line). Exceptions while the node's context is shut down (``RCLError: publisher's
    context is invalid`` at Ctrl-C) are counted as ``shutdown`` and never logged.
    """

    def __init__(self, node: Node, log_period: float = 5.0) -> None:
        self.node = node
        self.log_period = float(log_period)
        self.counter = validation.RejectCounter()
        self._last_log: dict[tuple[str, str], float] = {}
        self._suppressed: dict[tuple[str, str], int] = {}
        self._lock = threading.Lock()  # callbacks may run on worker threads too

    def run(self, source: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """``fn(*args, **kwargs)``; on an exception count/log it and return None."""
        try:
            return fn(*args, **kwargs)
        except validation.Rejected as exc:
            self.reject(source, exc)
        except Exception as exc:  # the last-resort guard of a callback
            if not self.context_ok():
                self.counter.add(source, validation.Rejected("shutdown", type(exc).__name__))
                return None
            where = traceback.extract_tb(exc.__traceback__)[-1:]
            loc = f" at {where[0].filename.rsplit('/', 1)[-1]}:{where[0].lineno}" if where else ""
            detail = f"{type(exc).__name__}: {exc}{loc}"
            self.reject(source, validation.Rejected(f"exception_{type(exc).__name__}", detail))
        return None

    def reject(self, source: str, exc: validation.Rejected) -> None:
        """Count ``exc`` for ``source``; log it unless this reason was logged recently."""
        with self._lock:
            self.counter.add(source, exc)
        self.log_limited(
            (source, exc.reason),
            f"{source}: rejected ({exc.reason}): {exc.detail}",
            error=exc.reason.startswith("exception_"),
        )

    def log_limited(self, key: tuple[str, str], text: str, *, error: bool = False) -> bool:
        """Log ``text`` (sanitised: printable ASCII, length cap) unless ``key`` was logged
        within ``log_period``; the next report says how many were suppressed. Returns
        True if logged. Keys must come from a bounded set (sources x reasons)."""
        now = time.monotonic()
        with self._lock:
            last = self._last_log.get(key)
            if last is not None and now - last < self.log_period:
                self._suppressed[key] = self._suppressed.get(key, 0) + 1
                return False
            self._last_log[key] = now
            more = self._suppressed.pop(key, 0)
        tail = f" (+{more} more since last report)" if more else ""
        clean = validation.sanitize_text(text) + tail
        if not self.context_ok():
            return False
        if error:
            self.node.get_logger().error(clean)
        else:
            self.node.get_logger().warning(clean)
        return True

    def context_ok(self) -> bool:
        try:
            return bool(self.node.context.ok())
        except Exception:  # a destroyed context is "not ok"
            return False

    def total(self) -> int:
        return self.counter.total()

    def merge_into(self, values: dict[str, str], prefix: str = "rejected_") -> dict[str, str]:
        """Add :meth:`diagnostic_values` to ``values`` (counts summed where a key of the
        node's own counters coincides); returns ``values``."""
        for key, n in self.diagnostic_values(prefix).items():
            old = values.get(key, "0")
            values[key] = str(int(n) + (int(old) if old.isdigit() else 0))
        return values

    def diagnostic_values(self, prefix: str = "rejected_") -> dict[str, str]:
        """``{"<prefix><source>_<reason>": count}`` as strings, for KeyValue entries."""
        return {
            f"{prefix}{src}_{reason}": str(n)
            for (src, reason), n in sorted(self.counter.counts.items())
        }


def callback_guard(node: Node) -> CallbackGuard:
    """The :class:`CallbackGuard` of ``node`` (created on first use)."""
    guard = getattr(node, "_relloc_callback_guard", None)
    if guard is None:
        guard = CallbackGuard(node)
        node._relloc_callback_guard = guard  # type: ignore[attr-defined]
    return cast(CallbackGuard, guard)


def guarded(source: str) -> Callable[[F], F]:
    """Decorator of a node method used as a callback: runs it under the node's
    :func:`callback_guard` with ``source`` (e.g. ``"imu"``) as the counting key.

    A rejected message returns None; the node keeps spinning. Usage::

        @guarded("odom")
        def _on_odom(self, msg: Odometry) -> None: ...
    """

    def deco(method: F) -> F:
        @functools.wraps(method)
        def wrapper(self: Node, *args: Any, **kwargs: Any) -> Any:
            return callback_guard(self).run(source, method, self, *args, **kwargs)

        return cast(F, wrapper)

    return deco


def _first_non_finite(value: Any, path: str, depth: int = 0) -> str | None:
    """Path of the first NaN/inf float in a ROS message (recursive), or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else path
    if isinstance(value, bool | int | str | bytes):
        return None
    if depth > 16:
        return None
    if isinstance(value, np.ndarray | np.floating):
        arr = np.asarray(value)
        if arr.dtype.kind != "f" or bool(np.all(np.isfinite(arr))):
            return None
        return f"{path}[{int(np.flatnonzero(~np.isfinite(arr.reshape(-1)))[0])}]"
    fields = getattr(value, "get_fields_and_field_types", None)
    if fields is not None:
        for name in fields():
            bad = _first_non_finite(getattr(value, name), f"{path}.{name}", depth + 1)
            if bad is not None:
                return bad
        return None
    try:
        items = list(value)
    except TypeError:
        return None
    if items and isinstance(items[0], float):
        floats = [float(v) for v in items]
        if all(math.isfinite(v) for v in floats):
            return None
        i = next(i for i, v in enumerate(floats) if not math.isfinite(v))
        return f"{path}[{i}]"
    for i, item in enumerate(items):
        bad = _first_non_finite(item, f"{path}[{i}]", depth + 1)
        if bad is not None:
            return bad
    return None


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def _all_finite(value: Any, depth: int = 0) -> bool:
    """True if every float in ``value`` (a ROS message, sequence, array) is finite; the
    fast path of :func:`check_finite_message` (field names cached per message type)."""
    t = type(value)
    if t is float:
        return math.isfinite(value)
    if t is bool or t is int or t is str or t is bytes or depth > 16:
        return True
    if t is np.ndarray:
        return value.dtype.kind != "f" or bool(np.isfinite(value).all())
    if t is array.array:
        return value.typecode not in "fd" or all(map(math.isfinite, value))
    names = _FIELD_NAMES.get(t)
    if names is None:
        fields = getattr(value, "get_fields_and_field_types", None)
        names = tuple(fields()) if fields is not None else ()
        _FIELD_NAMES[t] = names
    if names:
        return all(_all_finite(getattr(value, n), depth + 1) for n in names)
    if isinstance(value, list | tuple):
        return all(_all_finite(v, depth + 1) for v in value)
    if isinstance(value, np.floating):
        return bool(np.isfinite(value))
    return True


def check_finite_message(msg: Any, name: str = "msg") -> None:
    """Raise ``Rejected("non_finite_output")`` if any float field of ``msg`` is NaN/inf
    (the detail names the first such field)."""
    if _all_finite(msg):
        return
    bad = _first_non_finite(msg, name) or name
    raise validation.Rejected("non_finite_output", f"{bad} is NaN or inf")


def publish_finite(node: Node, publisher: Publisher, msg: Any, source: str) -> bool:
    """Publish ``msg`` only if all its floats are finite; else count it in the node's
    guard as ``(source, non_finite_output)`` and return False."""
    try:
        check_finite_message(msg, source)
    except validation.Rejected as exc:
        callback_guard(node).reject(source, exc)
        return False
    publisher.publish(msg)
    return True


def stamp_of(stamp: Any, name: str = "stamp") -> float:
    """A ``builtin_interfaces/Time`` as seconds, rejected if unset or malformed
    (:func:`relloc_filters.validation.stamp_seconds`)."""
    return validation.stamp_seconds(stamp.sec, stamp.nanosec, name)


def clock_seconds(node: Node) -> float:
    """The node clock now [s] (sim time under ``use_sim_time``); 0 while /clock is unset."""
    return 1e-9 * float(node.get_clock().now().nanoseconds)


class InputBudget:
    """Per-topic rate limits of a node's inputs (token buckets on the monotonic clock,
    not on message stamps, which a sender chooses): a flood on one topic is rejected
    (``rate_exceeded``) before it costs any filter work and cannot starve the others.

    ``rates``: topic key → maximum rate [Hz]; the burst is ``burst_s`` seconds of it
    (at least 5 messages), so DDS delivering a batch at once is not mistaken for a flood.
    """

    def __init__(self, rates: dict[str, float], burst_s: float = 0.2) -> None:
        self.limiters = {
            k: validation.RateLimiter(max_rate=float(r), burst=max(5.0, float(r) * burst_s))
            for k, r in rates.items()
        }

    def check(self, key: str) -> None:
        """Raise ``Rejected("rate_exceeded")`` if ``key`` is over its budget now."""
        lim = self.limiters.get(key)
        if lim is not None:
            lim.check(time.monotonic())

    def take(self, key: str, n: int) -> int:
        """``n`` :meth:`check` calls of ``key`` at once: how many pass (the first ones)."""
        lim = self.limiters.get(key)
        return n if lim is None else lim.take(n, time.monotonic())


def stamp_reference(node: Node, enabled: bool) -> float | None:
    """The reference time of stamp checks against ``node``'s clock, or None when
    ``enabled`` is False (order checks only). A clock reading 0 (``use_sim_time``
    before the first /clock) rejects the input (``clock_unset``)."""
    if not enabled:
        return None
    now = clock_seconds(node)
    if now <= 0.0:
        raise validation.Rejected("clock_unset", "node clock not set (use_sim_time, no /clock)")
    return now
