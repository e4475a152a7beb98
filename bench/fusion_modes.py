"""Fusion modes side by side: CI (eq. 5.10), SD (eq. 5.9), ICI, relay against the centralized EKF.

    python bench/fusion_modes.py [--quick] [--seed K] [--workers 2] [--modes ci,sd,ici,relay]
    python bench/fusion_modes.py --omega   # only: where ICI's ω falls in one §5.4.3 run

The §5.4.3 Monte Carlo and §5.4.2 multi-rate studies of ``accuracy.py`` (same
scenarios, exchange rates, seeds ``seed·100 + k`` and statistics: robot 1's
estimates, distributed / centralized RMSE ratio and Monte Carlo ANEES with its
95 % band), run once per fusion mode of ``FuserParams.fusion``. Nothing is tuned
here: every mode runs with the library defaults. Writes
``bench/results/fusion_modes.{json,md}``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
from accuracy import HEADER, _rows, study
from common import table, write_result

import relloc_fuser.core.fuser as fuser_module
from relloc_fuser.core.params import FuserParams
from relloc_sim.studies.simrun import Exchange, run_scenario


def in_band(st: dict[str, Any], key: str) -> bool:
    """Every pair's distributed ANEES inside its 95 % band."""
    for v in st[key].values():
        d = v["distributed"]
        band = d.get("mc_band_95")
        if not band or d.get("mc_anees") is None or not band[0] <= d["mc_anees"] <= band[1]:
            return False
    return True


def worst_ratio(st: dict[str, Any], key: str) -> float:
    """Largest position or heading RMSE ratio over the pairs."""
    return max(max(v["ratio"].values()) for v in st[key].values() if v["ratio"])


def omega_shares(seed: int, t_end: float = 8.0) -> dict[str, float]:
    """ICI's ω over one §5.4.3 run (all six fusers): share at the end points, quartiles.

    At ω ∈ {0, 1} one side is the more certain in every direction and ICI (like
    CI) keeps it: the fusion rule cannot gain there.
    """
    ws: list[float] = []
    inner = fuser_module.ici_update

    def recording(*a: Any, **kw: Any) -> Any:
        out = inner(*a, **kw)
        ws.append(out[2])
        return out

    fuser_module.ici_update = recording  # type: ignore[assignment]
    try:
        run_scenario(
            "thesis_5_4_3_repeatability",
            seed,
            Exchange(default_rate=2.0, start=0.5),
            FuserParams(fusion="ici"),
            t_end=t_end,
            reference=1,
        )
    finally:
        fuser_module.ici_update = inner  # type: ignore[assignment]
    w = np.array(ws)
    q = np.quantile(w, [0.25, 0.5, 0.75])
    return {
        "fusions": float(len(w)),
        "share_at_end_points": float(np.mean((w < 1e-6) | (w > 1.0 - 1e-6))),
        "q25": float(q[0]),
        "median": float(q[1]),
        "q75": float(q[2]),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--modes", default="ci,sd,ici,relay")
    ap.add_argument("--omega", action="store_true", help="only print omega_shares")
    a = ap.parse_args(argv)
    if a.omega:
        print(omega_shares(a.seed * 100))
        return 0
    t_start = time.monotonic()
    q = a.quick
    modes = a.modes.split(",")
    runs543, t543 = (2, 12.0) if q else (10, 30.0)
    runs542, t542 = (2, 30.0) if q else (6, 60.0)
    data: dict[str, Any] = {}
    lines = [
        "# Fusion modes vs the centralized EKF",
        "",
        "Robot 1's estimates, distributed / centralized RMSE ratio and Monte Carlo ANEES "
        "(ideal 4, 95 % band) as in `accuracy.md`; library defaults for every mode.",
        "",
    ]
    summary = [
        ["study", "mode", "worst ratio (t ≥ 5 s)", "worst ratio (2nd half)", "ANEES in band"]
    ]
    for name, runs, t_end, title in (
        ("5_4_3", runs543, t543, "§5.4.3 Monte Carlo (6 robots, 2 Hz)"),
        ("5_4_2", runs542, t542, "§5.4.2 multi-rate (0.5/1/0.3 Hz)"),
    ):
        for mode in modes:
            st = study(name, runs, t_end, a.seed, a.workers, fusion=mode)
            data[f"{name}_{mode}"] = st
            print(f"{name} {mode} done", flush=True)
            for key, when in (("pairs", "t ≥ 5 s"), ("pairs_steady", f"t ≥ {t_end / 2:.0f} s")):
                lines += [
                    f"### {title}, fusion = {mode} ({runs} runs × {t_end:.0f} s, {when})",
                    "",
                    table(HEADER, _rows(st, key)),
                    "",
                ]
            summary.append(
                [
                    title,
                    mode,
                    f"{worst_ratio(st, 'pairs'):.2f}",
                    f"{worst_ratio(st, 'pairs_steady'):.2f}",
                    "yes" if in_band(st, "pairs") and in_band(st, "pairs_steady") else "no",
                ]
            )
    lines[5:5] = ["## Summary", "", table(summary[0], summary[1:]), ""]
    write_result(
        "fusion_modes", data, "\n".join(lines) + "\n", seed=a.seed, quick=q, t_start=t_start
    )
    print("\n".join(lines[5:10]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
