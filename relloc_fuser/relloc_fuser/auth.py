"""Authenticated track exchange: HMAC-SHA256 over a canonical TrackList (no rclpy).

Threat model (README, "Security"): a team shares a secret key. Anyone on
the DDS network can publish on ``/relloc/tracks``; without the key they cannot
produce a list that a receiver accepts, nor replay an old list of a real
member to drag estimates back in time — neither within a session, nor from
before a restart of sender or receiver, nor from an earlier run under a clock
that repeats (sim time, no RTC). This protects the *estimates* against
strangers and replays; it does not hide the traffic (no encryption), does not
protect against a member whose key leaked (the fuser's insider bounds limit
what one can do), and does not stop flooding (the intake's budgets do that).
Transport-level security (SROS2 / DDS Security with a security-enabled RMW on
a full ROS install) is the complement: it authenticates participants and
encrypts, but the PyPI Fast DDS build relloc uses here has it disabled.

What is signed: the canonical byte string of :func:`canonical_bytes` —
a version tag, key id, sender id, sequence number, stamp, the sender's
session nonce, the sessions it has heard, and every track field in a fixed
order and fixed width (big-endian), so that the tag does not depend on any
CDR padding or on the language that produced the list; with the compact
encoding (issue 19) also every compact track (float32 as sent) and the delta
base sequence; with a shared navigation frame (issue 14) its name (section
``b"F"``, length-prefixed UTF-8).

Sessions (issue 20). Every fuser process draws a random 64-bit *session*
at start (and again after a clock reset). Its lists carry it, and also the
sessions of the peers it heard recently (``heard``). A receiver accepts a
sender's lists only under the session it has *confirmed* for that sender; it
confirms a new session only from a list that (a) is authentic and fresh
(stamp within the window around the receiver's clock), (b) is newer than
anything accepted from that sender before, and (c) echoes the receiver's own
current session. (c) is the proof of freshness that stamps cannot give: a
list recorded before the receiver's session began cannot contain it, so
lists of an earlier run (a restart, a repeating sim clock) are refused
whatever their stamps say; (b) stops an attacker from switching a sender
back to one of its older sessions; within a session, sequence numbers and
stamps must both increase. The cost is one broadcast period at start-up
(a receiver first needs a list that echoes it).

Receivers (:class:`TrackListVerifier`) drop, and count by reason:

* ``unsigned``  — no tag while the team uses a key;
* ``wrong_key`` — key id is not the team's;
* ``forged``    — tag does not match (content changed or made without the key);
* ``replayed``  — not newer (stamp or sequence) than the last list accepted
  from that sender, or of a session of it that was replaced;
* ``unconfirmed_session`` — authentic and fresh, but of a session not yet
  confirmed and not echoing the receiver's session (the first list after a
  start, or a list of another run);
* ``stale`` / ``future`` — stamp outside the window around the receiver's clock;
* ``bad_stamp`` — nanosec ≥ 10⁹, negative or zero stamp.

Keys (:meth:`TeamKey.from_file`): one format, hex text of at least 64 digits
(32 bytes, e.g. ``openssl rand -hex 32``), surrounding whitespace stripped; a
file readable by others is refused, one readable by the group gives a
warning; all-zero or single-byte-repeated keys are refused. The public key id
is derived with scrypt (≈ 50 ms), so it is no cheap oracle for guesses; the
tags themselves remain one (HMAC over a captured list), which is why the key
must be 256 random bits, not a pass phrase.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import os
import secrets
import stat
import struct
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

CANONICAL_VERSION = b"RLTL\x02"
TAG_BYTES = 32
MIN_KEY_BYTES = 32
#: most peer sessions one list may echo
MAX_HEARD = 256

#: one track of the canonical serialization (big-endian, no padding: 588 bytes)
_TRACK_DTYPE = np.dtype(
    [
        ("robot_id", ">u2"),
        ("kind", "u1"),
        ("weight", ">f8"),
        ("state", ">f8", (8,)),
        ("covariance", ">f8", (64,)),
        ("heading_initialized", "u1"),
    ]
)


def new_session() -> int:
    """A random non-zero 64-bit session nonce (one per process start / clock reset)."""
    return secrets.randbits(64) | 1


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
    """A team secret (≥ 32 bytes) and its public 32-bit id (scrypt of the key, see module doc)."""

    secret: bytes
    key_id: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.secret) < MIN_KEY_BYTES:
            raise ValueError(f"team key must have at least {MIN_KEY_BYTES} bytes")
        if len(set(self.secret)) <= 1:
            raise ValueError("team key is one byte repeated (all zero?): `openssl rand -hex 32`")
        kdf = hashlib.scrypt(self.secret, salt=b"relloc team key id", n=1 << 14, r=8, p=1, dklen=4)
        object.__setattr__(self, "key_id", int.from_bytes(kdf, "big") or 1)

    @classmethod
    def from_file(cls, path: str | Path) -> TeamKey:
        """Read a key file: hex text, ≥ 64 hex digits, whitespace around it stripped.

        Raises ValueError with the reason for a file others can read (chmod 600
        it), a non-hex or ``0x``-prefixed content, a short or degenerate key.
        Warns (``UserWarning``) when the group can read it.
        """
        p = Path(path)
        mode = os.stat(p).st_mode
        if mode & stat.S_IROTH:
            raise ValueError(f"{p}: team key readable by others (mode {mode & 0o777:o}): chmod 600")
        if mode & stat.S_IRGRP:
            note = f"{p}: team key readable by its group (mode {mode & 0o777:o})"
            warnings.warn(note, stacklevel=2)
        text = p.read_bytes().strip()
        try:
            secret = bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            raise ValueError(
                f"{p}: a team key file holds hex digits only (no 0x, no raw bytes), "
                "e.g. from `openssl rand -hex 32`"
            ) from None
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
    session: int = 0,
    heard: Sequence[int] = (),
    navigation_frame: str = "",
) -> bytes:
    """The byte string the tag is computed over (see the module docstring).

    Layout: version (5 B), then ``>IHIiIH`` key id, sender, sequence, stamp
    sec/nanosec, number of tracks, ``>QH`` session and number of heard
    sessions, the heard sessions (``>Q`` each), then per track ``>HBd`` robot
    id, kind, weight, 8 + 64 ``>d`` state and covariance, 1 byte
    heading_initialized (588 B). Built with one numpy record array (a 512-track
    list in about a millisecond). A list with compact tracks or a delta base
    (relloc_msgs/TrackList's ``compact_tracks``, ``base_sequence``, issue 19)
    appends a section ``b"C"`` with them. Raises ValueError on wrong field lengths.
    """
    n = len(tracks)
    if len(heard) > MAX_HEARD:
        raise ValueError("too many heard sessions")
    head = struct.pack(
        ">IHIiIHQH", key_id, sender_id, sequence, stamp_sec, stamp_nanosec, n, session, len(heard)
    )
    rec = np.zeros(n, dtype=_TRACK_DTYPE)
    if n:
        for t in tracks:
            if len(t.state) != 8 or len(t.covariance) != 64:
                raise ValueError("a track needs 8 state values and 64 covariance values")
        rec["robot_id"] = [int(t.robot_id) for t in tracks]
        rec["kind"] = [int(t.kind) for t in tracks]
        rec["weight"] = [float(t.weight) for t in tracks]
        rec["state"] = np.asarray([np.asarray(t.state, dtype=float) for t in tracks])
        rec["covariance"] = np.asarray([np.asarray(t.covariance, dtype=float) for t in tracks])
        rec["heading_initialized"] = [1 if t.heading_initialized else 0 for t in tracks]
    parts = [CANONICAL_VERSION, head, struct.pack(f">{len(heard)}Q", *heard), rec.tobytes()]
    if compact or base_sequence:
        parts.append(_compact_bytes(compact, base_sequence))
    if navigation_frame:
        frame = str(navigation_frame).encode("utf-8")
        parts.append(b"F" + struct.pack(">H", len(frame)) + frame)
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
    session: int = 0,
    heard: Sequence[int] = (),
    navigation_frame: str = "",
) -> bytes:
    """HMAC-SHA256 tag (32 bytes) of a track list under the team key."""
    data = canonical_bytes(
        key.key_id, sender_id, sequence, stamp_sec, stamp_nanosec, tracks, compact,
        base_sequence, session, heard, navigation_frame,
    )  # fmt: skip
    return hmac.new(key.secret, data, hashlib.sha256).digest()


@dataclass
class PeerState:
    """What a receiver remembers of one sender (:class:`TrackListVerifier`).

    ``session``/``last_stamp``/``last_sequence``: the confirmed session and the
    newest list accepted under it; ``retired``: sessions it replaced (never
    accepted again); ``n_tracks``: size of its last accepted list (bounds the
    next one before any deserialization, see the intake); ``seen``: receiver
    clock [s] of the last accepted list (eviction order); ``offset``: running
    maximum of stamp − receiver clock [s] (clock offset estimate, see
    :meth:`TrackListVerifier.clock_offset`).
    """

    session: int
    last_stamp: float
    last_sequence: int
    retired: collections.deque[int] = field(default_factory=lambda: collections.deque(maxlen=8))
    n_tracks: int = 0
    seen: float = 0.0
    offset: float | None = None
    offset_at: float = 0.0


@dataclass
class TrackListVerifier:
    """Accept/reject received track lists; one instance per receiving fuser.

    ``key``: the team key, or None when the team runs unsigned (then every
    list is accepted as far as authentication goes, and only the
    replay/freshness/session rules apply). ``max_age`` / ``max_future`` [s]:
    the freshness window around the receiver's clock; ``data_clock``, when given,
    returns the receiver's data time (its newest own input stamp, None before
    any) and a list is stale when older than ``max_age`` before the earlier of
    the two: a receiver whose inputs lag its clock (a stalled process, a
    simulator slower than real time) judges peers' lists against the time of
    its own data, as it fuses them, instead of refusing them all. ``require_echo``: a new
    session of a sender is confirmed only by a list echoing ``session`` (the
    module docstring); False accepts a new session on freshness and stamp
    order alone (weaker: see the README's security section). ``max_peers``:
    bound on the senders remembered (the one heard least recently is evicted).

    Use: :meth:`check` for every received list (no state change except the
    sessions heard, for the echo), and :meth:`commit` once the fuser has
    accepted the list (replay state moves only for lists that pass).
    """

    key: TeamKey | None
    max_age: float = 5.0
    max_future: float = 1.0
    require_echo: bool = False
    max_peers: int = 64
    data_clock: Callable[[], float | None] | None = None
    session: int = field(default_factory=new_session)
    peers: dict[int, PeerState] = field(default_factory=dict)
    #: sessions heard per sender: {sender: {session: receiver clock when heard}}
    heard: dict[int, dict[int, float]] = field(default_factory=dict)
    rejected: collections.Counter[str] = field(default_factory=collections.Counter)
    accepted: int = 0
    restarts: int = 0
    evicted: int = 0

    # -- cheap checks (no HMAC) ------------------------------------------------
    def precheck(
        self,
        sender_id: int,
        sequence: int,
        stamp_sec: int,
        stamp_nanosec: int,
        now: float,
        key_id: int | None = None,
        has_tag: bool | None = None,
    ) -> str | None:
        """Checks on the leading fields only (stamp, freshness, order, key id); None = pass."""
        if not (0 <= int(stamp_nanosec) < 1_000_000_000) or int(stamp_sec) < 0:
            return "bad_stamp"
        if int(stamp_sec) == 0 and int(stamp_nanosec) == 0:
            return "bad_stamp"
        stamp = int(stamp_sec) + 1e-9 * int(stamp_nanosec)
        peer = self.peers.get(int(sender_id))
        if peer is not None and stamp <= peer.last_stamp:
            return "replayed"
        t_data = self.data_clock() if self.data_clock is not None else None
        if min(now, t_data if t_data is not None else now) - stamp > self.max_age:
            return "stale"
        if stamp - now > self.max_future:
            return "future"
        if self.key is not None and has_tag is not None:
            if not has_tag:
                return "unsigned"
            if key_id is not None and key_id != self.key.key_id:
                return "wrong_key"
        return None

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
        session: int = 0,
        heard: Sequence[int] = (),
        navigation_frame: str = "",
    ) -> str | None:
        """None when the list may be fused, else the reason it is dropped (also counted)."""
        reason = self._reason(
            key_id, bytes(tag), sender_id, sequence, stamp_sec, stamp_nanosec, tracks, now,
            compact, base_sequence, session, heard, navigation_frame,
        )  # fmt: skip
        if reason is not None:
            self.rejected[reason] += 1
        return reason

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
        compact: Sequence[CompactTrackLike],
        base_sequence: int,
        session: int,
        heard: Sequence[int],
        navigation_frame: str = "",
    ) -> str | None:
        r = self.precheck(
            sender_id, sequence, stamp_sec, stamp_nanosec, now, key_id, bool(tag) or None
        )
        if r is None and self.key is not None and not tag:
            r = "unsigned"
        if r is not None:
            return r
        # order within a session, and which sessions may replace the confirmed one
        peer = self.peers.get(sender_id)
        confirm: str | None = None
        if peer is not None and session == peer.session:
            if sequence <= peer.last_sequence:
                return "replayed"
        elif peer is not None and session in peer.retired:
            return "replayed"
        elif self.require_echo and self.session not in heard:
            confirm = "unconfirmed_session"
        if len(heard) > MAX_HEARD:
            return "malformed"
        if self.key is not None:
            try:
                expected = sign(
                    self.key, sender_id, sequence, stamp_sec, stamp_nanosec, tracks, compact,
                    base_sequence, session, heard, navigation_frame,
                )  # fmt: skip
            except (ValueError, TypeError, OverflowError, struct.error, UnicodeError):
                return "forged"
            if not hmac.compare_digest(expected, tag):
                return "forged"
        # authentic and fresh: remember its session for our echo, even if not confirmed
        self._hear(sender_id, session, now)
        return confirm

    def _hear(self, sender_id: int, session: int, now: float) -> None:
        h = self.heard.setdefault(sender_id, {})
        h[session] = now
        if len(h) > 4:  # the sessions of one sender heard most recently
            del h[min(h, key=h.__getitem__)]
        if len(self.heard) > self.max_peers:
            oldest = min(self.heard, key=lambda s: max(self.heard[s].values()))
            del self.heard[oldest]

    def heard_sessions(self, now: float, window: float = 10.0) -> tuple[int, ...]:
        """Sessions of the peers heard within ``window`` [s] (what our lists echo)."""
        out = [
            sess
            for h in self.heard.values()
            for sess, t in h.items()
            if now - t <= window and sess != 0
        ]
        return tuple(sorted(out)[:MAX_HEARD])

    # -- after the fuser accepted a list -----------------------------------------
    def commit(
        self, sender_id: int, sequence: int, stamp: float, session: int, n_tracks: int, now: float
    ) -> None:
        """Move the replay state of ``sender_id`` to this accepted list."""
        peer = self.peers.get(sender_id)
        if peer is None:
            if len(self.peers) >= self.max_peers:
                oldest = min(self.peers, key=lambda s: self.peers[s].seen)
                del self.peers[oldest]
                self.evicted += 1
            peer = self.peers[sender_id] = PeerState(session, stamp, sequence)
        elif session != peer.session:
            peer.retired.append(peer.session)
            peer.session = session
            self.restarts += 1  # the peer restarted (new session)
        peer.last_stamp = stamp
        peer.last_sequence = sequence
        peer.n_tracks = n_tracks
        peer.seen = now
        self.accepted += 1

    def clock_offset(self, sender_id: int, stamp: float, now: float, drift: float = 0.005) -> float:
        """Estimated amount [s] by which ``sender_id``'s clock runs ahead of ours (≥ 0).

        Causality bounds it from below: a list cannot be valid later than it
        was received, so the sender's clock leads by at least stamp − now for
        every list. The estimate is the running *maximum* of stamp − now over the
        sender's authentic lists (the list that travelled fastest bounds it
        best), decaying by ``drift`` [s/s] so that it follows a sender whose
        clock is corrected; a negative value (a sender behind, or just latency)
        is not corrected: 0. Without it, an honest robot whose clock ran 0.25 s
        ahead had its lists predicted back by 0.25 s at its receivers, a 7 cm
        error at 0.3 m/s (``test_fuser_clock_skew``).
        """
        d = stamp - now
        peer = self.peers.get(sender_id)
        if peer is None:
            return max(0.0, d)
        if peer.offset is None:
            peer.offset = d
        else:
            peer.offset = max(peer.offset - drift * max(0.0, now - peer.offset_at), d)
        peer.offset_at = now
        return max(0.0, peer.offset)

    def forget(self) -> None:
        """Drop all peer state and draw a new own session (after a clock reset)."""
        self.peers.clear()
        self.heard.clear()
        self.session = new_session()
