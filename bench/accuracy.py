"""Accuracy and consistency: distributed fuser vs centralized EKF on thesis scenarios and MRCLAM 6.

    python bench/accuracy.py [--quick] [--seed K] [--workers 2]

Runs (offline, ``relloc_sim.studies.simrun.run_scenario`` over ``relloc_sim`` scenarios;
one fuser per robot, the centralized EKF of §5.2 beside them on *all* odometry and
identified measurements, relative to robot 1, initialised at the true relative poses):

* **§5.4.3 Monte Carlo** (``thesis_5_4_3_repeatability``: 6 robots, 2 Hz exchange),
  seeds ``seed·100 + k``; statistics of robot 1's fuser over each of the 5 others after
  5 s (both estimators, same samples in time);
* **§5.4.2 multi-rate** (``thesis_5_4_2_consistency``: 3 robots broadcasting at
  0.5/1/0.3 Hz, covariance intersection), same statistics;
* **§6.3.2 anonymous** (``thesis_6_3_2_anonymous_5robots``: identified ranges combined
  with anonymous scans): distributed only — the centralized EKF of §5.2 needs identified
  range *and* bearing and has no data association, so it has nothing to run on here;
* **MRCLAM dataset 6**: read from ``mrclam.json``, written by ``relloc_sim.mrclam_eval``
  (the ``mrclam`` benchmark runs before this one); configuration ``a_r2r`` (robot-to-robot
  measurements and odometry only, the fuser) vs ``centralized``.

Figures per ordered pair (observer → target): position RMSE [m] (3-D error norm) and
heading RMSE [rad] pooled over runs and time; ANEES of the 4-D pose (x, y, z, θ): mean
over time of the Monte Carlo mean NEES, with its two-sided 95 % χ² band for 4·runs
degrees of freedom (``relloc_sim.studies`` ``mc_nees``); ratio = distributed /
centralized (> 1: the distributed fuser has the larger error).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
from common import (
    RESULTS,
    fmt,
    machine,
    mean_cells,
    pair_cells,
    provenance_line,
    rmse_ratio,
    table,
    write_result,
)

from relloc_fuser.core.params import FuserParams
from relloc_fuser.synthetic import Sample
from relloc_sim.studies.__main__ import mc_nees
from relloc_sim.studies.simrun import Exchange, run_scenario

T_FROM = 5.0


def _job(
    a: tuple[str, int, float, str],
) -> tuple[list[Sample], list[Sample], float, float, list[Sample]]:
    study, seed, t_end, fusion = a
    if study == "5_4_3":
        res = run_scenario(
            "thesis_5_4_3_repeatability",
            seed,
            Exchange(default_rate=2.0, start=0.5, increment_rate=_increment_rate(fusion)),
            FuserParams(fusion=fusion),
            t_end=t_end,
            reference=1,
            observers=(1,),
            central_from_fuser=True,
        )
    elif study == "5_4_2":
        res = run_scenario(
            "thesis_5_4_2_consistency",
            seed,
            Exchange(
                rates={1: 0.5, 2: 1.0, 3: 0.3}, start=1.0, increment_rate=_increment_rate(fusion)
            ),
            FuserParams(fusion=fusion),
            t_end=t_end,
            reference=1,
            observers=(1,),
            central_from_fuser=True,
        )
    else:
        res = run_scenario(
            "thesis_6_3_2_anonymous_5robots",
            seed,
            Exchange(default_rate=2.0, start=0.5, increment_rate=_increment_rate(fusion)),
            FuserParams(fusion=fusion),
            t_end=t_end,
            range_with_scan=True,
            observers=(1,),
        )
    return res.samples, res.central, res.cpu_fuser, res.cpu_central, res.central_same


def matched(dist: list[Sample], cen: list[Sample]) -> list[Sample]:
    """The samples of ``dist`` at a (time, target) where ``cen`` has one too (one run)."""
    keys = {(round(s.t, 3), s.i) for s in cen}
    return [s for s in dist if (round(s.t, 3), s.i) in keys]


def pair_figures(runs: list[list[Sample]], l: int, i: int, t_from: float) -> dict[str, Any]:
    """RMSE and Monte Carlo ANEES of l's estimates of i pooled over runs, samples t ≥ t_from."""
    ss = [s for r in runs for s in r if s.l == l and s.i == i and s.t >= t_from]
    if not ss:
        return {"n": 0}
    E = np.array([s.err for s in ss])
    out: dict[str, Any] = {
        "n": len(ss),
        "rmse_position_m": float(np.sqrt(np.mean(np.sum(E[:, :3] ** 2, axis=1)))),
        "rmse_heading_rad": float(np.sqrt(np.mean(E[:, 3] ** 2))),
    }
    out.update({f"mc_{k}": v for k, v in mc_nees(runs, l, i, t_from).items()})
    return out


def _pair_block(
    dist: list[list[Sample]], cen: list[list[Sample]], i: int, t_from: float
) -> dict[str, Any]:
    d = pair_figures(dist, 1, i, t_from)
    c = pair_figures(cen, 1, i, t_from) if any(cen) else {"n": 0}
    ratio = {}
    if d.get("n") and c.get("n"):
        ratio = {
            "position": d["rmse_position_m"] / c["rmse_position_m"],
            "heading": d["rmse_heading_rad"] / c["rmse_heading_rad"],
        }
    return {"distributed": d, "centralized": c, "ratio": ratio}


def _increment_rate(fusion: str) -> float:
    """fusion="relay" streams its increments at 10 Hz (RELAY_RATE) beside the lists."""
    return RELAY_RATE if fusion == "relay" else 0.0


#: increment packets per second per robot with fusion="relay" (fuser_node relay_rate)
RELAY_RATE = 10.0


def study(
    name: str, runs: int, t_end: float, seed: int, workers: int, fusion: str = "ci"
) -> dict[str, Any]:
    """Seeded runs of one study with ``fusion``; figures per pair against both centralized EKFs.

    ``pairs``/``pairs_steady``: against the EKF started at the true poses, after T_FROM /
    in the second half; ``pairs_same``: against the EKF initialised like the fusers
    (``run_scenario(central_from_fuser=True)``), both scored on the same samples from
    that EKF's start in each run (and t ≥ T_FROM).
    """
    jobs = [(name, seed * 100 + k, t_end, fusion) for k in range(runs)]
    if workers > 1 and runs > 1:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            res = list(ex.map(_job, jobs))
    else:
        res = [_job(j) for j in jobs]
    dist = [r[0] for r in res]
    cen = [r[1] for r in res]
    same = [r[4] for r in res]
    dist_same = [matched(d, c) for d, c in zip(dist, same, strict=True)]
    targets = sorted({s.i for r in dist for s in r if s.l == 1})
    t_steady = t_end / 2.0
    starts = [min(s.t for s in c) for c in same if c]
    return {
        "runs": runs,
        "fusion": fusion,
        "t_end_s": t_end,
        "t_steady_s": t_steady,
        "seeds": [j[1] for j in jobs],
        "pairs": {f"1->{i}": _pair_block(dist, cen, i, T_FROM) for i in targets},
        "pairs_steady": {f"1->{i}": _pair_block(dist, cen, i, t_steady) for i in targets},
        "pairs_same": {f"1->{i}": _pair_block(dist_same, same, i, T_FROM) for i in targets},
        "same_init_start_s": {
            "median": float(np.median(starts)) if starts else None,
            "max": float(max(starts)) if starts else None,
            "runs_started": len(starts),
        },
        "cpu_s_fusers_per_run": float(np.mean([r[2] for r in res])),
        "cpu_s_centralized_per_run": float(np.mean([r[3] for r in res])),
    }


def _rows(st: dict[str, Any], key: str = "pairs") -> list[list[str]]:
    rows = []
    for p, v in st[key].items():
        d, c, r = v["distributed"], v["centralized"], v["ratio"]
        band = d.get("mc_band_95")
        rows.append(
            [
                p,
                fmt(d.get("rmse_position_m"), 3),
                fmt(c.get("rmse_position_m"), 3),
                fmt(r.get("position"), 2),
                fmt(d.get("rmse_heading_rad"), 4),
                fmt(c.get("rmse_heading_rad"), 4),
                fmt(r.get("heading"), 2),
                fmt(d.get("mc_anees"), 2),
                fmt(c.get("mc_anees"), 2),
                f"[{band[0]:.2f}, {band[1]:.2f}]" if band else "—",
            ]
        )
    return rows


#: fusion modes compared (``FuserParams.fusion``; ICI: bench/fusion_modes.py)
MODES = ("ci", "sd", "relay")

HEADER = [
    "pair",
    "pos RMSE dist [m]",
    "pos RMSE cen [m]",
    "ratio",
    "heading RMSE dist [rad]",
    "heading RMSE cen [rad]",
    "ratio",
    "ANEES dist",
    "ANEES cen",
    "95 % band",
]


MODE_HEADER = [HEADER[0], "mode", *HEADER[1:]]


def mrclam_section() -> tuple[dict[str, Any] | None, list[str]]:
    path = RESULTS / "mrclam.json"
    if not path.is_file():
        return None, [
            "MRCLAM dataset 6: no `mrclam.json` (data absent or the mrclam benchmark failed)."
        ]
    d = json.loads(path.read_text())
    cfg = d.get("configs", {})
    a, c = cfg.get("a_r2r", {}).get("pairs", {}), cfg.get("centralized", {}).get("pairs", {})
    rows, ratios = [], []
    for p in sorted(a):
        da, dc = a[p], c.get(p, {})
        rp = rmse_ratio(da, dc)
        if math.isfinite(rp):
            ratios.append(rp)
        rows.append([p, *pair_cells(da, dc)])
    ma = cfg.get("a_r2r", {}).get("relative_mean", {})
    mc = cfg.get("centralized", {}).get("relative_mean", {})
    summary = {
        "duration_s": d.get("duration_s"),
        "distributed_mean": ma,
        "centralized_mean": mc,
        "median_pair_position_ratio": float(np.median(ratios)) if ratios else None,
    }
    lines = [
        f"### MRCLAM dataset 6 ({fmt(d.get('duration_s'), 0)} s, `relloc_sim.mrclam_eval`)",
        "",
        "Configuration (a): the fuser on robot-to-robot range/bearing and odometry only; "
        "centralized: the §5.2 EKF on the same inputs (see `mrclam.md` for (b) known map and "
        "(c) SLAM). Coverage = share of the evaluation samples with an estimate; each "
        "estimator is scored where it has one, so the ratios compare RMSE over different "
        "subsets of time (the fuser's tracks exist only around robot-to-robot sightings).",
        "",
        table(
            [
                "pair",
                "coverage (a)",
                "pos RMSE (a) [m]",
                "pos RMSE cen [m]",
                "ratio",
                "heading RMSE (a) [rad]",
                "heading RMSE cen [rad]",
                "ANEES (a)",
                "ANEES cen",
            ],
            rows,
        ),
        "",
        f"Mean over pairs: (a) position RMSE {fmt(ma.get('rmse_position'), 3)} m, heading "
        f"{fmt(ma.get('rmse_heading'), 3)} rad, coverage {fmt(ma.get('coverage'), 2)}; "
        f"centralized {fmt(mc.get('rmse_position'), 3)} m, {fmt(mc.get('rmse_heading'), 3)} rad, "
        f"coverage {fmt(mc.get('coverage'), 2)}; median per-pair position ratio "
        f"{fmt(summary['median_pair_position_ratio'], 2)}.",
    ]
    fm = RESULTS / "fusion_mrclam.json"
    if fm.is_file():
        f = json.loads(fm.read_text())
        rows = []
        for m in f["modes"]:
            r = f["runs"][m]
            mean = r["mean"]
            ratios = [
                x
                for x in (
                    rmse_ratio(r["pairs"].get(p, {}), c) for p, c in r["centralized_pairs"].items()
                )
                if math.isfinite(x)
            ]
            median_ratio = float(np.median(ratios)) if ratios else None
            rows.append([m, *mean_cells(mean), fmt(median_ratio, 2)])
        cm = f["runs"][f["modes"][0]]["centralized_mean"]
        rows.append(["centralized", *mean_cells(cm), "—"])
        summary["fusion_modes"] = rows
        lines += [
            "",
            f"Per fusion mode (`bench/fusion_mrclam.py`, configuration (a), first "
            f"{fmt(f['runs'][f['modes'][0]]['duration_s'], 0)} s; per pair: "
            "`fusion_mrclam.md`):",
            "",
            table(
                [
                    "mode",
                    "coverage",
                    "pos RMSE [m]",
                    "heading RMSE [rad]",
                    "ANEES (median of pairs)",
                    "median pair pos ratio",
                ],
                rows,
            ),
        ]
    return summary, lines


def _mode_rows(sts: dict[str, dict[str, Any]], key: str) -> list[list[str]]:
    """Rows of every mode's study, pair by pair, mode as the second column."""
    out = []
    pairs = next(iter(sts.values()))[key]
    for p in pairs:
        for mode, st in sts.items():
            row = next(r for r in _rows(st, key) if r[0] == p)
            out.append([row[0], mode, *row[1:]])
    return out


def ratio_summary(st: dict[str, Any], key: str) -> str:
    """Worst and median position / heading RMSE ratio over the pairs of one study."""
    rp = [v["ratio"]["position"] for v in st[key].values() if v["ratio"]]
    rh = [v["ratio"]["heading"] for v in st[key].values() if v["ratio"]]
    if not rp:
        return f"{st['fusion']}: no centralized reference"
    band = all(
        (d := v["distributed"]).get("mc_anees") is not None
        and d["mc_band_95"][0] <= d["mc_anees"] <= d["mc_band_95"][1]
        for v in st[key].values()
    )
    return (
        f"{st['fusion']}: RMSE ratio position median {np.median(rp):.2f} (worst {max(rp):.2f}), "
        f"heading median {np.median(rh):.2f} (worst {max(rh):.2f}); ANEES in band on every "
        f"pair: {'yes' if band else 'no'}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--modes", default=",".join(MODES), help="fusion modes, comma separated")
    ap.add_argument(
        "--render",
        action="store_true",
        help="no runs: write accuracy.md again from accuracy.json (and the MRCLAM files)",
    )
    ap.add_argument(
        "--merge",
        action="store_true",
        help="keep the other modes/studies of accuracy.json; run --modes of --studies only",
    )
    ap.add_argument("--studies", default="5_4_3,5_4_2,6_3_2")
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    q = a.quick
    modes = a.modes.split(",")
    plan = {
        "5_4_3": (2 if q else 10, 12.0 if q else 30.0),
        "5_4_2": (2 if q else 6, 30.0 if q else 60.0),
        "6_3_2": (1 if q else 4, 15.0 if q else 60.0),
    }
    res: dict[str, dict[str, dict[str, Any]]] = {}
    keys = {
        "5_4_3": "thesis_5_4_3",
        "5_4_2": "thesis_5_4_2_multi_rate",
        "6_3_2": "thesis_6_3_2_anonymous_5robots",
    }
    run_modes = modes
    if a.render or a.merge:
        old = json.loads((RESULTS / "accuracy.json").read_text())
        if "modes" not in old:  # a file of the single-mode version: nothing to keep
            old = {"modes": []}
        res = {name: old.get(k, {}) for name, k in keys.items()}
        modes = [m for m in MODES if m in set(old.get("modes", [])) | set(modes)]
    wanted = a.studies.split(",")
    for name, (runs, t_end) in plan.items() if not a.render else ():
        for mode in run_modes if name in wanted else ():
            st = study(name, runs, t_end, a.seed, a.workers, mode)
            mach = machine()
            st["made"] = {"commit": mach["commit"], "load": mach["load_average_at_start"]}
            res.setdefault(name, {})[mode] = st
            print(f"{name} {mode} done", flush=True)
            if a.merge:  # each study/mode kept as soon as it is done
                part = {"modes": modes, **{keys[n]: res[n] for n in keys}}
                write_result("accuracy", {**old, **part}, "(partial)", seed=a.seed,
                             quick=a.quick, t_start=t_start)  # fmt: skip
                old = json.loads((RESULTS / "accuracy.json").read_text())
    res = {n: {m: res[n][m] for m in modes if m in res[n]} for n in res}
    mr, mr_lines = mrclam_section()

    def section(title: str, sts: dict[str, dict[str, Any]], note: str) -> list[str]:
        """Markdown of one study: same initialisation, then the second half vs truth-started."""
        if not sts:
            return [f"### {title}", "", "(not run)", ""]
        st0 = next(iter(sts.values()))
        si = st0["same_init_start_s"]
        return [
            f"### {title}",
            "",
            note,
            "",
            "**Same initialisation** (centralized EKF started from robot 1's fuser estimates "
            f"once it has all robots: median {fmt(si['median'], 1)} s, latest "
            f"{fmt(si['max'], 1)} s into a run, for the first mode; the same samples scored, "
            f"t ≥ {T_FROM:.0f} s):",
            "",
            table(MODE_HEADER, _mode_rows(sts, "pairs_same")),
            "",
            *[f"* {ratio_summary(st, 'pairs_same')}" for st in sts.values()],
            "",
            f"**Second half of each run** (t ≥ {st0['t_steady_s']:.0f} s), centralized EKF "
            "started at the true poses:",
            "",
            table(MODE_HEADER, _mode_rows(sts, "pairs_steady")),
            "",
            *[f"* {ratio_summary(st, 'pairs_steady')}" for st in sts.values()],
            "",
        ]

    s632 = res["6_3_2"]
    d632 = [
        [
            p,
            mode,
            v["distributed"].get("n", 0),
            fmt(v["distributed"].get("rmse_position_m"), 3),
            fmt(v["distributed"].get("rmse_heading_rad"), 4),
            fmt(v["distributed"].get("mc_anees"), 2),
        ]
        for p in (next(iter(s632.values()))["pairs"] if s632 else ())
        for mode, st in s632.items()
        for v in (st["pairs"][p],)
    ]
    r543, r542 = res["5_4_3"], res["5_4_2"]
    n543, n542, n632 = ({"runs": r, "t_end_s": t} for r, t in plan.values())
    md = "\n".join(
        [
            "# Accuracy and consistency: distributed fuser vs centralized EKF",
            "",
            "Offline runs of `relloc_sim` thesis scenarios, one `Fuser` per robot (fusion "
            f"modes {', '.join(modes)}: `FuserParams.fusion`, library defaults; relay "
            f"increments at {RELAY_RATE:.0f} Hz) and the §5.2 centralized EKF on all odometry "
            "and identified measurements (relative to robot 1). Statistics of robot 1's "
            "estimates pooled over seeded runs; ANEES = time mean of the Monte Carlo mean "
            "4-D pose NEES (ideal 4, band = 95 % χ² interval of that mean); ratio = "
            "distributed / centralized. Commands: `python bench/accuracy.py` (every mode "
            "and study; this file was made one mode at a time, `--merge --modes M --studies "
            "5_4_3,5_4_2`, each study's commit and load in `accuracy.json` under `made`), "
            "`python bench/fusion_mrclam.py --duration 240 --modes ci,relay` for the MRCLAM "
            "modes, `--render` to write this file again from the JSON files.",
            "",
            "Initialisation (issue 16 item 3). The fusers start from nothing (§5.3.1 births, "
            "Algorithm 1 registration). Two centralized references run beside them on the "
            "same inputs: (1) **same initialisation**: started at the first recording at "
            "which robot 1's fuser has a heading-initialised estimate of every other robot, "
            "from those estimates (pose and covariance blocks), and both scored on the same "
            "samples from then on — the comparison of what each does with the same "
            "measurements from the same start; (2) **started at the true poses** (P₀ = "
            "10⁻⁴ I), compared in the second half of each run only, when both have converged "
            "(the first table shows where they converge to from the same start).",
            "",
            *section(
                f"§5.4.3 Monte Carlo (6 robots, 2 Hz exchange; {n543['runs']} runs × "
                f"{n543['t_end_s']:.0f} s)",
                r543,
                "",
            ),
            *section(
                f"§5.4.2 multi-rate exchange (3 robots at 0.5/1/0.3 Hz; {n542['runs']} runs × "
                f"{n542['t_end_s']:.0f} s)",
                r542,
                "Robot 3 broadcasts its list every 3.3 s; with fusion = relay the increments "
                f"still go out at {RELAY_RATE:.0f} Hz.",
            ),
            f"### §6.3.2 anonymous measurements, simulation 2 (5 robots; {n632['runs']} runs × "
            f"{n632['t_end_s']:.0f} s) — distributed only",
            "",
            "The centralized EKF of §5.2 needs identified range and bearing; here the ranges "
            "are identified but bearing comes only from anonymous scans, which it cannot "
            "associate, so there is no centralized figure. With fusion = relay no robot "
            "enters the relay filter (entry needs identified sightings of it, and anonymous "
            "scans are not relayed): every estimate is CI's.",
            "",
            table(
                ["pair", "mode", "samples", "pos RMSE [m]", "heading RMSE [rad]", "ANEES"],
                d632,
            ),
            "",
            *mr_lines,
        ]
    )
    out = {
        "what": __doc__,
        "t_from_s": T_FROM,
        "modes": modes,
        **{keys[name]: res[name] for name in keys},
        "mrclam_dataset6": mr,
    }
    if a.render:  # the runs' provenance stays; only the MRCLAM part can have changed
        old["mrclam_dataset6"] = mr
        (RESULTS / "accuracy.json").write_text(json.dumps(old, indent=1) + "\n")
        (RESULTS / "accuracy.md").write_text(
            md.rstrip() + "\n\n" + provenance_line(old["meta"]) + "\n"
        )
    else:
        write_result("accuracy", out, md, seed=a.seed, quick=a.quick, t_start=t_start)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
