"""MRCLAM dataset 6, robot-to-robot rows per fusion mode (issue 16 item 3).

    python bench/fusion_mrclam.py [--duration S] [--modes ci,sd,relay] [--seed K]

Configuration (a) of ``relloc_sim.mrclam_eval`` (every robot's fuser on its
odometry and robot-to-robot range/bearing only, lists at 1 Hz) once per fusion
mode of ``FuserParams.fusion`` (library defaults plus mrclam_eval's former
``ci_partial``; with relay, increment packets at 10 Hz, fuser_node's
``relay_rate``), beside mrclam_eval's centralized EKF of §5.2 on the same
sightings and odometry (started from the known-map fixes of configuration (b),
which runs with CI for that purpose only). Noise figures calibrated on the whole
dataset (in-sample, as ``mrclam.md``); scored at 1 Hz against Vicon where each
estimator has an estimate (coverage), so the fuser and the centralized EKF are
compared over different subsets of time. Writes
``bench/results/fusion_mrclam.{json,md}``; ``accuracy.py`` shows it.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict
from typing import Any

from common import DATA, fmt, mean_cells, pair_cells, table, write_result

from relloc_fuser.core.params import FuserParams
from relloc_sim.mrclam.loader import load_dataset
from relloc_sim.mrclam_eval import Settings, calibrate, run, summarize

RELAY_RATE = 10.0  #: [Hz] fuser_node relay_rate


def run_mode(ds: Any, calib: Any, mode: str, duration: float | None, seed: int) -> dict[str, Any]:
    """Configuration (a) with ``mode`` and the centralized EKF: per-pair figures and means."""
    # the study's fuser: library defaults plus ci_partial, as when it was recorded (the
    # evaluation's own default is now fuser_node.yaml's, relloc_sim.mrclam_eval.Settings)
    base = asdict(FuserParams(ci_partial=True))
    settings = Settings(
        duration=duration,
        seed=seed,
        configs=("a_r2r", "b_map"),
        fuser={**base, "fusion": mode},
        fuser_config={"b_map": {"fusion": "ci", "nonholonomic_var": 1e-4}},
        increment_rate=RELAY_RATE if mode == "relay" else 0.0,
    )
    t0 = time.monotonic()
    res = run(ds, calib, settings, lambda m: print(m, file=sys.stderr, flush=True))
    s = summarize(res, calib, settings)
    a, c = s["configs"]["a_r2r"], s["configs"]["centralized"]
    return {
        "mode": mode,
        "settings": asdict(settings),
        "wall_s": time.monotonic() - t0,
        "duration_s": s["duration_s"],
        "pairs": a["pairs"],
        "mean": a["relative_mean"],
        "centralized_pairs": c["pairs"],
        "centralized_mean": c["relative_mean"],
        "fuser_rejected": {
            r: v["fuser_rejected"] for r, v in s["counters"].get("a_r2r", {}).items()
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=None, help="[s] of data (None: all)")
    ap.add_argument("--quick", action="store_true", help="--duration 60")
    ap.add_argument("--modes", default="ci,sd,relay")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dataset", default=str(DATA / "mrclam" / "MRCLAM_Dataset6"))
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    duration = 60.0 if a.quick else a.duration
    ds = load_dataset(a.dataset)
    calib = calibrate(ds)
    modes = a.modes.split(",")
    out = {m: run_mode(ds, calib, m, duration, a.seed) for m in modes}
    first = out[modes[0]]
    rows = []
    for p in first["pairs"]:
        c = first["centralized_pairs"].get(p, {})
        for m in modes:
            rows.append([p, m, *pair_cells(out[m]["pairs"][p], c)])
    means = [[m, *mean_cells(out[m]["mean"]), fmt(out[m]["wall_s"], 0)] for m in modes]
    means.append(["centralized", *mean_cells(first["centralized_mean"]), "—"])
    md = "\n".join(
        [
            f"# MRCLAM dataset 6 ({fmt(first['duration_s'], 0)} s), robot-to-robot: fusion modes",
            "",
            (__doc__ or "").split("\n\n", 2)[2].replace("\n", " ").strip(),
            "",
            "Means over the 20 ordered pairs (RMSE pooled over samples, ANEES median of pairs):",
            "",
            table(
                ["mode", "coverage", "pos RMSE [m]", "heading RMSE [rad]", "ANEES", "wall [s]"],
                means,
            ),
            "",
            table(
                [
                    "pair",
                    "mode",
                    "coverage",
                    "pos RMSE [m]",
                    "pos RMSE cen [m]",
                    "ratio",
                    "heading RMSE [rad]",
                    "heading RMSE cen [rad]",
                    "ANEES",
                    "ANEES cen",
                ],
                rows,
            ),
        ]
    )
    write_result(
        "fusion_mrclam", {"modes": modes, "runs": out}, md, seed=a.seed, quick=a.quick,
        t_start=t_start,
    )  # fmt: skip
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
