"""Intake of received track lists: the accept/reject decision of ``fuser_node`` without ROS.

A list travels as a :class:`SignedList` — the fields of relloc_msgs/TrackList
that the team key signs (key id, tag, sender id, sequence, stamp as
sec/nanosec, tracks). :func:`seal` makes one from a :class:`TrackList` on the
sending side; :class:`TrackListIntake` runs every check on the receiving side
in one fixed order and hands only accepted lists to :meth:`Fuser.fuse`:

1. own list (DDS echoes it) — ignored, not counted;
2. size: more than ``max_tracks`` tracks — ``too_many`` (before any HMAC work);
3. authentication and freshness (:class:`relloc_fuser.auth.TrackListVerifier`):
   ``unsigned``, ``wrong_key``, ``forged``, ``replayed``, ``stale``, ``future``;
4. conversion and contents (:meth:`TrackList.validate`): ``malformed``,
   ``bad_shape``, ``bad_covariance``, ``bad_value``, ...;
5. the fuser's own rules (:meth:`Fuser.fuse`): ``out_of_order``, ``stale``
   (against the fuser's time), ``inconsistent`` / ``quarantined`` (peer
   consistency check).

Every rejection is counted by reason in :attr:`TrackListIntake.rejected`; a
rejected list never reaches the fuser's state. ``fuser_node`` is a thin
wrapper around this class, so the library tests exercise the node's decision.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace

from ..auth import CompactTrackLike, TeamKey, TrackLike, TrackListVerifier, sign
from .encoding import CompactData, DeltaDecoder, decode_tracks, encode_tracks
from .fuser import Fuser, FuseReport
from .tracks import TrackData, TrackList

#: default bound on the tracks of one received list (8 components × 64 robots)
MAX_TRACKS = 512


def split_stamp(t: float) -> tuple[int, int]:
    """Seconds (t ≥ 0) → (sec, nanosec) as builtin_interfaces/Time."""
    sec = math.floor(t)
    nsec = round((t - sec) * 1e9)
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return int(sec), int(nsec)


@dataclass(frozen=True)
class SignedList:
    """The signed fields of relloc_msgs/TrackList (key_id 0 and empty tag: unsigned)."""

    key_id: int
    tag: bytes
    sender_id: int
    sequence: int
    stamp_sec: int
    stamp_nanosec: int
    tracks: tuple[TrackLike, ...]
    #: compact tracks (relloc_msgs/CompactTrack, issue 19) and the delta base (0: complete)
    compact: tuple[CompactTrackLike, ...] = ()
    base_sequence: int = 0

    @property
    def stamp(self) -> float:
        """Time of validity [s]."""
        return float(self.stamp_sec) + 1e-9 * float(self.stamp_nanosec)

    def to_track_list(self, counters: Counter[str] | None = None) -> TrackList:
        """The library list, compact tracks decoded (PD-repaired ones counted in
        ``counters["pd_repaired"]``); a delta stays a delta (see :class:`DeltaDecoder`).
        Raises ValueError/TypeError on non-numeric or malformed fields."""
        tracks = tuple(TrackData.from_fields(m) for m in self.tracks)
        if self.compact:
            comp = tuple(CompactData.from_fields(m) for m in self.compact)
            tracks += decode_tracks(comp, counters)
        return TrackList(int(self.sender_id), int(self.sequence), self.stamp, tracks)


#: encodings of :func:`seal`: the original float64 Track[] or CompactTrack[] (float32)
ENCODINGS = ("float64", "float32")


def seal(
    lst: TrackList, key: TeamKey | None, encoding: str = "float64", base_sequence: int = 0
) -> SignedList:
    """The list as it goes on the wire: weights clamped to [0, 1], sequence mod 2³², signed.

    ``encoding`` "float32" sends the tracks as compact tracks
    (:mod:`relloc_fuser.core.encoding`); ``base_sequence`` > 0 marks a delta list
    (:class:`relloc_fuser.core.encoding.DeltaEncoder`). Unsigned (key_id 0, empty tag)
    when ``key`` is None.
    """
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding must be one of {ENCODINGS}")
    sec, nsec = split_stamp(lst.stamp)
    tracks = tuple(replace(t, weight=float(min(max(t.weight, 0.0), 1.0))) for t in lst.tracks)
    compact: tuple[CompactData, ...] = ()
    if encoding == "float32":
        tracks, compact = (), encode_tracks(tracks)
    seq = lst.sequence % (1 << 32)
    base = base_sequence % (1 << 32)
    if key is None:
        return SignedList(0, b"", lst.sender_id, seq, sec, nsec, tracks, compact, base)
    tag = sign(key, lst.sender_id, seq, sec, nsec, tracks, compact, base)
    return SignedList(key.key_id, tag, lst.sender_id, seq, sec, nsec, tracks, compact, base)


@dataclass
class IntakeResult:
    """Outcome of one received list: accepted, or the reason it was dropped."""

    accepted: bool
    reason: str = ""
    report: FuseReport | None = None


class TrackListIntake:
    """Receiving side of the track exchange for one fuser (see the module docstring).

    Args:
        fuser: the receiving :class:`Fuser`.
        key: team key, or None for an unsigned team (replay/freshness rules still apply).
        max_age: freshness window [s] behind the receiver's clock.
        max_future: freshness window [s] ahead of the receiver's clock.
        max_tracks: largest accepted list.
    """

    def __init__(
        self,
        fuser: Fuser,
        key: TeamKey | None,
        max_age: float = 5.0,
        max_future: float = 1.0,
        max_tracks: int = MAX_TRACKS,
    ) -> None:
        self.fuser = fuser
        self.key = key
        self.max_tracks = max_tracks
        self.verifier = TrackListVerifier(key, max_age=max_age, max_future=max_future)
        #: rejected lists by reason
        self.rejected: Counter[str] = Counter()
        #: accepted (fused) lists by sender id
        self.accepted: Counter[int] = Counter()
        #: complete lists per sender, for expanding delta lists (issue 19)
        self.deltas = DeltaDecoder()
        #: decoded compact tracks whose covariance needed the eigenvalue floor
        self.decoding: Counter[str] = Counter()

    def receive(self, env: SignedList, now: float) -> IntakeResult:
        """Check one received list and fuse it if it passes; ``now`` [s] is the receiver's clock."""
        got = self.admit(env, now)
        if isinstance(got, IntakeResult):
            return got
        return self.fuse(got)

    def admit(self, env: SignedList, now: float) -> TrackList | IntakeResult:
        """Steps 1-4 up to the fuser: the authenticated, decoded (delta expanded) list, or
        the rejection (counted). ``fuser_node`` admits every list on reception and queues
        only admitted ones for the list budget (:class:`~relloc_fuser.core.schedule.
        ListScheduler`), so a list replaced in the queue by a newer one of its sender was
        authentic: forged lists cannot push genuine ones out, and a delta's base is kept."""
        if env.sender_id == self.fuser.id:
            return IntakeResult(False, "own")
        reason = self._check(env, now)
        if reason is not None:
            self.rejected[reason] += 1
            return IntakeResult(False, reason)
        try:
            lst = env.to_track_list(self.decoding)
        except (ValueError, TypeError, OverflowError):
            self.rejected["malformed"] += 1
            return IntakeResult(False, "malformed")
        full = self.deltas.expand(lst.sender_id, lst.sequence, int(env.base_sequence), lst.tracks)
        if full is None:
            self.rejected["delta_without_base"] += 1
            return IntakeResult(False, "delta_without_base")
        if full is not lst.tracks:
            lst = replace(lst, tracks=full)
        return lst

    def fuse(self, lst: TrackList) -> IntakeResult:
        """Step 5: hand an admitted list to :meth:`Fuser.fuse` (its rejections counted)."""
        rep = self.fuser.fuse(lst)
        if not rep.accepted:
            self.rejected[rep.reason] += 1
            return IntakeResult(False, rep.reason, rep)
        self.accepted[lst.sender_id] += 1
        return IntakeResult(True, "", rep)

    def _check(self, env: SignedList, now: float) -> str | None:
        if not isinstance(env.tracks, Sequence) or len(env.tracks) > self.max_tracks:
            return "too_many"
        if not 1 <= int(env.sender_id) <= 65535:
            return "bad_sender"
        try:
            if len(env.compact) > self.max_tracks:
                return "too_many"
            return self.verifier.check(
                env.key_id,
                bytes(env.tag),
                env.sender_id,
                env.sequence,
                env.stamp_sec,
                env.stamp_nanosec,
                env.tracks,
                now,
                env.compact,
                int(env.base_sequence),
            )
        except (ValueError, TypeError, OverflowError):
            return "malformed"

    def forget_peers(self) -> None:
        """Drop the replay windows (after a local clock reset: every peer's time jumped too)."""
        self.verifier.last_stamp.clear()
        self.verifier.last_sequence.clear()
        self.deltas.forget()


__all__ = [
    "ENCODINGS",
    "MAX_TRACKS",
    "IntakeResult",
    "SignedList",
    "TrackListIntake",
    "seal",
    "split_stamp",
]
