"""Fusion modes side by side: CI (eq. 5.10), SD (eq. 5.9), ICI against the centralized EKF.

    python bench/fusion_modes.py [--quick] [--seed K] [--workers 2] [--modes ci,sd,ici]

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

from accuracy import HEADER, _rows, study
from common import table, write_result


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--modes", default="ci,sd,ici")
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    q = a.quick
    modes = a.modes.split(",")
    runs543, t543 = (2, 12.0) if q else (10, 30.0)
    runs542, t542 = (2, 30.0) if q else (6, 60.0)
    data: dict[str, Any] = {}
    lines = [
        "# Fusion modes: CI, SD, ICI vs the centralized EKF",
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
