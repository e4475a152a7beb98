"""Id floods and insiders are bounded (issue 20 items 3-4), library level.

Repros: 1 000 made-up target ids per second made each odometry callback
cost 60-118 ms; 1 500 fake SLAM landmark ids made one sighting cost 2.3 s;
a key holder added 500 phantom robots in one list; lies in the
navigation-track velocity were never tested.
"""

from __future__ import annotations

import math
import time

import numpy as np

from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.tracks import KIND_NAVIGATION, KIND_ROBOT, TrackData, TrackList
from relloc_fuser.selfloc.ekf import EkfSlam, SelfLocParams
from relloc_fuser.synthetic import RobotSpec, Scenario, oscillating, run

R = 1e-4 * np.eye(3)


def test_target_id_flood_is_capped_and_cheap() -> None:
    f = Fuser(1)
    t = 100.0
    for k in range(400):  # 1 000 new ids per second, robot 2 measured all along
        t += 0.001
        f.odometry(t, np.array([0.1, 0.0, 0.0]), 0.0)
        fake = Measurement(100 + k, np.array([3.0 + 0.001 * k, -1.0, 0.0]), R)
        f.correct(t, [Measurement(2, np.array([2.0, 0.5, 0.0]), R), fake])
    assert len(f.mixtures) <= f.params.max_robots and len(f.team) <= f.params.max_robots
    assert 2 in f.mixtures
    # (the neighbourhood of issue 19 already skips most: what it admits, the cap bounds)
    assert len(f.mixtures) <= max(f.params.neighbourhood_k, 1) + 1
    c0 = time.process_time()
    for _ in range(10):
        t += 0.02
        f.odometry(t, np.array([0.1, 0.0, 0.0]), 0.0)
    assert (time.process_time() - c0) / 10 < 0.05  # 64 mixtures at most
    # stale fake mixtures make room for a new genuine robot later
    t += f.params.velocity_info_age + 1.0
    f.odometry(t, np.zeros(3), 0.0)
    f.correct(t, [Measurement(2, np.array([2.0, 0.5, 0.0]), R)])
    f.correct(t, [Measurement(7, np.array([-2.0, 1.0, 0.0]), R)])
    assert 7 in f.mixtures


def _nav(sender: int, speed: float) -> TrackData:
    x = np.array([0.0, 0.0, 0.0, 0.0, speed, 0.0, 0.0, 0.0])
    P = np.diag([1e-4] * 4 + [1e-4] * 4)
    return TrackData(sender, KIND_NAVIGATION, 1.0, tuple(x), tuple(P.reshape(-1)), True)


def test_one_list_introduces_at_most_max_new_robots() -> None:
    f = Fuser(1, FuserParams(neighbourhood_k=0))  # no neighbourhood (issue 19): this bound alone
    f.odometry(10.0, np.zeros(3), 0.0)
    P = tuple((1e-2 * np.eye(8)).reshape(-1))
    phantoms = tuple(
        TrackData(100 + k, KIND_ROBOT, 1.0, (1.0 + 0.01 * k, 2.0, 0, 0, 0, 0, 0, 0), P, True)
        for k in range(500)
    )
    f.fuse(TrackList(2, 1, 10.0, (_nav(2, 0.0), *phantoms)))
    new = set(f.team) - {2}
    assert len(new) <= f.params.max_new_robots, len(new)
    assert f.rejected["new_robots_deferred"] >= 500 - f.params.max_new_robots


def test_slam_landmark_flood_is_capped() -> None:
    p = SelfLocParams(max_landmarks=40, max_candidates=16)  # small caps: a quick test
    f = EkfSlam(p)
    f.odometry(0.0, 0.0, 0.0)
    t = 0.0
    for j in range(1, 301):  # every fake id sighted twice, agreeing: all would be added
        for _ in range(2):
            t += 0.001
            a = (j % 628) * 0.01 - math.pi
            f.sighting(t, j, 3.0, a)
    assert len(f.index) <= p.max_landmarks and len(f._candidates) <= p.max_candidates
    assert f.rejected["landmark_evicted"] == 300 - p.max_landmarks
    c0 = time.process_time()
    f.sighting(t + 0.01, 300, 3.0, (300 % 628) * 0.01 - math.pi)
    assert time.process_time() - c0 < 0.2  # 1 500 landmarks: 2.3 s
    assert np.all(np.isfinite(f.x)) and np.all(np.isfinite(f.P))


def test_navigation_speed_lie_is_rejected() -> None:
    robots = [
        RobotSpec(1, (0.0, 0.0, 0.0, 0.0), oscillating(0.3, 0.2, 12.0)),
        RobotSpec(2, (2.0, 1.0, 0.0, 1.0), oscillating(0.25, -0.15, 10.0)),
    ]
    params = FuserParams(consistency_check=True)
    res = run(Scenario(robots, t_end=12.0, broadcast_start=0.5), 3, params=params)
    f1, f2 = res.fusers[1], res.fusers[2]
    honest = f2.track_list()
    assert f1.fuse(honest).accepted
    nav = honest.navigation_track()
    assert nav is not None
    lie = TrackData(2, KIND_NAVIGATION, 1.0, (*nav.state[:4], 3.0, 0.0, 0.0, nav.state[7]),
                    nav.covariance, True)  # fmt: skip
    tracks = tuple(lie if d.kind == KIND_NAVIGATION else d for d in honest.tracks)
    rep = f1.fuse(TrackList(2, honest.sequence + 1, honest.stamp, tracks))
    assert rep.reason == "inconsistent_velocity", rep
