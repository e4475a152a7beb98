"""Scale: bounded fuser vs all-to-all vs centralized EKF for 5-100 robots; bytes; accuracy.

    python bench/scale.py [--quick] [--seed K] [--sizes 5,10,20,50,100] [--accuracy-sizes ...]

Cost (issue 19). Team: N robots at seeded random poses in a 20 m square (headings
uniform), every robot sees every other one (the worst case for a neighbourhood bound).
Every fuser starts with one heading-initialised track per neighbour at its true relative
pose (σ 1 cm / 0.01 rad), so the timed work is steady-state tracking, not
initialisation. One **cycle** = one second of operation of one fuser (robot 1): 20
odometry predictions, 10 scans of all N − 1 neighbours (``Fuser.correct``, σ 1 cm), the
1 Hz lists of all N − 1 peers and its own list built. Two modes, peers in the same mode:

* **bounded** — the shipped defaults (:class:`FuserParams`: neighbourhood k = 8 with
  slack 2, list budget): every list goes through the neighbourhood's sender check
  (``Neighbourhood.admit_sender``) and the fair budget (``ListScheduler``) as in
  ``fuser_node``, and every admitted list is fused and timed;
* **all-to-all** — the thesis (neighbourhood and budget off): up to ``MAX_FUSED`` = 6
  lists are fused and timed per cycle, rotating through the peers, and the time is
  scaled to N − 1 lists.

CPU = ``time.process_time`` of those calls only, median over the cycles. Memory:
tracemalloc of building robot 1's fuser and running one cycle.

Centralized EKF (``relloc_fuser.core.centralized.CentralizedEKF``, §5.2) relative to
robot 1 over the same team: one second of it = 20 predictions + 10 N (N − 1)
corrections (every robot's scan of every neighbour); predict and correct are timed
(median of repeated calls) and scaled to one second. The growth exponent b is the
least-squares slope of log(CPU per second) against log N.

Bandwidth per robot: one relloc_msgs/TrackList per second, size =
``rclpy.serialization.serialize_message`` of the real message built by
``relloc_fuser.msg_conv.track_list_to_msg`` from robot 1's list, float64 (Track) and
float32 (CompactTrack, the node default); raw relay = the robot's 10 Hz scans (one
RangeBearingArray of N − 1 RangeBearing) and 20 Hz nav_msgs/Odometry shipped to a
central node. Payload bytes (CDR), without RTPS/UDP/IP headers.

Accuracy inside the neighbourhood: :func:`accuracy_study` (team runs of
``relloc_fuser.synthetic`` with the node's list path; see its docstring).
"""

from __future__ import annotations

import argparse
import gc
import math
import time
import tracemalloc
from typing import Any

import numpy as np
import psutil
from common import fit_exponent, fmt, table, write_result

from relloc_filters.geometry import rot_z, wrap_angle
from relloc_fuser.core.centralized import CentralizedEKF
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.schedule import ListScheduler
from relloc_fuser.core.tracks import Track

R_MEAS = 1e-4 * np.eye(3)
#: [m] sensing range of the accuracy study's robots
ACC_RANGE = 6.0
#: peer lists fused and timed per cycle; the time is scaled to all N - 1 lists
MAX_FUSED = 6
P0 = np.diag([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-5])


def team(n: int, seed: int) -> dict[int, np.ndarray]:
    rng = np.random.default_rng([seed, n])
    return {
        r: np.array([*rng.uniform(-10, 10, 2), 0.0, rng.uniform(-math.pi, math.pi)])
        for r in range(1, n + 1)
    }


def rel(gl: np.ndarray, gi: np.ndarray) -> np.ndarray:
    """Relative track state x^{l,i} (8,) of a standing robot i seen from l."""
    x = np.zeros(8)
    x[:3] = rot_z(gl[3]).T @ (gi[:3] - gl[:3])
    x[3] = wrap_angle(gi[3] - gl[3])
    return x


#: the shipped defaults (bounded neighbourhood, list budget) and the thesis' all-to-all
MODES = {
    "bounded": FuserParams(),
    "all-to-all": FuserParams(neighbourhood_k=0, list_budget=0.0),
}


def make_fuser(l: int, g: dict[int, np.ndarray], params: FuserParams | None = None) -> Fuser:
    f = Fuser(l, params, seed=l, team=tuple(g), nav_register=False)
    f.advance(0.0)
    for i in g:
        if i != l:
            f.mixtures[i] = [Track(i, rel(g[l], g[i]), P0.copy(), 1.0)]
    return f


def fuser_cycles(n: int, seed: int, cycles: int, mode: str = "bounded") -> dict[str, Any]:
    params = MODES[mode]
    bounded = params.neighbourhood_k > 0 or params.neighbourhood_range > 0.0
    g = team(n, seed)
    rng = np.random.default_rng([seed, n, 1])
    gc.collect()
    tracemalloc.start()
    f1 = make_fuser(1, g, params)
    peers = {j: make_fuser(j, g, params) for j in g if j != 1}
    sched: ListScheduler[Any] = ListScheduler(params.list_budget)
    truth = {i: rel(g[1], g[i])[:3] for i in g if i != 1}
    parts: dict[str, list[float]] = {"odometry": [], "correct": [], "fuse": [], "list": []}
    totals = []
    mem_after_first = 0
    fused = registered = 0
    t = 0.0
    for c in range(cycles):
        tp = tc = tf = tl = 0.0
        for k in range(20):
            t = c + (k + 1) * 0.05
            c0 = time.process_time()
            f1.odometry(t, np.zeros(3), 0.0, 1e-4, 1e-6)
            tp += time.process_time() - c0
            if k % 2 == 1:
                ms = [
                    Measurement(i, z + rng.normal(0.0, 0.01, 3), R_MEAS) for i, z in truth.items()
                ]
                c0 = time.process_time()
                f1.correct(t, ms)
                tc += time.process_time() - c0
        lists = []
        for p in peers.values():
            p.odometry(t, np.zeros(3), 0.0, 1e-4, 1e-6)
            lists.append(p.track_list())
        if bounded:
            # every list: the neighbourhood's sender check, the budget's fair schedule, fuse
            c0 = time.process_time()
            for lst in lists:
                if f1.hood.admit_sender(lst.sender_id, lst.tracks, f1.mixtures, t, commit=False):
                    sched.offer(lst.sender_id, lst, t)
            reps = [f1.fuse(lst) for _, lst in sched.due(t)]
            tf += time.process_time() - c0
        else:
            # fuse MAX_FUSED lists (rotating through the peers), scale to all N - 1
            k0 = (c * MAX_FUSED) % len(lists)
            chosen = [lists[(k0 + j) % len(lists)] for j in range(min(MAX_FUSED, len(lists)))]
            c0 = time.process_time()
            reps = [f1.fuse(lst) for lst in chosen]
            tf += (time.process_time() - c0) * len(lists) / len(chosen)
        fused += len(reps) if bounded else len(lists)
        registered += sum(bool(r.registered) for r in reps)
        c0 = time.process_time()
        own = f1.track_list()
        tl += time.process_time() - c0
        for key, v in zip(parts, (tp, tc, tf, tl)):
            parts[key].append(v)
        totals.append(tp + tc + tf + tl)
        if c == 0:
            mem_after_first = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    # memory of robot 1's fuser alone: build one more and run one cycle under tracemalloc
    gc.collect()
    tracemalloc.start()
    f_alone = make_fuser(1, g, params)
    for k in range(20):
        f_alone.odometry((k + 1) * 0.05, np.zeros(3), 0.0, 1e-4, 1e-6)
    f_alone.correct(1.0, [Measurement(i, z, R_MEAS) for i, z in truth.items()])
    for lst in lists[:MAX_FUSED]:
        f_alone.fuse(lst)
    fuser_bytes = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    return {
        "robots": n,
        "mode": mode,
        "lists_per_cycle_fused": fused / cycles,
        "cpu_s_per_cycle_median": float(np.median(totals)),
        "cpu_s_per_cycle_all": totals,
        "parts_s_median": {k: float(np.median(v)) for k, v in parts.items()},
        "tracks_robot1": f1.n_tracks(),
        "lists_fused_timed": fused,
        "lists_with_global_registration": registered,
        "fuser_memory_kib": fuser_bytes / 1024.0,
        "team_memory_kib_after_first_cycle": mem_after_first / 1024.0,
        "own_list": own,
        "g": g,
    }


def central_cost(n: int, g: dict[int, np.ndarray], seed: int, reps: int) -> dict[str, Any]:
    rng = np.random.default_rng([seed, n, 2])
    gc.collect()
    tracemalloc.start()
    x0 = {i: rel(g[1], g[i])[:4] for i in g if i != 1}
    ce = CentralizedEKF(1, sorted(g), x0, np.eye(4) * 1e-4)
    for r in g:
        ce.set_input(r, np.zeros(3), 0.0, np.array([1e-6] * 3 + [1e-8]))
    ce.predict(0.0)
    t = 0.0
    tp = []
    for _ in range(reps):
        t += 0.05
        c0 = time.process_time()
        ce.predict(t)
        tp.append(time.process_time() - c0)
    pairs = [(l, i) for l in g for i in g if l != i]
    m = min(len(pairs), max(reps * 10, 60))
    idx = rng.choice(len(pairs), size=m, replace=False)
    tc = []
    for k in idx:
        l, i = pairs[int(k)]
        z = rel(g[l], g[i])[:3] + rng.normal(0.0, 0.01, 3)
        c0 = time.process_time()
        ce.correct(l, i, z, R_MEAS)
        tc.append(time.process_time() - c0)
    mem = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    pred, corr = float(np.median(tp)), float(np.median(tc))
    return {
        "predict_s": pred,
        "correct_s": corr,
        "corrections_timed": m,
        "cpu_s_per_second": 20 * pred + 10 * n * (n - 1) * corr,
        "memory_kib": mem / 1024.0,
        "state_dim": 4 * n,
    }


def bandwidth(n: int, own_list: Any) -> dict[str, Any]:
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    from relloc_fuser.msg_conv import track_list_to_msg
    from relloc_msgs.msg import RangeBearing, RangeBearingArray

    tl = track_list_to_msg(own_list, "robot1/base_stabilized")
    tl_bytes = len(serialize_message(tl))
    compact_bytes = len(
        serialize_message(track_list_to_msg(own_list, "robot1/base_stabilized", "float32"))
    )
    rb = RangeBearing()
    rb.header.frame_id = "robot1/base_link"
    rb.observer_id, rb.target_id = 1, 2
    rb.range, rb.azimuth, rb.elevation = 3.0, 0.5, 0.1
    rb_bytes = len(serialize_message(rb))
    arr = RangeBearingArray()
    arr.header.frame_id = "robot1/base_link"
    arr.measurements = [rb] * (n - 1)
    arr_bytes = len(serialize_message(arr))
    od = Odometry()
    od.header.frame_id = "robot1/odom"
    od.child_frame_id = "robot1/base_link"
    od_bytes = len(serialize_message(od))
    return {
        "tracklist_bytes": tl_bytes,
        "tracks_in_list": len(own_list.tracks),
        "wire_bytes_estimate_of_fuser": own_list.wire_bytes(),
        "distributed_msgs_per_s": 1.0,
        "distributed_bytes_per_s": float(tl_bytes),
        "compact_bytes": compact_bytes,
        "compact_bytes_per_s": float(compact_bytes),
        "range_bearing_bytes": rb_bytes,
        "range_bearing_array_bytes": arr_bytes,
        "odometry_bytes": od_bytes,
        "central_batched_msgs_per_s": 10.0 + 20.0,
        "central_batched_bytes_per_s": 10.0 * arr_bytes + 20.0 * od_bytes,
        "central_individual_msgs_per_s": 10.0 * (n - 1) + 20.0,
        "central_individual_bytes_per_s": 10.0 * (n - 1) * rb_bytes + 20.0 * od_bytes,
    }


# ----------------------------------------------------------------------------- accuracy
def accuracy_scenario(n: int, seed: int, t_end: float) -> Any:
    """N robots weaving at 0.2 m/s in a square of 20 m² per robot, sensing within 6 m."""
    from relloc_fuser import synthetic as syn

    rng = np.random.default_rng([seed, n, 3])
    side = math.sqrt(20.0 * n)
    robots = [
        syn.RobotSpec(
            r,
            (*rng.uniform(0.0, side, 2), 0.0, rng.uniform(-math.pi, math.pi)),
            syn.oscillating(0.2, 0.3, float(rng.uniform(6.0, 12.0))),
        )
        for r in range(1, n + 1)
    ]
    return syn.Scenario(robots, t_end=t_end, dt=0.1, meas_every=2, sensing_range=ACC_RANGE)


def accuracy_run(n: int, seed: int, t_end: float, mode: str) -> dict[str, Any]:
    """One team run (relloc_fuser.synthetic) with every fuser in ``mode``; per-pair errors.

    Lists reach a receiver through the node's path: the neighbourhood's sender check, the
    list budget's fair schedule (:class:`ListScheduler`, served at each delivery), then
    ``Fuser.fuse``. Beside it, what a :class:`DeltaEncoder` (0.5 σ, complete list every 5)
    would have sent of each list is counted (the receivers get complete lists).
    """
    from relloc_fuser import synthetic as syn
    from relloc_fuser.core.encoding import DeltaEncoder

    params = MODES[mode]
    sc = accuracy_scenario(n, seed, t_end)
    sched: dict[int, ListScheduler[Any]] = {}
    deltas: dict[int, DeltaEncoder] = {}
    sent = {"complete_tracks": 0, "delta_tracks": 0}

    def deliver(f: Fuser, lst: Any, t: float) -> None:
        s = sched.setdefault(f.id, ListScheduler(params.list_budget))
        if f.hood.admit_sender(lst.sender_id, lst.tracks, f.mixtures, t, commit=False):
            s.offer(lst.sender_id, lst, t)
        for _, x in s.due(t):
            f.fuse(x)
        if f.id == (2 if lst.sender_id == 1 else 1):  # once per broadcast
            enc = deltas.setdefault(lst.sender_id, DeltaEncoder(0.5, full_every=5))
            tracks, _ = enc.encode(lst)
            sent["complete_tracks"] += len(lst.tracks)
            sent["delta_tracks"] += len(tracks)

    c0 = time.process_time()
    res = syn.run(sc, seed, params=params, nav_register=False, record_every=1.0, deliver=deliver)
    cpu = time.process_time() - c0
    hood = {l: set(f.hood.members) for l, f in res.fusers.items()}
    return {
        "samples": res.samples,
        "hood": hood,
        "cpu_fuser_s_per_s": res.cpu_fuser / n / t_end,
        "cpu_wall_s": cpu,
        "tracked_mean": float(np.mean([len(f.mixtures) for f in res.fusers.values()])),
        "delta": sent,
    }


def accuracy_study(sizes: list[int], seed: int, t_end: float, a2a_max: int) -> list[dict]:
    """Errors inside the bounded neighbourhood, bounded beside all-to-all (up to a2a_max)."""
    rows = []
    for n in sizes:
        b = accuracy_run(n, seed, t_end, "bounded")
        a = accuracy_run(n, seed, t_end, "all-to-all") if n <= a2a_max else None
        hood = b["hood"]  # the pairs compared: robot i inside robot l's bounded neighbourhood

        def errors(run: dict[str, Any], hood: dict[int, set[int]] = hood) -> dict[str, float]:
            pos, head = [], []
            for s in run["samples"]:
                if s.t >= 0.5 * t_end and s.i in hood[s.l]:
                    pos.append(float(np.sum(s.err[:2] ** 2)))
                    head.append(float(s.err[3] ** 2))
            return {
                "position_rmse_m": math.sqrt(float(np.mean(pos))) if pos else math.nan,
                "heading_rmse_rad": math.sqrt(float(np.mean(head))) if head else math.nan,
                "samples": len(pos),
            }

        row = {
            "robots": n,
            "bounded": {**errors(b), **{k: b[k] for k in ("cpu_fuser_s_per_s", "tracked_mean")}},
            "neighbourhood_size_mean": float(np.mean([len(m) for m in hood.values()])),
            "delta_tracks_fraction": b["delta"]["delta_tracks"]
            / max(1, b["delta"]["complete_tracks"]),
        }
        if a is not None:
            row["all_to_all"] = {
                **errors(a),
                **{k: a[k] for k in ("cpu_fuser_s_per_s", "tracked_mean")},
            }
        rows.append(row)
        print(f"accuracy N={n}: {row}", flush=True)
    return rows


def _ratio(a: float, b: float) -> str:
    return fmt(a / b, 2) if b and math.isfinite(b) else "–"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="1 cycle per size, N up to 20, accuracy N = 5, 10 over 10 s (default 3 cycles, "
        "N up to 100, accuracy N = 5-40 over 16 s)",
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sizes", default="", help="default 5,10,20,50,100 (quick: 5,10,20)")
    ap.add_argument("--accuracy-sizes", default="", help="default 5,10,20,40 (quick: 5,10)")
    ap.add_argument(
        "--all-to-all-max",
        type=int,
        default=50,
        help="largest N of the all-to-all cost runs (default 50: at 100 robots one all-to-all "
        "cycle and the 400-state centralized EKF take minutes)",
    )
    ap.add_argument(
        "--accuracy-seconds", type=float, default=0.0, help="team run length (default 12, quick 10)"
    )
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    sizes = [int(x) for x in (a.sizes or ("5,10,20" if a.quick else "5,10,20,50,100")).split(",")]
    acc_sizes = [
        int(x) for x in (a.accuracy_sizes or ("5,10" if a.quick else "5,10,20,40")).split(",")
    ]
    cycles = 1 if a.quick else 3
    rows: list[dict[str, Any]] = []
    for n in sizes:
        row: dict[str, Any] = {"robots": n}
        for mode in MODES:
            if mode == "all-to-all" and n > a.all_to_all_max:
                continue
            fr = fuser_cycles(n, a.seed, cycles, mode)
            g = fr.pop("g")
            fr["bandwidth"] = bandwidth(n, fr.pop("own_list"))
            row[mode] = fr
        row["central"] = central_cost(n, g, a.seed, 5 if a.quick else 20)
        row["rss_mib"] = psutil.Process().memory_info().rss / 2**20
        rows.append(row)
        b, c = row["bounded"], row.get("all-to-all", {"cpu_s_per_cycle_median": math.nan})
        print(
            f"N={n}: bounded {b['cpu_s_per_cycle_median'] * 1e3:.1f} ms/s, all-to-all "
            f"{c['cpu_s_per_cycle_median'] * 1e3:.1f} ms/s, central "
            f"{row['central']['cpu_s_per_second'] * 1e3:.1f} ms/s, list "
            f"{b['bandwidth']['compact_bytes']} B",
            flush=True,
        )
    acc_t = a.accuracy_seconds or (10.0 if a.quick else 12.0)
    acc = accuracy_study(acc_sizes, a.seed, acc_t, a2a_max=20)
    ns = [r["robots"] for r in rows]
    ns_a = [r["robots"] for r in rows if "all-to-all" in r]

    def cpu(mode: str) -> list[float]:
        return [r[mode]["cpu_s_per_cycle_median"] for r in rows if mode in r]

    ex = {
        "bounded_fuser_cpu": fit_exponent(ns, cpu("bounded")),
        "bounded_team_cpu": fit_exponent(ns, [c * n for c, n in zip(cpu("bounded"), ns)]),
        "all_to_all_fuser_cpu": fit_exponent(ns_a, cpu("all-to-all")),
        "all_to_all_team_cpu": fit_exponent(ns_a, [c * n for c, n in zip(cpu("all-to-all"), ns_a)]),
        "central_cpu": fit_exponent(ns, [r["central"]["cpu_s_per_second"] for r in rows]),
        "bounded_fuser_memory": fit_exponent(ns, [r["bounded"]["fuser_memory_kib"] for r in rows]),
        "central_memory": fit_exponent(ns, [r["central"]["memory_kib"] for r in rows]),
        "bounded_bytes": fit_exponent(
            ns, [r["bounded"]["bandwidth"]["compact_bytes_per_s"] for r in rows]
        ),
        "all_to_all_bytes": fit_exponent(
            ns_a,
            [
                r["all-to-all"]["bandwidth"]["distributed_bytes_per_s"]
                for r in rows
                if r.get("all-to-all")
            ],
        ),
        "central_bytes": fit_exponent(
            ns, [r["bounded"]["bandwidth"]["central_batched_bytes_per_s"] for r in rows]
        ),
    }
    cpu_rows = []
    nan_a2a = {
        "cpu_s_per_cycle_median": math.nan,
        "bandwidth": {"distributed_bytes_per_s": math.nan},
    }
    for r in rows:
        b, c, ce = r["bounded"], r.get("all-to-all", nan_a2a), r["central"]
        p = b["parts_s_median"]
        cpu_rows.append(
            [
                r["robots"],
                fmt(b["cpu_s_per_cycle_median"] * 1e3, 1),
                f"{p['odometry'] * 1e3:.0f} / {p['correct'] * 1e3:.0f} / {p['fuse'] * 1e3:.0f}",
                f"{b['lists_per_cycle_fused']:.0f} / {b['tracks_robot1']}",
                fmt(c["cpu_s_per_cycle_median"] * 1e3, 1),
                fmt(ce["cpu_s_per_second"] * 1e3, 1),
                _ratio(b["cpu_s_per_cycle_median"], ce["cpu_s_per_second"]),
                _ratio(c["cpu_s_per_cycle_median"], ce["cpu_s_per_second"]),
                fmt(b["fuser_memory_kib"], 0),
                fmt(ce["memory_kib"], 0),
            ]
        )
    bw_rows = []
    for r in rows:
        bb, cb = r["bounded"]["bandwidth"], r.get("all-to-all", nan_a2a)["bandwidth"]
        raw = bb["central_batched_bytes_per_s"]
        bw_rows.append(
            [
                r["robots"],
                f"{raw:.0f}",
                f"{cb['distributed_bytes_per_s']:.0f}",
                f"{bb['distributed_bytes_per_s']:.0f}",
                f"{bb['compact_bytes_per_s']:.0f} ({bb['tracks_in_list']} tracks)",
                _ratio(raw, cb["distributed_bytes_per_s"]),
                _ratio(raw, bb["compact_bytes_per_s"]),
            ]
        )
    acc_rows = []
    for r in acc:
        b, c = r["bounded"], r.get("all_to_all")
        acc_rows.append(
            [
                r["robots"],
                fmt(r["neighbourhood_size_mean"], 1),
                f"{fmt(b['position_rmse_m'] * 1e3, 1)} / {fmt(b['heading_rmse_rad'] * 1e3, 1)}",
                f"{fmt(c['position_rmse_m'] * 1e3, 1)} / {fmt(c['heading_rmse_rad'] * 1e3, 1)}"
                if c
                else "not run",
                f"{_ratio(b['position_rmse_m'], c['position_rmse_m'])} / "
                f"{_ratio(b['heading_rmse_rad'], c['heading_rmse_rad'])}"
                if c
                else "–",
                f"{fmt(b['cpu_fuser_s_per_s'] * 1e3, 0)} / "
                + (fmt(c["cpu_fuser_s_per_s"] * 1e3, 0) if c else "–"),
                f"{fmt(b['tracked_mean'], 1)} / " + (fmt(c["tracked_mean"], 1) if c else "–"),
                fmt(r["delta_tracks_fraction"], 2),
            ]
        )
    at20 = next((r for r in rows if r["robots"] == 20), None)
    verdict = []
    verdict.append(
        f"one bounded fuser's CPU ∝ N^{ex['bounded_fuser_cpu']:.2f} over N = {ns} "
        f"(required ≤ 1.1; all-to-all N^{ex['all_to_all_fuser_cpu']:.2f})"
    )
    if at20 is not None:
        cb = at20["bounded"]["cpu_s_per_cycle_median"] / at20["central"]["cpu_s_per_second"]
        bw = at20["bounded"]["bandwidth"]
        rb = bw["central_batched_bytes_per_s"] / bw["compact_bytes_per_s"]
        verdict.append(f"at N = 20 bounded / centralized CPU {cb:.3f} (required ≤ 0.1)")
        verdict.append(f"raw-measurement relay / bounded compact bytes {rb:.1f} (required ≥ 10)")
    worst = [
        max(
            r["bounded"]["position_rmse_m"] / r["all_to_all"]["position_rmse_m"],
            r["bounded"]["heading_rmse_rad"] / r["all_to_all"]["heading_rmse_rad"],
        )
        for r in acc
        if "all_to_all" in r
    ]
    if worst:
        verdict.append(
            f"inside the neighbourhood the worst bounded / all-to-all RMSE ratio is "
            f"{max(worst):.2f} (required ≤ 1.10)"
        )
    md = "\n".join(
        [
            "# Scale: bounded neighbourhood vs all-to-all vs centralized EKF, "
            f"N = {ns[0]}-{ns[-1]}; bytes on /relloc/tracks; accuracy inside the neighbourhood",
            "",
            "One fuser cycle = 1 s of robot 1's fuser: 20 odometry predictions, 10 scans of "
            "all N − 1 neighbours (everyone sees everyone: the worst case for a bound), the "
            "1 Hz lists of all N − 1 peers, own list built; CPU (process time) median of "
            f"{cycles} cycles. **bounded** = the shipped defaults (neighbourhood k = "
            f"{MODES['bounded'].neighbourhood_k} + slack {MODES['bounded'].neighbourhood_slack}, "
            f"list budget {MODES['bounded'].list_budget:g}/s): every list goes through the "
            "sender check and the fair schedule, every admitted list is fused and timed; peers "
            "are bounded too. **all-to-all** = neighbourhood off (the thesis), up to N = "
            f"{a.all_to_all_max}: {MAX_FUSED} lists fused and timed per cycle, scaled to "
            "N − 1. Centralized = 20 "
            "predictions + 10·N·(N − 1) corrections per second of the §5.2 EKF (timed per "
            "call, scaled). Memory: tracemalloc of one fuser after one cycle.",
            "",
            table(
                [
                    "robots",
                    "bounded CPU ms/s",
                    "odometry / correct / fuse",
                    "lists fused / tracks",
                    "all-to-all CPU ms/s",
                    "centralized CPU ms/s",
                    "bounded / centralized",
                    "all-to-all / centralized",
                    "bounded memory KiB",
                    "centralized memory KiB",
                ],
                cpu_rows,
            ),
            "",
            "Growth exponents b (∝ N^b, least squares over N = "
            f"{ns}): bounded fuser CPU {ex['bounded_fuser_cpu']:.2f}, bounded team (N fusers) "
            f"{ex['bounded_team_cpu']:.2f}; all-to-all fuser {ex['all_to_all_fuser_cpu']:.2f}, "
            f"team {ex['all_to_all_team_cpu']:.2f}; centralized EKF {ex['central_cpu']:.2f}; "
            f"bounded fuser memory {ex['bounded_fuser_memory']:.2f}, centralized memory "
            f"{ex['central_memory']:.2f}.",
            "",
            "Bytes/s per robot (payload CDR by rclpy.serialization of real messages, no RTPS/"
            "UDP/IP headers): raw relay = the robot's 10 Hz scans of all N − 1 neighbours as "
            "RangeBearingArray + 20 Hz odometry shipped to a central node; the distributed "
            "schemes send one TrackList a second: all-to-all in the original float64 Track "
            "form, bounded in float64 and in the compact float32 CompactTrack form (σ + "
            "correlations, relloc_fuser.core.encoding).",
            "",
            table(
                [
                    "robots",
                    "raw relay",
                    "all-to-all float64",
                    "bounded float64",
                    "bounded float32 (default)",
                    "raw / all-to-all",
                    "raw / bounded float32",
                ],
                bw_rows,
            ),
            "",
            f"Bytes/s growth exponents: bounded float32 {ex['bounded_bytes']:.2f}, all-to-all "
            f"{ex['all_to_all_bytes']:.2f}, raw relay {ex['central_bytes']:.2f}.",
            "",
            "Accuracy inside the neighbourhood (relloc_fuser.synthetic team runs, seed "
            f"{a.seed}): N robots weaving at 0.2 m/s in a square of 20 m² per robot, each "
            f"measuring the robots within {ACC_RANGE:g} m (σ 1 cm / 2 mrad, P_D 0.9) at 5 Hz, "
            "odometry 10 Hz, lists 1 Hz, "
            f"{acc_t:g} s; errors of robot l's estimate of robot i over the "
            "second half, for the pairs with i inside l's bounded neighbourhood at the end "
            "(the same pairs in both runs). Position / heading RMSE in mm / mrad; CPU of one "
            "fuser in the team [ms/s]; the last column is the fraction of tracks a delta "
            "encoder (0.5 σ, complete list every 5) would have sent (the runs use complete "
            "lists).",
            "",
            table(
                [
                    "robots",
                    "neighbourhood size",
                    "bounded pos / heading",
                    "all-to-all pos / heading",
                    "bounded / all-to-all",
                    "CPU per fuser bounded / all-to-all",
                    "robots tracked bounded / all-to-all",
                    "delta tracks / complete",
                ],
                acc_rows,
            ),
            "",
            "Judged: " + "; ".join(verdict) + ".",
        ]
    )
    out = {
        "what": __doc__,
        "sizes": ns,
        "cycles": cycles,
        "rows": rows,
        "accuracy": acc,
        "exponents": ex,
        "verdict": verdict,
    }
    write_result("scale", out, md, seed=a.seed, quick=a.quick, t_start=t_start)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
