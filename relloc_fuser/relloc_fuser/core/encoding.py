"""Compact track lists: float32 sigmas + correlations, and delta lists (issue 19; no rclpy).

A relloc_msgs/Track carries its 8×8 covariance as 64 float64 (every
off-diagonal entry twice) — ≈ 600 B a track, so at 20 robots a TrackList
was only 2.8× smaller than relaying every raw measurement. The compact form
(relloc_msgs/CompactTrack) sends each covariance once, as the 8 standard
deviations σ_k and the 28 correlations C_jk (j < k) above the diagonal,
state, σ and C in float32: 8 + 8 + 28 = 44 numbers, 184 B a track with the
id, kind, weight and flag.

**Why σ + correlation, not the upper triangle of P.** Same count (36
numbers), but scale-free: track covariances span ten decades (a navigation
track's pose variance is 1e-10 while its velocity variance is ~1), and a
float32 rounding of P itself perturbs every eigenvalue by up to ≈ 8·2⁻²⁴·
max|P_jk|, which makes such a matrix indefinite. Rounding σ and C instead
perturbs C by ‖E‖₂ ≤ 8·2⁻²⁴ ≈ 4.8e-7 whatever the scales, so the decoded
P = D C D stays positive definite whenever the smallest eigenvalue of the
*correlation* matrix exceeds that — which only nearly deterministic
combinations of states violate.

**Why float32, not int16 correlations.** int16 (resolution 3e-5) would save
another 56 B a track, but the strong correlations of fused tracks (heading
with the position of a far robot, |ρ| ≈ 0.99-0.999) make the conditional
variance σ²(1 − ρ²) sensitive to ρ: at ρ = 0.999, a 3e-5 error changes it by
3 %, at 0.9999 by 30 %. float32 keeps it below 1e-3 up to ρ = 1 − 1e-4.

**Stated precision** (tested): state and σ to a relative 2⁻²⁴ (6e-8; the
state in absolute terms ≤ 6e-8·|x|, 0.6 µm at 10 m), correlations to an
absolute 2⁻²⁴, the weight to 6e-8. Values outside float32's range
(|x| > 3.4e38) become inf and are rejected by the validation.

**Positive definiteness** (tested): :func:`decode_track` checks C by a
Cholesky factorisation; if it fails, or C's smallest eigenvalue is below
``CORRELATION_FLOOR`` (1e-6, twice the rounding bound), C's eigenvalues are
floored there and C rescaled to unit diagonal (counted as a repair): the
decoded covariance is always symmetric positive definite, and a repair
only ever makes it more conservative in the direction that was lost.

**Delta lists** (optional, :class:`DeltaEncoder` / :class:`DeltaDecoder`):
between complete lists (one every ``full_every``), a sender sends only the
navigation track and the mixtures of the robots whose tracks moved, since
the last complete list, by more than ``threshold`` standard deviations
(Mahalanobis, all 8 rows, under the complete list's covariance), changed
any standard deviation by more than ``sigma_change`` (relative), or changed
their number of components; the receiver takes every other robot's tracks
from that complete list. Changing the set of robots forces a complete list.
The reconstruction therefore differs from the sender's current state by at
most ``threshold`` σ in the mean and ``sigma_change`` in each σ (tested).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import TRACK_DIM

from .tracks import KIND_NAVIGATION, TrackData, TrackList

FloatArray = NDArray[np.float64]

#: indices (j, k), j < k, of the correlations in a CompactTrack, row by row
_UPPER = np.triu_indices(TRACK_DIM, 1)
N_CORRELATIONS = len(_UPPER[0])  # 28
#: floor of the correlation matrix's eigenvalues after decoding (2× the float32 rounding bound)
CORRELATION_FLOOR = 1e-6
#: largest standard deviation sent [SI units] (float32 range)
MAX_SIGMA = 1e18


def _f32(v: Any) -> tuple[float, ...]:
    """Values rounded to float32 (as Python floats: what the message carries)."""
    return tuple(float(x) for x in np.asarray(v, dtype=np.float32).reshape(-1))


@dataclass(frozen=True)
class CompactData:
    """One track as relloc_msgs/CompactTrack (values already rounded to float32)."""

    robot_id: int
    kind: int
    weight: float
    state: tuple[float, ...]  # (8,)
    sigma: tuple[float, ...]  # (8,) standard deviations
    correlation: tuple[float, ...]  # (28,) C_jk, j < k, row by row
    heading_initialized: bool

    @staticmethod
    def from_fields(m: Any) -> CompactData:
        """Copy of anything with relloc_msgs/CompactTrack's fields (raises ValueError/TypeError)."""
        return CompactData(
            int(m.robot_id),
            int(m.kind),
            float(m.weight),
            tuple(float(v) for v in m.state),
            tuple(float(v) for v in m.sigma),
            tuple(float(v) for v in m.correlation),
            bool(m.heading_initialized),
        )


def encode_track(t: TrackData) -> CompactData:
    """TrackData (float64, full covariance) → CompactData (float32 σ and correlations)."""
    P = t.P
    P = 0.5 * (P + P.T)
    d = np.sqrt(np.clip(np.diag(P), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        C = P / np.outer(d, d)
    C = np.where(np.isfinite(C), np.clip(C, -1.0, 1.0), 0.0)
    return CompactData(
        int(t.robot_id),
        int(t.kind),
        _f32([t.weight])[0],
        _f32(t.state),
        _f32(np.clip(d, 0.0, MAX_SIGMA)),
        _f32(C[_UPPER]),
        bool(t.heading_initialized),
    )


def correlation_matrix(c: Sequence[float]) -> FloatArray:
    """(8, 8) unit-diagonal symmetric matrix from the 28 correlations of a CompactTrack."""
    C = np.eye(TRACK_DIM)
    C[_UPPER] = np.asarray(c, dtype=float)
    C.T[_UPPER] = C[_UPPER]
    return C


def repair_correlation(C: FloatArray) -> tuple[FloatArray, bool]:
    """C itself if positive definite with λ_min ≥ ``CORRELATION_FLOOR``; else eigenvalues
    floored there and rescaled to unit diagonal. Returns (C, repaired)."""
    try:
        np.linalg.cholesky(C)
        if float(np.linalg.eigvalsh(C)[0]) >= CORRELATION_FLOOR:
            return C, False
    except np.linalg.LinAlgError:
        pass
    lam, V = np.linalg.eigh(0.5 * (C + C.T))
    C2 = (V * np.maximum(lam, CORRELATION_FLOOR)) @ V.T
    s = np.sqrt(np.diag(C2))
    C2 = C2 / np.outer(s, s)
    C2 = 0.5 * (C2 + C2.T)
    # rescaling keeps the floor up to the ratio of the diagonal; assert the guarantee
    if float(np.linalg.eigvalsh(C2)[0]) < 0.5 * CORRELATION_FLOOR:
        lam, V = np.linalg.eigh(C2)
        C2 = (V * np.maximum(lam, CORRELATION_FLOOR)) @ V.T
    return C2, True


def decode_track(c: CompactData) -> tuple[TrackData, bool]:
    """CompactData → (TrackData with a symmetric positive definite covariance, repaired).

    Raises ValueError on wrong lengths, non-finite values or a σ ≤ 0.
    """
    if len(c.state) != TRACK_DIM or len(c.sigma) != TRACK_DIM:
        raise ValueError("a compact track needs 8 state values and 8 sigmas")
    if len(c.correlation) != N_CORRELATIONS:
        raise ValueError(f"a compact track needs {N_CORRELATIONS} correlations")
    s = np.asarray(c.sigma, dtype=float)
    rho = np.asarray(c.correlation, dtype=float)
    finite = np.all(np.isfinite(s)) and np.all(np.isfinite(rho))
    if not (finite and np.all(np.isfinite(np.asarray(c.state, dtype=float)))):
        raise ValueError("compact track: state, sigmas and correlations must be finite")
    if not np.all(s > 0.0):
        raise ValueError("compact track: sigmas must be > 0")
    if float(np.max(np.abs(rho))) > 1.0 + 1e-6:
        raise ValueError("compact track: correlation outside [-1, 1]")
    C, repaired = repair_correlation(correlation_matrix(np.clip(rho, -1.0, 1.0)))
    P = C * np.outer(s, s)
    P = 0.5 * (P + P.T)
    return (
        TrackData(
            int(c.robot_id),
            int(c.kind),
            float(c.weight),
            tuple(float(v) for v in c.state),
            tuple(float(v) for v in P.reshape(-1)),
            bool(c.heading_initialized),
        ),
        repaired,
    )


def encode_tracks(tracks: Sequence[TrackData]) -> tuple[CompactData, ...]:
    return tuple(encode_track(t) for t in tracks)


def decode_tracks(
    compact: Sequence[CompactData], counters: Counter[str] | None = None
) -> tuple[TrackData, ...]:
    """Decode every track; repairs are counted in ``counters["pd_repaired"]``."""
    out = []
    for c in compact:
        t, repaired = decode_track(c)
        if repaired and counters is not None:
            counters["pd_repaired"] += 1
        out.append(t)
    return tuple(out)


# ----------------------------------------------------------------------------
# delta lists
# ----------------------------------------------------------------------------


def _by_robot(tracks: Sequence[Any]) -> dict[tuple[int, int], list[Any]]:
    out: dict[tuple[int, int], list[Any]] = {}
    for t in tracks:
        out.setdefault((int(t.kind), int(t.robot_id)), []).append(t)
    return out


def _changed(now: list[TrackData], base: list[TrackData], thr: float, sig: float) -> bool:
    """Has one robot's mixture moved beyond the delta thresholds since the complete list?"""
    if len(now) != len(base):
        return True
    for a, b in zip(now, base):
        d = a.x - b.x
        d[3] = math.remainder(float(d[3]), 2.0 * math.pi)
        try:
            m2 = float(d @ np.linalg.solve(b.P, d))
        except np.linalg.LinAlgError:
            return True
        if not m2 <= thr * thr:
            return True
        ra = np.sqrt(np.clip(np.diag(a.P), 1e-300, None))
        rb = np.sqrt(np.clip(np.diag(b.P), 1e-300, None))
        if not float(np.max(np.abs(np.log(ra / rb)))) <= math.log1p(sig):
            return True
        if abs(a.weight - b.weight) > 0.05:
            return True
    return False


class DeltaEncoder:
    """Sending side of delta lists (see the module docstring).

    Args:
        threshold: mean change [σ, Mahalanobis over the 8 rows] that makes a robot's
            mixture be sent again; 0 disables deltas (every list complete).
        sigma_change: relative change of any σ that makes it be sent again.
        full_every: a complete list at least every this many lists.
        compact: the lists go out as float32 compact tracks (the base is then kept as
            the receivers decode it, so the thresholds hold for what they hold).
    """

    def __init__(
        self,
        threshold: float,
        sigma_change: float = 0.1,
        full_every: int = 5,
        compact: bool = True,
    ) -> None:
        if threshold < 0.0 or sigma_change <= 0.0 or full_every < 1:
            raise ValueError("delta threshold >= 0, sigma_change > 0, full_every >= 1")
        self.compact = compact
        self.threshold = threshold
        self.sigma_change = sigma_change
        self.full_every = full_every
        self._base: TrackList | None = None  # the last complete list, as the receivers decode it
        self._since = 0
        #: lists sent complete / as deltas, tracks left out of deltas
        self.stats: Counter[str] = Counter()

    def encode(self, lst: TrackList) -> tuple[tuple[TrackData, ...], int]:
        """(tracks to send, base_sequence): base 0 = complete list, else the delta's base."""
        now = _by_robot(lst.tracks)
        base = self._base
        complete = (
            self.threshold <= 0.0
            or base is None
            or self._since + 1 >= self.full_every
            or set(now) != set(_by_robot(base.tracks))
        )
        if complete or base is None:
            # the base is what the receivers will hold: the float32-rounded list
            held = lst.tracks
            if self.compact:
                held = tuple(decode_track(encode_track(t))[0] for t in lst.tracks)
            self._base = TrackList(lst.sender_id, lst.sequence, lst.stamp, held)
            self._since = 0
            self.stats["complete"] += 1
            return lst.tracks, 0
        old = _by_robot(base.tracks)
        out: list[TrackData] = []
        for key, mix in now.items():
            if key[0] == KIND_NAVIGATION or _changed(
                mix, old[key], self.threshold, self.sigma_change
            ):
                out.extend(mix)
            else:
                self.stats["tracks_left_out"] += len(mix)
        self._since += 1
        self.stats["delta"] += 1
        return tuple(out), base.sequence % (1 << 32)


class DeltaDecoder:
    """Receiving side: complete lists per sender, deltas expanded against them."""

    def __init__(self) -> None:
        self._base: dict[int, tuple[int, tuple[TrackData, ...]]] = {}
        #: deltas whose complete list was not received (dropped: the next complete one repairs)
        self.rejected: Counter[str] = Counter()

    def expand(
        self, sender: int, sequence: int, base_sequence: int, tracks: tuple[TrackData, ...]
    ) -> tuple[TrackData, ...] | None:
        """The complete track set of a received list; None for a delta without its base."""
        if base_sequence == 0:
            self._base[sender] = (sequence, tracks)
            return tracks
        held = self._base.get(sender)
        if held is None or held[0] != base_sequence:
            self.rejected["delta_without_base"] += 1
            return None
        sent = _by_robot(tracks)
        out: list[TrackData] = []
        for key, mix in _by_robot(held[1]).items():
            out.extend(sent.pop(key, mix))
        if sent:  # a robot the complete list did not have: malformed delta
            self.rejected["delta_new_robot"] += 1
            return None
        return tuple(out)

    def forget(self) -> None:
        self._base.clear()


__all__ = [
    "CORRELATION_FLOOR",
    "CompactData",
    "DeltaDecoder",
    "DeltaEncoder",
    "correlation_matrix",
    "decode_track",
    "decode_tracks",
    "encode_track",
    "encode_tracks",
    "repair_correlation",
]
