"""Shared helpers of the relloc benchmarks: provenance (machine, versions, commit, seed) and output.

Every benchmark writes ``bench/results/<name>.json`` and ``<name>.md`` through
:func:`write_result`, which stamps both with the machine, the package versions,
the commit and the seed, so each result file names where and how it was made.
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
DATA = ROOT.parent / "shared" / "data"

PEERS = ("filterpy", "vqf", "AHRS", "imufusion")
VERSIONED = ("numpy", "scipy", "rosbags", "psutil", *PEERS)


def machine() -> dict[str, str]:
    """CPU model, core count, OS, Python, commit and the versions of numerics and peers."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for dist in VERSIONED:
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            versions[dist] = "not installed"
    commit = (
        subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        or "unknown"
    )
    dirty = subprocess.run(
        ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
        capture_output=True,
        text=True,
        check=False,
    ).stdout.strip()
    try:
        load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        load = "unknown"
    return {
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "commit": commit + ("+local changes" if dirty else ""),
        "load_average_at_start": load,
        **{f"version_{k}": v for k, v in versions.items()},
    }


def provenance_line(meta: dict[str, Any]) -> str:
    m = meta["machine"]
    vers = ", ".join(f"{k[8:]} {v}" for k, v in m.items() if k.startswith("version_"))
    return (
        f"*Made on {m['cpu']} ({m['cores']} cores, load {m['load_average_at_start']}), "
        f"{m['platform']}, Python {m['python']}, commit {m['commit']}, seed {meta['seed']}, "
        f"{'quick' if meta['quick'] else 'full'} settings, {meta['wall_s']:.0f} s wall; {vers}.*"
    )


def clean(obj: Any) -> Any:
    """JSON-safe copy: NaN/inf → None, numpy → Python, tuple keys → 'a->b'."""
    if isinstance(obj, dict):
        return {
            (f"{k[0]}->{k[1]}" if isinstance(k, tuple) else str(k)): clean(v)
            for k, v in obj.items()
        }
    if isinstance(obj, list | tuple):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, np.generic):
        return clean(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_result(
    name: str,
    data: dict[str, Any],
    md: str,
    *,
    seed: int,
    quick: bool,
    t_start: float,
    out: Path = RESULTS,
) -> Path:
    """Write ``<out>/<name>.json`` and ``.md`` with the provenance block added to both."""
    meta = {
        "machine": machine(),
        "seed": seed,
        "quick": quick,
        "wall_s": time.monotonic() - t_start,
        "argv": sys.argv,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(clean({"meta": meta, **data}), indent=1) + "\n")
    (out / f"{name}.md").write_text(md.rstrip() + "\n\n" + provenance_line(meta) + "\n")
    return out / f"{name}.json"


def fmt(v: Any, digits: int = 2) -> str:
    """A number for a table cell ('—' for None/NaN)."""
    if v is None:
        return "—"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return "—"
    return f"{f:.{digits}f}"


def rmse_ratio(d: dict[str, Any], c: dict[str, Any]) -> float:
    """Position RMSE of ``d`` over that of ``c`` (NaN when either is missing or 0)."""
    if d.get("rmse_position") and c.get("rmse_position"):
        return float(d["rmse_position"] / c["rmse_position"])
    return math.nan


def pair_cells(d: dict[str, Any], c: dict[str, Any]) -> list[str]:
    """Cells of one pair, distributed ``d`` beside centralized ``c`` (MRCLAM tables):
    coverage, position RMSE d / c / ratio, heading RMSE d / c, ANEES d / c."""
    return [
        fmt(d.get("coverage"), 2),
        fmt(d.get("rmse_position"), 3),
        fmt(c.get("rmse_position"), 3),
        fmt(rmse_ratio(d, c), 2),
        fmt(d.get("rmse_heading"), 3),
        fmt(c.get("rmse_heading"), 3),
        fmt(d.get("anees"), 2),
        fmt(c.get("anees"), 2),
    ]


def mean_cells(mean: dict[str, Any]) -> list[str]:
    """Cells of a configuration's mean over pairs: coverage, position and heading RMSE,
    median pair ANEES."""
    return [
        fmt(mean.get("coverage"), 2),
        fmt(mean.get("rmse_position"), 3),
        fmt(mean.get("rmse_heading"), 3),
        fmt(mean.get("anees_median_of_pairs"), 2),
    ]


def table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def time_per_call(fn: Callable[[], Any], repeats: int = 5, number: int = 1) -> float:
    """Median over ``repeats`` of the wall time [s] of ``number`` calls of ``fn``, per call."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        out.append((time.perf_counter() - t0) / number)
    return float(np.median(out))


def fit_exponent(n: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of log y against log n (growth exponent b in y ≈ a n^b)."""
    ln = np.log(np.asarray(n, dtype=float))
    ly = np.log(np.maximum(np.asarray(y, dtype=float), 1e-300))
    return float(np.polyfit(ln, ly, 1)[0])
