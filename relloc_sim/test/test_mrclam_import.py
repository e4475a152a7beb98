"""MRCLAM importer: the bag holds what the dataset holds, in the documented form.

Needs ../shared/data/mrclam/MRCLAM_Dataset6 or /work/shared/data (skips with a message when absent).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from relloc_sim.bag.reader import BagReader
from relloc_sim.mrclam import importer
from relloc_sim.mrclam.loader import load_dataset, wrap_angle

#: ../shared/data next to the repository, unless RELLOC_MRCLAM_DIR says otherwise.
DATA = Path(
    os.environ.get(
        'RELLOC_MRCLAM_DIR',
        Path(__file__).resolve().parents[3] / 'shared' / 'data' / 'mrclam' / 'MRCLAM_Dataset6',
    )
)
if 'RELLOC_MRCLAM_DIR' not in os.environ and not DATA.is_dir():  # a clone elsewhere
    DATA = Path('/work/shared/data/mrclam/MRCLAM_Dataset6')  # as the other data tests

pytestmark = [
    pytest.mark.data,
    pytest.mark.skipif(
        not (DATA / 'Barcodes.dat').exists(),
        reason=f'MRCLAM dataset 6 not found at {DATA} (set RELLOC_MRCLAM_DIR); skipping',
    ),
]

START, DURATION = 100.0, 30.0


@pytest.fixture(scope='module')
def dataset():
    return load_dataset(DATA)


@pytest.fixture(scope='module')
def bag(dataset, tmp_path_factory):
    path = tmp_path_factory.mktemp('mrclam') / 'excerpt'
    summary = importer.import_dataset(dataset, path, start=START, duration=DURATION)
    return path, summary


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def test_topics_types_and_counts(dataset, bag):
    path, summary = bag
    t0 = dataset.start_time + START
    t1 = t0 + DURATION
    with BagReader(path) as r:
        topics = r.topics
        counts = r.message_counts
    for n in range(1, 6):
        assert topics[f'/robot{n}/odom'] == 'nav_msgs/msg/Odometry'
        assert topics[f'/truth/robot{n}'] == 'nav_msgs/msg/Odometry'
        rob = dataset.robots[n]
        assert counts[f'/robot{n}/odom'] == int(((rob.odom_t >= t0) & (rob.odom_t < t1)).sum())
        assert counts[f'/truth/robot{n}'] == int(((rob.truth_t >= t0) & (rob.truth_t < t1)).sum())
        win = (rob.meas_t >= t0) & (rob.meas_t < t1)
        n_rr = int((win & (rob.meas_subject >= 1) & (rob.meas_subject <= 5)).sum())
        n_lm = int((win & (rob.meas_subject >= 6)).sum())
        assert counts.get(f'/robot{n}/relloc/range_bearing', 0) == n_rr
        assert counts.get(f'/robot{n}/relloc/landmarks', 0) == n_lm
    assert topics['/robot3/relloc/range_bearing'] == 'relloc_msgs/msg/RangeBearing'
    assert counts['/truth/landmarks'] == 1
    assert summary.counts == counts


def test_measurement_contents_match_dataset(dataset, bag):
    path, _ = bag
    t0 = dataset.start_time + START
    with BagReader(path) as r:
        msgs = [
            (m, r.deserialize(m))
            for m in r.messages(['/robot3/relloc/range_bearing', '/robot3/relloc/landmarks'])
        ]
    rob = dataset.robots[3]
    win = (rob.meas_t >= t0) & (rob.meas_t < t0 + DURATION) & (rob.meas_subject > 0)
    expected = sorted(
        zip(rob.meas_t[win], rob.meas_subject[win], rob.meas_range[win], rob.meas_bearing[win])
    )
    got = sorted((_stamp_s(x.header), x.target_id, x.range, x.azimuth) for _, x in msgs)
    assert len(got) == len(expected) > 20
    for (tg, jg, rg, ag), (te, je, re_, ae) in zip(got, expected):
        assert tg == pytest.approx(te, abs=1e-6) and jg == je
        assert rg == re_ and ag == pytest.approx(float(wrap_angle(ae)), abs=1e-12)
    for m, x in msgs:
        assert x.observer_id == 3 and x.header.frame_id == 'robot3/base_link'
        assert x.elevation == 0.0 and x.bearing_source == 3
        assert m.t_ns == x.header.stamp.sec * 1_000_000_000 + x.header.stamp.nanosec
        if x.target_id <= 5:
            assert x.range_variance == pytest.approx(importer.ROBOT_RANGE_SIGMA**2)
        else:
            assert x.azimuth_variance == pytest.approx(importer.LANDMARK_BEARING_SIGMA**2)


def test_truth_and_odometry(dataset, bag):
    path, _ = bag
    with BagReader(path) as r:
        truth = [r.deserialize(m) for m in r.messages(['/truth/robot2'])]
        odom = [r.deserialize(m) for m in r.messages(['/robot2/odom'])]
        (lm_msg,) = [r.deserialize(m) for m in r.messages(['/truth/landmarks'])]
        assert r.qos_latched('/truth/landmarks') and not r.qos_latched('/robot2/odom')
    rob = dataset.robots[2]
    t = np.array([_stamp_s(x.header) for x in truth])
    xy = np.array([[x.pose.pose.position.x, x.pose.pose.position.y] for x in truth])
    yaw = np.array(
        [2 * np.arctan2(x.pose.pose.orientation.z, x.pose.pose.orientation.w) for x in truth]
    )
    xy_ref, th_ref, _ = rob.truth_at(t, max_gap=1.0)
    assert np.max(np.abs(xy - xy_ref)) < 1e-6
    assert np.max(np.abs(wrap_angle(yaw - th_ref))) < 1e-6
    assert all(
        x.header.frame_id == 'world' and x.child_frame_id == 'robot2/base_link' for x in truth
    )
    # body-frame truth speed agrees with the odometry's forward speed on average
    v_truth = np.array([x.twist.twist.linear.x for x in truth])
    v_odom = np.array([x.twist.twist.linear.x for x in odom])
    assert abs(np.mean(v_truth) - np.mean(v_odom)) < 0.05
    assert np.mean(np.abs([x.twist.twist.linear.y for x in truth])) < 0.05  # no side slip
    # odometry twist is the file's (v, ω); the pose is dead-reckoned in robot2/odom
    t_o = np.array([_stamp_s(x.header) for x in odom])
    i = np.searchsorted(rob.odom_t, t_o - 1e-7)
    assert np.allclose([x.twist.twist.angular.z for x in odom], rob.odom_w[i])
    assert all(x.header.frame_id == 'robot2/odom' for x in odom)
    # landmark map: latched PoseArray and sidecar YAML agree with the survey
    side = yaml.safe_load((path / 'landmarks.yaml').read_text())
    assert [lm['id'] for lm in side['landmarks']] == list(range(6, 21))
    for pose, lm in zip(lm_msg.poses, side['landmarks']):
        assert pose.position.x == lm['x'] == dataset.landmarks[lm['id']][0]


def test_dead_reckoning_closed_form():
    # constant v, ω for 2π/ω seconds returns to the origin; straight line for ω = 0
    t = np.linspace(0.0, 2 * np.pi, 1001)
    v = np.full_like(t, 0.5)
    w = np.ones_like(t)
    pose = importer.dead_reckon(t, v, w)
    assert np.allclose(pose[-1, :2], 0.0, atol=1e-9)
    assert np.allclose(pose[250, :2], [0.5, 0.5], atol=1e-2)  # quarter circle of radius 0.5
    pose = importer.dead_reckon(t, v, np.zeros_like(t))
    assert pose[-1, 0] == pytest.approx(0.5 * 2 * np.pi) and pose[-1, 1] == 0.0
