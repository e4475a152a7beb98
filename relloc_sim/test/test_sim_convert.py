"""Event <-> message conversion: round trips through rclpy and rosbags message objects."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from relloc_sim import convert
from relloc_sim.core.events import (
    Event,
    ImuEvent,
    MagEvent,
    OdomEvent,
    RangeBearingEvent,
    RelativeTruthEvent,
    ScanEvent,
    TruthEvent,
)
from relloc_sim.core.world import Simulator


def _sample_events() -> dict[str, Event]:
    """One event of every kind from a scenario that produces them all."""
    out: dict[str, Event] = {}
    for sc in ("thesis_6_3_2_anonymous_5robots", "demo_3robots"):
        for e in Simulator(sc, seed=1, pair_truth=True).run(1.5):
            if isinstance(e, ScanEvent) and not e.detections:
                continue
            out.setdefault(type(e).__name__, e)
    return out


EVENTS = _sample_events()


def _close(a: Event, b: Event) -> None:
    assert type(a) is type(b)
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if name == "detections":
            assert len(x) == len(y)
            for u, v in zip(x, y):
                _close(u, v)
        elif isinstance(x, (np.ndarray, float)):
            np.testing.assert_allclose(x, y, atol=1e-9, err_msg=name)
        else:
            assert x == y, name


def test_every_kind_is_sampled() -> None:
    assert set(EVENTS) == {
        "RangeBearingEvent",
        "ScanEvent",
        "ImuEvent",
        "MagEvent",
        "OdomEvent",
        "TruthEvent",
        "RelativeTruthEvent",
    }


@pytest.mark.parametrize("kind", sorted(EVENTS))
def test_round_trip_through_rclpy_messages(kind: str) -> None:
    ev = EVENTS[kind]
    msg = convert.to_msg(ev, stamp_offset=100.0)
    assert type(msg).__name__ == convert.msg_type_of(ev).rsplit("/", 1)[1]
    back = convert.from_msg(msg, convert.topic_of(ev), stamp_offset=100.0)
    _close(ev, back)


def test_frames_topics_and_conventions() -> None:
    rb = EVENTS["RangeBearingEvent"]
    assert isinstance(rb, RangeBearingEvent)
    m = convert.to_msg(rb)
    assert m.header.frame_id == f"robot{rb.observer_id}/base_link"
    assert convert.topic_of(rb) == f"/robot{rb.observer_id}/relloc/range_bearing"
    imu = EVENTS["ImuEvent"]
    assert isinstance(imu, ImuEvent)
    mi = convert.to_msg(imu, gyro_var=1e-4)
    assert mi.orientation_covariance[0] == -1.0 and mi.angular_velocity_covariance[4] == 1e-4
    assert convert.topic_of(imu) == f"/robot{imu.robot_id}/imu/data_raw"
    mag = EVENTS["MagEvent"]
    assert isinstance(mag, MagEvent)
    assert convert.topic_of(mag) == f"/robot{mag.robot_id}/imu/mag"
    od = EVENTS["OdomEvent"]
    assert isinstance(od, OdomEvent)
    mo = convert.to_msg(od)
    assert (mo.header.frame_id, mo.child_frame_id) == (
        f"robot{od.robot_id}/odom",
        f"robot{od.robot_id}/base_link",
    )
    assert mo.twist.twist.linear.x == pytest.approx(od.v_body[0])
    tr = EVENTS["TruthEvent"]
    assert isinstance(tr, TruthEvent)
    mt = convert.to_msg(tr)
    assert mt.header.frame_id == "world" and convert.topic_of(tr) == f"/truth/robot{tr.robot_id}"
    assert mt.pose.pose.orientation.w == pytest.approx(tr.q_wxyz[0])
    rel = EVENTS["RelativeTruthEvent"]
    assert isinstance(rel, RelativeTruthEvent)
    mr = convert.to_msg(rel)
    assert mr.header.frame_id == f"robot{rel.observer_id}/base_stabilized"
    assert mr.poses[0].child_frame_id == f"robot{rel.target_ids[0]}/base_stabilized"


def test_stamp_split_is_exact_to_the_nanosecond() -> None:
    assert convert.split_stamp(0.0) == (0, 0)
    assert convert.split_stamp(1.999999999999) == (2, 0)
    assert convert.split_stamp(12.3) == (12, 300_000_000)
    with pytest.raises(ValueError):
        convert.split_stamp(-1.0)
    with pytest.raises(ValueError):
        convert.split_stamp(math.nan)


def _ns(**kw: object) -> SimpleNamespace:
    return SimpleNamespace(**kw)


def test_duck_typed_objects_decode() -> None:
    """Plain attribute objects (as rosbags deserializes them) decode like rclpy messages."""
    stamp = _ns(sec=3, nanosec=250_000_000)
    v = _ns(x=0.1, y=0.2, z=0.3)
    imu = _ns(
        header=_ns(stamp=stamp, frame_id="robot4/base_link"),
        angular_velocity=v,
        linear_acceleration=_ns(x=0.0, y=0.0, z=9.81),
    )
    e = convert.from_msg(imu)
    assert isinstance(e, ImuEvent) and e.robot_id == 4 and e.t == 3.25
    odom = _ns(
        header=_ns(stamp=stamp, frame_id="odom"),  # frame without robot: id from the topic
        child_frame_id="base_link",
        pose=_ns(pose=_ns(position=v, orientation=_ns(w=1.0, x=0.0, y=0.0, z=0.0))),
        twist=_ns(twist=_ns(linear=v, angular=v), covariance=[0.0] * 36),
    )
    e = convert.from_msg(odom, topic="/robot7/odom")
    assert isinstance(e, OdomEvent) and e.robot_id == 7
    e = convert.from_msg(odom, topic="/truth/robot7")
    assert isinstance(e, TruthEvent) and e.robot_id == 7
    with pytest.raises(TypeError, match="robot id"):
        convert.from_msg(odom, topic="/odom")
    with pytest.raises(TypeError):
        convert.from_msg(_ns(header=_ns(stamp=stamp, frame_id="x")))


def test_rosbags_deserialized_messages_decode() -> None:
    """CDR bytes from rclpy, deserialized by rosbags, decode to the same events."""
    from rclpy.serialization import serialize_message

    from relloc_sim.bag.typestore import get_relloc_typestore

    ts = get_relloc_typestore()
    for kind in ("RangeBearingEvent", "ScanEvent", "ImuEvent", "OdomEvent", "TruthEvent"):
        ev = EVENTS[kind]
        raw = serialize_message(convert.to_msg(ev))
        obj = ts.deserialize_cdr(raw, convert.msg_type_of(ev))
        _close(ev, convert.from_msg(obj, convert.topic_of(ev)))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    t=st.floats(0.0, 1e6, allow_nan=False),
    obs=st.integers(1, 65535),
    tgt=st.integers(0, 65535),
    r=st.floats(0.01, 100.0),
    az=st.floats(-math.pi, math.pi),
    el=st.floats(-math.pi / 2, math.pi / 2),
    cycle=st.integers(0, 2**32 - 1),
    slot=st.integers(0, 65535),
    stabilized=st.booleans(),
)
def test_range_bearing_round_trip_property(
    t: float,
    obs: int,
    tgt: int,
    r: float,
    az: float,
    el: float,
    cycle: int,
    slot: int,
    stabilized: bool,
) -> None:
    ev = RangeBearingEvent(
        t,
        obs,
        tgt,
        r,
        az,
        el,
        1e-4,
        4e-6,
        4e-6,
        cycle,
        slot,
        "base_stabilized" if stabilized else "base_link",
    )
    back = convert.from_msg(convert.to_msg(ev))
    assert isinstance(back, RangeBearingEvent)
    assert abs(back.t - t) <= 5e-10 + 1e-15 * t
    assert (back.range, back.azimuth, back.elevation) == (ev.range, ev.azimuth, ev.elevation)
    assert (back.observer_id, back.target_id, back.tdma_cycle, back.tdma_slot, back.frame) == (
        obs,
        tgt,
        cycle,
        slot,
        ev.frame,
    )
