"""Small, seeded versions of the thesis studies (§5.4.1-§5.4.3, §6.3.1-§6.3.2).

Each drives one fuser per robot from relloc_sim's thesis scenarios (or the
fuser's own kinematic simulation where a measurement gap or a two-robot case
is needed) and asserts numbers that fail when the method breaks.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from relloc_fuser.core.params import FuserParams
from relloc_fuser.synthetic import RobotSpec, Scenario, oscillating, run
from relloc_sim.studies.simrun import Exchange, run_scenario

pytest.importorskip("relloc_sim.core.world")


def _last(samples):
    out = {}
    for s in samples:
        out[(s.l, s.i)] = s
    return out


def test_global_initialization_small() -> None:
    """§5.4.1: stationary chain, 5 m range: every fuser ends with all four others initialized."""
    res = run_scenario(
        "thesis_5_4_1_global_init", 0, Exchange(default_rate=1.0, start=1.5), t_end=7.0
    )
    last = _last(res.samples)
    assert len(last) == 20
    for (l, i), s in last.items():
        assert np.linalg.norm(s.err[:3]) < 0.1, (l, i, s.err)
        assert abs(s.err[3]) < 0.05, (l, i, s.err)

    # hierarchical: L01 (sees only L02) completes later than L02 (sees three)
    def t_all(l: int) -> float:
        ok: dict[float, set[int]] = {}
        for s in res.samples:
            if s.l == l and abs(s.err[3]) < 0.05 and np.linalg.norm(s.err[:2]) < 0.1:
                ok.setdefault(round(s.t, 3), set()).add(s.i)
        return min(t for t, v in ok.items() if len(v) == 4)

    assert t_all(1) > t_all(2) >= 1.5
    # L01 never measured L03-L05 (5 m range), yet tracks them
    assert {3, 4, 5} <= set(res.fusers[1].mixtures)


def test_repeatability_small() -> None:
    """§5.4.3: 6 moving robots, 2 Hz: converges within 4 s, cm-level, consistent, above central."""
    errs, cerrs, nees, var, cvar = [], [], [], [], []
    for seed in (0, 1):
        res = run_scenario(
            "thesis_5_4_3_repeatability",
            seed,
            Exchange(default_rate=2.0, start=0.5),
            t_end=10.0,
            reference=1,
            observers=(1,),
        )
        ss = [s for s in res.samples if s.t >= 4.0]
        assert {s.i for s in ss} == {2, 3, 4, 5, 6}
        errs += [s.err for s in ss]
        nees += [s.nees for s in ss]
        var += [s.var for s in ss]
        cs = [s for s in res.central if s.t >= 4.0]
        cerrs += [s.err for s in cs]
        cvar += [s.var for s in cs]
    E, C = np.array(errs), np.array(cerrs)
    assert np.max(np.abs(E[:, 3])) < 0.05  # every run, every robot converged
    rmse_p = float(np.sqrt(np.mean(np.sum(E[:, :3] ** 2, axis=1))))
    rmse_c = float(np.sqrt(np.mean(np.sum(C[:, :3] ** 2, axis=1))))
    assert rmse_p < 0.03
    assert rmse_c < rmse_p  # the centralized reference is better ...
    assert rmse_p / rmse_c < 10.0  # ... but not by an order of magnitude
    assert np.mean(nees) < chi2.ppf(0.975, 4)  # CI: not overconfident
    # 3σ of the distributed estimates above the centralized filter's (§5.4.2 criterion)
    assert np.all(np.mean(var, axis=0) > np.mean(cvar, axis=0))


def test_centralized_vs_distributed_two_robots() -> None:
    """Two moving robots, 1 Hz exchange: both filters agree; CI is the more cautious."""
    robots = [
        RobotSpec(1, (0.0, 0.0, 0.0, 0.0), oscillating(0.3, 0.3, 12.0)),
        RobotSpec(2, (3.0, 1.0, 0.0, 2.0), oscillating(0.25, 0.25, 9.0)),
    ]
    sc = Scenario(robots, t_end=20.0, broadcast_start=0.5)
    res = run(sc, seed=3, reference=1, record_all=False)
    d = [s for s in res.samples if s.t >= 5.0 and s.i == 2]
    c = [s for s in res.central if s.t >= 5.0 and s.i == 2]
    assert len(d) == len(c) > 20
    Ed, Ec = np.array([s.err for s in d]), np.array([s.err for s in c])
    assert np.sqrt(np.mean(Ed[:, :2] ** 2)) < 0.03
    assert np.sqrt(np.mean(Ec[:, :2] ** 2)) < 0.01
    assert np.max(np.abs(Ed[:, 3])) < 0.05
    assert 1.0 < np.mean([s.nees for s in c]) < 8.0  # the centralized EKF is consistent
    assert np.mean([s.nees for s in d]) < 8.0
    assert np.all(np.array([s.var for s in d]).mean(0) > np.array([s.var for s in c]).mean(0))


def test_consistency_multirate_ci_small() -> None:
    """§5.4.2 multi-rate broadcast (0.5/1/0.3 Hz): CI stays within the χ² band's upper bound."""
    runs = []
    for seed in (0, 1):
        res = run_scenario(
            "thesis_5_4_2_consistency",
            seed,
            Exchange(rates={1: 0.5, 2: 1.0, 3: 0.3}, start=1.0),
            FuserParams(fusion="ci"),
            t_end=25.0,
            observers=(1,),
        )
        runs.append([s for s in res.samples if s.i == 2 and s.t >= 8.0])
    a = np.mean([[s.nees for s in r] for r in runs], axis=0)
    hi = chi2.ppf(0.975, 4 * len(runs)) / len(runs)
    assert np.mean(a) < 4.0
    assert np.mean(a > hi) < 0.1


def test_anonymous_three_robots_small() -> None:
    """§6.3.2 simulation 1: laser-only fusers find each other; P01 learns both from lists."""
    res = run_scenario(
        "thesis_6_3_2_anonymous_3robots", 0, Exchange(default_rate=2.0, start=0.5), t_end=25.0
    )
    last = _last(res.samples)
    for pair in ((1, 2), (2, 1), (1, 3), (2, 3), (3, 1), (3, 2)):
        s = last[pair]
        assert np.linalg.norm(s.err[:2]) < 0.3, (pair, s.err)
    assert np.linalg.norm(last[(1, 2)].err[:2]) < 0.05
    assert abs(last[(1, 2)].err[3]) < 0.05
    # bounded hypotheses
    assert max(len(m) for f in res.fusers.values() for m in f.mixtures.values()) <= 6


@pytest.mark.parametrize("register", [True, False], ids=["register", "no_register"])
def test_navigation_frame_register_gap(register: bool) -> None:
    """§6.3.1: a 10 s gap without relative measurements, robots self-localize (SLAM-like)."""
    robots = [
        RobotSpec(1, (0.0, 0.0, 0.0, 0.0), oscillating(0.3, 0.4, 10.0)),
        RobotSpec(2, (3.0, 1.0, 0.0, 2.0), oscillating(0.3, 0.5, 7.0)),
        RobotSpec(3, (1.0, 4.0, 0.0, -1.0), oscillating(0.25, 0.45, 8.0)),
    ]
    sc = Scenario(
        robots, t_end=26.0, broadcast_start=0.5, gaps=[(14.0, 24.0)], self_pose_sigma=0.02
    )
    res = run(sc, seed=5, nav_register=register)
    gap = [s for s in res.samples if 14.0 < s.t <= 24.0]
    n_expected = 20 * 6
    alive = [s for s in gap if np.linalg.norm(s.err[:2]) < 0.3]
    err = np.median([np.linalg.norm(s.err[:2]) for s in gap])
    if register:
        assert len(alive) == n_expected  # every ordered pair, every sample of the gap
        assert err < 0.05
        assert all(len(f.register) == 2 for f in res.fusers.values())
    else:
        assert len(alive) < n_expected and err > 0.05  # tracks drift and are lost without it


def test_consistency_ici_multirate_and_two_hop_small() -> None:
    """fusion="ici": §5.4.2 multi-rate and §5.4.1's two-hop chain stay under the χ² band's top.

    Multi-rate (0.5/1/0.3 Hz, lists repeated through every peer): the same
    criteria as the CI test above, for both of robot 1's neighbours. Two-hop:
    in the §5.4.1 chain L01 measures only L02, so its tracks of L03-L05 come
    from lists that passed through L02 (and echo L01's own lists).
    """
    runs = []
    for seed in (0, 1):
        res = run_scenario(
            "thesis_5_4_2_consistency",
            seed,
            Exchange(rates={1: 0.5, 2: 1.0, 3: 0.3}, start=1.0),
            FuserParams(fusion="ici"),
            t_end=25.0,
            observers=(1,),
        )
        runs.append(res.samples)
    hi = chi2.ppf(0.975, 4 * len(runs)) / len(runs)
    for i in (2, 3):
        a = np.mean([[s.nees for s in r if s.i == i and s.t >= 8.0] for r in runs], axis=0)
        assert np.mean(a) < 4.0, (i, np.mean(a))
        assert np.mean(a > hi) < 0.1, (i, np.mean(a > hi))
    res = run_scenario(
        "thesis_5_4_1_global_init",
        0,
        Exchange(default_rate=1.0, start=1.5),
        FuserParams(fusion="ici"),
        t_end=8.0,
        observers=(1,),
    )
    hi1 = chi2.ppf(0.975, 4)
    for i in (3, 4, 5):
        ss = [s for s in res.samples if s.i == i and s.t >= 5.0]
        assert ss, i
        assert np.mean([s.nees for s in ss]) < hi1, i
        assert max(abs(s.err[3]) for s in ss) < 0.05, i


def test_consistency_ici_dropout_small() -> None:
    """fusion="ici" with 30 % of list deliveries lost (§5.4.3 team, 2 Hz): under the χ² top."""
    res = run_scenario(
        "thesis_5_4_3_repeatability",
        0,
        Exchange(default_rate=2.0, start=0.5, loss=0.3),
        FuserParams(fusion="ici"),
        t_end=10.0,
        reference=1,
        observers=(1,),
    )
    hi = chi2.ppf(0.975, 4)
    for i in (2, 3, 4, 5, 6):
        ss = [s for s in res.samples if s.i == i and s.t >= 5.0]
        assert ss, i
        assert np.mean([s.nees for s in ss]) < hi, i
        assert max(abs(s.err[3]) for s in ss) < 0.05, i


@pytest.mark.parametrize("seed", [3, 14])
def test_registration_never_copies_an_unknown_heading(seed: int) -> None:
    """§5.3.5 at start-up (demo scenario, 1 Hz lists): a track's heading is set only from a
    known one. Seeds 3 and 14 once had fuser 1 copy robot 3's random birth heading of robot 2
    over its own half-converged track: 1 → 2 locked 104° / 135° off at σ 0.3° from t = 1.6 s."""
    res = run_scenario(
        "demo_3robots", seed, Exchange(default_rate=1.0), t_end=4.0, record_every=0.05
    )
    init = [s for s in res.samples if s.initialized]
    assert {(s.l, s.i) for s in init} >= {(1, 2), (2, 1)}
    for s in init:
        # a heading that says it is known is within 5σ (and 5° for the linearisation)
        bound = 5.0 * np.sqrt(s.var[3]) + np.radians(5.0)
        assert abs(s.err[3]) < bound, (s.t, s.l, s.i, np.degrees(s.err[3]))
