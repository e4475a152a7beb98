"""Compact track lists (issue 19): float32 σ + correlation round trip within the stated
precision, positive definiteness always (eigenvalue floor), delta lists, signatures."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from relloc_fuser.auth import TeamKey, TrackListVerifier, canonical_bytes, sign
from relloc_fuser.core.encoding import (
    CORRELATION_FLOOR,
    CompactData,
    DeltaDecoder,
    DeltaEncoder,
    correlation_matrix,
    decode_track,
    encode_track,
)
from relloc_fuser.core.fuser import Fuser
from relloc_fuser.core.intake import TrackListIntake, seal
from relloc_fuser.core.tracks import KIND_NAVIGATION, KIND_ROBOT, TrackData, TrackList

EPS32 = 2.0**-24  # float32 unit roundoff


def _spd(rng: np.random.Generator, scales: np.ndarray, rho: float = 0.0) -> np.ndarray:
    """SPD 8x8 with standard deviations ``scales`` and a random (possibly strong) correlation."""
    A = rng.normal(size=(8, 8))
    C = A @ A.T + (1.0 - rho) * 8.0 * np.eye(8)
    d = np.sqrt(np.diag(C))
    C = C / np.outer(d, d)
    return C * np.outer(scales, scales)


def _track(rng: np.random.Generator, rid: int = 2, kind: int = KIND_ROBOT) -> TrackData:
    scales = np.exp(rng.uniform(math.log(1e-5), math.log(10.0), 8))
    P = _spd(rng, scales, rho=float(rng.uniform(0.0, 0.99)))
    x = rng.normal(size=8) * np.array([20, 20, 2, 3, 1, 1, 0.2, 0.5])
    return TrackData(rid, kind, float(rng.uniform()), tuple(x), tuple(P.reshape(-1)), True)


def test_round_trip_within_float32_precision_and_always_positive_definite() -> None:
    rng = np.random.default_rng(1919)
    for _ in range(400):
        t = _track(rng)
        c = encode_track(t)
        d, repaired = decode_track(c)
        x, x2 = t.x, d.x
        assert np.all(np.abs(x2 - x) <= EPS32 * np.abs(x) + 1e-300)
        P, P2 = t.P, d.P
        s, s2 = np.sqrt(np.diag(P)), np.sqrt(np.diag(P2))
        assert np.all(np.abs(s2 / s - 1.0) <= 4 * EPS32)
        C, C2 = P / np.outer(s, s), P2 / np.outer(s2, s2)
        assert float(np.max(np.abs(C2 - C))) <= (8 * EPS32 if not repaired else 2e-6)
        np.linalg.cholesky(P2)  # positive definite
        assert np.array_equal(P2, P2.T)
        assert abs(d.weight - t.weight) <= EPS32


def test_wide_dynamic_range_stays_positive_definite_without_repair() -> None:
    """A navigation track: pose variance 1e-10, velocity variance 1 (ten decades)."""
    P = np.diag([1e-10] * 4 + [1.0] * 3 + [0.25])
    P[0, 4] = P[4, 0] = 0.5 * math.sqrt(1e-10)  # correlation 0.5
    t = TrackData(3, KIND_NAVIGATION, 1.0, (0.0,) * 8, tuple(P.reshape(-1)), False)
    d, repaired = decode_track(encode_track(t))
    assert not repaired
    assert np.allclose(np.diag(d.P), np.diag(P), rtol=1e-6)
    # the upper triangle of P itself in float32 would round P[0, 0] only relatively, but
    # a rounding of P[0, 4] by 2^-24 of its size against P[0, 0] = 1e-10 still fits: the
    # σ + correlation form is scale-free, so the smallest eigenvalue is kept to 1e-6
    ev, ev2 = np.linalg.eigvalsh(P), np.linalg.eigvalsh(d.P)
    assert np.allclose(ev2, ev, rtol=1e-5)


def test_near_singular_and_indefinite_correlations_are_repaired_to_positive_definite() -> None:
    # x and y almost identical (ρ = 1 - 1e-9): float32 rounds ρ to 1 -> singular
    P = np.eye(8) * 1e-2
    P[0, 1] = P[1, 0] = (1.0 - 1e-9) * 1e-2
    t = TrackData(2, KIND_ROBOT, 0.5, (1.0,) * 8, tuple(P.reshape(-1)), True)
    d, repaired = decode_track(encode_track(t))
    assert repaired
    np.linalg.cholesky(d.P)
    s = np.sqrt(np.diag(d.P))
    assert float(np.linalg.eigvalsh(d.P / np.outer(s, s))[0]) >= 0.5 * CORRELATION_FLOOR
    # an impossible correlation set sent by a (buggy) peer: ρ01 = ρ02 = 0.9, ρ12 = -0.9
    corr = np.zeros(28)
    C = correlation_matrix(corr)
    C[0, 1] = C[1, 0] = C[0, 2] = C[2, 0] = 0.9
    C[1, 2] = C[2, 1] = -0.9
    assert np.linalg.eigvalsh(C)[0] < 0.0
    c = CompactData(2, 0, 0.5, (0.0,) * 8, (0.1,) * 8, tuple(C[np.triu_indices(8, 1)]), True)
    d, repaired = decode_track(c)
    assert repaired
    np.linalg.cholesky(d.P)
    assert np.allclose(np.diag(d.P), 0.01)  # the variances are kept, only C is repaired


def test_malformed_compact_tracks_raise() -> None:
    good = encode_track(_track(np.random.default_rng(2)))
    for bad in (
        replace(good, sigma=good.sigma[:7]),
        replace(good, correlation=good.correlation[:27]),
        replace(good, sigma=(0.0, *good.sigma[1:])),
        replace(good, state=(math.nan, *good.state[1:])),
        replace(good, correlation=(1.5, *good.correlation[1:])),
    ):
        with pytest.raises(ValueError):
            decode_track(bad)


def _lists(n: int, seed: int) -> list[TrackList]:
    """A sender's lists: robot 2 moves fast (changes every list), robot 3 stands still,
    robot 4 drifts slowly (changes beyond 0.5 σ after a few lists)."""
    rng = np.random.default_rng(seed)
    P = np.diag([1e-2] * 3 + [1e-3] + [1e-2] * 3 + [1e-3])
    out = []
    for k in range(n):
        tr = []
        for rid, speed in ((2, 0.5), (3, 0.0), (4, 0.01)):
            x = np.zeros(8)
            x[0] = rid + speed * k
            tr.append(TrackData(rid, KIND_ROBOT, 1.0, tuple(x), tuple(P.reshape(-1)), True))
        nav = np.zeros(8)
        nav[0] = 0.1 * k + rng.normal(0, 1e-3)
        tr.append(TrackData(1, KIND_NAVIGATION, 1.0, tuple(nav), tuple(P.reshape(-1)), True))
        out.append(TrackList(1, k + 1, float(k), tuple(tr)))
    return out


def test_delta_lists_reconstruct_the_full_state_within_the_threshold() -> None:
    thr = 0.5
    enc = DeltaEncoder(thr, sigma_change=0.1, full_every=5)
    dec = DeltaDecoder()
    sent_tracks = 0
    for lst in _lists(20, 3):
        tracks, base = enc.encode(lst)
        assert (base == 0) == (lst.sequence % 5 == 1)  # complete list every 5
        sent_tracks += len(tracks)
        comp = tuple(decode_track(encode_track(t))[0] for t in tracks)
        full = dec.expand(1, lst.sequence, base, comp)
        assert full is not None and len(full) == len(lst.tracks)
        got = {(t.kind, t.robot_id): t for t in full}
        for t in lst.tracks:
            g = got[(t.kind, t.robot_id)]
            d = g.x - t.x
            assert float(d @ np.linalg.solve(g.P, d)) <= thr**2 + 1e-9
    assert enc.stats["delta"] == 16 and enc.stats["complete"] == 4
    assert sent_tracks < 20 * 4 * 0.75  # the standing robot is left out of every delta
    assert enc.stats["tracks_left_out"] >= 16


def test_delta_without_its_complete_list_is_dropped_and_robot_set_change_forces_complete() -> None:
    enc = DeltaEncoder(0.5, full_every=10)
    lists = _lists(3, 4)
    _tr0, b0 = enc.encode(lists[0])
    tr1, b1 = enc.encode(lists[1])
    assert b0 == 0 and b1 == lists[0].sequence
    dec = DeltaDecoder()
    assert dec.expand(1, lists[1].sequence, b1, tr1) is None  # base never received
    assert dec.rejected["delta_without_base"] == 1
    fewer = replace(lists[2], tracks=lists[2].tracks[1:])
    _, b2 = enc.encode(fewer)
    assert b2 == 0  # a robot left: complete list


def test_compact_and_delta_fields_are_signed() -> None:
    key = TeamKey(bytes(range(100, 132)))
    lst = replace(_lists(1, 5)[0], stamp=0.4)  # a zero stamp reads as unset (issue 20)
    env = seal(lst, key, "float32")
    assert not env.tracks and len(env.compact) == 4
    ver = TrackListVerifier(key)
    args = (env.sender_id, env.sequence, env.stamp_sec, env.stamp_nanosec, env.tracks)
    assert ver.check(env.key_id, env.tag, *args, now=0.5, compact=env.compact) is None
    # tampering with one float32 of a compact track, or with the delta base: forged
    c0 = env.compact[0]
    bad = (replace(c0, sigma=(c0.sigma[0] * 2.0, *c0.sigma[1:])), *env.compact[1:])
    ver2 = TrackListVerifier(key)
    assert ver2.check(env.key_id, env.tag, *args, now=0.5, compact=bad) == "forged"
    assert (
        ver2.check(env.key_id, env.tag, *args, now=0.5, compact=env.compact, base_sequence=7)
        == "forged"
    )
    # the original form's bytes (and so its tags) are unchanged by the new section
    full = seal(lst, key)
    b = canonical_bytes(key.key_id, *args[:4], full.tracks)
    assert b"C" not in b[-1:] and full.tag == sign(key, *args[:4], full.tracks)


def test_intake_accepts_compact_and_delta_lists_end_to_end() -> None:
    key = TeamKey(bytes(range(150, 182)))
    f = Fuser(9, seed=0)
    f.advance(0.0)
    intake = TrackListIntake(f, key, max_age=50.0, max_future=50.0, require_echo=False)
    enc = DeltaEncoder(0.5, full_every=4)
    for lst in _lists(8, 6):
        lst = replace(lst, stamp=lst.stamp + 1.0)  # a zero stamp reads as unset (issue 20)
        f.advance(lst.stamp)
        tracks, base = enc.encode(lst)
        env = seal(replace(lst, tracks=tracks), key, "float32", base)
        res = intake.receive(env, lst.stamp)
        assert res.accepted or res.reason not in ("malformed", "forged", "delta_without_base"), (
            res.reason
        )
    assert intake.accepted[1] >= 1 and enc.stats["delta"] >= 4
    assert not intake.rejected["delta_without_base"] and not intake.rejected["malformed"]


def test_compact_encoding_shrinks_the_message_3x() -> None:
    pytest.importorskip("rclpy")
    from rclpy.serialization import deserialize_message, serialize_message

    from relloc_fuser.msg_conv import track_list_from_msg, track_list_to_msg
    from relloc_msgs.msg import TrackList as TrackListMsg

    rng = np.random.default_rng(8)
    lst = TrackList(1, 3, 12.5, tuple(_track(rng, rid=r) for r in range(2, 12)))
    full = serialize_message(track_list_to_msg(lst, "robot1/base_stabilized"))
    comp = serialize_message(track_list_to_msg(lst, "robot1/base_stabilized", "float32"))
    assert len(full) / len(comp) > 3.0
    back = track_list_from_msg(deserialize_message(comp, TrackListMsg))
    assert back.validate() is None and len(back.tracks) == 10
    for a, b in zip(lst.tracks, back.tracks):
        assert np.allclose(a.P, b.P, rtol=1e-5, atol=0.0)
