"""relative_pose_node on MRCLAM: one tracker per robot, scored against Vicon (issue 14, item 5).

Every robot runs the core of ``relative_pose_node``
(:class:`relloc_filters.core.relpose.tracker.RelPoseTracker`) configured from the
node's shipped ``config/relative_pose_node.yaml`` (the node only translates
messages to these calls, thesis ch. 4). Each tracker gets, in stamp order:

* its own odometry (v, ω) at the rate it was logged, shifted by the calibrated
  odometry latency (the figure the fusers of :mod:`relloc_sim.mrclam_eval` use);
* its robot-to-robot range/bearing sightings in its base frame (elevation 0),
  their variances from the calibration record (``Calibration.robot_noise``, with
  the AR(1) inflation), as a sensor driver would fill RangeBearing's variance
  fields; misread barcodes and outliers are *not* screened (the node's own gate
  must cope);
* with ``target_velocities="track_lists"``: every neighbour's velocity as the
  fusers exchange it in their TrackLists (the sender's own navigation-track
  velocity v, ω, at the exchange rate, from its odometry; see
  :meth:`relloc_filters.core.relpose.tracker.RelPoseTracker.on_target_velocity`).

At 1 Hz (the evaluation samples of :mod:`relloc_sim.mrclam_eval`) the tracker's
estimates (what ``relloc/relative_poses`` carries at that time) are scored against
Vicon in the observer's zero-roll-pitch frame {L*}: relative position (x, y, z = 0
for planar robots of equal height) and heading θ. Figures: coverage (samples with a
published estimate of the pair / samples with both robots in Vicon), position and
heading RMSE over all published estimates and over those reported TRACKING, the
fraction more than 90° off, and the ANEES over (x, y, z, θ) (4 dof, ideal 4),
pooled over all samples and the median of the ordered pairs' ANEES.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from relloc_filters.core.relpose.tracker import (
    STATUS_LOST,
    STATUS_TRACKING,
    RelPoseTracker,
    TrackerConfig,
)
from relloc_filters.geometry import wrap_angle

FloatArray = NDArray[np.float64]

#: status names as in relloc_msgs/RelativePose
STATUS_NAMES = ("converging", "tracking", "unobservable", "lost")
#: values of ``target_velocities``
TARGET_VELOCITIES = ("none", "track_lists")


def shipped_config(path: str | Path | None = None) -> TrackerConfig:
    """TrackerConfig from relative_pose_node's parameter file (default: the shipped one).

    Node-only parameters (robot id, rates, frames, topics) are ignored; array
    parameters become tuples; ``holonomic_target_ids`` [0] means none.
    """
    import dataclasses

    import yaml

    if path is None:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory("relloc_filters")) / "config"
        path = path / "relative_pose_node.yaml"
    doc = yaml.safe_load(Path(path).read_text())
    params = doc["/**"]["ros__parameters"]
    names = {f.name for f in dataclasses.fields(TrackerConfig)}
    kw: dict[str, Any] = {}
    for k, v in params.items():
        if k not in names:
            continue
        kw[k] = tuple(v) if isinstance(v, list) else v
    kw["holonomic_target_ids"] = tuple(int(i) for i in kw.get("holonomic_target_ids", ()) if i > 0)
    return TrackerConfig(**kw)


def run_relpose(
    ds: Any,
    calib: Any,
    t_end: float,
    sample_times: FloatArray,
    config: TrackerConfig | None = None,
    target_velocities: str = "none",
    exchange_rate: float = 1.0,
) -> dict[str, Any]:
    """Run one tracker per robot over ``ds`` up to ``t_end`` [s, Unix]; score at ``sample_times``.

    Returns ``{"samples": {(l, i): list of (t, e (4,), P (4, 4), status)}, "counters":
    {robot: tracker counters}, "n_truth": {(l, i): samples with both in Vicon}}``;
    e = estimate − truth over (x, y, z, θ) in {L*} of robot l, θ wrapped.
    """
    from relloc_sim.mrclam_eval import _relative, _truth_pose

    if target_velocities not in TARGET_VELOCITIES:
        raise ValueError(f"target_velocities must be one of {TARGET_VELOCITIES}")
    cfg = config or shipped_config()
    ids = sorted(ds.robots)
    trackers = {rid: RelPoseTracker(cfg) for rid in ids}
    K_ODOM, K_RR, K_EXCH, K_SAMPLE = range(4)
    ev_t, ev_k, ev_r, ev_i = [], [], [], []
    for rid in ids:
        r = ds.robots[rid]
        m = r.odom_t + calib.latency <= t_end
        ev_t.append(r.odom_t[m] + calib.latency)
        ev_k.append(np.full(int(m.sum()), K_ODOM))
        ev_r.append(np.full(int(m.sum()), rid))
        ev_i.append(np.flatnonzero(m))
        s = r.meas_subject
        sel = (s >= 1) & (s <= 5) & (s != rid) & (r.meas_t <= t_end)
        ev_t.append(r.meas_t[sel])
        ev_k.append(np.full(int(sel.sum()), K_RR))
        ev_r.append(np.full(int(sel.sum()), rid))
        ev_i.append(np.flatnonzero(sel))
    t0 = min(float(r.odom_t[0]) for r in ds.robots.values())
    extra = [(np.asarray(sample_times, dtype=float), K_SAMPLE)]
    if target_velocities == "track_lists":
        extra.append((np.arange(t0 + 1.0 / exchange_rate, t_end, 1.0 / exchange_rate), K_EXCH))
    for arr, kind in extra:
        ev_t.append(arr)
        ev_k.append(np.full(arr.size, kind))
        ev_r.append(np.zeros(arr.size, dtype=int))
        ev_i.append(np.arange(arr.size))
    T = np.concatenate(ev_t)
    Kk = np.concatenate(ev_k)
    Rr = np.concatenate(ev_r)
    Ii = np.concatenate(ev_i)
    order = np.lexsort((Kk, T))
    last_u: dict[int, tuple[float, float, float]] = {}
    samples: dict[tuple[int, int], list[tuple[float, FloatArray, FloatArray, int]]] = {
        (l, i): [] for l in ids for i in ids if l != i
    }
    n_truth: Counter[tuple[int, int]] = Counter()
    for e in order:
        t, kind, rid, k = float(T[e]), int(Kk[e]), int(Rr[e]), int(Ii[e])
        if kind == K_ODOM:
            r = ds.robots[rid]
            v, w = float(r.odom_v[k]), float(r.odom_w[k])
            trackers[rid].on_odom(t, [v, 0.0, 0.0], [0.0, 0.0, w])
            last_u[rid] = (t, v, w)
        elif kind == K_RR:
            r = ds.robots[rid]
            rng, b = float(r.meas_range[k]), float(r.meas_bearing[k])
            var_r, var_b = calib.robot_noise(rng)
            trackers[rid].on_range_bearing(
                t, int(r.meas_subject[k]), rng, b, 0.0, var_r, var_b, var_b
            )
        elif kind == K_EXCH:
            # each robot's TrackList carries its own velocity (odometry, §5.3); its
            # variance: the odometry PSD over the exchange period
            for sender, (_, v, w) in last_u.items():
                Rv = np.diag([calib.q_v * exchange_rate, calib.q_v * exchange_rate, 1e-4])
                for rid2, tr in trackers.items():
                    if rid2 != sender and sender in tr.tracks:
                        tr.on_target_velocity(
                            t, sender, [v, 0.0, 0.0], w, Rv, calib.q_omega * exchange_rate
                        )
        else:
            truth = {j: _truth_pose(ds, j, t) for j in ids}
            for l, tr in trackers.items():
                gl = truth[l]
                if gl is None:
                    continue
                published = {est.target_id: est for est in tr.estimates(t)}
                for i in ids:
                    gi = truth[i]
                    if i == l or gi is None:
                        continue
                    n_truth[(l, i)] += 1
                    est = published.get(i)
                    if est is None:
                        continue
                    err = est.x[:4] - _relative(gl, gi)
                    err[3] = float(wrap_angle(err[3]))
                    samples[(l, i)].append((t, err, est.P[:4, :4].copy(), int(est.status)))
    return {
        "samples": samples,
        "n_truth": dict(n_truth),
        "counters": {str(rid): tr.counters() for rid, tr in trackers.items()},
    }


def _stats(rows: list[tuple[float, FloatArray, FloatArray, int]]) -> dict[str, Any]:
    if not rows:
        return {"n": 0}
    E = np.array([r[1] for r in rows])
    P = np.array([r[2] for r in rows])
    nees = np.array([float(e @ np.linalg.solve(p, e)) for e, p in zip(E, P, strict=True)])
    i3 = [0, 1, 3]
    nees3 = np.array(
        [
            float(e[i3] @ np.linalg.solve(p[np.ix_(i3, i3)], e[i3]))
            for e, p in zip(E, P, strict=True)
        ]
    )
    return {
        "n": len(rows),
        "rmse_position": float(np.sqrt(np.mean(np.sum(E[:, :2] ** 2, axis=1)))),
        "rmse_heading": float(np.sqrt(np.mean(E[:, 3] ** 2))),
        "fraction_heading_over_90deg": float(np.mean(np.abs(E[:, 3]) > 0.5 * math.pi)),
        "anees": float(np.mean(nees)),
        "anees_xy_theta": float(np.mean(nees3)),
        "mean_heading_std": float(np.mean(np.sqrt(P[:, 3, 3]))),
    }


def summarize_relpose(res: dict[str, Any]) -> dict[str, Any]:
    """Per ordered pair and pooled figures of :func:`run_relpose` (see the module docstring)."""
    pairs: dict[str, Any] = {}
    pooled: list[Any] = []
    for (l, i), rows in sorted(res["samples"].items()):
        n = res["n_truth"].get((l, i), 0)
        d = _stats(rows)
        d["coverage"] = len(rows) / n if n else 0.0
        d["tracking"] = _stats([r for r in rows if r[3] == STATUS_TRACKING])
        d["status_counts"] = dict(Counter(STATUS_NAMES[r[3]] for r in rows))
        pairs[f"{l}->{i}"] = d
        pooled.extend(rows)
    n_all = sum(res["n_truth"].values())
    anees_pairs = [d["anees"] for d in pairs.values() if d["n"] > 0]
    summary = _stats(pooled)
    summary.update(
        {
            "coverage": len(pooled) / n_all if n_all else 0.0,
            "coverage_not_lost": (sum(1 for r in pooled if r[3] != STATUS_LOST) / n_all)
            if n_all
            else 0.0,
            "anees_median_of_pairs": float(np.median(anees_pairs)) if anees_pairs else math.nan,
            "tracking": _stats([r for r in pooled if r[3] == STATUS_TRACKING]),
            "status_counts": dict(Counter(STATUS_NAMES[r[3]] for r in pooled)),
        }
    )
    init: Counter[str] = Counter()
    for c in res["counters"].values():
        init.update({k: v for k, v in c.items() if "initialis" in k or "pending" in k})
    return {"pooled": summary, "pairs": pairs, "initialisation_counters": dict(init)}


def markdown_relpose(s: dict[str, Any], label: str = "") -> list[str]:
    """Lines of the report section on relative_pose_node."""

    def f(v: Any, d: int = 3) -> str:
        return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{d}f}"

    p = s["pooled"]
    tr = p.get("tracking", {})
    return [
        "",
        f"## relative_pose_node (IEKF, shipped YAML){label}",
        "",
        "One tracker per robot (the node's core, relloc_filters.core.relpose.tracker), fed its "
        "own odometry and its robot sightings in stamp order; scored at 1 Hz against Vicon in "
        "the observer's zero-roll-pitch frame (relloc_sim.mrclam_relpose).",
        "",
        "| | coverage | position RMSE [m] | heading RMSE [rad] | > 90° off | "
        "ANEES pooled (4 dof) | ANEES median of pairs |",
        "|---|---|---|---|---|---|---|",
        f"| all published | {f(p.get('coverage'), 2)} | {f(p.get('rmse_position'))} | "
        f"{f(p.get('rmse_heading'))} | {f(p.get('fraction_heading_over_90deg'), 2)} | "
        f"{f(p.get('anees'), 2)} | {f(p.get('anees_median_of_pairs'), 2)} |",
        f"| reported TRACKING | {f(tr.get('n', 0) / max(p.get('n', 1), 1), 2)} of published | "
        f"{f(tr.get('rmse_position'))} | {f(tr.get('rmse_heading'))} | "
        f"{f(tr.get('fraction_heading_over_90deg'), 2)} | {f(tr.get('anees'), 2)} | |",
        "",
        "Status counts: "
        + ", ".join(f"{k} {v}" for k, v in sorted(p.get("status_counts", {}).items()))
        + "; initialisation counters: "
        + ", ".join(f"{k} {v}" for k, v in sorted(s.get("initialisation_counters", {}).items()))
        + ".",
    ]


def main(argv: list[str] | None = None) -> int:
    """``python -m relloc_sim.mrclam_relpose DATASET --split first|second`` (the section alone)."""
    import argparse
    import json

    from relloc_sim.mrclam.loader import load_dataset
    from relloc_sim.mrclam_eval import calibrate, crop

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("--split", choices=("first", "second"), default=None)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--target-velocities", choices=TARGET_VELOCITIES, default="none")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    ds = load_dataset(args.dataset)
    length = ds.end_time - ds.start_time
    half = 0.5 * length
    window = (0.0, length + 1.0)
    if args.split == "first":
        calib, window = calibrate(crop(ds, 0.0, half)), (half, length + 1.0)
    elif args.split == "second":
        calib, window = calibrate(crop(ds, half, length + 1.0)), (0.0, half)
    else:
        calib = calibrate(ds)
    t_end = ds.end_time if args.duration is None else ds.start_time + args.duration
    t0 = min(float(r.odom_t[0]) for r in ds.robots.values())
    ts = np.arange(t0 + 0.5, t_end, 1.0)
    ts = ts[(ts >= ds.start_time + window[0]) & (ts < ds.start_time + window[1])]
    import dataclasses

    cfg = shipped_config()
    for kv in args.set:
        name, _, val = kv.partition("=")
        cfg = dataclasses.replace(cfg, **{name: type(getattr(cfg, name))(float(val))})
    res = run_relpose(ds, calib, t_end, ts, cfg, args.target_velocities)
    s = summarize_relpose(res)
    print("\n".join(markdown_relpose(s)))
    if args.json:
        Path(args.json).write_text(json.dumps(s, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["TARGET_VELOCITIES", "markdown_relpose", "run_relpose", "shipped_config"]
