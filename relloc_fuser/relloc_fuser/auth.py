"""Authenticated track exchange: HMAC-SHA256 over a canonical TrackList (no rclpy).

Threat model (README, "Security"): a team shares a secret key. Anyone on
the DDS network can publish on ``/relloc/tracks``; without the key they cannot
produce a list that a receiver accepts, nor replay an old list of a real
member to drag estimates back in time. This protects the *estimates* against
strangers and replays; it does not hide the traffic (no encryption), does not
protect against a member whose key leaked, and does not stop flooding (rate
limits in the fuser do that). Transport-level security (SROS2 / DDS Security
with a security-enabled RMW on a full ROS install) is the complement: it
authenticates participants and encrypts, but the PyPI Fast DDS build relloc
uses here has it disabled.

What is signed: the canonical byte string of :func:`canonical_bytes` —
a version tag, key id, sender id, sequence number, stamp and every track
field in a fixed order and fixed width (big-endian), so that the tag does not
depend on any CDR padding or on the language that produced the list; with
the compact encoding (issue 19) also every compact track (float32 as sent)
and the delta base sequence.

Receivers (:class:`TrackListVerifier`) drop, and count by reason:

* ``unsigned``  — no tag while the team uses a key;
* ``wrong_key`` — key id is not the team's;
* ``forged``    — tag does not match (content changed or made without the key);
* ``replayed``  — authentic but not newer than the last list accepted from
  that sender (old stamp), i.e. a replay or a reordered duplicate;
* ``stale`` / ``future`` — authentic and new but its stamp is outside the
  freshness window around the receiver's clock.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

CANONICAL_VERSION = b"RLTL\x01"
TAG_BYTES = 32
MIN_KEY_BYTES = 16


class TrackLike(Protocol):
    """What the signature reads of a track (relloc_msgs/Track or the library's TrackData)."""

    @property
    def robot_id(self) -> int: ...
    @property
    def kind(self) -> int: ...
    @property
    def weight(self) -> float: ...
    @property
    def state(self) -> Sequence[float]: ...
    @property
    def covariance(self) -> Sequence[float]: ...
    @property
    def heading_initialized(self) -> bool: ...


@dataclass(frozen=True)
class TeamKey:
    """A team secret and its public 32-bit id (first 4 bytes of SHA-256 of the key)."""

    secret: bytes

    def __post_init__(self) -> None:
        if len(self.secret) < MIN_KEY_BYTES:
            raise ValueError(f"team key must have at least {MIN_KEY_BYTES} bytes")

    @property
    def key_id(self) -> int:
        return int.from_bytes(hashlib.sha256(self.secret).digest()[:4], "big") or 1

    @classmethod
    def from_file(cls, path: str | Path) -> TeamKey:
        """Read a key file: hex text (64+ hex digits) or raw bytes (≥ 16 bytes).

        Raises ValueError with the reason when the file is too short.
        """
        data = Path(path).read_bytes()
        text = data.strip()
        try:
            secret = bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            secret = data
        return cls(secret)


class CompactTrackLike(Protocol):
    """What the signature reads of a compact track (relloc_msgs/CompactTrack or CompactData)."""

    @property
    def robot_id(self) -> int: ...
    @property
    def kind(self) -> int: ...
    @property
    def weight(self) -> float: ...
    @property
    def state(self) -> Sequence[float]: ...
    @property
    def sigma(self) -> Sequence[float]: ...
    @property
    def correlation(self) -> Sequence[float]: ...
    @property
    def heading_initialized(self) -> bool: ...


def _compact_bytes(compact: Sequence[CompactTrackLike], base_sequence: int) -> bytes:
    """The compact section (issue 19): base sequence, count, every compact track's fields
    as the float32 they are sent in (big-endian, so the bytes equal what was sent)."""
    parts = [b"C", struct.pack(">IH", base_sequence, len(compact))]
    for t in compact:
        state, sigma = [float(x) for x in t.state], [float(x) for x in t.sigma]
        corr = [float(x) for x in t.correlation]
        if len(state) != 8 or len(sigma) != 8 or len(corr) != 28:
            raise ValueError("a compact track needs 8 state values, 8 sigmas, 28 correlations")
        parts.append(struct.pack(">HBf", t.robot_id, t.kind, float(t.weight)))
        parts.append(struct.pack(">8f8f28f", *state, *sigma, *corr))
        parts.append(b"\x01" if t.heading_initialized else b"\x00")
    return b"".join(parts)


def canonical_bytes(
    key_id: int,
    sender_id: int,
    sequence: int,
    stamp_sec: int,
    stamp_nanosec: int,
    tracks: Sequence[TrackLike],
    compact: Sequence[CompactTrackLike] = (),
    base_sequence: int = 0,
) -> bytes:
    """The byte string the tag is computed over (see the module docstring).

    A list with compact tracks or a delta base (relloc_msgs/TrackList's
    ``compact_tracks``, ``base_sequence``, issue 19) appends a section ``b"C"`` with
    them; without, the bytes are those of the original form (old tags stay valid).
    """
    parts = [
        CANONICAL_VERSION,
        struct.pack(">IHIiIH", key_id, sender_id, sequence, stamp_sec, stamp_nanosec, len(tracks)),
    ]
    for t in tracks:
        state = [float(x) for x in t.state]
        cov = [float(x) for x in t.covariance]
        if len(state) != 8 or len(cov) != 64:
            raise ValueError("a track needs 8 state values and 64 covariance values")
        parts.append(struct.pack(">HBd", t.robot_id, t.kind, float(t.weight)))
        parts.append(struct.pack(">8d", *state))
        parts.append(struct.pack(">64d", *cov))
        parts.append(b"\x01" if t.heading_initialized else b"\x00")
    if compact or base_sequence:
        parts.append(_compact_bytes(compact, base_sequence))
    return b"".join(parts)


def sign(
    key: TeamKey,
    sender_id: int,
    sequence: int,
    stamp_sec: int,
    stamp_nanosec: int,
    tracks: Sequence[TrackLike],
    compact: Sequence[CompactTrackLike] = (),
    base_sequence: int = 0,
) -> bytes:
    """HMAC-SHA256 tag (32 bytes) of a track list under the team key."""
    data = canonical_bytes(
        key.key_id, sender_id, sequence, stamp_sec, stamp_nanosec, tracks, compact, base_sequence
    )
    return hmac.new(key.secret, data, hashlib.sha256).digest()


@dataclass
class TrackListVerifier:
    """Accept/reject received track lists; one instance per receiving fuser.

    ``key``: the team key, or None when the team runs unsigned (then every
    list is accepted as far as authentication goes, and only the
    replay/freshness rules apply). ``max_age`` / ``max_future`` [s]: the
    freshness window around the receiver's clock.
    """

    key: TeamKey | None
    max_age: float = 5.0
    max_future: float = 1.0
    last_stamp: dict[int, float] = field(default_factory=dict)
    last_sequence: dict[int, int] = field(default_factory=dict)
    rejected: collections.Counter[str] = field(default_factory=collections.Counter)
    accepted: int = 0
    restarts: int = 0

    def check(
        self,
        key_id: int,
        tag: bytes,
        sender_id: int,
        sequence: int,
        stamp_sec: int,
        stamp_nanosec: int,
        tracks: Sequence[TrackLike],
        now: float,
        compact: Sequence[CompactTrackLike] = (),
        base_sequence: int = 0,
    ) -> str | None:
        """None when the list is accepted, else the reason it is dropped (also counted)."""
        reason = self._reason(
            key_id,
            bytes(tag),
            sender_id,
            sequence,
            stamp_sec,
            stamp_nanosec,
            tracks,
            now,
            compact,
            base_sequence,
        )
        if reason is not None:
            self.rejected[reason] += 1
            return reason
        stamp = stamp_sec + 1e-9 * stamp_nanosec
        prev_seq = self.last_sequence.get(sender_id)
        if prev_seq is not None and sequence <= prev_seq:
            self.restarts += 1  # newer stamp, sequence started again: the peer restarted
        self.last_stamp[sender_id] = stamp
        self.last_sequence[sender_id] = sequence
        self.accepted += 1
        return None

    def _reason(
        self,
        key_id: int,
        tag: bytes,
        sender_id: int,
        sequence: int,
        stamp_sec: int,
        stamp_nanosec: int,
        tracks: Sequence[TrackLike],
        now: float,
        compact: Sequence[CompactTrackLike] = (),
        base_sequence: int = 0,
    ) -> str | None:
        if self.key is not None:
            if not tag:
                return "unsigned"
            if key_id != self.key.key_id:
                return "wrong_key"
            try:
                expected = sign(
                    self.key,
                    sender_id,
                    sequence,
                    stamp_sec,
                    stamp_nanosec,
                    tracks,
                    compact,
                    base_sequence,
                )
            except (ValueError, struct.error):
                return "forged"
            if not hmac.compare_digest(expected, tag):
                return "forged"
        stamp = stamp_sec + 1e-9 * stamp_nanosec
        if not math.isfinite(stamp):
            return "forged"
        last = self.last_stamp.get(sender_id)
        if last is not None and stamp <= last:
            return "replayed"
        if now - stamp > self.max_age:
            return "stale"
        if stamp - now > self.max_future:
            return "future"
        return None
