"""Attitude filters on BROAD: relloc's RINCF, NCF and EKF AHRS beside vqf, ahrs and imufusion.

    python bench/attitude_peers.py [--quick] [--broad DIR] [--jobs 2]

Every filter gets the same samples (9D: gyro, accelerometer, magnetometer) of every BROAD
trial, one parameter set for all trials, and is initialised from the data as a user would
(never from the optical reference):

* ``rincf``, ``ncf``, ``ekf``: relloc_filters.core.attitude with the attitude engineer's
  BROAD noise figures (``broad_noise``) — the same constructors as their
  ``relloc_filters.bench_attitude`` (RINCF in the thesis' form with its selective update);
* ``node_default``: attitude_node's filter exactly as shipped (config/attitude_node.yaml
  through ``load_node_config``/``make_filter``: its noise figures, the robust preset with
  the adaptive magnetic-disturbance detector) — what a user runs, the README's row;
* ``rincf_robust``: the numpy RINCF with the earlier ``ROBUST_EXTENSIONS`` and the BROAD
  noise figures (designed on 4 of 9 trials, kept for comparison);
* ``vqf``: VQF 2.1.2 defaults, ``VQF(Ts).update(gyr, acc, mag)`` then ``getQuat9D()``;
* ``madgwick``, ``mahony``: ``ahrs`` 0.4.0 ``updateMARG`` with the library defaults
  (Madgwick gain 0.041; Mahony k_P 1, k_I 0.3), started at the accelerometer/magnetometer
  (TRIAD) attitude of the first sample. Their earth frames differ (read from the source:
  Madgwick's magnetic reference is (b_x, 0, b_z), x = north, z = up (NWU), rotated here to
  ENU; Mahony's is (0, b_y, b_z), already ENU); a static self-test started 30° off,
  recorded in the JSON, checks frame and direction;
* ``imufusion``: ``imufusion.Ahrs`` 1.3.3, ENU convention, default gain 0.5, gyro in
  deg/s, accelerometer in g.

Metrics (BROAD, Laidig et al., Data 6(7), 2021, CC BY 4.0), computed for every filter by
the same function (``relloc_filters.core.attitude.evaluate.attitude_errors``): total,
heading and inclination RMSE [deg] over the ``movement`` samples; official (no alignment)
and ``hc`` (one constant heading offset per trial removed). Cost: wall time of the
per-sample loop / samples — one Python call per sample for every filter (as a ROS
callback would make); the peers vqf and imufusion are compiled, ahrs is NumPy Python
like relloc.
"""

from __future__ import annotations

import argparse
import io
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from common import DATA, fmt, table, write_result

from relloc_filters.core.attitude.base import InvalidSample
from relloc_filters.core.attitude.broad import (
    BroadTrial,
    broad_noise,
    evaluate_trial,
    list_trials,
    segment,
    try_load_trial,
)
from relloc_filters.core.attitude.ekf import EkfAhrs
from relloc_filters.core.attitude.evaluate import attitude_errors
from relloc_filters.core.attitude.ncf import Ncf
from relloc_filters.core.attitude.rincf import ROBUST_EXTENSIONS, Rincf
from relloc_filters.core.attitude.service import load_node_config, make_filter
from relloc_filters.geometry import (
    quat_wxyz_conjugate,
    quat_wxyz_from_rpy,
    quat_wxyz_multiply,
    rotmat_to_quat_wxyz,
)

OURS = ("node_default", "rincf", "rincf_robust", "ncf", "ekf")
PEERS = ("vqf", "madgwick", "mahony", "imufusion")
G = 9.81
#: rotation NWU -> ENU (a +90° turn about z), for ahrs' Madgwick
Q_ENU_NWU = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])


def triad_enu(acc: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """q_wxyz (body -> ENU earth) from one accelerometer and magnetometer sample."""
    up = acc / np.linalg.norm(acc)
    west = np.cross(up, mag)
    west /= np.linalg.norm(west)
    north = np.cross(west, up)
    # rows: the earth axes (east, north, up) in body coordinates
    return rotmat_to_quat_wxyz(np.vstack([-west, north, up]))


class Peer:
    """One peer filter behind ``step(gyro, acc, mag) -> q_wxyz`` (body -> ENU)."""

    def __init__(self, name: str, fs: float, acc0: np.ndarray, mag0: np.ndarray) -> None:
        self.name = name
        if name == "vqf":
            from vqf import VQF

            self.f: Any = VQF(1.0 / fs)
        elif name in ("madgwick", "mahony"):
            from ahrs.filters import Madgwick, Mahony

            self.f = Madgwick(frequency=fs) if name == "madgwick" else Mahony(frequency=fs)
            #: Madgwick works in NWU, Mahony in ENU (their magnetic references)
            self.to_enu = Q_ENU_NWU if name == "madgwick" else np.array([1.0, 0.0, 0.0, 0.0])
            self.q = quat_wxyz_multiply(quat_wxyz_conjugate(self.to_enu), triad_enu(acc0, mag0))
        elif name == "imufusion":
            import imufusion

            s = imufusion.AhrsSettings()
            s.convention = imufusion.CONVENTION_ENU
            s.sample_rate = fs
            self.f = imufusion.Ahrs()
            self.f.set_settings(s)
        else:
            raise ValueError(name)

    def step(self, g: np.ndarray, a: np.ndarray, m: np.ndarray) -> np.ndarray:
        if self.name == "vqf":
            self.f.update(g, a, m)
            return np.asarray(self.f.getQuat9D())
        if self.name in ("madgwick", "mahony"):
            self.q = self.f.updateMARG(self.q, g, a, m)
            return quat_wxyz_multiply(self.to_enu, self.q)
        self.f.update(np.degrees(g), a / G, m)
        return np.asarray(self.f.get_quaternion())


def static_self_test(name: str, fs: float = 100.0, n: int = 6000) -> dict[str, float]:
    """Yaw [deg] in ENU a peer reports for a level body whose x axis points to magnetic north
    (expected +90) and when it is turned by +20° (expected 110), the ahrs filters started
    30° off in yaw; checks the frame conversion and the direction of the quaternion."""
    out = {}
    for label, psi in (("north", 0.0), ("turned_20deg", math.radians(20.0))):
        c, s = math.cos(-psi), math.sin(-psi)
        m = np.array([20.0 * c, 20.0 * s, -40.0])
        a = np.array([0.0, 0.0, G])
        p = Peer(name, fs, a, m)
        if hasattr(p, "q"):
            p.q = quat_wxyz_multiply(quat_wxyz_from_rpy(0.0, 0.0, math.radians(30.0)), p.q)
        q = np.array([1.0, 0.0, 0.0, 0.0])
        w = np.array([0.0, 0.0, 1e-9])  # ahrs skips updates with an exactly zero gyro
        for _ in range(n):
            q = p.step(w, a, m)
        out[label] = math.degrees(2.0 * math.atan2(q[3], q[0]))
    return out


def run_job(args: tuple[str, str, float | None]) -> tuple[str, str, dict[str, Any]]:
    name, path, seconds = args
    log = io.StringIO()
    trial = try_load_trial(path, log=log)
    if trial is None:  # unreadable file: its one-line message, printed once by main
        return name, Path(path).stem, {"skipped": log.getvalue().strip()}
    if seconds is not None:
        trial = segment(trial, seconds)
    if name == "node_default":  # attitude_node's shipped YAML, unchanged
        m, _ = evaluate_trial(make_filter(load_node_config()), trial)
        return name, trial.name, m
    if name in OURS:
        noise = broad_noise(trial.sampling_rate)
        if name == "rincf_robust":
            f: Any = Rincf(noise, extensions=ROBUST_EXTENSIONS)
        else:
            f = {"rincf": Rincf, "ncf": Ncf, "ekf": EkfAhrs}[name](noise)
        m, _ = evaluate_trial(f, trial)
        return name, trial.name, m
    return name, trial.name, _run_peer(name, trial)


def _run_peer(name: str, trial: BroadTrial) -> dict[str, float]:
    n = len(trial.t)
    gyr = np.ascontiguousarray(trial.gyro)
    acc = np.ascontiguousarray(trial.acc)
    mag = np.ascontiguousarray(trial.mag)
    ok = np.all(np.isfinite(acc), axis=1) & np.all(np.isfinite(mag), axis=1)
    k0 = int(np.argmax(ok))
    p = Peer(name, trial.sampling_rate, acc[k0], mag[k0])
    q = np.empty((n, 4))
    last = np.array([1.0, 0.0, 0.0, 0.0])
    t0 = time.perf_counter()
    for k in range(n):
        try:
            last = p.step(gyr[k], acc[k], mag[k])
        except (ValueError, FloatingPointError, InvalidSample):
            pass
        q[k] = last
    us = (time.perf_counter() - t0) / n * 1e6
    m = attitude_errors(q, trial.q_ref, trial.movement, compensate_heading=False)
    m.pop("heading_offset_deg")
    hc = attitude_errors(q, trial.q_ref, trial.movement, compensate_heading=True)
    for key in ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg"):
        m[key.replace("_rmse_deg", "_hc_rmse_deg")] = hc[key]
    m["heading_offset_deg"] = hc["heading_offset_deg"]
    m["us_per_update"] = us
    return m


METRICS = (
    "total_rmse_deg",
    "heading_rmse_deg",
    "inclination_rmse_deg",
    "total_hc_rmse_deg",
    "heading_hc_rmse_deg",
    "inclination_hc_rmse_deg",
    "us_per_update",
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--broad", type=Path, default=DATA / "broad")
    ap.add_argument("--quick", action="store_true", help="trials 01 and 24, first 60 s")
    ap.add_argument(
        "--seconds", type=float, default=120.0, help="first S s of every trial (0: complete)"
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--filters", default="", help="comma list (default: all ours and peers)")
    ap.add_argument("--name", default="attitude_peers", help="results file stem")
    ap.add_argument("--seed", type=int, default=1, help="recorded only (no randomness)")
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    if not a.broad.is_dir() or not list_trials(a.broad):
        print(f"BROAD data not found at {a.broad}: attitude_peers skipped", file=sys.stderr)
        return 0
    paths = list_trials(a.broad)
    if a.quick:
        paths = [p for p in paths if p.stem[:2] in ("01", "24")]
    seconds: float | None = 60.0 if a.quick else (a.seconds or None)
    only = [n for n in a.filters.split(",") if n]
    names: list[str] = [n for n in OURS if not only or n in only]
    missing: dict[str, str] = {}
    selftest: dict[str, Any] = {}
    for peer in [p for p in PEERS if not only or p in only]:
        try:
            selftest[peer] = static_self_test(peer)
            names.append(peer)
        except ImportError as exc:
            missing[peer] = f"not installed ({exc}); pip install -r bench/requirements.txt"
    jobs = [(n, str(p), seconds) for p in paths for n in names]
    per: dict[str, dict[str, dict[str, float]]] = {n: {} for n in names}
    skipped: dict[str, str] = {}
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        for i, (n, tname, m) in enumerate(pool.map(run_job, jobs), start=1):
            if "skipped" in m:
                if tname not in skipped:
                    print(m["skipped"], file=sys.stderr)
                skipped[tname] = str(m["skipped"])
                continue
            per[n][tname] = m
            print(
                f"[{i}/{len(jobs)}] {n:10s} {tname:40s} total {m['total_rmse_deg']:6.2f}° "
                f"hc {m['total_hc_rmse_deg']:6.2f}° {m['us_per_update']:7.1f} µs",
                file=sys.stderr,
                flush=True,
            )
    if not all(per.values()):
        print(f"no readable BROAD trial under {a.broad}: attitude_peers skipped", file=sys.stderr)
        return 0
    avg = {n: {k: float(np.mean([m[k] for m in per[n].values()])) for k in METRICS} for n in names}
    ref_peer = "vqf" if "vqf" in avg else None
    rows = []
    for n in names:
        v = avg[n]
        rows.append(
            [
                n,
                fmt(v["total_rmse_deg"]),
                fmt(v["heading_rmse_deg"]),
                fmt(v["inclination_rmse_deg"]),
                fmt(v["total_hc_rmse_deg"]),
                fmt(v["inclination_hc_rmse_deg"]),
                fmt(v["us_per_update"], 1),
            ]
        )
    ratio_rows = []
    for ours in [n for n in OURS if n in avg]:
        for peer in [p for p in PEERS if p in avg]:
            ratio_rows.append(
                [
                    f"{ours} / {peer}",
                    fmt(avg[ours]["total_hc_rmse_deg"] / avg[peer]["total_hc_rmse_deg"]),
                    fmt(avg[ours]["inclination_rmse_deg"] / avg[peer]["inclination_rmse_deg"]),
                    fmt(avg[ours]["us_per_update"] / avg[peer]["us_per_update"]),
                ]
            )
    trial_names = list(per[names[0]])
    per_rows = [[t] + [fmt(per[n][t]["total_hc_rmse_deg"]) for n in names] for t in trial_names]
    md = "\n".join(
        [
            "# Attitude filters on BROAD: relloc vs vqf, ahrs (Madgwick, Mahony), imufusion",
            "",
            f"{len(paths) - len(skipped)} BROAD trials"
            + (f" (first {seconds:g} s each)" if seconds else " (complete)")
            + ", 9D, one parameter set for all trials, every filter initialised from the "
            "data. RMSE [deg] over the `movement` samples, averaged over trials; official "
            "metric (no alignment) and `hc` (one constant heading offset per trial removed — "
            "the fair column for filters whose magnetic-north frame differs from the optical "
            "reference). Cost = wall time of a one-call-per-sample loop / samples (µs).",
            "",
            table(
                [
                    "filter",
                    "total",
                    "heading",
                    "inclination",
                    "total hc",
                    "inclination hc",
                    "µs / update",
                ],
                rows,
            ),
            "",
            "Ratios (ours / peer, same run; < 1 means ours has the smaller error or cost):",
            "",
            table(["pair", "total hc RMSE", "inclination RMSE", "cost"], ratio_rows),
            "",
            "Per trial, total hc RMSE [deg]:",
            "",
            table(["trial", *names], per_rows),
            "",
            "Files skipped (unreadable): "
            + (", ".join(sorted(skipped)) or "none")
            + ". Peers not run: "
            + (", ".join(f"{k}: {v}" for k, v in missing.items()) or "none")
            + ". BROAD: Laidig, Caruso, Cereatti, Seel, Data 6(7), 2021 (CC BY 4.0).",
        ]
    )
    out = {
        "what": __doc__,
        "trials": [p.stem for p in paths if p.stem not in skipped],
        "skipped": skipped,
        "segment_seconds": seconds,
        "reference_peer": ref_peer,
        "average": avg,
        "per_trial": per,
        "peer_static_self_test_yaw_enu_deg": selftest,
        "missing": missing,
    }
    write_result(a.name, out, md, seed=a.seed, quick=a.quick, t_start=t_start)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
