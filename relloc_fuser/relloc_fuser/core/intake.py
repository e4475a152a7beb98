"""Intake of received track lists: the accept/reject decision of ``fuser_node`` without ROS.

A list travels as a :class:`SignedList` — the fields of relloc_msgs/TrackList
that the team key signs (key id, tag, sender id, sequence, stamp as
sec/nanosec, tracks, compact tracks and delta base of issue 19, session and
heard sessions). :func:`seal` makes one from a
:class:`TrackList` on the sending side; :class:`TrackListIntake` runs every
check on the receiving side, cheapest first, and hands only accepted lists
to :meth:`Fuser.fuse`:

1. own list (DDS echoes it) — ignored, not counted;
2. cheap checks on the leading fields (:meth:`TrackListIntake.precheck`; the
   node runs them on the *serialized* list, :mod:`relloc_fuser.core.peek`,
   before rclpy builds any Python object): ``bad_sender``; ``too_many``
   (more than ``max_tracks``, or for a known sender more than twice its
   last accepted list plus 16); ``bad_stamp`` / ``stale`` / ``future``
   (against the receiver's clock); ``replayed`` (not newer than the last
   list accepted from that sender); ``rate_exceeded`` (large lists of
   senders not heard yet share a small budget, ``first_contact_rate``);
3. authentication and sessions (:class:`relloc_fuser.auth.TrackListVerifier`):
   ``unsigned``, ``wrong_key``, ``forged``, ``replayed`` (sequence within a
   session, a replaced session), ``unconfirmed_session``;
4. a per-sender budget of authentic lists (``peer_rate`` lists/s, burst 5):
   ``rate_exceeded`` — a member (or a stolen key) cannot flood the fusion;
5. conversion (compact tracks decoded, delta lists expanded:
   ``delta_without_base``) and contents (:meth:`TrackList.validate`):
   ``malformed``, ``bad_shape``, ``bad_covariance``, ``bad_value``, ...;
6. the fuser's own rules (:meth:`Fuser.fuse`): ``out_of_order``, ``stale``,
   ``ahead`` (against the fuser's time), ``inconsistent`` /
   ``inconsistent_velocity`` / ``quarantined`` (peer consistency checks).

Steps 1-5 are :meth:`TrackListIntake.admit` (``fuser_node`` queues only
admitted lists for its list budget, issue 19), step 6 :meth:`TrackListIntake.fuse`.
Replay state moves only for lists the fuser accepted
(:meth:`TrackListVerifier.commit`): a list that a check refuses, however
authentic, cannot make the next genuine list look replayed.

Clock offsets: a list's stamp is corrected by the sender's estimated clock
lead (:meth:`TrackListVerifier.clock_offset`, ≥ 0) before fusion: a peer whose
clock runs ahead has its lists used at the time they were received at the
latest, never later (0.25 s of skew on one honest robot, test_fuser_clock_skew).

Every rejection is counted by reason in :attr:`TrackListIntake.rejected`; a
rejected list never reaches the fuser's state. ``fuser_node`` is a thin
wrapper around this class, so the library tests exercise the node's decision.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

from relloc_filters.validation import RateLimiter, Rejected

from ..auth import CompactTrackLike, TeamKey, TrackLike, TrackListVerifier, sign
from .encoding import CompactData, DeltaDecoder, decode_tracks, encode_tracks
from .fuser import Fuser, FuseReport
from .tracks import TrackData, TrackList

#: default bound on the tracks of one received list (8 components × 64 robots)
MAX_TRACKS = 512
#: lists of senders not heard yet with more tracks than this share ``first_contact_rate``
FIRST_CONTACT_TRACKS = 64
#: serialized bytes allowed per track in the size checks of :meth:`TrackListIntake.precheck`
#: (a float64 Track is 588-592 B in CDR, a CompactTrack 188-196 B), and for everything else
TRACK_BYTES = 600
LIST_OVERHEAD_BYTES = 4096


def split_stamp(t: float) -> tuple[int, int]:
    """Seconds (t ≥ 0) → (sec, nanosec) as builtin_interfaces/Time."""
    sec = math.floor(t)
    nsec = round((t - sec) * 1e9)
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return int(sec), int(nsec)


@dataclass(frozen=True)
class SignedList:
    """The signed fields of relloc_msgs/TrackList (key_id 0 and empty tag: unsigned).

    ``tracks`` / ``compact`` may be relloc_msgs/Track / CompactTrack messages as
    received (no conversion before the checks) or :class:`TrackData` / CompactData.
    """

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
    #: the sender's session and the peer sessions it echoes (issue 20, relloc_fuser.auth)
    session: int = 0
    heard: tuple[int, ...] = field(default=())
    #: shared navigation frame of the navigation track ("" = the sender's own; issue 14)
    navigation_frame: str = ""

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
        return TrackList(
            int(self.sender_id), int(self.sequence), self.stamp, tracks, str(self.navigation_frame)
        )


#: encodings of :func:`seal`: the original float64 Track[] or CompactTrack[] (float32)
ENCODINGS = ("float64", "float32")


def seal(
    lst: TrackList,
    key: TeamKey | None,
    encoding: str = "float64",
    base_sequence: int = 0,
    session: int = 0,
    heard: Sequence[int] = (),
) -> SignedList:
    """The list as it goes on the wire: weights clamped to [0, 1], sequence mod 2³², signed.

    ``encoding`` "float32" sends the tracks as compact tracks
    (:mod:`relloc_fuser.core.encoding`); ``base_sequence`` > 0 marks a delta list
    (:class:`relloc_fuser.core.encoding.DeltaEncoder`). ``session``: the sender's
    session nonce; ``heard``: the peer sessions it echoes
    (:meth:`TrackListIntake.heard`). Unsigned (key_id 0, empty tag) when ``key``
    is None.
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
    heard = tuple(int(h) for h in heard)
    frame = lst.navigation_frame
    fields_ = (lst.sender_id, seq, sec, nsec, tracks, compact, base, session, heard, frame)
    if key is None:
        return SignedList(0, b"", *fields_)
    return SignedList(key.key_id, sign(key, *fields_), *fields_)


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
        key: team key, or None for an unsigned team (replay/freshness/session rules still apply).
        max_age: freshness window [s] behind the receiver's clock.
        max_future: freshness window [s] ahead of the receiver's clock.
        max_tracks: largest accepted list.
        require_echo: confirm a sender's new session only by a list echoing
            ours (:mod:`relloc_fuser.auth`); False: fresh and newer suffices.
        max_peers: bound on the senders remembered.
        peer_rate: authentic lists per second fused from one sender (burst 5).
        first_contact_rate: lists per second (burst 5) with more than
            ``FIRST_CONTACT_TRACKS`` tracks from senders not heard yet.
    """

    def __init__(
        self,
        fuser: Fuser,
        key: TeamKey | None,
        max_age: float = 5.0,
        max_future: float = 1.0,
        max_tracks: int = MAX_TRACKS,
        require_echo: bool = True,
        max_peers: int = 64,
        peer_rate: float = 10.0,
        first_contact_rate: float = 2.0,
    ) -> None:
        self.fuser = fuser
        self.key = key
        self.max_tracks = max_tracks
        self.verifier = TrackListVerifier(
            key, max_age=max_age, max_future=max_future, require_echo=require_echo,
            max_peers=max_peers, data_clock=lambda: fuser.t,
        )  # fmt: skip
        self.peer_rate = float(peer_rate)
        self._peer_limits: dict[int, RateLimiter] = {}
        self._first_contact = RateLimiter(first_contact_rate, burst=5.0)
        #: rejected lists by reason
        self.rejected: Counter[str] = Counter()
        #: accepted (fused) lists by sender id
        self.accepted: Counter[int] = Counter()
        #: clock lead [s] last applied per sender (diagnostics)
        self.offsets: dict[int, float] = {}
        #: complete lists per sender, for expanding delta lists (issue 19)
        self.deltas = DeltaDecoder()
        #: decoded compact tracks whose covariance needed the eigenvalue floor
        self.decoding: Counter[str] = Counter()
        #: admitted, not yet fused: {sender: (sequence, stamp as sent, session, size, now)}
        self._pending: dict[int, tuple[int, float, int, int, float]] = {}

    @property
    def session(self) -> int:
        """This receiver's session nonce (what its own lists carry)."""
        return self.verifier.session

    def heard(self, now: float) -> tuple[int, ...]:
        """Peer sessions to echo in the own next list."""
        return self.verifier.heard_sessions(now)

    def precheck(
        self,
        sender_id: int,
        sequence: int,
        stamp_sec: int,
        stamp_nanosec: int,
        n_tracks: int,
        now: float,
        n_bytes: int | None = None,
    ) -> str | None:
        """The cheap checks (step 2 of the module docstring); None = pass. Not counted.

        ``n_bytes``: size of the serialized list, when known. It bounds what the
        track count of the leading fields cannot see (compact tracks come after
        them): at most ``TRACK_BYTES`` per track allowed by the count rules plus
        ``LIST_OVERHEAD_BYTES``.
        """
        try:
            sender_id, n_tracks = int(sender_id), int(n_tracks)
        except (TypeError, ValueError, OverflowError):
            return "malformed"
        if sender_id == self.fuser.id:
            return "own"
        if not 1 <= sender_id <= 65535:
            return "bad_sender"
        peer = self.verifier.peers.get(sender_id)
        limit = self.max_tracks if peer is None else min(self.max_tracks, 2 * peer.n_tracks + 16)
        if n_tracks > limit:
            return "too_many"
        if n_bytes is not None and n_bytes > limit * TRACK_BYTES + LIST_OVERHEAD_BYTES:
            return "too_many"
        try:
            reason = self.verifier.precheck(sender_id, sequence, stamp_sec, stamp_nanosec, now)
        except (TypeError, ValueError, OverflowError):
            return "malformed"
        if reason is not None:
            return reason
        big = n_tracks > FIRST_CONTACT_TRACKS or (
            n_bytes is not None and n_bytes > FIRST_CONTACT_TRACKS * TRACK_BYTES
        )
        if peer is None and big:
            try:
                self._first_contact.check(now)
            except Rejected:
                return "rate_exceeded"
        return None

    def count(self, reason: str) -> None:
        """Count a rejection made outside :meth:`receive` (the node's raw pre-checks)."""
        if reason != "own":
            self.rejected[reason] += 1

    def receive(self, env: SignedList, now: float, prechecked: bool = False) -> IntakeResult:
        """Check one received list and fuse it if it passes; ``now`` [s] is the receiver's clock.

        ``prechecked``: :meth:`precheck` already passed on this list (the node ran it
        on the serialized message); it is not run (nor its budget spent) twice.
        """
        got = self.admit(env, now, prechecked)
        if isinstance(got, IntakeResult):
            return got
        return self.fuse(got)

    def admit(
        self, env: SignedList, now: float, prechecked: bool = False
    ) -> TrackList | IntakeResult:
        """Steps 1-5 up to the fuser: the authenticated, decoded (delta expanded) list with
        its stamp corrected by the sender's clock lead, or the rejection (counted).
        ``fuser_node`` admits every list on reception and queues only admitted ones for
        the list budget (:class:`~relloc_fuser.core.schedule.ListScheduler`), so a list
        replaced in the queue by a newer one of its sender was authentic: forged lists
        cannot push genuine ones out, and a delta's base is kept."""
        if env.sender_id == self.fuser.id:
            return IntakeResult(False, "own")
        reason = self._check(env, now, prechecked)
        if reason is not None:
            self.count(reason)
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
        lead = self.verifier.clock_offset(lst.sender_id, lst.stamp, now)
        if lst.sender_id in self.verifier.peers or len(self.offsets) < self.verifier.max_peers:
            self.offsets[lst.sender_id] = lead
        if len(self._pending) >= 2 * self.verifier.max_peers:
            self._pending.clear()
        n = len(env.tracks) + len(env.compact)
        self._pending[lst.sender_id] = (lst.sequence, env.stamp, int(env.session), n, now)
        return replace(lst, stamp=lst.stamp - lead) if lead > 0.0 else lst

    def fuse(self, lst: TrackList) -> IntakeResult:
        """Step 6: hand an admitted list to :meth:`Fuser.fuse` (its rejections counted);
        on acceptance the sender's replay state moves to it."""
        rep = self.fuser.fuse(lst)
        if not rep.accepted:
            self.rejected[rep.reason] += 1
            return IntakeResult(False, rep.reason, rep)
        pending = self._pending.get(lst.sender_id)
        if pending is not None and pending[0] == lst.sequence:
            del self._pending[lst.sender_id]
            seq, stamp, session, n, t_rx = pending
            self.verifier.commit(lst.sender_id, seq, stamp, session, n, t_rx)
        self.accepted[lst.sender_id] += 1
        return IntakeResult(True, "", rep)

    def _check(self, env: SignedList, now: float, prechecked: bool) -> str | None:
        if not isinstance(env.tracks, Sequence) or not isinstance(env.compact, Sequence):
            return "malformed"
        if not prechecked:
            reason = self.precheck(
                env.sender_id, env.sequence, env.stamp_sec, env.stamp_nanosec,
                len(env.tracks) + len(env.compact), now,
            )  # fmt: skip
            if reason is not None:
                return reason
        elif len(env.tracks) + len(env.compact) > self.max_tracks:
            return "too_many"  # compact tracks are not in the peeked count
        try:
            reason = self.verifier.check(
                env.key_id, bytes(env.tag), env.sender_id, env.sequence, env.stamp_sec,
                env.stamp_nanosec, env.tracks, now, env.compact, int(env.base_sequence),
                int(env.session), tuple(env.heard), str(env.navigation_frame),
            )  # fmt: skip
        except (ValueError, TypeError, OverflowError):
            return "malformed"
        if reason is not None:
            return reason
        # authentic: the sender's own budget (a key holder cannot flood the fusion)
        limiter = self._peer_limits.get(env.sender_id)
        if limiter is None:
            if len(self._peer_limits) >= 2 * self.verifier.max_peers:
                self._peer_limits.clear()
            limiter = self._peer_limits[env.sender_id] = RateLimiter(self.peer_rate, burst=5.0)
        try:
            limiter.check(now)
        except Rejected:
            return "rate_exceeded"
        return None

    def forget_peers(self) -> None:
        """Drop all peer state and draw a new own session (after a local clock reset:
        every peer's time jumped too, and lists heard before must not count again)."""
        self.verifier.forget()
        self._peer_limits.clear()
        self.offsets.clear()
        self._pending.clear()
        self.deltas.forget()


__all__ = [
    "ENCODINGS",
    "FIRST_CONTACT_TRACKS",
    "MAX_TRACKS",
    "IntakeResult",
    "SignedList",
    "TrackListIntake",
    "seal",
    "split_stamp",
]
