"""Input guards of the fuser and self-localization nodes (no rclpy): time and magnitudes.

Every input a node receives passes these checks *before* it can move a filter
(issue 20). Each returns ``None`` for a good input or a short, stable reason
that the node counts in its diagnostics (``rejected_<topic>_<reason>``).

Time (:func:`check_stamp`): a stamp is judged against the node's clock
``now`` (ROS time: wall clock, or ``/clock`` under ``use_sim_time``):

* ``stamp_unset``  — sec = nanosec = 0 (a ``header.stamp`` never filled in);
* ``stamp_bad``    — negative seconds or nanosec ≥ 10⁹ (not a valid Time);
* ``clock_unset``  — the node's own clock reads 0 (sim time before the first
  ``/clock``): nothing can be judged, so nothing is applied;
* ``stamp_future`` — more than ``max_future`` ahead of ``now``;
* ``stamp_too_old`` — more than ``max_age`` behind ``now``.

Own inputs come from the same machine (or one kept in sync), so the future
bound is small: at its default (0.1 s, below the fuser's ``reorder_tolerance``
of 0.2 s) a single input stamped ahead can never make the next genuine inputs
stale, at worst they are applied at the fuser's time. The far-past bound keeps
a replayed or mis-stamped input from looking like a clock jump back.

Magnitudes (:class:`Plausibility`): finiteness alone lets 1e308 through, and
1e308 squared is inf, which is how one odometry message used to reach
``LinAlgError`` inside the prediction. Every numeric field has a physical
bound; these are far beyond any robot relloc serves (ground robots and small
MAVs), and far inside the range where float64 products overflow.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

NSEC = 1_000_000_000


def check_stamp(
    sec: int, nanosec: int, now: float, max_future: float, max_age: float
) -> str | None:
    """None if the stamp (sec, nanosec) may move a filter at node time ``now`` [s], else why."""
    try:
        sec, nanosec = int(sec), int(nanosec)
    except (TypeError, ValueError, OverflowError):
        return "stamp_bad"
    if sec == 0 and nanosec == 0:
        return "stamp_unset"
    if sec < 0 or not 0 <= nanosec < NSEC:
        return "stamp_bad"
    if not (math.isfinite(now) and now > 0.0):
        return "clock_unset"
    t = sec + 1e-9 * nanosec
    if t - now > max_future:
        return "stamp_future"
    if now - t > max_age:
        return "stamp_too_old"
    return None


@dataclass(frozen=True)
class Plausibility:
    """Physical bounds on the numeric inputs of the fuser and self-localization nodes.

    Attributes:
        max_speed: |linear velocity| component bound [m/s] (odometry, tracks).
        max_turn_rate: |yaw rate| bound [rad/s].
        max_range: longest relative or landmark range [m].
        max_position: |coordinate| bound of a pose input [m].
        max_variance: largest variance of any input [SI units squared]; larger
            says "I know nothing", which 0 ("unknown") says without overflow.
        min_variance: smallest non-zero variance accepted (below it the
            input would act as an exact constraint and make matrices singular).
        quaternion_tol: accepted deviation of a quaternion's norm from 1.
    """

    max_speed: float = 50.0
    max_turn_rate: float = 20.0
    max_range: float = 1e3
    max_position: float = 1e5
    max_variance: float = 1e6
    min_variance: float = 1e-12
    quaternion_tol: float = 0.05

    def values(self, vals: Iterable[float], bound: float) -> str | None:
        """``non_finite`` / ``implausible`` for values outside ±bound, else None."""
        for v in vals:
            if not math.isfinite(v):
                return "non_finite"
            if abs(v) > bound:
                return "implausible"
        return None

    def variance(self, v: float, zero_ok: bool = True) -> str | None:
        """A variance: 0 (unknown) if ``zero_ok``, else within [min_variance, max_variance]."""
        if not math.isfinite(v):
            return "non_finite"
        if v == 0.0 and zero_ok:
            return None
        if not self.min_variance <= v <= self.max_variance:
            return "implausible_variance"
        return None

    def covariance(self, C: ArrayLike, n: int) -> str | None:
        """An n×n covariance block whose zero rows mean unknown: finite, bounded, symmetric.

        The diagonal must lie in {0} ∪ [min_variance, max_variance] and every
        off-diagonal |C_ij| ≤ sqrt(C_ii C_jj) (a Cauchy-Schwarz bound, necessary
        for positive semi-definiteness and cheap).
        """
        try:
            A = np.asarray(C, dtype=float).reshape(n, n)
        except (TypeError, ValueError):
            return "bad_shape"
        if not np.all(np.isfinite(A)):
            return "non_finite"
        d = np.diag(A)
        if np.any(d < 0.0) or np.any((d > 0.0) & (d < self.min_variance)):
            return "implausible_variance"
        if np.any(d > self.max_variance):
            return "implausible_variance"
        if float(np.max(np.abs(A - A.T))) > 1e-9 * max(1.0, float(np.max(np.abs(A)))):
            return "not_symmetric"
        bound = np.sqrt(np.outer(d, d)) * (1.0 + 1e-9) + 1e-300
        off = ~np.eye(n, dtype=bool)
        if np.any(np.abs(A[off]) > bound[off]):
            return "not_positive_semidefinite"
        return None

    def quaternion(self, q_wxyz: ArrayLike) -> str | None:
        """A finite quaternion of norm 1 ± ``quaternion_tol``."""
        q = np.asarray(q_wxyz, dtype=float).reshape(-1)
        if q.size != 4 or not np.all(np.isfinite(q)):
            return "non_finite"
        if float(np.max(np.abs(q))) > 2.0:  # before squaring: 1e308² overflows
            return "bad_quaternion"
        if abs(float(np.linalg.norm(q)) - 1.0) > self.quaternion_tol:
            return "bad_quaternion"
        return None

    def measurement(
        self, r: float, az: float, el: float, var_r: float, var_az: float, var_el: float
    ) -> str | None:
        """A range/bearing reading: 0 < r ≤ max_range, finite angles within ±4π, variances."""
        for v in (r, az, el):
            if not math.isfinite(v):
                return "non_finite"
        if not 0.0 < r <= self.max_range:
            return "bad_range"
        if abs(az) > 4.0 * math.pi or abs(el) > 4.0 * math.pi:
            return "implausible"
        for v in (var_r, var_az, var_el):
            reason = self.variance(v)
            if reason is not None:
                return reason
        return None

    def odometry(self, v: ArrayLike, omega: float, twist_cov: ArrayLike | None) -> str | None:
        """Own velocity (3,) [m/s], yaw rate [rad/s] and the 6x6 twist covariance (or None)."""
        reason = self.values(np.asarray(v, dtype=float).reshape(-1), self.max_speed)
        if reason is None:
            reason = self.values((float(omega),), self.max_turn_rate)
        if reason is None and twist_cov is not None:
            reason = self.covariance(twist_cov, 6)
        return reason

    def pose(self, position: ArrayLike, q_wxyz: ArrayLike, pose_cov: ArrayLike) -> str | None:
        """A pose input: position (3,) [m], quaternion, 6x6 covariance."""
        reason = self.values(np.asarray(position, dtype=float).reshape(-1), self.max_position)
        if reason is None:
            reason = self.quaternion(q_wxyz)
        if reason is None:
            reason = self.covariance(pose_cov, 6)
        return reason


def all_finite(*arrays: ArrayLike) -> bool:
    """True if every value of every array is finite (output check before publishing)."""
    for a in arrays:
        try:
            if not np.all(np.isfinite(np.asarray(a, dtype=float))):
                return False
        except (TypeError, ValueError):
            return False
    return True


__all__ = ["NSEC", "Plausibility", "all_finite", "check_stamp"]
