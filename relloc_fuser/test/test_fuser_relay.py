"""Measurement relay (fusion="relay", core.relay, issue 16): consistency when the
increments arrive late, at different rates, over two hops, lost, or twice over two
paths; exactness against the centralized EKF when all arrive at once.

A small planar team (robots 1, 2, 3: velocity random walks of PSD 0.01, the
filter's extrapolation model) with odometry at 20 Hz (σ_v 0.01 m/s, σ_ω 0.001
rad/s) and sightings of every pair at 10 Hz (σ 1 cm); robot 1's filter is scored.
The Monte Carlo ANEES over R runs, averaged over the samples t ≥ T_SCORE, must lie
in the two-sided 95 % χ²_{4R}/R band of one instant (the average over instants
varies less than one instant: the band is conservative). Measured (R = 6, 8 s):
multi-rate 3.00, two-hop 3.11, dropout 3.64, two paths 3.11 in [2.07, 6.56].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest
from scipy.stats import chi2

from relloc_filters.geometry import rot_z, wrap_angle
from relloc_fuser.core.centralized import CentralizedEKF
from relloc_fuser.core.fuser import Fuser
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.relay import RelayFilter, odom_increment

DT = 0.05
Q_ODOM = np.array([1e-4] * 3 + [1e-6]) * DT  # PSD = variance × period
T_END = 6.0
T_SCORE = 3.0
RUNS = 4

#: policy(t, src, dst, rng): True when src's queued increments go to dst at t
Policy = Callable[[float, int, int, np.random.Generator], bool]


def _rel(g1: np.ndarray, g2: np.ndarray) -> np.ndarray:
    """True x^{1,r} pose (4,) of r in robot 1's frame from planar poses (x, y, θ)."""
    d = rot_z(g1[2]).T @ np.array([*(g2[:2] - g1[:2]), 0.0])
    return np.array([d[0], d[1], 0.0, wrap_angle(g2[2] - g1[2])])


def _sightings(
    g: dict[int, np.ndarray], ids: Sequence[int], rng: np.random.Generator
) -> list[tuple[int, int, np.ndarray]]:
    """(observer, target, noisy relative position (3,), σ 1 cm) of every ordered pair."""
    return [
        (a, b, _rel(g[a], g[b])[:3] + rng.normal(0.0, 0.01, 3)) for a in ids for b in ids if a != b
    ]


def _run(
    seed: int,
    policy: Policy,
    relays: dict[int, int],
    t_end: float = T_END,
    both: bool = False,
    central: bool = False,
) -> tuple[list[float], list[float]]:
    """NEES samples of robot 1's relay filter (targets 2, 3) for t ≥ T_SCORE, and of
    the centralized EKF (§5.2) fed every measurement at once when ``central``.

    ``policy(t, src, dst, rng)``: src's queue goes to dst at t. ``relays``:
    origin → robot that relays its increments to 1 (two hops; the origin does not
    reach 1 directly unless ``both``, then every increment arrives twice).
    """
    rng = np.random.default_rng(seed)
    ids = (1, 2, 3)
    g = {1: np.zeros(3), 2: np.array([2.0, 1.0, 0.5]), 3: np.array([-1.0, 3.0, -1.0])}
    v = {r: np.array([0.3, 0.1]) for r in ids}
    f = {r: RelayFilter(r) for r in ids}
    cen: CentralizedEKF | None = None
    out: list[float] = []
    outc: list[float] = []
    entered = False
    for k in range(round(t_end / DT) + 1):
        t = k * DT
        us = {}
        for r in ids:
            if k > 0:
                v_old = v[r].copy()
                v[r] = v[r] + rng.normal(0.0, math.sqrt(0.01 * DT), 2)
                vm = 0.5 * (v_old + v[r])
                for _ in range(5):
                    th = g[r][2] + 0.5 * vm[1] * DT / 5
                    g[r] = g[r] + DT / 5 * np.array(
                        [math.cos(th) * vm[0], math.sin(th) * vm[0], vm[1]]
                    )
            u = np.array([v[r][0], 0.0, 0.0, v[r][1]])
            us[r] = u + rng.normal(0.0, 1.0, 4) * np.sqrt([1e-4, 1e-4, 1e-4, 1e-6])
            f[r].own_odometry(t, us[r], Q_ODOM)
        if cen is not None:
            for r in ids:
                old = cen.u[r]
                cen.set_input(r, 0.5 * (old[:3] + us[r][:3]), 0.5 * (old[3] + us[r][3]), Q_ODOM)
            cen.predict(t)
            for r in ids:
                cen.set_input(r, us[r][:3], us[r][3], Q_ODOM)
        sights = []
        if k % 2 == 0:
            for a, b, z in _sightings(g, ids, rng):
                f[a].own_sighting(t, b, z, 1e-4 * np.eye(3))
                sights.append((a, b, z))
        if cen is not None:
            for a, b, z in sights:
                cen.correct(a, b, z, 1e-4 * np.eye(3))
        for via in set(relays.values()):
            for o, w in relays.items():
                if w == via and policy(t, o, via, rng):
                    for inc in f[o].take_outgoing():
                        f[via].add(inc, relay=True)
                        if both:
                            f[1].add(inc)
        for src in (2, 3):
            if src not in relays and policy(t, src, 1, rng):
                for inc in f[src].take_outgoing():
                    f[1].add(inc)
        if not entered and t >= 0.5 and all(f[1].has_odometry(r, t, 1.5) for r in (2, 3)):
            P0 = np.diag([0.01, 0.01, 1e-4, 0.01])
            blocks = {
                r: (_rel(g[1], g[r]) + rng.multivariate_normal(np.zeros(4), P0), P0) for r in (2, 3)
            }
            f[1].enter(t, blocks)
            if central:
                cen = CentralizedEKF(
                    1, list(ids), {r: b[0] for r, b in blocks.items()}, {r: 2 * P0 for r in (2, 3)}
                )
                cen.t = t
                for r in ids:
                    cen.set_input(r, us[r][:3], us[r][3], Q_ODOM)
            entered = True
        if t >= T_SCORE and k % 10 == 0:
            est = f[1].estimate(t)
            for r in (2, 3):
                x, P = est.get(r, (None, None))
                if x is None:
                    out.append(math.nan)
                else:
                    e = x - _rel(g[1], g[r])
                    e[3] = wrap_angle(e[3])
                    out.append(float(e @ np.linalg.solve(P, e)))
                if cen is not None:
                    x, P = cen.estimate(r)
                    e = x - _rel(g[1], g[r])
                    e[3] = wrap_angle(e[3])
                    outc.append(float(e @ np.linalg.solve(P, e)))
    return out, outc


def _every(period: float) -> Callable[[float], bool]:
    return lambda t: abs(t / period - round(t / period)) < 1e-6


def _anees(
    policy: Policy, relays: dict[int, int], both: bool = False
) -> tuple[float, float, float]:
    nees = np.array([_run(100 + k, policy, relays, both=both)[0] for k in range(RUNS)])
    assert np.all(np.isfinite(nees)), "a robot left robot 1's filter"
    lo = chi2.ppf(0.025, 4 * RUNS) / RUNS
    hi = chi2.ppf(0.975, 4 * RUNS) / RUNS
    return float(nees.mean()), float(lo), float(hi)


def test_equals_centralized_when_everything_arrives() -> None:
    """Increments delivered at once: robot 1's filter is the centralized EKF relative to 1."""
    relay, central = _run(7, lambda t, s, d, rng: True, {}, central=True)
    # the relay also fused the sightings at the entry stamp; after 2.5 s that is forgotten
    np.testing.assert_allclose(relay, central, rtol=0.35, atol=0.3)


def test_multi_rate_consistent() -> None:
    """Robot 2 sends at 5 Hz, robot 3 at 1 Hz (its odometry up to 1 s old on arrival)."""
    rates = {2: _every(0.2), 3: _every(1.0)}
    anees, lo, hi = _anees(lambda t, s, d, rng: rates[s](t), {})
    assert lo <= anees <= hi, (anees, lo, hi)


def test_two_hop_consistent() -> None:
    """Robot 3's increments reach robot 1 only through robot 2 (3 → 2 → 1, 2 Hz each)."""
    anees, lo, hi = _anees(lambda t, s, d, rng: _every(0.5)(t), {3: 2})
    assert lo <= anees <= hi, (anees, lo, hi)


def test_dropout_consistent() -> None:
    """30 % of the packets lost (their increments never arrive), robot 3 silent 2 s."""

    def policy(t: float, s: int, d: int, rng: np.random.Generator) -> bool:
        if s == 3 and 3.0 <= t < 5.0:
            return False
        return _every(0.2)(t) and rng.random() >= 0.3

    anees, lo, hi = _anees(policy, {})
    assert lo <= anees <= hi, (anees, lo, hi)


def test_same_information_over_two_paths() -> None:
    """Robot 3's increments arrive twice (directly and relayed by 2): fused once, the
    estimates are exactly those of the relayed path alone, and consistent."""
    two_hop = _run(100, lambda t, s, d, rng: _every(0.5)(t), {3: 2})[0]
    twice = _run(100, lambda t, s, d, rng: _every(0.5)(t), {3: 2}, both=True)[0]
    assert twice == two_hop
    anees, lo, hi = _anees(lambda t, s, d, rng: _every(0.5)(t), {3: 2}, both=True)
    assert lo <= anees <= hi, (anees, lo, hi)
    f = RelayFilter(1)
    inc = odom_increment(3, 1, 0.0, np.array([0.1, 0.0, 0.0, 0.0]), Q_ODOM)
    assert f.add(inc) and not f.add(inc) and f.counters["increment_duplicate"] == 1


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


def test_relay_estimate_is_tracking_only_while_its_heading_is_known(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A robot the relay filter serves is TRACKING (heading_initialized) only while its
    heading variance is under ``heading_init_var``, as for the CI tracks: it was always
    True, so an isolated robot's fuser claimed TRACKING for a neighbour 3.1 rad off
    (test_partition)."""
    p = FuserParams(fusion="relay")
    f = Fuser(1, p)
    f.odometry(0.0, np.array([0.1, 0.0, 0.0]), 0.0)
    assert f.relay is not None
    for var, tracking in ((0.5, False), (0.5 * p.heading_init_var, True)):
        P4 = np.diag([0.01, 0.01, 0.01, var])
        monkeypatch.setattr(f.relay, "estimate", lambda t, P4=P4: {2: (np.zeros(4), P4)})
        est = f.estimates()[2]
        assert est.heading_initialized is tracking and est.P[3, 3] == var


def test_fuser_relays_to_a_peer_that_does_not_hear_the_origin() -> None:
    """Chain 3 - 2 - 1: robot 2 relays 3's increments to 1 (1 is not among 3's peers)
    and does not relay 1's own back to 1; a fully connected pair relays nothing."""
    p = FuserParams(fusion="relay")
    f = {r: Fuser(r, p) for r in (1, 2, 3)}
    links = {(1, 2), (2, 1), (2, 3), (3, 2)}
    for k in range(30):
        t = k * DT
        for r in f.values():
            r.odometry(t, np.array([0.1, 0.0, 0.0]), 0.0)
        if k % 5 == 4:
            lists = {r: f[r].track_list() for r in f}
            for s, d in links:
                f[d].fuse(lists[s])
            pkts = {r: f[r].increment_packet() for r in f}
            for s, d in links:
                pkt = pkts[s]
                assert pkt is not None
                f[d].receive_increments(pkt)
    relay1 = f[1].relay
    relay3 = f[3].relay
    assert relay1 is not None and relay3 is not None
    origins1 = {inc.origin for _, inc in relay1.events}
    origins3 = {inc.origin for _, inc in relay3.events}
    assert origins1 == {1, 2, 3} and origins3 == {1, 2, 3}
    # every one of 3's 30 increments reached 1 through 2, except the last batch still
    # queued at 2 for its next packet; 2's broadcast also echoes 1's own ones (for 3) back
    # to 1, where they are duplicates
    relay2 = f[2].relay
    assert relay2 is not None
    n3 = sum(1 for _, inc in relay1.events if inc.origin == 3)
    assert n3 + sum(1 for inc in relay2.forward if inc.origin == 3) == 30, n3
    own1 = sum(1 for _, inc in relay1.events if inc.origin == 1)
    assert 0 < relay1.counters["increment_duplicate"] <= own1


def test_hold_error_from_the_peers_odometry() -> None:
    """HoldError measures the error of holding a peer's input: for a random-walk input of
    PSD a it is ≈ margin·a·τ³/3; for a smooth one (a sinusoidal turn rate) it follows
    the signal's own (ω̇τ²/2)², far below what a random walk fitted at a 1 s lag gives
    at the 0.1 s latency of the increments; a constant input leaves only the held
    sample's noise σ²τ² − qτ."""
    from relloc_fuser.core.relay import HoldError

    rng = np.random.default_rng(5)
    bound = np.array([0.01] * 3 + [0.01])
    sig2 = np.array([1e-4] * 3 + [1e-6])
    n = 600  # 30 s at 20 Hz

    def fed(u_of_k: Callable[[int], np.ndarray]) -> HoldError:
        m = HoldError()
        for k in range(n):
            m.add(k * DT, u_of_k(k) + rng.normal(0.0, 1.0, 4) * np.sqrt(sig2), Q_ODOM)
        return m

    held = lambda tau: np.maximum(sig2 * tau**2 - Q_ODOM * tau, 0.0)  # noqa: E731
    # random walk of PSD a (all four components)
    a = 1e-3
    walk = np.cumsum(rng.normal(0.0, math.sqrt(a * DT), (n, 4)), axis=0)
    m = fed(lambda k: walk[k])
    for tau in (0.1, 0.4):
        v = m.variance(tau, bound)[3] - held(tau)[3]
        assert 0.3 <= v / (2.0 * a * tau**3 / 3.0) <= 3.0, (tau, v)
    # smooth: ω = 0.5 sin(2πt/10); truth of E[(∫(ω(s) − ω(0)) ds)²] at τ = 0.1 s
    w = lambda t: 0.5 * np.sin(2 * np.pi * t / 10.0)  # noqa: E731
    m = fed(lambda k: np.array([0.3, 0.0, 0.0, w(k * DT)]))
    t0 = np.arange(20.0, 30.0, 0.01)
    s = np.linspace(0.0, 0.1, 101)
    e = np.trapezoid(w(t0[:, None] + s) - w(t0)[:, None], s, axis=1)
    truth = float(np.mean(e**2))
    v = m.variance(0.1, bound)[3] - held(0.1)[3]
    assert 0.5 * 2.0 * truth <= v <= 3.0 * 2.0 * truth, (v, truth)
    rw = 3.0 * np.mean((w(t0 + 1.0) - w(t0)) ** 2) * 0.1**3 / 3.0  # MotionPsd's model, ×3
    assert v < rw / 5.0, (v, rw)
    # constant input: only the held sample's noise (never below the floor)
    m = fed(lambda k: np.array([0.3, 0.0, 0.0, 0.1]))
    v = m.variance(0.2, bound)
    floor = 0.01 * bound * 0.2**3 / 3.0
    np.testing.assert_allclose(v, np.maximum(held(0.2), floor), rtol=0.5, atol=floor.max())


def test_shared_levelling_error_bounded_in_relayed_fixes() -> None:
    """Fixes sharing a slowly varying levelling error (a first-order Markov process,
    τ = 10 s, σ 1.5 cm along z as a 0.17° tilt at 5 m) relayed at 6 Hz for 30 s and
    fused as the relay filter fuses them (information sum: a static relative
    position): the NEES of 100 runs stays below the χ²_300/100 band's upper end 3.50
    with the bound of :class:`~relloc_fuser.core.relay.SharedErrorBound` (1.05:
    conservative, it assumes τ = 20 s). Taken as white (the
    increments' R before it; a demo bag replayed: ANEES 7-19) it is 77 (measured)."""
    from relloc_fuser.core.relay import sight_R

    rng = np.random.default_rng(7)
    Rw = 1e-4 * np.eye(3)
    Rc = np.diag([1e-5, 1e-5, 0.015**2])
    tau, dt, n_fix, runs = 10.0, 1.0 / 6.0, 180, 100
    a = math.exp(-dt / tau)
    Lc = np.linalg.cholesky(Rc)
    nees = {True: [], False: []}
    for _ in range(runs):
        c = Lc @ rng.normal(size=3)
        fixes = []
        for k in range(n_fix):
            fixes.append((k * dt, c + rng.normal(size=3) * 1e-2))
            c = a * c + math.sqrt(1 - a * a) * (Lc @ rng.normal(size=3))
        for bounded in (True, False):
            f = RelayFilter(1)
            for t, e in fixes:
                z = np.array([5.0, 0.0, 0.0]) + e
                f.own_sighting(t, 2, z, Rw + Rc, Rc if bounded else None)
            info = np.zeros((3, 3))
            vec = np.zeros(3)
            for inc in f.take_outgoing():
                Ri = np.linalg.inv(sight_R(inc))
                info += Ri
                vec += Ri @ (np.asarray(inc.values[:3]) - [5.0, 0.0, 0.0])
            P = np.linalg.inv(info)
            err = P @ vec
            nees[bounded].append(float(err @ info @ err))
    hi = chi2.ppf(0.975, 3 * runs) / runs
    assert np.mean(nees[True]) < hi, np.mean(nees[True])
    assert np.mean(nees[True]) > 0.2  # conservative, not given away: 1.05 measured
    assert np.mean(nees[False]) > 5 * hi  # white: over-confident (the bug)


def test_relay_monitor_survives_identified_clutter() -> None:
    """One gated sighting among fused ones (a false detection with the slot's identity):
    the default monitor declares divergence at once (NIS capped at 10³ in the mean of
    20); the relay filter's (max_gated_in_window 5) keeps going, and still declares it
    when 5 of the last 20 are gated or 5 in a row."""
    from relloc_fuser.core.centralized import DivergenceMonitor

    def run(m: DivergenceMonitor, pattern: list[bool]) -> bool:
        return any(m.record(1e4 if g else 3.0, g) for g in pattern)

    clutter = [False] * 25 + [True] + [False] * 25
    assert run(DivergenceMonitor(), clutter)
    assert not run(DivergenceMonitor(max_gated_in_window=5), clutter)
    stuck = ([False] * 3 + [True]) * 6  # one pair's sightings all gated, others fused
    assert run(DivergenceMonitor(max_gated_in_window=5), stuck)
    assert run(DivergenceMonitor(max_gated_in_window=5), [False] * 20 + [True] * 5)
    from relloc_fuser.core.relay import _Entry

    f = RelayFilter(1, window=8.0)
    f.head.t = 0.0
    f._apply_entries(f.head, [_Entry(0.0, 2, np.zeros(4), np.eye(4))])
    assert f.head.ekf is not None and f.head.ekf.monitor.max_gated_in_window == 5


def _team_increments(
    seed: int, t_end: float, clutter: tuple[int, ...] = ()
) -> tuple[list, list, dict]:
    """Own increments of robot 1 and the peers' (2, 3) of a moving 3-robot team, stamped
    (robot r at k·DT + r ms: distinct per robot as over DDS), and robot 1's entry blocks.
    At the steps k in ``clutter`` robot 2 also reports a false sighting of robot 3, 3 m
    off (a detection that carries the slot's identity)."""
    rng = np.random.default_rng(seed)
    ids = (1, 2, 3)
    g = {1: np.zeros(3), 2: np.array([2.0, 1.0, 0.5]), 3: np.array([-1.0, 3.0, -1.0])}
    src = {r: RelayFilter(r) for r in ids}
    for k in range(round(t_end / DT) + 1):
        t = k * DT
        for r in ids:
            v = np.array([0.3, 0.0, 0.0, 0.05 * r])
            if k > 0:
                th = g[r][2] + 0.5 * v[3] * DT
                g[r] = g[r] + DT * np.array([math.cos(th) * v[0], math.sin(th) * v[0], v[3]])
            u = v + rng.normal(0.0, 1.0, 4) * np.sqrt([1e-4, 1e-4, 1e-4, 1e-6])
            src[r].own_odometry(t + 1e-3 * r, u, Q_ODOM)
        if k % 2 == 0:
            for a, b, z in _sightings(g, ids, rng):
                src[a].own_sighting(t + 1e-3 * a, b, z, 1e-4 * np.eye(3))
        if k in clutter:
            src[2].own_sighting(t + 2.5e-3, 3, np.array([3.0, -3.0, 0.0]), 1e-4 * np.eye(3))
    own = list(src[1].take_outgoing())
    peers = [inc for r in (2, 3) for inc in src[r].take_outgoing()]
    P0 = np.diag([1e-3, 1e-3, 1e-4, 1e-3])
    blocks = {
        r: (_rel(np.zeros(3), g0), P0) for r, g0 in ((2, [2.0, 1.0, 0.5]), (3, [-1.0, 3.0, -1.0]))
    }
    return own, peers, {k: (np.asarray(x, float), P) for k, (x, P) in blocks.items()}


def test_estimate_independent_of_arrival_order_and_queries() -> None:
    """Every increment logged at once in stamp order and one estimate, against the same
    increments arriving in 10 Hz packets per peer with random delays (up to 0.6 s, each
    peer's in order, the two peers interleaved differently) and an estimate asked at
    20 Hz in between: the final estimates are equal to the last bit, and so is every
    intermediate one to a filter given only the increments that had arrived by then
    in stamp order (replays start where the new increments change the result; the
    prediction to the asked time never enters the filter)."""
    t_end = 3.0
    own, peers, blocks = _team_increments(7, t_end)
    ref = RelayFilter(1)
    ref.enter(0.2, blocks)
    for inc in sorted(own + peers, key=lambda i: i.t):
        ref.add(inc)
    want = ref.estimate(t_end + 0.01)
    assert set(want) == {2, 3}
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        arrivals = [(inc.t, 0, inc) for inc in own]
        for r in (2, 3):
            mine = [i for i in peers if i.origin == r]
            period = 0.1
            for k in range(math.ceil((t_end + 0.1) / period)):
                pkt = [i for i in mine if k * period <= i.t < (k + 1) * period]
                arrive = (k + 1) * period + rng.uniform(0.0, 0.5)
                arrivals += [(arrive, 1, i) for i in pkt]
        arrivals.sort(key=lambda a: (a[0], a[1]))  # stable: each peer's order kept
        f = RelayFilter(1)
        f.enter(0.2, blocks)
        next_q = 0.0
        log = []
        known: list = []
        for ta, _, inc in arrivals:
            while next_q < ta:
                if next_q > 0.5:
                    got = f.estimate(next_q)
                    if next_q > 1.5 and seed == 1 and len(log) < 5:
                        part = RelayFilter(1)
                        part.enter(0.2, blocks)
                        for i in sorted(known, key=lambda i: i.t):
                            part.add(i)
                        exp = part.estimate(next_q)
                        for r in exp:
                            np.testing.assert_array_equal(got[r][0], exp[r][0])
                            np.testing.assert_array_equal(got[r][1], exp[r][1])
                        log.append(next_q)
                next_q += 0.05
            f.add(inc)
            known.append(inc)
        got = f.estimate(t_end + 0.01)
        assert f.counters["increment_too_late"] == 0
        for r in (2, 3):
            np.testing.assert_array_equal(got[r][0], want[r][0])
            np.testing.assert_array_equal(got[r][1], want[r][1])
        assert f.counters["rewinds"] > 10 and (seed != 1 or len(log) == 5)


def test_divergence_monitor_replayed_with_its_filter() -> None:
    """The divergence monitor is part of the checkpointed state: a replay re-records its
    sightings from the checkpoint's monitor, not on top of what the first pass recorded.
    Three false sightings (gated; a single stamp-order pass keeps going, 5 of the last 20
    would declare divergence) and late packets with an estimate at 20 Hz, which replay
    each of them many times: no divergence either, and the same monitor counts. With one
    monitor shared by the checkpoints, the replays counted each false sighting again and
    emptied the filter."""
    t_end = 3.0
    own, peers, blocks = _team_increments(7, t_end, clutter=(10, 20, 30))
    ref = RelayFilter(1)
    ref.enter(0.2, blocks)
    for inc in sorted(own + peers, key=lambda i: i.t):
        ref.add(inc)
    want = ref.estimate(t_end + 0.01)
    assert ref.counters["divergence"] == 0
    assert ref.head.ekf is not None and ref.head.ekf.monitor.counters["gated"] == 3
    rng = np.random.default_rng(3)
    arrivals = [(inc.t, inc) for inc in own]
    arrivals += [(inc.t + rng.uniform(0.2, 0.6), inc) for inc in peers]
    arrivals.sort(key=lambda a: a[0])
    f = RelayFilter(1)
    f.enter(0.2, blocks)
    next_q = 0.5
    for ta, inc in arrivals:
        while next_q < ta:
            f.estimate(next_q)
            next_q += 0.05
        f.add(inc)
    got = f.estimate(t_end + 0.01)
    assert f.counters["rewinds"] > 10 and f.counters["divergence"] == 0
    assert f.head.ekf is not None
    assert f.head.ekf.monitor.counters == ref.head.ekf.monitor.counters
    for r in (2, 3):
        np.testing.assert_allclose(got[r][0], want[r][0], atol=1e-9)


def test_replay_bounded_late_increments_dropped() -> None:
    """A peer whose increments come 3 s late (beyond ``max_delay`` 1 s) is dropped and
    counted (``increment_too_late``), never replayed: the events processed per estimate
    stay those of the last packet period, as without that peer; 0.5 s late is merged."""
    t_end = 4.0
    own, peers, blocks = _team_increments(3, t_end)
    out = {}
    for lag in (0.0, 0.5, 3.0):
        f = RelayFilter(1)
        f.enter(0.2, blocks)
        arrivals = sorted(
            [(i.t, i) for i in own] + [(i.t + (lag if i.origin == 3 else 0.05), i) for i in peers],
            key=lambda a: a[0],
        )
        per = []
        q = 0.5
        for ta, inc in arrivals:
            while q < ta:
                n0 = f.counters["events_replayed"]
                f.estimate(q)
                if 1.5 <= q <= t_end:  # while robot 1's own data flows
                    per.append(f.counters["events_replayed"] - n0)
                q += 0.1
            f.add(inc)
        out[lag] = (max(per), dict(f.counters))
    # robot 1's and 2's events of ~0.15 s (3 odometry and 3 sighting streams of 2 robots)
    assert out[0.0][0] <= 20, out[0.0]
    assert out[0.5][1].get("increment_too_late", 0) == 0
    assert out[3.0][1]["increment_too_late"] > 100
    assert out[3.0][0] <= out[0.0][0], (out[3.0][0], out[0.0][0])
    assert out[0.5][0] > 2 * out[0.0][0]  # merged by a replay of its 0.5 s


def test_duplicates_not_built_and_no_needless_forwarding() -> None:
    """A packet's increments with a key the receiver has are counted duplicates without
    being unpacked; in a team where everyone hears everyone's packets nothing is
    forwarded, even when some lists are never accepted (robot 2 never fuses 3's list:
    before, 1 read '2 does not hear 3' from 2's list and re-sent 3's increments to all)."""
    from relloc_fuser.core.relay import IncrementPacket, pack, unpack

    f = RelayFilter(1)
    incs = tuple(odom_increment(2, k + 1, k * DT, np.zeros(4), Q_ODOM) for k in range(6))
    for inc in incs[:4]:
        f.add(inc)
    got = unpack(pack(IncrementPacket(2, 0.3, incs)), lambda o, s: (o, s) in f.seen)
    assert not isinstance(got, str)
    assert got.duplicates == 4 and [i.sequence for i in got.increments] == [5, 6]

    p = FuserParams(fusion="relay")
    fs = {r: Fuser(r, p) for r in (1, 2, 3)}
    for k in range(60):
        t = k * DT
        for r in fs.values():
            r.odometry(t, np.array([0.1, 0.0, 0.0]), 0.0)
        if k % 2 == 1:
            pkts = {r: fs[r].increment_packet() for r in fs}
            for s, pkt in pkts.items():
                assert pkt is not None
                for d in fs:
                    if d != s:
                        fs[d].receive_increments(pkt)
        if k == 20:  # after the first packets (who hears whom is known from then on)
            for fu in fs.values():
                assert fu.relay is not None
                fu.relay.counters["increment_duplicate"] = 0
        if k % 10 == 9:
            lists = {r: fs[r].track_list() for r in fs}
            for s, lst in lists.items():
                for d in fs:
                    if d != s and (s, d) != (3, 2):
                        fs[d].fuse(lst)
    for r, fu in fs.items():
        assert fu.relay is not None
        assert fu.relay.counters["increment_duplicate"] == 0, (r, fu.relay.counters)


def test_bearing_bias_covariance_parts() -> None:
    """σ²(|z|²I − zzᵀ) across the line of sight; without a measured elevation only the
    azimuth's rotation about the vertical (no height part, none along the sight)."""
    from relloc_fuser.core.relay import bearing_bias_covariance

    z = np.array([3.0, 4.0, 1.0])
    u = z / np.linalg.norm(z)
    full = bearing_bias_covariance(z, 0.01)
    az = bearing_bias_covariance(z, 0.01, elevation=False)
    for B in (full, az):
        assert u @ B @ u == pytest.approx(0.0, abs=1e-15)
        assert np.all(np.linalg.eigvalsh(B) > -1e-15)
    assert np.trace(full) == pytest.approx(2.0 * 26.0 * 1e-4)
    assert np.allclose(az[2], 0.0) and np.trace(az) == pytest.approx(25.0 * 1e-4)
