"""RelPoseTracker against floods and implausible values (issue 20): plausibility bounds,
capped target/pending tables, pending sightings that expire with the own-motion
history window, bounded prediction gaps."""

from __future__ import annotations

import math
import time

import numpy as np

from relloc_filters.core.relpose.tracker import RelPoseTracker, TrackerConfig


def _odom(tr, t, v=0.5, w=0.1):
    return tr.on_odom(t, [v, 0.0, 0.0], [0.0, 0.0, w])


def test_implausible_rates_and_variances_are_rejected_not_raised():
    tr = RelPoseTracker()
    assert _odom(tr, 1.0)
    assert not tr.on_odom(1.1, [0.1, 0.0, 0.0], [0.0, 0.0, 1e150])  # OverflowError before
    assert not tr.on_odom(1.1, [1e308, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert not tr.on_range_bearing(1.1, 2, 3.0, 0.1, 0.0, 1e300, 0.0, 0.0)
    assert not tr.on_range_bearing(1.1, 2, 3.0, 1e10, 0.0, 0.0, 0.0, 0.0)
    assert not tr.on_target_velocity(1.1, 2, [1e200, 0, 0], 0.0, np.eye(3), 0.01)
    assert not tr.on_target_velocity(1.1, 2, [1, 0, 0], 0.0, 1e-300 * np.eye(3), 0.01)
    c = tr.counters()
    assert c["rejected_odom_implausible"] == 2
    assert c["rejected_range_bearing_implausible"] == 2
    assert c["rejected_target_velocity_implausible"] == 2
    assert _odom(tr, 1.2)  # and good data is still taken
    assert tr.on_range_bearing(1.2, 2, 3.0, 0.1, 0.0, 0.0, 0.0, 0.0)


def test_pending_sightings_expire_with_the_own_motion_history_window():
    """A target seen once every 2.5 s must not start from a line over sightings
    spread wider than the history window (the MRCLAM bug: fits over > 3 s)."""
    cfg = TrackerConfig(init_window=1.0)
    tr = RelPoseTracker(cfg)
    t = 0.0
    while t < 20.0:
        _odom(tr, t)
        if abs(t / 2.5 - round(t / 2.5)) < 1e-9:
            tr.on_range_bearing(t, 3, 4.0, 0.3, 0.0, 0.0, 0.0, 0.0)
        t = round(t + 0.05, 6)
    assert 3 not in tr.tracks  # never three sightings inside one window
    assert all(p[-1][0] - p[0][0] <= cfg.history_window for p in tr._pending.values())
    assert tr.counters()["accepted_pending_fixes_expired"] >= 5
    # a silent pending id is forgotten altogether
    for k in range(80):
        _odom(tr, 20.0 + 0.05 * k)
    assert 3 not in tr._pending
    assert tr.counters()["accepted_pending_expired"] == 1


def test_start_uses_only_sightings_covered_by_own_motion():
    tr = RelPoseTracker(TrackerConfig(init_window=1.0))
    for k in range(10):  # sightings before any odometry
        tr.on_range_bearing(0.1 * k, 4, 4.0, 0.3, 0.0, 0.0, 0.0, 0.0)
    _odom(tr, 1.0)
    tr.on_range_bearing(1.05, 4, 4.0, 0.3, 0.0, 0.0, 0.0, 0.0)
    assert [round(e[0], 3) for e in tr._pending[4]] == [1.05]


def test_id_flood_is_capped_and_tracked_target_survives():
    cfg = TrackerConfig(max_targets=16, max_pending=16)
    tr = RelPoseTracker(cfg)
    for k in range(40):  # a genuine target, tracked before the flood
        _odom(tr, 0.05 * k)
        tr.on_range_bearing(0.05 * k, 2, 3.0 + 0.05 * k, 0.2, 0.0, 0.0, 0.0, 0.0)
    assert 2 in tr.tracks
    t0 = time.thread_time()
    for k in range(5000):
        t = 2.0 + 0.001 * k
        if k % 20 == 0:
            _odom(tr, t)
            assert tr.on_range_bearing(t, 2, 5.0 + 0.5 * (t - 2.0), 0.2, 0.0, 0.0, 0.0, 0.0)
        tr.on_range_bearing(t, 100 + k, 5.0, 1.0, 0.0, 0.0, 0.0, 0.0)  # a new fake id
    elapsed = time.thread_time() - t0
    assert len(tr.tracks) <= cfg.max_targets and len(tr._pending) <= cfg.max_pending
    assert 2 in tr.tracks and tr.tracks[2].last_fix > 6.9
    c = tr.counters()
    assert c["accepted_pending_evicted"] > 4000
    assert elapsed < 30.0  # ~1 s unloaded; bounded tables keep it linear


def test_full_table_rejects_new_ids_while_every_target_is_alive_then_evicts_lost():
    cfg = TrackerConfig(init_window=0.0, max_targets=3, lost_after=1.0)
    tr = RelPoseTracker(cfg)
    _odom(tr, 0.0)
    for tid in (2, 3, 4):
        assert tr.on_range_bearing(0.0, tid, 3.0, 0.2 * tid, 0.0, 0.0, 0.0, 0.0)
    assert not tr.on_range_bearing(0.1, 9, 3.0, 0.2, 0.0, 0.0, 0.0, 0.0)
    assert tr.counters()["rejected_range_bearing_too_many_targets"] == 1
    for tid in (3, 4):
        tr.on_range_bearing(1.5, tid, 3.0, 0.2 * tid, 0.0, 0.0, 0.0, 0.0)
    assert tr.on_range_bearing(1.6, 9, 3.0, 0.2, 0.0, 0.0, 0.0, 0.0)  # 2 is LOST: evicted
    assert sorted(tr.tracks) == [3, 4, 9]
    assert tr.counters()["accepted_targets_evicted"] == 1


def test_prediction_gap_is_bounded_whatever_drop_after_says():
    cfg = TrackerConfig(init_window=0.0, drop_after=1e5, max_prediction_gap=30.0)
    tr = RelPoseTracker(cfg)
    _odom(tr, 0.0)
    tr.on_range_bearing(0.0, 2, 3.0, 0.2, 0.0, 0.0, 0.0, 0.0)
    t0 = time.thread_time()
    _odom(tr, 5e4)  # a stamp far ahead: the target is dropped, not predicted 5e5 steps
    est = tr.estimates()
    assert time.thread_time() - t0 < 5.0
    assert est == [] and tr.counters()["accepted_dropped_silent"] == 1
    assert all(math.isfinite(v) for v in tr.u)


def test_filter_prediction_cost_is_bounded():
    from relloc_filters.core.relpose.base import MAX_PREDICTION_STEPS, prediction_steps
    from relloc_filters.core.relpose.tracker import make_filter

    assert prediction_steps(0.35, 0.1) == 4
    assert prediction_steps(1e9, 0.1) == MAX_PREDICTION_STEPS
    assert prediction_steps(math.inf, 0.1) == MAX_PREDICTION_STEPS
    for kind in ("iekf", "ekf", "se3"):
        f = make_filter(TrackerConfig(filter_type=kind), 0.0, np.zeros(8), np.eye(8))
        f.set_input(np.array([0.5, 0.0, 0.0, 0.1]) if kind != "se3" else np.zeros(6))
        t0 = time.thread_time()
        f.predict(3600.0)  # one hour: 36 000 steps of 0.1 s before
        assert time.thread_time() - t0 < 2.0, kind
        assert np.all(np.isfinite(f.state())) and np.all(np.isfinite(f.covariance()))
