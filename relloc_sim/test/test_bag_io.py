"""Bag tools without DDS: typestore, writer/reader, offline runner, simulator recorder."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from relloc_sim.bag.offline import OfflineItem, dispatch, run_bag, run_events, run_sim
from relloc_sim.bag.reader import BagReader
from relloc_sim.bag.record_cli import cdr_stamp_ns, starts_with_stamp
from relloc_sim.bag.typestore import find_msg_dir, get_relloc_typestore, relloc_msg_types
from relloc_sim.bag.writer import BagWriter, qos_profile
from relloc_sim.core.events import OdomEvent, RangeBearingEvent, TruthEvent, sort_key
from relloc_sim.core.world import Simulator

RELLOC_TYPES = {
    'CompactTrack',
    'RangeBearing',
    'RangeBearingArray',
    'RawSensorFrame',
    'RelativePose',
    'RelativePoseArray',
    'RelayIncrements',
    'Track',
    'TrackList',
}


def _rb(ts, t_ns: int, target: int, r: float):
    T = ts.types
    return T['relloc_msgs/msg/RangeBearing'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id='robot1/base_link',
        ),
        observer_id=1,
        target_id=target,
        range=r,
        azimuth=0.25,
        elevation=-0.1,
        range_variance=1e-4,
        azimuth_variance=4e-6,
        elevation_variance=4e-6,
        bearing_source=1,
        tdma_cycle=7,
        tdma_slot=2,
    )


def test_typestore_has_every_relloc_message_with_the_generated_hash():
    ts = get_relloc_typestore()
    names = {k.split('/')[-1] for k in ts.fielddefs if k.startswith('relloc_msgs/msg/')}
    assert names == RELLOC_TYPES
    assert set(relloc_msg_types(find_msg_dir())) >= {f'relloc_msgs/msg/{n}' for n in RELLOC_TYPES}
    # the type hash rosbags computes equals rosidl's (share/relloc_msgs/msg/*.json)
    share = find_msg_dir()
    import json

    for name in ('RangeBearing', 'TrackList'):
        jpath = share / f'{name}.json'
        if not jpath.exists():
            pytest.skip('no generated type description next to the .msg files')
        ref = json.loads(jpath.read_text())['type_hashes'][0]['hash_string']
        assert ts.hash_rihs01(f'relloc_msgs/msg/{name}') == ref


def test_writer_reader_round_trip_with_metadata_and_qos(tmp_path):
    ts = get_relloc_typestore()
    bag = tmp_path / 'b'
    with BagWriter(bag, compress=True) as w:
        w.add_topic('/map', 'geometry_msgs/msg/PoseArray', [qos_profile(latched=True, depth=1)])
        for k in range(50):
            w.write(
                '/robot1/relloc/range_bearing',
                'relloc_msgs/msg/RangeBearing',
                10**9 + k * 10**7,
                _rb(ts, 10**9 + k * 10**7, 2, 1.0 + k),
            )
        with pytest.raises(ValueError, match='type'):
            w.add_topic('/robot1/relloc/range_bearing', 'nav_msgs/msg/Odometry')
        with pytest.raises(KeyError):
            w.add_topic('/x', 'no_pkg/msg/Nothing')
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap' and meta['version'] == 8
    assert meta['message_count'] == 50
    assert (bag / 'b.mcap').read_bytes()[:8] == b'\x89MCAP0\r\n'
    with BagReader(bag) as r:
        assert r.topics == {
            '/map': 'geometry_msgs/msg/PoseArray',
            '/robot1/relloc/range_bearing': 'relloc_msgs/msg/RangeBearing',
        }
        assert r.message_counts['/robot1/relloc/range_bearing'] == 50
        assert r.qos_latched('/map') and not r.qos_latched('/robot1/relloc/range_bearing')
        msgs = [r.deserialize(m) for m in r.messages()]
        assert r.start_ns == 10**9 and r.end_ns == 10**9 + 49 * 10**7
    assert [m.range for m in msgs] == [1.0 + k for k in range(50)]
    assert msgs[3].tdma_cycle == 7 and msgs[3].header.frame_id == 'robot1/base_link'
    # overwrite only removes what looks like a bag
    BagWriter(bag, overwrite=True).open().close()
    (tmp_path / 'notabag').mkdir()
    (tmp_path / 'notabag' / 'precious.txt').write_text('x')
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / 'notabag', overwrite=True)


def test_cdr_stamp_parsing():
    ts = get_relloc_typestore()
    data = ts.serialize_cdr(_rb(ts, 1_234_567_890_123, 2, 3.0), 'relloc_msgs/msg/RangeBearing')
    assert cdr_stamp_ns(bytes(data)) == 1_234_567_890_123
    assert starts_with_stamp(ts, 'rosgraph_msgs/msg/Clock')
    assert starts_with_stamp(ts, 'nav_msgs/msg/Odometry')
    assert not starts_with_stamp(ts, 'std_msgs/msg/String')


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    from relloc_sim.bag.sim_record_cli import write_events

    sim = Simulator('demo_3robots', seed=4, pair_truth=True)
    path = tmp_path_factory.mktemp('sim') / 'demo'
    counts = write_events(sim.run(4.0), path, scenario=sim.scenario)
    return path, counts


def test_offline_runner_reproduces_the_simulator_events(sim_bag):
    path, counts = sim_bag
    events = list(Simulator('demo_3robots', seed=4, pair_truth=True).run(4.0))
    items = list(run_bag(path))
    assert len(items) == len(events) == sum(counts.values())
    # the events a consumer would get from the live messages, in the simulator's order
    # (message conversion is exact for measurements, rounds quaternion→θ for truth)
    from relloc_sim import convert

    expected = [convert.from_msg(convert.to_msg(e), convert.topic_of(e)) for e in events]
    assert [i.payload for i in items] == expected

    # measurements are exact apart from the nanosecond rounding of their stamps
    def stamped(e):
        sec, nsec = convert.split_stamp(e.t)
        return replace(e, t=sec + nsec * 1e-9)

    rb = [stamped(e) for e in events if isinstance(e, RangeBearingEvent)]
    assert [i.payload for i in items if isinstance(i.payload, RangeBearingEvent)] == rb
    assert all(isinstance(i, OfflineItem) for i in items)
    ts = [i.t for i in items]
    assert ts == sorted(ts)
    from_sim = list(run_events(events))
    assert [i.topic for i in from_sim] == [i.topic for i in items]
    assert [i.t for i in from_sim] == pytest.approx([i.t for i in items], abs=1e-9)
    sim_items = list(run_sim('demo_3robots', 4, 4.0, pair_truth=True))
    assert [i.payload for i in sim_items] == events
    # a second pass is identical (deterministic)
    assert [i.payload for i in run_bag(path)] == [i.payload for i in items]


def test_offline_runner_orders_by_time_and_filters(tmp_path):
    ts = get_relloc_typestore()
    bag = tmp_path / 'shuffled'
    rng = np.random.default_rng(0)
    stamps = rng.permutation(40) * 10**8 + 10**9
    with BagWriter(bag) as w:
        for k, s in enumerate(stamps):
            topic = '/robot1/relloc/range_bearing' if k % 2 else '/robot1/other'
            # log time = stamp for even k; odd k logged 0.05 s late (receive-time style)
            log = int(s) + (0 if k % 2 == 0 else 5 * 10**7)
            w.write(topic, 'relloc_msgs/msg/RangeBearing', log, _rb(ts, int(s), 2, float(k)))
    by_log = list(run_bag(bag))
    assert [i.t for i in by_log if i.topic == '/robot1/other'] == sorted(
        i.t for i in by_log if i.topic == '/robot1/other'
    )
    by_stamp = list(run_bag(bag, order='stamp'))
    assert [i.t for i in by_stamp] == pytest.approx(sorted(stamps * 1e-9), abs=1e-12)
    only = list(run_bag(bag, ['/robot1/relloc/range_bearing']))
    assert len(only) == 20 and all(isinstance(i.payload, RangeBearingEvent) for i in only)
    raw = list(run_bag(bag, events=False))
    assert raw[0].payload.__msgtype__ == 'relloc_msgs/msg/RangeBearing'
    with pytest.raises(ValueError):
        list(run_bag(bag, order='random'))


def test_dispatch_by_payload_type(sim_bag):
    path, counts = sim_bag
    seen: dict[str, int] = {'rb': 0, 'odom': 0, 'truth': 0}
    n = dispatch(
        run_bag(path),
        {
            RangeBearingEvent: lambda it: seen.__setitem__('rb', seen['rb'] + 1),
            OdomEvent: lambda it: seen.__setitem__('odom', seen['odom'] + 1),
            TruthEvent: lambda it: seen.__setitem__('truth', seen['truth'] + 1),
        },
    )
    assert seen['rb'] == sum(v for k, v in counts.items() if k.endswith('range_bearing'))
    assert seen['odom'] == sum(v for k, v in counts.items() if k.endswith('/odom'))
    assert seen['truth'] == sum(
        v for k, v in counts.items() if k.startswith('/truth/') and k.count('/') == 2
    )
    assert n == sum(seen.values())


def test_sim_recorder_is_deterministic(tmp_path):
    from relloc_sim.bag.sim_record_cli import main

    for name in ('a', 'b'):
        assert (
            main(
                [
                    'demo_3robots',
                    '--seed',
                    '3',
                    '--duration',
                    '2',
                    '--out',
                    str(tmp_path / name),
                    '--topics',
                    'range_bearing|odom',
                ]
            )
            == 0
        )
    with BagReader(tmp_path / 'a') as a, BagReader(tmp_path / 'b') as b:
        ma = [(m.topic, m.t_ns, m.data) for m in a.messages()]
        mb = [(m.topic, m.t_ns, m.data) for m in b.messages()]
        assert set(a.topics) == {
            f'/robot{n}/{s}' for n in (1, 2, 3) for s in ('odom', 'relloc/range_bearing')
        }
    assert ma == mb and len(ma) > 50
    ev = [i.payload for i in run_bag(tmp_path / 'a')]
    assert ev == sorted(ev, key=sort_key)
    assert all(math.isfinite(e.t) for e in ev)
