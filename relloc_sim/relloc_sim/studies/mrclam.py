"""Real data: UTIAS MRCLAM (dataset 6 by default), every robot a fuser exchanging at 1 Hz.

Only robot-to-robot range/bearing (camera, barcode identity) and odometry are
used; Vicon is the truth. Noise figures come from the data, not from tuning
on the result:

* σ_r, σ_α: robust (1.4826·MAD) spread of the robot-robot measurement
  residuals against Vicon (``relloc_sim.mrclam.residuals``), the same rule on
  any sub-dataset;
* odometry noise as spectral densities q_v [m²/s], q_ω [rad²/s]: robust
  variance of the drift of odometry integrated over 1 s windows against
  Vicon, divided by 1 s (a per-sample spread of odometry minus the Vicon
  twist would miss the correlated part and make every filter overconfident).

Odometry (~67 Hz) is averaged in 50 ms bins (the integrated motion is kept,
the per-sample variance scales with the bin). Mis-detections are left in the
data: the fusers gate them (P_G) and the centralized EKF rejects innovations
beyond the χ²₃ 99.9 % gate. The centralized EKF (§5.2) runs once per
reference robot on *all* robots' odometry and measurements, initialized at
Vicon; the fusers start knowing nothing about each other.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from relloc_filters.geometry import polar_to_cartesian_cov, rot_z, wrap_angle
from relloc_fuser.core.centralized import CentralizedEKF
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams
from relloc_sim.mrclam.loader import MrclamDataset, load_dataset
from relloc_sim.mrclam.residuals import MAD_TO_SIGMA, compute_residuals, outlier_mask

MAX_POSITION_STD = 3.0  # [m] a track is dropped beyond this (arena ~ 6 m x 8 m)
DEFAULT_DIR = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "mrclam"


def _robust(e: np.ndarray) -> float:
    return float(MAD_TO_SIGMA * np.median(np.abs(e - np.median(e))))


def noise_figures(ds: MrclamDataset) -> dict[str, float]:
    """σ_r [m], σ_α [rad] of robot-robot measurements, σ_v [m/s], σ_ω [rad/s] of odometry."""
    res = compute_residuals(ds, "robots")
    inl = ~outlier_mask(res)
    # odometry: spectral densities from the drift of odometry integrated over T = 1 s
    # windows against Vicon (captures the correlated, biased part that a per-sample
    # spread misses): q = Var(e_T) / T
    es, eth = [], []
    T = 1.0
    for r in ds.robots.values():
        t = r.odom_t
        dt = np.diff(t, append=t[-1])
        s_cum = np.concatenate([[0.0], np.cumsum(r.odom_v * dt)])[:-1]
        th_cum = np.concatenate([[0.0], np.cumsum(r.odom_w * dt)])[:-1]
        starts = np.arange(t[0] + 1.0, t[-1] - T - 1.0, T)
        xy0, th0, ok0 = r.truth_at(starts)
        xy1, th1, ok1 = r.truth_at(starts + T)
        ok = ok0 & ok1
        i0, i1 = np.searchsorted(t, starts), np.searchsorted(t, starts + T)
        ds_odo = s_cum[np.clip(i1, 0, t.size - 1)] - s_cum[np.clip(i0, 0, t.size - 1)]
        dth_odo = th_cum[np.clip(i1, 0, t.size - 1)] - th_cum[np.clip(i0, 0, t.size - 1)]
        d = xy1 - xy0
        along = d[:, 0] * np.cos(th0) + d[:, 1] * np.sin(th0)
        es.append((ds_odo - along)[ok])
        eth.append(np.asarray(wrap_angle(dth_odo - (th1 - th0)))[ok])
    q_v = _robust(np.concatenate(es)) ** 2 / T
    q_w = _robust(np.concatenate(eth)) ** 2 / T
    return {
        "sigma_r": _robust(res.range_res[inl]),
        "sigma_alpha": _robust(res.bearing_res[inl]),
        "q_v": q_v,
        "q_omega": q_w,
        "outlier_fraction": float(np.mean(~inl)),
        "n_robot_measurements": len(res),
    }


def run_mrclam(
    directory: str | Path, t_max: float | None = None, rate: float = 1.0, central: bool = True
) -> dict[str, Any]:
    ds = load_dataset(directory)
    nf = noise_figures(ds)
    t0 = ds.start_time
    t_end = ds.end_time - t0 if t_max is None else min(t_max, ds.end_time - t0)
    ids = sorted(ds.robots)
    # odometry in 50 ms bins
    bin_dt = 0.05
    events: list[tuple[float, int, int, tuple[float, ...]]] = []  # (t, kind, robot, data)
    for rid, d in ds.robots.items():
        t_odom = d.odom_t - t0
        k = np.floor(t_odom / bin_dt).astype(int)
        sel = (t_odom >= 0) & (t_odom <= t_end)
        for kb in np.unique(k[sel]):
            m = k == kb
            n = int(m.sum())
            v_mean, w_mean = float(d.odom_v[m].mean()), float(d.odom_w[m].mean())
            events.append((float(kb + 1) * bin_dt, 0, rid, (v_mean, w_mean, n)))
        tm = d.meas_t - t0
        for j in range(tm.size):
            subj = int(d.meas_subject[j])
            if subj in ds.robots and subj != rid and 0.0 <= tm[j] <= t_end:
                events.append(
                    (float(tm[j]), 1, rid, (subj, float(d.meas_range[j]), float(d.meas_bearing[j])))
                )
    events.sort(key=lambda e: (e[0], e[1], e[2]))
    # a bin's velocity variance whose spectral density (var · bin_dt) is q
    var_v = nf["q_v"] / bin_dt
    var_w = nf["q_omega"] / bin_dt
    var_r, var_a = nf["sigma_r"] ** 2, nf["sigma_alpha"] ** 2
    # iRobot Create: differential drive, so the neighbours' v_y = v_z = 0 (a fact, not tuning)
    params = FuserParams(default_var_v=var_v, default_var_omega=var_w, nonholonomic_var=1e-4)
    fusers = {r: Fuser(r, params, seed=r, team=tuple(ids)) for r in ids}
    for f in fusers.values():
        f.max_position_std = MAX_POSITION_STD

    def truth(t: float) -> dict[int, np.ndarray | None]:
        out: dict[int, np.ndarray | None] = {}
        for r, d in ds.robots.items():
            xy, th, ok = d.truth_at(np.array([t + t0]))
            out[r] = np.array([xy[0, 0], xy[0, 1], 0.0, th[0]]) if ok[0] else None
        return out

    def rel(gl: np.ndarray, gi: np.ndarray) -> np.ndarray:
        x = np.zeros(4)
        x[:3] = rot_z(gl[3]).T @ (gi[:3] - gl[:3])
        x[3] = wrap_angle(gi[3] - gl[3])
        return x

    centrals: dict[int, CentralizedEKF] = {}
    if central:
        g0 = truth(0.0)
        t_init = 0.0
        while any(v is None for v in g0.values()):
            t_init += 0.1
            g0 = truth(t_init)
        for l in ids:
            gl = g0[l]
            assert gl is not None
            x0 = {i: rel(gl, g) for i, g in g0.items() if i != l and g is not None}
            c = CentralizedEKF(l, ids, x0, np.diag([1e-4, 1e-4, 1e-6, 1e-4]))
            c.predict(t_init)
            centrals[l] = c
    gate = float(chi2.ppf(0.999, 3))
    next_tx = 1.0
    next_eval = 5.0
    err: dict[str, dict[tuple[int, int], list[np.ndarray]]] = {"fuser": {}, "central": {}}
    present: dict[tuple[int, int], list[bool]] = {}
    rejected_central = 0
    cpu_f = cpu_c = 0.0
    for t, kind, r, data in events:
        while t >= next_tx:
            c0 = time.process_time()
            lists = [fusers[s].track_list(next_tx) for s in ids]
            for lst in lists:
                for q in ids:
                    if q != lst.sender_id:
                        fusers[q].fuse(lst)
            cpu_f += time.process_time() - c0
            next_tx += 1.0 / rate
        while t >= next_eval:
            g = truth(next_eval)
            for l in ids:
                fusers[l].advance(next_eval)
                est = fusers[l].estimates()
                for i in ids:
                    if i == l or g[l] is None or g[i] is None:
                        continue
                    xt = rel(g[l], g[i])  # type: ignore[arg-type]
                    e = est.get(i)
                    present.setdefault((l, i), []).append(e is not None)
                    if e is not None:
                        d = e.x[:4] - xt
                        d[3] = wrap_angle(d[3])
                        err["fuser"].setdefault((l, i), []).append(d)
                    if l in centrals:
                        centrals[l].predict(next_eval)
                        xc, _ = centrals[l].estimate(i)
                        d = xc - xt
                        d[3] = wrap_angle(d[3])
                        err["central"].setdefault((l, i), []).append(d)
            next_eval += 1.0
        if kind == 0:
            v, w = float(data[0]), float(data[1])
            c0 = time.process_time()
            fusers[r].odometry(t, np.array([v, 0.0, 0.0]), w, var_v, var_w)
            cpu_f += time.process_time() - c0
            c0 = time.process_time()
            for c in centrals.values():
                old = c.u[r]
                q_u = np.array([var_v, 1e-8, 1e-8, var_w]) * bin_dt
                c.set_input(r, 0.5 * (old[:3] + np.array([v, 0, 0])), 0.5 * (old[3] + w), q_u)
                c.predict(t)
                c.set_input(r, np.array([v, 0.0, 0.0]), w, q_u)
            cpu_c += time.process_time() - c0
        else:
            subj = int(data[0])
            z, R = polar_to_cartesian_cov(float(data[1]), float(data[2]), 0.0, var_r, var_a, var_a)
            c0 = time.process_time()
            fusers[r].correct(t, [Measurement(int(subj), z, R)])
            cpu_f += time.process_time() - c0
            c0 = time.process_time()
            for c in centrals.values():
                c.predict(t)
                if not c.correct(r, int(subj), z, R, gate=gate):
                    rejected_central += 1
            cpu_c += time.process_time() - c0

    def summary(e: dict[tuple[int, int], list[np.ndarray]], t_skip: int) -> dict[str, Any]:
        rows = {}
        for k, v in sorted(e.items()):
            a = np.array(v[t_skip:]) if len(v) > t_skip else np.array(v)
            if a.size == 0:
                continue
            rows[f"{k[0]}-{k[1]}"] = {
                "rmse_position_m": float(np.sqrt(np.mean(np.sum(a[:, :2] ** 2, axis=1)))),
                "rmse_heading_rad": float(np.sqrt(np.mean(a[:, 3] ** 2))),
                "n": len(a),
            }
        return rows

    fs = summary(err["fuser"], 30)
    cs = summary(err["central"], 30)
    cover = {f"{k[0]}-{k[1]}": float(np.mean(v)) for k, v in present.items()}
    return {
        "dataset": str(directory),
        "duration_s": t_end,
        "noise_figures": nf,
        "exchange_rate_hz": rate,
        "fuser": fs,
        "centralized": cs,
        "track_coverage": cover,
        "centralized_rejected_measurements": rejected_central,
        "cpu_s": {"fusers": cpu_f, "centralized": cpu_c},
        "note": "RMSE over 1 Hz samples after the first 30 s; pairs without a track at a "
        "sample are counted in track_coverage, not in the RMSE",
    }
