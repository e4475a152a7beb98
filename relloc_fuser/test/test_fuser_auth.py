"""Authenticated track exchange: forged, replayed, unsigned and stale lists are
dropped with their reason; authentic fresh ones pass; sessions stop replays
across restarts and repeating clocks; key files are checked."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import pytest

from relloc_fuser.auth import TeamKey, TrackListVerifier, canonical_bytes, new_session, sign

KEY = TeamKey(bytes(range(32)))
OTHER_KEY = TeamKey(b"another-team-secret-key, 32 byte")


@dataclass
class T:
    robot_id: int = 2
    kind: int = 0
    weight: float = 0.9
    state: list[float] = field(default_factory=lambda: [1.0, 2.0, 0.0, 0.3, 0.2, 0.0, 0.0, 0.01])
    covariance: list[float] = field(default_factory=lambda: [0.0] * 64)
    heading_initialized: bool = True


def signed(key: TeamKey, seq: int, sec: int, tracks=None, sender: int = 3, session=5, heard=()):
    tracks = tracks if tracks is not None else [T()]
    return dict(
        key_id=key.key_id,
        tag=sign(key, sender, seq, sec, 0, tracks, session=session, heard=heard),
        sender_id=sender,
        sequence=seq,
        stamp_sec=sec,
        stamp_nanosec=0,
        tracks=tracks,
        session=session,
        heard=heard,
    )


def accept(v: TrackListVerifier, msg: dict, now: float) -> str | None:
    """check(), and commit() as the intake does when the fuser accepts the list."""
    r = v.check(**msg, now=now)
    if r is None:
        v.commit(msg["sender_id"], msg["sequence"], msg["stamp_sec"], msg["session"], 1, now)
    return r


def test_authentic_list_accepted_and_tampering_detected():
    v = TrackListVerifier(KEY)
    assert accept(v, signed(KEY, 1, 100), now=100.2) is None
    msg = signed(KEY, 2, 101)
    msg["tracks"] = [T(state=[1.0, 2.5, 0.0, 0.3, 0.2, 0.0, 0.0, 0.01])]  # moved by 0.5 m
    assert v.check(**msg, now=101.1) == "forged"
    msg = signed(KEY, 3, 102)
    msg["sender_id"] = 4  # impersonation of another robot
    assert v.check(**msg, now=102.1) == "forged"
    msg = signed(KEY, 3, 102)
    msg["session"] = 6  # the session is signed too
    assert v.check(**msg, now=102.1) == "forged"
    assert v.accepted == 1 and v.rejected["forged"] == 3


def test_unsigned_wrong_key_and_forged_tags():
    v = TrackListVerifier(KEY)
    msg = signed(KEY, 1, 100)
    msg["tag"] = b""
    assert v.check(**msg, now=100.0) == "unsigned"
    assert v.check(**signed(OTHER_KEY, 1, 100), now=100.0) == "wrong_key"
    msg = signed(KEY, 1, 100)
    msg["tag"] = bytes(32)
    assert v.check(**msg, now=100.0) == "forged"
    assert v.accepted == 0


def test_replay_and_reordering_dropped_restart_accepted():
    v = TrackListVerifier(KEY)
    first = signed(KEY, 10, 100)
    assert accept(v, first, now=100.0) is None
    assert accept(v, signed(KEY, 11, 101), now=101.0) is None
    assert v.check(**first, now=101.5) == "replayed"  # exact replay
    assert v.check(**signed(KEY, 12, 101), now=101.5) == "replayed"  # not newer
    assert v.check(**signed(KEY, 11, 102), now=102.0) == "replayed"  # sequence not newer
    # the peer restarts: new session, sequence starts again, stamps move on
    assert accept(v, signed(KEY, 0, 105, session=77), now=105.0) is None
    assert v.restarts == 1
    # the replaced session is never accepted again, even with a newer stamp
    assert v.check(**signed(KEY, 13, 106), now=106.0) == "replayed"
    # senders are tracked independently
    assert accept(v, signed(KEY, 1, 100, sender=4), now=100.5) is None


def test_replay_state_moves_only_on_commit():
    """A list refused after authentication (e.g. by the fuser) leaves the replay state alone."""
    v = TrackListVerifier(KEY)
    assert accept(v, signed(KEY, 1, 100), now=100.0) is None
    assert v.check(**signed(KEY, 2, 101), now=101.0) is None  # not committed
    assert accept(v, signed(KEY, 2, 101), now=101.0) is None  # still acceptable


def test_freshness_window():
    v = TrackListVerifier(KEY, max_age=5.0, max_future=1.0)
    assert v.check(**signed(KEY, 1, 100), now=110.0) == "stale"
    assert v.check(**signed(KEY, 2, 120), now=110.0) == "future"
    assert v.check(**signed(KEY, 3, 109), now=110.0) is None
    assert v.check(**signed(KEY, 3, 0), now=110.0) == "bad_stamp"


def test_unkeyed_team_still_drops_replays():
    v = TrackListVerifier(None)
    msg = signed(KEY, 1, 100)
    msg["tag"] = b""
    assert accept(v, msg, now=100.0) is None
    assert v.check(**msg, now=100.5) == "replayed"


def test_session_echo_refuses_lists_from_before_the_receivers_session():
    """Replays across a receiver restart and of a run under a repeating clock (issue 20)."""
    sender_session = new_session()
    old_run = TrackListVerifier(KEY, require_echo=True)  # the receiver in an earlier run
    recorded = [signed(KEY, k, 100 + k, session=sender_session, heard=(old_run.session,))
                for k in range(1, 6)]  # fmt: skip
    for k, msg in enumerate(recorded):
        assert accept(old_run, msg, now=100.0 + k + 1) is None
    # the receiver restarts (or the whole team does, and the clock repeats): new session;
    # the attacker replays the recording with stamps that look fresh
    new = TrackListVerifier(KEY, require_echo=True)
    for k, msg in enumerate(recorded):
        assert new.check(**msg, now=100.0 + k + 0.1) == "unconfirmed_session"
    assert new.accepted == 0
    # the genuine sender, having heard the new receiver, echoes its session: confirmed
    live = signed(KEY, 1, 106, session=new_session(), heard=(7, new.session))
    assert accept(new, live, now=106.1) is None
    # the recording replayed again: older than what was accepted, or still unconfirmed
    assert new.check(**recorded[-1], now=106.5) == "replayed"
    late = signed(KEY, 9, 108, session=sender_session, heard=(old_run.session,))
    assert new.check(**late, now=108.0) == "unconfirmed_session"
    assert accept(new, signed(KEY, 2, 109, session=live["session"]), now=109.0) is None


def test_heard_sessions_are_what_our_lists_echo():
    v = TrackListVerifier(KEY, require_echo=True)
    msg = signed(KEY, 1, 100, session=1234)  # does not echo us
    assert v.check(**msg, now=100.0) == "unconfirmed_session"
    assert 1234 in v.heard_sessions(100.5)  # but we echo it, so its next list will
    assert 1234 not in v.heard_sessions(200.0)  # heard too long ago
    forged = signed(KEY, 1, 100, session=999)
    forged["tag"] = bytes(32)
    v.check(**forged, now=100.0)
    assert 999 not in v.heard_sessions(100.5)  # only authentic lists are heard


def test_clock_offset_is_a_causal_lower_bound():
    v = TrackListVerifier(KEY)
    assert accept(v, signed(KEY, 1, 100), now=100.0) is None
    # lists stamped 0.25 s ahead, received after 5-40 ms: the fastest one bounds the lead
    delays = (0.04, 0.005, 0.02)
    leads = [v.clock_offset(3, 100.25 + k, 100.0 + k + d) for k, d in enumerate(delays)]
    assert leads[0] == pytest.approx(0.21) and leads[-1] == pytest.approx(0.24, abs=1e-3)
    # a peer behind (or just latency) is not corrected
    assert v.clock_offset(4, 99.9, 100.0) == 0.0


def test_key_file_format_and_permissions(tmp_path):
    hex_file = tmp_path / "team.key"
    hex_file.write_text(bytes(range(32)).hex() + "\n")
    os.chmod(hex_file, 0o600)
    assert TeamKey.from_file(hex_file) == KEY
    world = tmp_path / "world.key"
    world.write_text(bytes(range(32)).hex())
    os.chmod(world, 0o644)
    with pytest.raises(ValueError, match="readable by others"):
        TeamKey.from_file(world)
    group = tmp_path / "group.key"
    group.write_text(bytes(range(32)).hex())
    os.chmod(group, 0o640)
    with pytest.warns(UserWarning, match="group"):
        TeamKey.from_file(group)
    for name, content, why in [
        ("short", "ab" * 16, "at least 32 bytes"),  # 32 hex digits: 16 bytes
        ("zero", "00" * 32, "repeated"),
        ("prefixed", "0x" + "ab" * 32, "hex digits only"),
        ("raw", "\xff" * 40, "hex digits only"),
    ]:
        f = tmp_path / f"{name}.key"
        f.write_text(content)
        os.chmod(f, 0o600)
        with pytest.raises(ValueError, match=why):
            TeamKey.from_file(f)


def test_key_id_is_no_cheap_oracle():
    """The public key id costs a memory-hard scrypt per guess (was one SHA-256)."""
    t0 = time.perf_counter()
    TeamKey(os.urandom(32))
    assert time.perf_counter() - t0 > 0.005
    assert KEY.key_id == TeamKey(bytes(range(32))).key_id != OTHER_KEY.key_id


def test_canonical_bytes_fixed_layout():
    data = canonical_bytes(7, 3, 9, 100, 5, [T(), T(robot_id=4)], session=11, heard=(1, 2))
    assert data.startswith(b"RLTL\x02")
    # header 5 + 4+2+4+4+4+2 + 8+2 = 35 bytes, 2 heard sessions of 8; each track 588
    assert len(data) == 35 + 16 + 2 * 588
    # a shared navigation frame (issue 14) appends section F, length-prefixed UTF-8
    framed = canonical_bytes(
        7, 3, 9, 100, 5, [T(), T(robot_id=4)], session=11, heard=(1, 2), navigation_frame="map"
    )
    assert framed == data + b"F\x00\x03map"
    with pytest.raises(ValueError, match="8 state values"):
        canonical_bytes(7, 3, 9, 100, 5, [T(state=[0.0] * 7)])
