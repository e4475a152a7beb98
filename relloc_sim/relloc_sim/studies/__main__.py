"""Thesis studies of the fuser: ``python -m relloc_sim.studies <name> [--quick]``.

Names: ``global_init`` (§5.4.1), ``consistency`` (§5.4.2), ``repeatability``
(§5.4.3, Table 5.1), ``anonymous`` (§6.3.2), ``nav_register`` (§6.3.1,
simulated), ``cost`` (CPU time vs team size, bytes/s), ``mrclam`` (UTIAS dataset 6,
real data; needs ../shared/data/mrclam or $RELLOC_MRCLAM), ``all``.
Each writes ``bench/results/fuser_<name>.json`` and ``.md`` (under
$RELLOC_ROOT, else the working directory), with the thesis' figures beside ours.
Every run is seeded (seed = run index); ``--quick`` runs fewer and shorter
Monte Carlo runs (used by the tests).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from relloc_fuser.core.params import FuserParams
from relloc_fuser.synthetic import Sample
from relloc_sim.studies.simrun import Exchange, run_scenario

MM, DEG = 1000.0, 180.0 / math.pi
AXES = ("x", "y", "z", "theta")


def out_dir() -> Path:
    root = Path(os.environ.get("RELLOC_ROOT", "."))
    d = root / "bench" / "results"
    d.mkdir(parents=True, exist_ok=True)
    return d


def write(name: str, data: dict[str, Any], md: str) -> Path:
    d = out_dir()
    (d / f"fuser_{name}.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    (d / f"fuser_{name}.md").write_text(md)
    return d / f"fuser_{name}.json"


def _scale(v: np.ndarray) -> list[float]:
    return [float(v[0] * MM), float(v[1] * MM), float(v[2] * MM), float(v[3] * DEG)]


def pair_stats(samples: list[Sample], t_from: float = 0.0) -> dict[tuple[int, int], dict[str, Any]]:
    """Per (observer, target): RMSE and mean 3σ per axis (mm, mm, mm, deg), ANEES."""
    by: dict[tuple[int, int], list[Sample]] = {}
    for s in samples:
        if s.t >= t_from:
            by.setdefault((s.l, s.i), []).append(s)
    out = {}
    for k, ss in by.items():
        E = np.array([s.err for s in ss])
        V = np.array([s.var for s in ss])
        nees = np.array([s.nees for s in ss])
        out[k] = {
            "rmse": _scale(np.sqrt(np.mean(E**2, axis=0))),
            "three_sigma": _scale(3.0 * np.sqrt(np.mean(V, axis=0))),
            "anees": float(np.mean(nees[np.isfinite(nees)])) if np.any(np.isfinite(nees)) else None,
            "n": len(ss),
        }
    return out


def mc_nees(
    runs: list[list[Sample]], l: int, i: int, t_from: float, dof: int = 4
) -> dict[str, Any]:
    """Monte Carlo NEES of (l, i): mean over runs per time, its χ² 95 % band, share inside/above."""
    series: dict[float, list[float]] = {}
    for ss in runs:
        for s in ss:
            if s.l == l and s.i == i and s.t >= t_from and math.isfinite(s.nees):
                series.setdefault(round(s.t, 3), []).append(s.nees)
    ts = sorted(t for t, v in series.items() if len(v) == len(runs))
    if not ts:
        return {"anees": None}
    m = len(runs)
    lo, hi = chi2.ppf(0.025, dof * m) / m, chi2.ppf(0.975, dof * m) / m
    a = np.array([np.mean(series[t]) for t in ts])
    return {
        "anees": float(np.mean(a)),
        "band_95": [float(lo), float(hi)],
        "share_inside": float(np.mean((a >= lo) & (a <= hi))),
        "share_above": float(np.mean(a > hi)),
        "share_below": float(np.mean(a < lo)),
        "runs": m,
    }


def _hdr(cols: list[str]) -> str:
    """A markdown table header with its separator row."""
    return "| " + " | ".join(cols) + " |\n" + "|" + "---|" * len(cols)


def _pool_map(fn: Callable[[Any], Any], seeds: list[Any], workers: int) -> list[Any]:
    if workers <= 1 or len(seeds) == 1:
        return [fn(s) for s in seeds]
    with ProcessPoolExecutor(max_workers=workers) as ex:
        return list(ex.map(fn, seeds))


# ----------------------------------------------------------------------------
# §5.4.1 global initialization
# ----------------------------------------------------------------------------


def _global_init_run(seed: int, t_end: float) -> dict[str, Any]:
    res = run_scenario(
        "thesis_5_4_1_global_init", seed, Exchange(default_rate=1.0, start=1.5), t_end=t_end
    )
    ids = sorted(res.fusers)
    first_all: dict[int, float | None] = {}
    for l in ids:
        init_t: dict[float, set[int]] = {}
        for s in res.samples:
            if (
                s.l == l
                and s.initialized
                and abs(s.err[3]) < 0.05
                and np.linalg.norm(s.err[:2]) < 0.1
            ):
                init_t.setdefault(round(s.t, 3), set()).add(s.i)
        done = [t for t, v in sorted(init_t.items()) if len(v) == len(ids) - 1]
        first_all[l] = done[0] if done else None
    final = {}
    for l, f in res.fusers.items():
        est = f.estimates()
        final[l] = {i: bool(e.heading_initialized) for i, e in est.items()}
    last = {}
    for s in res.samples:
        last[(s.l, s.i)] = s
    worst_p = max(float(np.linalg.norm(s.err[:3])) for s in last.values())
    worst_th = max(abs(float(s.err[3])) for s in last.values())
    # "initialized" as the thesis uses it: a track of every other robot whose heading was
    # registered (error < 0.05 rad, position < 0.1 m); the P_θθ < 0.003 rad² flag is
    # reported separately (4-hop chains sit at the threshold, see the .md)
    ok = len(last) == len(ids) * (len(ids) - 1) and worst_p < 0.1 and worst_th < 0.05
    flags = [b for v in final.values() for b in v.values()]
    return {
        "seed": seed,
        "all_initialized": ok,
        "share_flag_heading_var_below_0p003": float(np.mean(flags)) if flags else 0.0,
        "final_heading_var_max": max(
            float(e.P[3, 3]) for f in res.fusers.values() for e in f.estimates().values()
        ),
        "time_all_initialized_s": {str(k): v for k, v in first_all.items()},
        "worst_final_position_error_m": worst_p,
        "worst_final_heading_error_rad": worst_th,
    }


def study_global_init(quick: bool, workers: int) -> dict[str, Any]:
    seeds = [0] if quick else list(range(10))
    t_end = 8.0 if quick else 20.0
    runs = _pool_map(lambda s: _global_init_run(s, t_end), seeds, 1)
    data = {
        "study": "thesis §5.4.1 global initialization (relloc_sim thesis_5_4_1_global_init)",
        "setup": "5 stationary UGVs, 5 m range, 1 Hz broadcast from 1.5 s, "
        "σ_r 0.01 m, σ_α 0.002 rad, P_D 0.9",
        "runs": runs,
        "all_runs_all_initialized": all(r["all_initialized"] for r in runs),
        "thesis": "every fuser ends with initialized tracks of the four others, hierarchically "
        "(Fig. 5.4: L01 initializes L02 at 1.5 s, unseen robots at later exchanges)",
    }
    lines = [
        "# Fuser — §5.4.1 global initialization\n",
        f"{len(runs)} seeded runs of {t_end:.0f} s. Thesis: all fusers initialize all four "
        "others hierarchically (qualitative, Fig. 5.4).\n",
        _hdr(
            [
                "seed",
                "all initialized",
                "time all 4 initialized per fuser [s] (1..5)",
                "worst final pos err [m]",
                "worst heading err [rad]",
            ]
        ),
    ]
    for r in runs:
        ts = ", ".join(
            "-" if v is None else f"{v:.1f}" for v in r["time_all_initialized_s"].values()
        )
        lines.append(
            f"| {r['seed']} | {r['all_initialized']} | {ts} | "
            f"{r['worst_final_position_error_m']:.3f} | {r['worst_final_heading_error_rad']:.4f} |"
        )
    write("global_init", data, "\n".join(lines) + "\n")
    return data


# ----------------------------------------------------------------------------
# §5.4.2 consistency
# ----------------------------------------------------------------------------


def _consistency_run(args: tuple[int, str, str, float]) -> tuple[list[Sample], list[Sample]]:
    seed, case, fusion, t_end = args
    if case == "hierarchical":
        ex = Exchange(default_rate=0.5, start=1.0, topology={3: (2,), 2: (1,), 1: ()})
    else:
        ex = Exchange(rates={1: 0.5, 2: 1.0, 3: 0.3}, start=1.0)
    res = run_scenario(
        "thesis_5_4_2_consistency",
        seed,
        ex,
        FuserParams(fusion=fusion),
        t_end=t_end,
        reference=1,
        observers=(1,),
    )
    return res.samples, res.central


def _consistency_job(a: tuple[int, str, str, float]) -> tuple[list[Sample], list[Sample]]:
    return _consistency_run(a)


def study_consistency(quick: bool, workers: int) -> dict[str, Any]:
    n = 3 if quick else 10
    t_end = 30.0 if quick else 60.0
    t_from = 5.0
    out: dict[str, Any] = {
        "study": "thesis §5.4.2 consistency (relloc_sim thesis_5_4_2_consistency)",
        "setup": f"{n} seeded runs × {t_end:.0f} s, observer L01; hierarchical: 3→2→1 at 0.5 Hz; "
        "multi-rate: broadcast 0.5/1/0.3 Hz",
        "thesis": "CI consistent in both cases (3σ above the centralized filter's); SD consistent "
        "hierarchically, inconsistent in the multi-rate case (Fig. 5.5-5.6)",
        "cases": {},
    }
    lines = [
        "# Fuser — §5.4.2 consistency\n",
        out["setup"] + ". NEES of the 4-D pose (x, y, z, θ) of L01's most likely track; "
        "band = 95 % χ² interval of the Monte Carlo mean.\n",
        _hdr(
            [
                "case",
                "method",
                "target",
                "ANEES",
                "share inside / above band",
                "RMSE x,y,z [mm], θ [deg]",
                "mean 3σ x,y,z [mm], θ [deg]",
                "3σ / centralized 3σ (min over axes)",
            ]
        ),
    ]
    for case in ("hierarchical", "multi_rate"):
        central_runs: list[list[Sample]] | None = None
        for fusion in ("ci", "sd"):
            jobs = [(s, case, fusion, t_end) for s in range(n)]
            res = _pool_map(_consistency_job, jobs, workers)
            runs = [r[0] for r in res]
            if central_runs is None:
                central_runs = [r[1] for r in res]
            entry: dict[str, Any] = {}
            for tgt in (2, 3):
                nees = mc_nees(runs, 1, tgt, t_from)
                st = pair_stats([s for r in runs for s in r], t_from).get((1, tgt), {})
                cst = pair_stats([s for r in central_runs for s in r], t_from).get((1, tgt), {})
                ratio = None
                if st and cst:
                    ratio = float(min(a / b for a, b in zip(st["three_sigma"], cst["three_sigma"])))
                entry[str(tgt)] = {
                    "nees": nees,
                    "stats": st,
                    "central": cst,
                    "three_sigma_ratio_min": ratio,
                }
                lines.append(
                    f"| {case} | {fusion.upper()} | L0{tgt} | "
                    f"{nees.get('anees', float('nan')):.2f} | "
                    f"{nees.get('share_inside', 0):.2f} / {nees.get('share_above', 0):.2f} | "
                    + ", ".join(f"{v:.1f}" for v in st.get("rmse", []))
                    + " | "
                    + ", ".join(f"{v:.1f}" for v in st.get("three_sigma", []))
                    + f" | {ratio if ratio is None else round(ratio, 2)} |"
                )
            out["cases"].setdefault(case, {})[fusion] = entry
        assert central_runs is not None
        cen = {}
        for tgt in (2, 3):
            cen[str(tgt)] = {
                "nees": mc_nees(central_runs, 1, tgt, t_from),
                "stats": pair_stats([s for r in central_runs for s in r], t_from)[(1, tgt)],
            }
            c = cen[str(tgt)]
            lines.append(
                f"| {case} | centralized | L0{tgt} | {c['nees']['anees']:.2f} | "
                f"{c['nees']['share_inside']:.2f} / {c['nees']['share_above']:.2f} | "
                + ", ".join(f"{v:.1f}" for v in c["stats"]["rmse"])
                + " | "
                + ", ".join(f"{v:.1f}" for v in c["stats"]["three_sigma"])
                + " | 1 |"
            )
        out["cases"][case]["centralized"] = cen
    write("consistency", out, "\n".join(lines) + "\n")
    return out


# ----------------------------------------------------------------------------
# §5.4.3 repeatability, Table 5.1
# ----------------------------------------------------------------------------

TABLE_5_1 = {  # thesis Table 5.1: RMSE and 3σ, x/y/z [mm], θ [deg]
    2: {"rmse": [0.79, 0.38, 0.0011, 0.013], "three_sigma": [139.5, 166.4, 96.4, 8.8]},
    3: {"rmse": [1.20, 0.54, 0.0026, 0.010], "three_sigma": [146.3, 158.9, 97.6, 5.8]},
    4: {"rmse": [1.05, 1.04, 0.0030, 0.009], "three_sigma": [166.8, 140.8, 97.7, 5.5]},
    5: {"rmse": [0.59, 1.15, 0.0023, 0.013], "three_sigma": [135.3, 166.0, 97.4, 6.0]},
    6: {"rmse": [0.33, 0.75, 0.0010, 0.021], "three_sigma": [145.5, 160.9, 96.3, 9.1]},
}


def _repeat_job(a: tuple[int, float]) -> tuple[list[Sample], list[Sample], bool, float, float]:
    seed, t_end = a
    res = run_scenario(
        "thesis_5_4_3_repeatability",
        seed,
        Exchange(default_rate=2.0, start=0.5),
        t_end=t_end,
        reference=1,
        observers=(1,),
    )
    last: dict[int, Sample] = {}
    for s in res.samples:
        last[s.i] = s
    # per robot: converged from the first sample after which the heading error stays
    # below 0.05 rad and the position error below 0.1 m (thesis: "after convergence")
    t_conv: dict[int, float] = {}
    for i in last:
        ss = [s for s in res.samples if s.i == i]
        bad = [s.t for s in ss if abs(s.err[3]) >= 0.05 or np.linalg.norm(s.err[:3]) >= 0.1]
        t_conv[i] = bad[-1] + 1e-6 if bad else 0.0
    res.samples = [s for s in res.samples if s.t > t_conv.get(s.i, math.inf)]
    t_all = max(t_conv.values()) if t_conv else math.inf
    res.samples.append(Sample(-1.0, 0, 0, np.zeros(4), np.zeros(4), t_all, False))
    conv = len(last) == 5 and all(
        s.initialized and np.linalg.norm(s.err[:3]) < 0.1 and abs(s.err[3]) < 0.05
        for s in last.values()
    )
    return res.samples, res.central, conv, res.cpu_fuser, res.cpu_central


def study_repeatability(quick: bool, workers: int) -> dict[str, Any]:
    n = 4 if quick else 50
    t_end = 15.0 if quick else 30.0
    t_from = 2.0
    res = _pool_map(_repeat_job, [(s, t_end) for s in range(n)], workers)
    t_convs = [s.nees for r in res for s in r[0] if s.t < 0]  # marker sample: max t_conv
    for r in res:
        r[0][:] = [s for s in r[0] if s.t >= 0]
    dist = [s for r in res for s in r[0]]
    cen = [s for r in res for s in r[1]]
    sd = pair_stats(dist, t_from)
    sc = pair_stats(cen, t_from)
    rows = {}
    lines = [
        "# Fuser — §5.4.3 repeatability (Table 5.1)\n",
        f"{n} seeded Monte Carlo runs × {t_end:.0f} s of relloc_sim thesis_5_4_3_repeatability "
        f"(6 robots, 2 Hz broadcast), fuser L01, statistics of each robot after its "
        f"convergence (heading error < 0.05 rad and position error < 0.1 m from then on; "
        f"per-run convergence of all five: median {np.median(t_convs):.1f} s, "
        f"max {np.max(t_convs):.1f} s; centralized after {t_from:.0f} s). "
        f"Converged runs: {sum(r[2] for r in res)}/{n}.\n",
        "RMSE / mean 3σ: x, y, z [mm], θ [deg].\n",
        _hdr(
            [
                "robot",
                "ours RMSE",
                "thesis RMSE",
                "ours 3σ",
                "thesis 3σ",
                "centralized RMSE",
                "distributed/centralized RMSE (pos, θ)",
                "ANEES (4-D)",
            ]
        ),
    ]
    for i in range(2, 7):
        d, c = sd[(1, i)], sc[(1, i)]
        rp = math.sqrt(sum(v * v for v in d["rmse"][:3])) / math.sqrt(
            sum(v * v for v in c["rmse"][:3])
        )
        rt = d["rmse"][3] / c["rmse"][3]
        nees = mc_nees([r[0] for r in res], 1, i, t_from)
        rows[str(i)] = {
            "distributed": d,
            "centralized": c,
            "ratio_position": rp,
            "ratio_heading": rt,
            "thesis": TABLE_5_1[i],
            "nees": nees,
        }
        f = lambda v: ", ".join(f"{x:.2f}" for x in v)  # noqa: E731
        lines.append(
            f"| L0{i} | {f(d['rmse'])} | {f(TABLE_5_1[i]['rmse'])} | {f(d['three_sigma'])} | "
            f"{f(TABLE_5_1[i]['three_sigma'])} | {f(c['rmse'])} | {rp:.2f}, {rt:.2f} | "
            f"{nees['anees']:.2f} |"
        )
    lines.append(
        "\nThe thesis' RMSE column (sub-millimetre, far below its own 3σ and below the sensor "
        "noise) reads as the error of the Monte Carlo *mean* estimate, not a per-run RMSE; ours "
        "is the per-run RMSE pooled over runs and time.\n"
    )
    data = {
        "study": "thesis §5.4.3 repeatability",
        "runs": n,
        "t_end": t_end,
        "converged_runs": int(sum(r[2] for r in res)),
        "convergence_time_all_robots_s": {
            "median": float(np.median(t_convs)),
            "max": float(np.max(t_convs)),
        },
        "robots": rows,
        "cpu_s_per_run_fusers_total": float(np.mean([r[3] for r in res])),
        "cpu_s_per_run_centralized": float(np.mean([r[4] for r in res])),
    }
    # error of the Monte Carlo mean (the thesis' likely reading of "RMSE")
    mean_err: dict[str, list[float]] = {}
    for i in range(2, 7):
        per_t: dict[float, list[np.ndarray]] = {}
        for s in dist:
            if s.i == i and s.t >= t_from:
                per_t.setdefault(round(s.t, 3), []).append(s.err)
        M = np.array([np.mean(v, axis=0) for v in per_t.values() if len(v) == n])
        mean_err[str(i)] = _scale(np.sqrt(np.mean(M**2, axis=0)))
    data["rms_of_mc_mean_error"] = mean_err
    lines.append("| robot | RMS of the Monte Carlo mean error x, y, z [mm], θ [deg] |\n|---|---|")
    for rid, v in mean_err.items():
        lines.append(f"| L0{rid} | " + ", ".join(f"{x:.2f}" for x in v) + " |")
    write("repeatability", data, "\n".join(lines) + "\n")
    return data


# ----------------------------------------------------------------------------
# §6.3.2 anonymous measurements
# ----------------------------------------------------------------------------


def _anon_job(a: tuple[str, int, float, bool]) -> dict[str, Any]:
    name, seed, t_end, combine = a
    res = run_scenario(
        name, seed, Exchange(default_rate=2.0, start=0.5), t_end=t_end, range_with_scan=combine
    )
    last: dict[tuple[int, int], Sample] = {}
    for s in res.samples:
        last[(s.l, s.i)] = s
    ids = sorted(res.fusers)
    correct = {}
    for l in ids:
        for i in ids:
            if i == l:
                continue
            fin = last.get((l, i))
            correct[f"{l}-{i}"] = bool(
                fin is not None and np.linalg.norm(fin.err[:2]) < 0.3 and abs(fin.err[3]) < 0.2
            )
    st = pair_stats(res.samples, t_end / 2)
    comps = float(
        np.mean([len(m) for f in res.fusers.values() for m in f.mixtures.values()] or [0])
    )
    pos = [math.hypot(v["rmse"][0], v["rmse"][1]) for v in st.values()]
    th = [v["rmse"][3] for v in st.values()]
    return {
        "seed": seed,
        "correct": correct,
        "share_correct": float(np.mean(list(correct.values()))),
        "rmse_xy_mm_median": float(np.median(pos)) if pos else None,
        "rmse_theta_deg_median": float(np.median(th)) if th else None,
        "mean_components_per_robot_end": comps,
    }


def study_anonymous(quick: bool, workers: int) -> dict[str, Any]:
    t3 = 30.0 if quick else 60.0
    n5 = 2 if quick else 25
    t5 = 30.0 if quick else 60.0
    r3 = _pool_map(
        _anon_job,
        [("thesis_6_3_2_anonymous_3robots", s, t3, False) for s in range(1 if quick else 5)],
        workers,
    )
    r5 = _pool_map(
        _anon_job, [("thesis_6_3_2_anonymous_5robots", s, t5, True) for s in range(n5)], workers
    )
    data = {
        "study": "thesis §6.3.2 anonymous measurements",
        "thesis": "converges to the correct hypothesis for every robot "
        "(Fig. 6.10-6.13; qualitative)",
        "three_robots": r3,
        "five_robots": r5,
        "three_robots_share_correct": float(np.mean([r["share_correct"] for r in r3])),
        "five_robots_share_correct": float(np.mean([r["share_correct"] for r in r5])),
    }
    lines = [
        "# Fuser — §6.3.2 anonymous measurements\n",
        "3 robots: L01, L02 with anonymous 270° laser scans (P_D 0.9, 0.5 clutter/scan), P01 no "
        "relative sensing; 2 Hz exchange. 5 robots: identified ranges combined with anonymous 360° "
        "scans (1 clutter/scan) into candidate positions per ranged robot. 'correct' = most likely "
        "track within 0.3 m and 0.2 rad at the end; RMSE over the second half.\n",
        _hdr(
            [
                "study",
                "runs × s",
                "share of (fuser, robot) pairs correct",
                "median RMSE xy [mm]",
                "median RMSE θ [deg]",
                "components/robot at end",
            ]
        ),
    ]
    for lab, rr, t in (("3 robots", r3, t3), ("5 robots", r5, t5)):
        lines.append(
            f"| {lab} | {len(rr)} × {t:.0f} | {np.mean([r['share_correct'] for r in rr]):.3f} | "
            f"{np.median([r['rmse_xy_mm_median'] for r in rr]):.1f} | "
            f"{np.median([r['rmse_theta_deg_median'] for r in rr]):.2f} | "
            f"{np.mean([r['mean_components_per_robot_end'] for r in rr]):.2f} |"
        )
    write("anonymous", data, "\n".join(lines) + "\n")
    return data


# ----------------------------------------------------------------------------
# §6.3.1 navigation frame register (simulated)
# ----------------------------------------------------------------------------


def _nav_job(a: tuple[int, float, bool, float | None]) -> dict[str, Any]:
    seed, t_end, register, sigma = a
    gaps = ((15.0, 25.0), (35.0, 45.0))
    res = run_scenario(
        "thesis_5_4_2_consistency",
        seed,
        Exchange(default_rate=1.0, start=1.0),
        t_end=t_end,
        nav_register=register,
        gaps=gaps,
        self_pose_sigma=sigma,
        observers=(1, 2, 3),
        record_every=0.5,
    )
    alive, total = 0, 0
    errs = []
    for l in (1, 2, 3):
        for i in (1, 2, 3):
            if i == l:
                continue
            for a_, b_ in gaps:
                ts = np.arange(a_ + 0.5, b_ + 1e-9, 0.5)
                got = {
                    round(s.t, 3): s
                    for s in res.samples
                    if s.l == l and s.i == i and a_ < s.t <= b_
                }
                for t in ts:
                    total += 1
                    s = got.get(round(float(t), 3))
                    if s is not None and np.linalg.norm(s.err[:2]) < 0.3:
                        alive += 1
                    if s is not None:
                        errs.append(float(np.linalg.norm(s.err[:2])))
    return {
        "seed": seed,
        "survival": alive / max(total, 1),
        "median_gap_error_m": float(np.median(errs)) if errs else None,
    }


def study_nav_register(quick: bool, workers: int) -> dict[str, Any]:
    n = 2 if quick else 5
    t_end = 50.0
    cases = {
        "register_slam": (True, 0.02),
        "no_register_slam": (False, 0.02),
        "register_odometry_only": (True, None),
    }
    out: dict[str, Any] = {
        "study": "thesis §6.3.1 navigation frame register (simulated: UTIAS not used)",
        "setup": "relloc_sim thesis_5_4_2_consistency (3 moving robots), relative measurements "
        "removed in [15, 25) s and [35, 45) s; 'slam': every robot gets a self-pose in its "
        "navigation frame with σ 0.02 m / 0.004 rad at 10 Hz; survival = share of gap samples "
        "with a track within 0.3 m (all ordered pairs)",
        "thesis": "with the register tracks survive the 10 s gaps; "
        "without it they do not (Fig. 6.9)",
        "cases": {},
    }
    lines = [
        "# Fuser — §6.3.1 navigation frame register\n",
        out["setup"] + ".\n",
        _hdr(
            [
                "case",
                "runs",
                "survival during gaps",
                "median position error in gaps [m]",
            ]
        ),
    ]
    for name, (reg, sig) in cases.items():
        rr = _pool_map(_nav_job, [(s, t_end, reg, sig) for s in range(n)], workers)
        surv = float(np.mean([r["survival"] for r in rr]))
        med = [r["median_gap_error_m"] for r in rr if r["median_gap_error_m"] is not None]
        out["cases"][name] = {"runs": rr, "survival": surv}
        lines.append(
            f"| {name} | {n} | {surv:.3f} | {np.median(med) if med else float('nan'):.3f} |"
        )
    write("nav_register", out, "\n".join(lines) + "\n")
    return out


# ----------------------------------------------------------------------------
# cost vs number of robots
# ----------------------------------------------------------------------------


def _team(n: int) -> dict[int, np.ndarray]:
    rng = np.random.default_rng(n)
    return {
        r: np.array([*rng.uniform(-10, 10, 2), 0.0, rng.uniform(-math.pi, math.pi)])
        for r in range(1, n + 1)
    }


def _rel(gl: np.ndarray, gi: np.ndarray) -> np.ndarray:
    from relloc_filters.geometry import rot_z, wrap_angle

    x = np.zeros(8)
    x[:3] = rot_z(gl[3]).T @ (gi[:3] - gl[:3])
    x[3] = wrap_angle(gi[3] - gl[3])
    x[4] = 0.3
    return x


def study_cost(quick: bool, workers: int) -> dict[str, Any]:
    from relloc_fuser.core.centralized import CentralizedEKF
    from relloc_fuser.core.fuser import Fuser, Measurement
    from relloc_fuser.core.tracks import Track

    sizes = [5, 10, 20] if quick else [5, 10, 20, 30, 50]
    reps = 3 if quick else 10
    rows = []
    P0 = np.diag([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-5])
    R = np.eye(3) * 1e-4
    for n in sizes:
        g = _team(n)
        fusers = {}
        for l in (1, 2):
            f = Fuser(l, seed=l, nav_register=False)
            f.advance(0.0)
            for i in g:
                if i != l:
                    f.mixtures[i] = [Track(i, _rel(g[l], g[i]), P0.copy(), 1.0)]
            fusers[l] = f
        f1, f2 = fusers[1], fusers[2]
        meas = [Measurement(i, _rel(g[1], g[i])[:3], R) for i in g if i != 1]
        t = 0.0
        tp = tc = tf = 0.0
        for _ in range(reps):
            t += 0.05
            c0 = time.perf_counter()
            f1.odometry(t, np.array([0.3, 0, 0]), 0.0)
            tp += time.perf_counter() - c0
            c0 = time.perf_counter()
            f1.correct(t, meas)
            tc += time.perf_counter() - c0
            f2.advance(t)
            lst = f2.track_list()
            c0 = time.perf_counter()
            f1.fuse(lst)
            tf += time.perf_counter() - c0
        x0 = {i: _rel(g[1], g[i])[:4] for i in g if i != 1}
        ce = CentralizedEKF(1, sorted(g), x0, np.eye(4) * 1e-4)
        ce.predict(0.0)
        ct_p = ct_c = 0.0
        for k in range(reps):
            c0 = time.perf_counter()
            ce.predict(0.05 * (k + 1))
            ct_p += time.perf_counter() - c0
            c0 = time.perf_counter()
            for i in g:
                if i != 1:
                    ce.correct(1, i, _rel(g[1], g[i])[:3], R)
            ct_c += time.perf_counter() - c0
        lst_bytes = f1.track_list().wire_bytes()
        # one second of operation: 20 Hz odometry, 10 Hz scans of all neighbours, lists from all
        # n-1 peers at 1 Hz (fuser); centralized: 20 Hz predictions, 10 Hz corrections of the
        # measurements of all n robots of all their neighbours.
        fuser_s = 20 * tp / reps + 10 * tc / reps + (n - 1) * tf / reps
        central_s = 20 * ct_p / reps + 10 * n * ct_c / reps
        rows.append(
            {
                "robots": n,
                "fuser_predict_ms": 1e3 * tp / reps,
                "fuser_correct_all_ms": 1e3 * tc / reps,
                "fuser_fuse_one_list_ms": 1e3 * tf / reps,
                "fuser_cpu_per_s": fuser_s,
                "central_predict_ms": 1e3 * ct_p / reps,
                "central_correct_one_robot_scan_ms": 1e3 * ct_c / reps,
                "central_cpu_per_s": central_s,
                "bytes_per_list": lst_bytes,
                "bytes_per_s_per_robot_at_1Hz": lst_bytes,
            }
        )
    data = {
        "study": "cost vs number of robots (synthetic team, one component per robot)",
        "rows": rows,
        "thesis": "fuser scales linearly with the number of robots; centralized EKF does not",
    }
    lines = [
        "# Fuser — cost vs number of robots\n",
        "Per-cycle CPU [ms] of one fuser (prediction of all tracks, correction with a scan of "
        "all neighbours, fusion of one peer list) and of the centralized EKF (one prediction, "
        "one robot's scan). 'per s': 20 Hz odometry, 10 Hz scans, 1 Hz lists from every peer "
        "(fuser) / scans of all robots (centralized). Bytes per list = CDR size of "
        "relloc_msgs/TrackList; at 1 Hz that is the bytes/s each robot puts on /relloc/tracks.\n",
        _hdr(
            [
                "robots",
                "fuser predict",
                "fuser correct",
                "fuser fuse 1 list",
                "fuser CPU s/s",
                "central predict",
                "central correct (1 scan)",
                "central CPU s/s",
                "bytes/s per robot",
            ]
        ),
    ]
    for r in rows:
        lines.append(
            f"| {r['robots']} | {r['fuser_predict_ms']:.2f} | {r['fuser_correct_all_ms']:.2f} | "
            f"{r['fuser_fuse_one_list_ms']:.2f} | {r['fuser_cpu_per_s']:.3f} | "
            f"{r['central_predict_ms']:.2f} | {r['central_correct_one_robot_scan_ms']:.2f} | "
            f"{r['central_cpu_per_s']:.3f} | {r['bytes_per_s_per_robot_at_1Hz']} |"
        )
    write("cost", data, "\n".join(lines) + "\n")
    return data


def study_mrclam(quick: bool, workers: int) -> dict[str, Any]:
    from relloc_sim.studies.mrclam import DEFAULT_DIR, run_mrclam

    base = Path(os.environ.get("RELLOC_MRCLAM", str(DEFAULT_DIR)))
    d = base / "MRCLAM_Dataset6"
    if not d.is_dir():
        print(f"mrclam: {d} not found (set RELLOC_MRCLAM); skipped", file=sys.stderr)
        return {}
    out = run_mrclam(d, t_max=200.0 if quick else None)
    f, c, cov = out["fuser"], out["centralized"], out["track_coverage"]
    lines = [
        "# Fuser — UTIAS MRCLAM dataset 6 (real data)\n",
        f"{out['duration_s']:.0f} s, 5 robots, robot-robot camera range/bearing and odometry only, "
        "every robot a fuser exchanging at 1 Hz; centralized EKF per reference robot "
        "(initialized at Vicon). Noise from the data: "
        + ", ".join(f"{k} = {v:.3g}" for k, v in out["noise_figures"].items())
        + ". RMSE at 1 Hz after 30 s; coverage = share of samples with a track.\n",
        _hdr(
            [
                "pair l-i",
                "fuser RMSE pos [m]",
                "fuser RMSE θ [rad]",
                "coverage",
                "centralized RMSE pos [m]",
                "centralized RMSE θ [rad]",
            ]
        ),
    ]
    for k in sorted(cov):
        fr, cr = f.get(k), c.get(k)
        lines.append(
            f"| {k} | {fr['rmse_position_m'] if fr else float('nan'):.3f} | "
            f"{fr['rmse_heading_rad'] if fr else float('nan'):.3f} | {cov[k]:.2f} | "
            f"{cr['rmse_position_m'] if cr else float('nan'):.3f} | "
            f"{cr['rmse_heading_rad'] if cr else float('nan'):.3f} |"
        )
    fp = [v["rmse_position_m"] for v in f.values()]
    cp = [v["rmse_position_m"] for v in c.values()]
    lines.append(
        f"\nMedian over pairs: fuser {np.median(fp):.3f} m / "
        f"{np.median([v['rmse_heading_rad'] for v in f.values()]):.3f} rad "
        f"(coverage {np.mean(list(cov.values())):.2f}); centralized {np.median(cp):.3f} m / "
        f"{np.median([v['rmse_heading_rad'] for v in c.values()]):.3f} rad. CoLo's published "
        "figures (LS-Cen, LS-CI, LS-BDA, GS-CI, GS-SCI) were not available offline to put "
        "beside these; they estimate absolute poses, compare relative errors with care.\n"
    )
    write("mrclam", out, "\n".join(lines) + "\n")
    return out


STUDIES: dict[str, Callable[[bool, int], dict[str, Any]]] = {
    "global_init": study_global_init,
    "consistency": study_consistency,
    "repeatability": study_repeatability,
    "anonymous": study_anonymous,
    "nav_register": study_nav_register,
    "cost": study_cost,
    "mrclam": study_mrclam,
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m relloc_sim.studies", description=__doc__)
    ap.add_argument("name", choices=[*STUDIES, "all"])
    ap.add_argument("--quick", action="store_true", help="fewer, shorter runs")
    ap.add_argument("--workers", type=int, default=2, help="parallel Monte Carlo processes")
    a = ap.parse_args(argv)
    names = list(STUDIES) if a.name == "all" else [a.name]
    for nm in names:
        t0 = time.time()
        STUDIES[nm](a.quick, a.workers)
        print(f"{nm}: done in {time.time() - t0:.0f} s -> {out_dir()}/fuser_{nm}.md", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
