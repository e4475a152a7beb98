"""StampOrderedFuser: inputs delivered late give the estimates of stamp-order delivery."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from relloc_filters.geometry import rot_z
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.rewind import StampOrderedFuser


def _scenario(seed: int = 3) -> list[tuple[float, int, str, tuple[Any, ...]]]:
    """Robot 1's inputs over 6 s: odometry 20 Hz, fixes of robots 2 and 3 at 10 Hz, and
    the lists robot 2's fuser (seeing robot 1 and 3) sends at 1 Hz; (t, order, method, args)."""
    rng = np.random.default_rng(seed)
    f2 = Fuser(2, seed=2)
    events: list[tuple[float, int, str, tuple[Any, ...]]] = []
    pose = {1: np.array([0.0, 0.0, 0.0]), 2: np.array([3.0, 1.0, 0.6]), 3: np.array([-1, 4, 2.0])}
    vel = {1: (0.3, 0.1), 2: (0.2, -0.05), 3: (0.25, 0.08)}
    R = 1e-4 * np.eye(3)
    k = 0
    for step in range(121):
        t = 0.05 * step
        for r, (v, w) in vel.items():  # unicycles
            x, y, th = pose[r]
            pose[r] = np.array(
                [x + 0.05 * v * np.cos(th), y + 0.05 * v * np.sin(th), th + 0.05 * w]
            )
        v1, w1 = vel[1]
        events.append((t, k, "odometry", (t, np.array([v1, 0.0, 0.0]), w1, 1e-4, 1e-6)))
        k += 1
        f2.odometry(t, np.array([vel[2][0], 0.0, 0.0]), vel[2][1], 1e-4, 1e-6)
        if step % 2 == 1:
            for obs, f in ((1, None), (2, f2)):
                for tgt in (i for i in pose if i != obs):
                    d = np.zeros(3)
                    d[:2] = pose[tgt][:2] - pose[obs][:2]
                    z = rot_z(pose[obs][2]).T @ d + rng.normal(0.0, 0.01, 3)
                    m = Measurement(tgt, z, R)
                    if f is None:
                        events.append((t, k, "correct", (t, [m])))
                        k += 1
                    else:
                        f.correct(t, [m])
        if step % 20 == 10:
            events.append((t, k, "fuse", (f2.track_list(),)))
            k += 1
    return events


def _state(f: Any) -> dict[int, list[np.ndarray]]:
    return {rid: [tr.x.copy() for tr in mix] for rid, mix in f.mixtures.items()}


def test_late_inputs_replayed_into_the_stamp_order_result() -> None:
    events = _scenario()
    ref = Fuser(1, seed=1)
    for _, _, method, args in sorted(events, key=lambda e: (e[0], e[1])):
        getattr(ref, method)(*copy.deepcopy(args))
    # the same inputs, the lists delivered 0.45 s late and a few fixes 0.12 s late
    late = {"fuse": 0.45, "correct": 0.12}
    delivered = sorted(
        events,
        key=lambda e: (
            e[0] + (late.get(e[2], 0.0) if e[1] % 3 == 0 or e[2] == "fuse" else 0.0),
            e[1],
        ),
    )
    assert [e[1] for e in delivered] != sorted(e[1] for e in events)
    sof = StampOrderedFuser(Fuser(1, seed=1), horizon=1.0, snapshot_period=0.2)
    for _, _, method, args in delivered:
        getattr(sof, method)(*copy.deepcopy(args))
    assert sof.replays > 5 and sof.t == ref.t
    a, b = _state(ref), _state(sof)
    assert set(a) == set(b) == {2, 3}
    for rid in a:
        assert len(a[rid]) == len(b[rid])
        for xa, xb in zip(a[rid], b[rid], strict=True):
            np.testing.assert_allclose(xb, xa, atol=1e-9)
    # without the wrapper the same delivery clamps late inputs: a different answer
    plain = Fuser(1, seed=1)
    for _, _, method, args in delivered:
        a_ = copy.deepcopy(args)
        if method != "fuse" and plain.t is not None and a_[0] < plain.t:
            a_ = (plain.t, *a_[1:])
        getattr(plain, method)(*a_)
    c = _state(plain)
    assert any(
        not np.allclose(xa, xc, atol=1e-6)
        for rid in a
        for xa, xc in zip(a[rid], c.get(rid, []), strict=False)
    )


def test_grid_calls_once_per_grid_time_and_inputs_older_than_history_pass_through() -> None:
    grid: list[float] = []
    sof = StampOrderedFuser(
        Fuser(1, seed=1), horizon=0.5, snapshot_period=0.1, grid_period=0.5, on_grid=grid.append
    )
    for step in range(60):
        t = 0.05 * step
        sof.odometry(t, np.array([0.1, 0.0, 0.0]), 0.0, 1e-4, 1e-6)
    assert grid == [0.5, 1.0, 1.5, 2.0, 2.5]
    assert sof.can_place(2.45) and not sof.can_place(1.0)
    sof.odometry(2.45, np.array([0.1, 0.0, 0.0]), 0.0, 1e-4, 1e-6)  # late: replays past 2.5
    assert grid == [0.5, 1.0, 1.5, 2.0, 2.5] and sof.replays == 1
    assert sof.t == pytest.approx(2.95)
    sof.odometry(1.0, np.array([0.1, 0.0, 0.0]), 0.0, 1e-4, 1e-6)  # too old: to the fuser
    assert sof.replays == 1
    with pytest.raises(ValueError):
        StampOrderedFuser(Fuser(1), snapshot_period=0.0)


def test_lists_keep_increasing_sequence_numbers_across_rewinds_and_snapshots() -> None:
    grid: list[float] = []
    sof = StampOrderedFuser(
        Fuser(1, seed=1), snapshot_period=0.1, grid_period=0.5, on_grid=grid.append
    )
    seqs = []
    for step in range(40):
        t = 0.05 * step
        sof.odometry(t, np.array([0.1, 0.0, 0.0]), 0.0, 1e-4, 1e-6)
        if step % 7 == 6:
            sof.odometry(t - 0.12, np.array([0.1, 0.0, 0.0]), 0.0, 1e-4, 1e-6)  # rewinds
        while grid:
            lst = sof.list_at(grid.pop(0))
            assert lst is not None
            seqs.append(lst.sequence)
        seqs.append(sof.track_list().sequence)
    assert sof.replays >= 5
    assert seqs == sorted(set(seqs)) and len(seqs) > 40
