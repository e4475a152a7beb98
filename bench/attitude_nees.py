"""Consistency of attitude_node's published orientation covariance on BROAD (NEES).

    python bench/attitude_nees.py [--broad DIR] [--jobs 2]

The node default (shipped YAML, AttitudeService: input checks, magnetometer pairing and
the propagated covariance of relloc_filters.core.attitude.covariance) is run on every
readable BROAD trial, sample by sample as the node would. Against the optical
reference, over BROAD's scored samples (``movement``, finite reference):

* NEES_tilt = δθ_xyᵀ P_xy⁻¹ δθ_xy (2 dof): roll/pitch part of the earth-frame rotation
  error δθ = log(q̂ ⊗ q_ref⁻¹), no alignment needed (the reference's vertical is g);
* NEES_hc (3 dof): δθ after removing the trial's constant heading offset between the
  magnetic and the optical frames (the heading-aligned metric, offset estimated on the
  same samples, as bench/attitude_peers.py does);
* the fraction of samples whose NEES exceeds the 99 % χ² point, and the mean σ reported.

Ideal: mean NEES = dof. Nothing is chosen here (no setting is tuned on these figures);
the noise figures are those chosen by leave-one-group-out CV (relloc_filters.cv_attitude).
Writes bench/results/attitude_nees.{json,md}.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from common import DATA, fmt, table, write_result
from scipy.stats import chi2

from relloc_filters.core.attitude.broad import list_trials, try_load_trial
from relloc_filters.core.attitude.evaluate import (
    heading_offset,
    quat_error_earth,
    remove_heading_offset,
)
from relloc_filters.core.attitude.service import AttitudeService, load_node_config


def _rotvec(e: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) of unit quaternions e (N, 4) wxyz, shortest rotation."""
    e = e * np.where(e[:, :1] < 0.0, -1.0, 1.0)
    s = np.linalg.norm(e[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(s, e[:, 0])
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 2.0)
    return e[:, 1:] * scale[:, None]


def nees_trial(path: str) -> dict[str, Any] | None:
    """Per-trial NEES figures of the node default (module docstring), None if unreadable."""
    trial = try_load_trial(path)
    if trial is None:
        return None
    svc = AttitudeService(load_node_config())
    n = len(trial.t)
    q = np.full((n, 4), np.nan)
    cov = np.full((n, 3, 3), np.nan)
    t_list = trial.t.tolist()
    gyro, acc, mag = trial.gyro.tolist(), trial.acc.tolist(), trial.mag.tolist()
    for k in range(n):
        svc.on_mag(t_list[k], mag[k])
        est = svc.on_imu(t_list[k], gyro[k], acc[k])
        if est is not None and est.covariance is not None:
            q[k] = est.q_wxyz
            cov[k] = est.covariance
    ok = (
        np.asarray(trial.movement, dtype=bool)
        & np.all(np.isfinite(trial.q_ref), axis=1)
        & np.all(np.isfinite(q), axis=1)
    )
    e = quat_error_earth(q[ok], trial.q_ref[ok])
    P = cov[ok]
    d_tilt = _rotvec(e)[:, :2]
    nees_tilt = np.einsum(
        "ni,ni->n", d_tilt, np.linalg.solve(P[:, :2, :2], d_tilt[..., None])[..., 0]
    )
    e_hc = remove_heading_offset(e, heading_offset(e, np.ones(len(e), dtype=bool)))
    d = _rotvec(e_hc)
    nees_hc = np.einsum("ni,ni->n", d, np.linalg.solve(P, d[..., None])[..., 0])
    sig = np.degrees(np.sqrt(np.diagonal(P, axis1=1, axis2=2)))
    return {
        "trial": trial.name,
        "samples": int(ok.sum()),
        "nees_tilt": float(nees_tilt.mean()),
        "nees_hc": float(nees_hc.mean()),
        "over99_tilt": float(np.mean(nees_tilt > chi2.ppf(0.99, 2))),
        "over99_hc": float(np.mean(nees_hc > chi2.ppf(0.99, 3))),
        "rms_tilt_deg": float(np.degrees(np.sqrt(np.mean(np.sum(d_tilt**2, axis=1) / 2.0)))),
        "rms_heading_hc_deg": float(np.degrees(np.sqrt(np.mean(d[:, 2] ** 2)))),
        "sigma_tilt_deg": float(np.sqrt(np.mean((sig[:, 0] ** 2 + sig[:, 1] ** 2) / 2.0))),
        "sigma_heading_deg": float(np.sqrt(np.mean(sig[:, 2] ** 2))),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--broad", type=Path, default=DATA / "broad")
    p.add_argument("--jobs", type=int, default=2)
    args = p.parse_args(argv)
    t0 = time.monotonic()
    paths = [str(x) for x in list_trials(args.broad)]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = [r for r in pool.map(nees_trial, paths) if r is not None]
    if not rows:
        print(f"no readable BROAD trials under {args.broad}")
        return 1
    keys = ("nees_tilt", "nees_hc", "over99_tilt", "over99_hc")
    mean = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    median = {k: float(np.median([r[k] for r in rows])) for k in keys}
    md = [
        "# Attitude covariance consistency on BROAD (node default, NEES)",
        "",
        f"{len(rows)} trials; ideal mean NEES: 2 (tilt), 3 (heading-aligned); fraction over "
        "the 99 % χ² point: ideally 0.01. Mean / median over trials: "
        f"NEES tilt {mean['nees_tilt']:.1f} / {median['nees_tilt']:.1f}, "
        f"NEES hc {mean['nees_hc']:.1f} / {median['nees_hc']:.1f}; over 99 %: tilt "
        f"{mean['over99_tilt']:.2f}, hc {mean['over99_hc']:.2f}.",
        "",
        table(
            [
                "trial",
                "NEES tilt",
                "NEES hc",
                ">99% tilt",
                ">99% hc",
                "RMS tilt [°]",
                "σ tilt [°]",
                "RMS heading hc [°]",
                "σ heading [°]",
            ],
            [
                [
                    r["trial"],
                    fmt(r["nees_tilt"], 1),
                    fmt(r["nees_hc"], 1),
                    fmt(r["over99_tilt"]),
                    fmt(r["over99_hc"]),
                    fmt(r["rms_tilt_deg"]),
                    fmt(r["sigma_tilt_deg"]),
                    fmt(r["rms_heading_hc_deg"]),
                    fmt(r["sigma_heading_deg"]),
                ]
                for r in rows
            ],
        ),
    ]
    write_result(
        "attitude_nees",
        {"trials": rows, "mean": mean, "median": median, "description": __doc__},
        "\n".join(md),
        seed=0,
        quick=False,
        t_start=t0,
    )
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
