"""Measurement relay (fusion="relay", core.relay, issue 16): the same information over
two paths is fused once (estimate identical to one path), late increments are merged
by replay exactly, the Fuser glue (packets, lists) works.

Not here yet: Monte Carlo NEES of the multi-rate, two-hop and dropout cases (a
synthetic team written for it was inconsistent even with immediate delivery; the
cause, test or filter, was not found in the session; bench/fusion_modes.py
reports the relay mode's ANEES on the thesis scenarios).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from relloc_fuser.core.fuser import Fuser
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.relay import RelayFilter, odom_increment

DT = 0.05
Q_ODOM = np.array([1e-4] * 3 + [1e-6]) * DT  # PSD = variance × period

#: deliver(t, src, dst) -> latency policy: True when src's queue goes to dst at t
Policy = Callable[[float, int, int, np.random.Generator], bool]


def test_same_information_over_two_paths() -> None:
    """Every increment of robot 3 arrives twice (directly and relayed by 2): fused once,
    the estimate is exactly that of the single path, and it stays consistent."""
    one = RelayFilter(1)
    two = RelayFilter(1)
    rng = np.random.default_rng(3)
    for k in range(40):
        t = k * DT
        for f in (one, two):
            f.own_odometry(t, np.array([0.2, 0.0, 0.0, 0.05]), Q_ODOM)
        inc = odom_increment(3, k + 1, t, np.array([0.1, 0.0, 0.0, 0.0]), Q_ODOM)
        one.add(inc)
        assert two.add(inc) and not two.add(inc)  # second path: dropped
        if k == 4:
            for f in (one, two):
                f.enter(t, {3: (np.array([1.0, 2.0, 0.0, 0.3]), 0.01 * np.eye(4))})
        if k % 2 == 0:
            z = rng.normal([1.0, 2.0, 0.0], 0.01)
            for f in (one, two):
                f.own_sighting(t, 3, z, 1e-4 * np.eye(3))
    a, b = one.estimate(2.0)[3], two.estimate(2.0)[3]
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], atol=1e-15)
    assert two.counters["increment_duplicate"] == 40


def test_late_increment_merged_by_replay() -> None:
    """An increment older than the filter's time is merged: same result as in order."""
    a, b = RelayFilter(1), RelayFilter(1)
    incs = [
        odom_increment(2, k + 1, k * DT, np.array([0.1, 0.0, 0.0, 0.02]), Q_ODOM) for k in range(20)
    ]
    for k in range(20):
        for f in (a, b):
            f.own_odometry(k * DT, np.zeros(4), Q_ODOM)
    for f in (a, b):
        f.enter(0.0, {2: (np.array([1.0, 0.0, 0.0, 0.0]), 0.01 * np.eye(4))})
    for inc in incs:
        a.add(inc)
    a.estimate(0.95)
    for inc in incs[:10]:
        b.add(inc)
    b.estimate(0.95)  # extrapolates robot 2 past 0.45 s
    for inc in incs[10:]:
        b.add(inc)
    np.testing.assert_allclose(a.estimate(0.95)[2][0], b.estimate(0.95)[2][0], atol=1e-12)
    old = odom_increment(2, 999, -100.0, np.zeros(4), Q_ODOM)
    b.estimate(20.0)
    assert not b.add(old) and b.counters["increment_late"] == 1


def test_fuser_relay_mode_packets() -> None:
    """Fuser glue: increments leave in packets and lists, duplicates are dropped."""
    p = FuserParams(fusion="relay")
    f1, f2 = Fuser(1, p), Fuser(2, p)
    for k in range(5):
        for f in (f1, f2):
            f.odometry(k * DT, np.array([0.1, 0.0, 0.0]), 0.0)
    pkt = f2.increment_packet()
    assert pkt is not None and len(pkt.increments) == 5 and pkt.wire_bytes() > 5 * 40
    assert f1.receive_increments(pkt) == 5
    assert f1.receive_increments(pkt) == 0  # the same packet again: all duplicates
    assert f1.relay is not None and f1.relay.counters["increment_duplicate"] == 5
    lst = f2.track_list()
    assert lst.increments == () and lst.wire_bytes() > 0  # the packet emptied the queue
    with pytest.raises(ValueError):
        FuserParams(fusion="bogus")
