"""Latency over DDS: measurement publish → estimate publish, 5 estimator processes on one machine.

    python bench/latency_dds.py [--quick] [--seed K] [--domain-id 191]

Set-up (real processes, Fast DDS, ROS_DOMAIN_ID 190-199, all configurations one after the
other on ``--domain-id``): five estimator processes of one kind (``/robot1`` … ``/robot5``)
and one feeder process (this file with ``--feeder``) that publishes, for every robot, its
``odom`` at 20 Hz and one ``relloc/range_bearing`` per neighbour at 10 Hz (five robots
standing on a circle of 4 m, seeded noise σ 1 cm / 2 mrad; no ``imu/data``: both nodes
then level assuming flat ground, which is exact here). Every message is stamped with the
wall clock just before ``publish()``; both nodes run on message stamps, so the estimates
they publish carry the stamp of the newest input they have applied (odometry included).

Configurations (the estimators under test):

* ``fuser_node`` (relloc_fuser, ``broadcast_rate`` 1 Hz, exchanging on ``/relloc/tracks``),
  ``relloc/estimates`` at ``publish_rate`` 10 Hz (the default) and 50 Hz (the maximum),
  node defaults (``fusion: relay``: CI plus the measurement-relay filter, which rewinds and
  replays the increments the team sends at 10 Hz on ``/relloc/increments``), and again with
  ``fusion: ci`` (covariance intersection alone) at 10 Hz and on update;
* ``relative_pose_node`` (relloc_filters, the per-robot relative pose filter of thesis
  ch. 4: IEKF, node defaults, no communicated target velocities),
  ``relloc/relative_poses`` at ``publish_rate`` 10 Hz (the default). A target gets a
  filter after the 1 s initialisation window (``init_window``); the warm-up covers it.

Both publish on a ``publish_rate`` timer, or with ``publish_rate`` 0 from the callback of
every measurement (rows "0 (on update)"). Measured per configuration:

* **end-to-end**: for every measurement of robot l about i (seen by this process' own
  subscriber on ``/robotl/relloc/range_bearing``), the wall time from its publish (its
  stamp) to the reception here of the first estimate message of robot l that contains
  target i and has stamp ≥ the measurement's (the first estimate that includes it) —
  transport in, processing, timer wait, transport out; p50, p99, and the spread of the
  per-robot medians;
* **transport**: measurement publish → reception by this process' subscriber (a stand-in
  for the node's own reception; same host, same QoS);
* **processing** (in-process, no DDS, library timing): ``Fuser.correct`` of one identified
  measurement in a 5-robot team (``relloc_fuser.core.fuser``); for the relative pose
  filter, ``RelPoseTracker.on_range_bearing`` of one fix of an established target
  (checks, levelling, predict + position update + non-holonomic pseudo-measurement),
  ``on_odom`` and ``estimates`` of the 4 targets (``relloc_filters.core.relpose.tracker``)
  on the feeder's streams in data time; p50/p99;
* sanity: estimates per second per robot over the measured window, the ordered pairs
  (l, i) present in robot l's estimates after warm-up, nodes alive at the end.

The timer wait is on [0, 1/publish_rate], so end-to-end ≈ transport + processing + timer
wait + transport out. At 10 Hz the feeder and the timers keep a nearly fixed phase, so a
robot's wait is nearly constant and uniform only across robots and runs: p50 of 5 robots
is noisy, p99 is not. With ``publish_rate`` 0 there is no timer wait: end-to-end p99 −
transport p99 is processing, the executor and transport out (issue 15 asks for ≤ 2 ms).
``--quick`` runs the 10 Hz and on-update configurations only (no 50 Hz, no CI at 10 Hz).
All processes share the machine's 2 cores with everything else running (load average in
the provenance line).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from common import fmt, table, write_result

N_ROBOTS = 5
RADIUS = 4.0


def positions() -> dict[int, np.ndarray]:
    return {
        r: np.array(
            [
                RADIUS * math.cos(2 * math.pi * r / N_ROBOTS),
                RADIUS * math.sin(2 * math.pi * r / N_ROBOTS),
                0.0,
                2 * math.pi * r / N_ROBOTS + 0.5,
            ]
        )
        for r in range(1, N_ROBOTS + 1)
    }


def true_polar() -> dict[tuple[int, int], np.ndarray]:
    """(observer l, target i) -> true (range, azimuth, elevation) of i in l's body frame."""
    from relloc_filters.geometry import cartesian_to_polar, rot_z

    g = positions()
    return {
        (l, i): cartesian_to_polar(rot_z(g[l][3]).T @ (g[i][:3] - g[l][:3]))
        for l in g
        for i in g
        if i != l
    }


# odometry twist covariance (row-major 6x6): planar velocity measured, roll/pitch rate rows 0
TWIST_COV = [0.0] * 36
TWIST_COV[0] = TWIST_COV[7] = TWIST_COV[14] = 1e-4
TWIST_COV[35] = 1e-6
RB_SIGMA = (0.01, 0.002, 0.002)  # feeder noise of range [m], azimuth, elevation [rad]
RB_VAR = (1e-4, 4e-6, 4e-6)  # variances it reports


def noisy_fix(rng: np.random.Generator, polar: np.ndarray) -> tuple[float, float, float]:
    r, a, e = (float(v + rng.normal(0.0, sd)) for v, sd in zip(polar, RB_SIGMA, strict=True))
    return r, a, e


def stamp(msg: Any, t: float) -> None:
    sec = math.floor(t)
    msg.header.stamp.sec = int(sec)
    msg.header.stamp.nanosec = min(round((t - sec) * 1e9), 999_999_999)


def to_sec(st: Any) -> float:
    return float(st.sec) + 1e-9 * float(st.nanosec)


# ----------------------------------------------------------------------------- feeder
def feeder(duration: float, seed: int) -> int:
    """Publish odometry (20 Hz) and range/bearing (10 Hz) for every robot, wall-clock stamped."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data

    from relloc_msgs.msg import RangeBearing

    rclpy.init()
    node = rclpy.create_node("latency_feeder")
    g = positions()
    rng = np.random.default_rng(seed)
    qos = qos_profile_sensor_data
    odom = {r: node.create_publisher(Odometry, f"/robot{r}/odom", qos) for r in g}
    rb = {r: node.create_publisher(RangeBearing, f"/robot{r}/relloc/range_bearing", qos) for r in g}
    # wait for the fuser_nodes (and the benchmark's subscriber) to match
    t_wait = time.monotonic() + 60.0
    while time.monotonic() < t_wait and not all(
        p.get_subscription_count() >= 2 for p in rb.values()
    ):
        time.sleep(0.1)
    print("feeder: matched", {r: p.get_subscription_count() for r, p in rb.items()}, flush=True)
    rel = true_polar()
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
                for (l, i), polar in rel.items():
                    m2 = RangeBearing()
                    m2.header.frame_id = f"robot{l}/base_stabilized"
                    m2.observer_id, m2.target_id = l, i
                    m2.range, m2.azimuth, m2.elevation = noisy_fix(rng, polar)
                    (m2.range_variance, m2.azimuth_variance, m2.elevation_variance) = RB_VAR
                    stamp(m2, time.time())
                    rb[l].publish(m2)
            k += 1
            next_t += 0.05
            time.sleep(max(0.0, next_t - time.monotonic()))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ----------------------------------------------------------------------------- measure
@dataclass(frozen=True)
class NodeSpec:
    """One estimator executable under test, started once per robot in ``/robotN``."""

    label: str
    package: str
    executable: str
    output: str  # topic (relative to /robotN) of its RelativePoseArray estimates
    params: Callable[[int, float, int], dict[str, Any]]  # (robot, publish_rate, seed) -> params


FUSER = NodeSpec(
    "fuser_node",
    "relloc_fuser",
    "fuser_node",
    "relloc/estimates",
    lambda r, rate, seed: {
        "robot_id": r,
        "publish_rate": rate,
        "broadcast_rate": 1.0,
        "seed": seed + r,
    },
)
#: the same with the thesis' covariance intersection alone (``fusion: ci``; the node's
#: default is ``relay``, whose filter rewinds and replays the team's increments)
FUSER_CI = NodeSpec(
    "fuser_node (fusion ci)",
    "relloc_fuser",
    "fuser_node",
    "relloc/estimates",
    lambda r, rate, seed: {**FUSER.params(r, rate, seed), "fusion": "ci"},
)
RELPOSE = NodeSpec(
    "relative_pose_node",
    "relloc_filters",
    "relative_pose_node",
    "relloc/relative_poses",
    lambda r, rate, seed: {"robot_id": r, "publish_rate": rate},
)


#: what a per-message trace of InputStreams and a profile of one node showed (issue 15
#: item 4, session 8); not re-measured by this script
WHERE_THE_TIME_GOES = (
    "Where the time goes (measured with a per-message trace of `InputStreams` and a "
    "profile of one node, not by this script): no input is held. Each message wakes the "
    "executor, everything already waiting is applied in stamp order, and on update the "
    "estimate goes out from that callback. The gap to transport is CPU: five nodes of one "
    "kind ask more of the two shared cores than they get, so messages queue and each waits "
    "for the ones before it (callbacks busy 65-85 % of wall time in traced on-update runs, "
    "batches of 5-19 inputs). `relative_pose_node`: a still target (heading unknown) re-fitted "
    "its window on every fix, integrating the own motion step by step (4-5 ms a fix "
    "in-process before 65d9d7c, ~1.3 ms after at load 3); what remains a message is the "
    "time-ordered IEKF prediction and update and, per publish, the estimate of every target. "
    "`fuser_node` with `fusion: relay` (the default since 1b8ebb8): for every estimate "
    "published, the relay filter rewinds to the last snapshot before the oldest time the "
    "increments received since the last one change and replays the team's events from there "
    "(96 % of the node's time in a profile at 6d8efe5, when the replayed span grew to 9.5 s "
    "as the nodes fell behind; since 3880384 it is bounded, `relay_max_delay` 1 s). "
    "In-process, 5 library fusers fed like this benchmark: 140-200 ms CPU per second of "
    "data per robot, half of it the relay filter's joint EKF (its prediction and correction, "
    "each event ~1.4-1.9 times with the replays); five such nodes still ask more of the two "
    "shared cores than they get at this load; the `fusion: ci` rows are the node without it. "
    "Since the lean joint EKF (correction on the ≤ 7 columns of P a sighting touches, "
    "prediction from index layouts built once per team; estimates equal to 2e-14) the "
    "relay filter of one robot costs 79-81 ms CPU per second of data in "
    "`bench/relay_replay.py` (142-181 ms before, interleaved runs at load 13-14)."
)


def percentiles(x: list[float]) -> dict[str, Any]:
    if not x:
        return {"n": 0}
    a = np.asarray(x) * 1e3
    return {
        "n": int(a.size),
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "mean_ms": float(a.mean()),
        "max_ms": float(a.max()),
    }


def run_config(
    spec: NodeSpec, publish_rate: float, duration: float, warmup: float, domain: int, seed: int
) -> dict[str, Any]:
    """Five ``spec`` processes and the feeder on ``domain``; latencies after ``warmup``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    from relloc_msgs.msg import RangeBearing, RelativePoseArray
    from relloc_sim.procs import ProcessGroup, ros_context, wait_for

    robots = range(1, N_ROBOTS + 1)
    # measurement: (stamp, reception here, target id); estimate: (stamp, reception, targets)
    meas: dict[int, list[tuple[float, float, int]]] = {r: [] for r in robots}
    est: dict[int, list[tuple[float, float, frozenset[int]]]] = {r: [] for r in robots}
    last_status: dict[int, dict[int, int]] = {r: {} for r in robots}
    lock = threading.Lock()
    t_launch = time.monotonic()
    with ProcessGroup(domain) as pg, ros_context(domain) as ctx:
        for r in robots:
            pg.start(
                spec.package,
                spec.executable,
                namespace=f"/robot{r}",
                params=spec.params(r, publish_rate, seed),
            )
        # the feeder starts publishing once every node and this probe have matched
        feeder_proc = pg.start_command(
            [
                sys.executable,
                str(Path(__file__).resolve()),
                "--feeder",
                "--duration",
                str(duration + warmup),
                "--seed",
                str(seed),
            ],
            name="feeder",
        )
        node = rclpy.create_node("latency_probe", context=ctx)

        def on_rb(r: int) -> Any:
            def cb(m: Any) -> None:
                now = time.time()
                with lock:
                    meas[r].append((to_sec(m.header.stamp), now, int(m.target_id)))

            return cb

        def on_est(r: int) -> Any:
            def cb(m: Any) -> None:
                now = time.time()
                ids = frozenset(int(p.target_id) for p in m.poses)
                with lock:
                    est[r].append((to_sec(m.header.stamp), now, ids))
                    last_status[r] = {int(p.target_id): int(p.status) for p in m.poses}

            return cb

        for r in robots:
            node.create_subscription(
                RangeBearing, f"/robot{r}/relloc/range_bearing", on_rb(r), qos_profile_sensor_data
            )
            node.create_subscription(RelativePoseArray, f"/robot{r}/{spec.output}", on_est(r), 100)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        stop = threading.Event()

        def spin() -> None:
            while not stop.is_set():
                ex.spin_once(timeout_sec=0.05)

        th = threading.Thread(target=spin, daemon=True)
        th.start()
        wait_for(lambda: any(meas.values()), timeout=90.0, interval=0.05)
        t_fed = time.monotonic()
        wait_for(lambda: not feeder_proc.alive, timeout=duration + warmup + 90.0, interval=0.2)
        time.sleep(0.5)
        t_end = time.monotonic()
        stop.set()
        th.join(timeout=5.0)
        ex.shutdown()
        node.destroy_node()
        feeder_log = feeder_proc.output()
        alive = [p.name for p in pg.processes if p.alive and p.name != "feeder"]
        node_logs = {
            p.name: p.output()[-300:] for p in pg.processes if p.name != "feeder" and not p.alive
        }
        # SIGINT to all at once: ProcessGroup.stop_all then waits for each in turn
        for p in pg.processes:
            p.send_signal(signal.SIGINT)
    pg.cleanup_logs()
    phases = {
        "start_to_first_measurement": t_fed - t_launch,
        "feeding": t_end - t_fed,
        "shutdown": time.monotonic() - t_end,
    }
    e2e: list[float] = []
    e2e_robot: dict[str, float] = {}
    transport: list[float] = []
    unmatched = overtaken = 0
    pairs: dict[str, float] = {}
    for r in robots:
        ms = sorted(meas[r])
        es = sorted(est[r], key=lambda e: (e[0], e[1]))
        if not ms:
            continue
        t_first = ms[0][0] + warmup
        after = [e for e in es if e[0] >= t_first]
        # per neighbour: the estimates that contain it, by stamp
        by_target: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for i in robots:
            if i == r:
                continue
            sel = [e for e in es if i in e[2]]
            by_target[i] = (np.array([e[0] for e in sel]), np.array([e[1] for e in sel]))
            pairs[f"{r}->{i}"] = sum(i in e[2] for e in after) / max(len(after), 1)
        mine: list[float] = []
        for s, rx, i in ms:
            if s < t_first or i not in by_target:
                continue
            transport.append(rx - s)
            es_t, es_rx = by_target[i]
            j = int(np.searchsorted(es_t, s - 2e-9))
            if j < len(es_t):
                mine.append(es_rx[j] - s)
                overtaken += bool(es_rx[j] < rx)
            else:
                unmatched += 1
        e2e += mine
        if mine:
            e2e_robot[str(r)] = float(np.median(mine)) * 1e3
    n_est = sum(len(v) for v in est.values())
    # estimate rate over the measured window (warm-up end → last measurement received)
    rates = []
    for r in robots:
        if meas[r]:
            a, b = min(m[0] for m in meas[r]) + warmup, max(m[1] for m in meas[r])
            rates.append(sum(a <= e[1] <= b for e in est[r]) / max(b - a, 1e-9))
    return {
        "node": spec.label,
        "publish_rate_hz": publish_rate,
        "duration_s": duration,
        "warmup_s": warmup,
        "end_to_end": percentiles(e2e),
        "end_to_end_p50_ms_per_robot": e2e_robot,
        "transport": percentiles(transport),
        "unmatched_measurements": unmatched,
        "matched_estimate_received_before_probe_saw_measurement": overtaken,
        "estimates_received": n_est,
        "estimate_rate_hz_per_robot": float(np.mean(rates)) if rates else 0.0,
        "measurements_seen": sum(len(v) for v in meas.values()),
        # fraction of the estimates after warm-up that contain the pair's target
        "pair_coverage_after_warmup": pairs,
        "last_status_per_robot": {str(r): last_status[r] for r in robots},
        "nodes_alive_at_end": alive,
        "wall_phases_s": phases,
        "dead_node_log_tails": node_logs,
        "feeder_log_tail": feeder_log[-500:],
    }


def processing_fuser(seed: int, n: int) -> dict[str, Any]:
    """Library time of Fuser.correct for one identified measurement, 5-robot team."""
    from relloc_filters.geometry import rot_z, wrap_angle
    from relloc_fuser.core.fuser import Fuser, Measurement
    from relloc_fuser.core.tracks import Track

    g = positions()
    f = Fuser(1, seed=seed, team=tuple(g), nav_register=False)
    f.advance(0.0)
    for i in g:
        if i != 1:
            x = np.zeros(8)
            x[:3] = rot_z(g[1][3]).T @ (g[i][:3] - g[1][:3])
            x[3] = wrap_angle(g[i][3] - g[1][3])
            f.mixtures[i] = [Track(i, x, np.diag([1e-4] * 7 + [1e-5]), 1.0)]
    rng = np.random.default_rng(seed)
    out = []
    t = 0.0
    for k in range(n):
        t += 0.025
        i = 2 + k % (N_ROBOTS - 1)
        z = f.mixtures[i][0].x[:3] + rng.normal(0.0, 0.01, 3)
        c0 = time.perf_counter()
        f.correct(t, [Measurement(i, z, 1e-4 * np.eye(3))])
        out.append(time.perf_counter() - c0)
    return percentiles(out)


def processing_relpose(seed: int, n: int) -> dict[str, Any]:
    """Library time of RelPoseTracker (node defaults, IEKF) of robot 1 in the 5-robot team.

    The feeder's streams in data time: odometry at 20 Hz, one fix per neighbour at 10 Hz
    (the 4 fixes of a slot 2.5 ms apart), 3 s to initialise every target first. Timed:
    ``on_range_bearing`` of one fix of an established target (checks, levelling,
    time-ordered predict + position update + non-holonomic pseudo-measurement),
    ``on_odom`` (input to 4 filters) and ``estimates`` of the 4 targets (the node's
    publish timer), each p50/p99 over ``n`` calls of ``on_range_bearing``.
    """
    from relloc_filters.core.relpose.tracker import RelPoseTracker

    trk = RelPoseTracker()
    rng = np.random.default_rng(seed)
    rel = {i: polar for (l, i), polar in true_polar().items() if l == 1}
    cov = np.array(TWIST_COV)
    t_rb: list[float] = []
    t_odom: list[float] = []
    t_est: list[float] = []
    warm = 3.0
    k = 0
    while len(t_rb) < n:
        t = 0.05 * k
        timed = t >= warm
        c0 = time.perf_counter()
        trk.on_odom(t, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], cov)
        if timed:
            t_odom.append(time.perf_counter() - c0)
        if k % 2 == 1:
            for j, (i, polar) in enumerate(rel.items()):
                z = noisy_fix(rng, polar)
                c0 = time.perf_counter()
                trk.on_range_bearing(t + 0.0025 * (j + 1), i, *z, *RB_VAR)
                if timed:
                    t_rb.append(time.perf_counter() - c0)
            c0 = time.perf_counter()
            est = trk.estimates()
            if timed:
                t_est.append(time.perf_counter() - c0)
                if len(est) != N_ROBOTS - 1:
                    raise RuntimeError(f"tracker has {len(est)} targets after {warm} s")
        k += 1
    return {
        "on_range_bearing": percentiles(t_rb[:n]),
        "on_odom": percentiles(t_odom),
        "estimates_4_targets": percentiles(t_est),
        "filter_type": trk.cfg.filter_type,
        "rejected": {k_: v for k_, v in trk.counters().items() if k_.startswith("rejected_") and v},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="10 Hz and on update only, 3 s after 2 s warm-up (default: also 50 Hz and CI at "
        "10 Hz, 25 s after 5 s)",
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--only",
        default="",
        help="run only the configurations whose node label starts with this (e.g. "
        "'fuser_node'); results then go to latency_dds_<label>.{json,md}",
    )
    ap.add_argument("--domain-id", type=int, default=191)
    ap.add_argument("--feeder", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--duration", type=float, default=0.0, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.feeder:
        return feeder(a.duration, a.seed)
    if not 190 <= a.domain_id <= 199:
        ap.error("use a ROS_DOMAIN_ID in 190-199")
    t_start = time.monotonic()
    duration, warmup = (3.0, 2.0) if a.quick else (25.0, 5.0)
    # quick: the two nodes at their default 10 Hz and on update only (starting 5 nodes
    # takes 4-9 s)
    # publish_rate 0: estimates published from the callback of each measurement
    plan = (
        [(FUSER, 10.0), (FUSER, 0.0), (FUSER_CI, 0.0), (RELPOSE, 10.0), (RELPOSE, 0.0)]
        if a.quick
        else [
            (FUSER, 10.0),
            (FUSER, 50.0),
            (FUSER, 0.0),
            (FUSER_CI, 10.0),
            (FUSER_CI, 0.0),
            (RELPOSE, 10.0),
            (RELPOSE, 0.0),
        ]
    )
    if a.only:
        plan = [(spec, rate) for spec, rate in plan if spec.label.startswith(a.only)]
        if not plan:
            ap.error(f"no configuration starts with {a.only!r}")
    configs = []
    for spec, rate in plan:
        print(f"{spec.label} publish_rate {rate:g} Hz ...", flush=True)
        configs.append(run_config(spec, rate, duration, warmup, a.domain_id, a.seed))
        c = configs[-1]
        print(c["end_to_end"], c["transport"], c["wall_phases_s"], flush=True)
    n_proc = 200 if a.quick else 1000
    proc = processing_fuser(a.seed, n_proc)
    proc_rp = processing_relpose(a.seed, n_proc)
    rows = []
    for c in configs:
        e, tr = c["end_to_end"], c["transport"]
        cover = c["pair_coverage_after_warmup"].values()
        rows.append(
            [
                f"`{c['node']}`",
                f"{c['publish_rate_hz']:g} Hz" if c["publish_rate_hz"] else "0 (on update)",
                e.get("n", 0),
                fmt(e.get("p50_ms")),
                fmt(e.get("p99_ms")),
                "–".join(fmt(f(per), 0) for f in (min, max))
                if (per := list(c["end_to_end_p50_ms_per_robot"].values()))
                else "–",
                fmt(tr.get("p50_ms")),
                fmt(tr.get("p99_ms")),
                fmt(e["p99_ms"] - tr["p99_ms"]) if "p99_ms" in e and "p99_ms" in tr else "–",
                fmt(c["estimate_rate_hz_per_robot"], 1),
                f"{sum(v > 0 for v in cover)}/{N_ROBOTS * (N_ROBOTS - 1)}"
                f" (min {fmt(min(cover, default=0.0) * 100, 0)} %)",
                len(c["nodes_alive_at_end"]),
            ]
        )
    rb, od, es = (proc_rp[k] for k in ("on_range_bearing", "on_odom", "estimates_4_targets"))
    md = "\n".join(
        [
            "# Latency over DDS: measurement publish → estimate publish "
            "(5 fuser_node, 5 relative_pose_node processes)",
            "",
            "Per configuration: five estimator processes of one kind (one per robot, "
            "`/robot1`…`/robot5`; `fuser_node` with 1 Hz track exchange, node defaults "
            "(`fusion: relay`: CI and the measurement-relay filter, which rewinds and "
            "replays the increments of the team) or `fusion: ci`, or the per-robot "
            "relative pose filter `relative_pose_node`, IEKF, node defaults) fed by one "
            "publisher process (20 Hz odometry and 10 Hz range/bearing to each of 4 "
            "neighbours per robot, wall-clock stamps, no `imu/data`: both nodes level "
            "assuming flat ground). End-to-end = measurement of l about i published → "
            "reception here of the first estimate message of robot l (`relloc/estimates` "
            "resp. `relloc/relative_poses`) that contains target i and has stamp ≥ the "
            "measurement's. With a `publish_rate` timer end-to-end includes a timer wait of "
            "up to 1/publish_rate; `publish_rate` 0 publishes from the callback of every "
            "measurement (no wait: end-to-end ≈ transport in + processing + transport out). "
            f"{duration:.0f} s per configuration after {warmup:.0f} s warm-up (covers "
            "the relative_pose_node's 1 s initialisation window).",
            "",
            table(
                [
                    "node",
                    "publish_rate",
                    "measurements",
                    "end-to-end p50 [ms]",
                    "end-to-end p99 [ms]",
                    "per-robot p50 [ms]",
                    "transport p50 [ms]",
                    "transport p99 [ms]",
                    "end-to-end p99 − transport p99 [ms]",
                    "estimates/s per robot",
                    "pairs estimated (worst pair's share of estimates)",
                    "nodes alive at end",
                ],
                rows,
            ),
            "",
            "Transport = publish → reception by this benchmark's subscriber in another "
            "process (stand-in for the node's reception; same host, same QoS). Per-robot "
            "p50: smallest–largest of the 5 robots' end-to-end medians. The feeder's 10 Hz "
            "fixes and a 10 Hz publish timer keep an almost fixed phase for the whole run, "
            "so each robot's timer wait is nearly constant (anywhere in [0, 100 ms], set by "
            "when its node started) and the 10 Hz p50 of 5 robots varies from run to run "
            "by tens of ms: compare the nodes at 10 Hz by p99 (≈ period + transport + "
            "processing), not by p50. Pairs estimated: ordered pairs (l, i) with i in "
            "robot l's estimates after warm-up, and the smallest share of robot l's "
            "estimate messages containing i. Stamps: an estimate carries the newest input "
            "time the node has applied, odometry included, so with a fix overtaken by a "
            "later odometry message the first estimate with stamp ≥ the fix may not contain "
            "it yet (then end-to-end is under-estimated); matched estimates received here "
            "before this probe received the fix itself: "
            + ", ".join(
                f"{c['node']} {c['publish_rate_hz']:g} Hz "
                f"{c['matched_estimate_received_before_probe_saw_measurement']}"
                for c in configs
            )
            + ". Robots stand still, so `relative_pose_node` reports most targets "
            "UNOBSERVABLE (thesis Table 3.3: no relative motion); it still predicts and "
            "updates on every fix, which is what is timed.",
            "",
            WHERE_THE_TIME_GOES,
            "",
            f"Processing in-process, no DDS ({n_proc} calls each): `Fuser.correct` of one "
            f"identified measurement, 5-robot team: p50 {fmt(proc.get('p50_ms'), 3)} ms, p99 "
            f"{fmt(proc.get('p99_ms'), 3)} ms. `RelPoseTracker` of one robot with 4 "
            f"targets ({proc_rp['filter_type']}, node defaults): `on_range_bearing` of one "
            f"fix p50 {fmt(rb.get('p50_ms'), 3)} / p99 {fmt(rb.get('p99_ms'), 3)} ms, "
            f"`on_odom` p50 {fmt(od.get('p50_ms'), 3)} / p99 {fmt(od.get('p99_ms'), 3)} ms, "
            f"`estimates` of the 4 targets (publish timer) p50 {fmt(es.get('p50_ms'), 3)} / "
            f"p99 {fmt(es.get('p99_ms'), 3)} ms.",
        ]
    )
    out = {
        "what": __doc__,
        "configs": configs,
        "processing": proc,
        "processing_relpose": proc_rp,
        "robots": N_ROBOTS,
    }
    name = "latency_dds" + (f"_{a.only.split()[0]}" if a.only else "")
    write_result(name, out, md, seed=a.seed, quick=a.quick, t_start=t_start)
    print(md)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    raise SystemExit(main())
