"""fusion="relay" (issue 16 item 4) on the thesis scenarios, whole fusers (CI beside the relay).

relloc_fuser/test/test_fuser_relay.py checks the relay filter alone on a small
random-walk team; here every robot runs a complete :class:`Fuser` (births,
registration, CI, robots entering the relay filter from their CI estimates)
fed by relloc_sim, against the centralized EKF of §5.2 initialised from the
same fuser estimates (``run_scenario(central_from_fuser=True)``). Criteria:
the Monte Carlo ANEES of robot 1's estimates over R seeded runs, averaged over
t ≥ T_SCORE, inside the two-sided 95 % χ²_{4R}/R band of one instant (the time
average varies less: conservative), and the RMSE within 1.5× the centralized
one (the issue's bound; CI measures 4-260× here, bench/results/accuracy.md).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from relloc_fuser.core.fuser import Fuser
from relloc_fuser.core.params import FuserParams
from relloc_fuser.synthetic import RunResult
from relloc_sim.studies.simrun import Exchange, run_scenario

pytest.importorskip("relloc_sim.core.world")

RELAY = FuserParams(fusion="relay")
T_SCORE = 8.0
MULTI_RATE = {1: 0.5, 2: 1.0, 3: 0.3}


def _runs(scenario: str, exchange: Exchange, seeds: tuple[int, ...], t_end: float) -> list:
    return [
        run_scenario(
            scenario,
            s,
            exchange,
            RELAY,
            t_end=t_end,
            reference=1,
            observers=(1,),
            central_from_fuser=True,
        )
        for s in seeds
    ]


def _check(
    runs: list[RunResult], targets: tuple[int, ...], t_score: float = T_SCORE, ratio: float = 1.5
) -> None:
    """ANEES of 1's estimates in the band; RMSE ≤ ``ratio`` × the same-start centralized EKF."""
    m = len(runs)
    lo, hi = chi2.ppf(0.025, 4 * m) / m, chi2.ppf(0.975, 4 * m) / m
    for i in targets:
        nees = []
        err_d, err_c = [], []
        for r in runs:
            cen = {round(s.t, 3): s for s in r.central_same if s.i == i and s.t >= t_score}
            ss = [s for s in r.samples if s.i == i and round(s.t, 3) in cen]
            assert len(ss) >= 0.9 * len(cen) > 0, (i, len(ss), len(cen))
            nees.append([s.nees for s in ss[:20]])
            err_d += [s.err for s in ss]
            err_c += [cen[round(s.t, 3)].err for s in ss]
        a = float(np.mean(nees))
        assert lo <= a <= hi, (i, a, lo, hi)
        d, c = np.array(err_d), np.array(err_c)
        for cols in (slice(0, 3), slice(3, 4)):
            rd = np.sqrt(np.mean(np.sum(d[:, cols] ** 2, axis=1)))
            rc = np.sqrt(np.mean(np.sum(c[:, cols] ** 2, axis=1)))
            assert rd <= ratio * rc, (i, cols, rd, rc)


def test_relay_multi_rate_consistent_near_centralized() -> None:
    """§5.4.2 multi-rate lists (robot 3 every 3.3 s), increments at 10 Hz."""
    ex = Exchange(rates=MULTI_RATE, start=1.0, increment_rate=10.0)
    runs = _runs("thesis_5_4_2_consistency", ex, (0, 1, 2), 14.0)
    _check(runs, (2, 3))
    for r in runs:
        assert r.fusers[1].relay is not None and set(r.fusers[1].relay.robots) == {2, 3}


def test_relay_hierarchical_two_hop() -> None:
    """§5.4.2's hierarchical chain 3 - 2 - 1 at 0.5 Hz: robot 3's increments reach robot 1
    only through robot 2 (relayed because 1 is not among the peers 3 hears). Robot 1's
    CI fuser does not initialise 3's heading from 2's lists within the run, so 3 never
    enters the relay filter (entry needs it) and stays with CI: consistency only there;
    robot 2 is in the filter without the sightings of 3 the centralized EKF also has."""
    chain = {3: (2,), 2: (1, 3), 1: (2,)}
    ex = Exchange(default_rate=0.5, start=1.0, topology=chain, increment_rate=10.0)
    runs = [
        run_scenario("thesis_5_4_2_consistency", s, ex, RELAY, t_end=14.0, observers=(1,))
        for s in (0, 1, 2)
    ]
    m = len(runs)
    lo, hi = chi2.ppf(0.025, 4 * m) / m, chi2.ppf(0.975, 4 * m) / m
    for i in (2, 3):
        a = np.mean([[s.nees for s in r.samples if s.i == i and s.t >= T_SCORE] for r in runs])
        assert lo <= a <= hi, (i, a, lo, hi)
    for r in runs:
        relay = r.fusers[1].relay
        assert relay is not None and relay.robots == [2]
        from3 = [inc for _, inc in relay.events if inc.origin == 3]
        assert len(from3) > 50  # two-hop delivery: 3's odometry logged at robot 1


def test_relay_dropout() -> None:
    """§5.4.2 multi-rate, 30 % of every list and increment packet lost (for good: the
    relay has no retransmission). The lost measurements cost accuracy against the
    centralized EKF that has them all (measured: heading RMSE 1.66× for robot 2),
    bound 2.5×; consistency is the point."""
    ex = Exchange(rates=MULTI_RATE, start=1.0, loss=0.3, increment_rate=10.0)
    runs = _runs("thesis_5_4_2_consistency", ex, (0, 1, 2), 14.0)
    _check(runs, (2, 3), ratio=2.5)


def test_relay_same_information_over_many_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every robot relays everything it receives (flooding): each increment reaches
    robot 1 directly and again through each peer. Fused once by (origin, sequence),
    the estimates are exactly those without the copies, and consistent."""
    ex = Exchange(rates=MULTI_RATE, start=1.0, increment_rate=10.0)
    plain = _runs("thesis_5_4_2_consistency", ex, (3,), 10.0)[0]
    monkeypatch.setattr(Fuser, "_relay_wanted", lambda self, origin: True)
    flood = _runs("thesis_5_4_2_consistency", ex, (3,), 10.0)[0]
    relay = flood.fusers[1].relay
    assert relay is not None and relay.counters["increment_duplicate"] > 500
    assert sum(flood.bytes_sent.values()) > 1.5 * sum(plain.bytes_sent.values())
    assert len(flood.samples) == len(plain.samples)
    for a, b in zip(flood.samples, plain.samples, strict=True):
        assert (a.t, a.i) == (b.t, b.i)
        np.testing.assert_allclose(a.err, b.err, atol=1e-9)
        np.testing.assert_allclose(a.var, b.var, rtol=1e-6)
    _check([flood], (2, 3), t_score=6.0)
