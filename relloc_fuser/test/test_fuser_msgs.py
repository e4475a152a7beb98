"""Message conversion of the fuser (no DDS): TrackList and estimates round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("relloc_msgs")

from relloc_fuser.auth import TeamKey, TrackListVerifier, sign
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.msg_conv import (
    estimates_to_msg,
    sec_to_stamp,
    stamp_to_sec,
    track_list_from_msg,
    track_list_to_msg,
)


def _fuser() -> Fuser:
    f = Fuser(4, seed=0)
    f.odometry(12.25, np.array([0.2, 0.0, 0.0]), 0.1)
    f.correct(12.4, [Measurement(2, np.array([1.0, 2.0, 0.1]), np.eye(3) * 1e-3)])
    f.correct(12.5, [Measurement(2, np.array([1.0, 2.0, 0.1]), np.eye(3) * 1e-3)])  # confirmed
    return f


def test_track_list_message_roundtrip() -> None:
    f = _fuser()
    lst = f.track_list()
    msg = track_list_to_msg(lst, "robot4/base_stabilized")
    assert msg.header.frame_id == "robot4/base_stabilized"
    back = track_list_from_msg(msg)
    assert back.sender_id == 4 and back.sequence == lst.sequence
    assert back.stamp == pytest.approx(12.5, abs=1e-9)
    for a, b in zip(back.tracks, lst.tracks):
        assert a.robot_id == b.robot_id and a.kind == b.kind
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.covariance, b.covariance)
    assert back.validate() is None


def test_signed_message_verifies_and_tamper_fails() -> None:
    key = TeamKey(bytes(range(32)))
    msg = track_list_to_msg(_fuser().track_list(), "robot4/base_stabilized")
    msg.key_id = key.key_id
    st = msg.header.stamp
    msg.auth_tag = list(sign(key, msg.sender_id, msg.sequence, st.sec, st.nanosec, msg.tracks))
    v = TrackListVerifier(key)
    args = (msg.key_id, bytes(msg.auth_tag), msg.sender_id, msg.sequence, st.sec, st.nanosec)
    assert v.check(*args, msg.tracks, now=13.0) is None
    msg.tracks[0].state[0] += 0.1
    args2 = (
        msg.key_id,
        bytes(msg.auth_tag),
        msg.sender_id,
        msg.sequence + 1,
        st.sec,
        st.nanosec + 1,
    )
    assert v.check(*args2, msg.tracks, now=13.0) == "forged"


def test_estimates_message() -> None:
    f = _fuser()
    est = f.estimates()
    msg = estimates_to_msg(est, 4, "robot4/base_stabilized", 12.5)
    assert msg.observer_id == 4 and len(msg.poses) == 1
    p = msg.poses[0]
    e = est[2]
    assert p.target_id == 2 and p.pose.pose.position.x == pytest.approx(e.x[0])
    assert 2.0 * math.atan2(p.pose.pose.orientation.z, p.pose.pose.orientation.w) == pytest.approx(
        e.x[3]
    )
    C = np.asarray(p.pose.covariance).reshape(6, 6)
    assert C[5, 5] == pytest.approx(e.P[3, 3]) and C[0, 5] == pytest.approx(e.P[0, 3])
    assert p.status == p.STATUS_CONVERGING  # heading still the uniform-imitating prior


def test_stamp_conversion() -> None:
    for t in (0.0, 1.5, 123456.999999999):
        assert stamp_to_sec(sec_to_stamp(t)) == pytest.approx(t, abs=1e-9)
