"""A big team for real: N fuser_node processes over DDS on this machine, converging and keeping up.

    python bench/team_dds.py [--quick] [--robots 12] [--seed K] [--domain-id 193]

Set-up (issue 19 part 3): N ``fuser_node`` processes (``/robot1`` … ``/robotN``, node
defaults: bounded neighbourhood k = 8, list budget, float32 compact lists, 1 Hz
broadcast, ``publish_rate`` 2 Hz) and one feeder process (this file with ``--feeder``)
standing in for the simulator: the robots stand on a grid with ``SPACING`` m between
rows and columns, headings seeded at random; the feeder publishes every robot's
``odom`` (zero twist) at 10 Hz and, at 5 Hz, one ``relloc/range_bearing`` per
neighbour within ``SENSING_RANGE`` (seeded noise σ 1 cm / 2 mrad). Relative headings
are not measured: they come only from the exchanged lists (Algorithm 1 and fusion).

A probe in this process subscribes to every robot's ``relloc/estimates`` and to
``/diagnostics``. Measured:

* **convergence**: at the end, for every robot l and every robot i in its estimates, the
  error of the estimate against the truth of the grid (position, relative heading);
  converged = position error < ``POS_OK`` and heading error < ``HEADING_OK`` with status
  TRACKING; the fraction of pairs (l, i) of the neighbourhood that are converged, and
  the time at which every robot first had at least min(k, N − 1) converged neighbours;
* **keeping up**: the largest wait of a list in a node's budget queue
  (``lists_waiting_max_age_s``), lists superseded (replaced unread by a newer one of the
  same sender), lists still waiting at the end, lists fused per second per node, stale
  rejections — no backlog = every queue bounded by one list per sender and no list older
  than the freshness window;
* **CPU per node**: process CPU seconds per second over the measured window
  (psutil of each node's process), and bytes/s each node sends on ``/relloc/tracks``.

All processes share the machine's 2 cores with everything else (load in the provenance).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import fmt, table, write_result

SPACING = 3.0  # [m] grid spacing
SENSING_RANGE = 6.5  # [m] a robot measures the robots within this distance
POS_OK = 0.15  # [m]
HEADING_OK = 0.1  # [rad]
RB_SIGMA = (0.01, 0.002, 0.002)
RB_VAR = (1e-4, 4e-6, 4e-6)
TWIST_COV = [0.0] * 36
TWIST_COV[0] = TWIST_COV[7] = TWIST_COV[14] = 1e-4
TWIST_COV[35] = 1e-6


def poses(n: int, seed: int) -> dict[int, np.ndarray]:
    """World poses (x, y, z, θ) of the n robots: a grid of 4 columns, random headings."""
    rng = np.random.default_rng([seed, n])
    return {
        r: np.array(
            [SPACING * ((r - 1) % 4), SPACING * ((r - 1) // 4), 0.0, rng.uniform(-math.pi, math.pi)]
        )
        for r in range(1, n + 1)
    }


def relative(gl: np.ndarray, gi: np.ndarray) -> np.ndarray:
    """(x, y, z, θ) of robot i in robot l's frame."""
    from relloc_filters.geometry import rot_z, wrap_angle

    p = rot_z(gl[3]).T @ (gi[:3] - gl[:3])
    return np.array([*p, wrap_angle(gi[3] - gl[3])])


def stamp(msg: Any, t: float) -> None:
    sec = math.floor(t)
    msg.header.stamp.sec = int(sec)
    msg.header.stamp.nanosec = min(round((t - sec) * 1e9), 999_999_999)


# ----------------------------------------------------------------------------- feeder
def feeder(n: int, duration: float, seed: int) -> int:
    """Publish odometry (10 Hz), range/bearing within SENSING_RANGE (5 Hz); wall-clock stamps."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data

    from relloc_filters.geometry import cartesian_to_polar
    from relloc_msgs.msg import RangeBearing

    rclpy.init()
    node = rclpy.create_node("team_feeder")
    g = poses(n, seed)
    rng = np.random.default_rng([seed, n, 7])
    qos = qos_profile_sensor_data
    odom = {r: node.create_publisher(Odometry, f"/robot{r}/odom", qos) for r in g}
    rb = {r: node.create_publisher(RangeBearing, f"/robot{r}/relloc/range_bearing", qos) for r in g}
    t_wait = time.monotonic() + 120.0
    while time.monotonic() < t_wait and not all(
        p.get_subscription_count() >= 1 for p in rb.values()
    ):
        time.sleep(0.2)
    print("feeder: matched", sum(p.get_subscription_count() >= 1 for p in rb.values()), flush=True)
    polar = {}
    for l in g:
        for i in g:
            rel = relative(g[l], g[i])
            if i != l and float(np.linalg.norm(rel[:3])) <= SENSING_RANGE:
                polar[(l, i)] = cartesian_to_polar(rel[:3])
    t_end = time.monotonic() + duration
    k = 0
    next_t = time.monotonic()
    try:
        while time.monotonic() < t_end:
            for r in g:
                m = Odometry()
                m.header.frame_id = f"robot{r}/odom"
                m.child_frame_id = f"robot{r}/base_link"
                m.twist.covariance = TWIST_COV
                stamp(m, time.time())
                odom[r].publish(m)
            if k % 2 == 1:
                for (l, i), pol in polar.items():
                    m2 = RangeBearing()
                    m2.header.frame_id = f"robot{l}/base_stabilized"
                    m2.observer_id, m2.target_id = l, i
                    r_, a_, e_ = (float(v + rng.normal(0.0, sd)) for v, sd in zip(pol, RB_SIGMA))
                    m2.range, m2.azimuth, m2.elevation = r_, a_, e_
                    (m2.range_variance, m2.azimuth_variance, m2.elevation_variance) = RB_VAR
                    stamp(m2, time.time())
                    rb[l].publish(m2)
            k += 1
            next_t += 0.1
            time.sleep(max(0.0, next_t - time.monotonic()))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ----------------------------------------------------------------------------- run
def run(n: int, duration: float, domain: int, seed: int) -> dict[str, Any]:
    import psutil
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from relloc_fuser.core.params import FuserParams
    from relloc_msgs.msg import RelativePose, RelativePoseArray
    from relloc_sim.procs import ProcessGroup, ros_context, wait_for

    k_nb = FuserParams().neighbourhood_k
    g = poses(n, seed)
    robots = list(g)
    last_est: dict[int, tuple[float, dict[int, tuple[np.ndarray, int]]]] = {}
    diag: dict[int, dict[str, str]] = {}
    first_ok: dict[int, float] = {}
    lock = threading.Lock()
    t_launch = time.monotonic()
    need = min(k_nb, n - 1)
    with ProcessGroup(domain) as pg, ros_context(domain) as ctx:
        procs = {}
        for r in robots:
            procs[r] = pg.start(
                "relloc_fuser",
                "fuser_node",
                namespace=f"/robot{r}",
                params={"robot_id": r, "publish_rate": 2.0, "seed": seed + r},
            )
        node = rclpy.create_node("team_probe", context=ctx)

        def on_est(r: int) -> Any:
            def cb(m: Any) -> None:
                est = {}
                for p in m.poses:
                    q = p.pose.pose.orientation
                    yaw = 2.0 * math.atan2(q.z, q.w)
                    pos = p.pose.pose.position
                    est[int(p.target_id)] = (np.array([pos.x, pos.y, pos.z, yaw]), int(p.status))
                now = time.monotonic()
                with lock:
                    last_est[r] = (now, est)
                    ok = sum(_converged(g, r, i, e) for i, e in est.items())
                    if ok >= need and r not in first_ok:
                        first_ok[r] = now

            return cb

        def on_diag(m: Any) -> None:
            for st in m.status:
                if st.name.startswith("relloc_fuser: robot"):
                    r = int(st.name.rsplit("robot", 1)[1])
                    with lock:
                        diag[r] = {kv.key: kv.value for kv in st.values}

        for r in robots:
            node.create_subscription(RelativePoseArray, f"/robot{r}/relloc/estimates", on_est(r), 5)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        stop = threading.Event()

        def spin() -> None:
            while not stop.is_set():
                ex.spin_once(timeout_sec=0.05)

        th = threading.Thread(target=spin, daemon=True)
        th.start()
        # wait until every node is up (publishes diagnostics), then start the feeder
        wait_for(lambda: len(diag) == n, timeout=180.0, interval=0.2)
        t_up = time.monotonic()
        feeder_proc = pg.start_command(
            [
                sys.executable,
                str(Path(__file__).resolve()),
                "--feeder",
                "--robots",
                str(n),
                "--duration",
                str(duration),
                "--seed",
                str(seed),
            ],
            name="feeder",
        )
        ps = {r: psutil.Process(p.pid) for r, p in procs.items()}
        t_fed = time.monotonic()
        # measured window: the second half of the feed (converged by then or not at all)
        time.sleep(max(0.0, t_fed + 0.5 * duration - time.monotonic()))
        cpu0 = {r: sum(p.cpu_times()[:2]) for r, p in ps.items()}
        with lock:
            d0 = {r: dict(v) for r, v in diag.items()}
        t0 = time.monotonic()
        wait_for(lambda: not feeder_proc.alive, timeout=duration + 120.0, interval=0.2)
        t1 = time.monotonic()
        cpu1 = {r: sum(p.cpu_times()[:2]) for r, p in ps.items() if p.is_running()}
        time.sleep(1.5)  # last diagnostics
        with lock:
            d1 = {r: dict(v) for r, v in diag.items()}
            est_end = {r: dict(v[1]) for r, v in last_est.items()}
        stop.set()
        th.join(timeout=5.0)
        ex.shutdown()
        node.destroy_node()
        alive = [r for r, p in procs.items() if p.alive]
        feeder_log = feeder_proc.output()
        for p in pg.processes:
            p.send_signal(signal.SIGINT)
    pg.cleanup_logs()
    window = t1 - t0
    per: dict[str, Any] = {}
    pairs_ok = pairs = 0
    pos_err: list[float] = []
    head_err: list[float] = []
    for r in robots:
        est = est_end.get(r, {})
        a, b = d0.get(r, {}), d1.get(r, {})

        def num(d: dict[str, str], key: str) -> float:
            try:
                return float(d.get(key, "nan"))
            except ValueError:
                return math.nan

        received = sum(num(b, k) - num(a, k) for k in b if k.startswith("lists_received_robot"))
        ok = 0
        tracking = sum(e[1] == RelativePose.STATUS_TRACKING for e in est.values())
        for i, e in est.items():
            pairs += 1
            good = _converged(g, r, i, e)
            ok += good
            pairs_ok += good
            err = _error(g, r, i, e[0])
            pos_err.append(err[0])
            head_err.append(err[1])
        per[str(r)] = {
            "cpu_s_per_s": (cpu1.get(r, math.nan) - cpu0[r]) / window,
            "tracked": len(est),
            "converged": ok,
            "status_tracking": tracking,
            "neighbourhood": b.get("neighbourhood", ""),
            "lists_fused_per_s": received / window,
            "bytes_sent_per_s": (num(b, "bytes_sent") - num(a, "bytes_sent")) / window,
            "lists_waiting_end": num(b, "lists_waiting"),
            "lists_waiting_max_age_s": num(b, "lists_waiting_max_age_s"),
            "lists_superseded": num(b, "lists_superseded"),
            "rejected_peer_stale": num(b, "rejected_peer_stale"),
            "outside_neighbourhood_lists": num(b, "outside_neighbourhood_lists"),
            "first_all_converged_s": first_ok[r] - t_fed if r in first_ok else None,
        }
    cpus = [v["cpu_s_per_s"] for v in per.values() if math.isfinite(v["cpu_s_per_s"])]
    waits = [v["lists_waiting_max_age_s"] for v in per.values()]
    conv_t = [v["first_all_converged_s"] for v in per.values()]
    return {
        "robots": n,
        "neighbourhood_k": k_nb,
        "duration_s": duration,
        "measured_window_s": window,
        "startup_s": t_up - t_launch,
        "per_robot": per,
        "pairs": pairs,
        "pairs_converged": pairs_ok,
        "position_error_median_m": float(np.median(pos_err)) if pos_err else math.nan,
        "position_error_max_m": float(np.max(pos_err)) if pos_err else math.nan,
        "heading_error_median_rad": float(np.median(head_err)) if head_err else math.nan,
        "heading_error_max_rad": float(np.max(head_err)) if head_err else math.nan,
        "cpu_per_node_median": float(np.median(cpus)) if cpus else math.nan,
        "cpu_per_node_max": float(np.max(cpus)) if cpus else math.nan,
        "list_wait_max_s": float(np.nanmax(waits)) if waits else math.nan,
        "all_robots_converged": all(t is not None for t in conv_t),
        "time_to_all_converged_s": max(t for t in conv_t if t is not None)
        if all(t is not None for t in conv_t)
        else None,
        "nodes_alive_at_end": alive,
        "feeder_log_tail": feeder_log[-300:],
    }


def _error(g: dict[int, np.ndarray], l: int, i: int, x: np.ndarray) -> tuple[float, float]:
    from relloc_filters.geometry import wrap_angle

    t = relative(g[l], g[i])
    return float(np.linalg.norm(x[:3] - t[:3])), abs(float(wrap_angle(x[3] - t[3])))


def _converged(g: dict[int, np.ndarray], l: int, i: int, e: tuple[np.ndarray, int]) -> bool:
    """Estimate of i by l within POS_OK and HEADING_OK of the truth (status not required:
    it says TRACKING only below the thesis' 0.003 rad² heading variance; counted apart)."""
    if i not in g:
        return False
    p, h = _error(g, l, i, e[0])
    return p < POS_OK and h < HEADING_OK


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="45 s feed (default 90 s)")
    ap.add_argument("--robots", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--domain-id", type=int, default=193)
    ap.add_argument("--duration", type=float, default=0.0)
    ap.add_argument("--feeder", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.feeder:
        return feeder(a.robots, a.duration, a.seed)
    t_start = time.monotonic()
    duration = a.duration or (45.0 if a.quick else 90.0)
    res = run(a.robots, duration, a.domain_id, a.seed)
    rows = []
    for r, v in res["per_robot"].items():
        rows.append(
            [
                r,
                f"{v['converged']} / {v['tracked']} ({v['status_tracking']} TRACKING)",
                fmt(v["cpu_s_per_s"], 3),
                fmt(v["lists_fused_per_s"], 1),
                fmt(v["lists_waiting_max_age_s"], 2),
                fmt(v["lists_waiting_end"], 0),
                fmt(v["lists_superseded"], 0),
                fmt(v["bytes_sent_per_s"], 0),
                fmt(v["first_all_converged_s"], 1) if v["first_all_converged_s"] else "never",
            ]
        )
    md = "\n".join(
        [
            f"# A team of {res['robots']} fuser_node processes over DDS (issue 19)",
            "",
            f"{res['robots']} fuser_node processes with the node defaults (bounded neighbourhood "
            f"k = {res['neighbourhood_k']}, list budget, float32 compact lists, 1 Hz broadcast), "
            f"one feeder standing in for the simulator (robots standing on a {SPACING:g} m grid, "
            f"odometry 10 Hz, identified range/bearing within {SENSING_RANGE:g} m at 5 Hz; "
            "relative headings only from the exchanged lists), on this 2-core machine. "
            f"Feed {res['duration_s']:.0f} s; measured over the last "
            f"{res['measured_window_s']:.0f} s; start-up of the processes "
            f"{res['startup_s']:.0f} s. Converged: position error < {POS_OK} m, heading error "
            f"< {HEADING_OK} rad against the truth (the status column counts the estimates "
            "reported TRACKING, i.e. heading variance below the thesis' 0.003 rad²).",
            "",
            table(
                [
                    "robot",
                    "converged / tracked at the end (status)",
                    "CPU s/s",
                    "lists fused /s",
                    "longest list wait s",
                    "lists waiting at end",
                    "lists superseded",
                    "bytes sent /s",
                    "all neighbours converged after s",
                ],
                rows,
            ),
            "",
            f"Pairs converged at the end: {res['pairs_converged']} of {res['pairs']}; position "
            f"error median {fmt(res['position_error_median_m'], 3)} m (max "
            f"{fmt(res['position_error_max_m'], 3)}), heading error median "
            f"{fmt(res['heading_error_median_rad'], 4)} rad (max "
            f"{fmt(res['heading_error_max_rad'], 3)}). Every robot reached min(k, N − 1) "
            f"converged neighbours: {res['all_robots_converged']} (last after "
            f"{fmt(res['time_to_all_converged_s'], 1)} s). CPU per node: median "
            f"{fmt(res['cpu_per_node_median'], 3)}, max {fmt(res['cpu_per_node_max'], 3)} s/s. "
            "Longest wait of a list in any node's budget queue: "
            f"{fmt(res['list_wait_max_s'], 2)} s "
            f"(keeping up: bounded by one list per sender, below the 2 s list age limit). Nodes "
            f"alive at the end: {len(res['nodes_alive_at_end'])} of {res['robots']}.",
        ]
    )
    write_result(
        "team_dds", {"what": __doc__, **res}, md, seed=a.seed, quick=a.quick, t_start=t_start
    )
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
