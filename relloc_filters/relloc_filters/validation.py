"""Input validation shared by every relloc node (no rclpy).

Every boundary (a subscription callback, a parsed serial frame, a received
track list) checks its input with these functions *before* anything touches
an estimate. A failed check raises :class:`Rejected` carrying a short,
stable ``reason`` string; the node catches it, counts it in a
:class:`RejectCounter` and reports the counts in its diagnostics. Nothing is
ever partially applied.

Reasons are stable identifiers (``non_finite``, ``not_symmetric``,
``not_positive_definite``, ``zero_quaternion``, ``stamp_in_future``,
``stamp_too_old``, ``time_backwards``, ``unknown_robot``, ``duplicate_robot``,
``too_many``, ``rate_exceeded``, ``bad_shape``, ``bad_value``,
``zero_vector``, ``stamp_unset``, ``bad_stamp``, ``implausible``) so that
diagnostics and tests can name them.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Plausibility bounds beside finiteness (issue 20): a value beyond these is physically
# impossible for the platforms of the thesis (UGVs, MAVs), or a sensor's saturated /
# garbage output, and is rejected as ``implausible`` before it can overflow the linear
# algebra of a filter (an odometry rate of 1e150 rad/s overflowed gamma_matrix). Each
# is well above what any supported sensor reports.
MAX_SPEED = 100.0  # [m/s] linear velocity (own or communicated)
MAX_ANGULAR_RATE = 100.0  # [rad/s] gyros saturate at 35-70 rad/s (2000-4000 deg/s)
MAX_ACCELERATION = 2000.0  # [m/s^2] ~200 g; MEMS accelerometers saturate at 16-400 g
MAX_MAG_FIELD_UT = 1e4  # [uT] magnetometers saturate at 0.1-5 mT; the earth gives 25-65 uT
MAX_RANGE = 1e4  # [m] range of a relative fix
MIN_VARIANCE = 1e-12  # a reported variance (SI units squared) below this is no measurement
MAX_VARIANCE = 1e6  # ... above this it is no information (use 0 = default)
MAX_COVARIANCE_ENTRY = 1e12  # entries of covariances only checked (1e6/1e9 = "unknown")


class Rejected(ValueError):
    """An input failed validation; ``reason`` is a stable identifier."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def finite_array(value: ArrayLike, name: str, shape: tuple[int, ...] | None = None) -> NDArray:
    """``value`` as a float array, checked finite and (optionally) of ``shape``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise Rejected("bad_value", f"{name} is not numeric ({exc})") from None
    if shape is not None and a.shape != shape:
        if a.size == math.prod(shape):
            a = a.reshape(shape)
        else:
            raise Rejected("bad_shape", f"{name} has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise Rejected("non_finite", f"{name} contains NaN or inf")
    return a


def finite_scalar(
    value: float, name: str, *, minimum: float | None = None, strictly_positive: bool = False
) -> float:
    """A finite float, optionally ≥ ``minimum`` or > 0."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise Rejected("bad_value", f"{name} is not a number") from None
    if not math.isfinite(v):
        raise Rejected("non_finite", f"{name} is {v}")
    if strictly_positive and v <= 0.0:
        raise Rejected("bad_value", f"{name} must be > 0, got {v}")
    if minimum is not None and v < minimum:
        raise Rejected("bad_value", f"{name} must be >= {minimum}, got {v}")
    return v


def nonzero_vector(value: ArrayLike, name: str, n: int = 3, *, min_norm: float = 1e-12) -> NDArray:
    """A finite n-vector of norm above ``min_norm`` (a direction measurement such as an
    accelerometer or magnetometer sample; zero means the sensor returned nothing)."""
    a = finite_array(value, name, (n,))
    if float(np.max(np.abs(a))) <= min_norm and float(a @ a) <= min_norm * min_norm:
        raise Rejected("zero_vector", f"{name} has zero norm")
    return a


def vector3(value: ArrayLike, name: str, limit: float, *, nonzero: bool = False) -> list[float]:
    """A 3-vector sensor sample checked as :func:`bounded_array` (and, with ``nonzero``,
    :func:`nonzero_vector` first), on Python floats: the same reasons in the same order
    (``bad_value``, ``bad_shape``, ``non_finite``, ``zero_vector``, ``implausible``), ~10x
    cheaper for the common flat list/tuple/(3,)-array input (1 kHz IMUs). Returns the
    three components as floats."""
    v: Any = value.tolist() if isinstance(value, np.ndarray) else value
    x = y = z = math.nan
    try:
        v0, v1, v2 = v
        x, y, z = float(v0), float(v1), float(v2)
        fast = math.isfinite(x + y + z)
    except (TypeError, ValueError):
        fast = False
    if not fast:  # odd shape or type, or not finite: the general functions give the reason
        a = nonzero_vector(value, name) if nonzero else finite_array(value, name, (3,))
        x, y, z = float(a[0]), float(a[1]), float(a[2])
    m = max(abs(x), abs(y), abs(z))
    if nonzero and m <= 1e-12 and x * x + y * y + z * z <= 1e-24:
        raise Rejected("zero_vector", f"{name} has zero norm")
    if m > limit:
        raise Rejected("implausible", f"{name} exceeds the plausible magnitude {limit:g}")
    return [x, y, z]


def covariance(
    value: ArrayLike, name: str, n: int, *, allow_zero_rows: bool = False, sym_tol: float = 1e-9
) -> NDArray:
    """An n×n covariance, checked finite, symmetric and positive definite.

    ``allow_zero_rows``: rows/columns that are entirely zero mean "not
    estimated" (REP-style "0 means unknown", e.g. roll/pitch of a 2.5D pose);
    they are exempt from the definiteness test, the rest must be PD.
    Returns the symmetrised matrix.
    """
    P = finite_array(value, name, (n, n))
    scale = max(1.0, float(np.max(np.abs(P))))
    if np.max(np.abs(P - P.T)) > sym_tol * scale:
        raise Rejected("not_symmetric", f"{name} is not symmetric")
    P = 0.5 * (P + P.T)
    idx = np.arange(n)
    if allow_zero_rows:
        idx = np.array([i for i in range(n) if np.any(P[i] != 0.0)], dtype=int)
        if idx.size == 0:
            return P
    sub = P[np.ix_(idx, idx)]
    try:
        np.linalg.cholesky(sub)
    except np.linalg.LinAlgError:
        raise Rejected("not_positive_definite", f"{name} is not positive definite") from None
    return P


def quaternion_wxyz(value: ArrayLike, name: str, *, tol: float = 1e-3) -> NDArray:
    """A finite quaternion of norm 1 ± ``tol`` (normalised on return)."""
    q = finite_array(value, name, (4,))
    norm = float(np.linalg.norm(q))
    if norm < 1e-6:
        raise Rejected("zero_quaternion", f"{name} has zero norm")
    if abs(norm - 1.0) > tol:
        raise Rejected("bad_value", f"{name} has norm {norm:.6f}, expected 1")
    return q / norm


def robot_id(value: int, name: str, known: Iterable[int] | None = None) -> int:
    """A robot id in 1..65535 and, when ``known`` is given, one of the team."""
    rid = int(value)
    if not 1 <= rid <= 65535:
        raise Rejected("bad_value", f"{name}={rid} outside 1..65535")
    if known is not None and rid not in set(known):
        raise Rejected("unknown_robot", f"{name}={rid} is not a member of the team")
    return rid


def unique_ids(ids: Iterable[int], name: str) -> None:
    """Reject a list naming the same robot twice where each may appear once."""
    seen: set[int] = set()
    for rid in ids:
        if rid in seen:
            raise Rejected("duplicate_robot", f"{name} names robot {rid} twice")
        seen.add(rid)


def max_count(count: int, limit: int, name: str) -> None:
    """Reject oversized inputs (e.g. a track list with more tracks than allowed)."""
    if count > limit:
        raise Rejected("too_many", f"{name} has {count} entries, limit {limit}")


@dataclass
class StampGuard:
    """Time checks of one input stream (stamps in seconds).

    * a stamp more than ``max_future`` ahead of ``now`` is rejected
      (``stamp_in_future``);
    * a stamp more than ``max_age`` behind ``now`` is rejected
      (``stamp_too_old``);
    * a stamp earlier than the last accepted one by more than
      ``reset_backwards`` means time jumped back (bag loop, simulator
      restart): :meth:`check` returns ``"reset"`` so the caller resets its
      estimators cleanly; a smaller step back is rejected as out of order
      (``time_backwards``) unless ``allow_out_of_order``.
    * with ``reset_confirm`` = n > 1 one stale message (a late delivery) does not
      reset: a jump back is rejected (``time_backwards``) until n consecutive stamps,
      non-decreasing among themselves and all more than ``reset_backwards`` behind
      the last accepted one, confirm the new timeline; the n-th returns ``"reset"``.
      A stamp of the old timeline in between cancels the pending jump.
    """

    max_future: float = 0.5
    max_age: float = 5.0
    reset_backwards: float = 2.0
    allow_out_of_order: bool = False
    last: float | None = None
    reset_confirm: int = 1
    _pending: list[float] = field(default_factory=list, repr=False)

    def check(self, stamp: float, now: float | None = None) -> str:
        """Return ``"ok"`` or ``"reset"``; raise :class:`Rejected` otherwise."""
        t = finite_scalar(stamp, "stamp")
        if now is not None:
            if t - now > self.max_future:
                raise Rejected("stamp_in_future", f"stamp {t:.3f} is {t - now:.3f} s ahead")
            if now - t > self.max_age:
                raise Rejected("stamp_too_old", f"stamp {t:.3f} is {now - t:.3f} s old")
        if self.last is not None and t < self.last:
            if self.last - t > self.reset_backwards:
                if self._pending and t < self._pending[-1]:
                    self._pending.clear()
                self._pending.append(t)
                if len(self._pending) < self.reset_confirm:
                    raise Rejected(
                        "time_backwards",
                        f"stamp {t:.6f} jumps back from {self.last:.6f} "
                        f"({len(self._pending)}/{self.reset_confirm} to reset)",
                    )
                self._pending.clear()
                self.last = t
                return "reset"
            self._pending.clear()
            if not self.allow_out_of_order:
                raise Rejected("time_backwards", f"stamp {t:.6f} < last {self.last:.6f}")
            return "ok"
        self._pending.clear()
        self.last = t
        return "ok"

    def forget(self) -> None:
        """Accept any next stamp (after the caller reset on another stream's jump)."""
        self.last = None
        self._pending.clear()


@dataclass
class RateLimiter:
    """Reject inputs arriving faster than ``max_rate`` [Hz] (token bucket, burst ``burst``)."""

    max_rate: float
    burst: float = 5.0
    _tokens: float = field(default=-1.0, repr=False)
    _last: float | None = field(default=None, repr=False)

    def check(self, now: float) -> None:
        if self._tokens < 0.0:
            self._tokens = self.burst
        if self._last is not None:
            self._tokens = min(self.burst, self._tokens + (now - self._last) * self.max_rate)
        self._last = now
        if self._tokens < 1.0:
            raise Rejected("rate_exceeded", f"more than {self.max_rate:g} Hz")
        self._tokens -= 1.0

    def take(self, n: int, now: float) -> int:
        """``n`` :meth:`check` calls at the same time ``now`` (one batch of inputs): how
        many pass (the first ones; the others are rejected as ``rate_exceeded``)."""
        if n <= 0:
            return 0
        if self._tokens < 0.0:
            self._tokens = self.burst
        if self._last is not None:
            self._tokens = min(self.burst, self._tokens + (now - self._last) * self.max_rate)
        self._last = now
        ok = 0
        while ok < n and self._tokens >= 1.0:
            self._tokens -= 1.0
            ok += 1
        return ok


class RejectCounter:
    """Counts rejections by (input, reason) for diagnostics."""

    def __init__(self) -> None:
        self.counts: collections.Counter[tuple[str, str]] = collections.Counter()
        self.last_detail: dict[str, str] = {}

    def add(self, source: str, exc: Rejected) -> None:
        self.counts[(source, exc.reason)] += 1
        self.last_detail[source] = exc.detail

    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> Mapping[str, int]:
        """``{"source/reason": count}``, for DiagnosticStatus key/values."""
        return {f"{s}/{r}": n for (s, r), n in sorted(self.counts.items())}


def stamp_seconds(sec: int, nanosec: int, name: str = "stamp") -> float:
    """A ``builtin_interfaces/Time`` (``sec``, ``nanosec``) as seconds, checked well-formed.

    ``sec == nanosec == 0`` is an unset ``header.stamp`` (``stamp_unset``); ``nanosec``
    outside 0..999 999 999 or a negative ``sec`` is malformed (``bad_stamp``). The
    comparison with a clock is :class:`StampGuard`'s.
    """
    s, ns = int(sec), int(nanosec)
    if s == 0 and ns == 0:
        raise Rejected("stamp_unset", f"{name} is zero (header.stamp not set)")
    if not 0 <= ns < 1_000_000_000:
        raise Rejected("bad_stamp", f"{name} nanosec={ns} outside 0..999999999")
    if s < 0:
        raise Rejected("bad_stamp", f"{name} sec={s} is negative")
    return float(s) + 1e-9 * float(ns)


def bounded_array(
    value: ArrayLike, name: str, limit: float, shape: tuple[int, ...] | None = None
) -> NDArray:
    """:func:`finite_array` whose every element has magnitude ≤ ``limit`` (``implausible``).

    Plausibility bound beside finiteness: a physically impossible magnitude (an odometry
    rate of 1e150 rad/s) is rejected before it can overflow a filter's linear algebra.
    """
    a = finite_array(value, name, shape)
    if a.size and float(np.max(np.abs(a))) > limit:
        raise Rejected("implausible", f"{name} exceeds the plausible magnitude {limit:g}")
    return a


def bounded_scalar(value: float, name: str, lo: float, hi: float) -> float:
    """A finite float in [lo, hi]; outside is ``implausible``."""
    v = finite_scalar(value, name)
    if not lo <= v <= hi:
        raise Rejected("implausible", f"{name}={v:g} outside [{lo:g}, {hi:g}]")
    return v


def sanitize_text(text: object, max_len: int = 200) -> str:
    """``text`` reduced to printable ASCII (space..~), other characters as ``?``, cut to
    ``max_len`` characters (``...`` marks a cut): safe to put in a log line (no forged
    newlines, no terminal escape sequences) whatever a sensor or a peer sent."""
    raw = text.decode("ascii", "replace") if isinstance(text, bytes | bytearray) else str(text)
    clean = "".join(c if " " <= c <= "~" else "?" for c in raw[: max_len + 1])
    return clean if len(clean) <= max_len else clean[: max(0, max_len - 3)] + "..."
