"""Bounded work per robot (issue 19): neighbourhood bound, fair list budget, batched prediction,
accuracy inside the neighbourhood against all-to-all."""

from __future__ import annotations

import math

import numpy as np

from relloc_filters.geometry import rot_z, wrap_angle
from relloc_fuser import synthetic as syn
from relloc_fuser.core import models
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.schedule import ListScheduler
from relloc_fuser.core.tracks import Track

R_MEAS = 1e-4 * np.eye(3)
P0 = np.diag([1e-4] * 7 + [1e-5])


def _team(n: int, seed: int) -> dict[int, np.ndarray]:
    rng = np.random.default_rng([seed, n])
    return {
        r: np.array([*rng.uniform(-10, 10, 2), 0.0, rng.uniform(-math.pi, math.pi)])
        for r in range(1, n + 1)
    }


def _rel(gl: np.ndarray, gi: np.ndarray) -> np.ndarray:
    x = np.zeros(8)
    x[:3] = rot_z(gl[3]).T @ (gi[:3] - gl[:3])
    x[3] = wrap_angle(gi[3] - gl[3])
    return x


def _fuser(l: int, g: dict[int, np.ndarray], params: FuserParams) -> Fuser:
    """Fuser l with a converged track of every robot (bench/scale.py set-up)."""
    f = Fuser(l, params, seed=l, team=tuple(g), nav_register=False)
    f.advance(0.0)
    for i in g:
        if i != l:
            f.mixtures[i] = [Track(i, _rel(g[l], g[i]), P0.copy(), 1.0)]
    return f


def test_predict_batch_equals_predict() -> None:
    rng = np.random.default_rng(19)
    n = 9
    X = rng.normal(size=(n, 8))
    X[:, 3] = rng.uniform(-3.0, 3.0, n)
    A = rng.normal(size=(n, 8, 8))
    P = A @ A.transpose(0, 2, 1) + np.eye(8)
    u = rng.normal(size=4)
    Q = models.noise_psd(np.abs(rng.normal(size=4)), 0.01, 0.02)
    Xb, Pb = models.predict_batch(X, P, u, Q, 0.07)
    for k in range(n):
        x, p = models.predict(X[k], P[k], u, Q, 0.07)
        assert np.allclose(x, Xb[k], atol=1e-12) and np.allclose(p, Pb[k], atol=1e-12)


def _one_second(n: int) -> tuple[int, int, int]:
    """Robot 1 of an n-robot team (everyone sees everyone): tracks kept, equivalent
    measurements fused and measurements used in one second of 10 scans and 1 Hz lists."""
    params = FuserParams()  # default neighbourhood
    g = _team(n, 3)
    f1 = _fuser(1, g, params)
    peers = {j: _fuser(j, g, params) for j in g if j != 1}
    rng = np.random.default_rng(n)
    used = fused = 0
    for k in range(10):
        t = 0.1 * (k + 1)
        f1.odometry(t, np.zeros(3), 0.0)
        ms = [
            Measurement(i, _rel(g[1], g[i])[:3] + rng.normal(0, 0.01, 3), R_MEAS)
            for i in g
            if i != 1
        ]
        before = f1.hood.skipped["measurements"]
        f1.correct(t, ms)
        used += len(ms) - (f1.hood.skipped["measurements"] - before)
    for p in peers.values():
        p.odometry(1.0, np.zeros(3), 0.0)
        rep = f1.fuse(p.track_list())
        fused += sum(rep.fused.values())
    return f1.n_tracks(), fused, used


def test_neighbourhood_bounds_work_whatever_the_team_size() -> None:
    k, slack = FuserParams().neighbourhood_k, FuserParams().neighbourhood_slack
    small, big = _one_second(14), _one_second(40)
    for tracks, fused, used in (small, big):
        assert tracks <= k + slack
        assert used <= 10 * (k + slack)
        # per fused list at most: nav + mutual + (indirect + velocity) per member
        assert fused <= (k + slack) * (2 + 2 * (k + slack))
    # the work of the 40-robot team is not larger than that of the 14-robot team
    # beyond the rank churn at the boundary (one extra list's worth)
    assert big[1] <= small[1] + 2 + 2 * (k + slack)
    assert big[2] <= small[2] + 10


def test_all_to_all_when_unbounded() -> None:
    params = FuserParams(neighbourhood_k=0, list_budget=0.0)
    g = _team(14, 3)
    f1 = _fuser(1, g, params)
    f1.odometry(0.5, np.zeros(3), 0.0)
    assert f1.n_tracks() == 13 and not f1.hood.bounded


def test_far_sender_refused_before_validation_and_keep_ids_stay() -> None:
    params = FuserParams(neighbourhood_k=2, neighbourhood_slack=0, neighbourhood_keep=(9,))
    g = {r: np.array([2.0 * r, 0.0, 0.0, 0.0]) for r in range(1, 10)}
    f1 = _fuser(1, g, params)
    f1.odometry(0.5, np.zeros(3), 0.0)
    assert sorted(f1.mixtures) == [2, 3, 9]  # the 2 nearest and the kept id
    far = _fuser(7, g, params)
    far.odometry(0.5, np.zeros(3), 0.0)
    rep = f1.fuse(far.track_list())
    assert not rep.accepted and rep.reason == "outside_neighbourhood"
    assert f1.hood.skipped["lists"] == 1
    near = _fuser(2, g, params)
    near.odometry(0.5, np.zeros(3), 0.0)
    assert f1.fuse(near.track_list()).accepted


def test_list_budget_is_fair_against_a_flooding_sender() -> None:
    sch: ListScheduler[str] = ListScheduler(budget=2.0)
    t, served = 0.0, []
    while t < 60.0:
        t = round(t + 0.05, 6)
        sch.offer(9, f"flood@{t}", t)  # 20 Hz
        if abs(t - round(t)) < 1e-9:
            for s in (1, 2, 3):
                sch.offer(s, f"{s}@{t}", t)  # 1 Hz
        served += sch.due(t)
    counts = {s: sum(1 for x, _ in served if x == s) for s in (1, 2, 3, 9)}
    assert len(served) <= 2.0 * 60.0 + sch.burst
    # every sender gets its share of the budget: 2 lists/s over 4 senders
    for c in counts.values():
        assert 25 <= c <= 35, counts
    assert sch.superseded > 0 and len(sch) <= 4
    # every list handed out is the newest of its sender at that time
    assert all(item.startswith(str(s)) or s == 9 for s, item in served)


def test_unbounded_budget_serves_everything_in_arrival_order() -> None:
    sch: ListScheduler[int] = ListScheduler(budget=0.0)
    for s in (5, 3, 7):
        sch.offer(s, s, 1.0 + s * 0.01)
    assert [s for s, _ in sch.due(2.0)] == [3, 5, 7]


def _grid_scenario(n: int, t_end: float) -> syn.Scenario:
    robots = []
    for r in range(1, n + 1):
        x, y = 3.0 * ((r - 1) % 4), 3.0 * ((r - 1) // 4)
        robots.append(syn.RobotSpec(r, (x, y, 0.0, 0.4 * r), syn.oscillating(0.2, 0.3, 8.0 + r)))
    return syn.Scenario(robots, t_end=t_end, sensing_range=4.5, dt=0.1, meas_every=2)


def test_accuracy_inside_the_neighbourhood_close_to_all_to_all() -> None:
    """8 robots on a grid, 4.5 m sensing range, k = 3: position errors of the tracks inside
    the neighbourhood within 10 % (+ 5 mm) of all-to-all fusion on the same pairs."""
    sc = _grid_scenario(8, 10.0)
    bounded = FuserParams(neighbourhood_k=3, neighbourhood_slack=1)
    allp = FuserParams(neighbourhood_k=0)
    rb = syn.run(sc, seed=4, params=bounded, nav_register=False)
    ra = syn.run(sc, seed=4, params=allp, nav_register=False)
    hood = {l: set(f.hood.members) for l, f in rb.fusers.items()}
    assert all(1 <= len(m) <= 4 for m in hood.values())

    def rmse(res: syn.RunResult) -> float:
        e = [
            float(np.sum(s.err[:2] ** 2))
            for s in res.samples
            if s.t >= 6.0 and s.i in hood[s.l] and s.initialized
        ]
        assert len(e) > 50
        return math.sqrt(float(np.mean(e)))

    eb, ea = rmse(rb), rmse(ra)
    assert eb <= 1.10 * ea + 0.005, (eb, ea)


def test_forged_list_cannot_replace_a_genuine_one_in_the_budget_queue() -> None:
    from dataclasses import replace

    from relloc_fuser.auth import TeamKey
    from relloc_fuser.core.intake import IntakeResult, TrackListIntake, seal

    key = TeamKey(bytes(range(200, 232)))
    g = {r: np.array([2.0 * r, 0.0, 0.0, 0.0]) for r in range(1, 4)}
    f1 = _fuser(1, g, FuserParams())
    intake = TrackListIntake(f1, key, max_age=50.0, max_future=50.0, require_echo=False)
    sch: ListScheduler = ListScheduler(budget=1.0, burst=1.0)
    sch.due(0.0)  # spend the token: lists wait
    peer = _fuser(2, g, FuserParams())
    genuine = seal(peer.track_list(0.5), key)
    forged = replace(seal(peer.track_list(0.6), None), key_id=key.key_id, tag=b"x" * 32)
    for env in (genuine, forged):
        got = intake.admit(env, 0.7)
        if not isinstance(got, IntakeResult):
            sch.offer(env.sender_id, got, 0.7)
    assert intake.rejected["forged"] == 1 and sch.superseded == 0
    ((sender, lst),) = sch.due(2.0)
    assert sender == 2 and lst.sequence == genuine.sequence
    assert intake.fuse(lst).accepted
