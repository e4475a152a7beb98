"""Attitude benchmark: §4.4.3 rate cases, BROAD evaluation, per-update cost.

    python -m relloc_filters.bench_attitude --broad ../shared/data/broad --out bench/results
    python -m relloc_filters.bench_attitude --quick            # two trials, 60 s segments
    python -m relloc_filters.bench_attitude --broad DIR --peers  # + VQF if installed

Writes ``attitude_broad.json`` and ``attitude_broad.md`` into ``--out``.

Filters (all gains from noise figures; one parameter set for every trial):

* ``node_default``     attitude_node as shipped (its YAML: noise figures chosen by
                       cross-validation on BROAD, robust preset, adaptive magnetic detector)
* ``rincf``            thesis §4.3.5 RINCF with the §4.4.4 selective update (thesis form)
* ``rincf_full``       the same without selective update (full DARE gain)
* ``rincf_p``          thesis form + p1/p2 high-rate terms (|Î_ω| saturated at ω_max)
* ``rincf_robust``     selective + accelerometer heading compensation + ROBUST_EXTENSIONS
* ``rincf_robust_full`` full gain + ROBUST_EXTENSIONS
* ``ncf``              Mahony NCF, gains matched to the RINCF's correction speeds
* ``ekf``              multiplicative EKF AHRS, same noise figures
* peers (``--peers``): ``vqf`` (VQF 2.x default parameters, causal), when importable

Noise figures for BROAD (:func:`broad_noise`) were measured once on the rest phase of
trial 01. The extensions were designed on trials 01, 06, 10 and 28 only; the other five
trials (03, 15, 21, 24, 32) did not influence any number.

BROAD metric (D. Laidig et al., Data 6(7), 2021, CC BY 4.0): the primary columns are the
official metric exactly as BROAD's example code computes it (no frame alignment; VQF
reproduces the 3.27° reference average with it); ``*_hc`` columns remove one constant
heading offset per trial first.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from relloc_filters.core.attitude.base import AttitudeFilter
from relloc_filters.core.attitude.broad import (
    BroadTrial,
    broad_noise,
    evaluate_trial,
    list_trials,
    segment,
    try_load_trial,
)
from relloc_filters.core.attitude.ekf import EkfAhrs
from relloc_filters.core.attitude.evaluate import attitude_errors, run_filter
from relloc_filters.core.attitude.gains import rincf_design
from relloc_filters.core.attitude.model import AttitudeNoise
from relloc_filters.core.attitude.ncf import Ncf, ncf_gains_matched
from relloc_filters.core.attitude.rate_cases import RateCaseSensors, simulate_rate_case
from relloc_filters.core.attitude.rincf import ROBUST_EXTENSIONS, Rincf
from relloc_filters.core.attitude.rincf_fast import RincfFast
from relloc_filters.core.attitude.service import load_node_config, make_filter

ROOT = Path(__file__).resolve().parents[2]
DESIGN_TRIALS = ("01", "06", "10", "28")
REFERENCE = {"vqf (published run)": 3.27, "madgwick (beta 0.12)": 5.94, "mahony (BROAD)": 9.37}

FACTORIES: dict[str, Callable[[AttitudeNoise], AttitudeFilter]] = {
    "rincf": lambda n: Rincf(n),
    "rincf_full": lambda n: Rincf(n, selective=False),
    "rincf_p": lambda n: Rincf(n, high_rate=True),
    "rincf_robust": lambda n: Rincf(n, acc_heading_compensation=True, extensions=ROBUST_EXTENSIONS),
    "rincf_robust_full": lambda n: Rincf(n, selective=False, extensions=ROBUST_EXTENSIONS),
    "ncf": lambda n: Ncf(n),
    "ekf": lambda n: EkfAhrs(n),
}
#: attitude_node's filter as shipped (config/attitude_node.yaml), run unchanged on BROAD
NODE_DEFAULT = "node_default"
METRICS = (
    "total_rmse_deg",
    "heading_rmse_deg",
    "inclination_rmse_deg",
    "total_hc_rmse_deg",
    "heading_hc_rmse_deg",
    "inclination_hc_rmse_deg",
)


# ---------------------------------------------------------------------------- BROAD
def _run_broad(
    args: tuple[str, str, float | None],
) -> tuple[str, str, dict[str, float] | None]:
    name, path, seconds = args
    trial = try_load_trial(path)
    if trial is None:  # unreadable file: skipped with a one-line message
        return name, Path(path).stem, None
    if seconds is not None:
        trial = segment(trial, seconds)
    if name == "vqf":
        return name, trial.name, _run_vqf(trial)
    if name == NODE_DEFAULT:
        f = make_filter(load_node_config())
    else:
        f = FACTORIES[name](broad_noise(trial.sampling_rate))
    metrics, _ = evaluate_trial(f, trial)
    return name, trial.name, metrics


def _run_vqf(trial: BroadTrial) -> dict[str, float]:
    from vqf import VQF  # benchmark-only peer (bench/requirements.txt)

    v = VQF(1.0 / trial.sampling_rate)
    t0 = time.perf_counter()
    out = v.updateBatch(
        np.ascontiguousarray(trial.gyro),
        np.ascontiguousarray(trial.acc),
        np.ascontiguousarray(trial.mag),
    )
    us = (time.perf_counter() - t0) / len(trial.t) * 1e6
    q = out["quat9D"]
    m = attitude_errors(q, trial.q_ref, trial.movement, compensate_heading=False)
    m.pop("heading_offset_deg")
    hc = attitude_errors(q, trial.q_ref, trial.movement, compensate_heading=True)
    for k in ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg"):
        m[k.replace("_rmse_deg", "_hc_rmse_deg")] = hc[k]
    m["heading_offset_deg"] = hc["heading_offset_deg"]
    m["us_per_update"] = us
    m["mag_disturbed_fraction"] = float(np.mean(out["magDistDetected"]))
    return m


def run_broad(
    root: Path, names: list[str], *, seconds: float | None, trials: list[str] | None, jobs: int
) -> dict[str, Any]:
    paths = list_trials(root)
    if trials:
        paths = [p for p in paths if p.stem[:2] in trials]
    if not paths:
        raise SystemExit(f"no BROAD trials found under {root}")
    tasks = [(n, str(p), seconds) for n in names for p in paths]
    results: dict[str, dict[str, dict[str, float]]] = {n: {} for n in names}
    skipped: set[str] = set()
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for i, (n, tname, m) in enumerate(pool.map(_run_broad, tasks), start=1):
            if m is None:
                skipped.add(tname)
                continue
            results[n][tname] = m
            print(
                f"[{i}/{len(tasks)}] {n:18s} {tname:36s} total {m['total_rmse_deg']:6.2f}°",
                file=sys.stderr,
            )
    if not any(results.values()):
        print(f"no readable BROAD trial under {root}", file=sys.stderr)
        return {"trials": [], "skipped": sorted(skipped), "per_trial": results}
    averages = {
        n: {k: float(np.mean([m[k] for m in per.values()])) for k in METRICS}
        for n, per in results.items()
    }
    held_out = {
        n: float(
            np.mean([m["total_rmse_deg"] for t, m in per.items() if t[:2] not in DESIGN_TRIALS])
        )
        for n, per in results.items()
        if any(t[:2] not in DESIGN_TRIALS for t in per)
    }
    return {
        "trials": [p.stem for p in paths if p.stem not in skipped],
        "skipped": sorted(skipped),
        "segment_seconds": seconds,
        "per_trial": results,
        "average": averages,
        "average_total_held_out_trials": held_out,
    }


# ---------------------------------------------------------------------------- §4.4.3
def run_rate_cases(duration: float, seed: int) -> dict[str, Any]:
    sensors = RateCaseSensors()
    noise = sensors.noise()
    out: dict[str, Any] = {"duration_s": duration, "after_s": 2.5, "sensors": vars(sensors)}
    names = ["rincf", "rincf_full", "rincf_p", "ncf", "ekf"]
    for case in (1, 2, 3):
        data = simulate_rate_case(case, duration=duration, sensors=sensors, seed=seed + case)
        mask = data.t >= 2.5
        res = {}
        for n in names:
            run = run_filter(FACTORIES[n](noise), data.t, data.gyro, data.acc, data.mag)
            m = attitude_errors(run.q_wxyz, data.q_true, mask, compensate_heading=False)
            m.pop("heading_offset_deg")
            m["bias_error_final"] = float(np.abs(run.gyro_bias[-1] - data.bias_true[-1]).max())
            res[n] = m
        out[f"case{case}"] = res
    return out


def measure_cost(n_samples: int, seed: int, repeats: int = 5) -> dict[str, float]:
    """µs per update on the §4.4.3 case-1 data, single process, best of ``repeats`` runs
    (the minimum is the least disturbed by other load on the machine).

    ``node_default`` is attitude_node's filter (its shipped YAML, :func:`load_node_config`)
    called once per sample as the node does (``update``); ``node_default_batch`` the same
    filter over the whole recording (``RincfFast.run``); ``*_cpu`` the process CPU time
    instead of the wall time (less sensitive to other processes on the machine)."""
    sensors = RateCaseSensors()
    noise = sensors.noise()
    data = simulate_rate_case(1, duration=n_samples / sensors.rate, sensors=sensors, seed=seed)
    args = (data.t, data.gyro, data.acc, data.mag)
    cost = {}
    for n in FACTORIES:
        runs = []
        for _ in range(repeats):
            f = FACTORIES[n](noise)
            runs.append(run_filter(f, *args).seconds_per_update)
        cost[n] = float(np.min(runs) * 1e6)
    node_cfg = load_node_config()
    for label, batch in (("node_default", False), ("node_default_batch", True)):
        wall, cpu = [], []
        for _ in range(repeats):
            f = make_filter(node_cfg)
            c0 = time.process_time()
            if batch:
                assert isinstance(f, RincfFast)
                wall.append(f.run(*args).seconds_per_update)
            else:
                wall.append(run_filter(f, *args).seconds_per_update)
            cpu.append((time.process_time() - c0) / len(data.t))
        cost[label] = float(np.min(wall) * 1e6)
        cost[label + "_cpu"] = float(np.min(cpu) * 1e6)
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rincf_design(noise)
        runs.append(time.perf_counter() - t0)
    cost["rincf_design_ms"] = float(np.min(runs) * 1e3)
    return cost


# ---------------------------------------------------------------------------- output
def gains_summary() -> dict[str, Any]:
    n = broad_noise()
    d = rincf_design(n, selective=False)
    g = ncf_gains_matched(n)
    return {
        "broad_noise": {k: getattr(n, k) for k in n.__dataclass_fields__},
        "K_full": d.K.tolist(),
        "thesis_parameters": d.thesis_parameters(),
        "ncf_matched": vars(g),
        "acc_time_constant_s": 1.0 / (2.0 * abs(d.K[0, 0]) * n.sample_rate),
    }


def markdown(res: dict[str, Any]) -> str:
    lines = ["# Attitude filters: §4.4.3 rate cases, BROAD, per-update cost", ""]
    b = res.get("broad")
    if b and b["trials"]:
        lines += [
            f"BROAD, {len(b['trials'])} trials"
            + (f" (first {b['segment_seconds']:g} s)" if b["segment_seconds"] else "")
            + ", 9D, RMSE [deg] over `movement`, average of per-trial values. Official metric"
            " (no alignment) and, `hc`, after removing a constant heading offset per trial."
            f" Design trials: {', '.join(DESIGN_TRIALS)}; `held-out` = average over the others.",
            "",
            "| filter | total | heading | inclination | total hc | heading hc | incl. hc"
            " | held-out total |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for n, a in b["average"].items():
            ho = b["average_total_held_out_trials"].get(n, float("nan"))
            lines.append(
                f"| {n} | {a['total_rmse_deg']:.2f} | {a['heading_rmse_deg']:.2f} | "
                f"{a['inclination_rmse_deg']:.2f} | {a['total_hc_rmse_deg']:.2f} | "
                f"{a['heading_hc_rmse_deg']:.2f} | {a['inclination_hc_rmse_deg']:.2f} | {ho:.2f} |"
            )
        lines += ["", "Reference (official metric, same nine trials): "]
        lines[-1] += ", ".join(f"{k} {v:.2f}°" for k, v in REFERENCE.items())
        lines += ["", "Per trial, total RMSE [deg] (official metric):", ""]
        names = list(b["per_trial"])
        lines.append("| trial | " + " | ".join(names) + " |")
        lines.append("|---|" + "---|" * len(names))
        for t in b["trials"]:
            key = next(k for k in b["per_trial"][names[0]] if k.startswith(t))
            row = [f"{b['per_trial'][n][key]['total_rmse_deg']:.2f}" for n in names]
            lines.append(f"| {t} | " + " | ".join(row) + " |")
        lines.append("")
    rc = res["rate_cases"]
    lines += [
        f"§4.4.3 angular-rate cases ({rc['duration_s']:g} s at 100 Hz, RMSE [deg] after 2.5 s,"
        " total / heading / inclination):",
        "",
        "| filter | case 1 | case 2 | case 3 |",
        "|---|---|---|---|",
    ]
    for n in rc["case1"]:
        cells = []
        for c in ("case1", "case2", "case3"):
            m = rc[c][n]
            cells.append(
                f"{m['total_rmse_deg']:.2f} / {m['heading_rmse_deg']:.2f} / "
                f"{m['inclination_rmse_deg']:.2f}"
            )
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += ["", "Per-update cost [µs] (CPython, one process, best of 5; design [ms]):", ""]
    lines.append("| " + " | ".join(res["cost_us"]) + " |")
    lines.append("|" + "---|" * len(res["cost_us"]))
    lines.append("| " + " | ".join(f"{v:.1f}" for v in res["cost_us"].values()) + " |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--broad", type=Path, default=ROOT.parent / "shared" / "data" / "broad")
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results")
    p.add_argument("--quick", action="store_true", help="2 trials x 60 s, 20 s rate cases")
    p.add_argument("--peers", action="store_true", help="also run VQF if importable")
    p.add_argument("--trials", default="", help="comma list of trial numbers, e.g. 01,06")
    p.add_argument(
        "--filters", default=",".join([NODE_DEFAULT, *FACTORIES]), help="comma list of filters"
    )
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    names = [n for n in args.filters.split(",") if n]
    unknown = [n for n in names if n not in FACTORIES and n != NODE_DEFAULT]
    if unknown:
        p.error(f"unknown filters {unknown}; choose from {list(FACTORIES)}")
    if args.peers:
        try:
            import vqf  # noqa: F401

            names.append("vqf")
        except ImportError:
            print("peer vqf not installed (pip install -r bench/requirements.txt)", file=sys.stderr)
    trials = [t for t in args.trials.split(",") if t] or (["01", "06"] if args.quick else None)
    seconds = 60.0 if args.quick else None

    res: dict[str, Any] = {
        "description": __doc__,
        "design_trials": list(DESIGN_TRIALS),
        "reference_total_rmse_deg": REFERENCE,
        "gains": gains_summary(),
    }
    try:
        commit = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        res["commit"] = commit
    except OSError:
        pass
    t0 = time.time()
    res["rate_cases"] = run_rate_cases(20.0 if args.quick else 60.0, args.seed)
    res["cost_us"] = measure_cost(2000 if args.quick else 6000, args.seed)
    if args.broad.is_dir():
        res["broad"] = run_broad(args.broad, names, seconds=seconds, trials=trials, jobs=args.jobs)
    else:
        print(f"BROAD data not found at {args.broad}: skipping the BROAD part", file=sys.stderr)
    res["wall_time_s"] = time.time() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "attitude_broad.json").write_text(json.dumps(res, indent=1, default=json_default))
    md = markdown(res)
    (args.out / "attitude_broad.md").write_text(md)
    print(md)
    return 0


def json_default(o: object) -> object:
    """``json.dumps(default=...)`` for the attitude studies: numpy scalars, NaN/inf as null."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(f"not JSON serialisable: {type(o)}")


if __name__ == "__main__":
    raise SystemExit(main())
