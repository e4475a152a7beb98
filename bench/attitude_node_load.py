"""CPU load of attitude_node at a 1 kHz IMU: one node process, node defaults (shipped YAML).

    python bench/attitude_node_load.py [--quick] [--rate 1000] [--seconds 20] [--domain-id 193]
                                       [--param input_poll_period:=0.02 ...] [--no-write]

A feeder (this process) publishes ``imu/data_raw`` at ``--rate`` Hz and ``imu/mag`` at
100 Hz into ``/robot1`` (a still, level IMU with seeded noise; stamps 1/rate apart) and
reads the node's own count of processed samples (``samples_accepted`` of its 1 Hz
``/diagnostics``). Measured between the first diagnostics message after the warm-up and
the last one: the node process' CPU time (user + system, psutil) per wall second — the
fraction of one core it uses, also split by thread — and per processed sample;
``cpu_at_1khz`` = CPU per sample x 1000/s, the load at 1 kHz even when a loaded machine
drops messages (best-effort QoS) or the feeder falls behind.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Any

import numpy as np
from common import fmt, table, write_result


def _thread_name(pid: int, tid: int) -> str:
    """The name (``comm``) of thread ``tid`` of process ``pid``; "" where /proc has none."""
    try:
        with open(f"/proc/{pid}/task/{tid}/comm") as fh:
            return fh.read().strip()
    except OSError:
        return ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--domain-id", type=int, default=193)
    ap.add_argument("--quick", action="store_true", help="8 s window")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="override a node parameter (YAML value syntax; the results name it)",
    )
    ap.add_argument("--no-write", action="store_true", help="print only (no results file)")
    a = ap.parse_args(argv)
    import yaml

    overrides = {}
    for item in a.param:
        name, sep, value = item.partition(":=")
        if not sep:
            ap.error(f"--param {item!r}: expected NAME:=VALUE")
        overrides[name] = yaml.safe_load(value)
    seconds = 8.0 if a.quick else a.seconds
    t_start = time.monotonic()

    import psutil
    import rclpy
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu, MagneticField

    from relloc_sim.procs import ProcessGroup, ros_context, wait_for

    rng = np.random.default_rng(a.seed)
    n_pre = 4096
    gyro = rng.normal(0.0, 0.005, (n_pre, 3)).tolist()
    acc = (np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.05, (n_pre, 3))).tolist()
    mag = (np.array([0.0, 20e-6, -40e-6]) + rng.normal(0.0, 0.5e-6, (n_pre, 3))).tolist()
    # (wall time, node CPU time, samples_accepted, CPU time per thread) at every
    # diagnostics message
    diag: list[tuple[float, float, int, dict[int, float]]] = []
    names: dict[int, str] = {}  # thread id -> its name (/proc comm)
    with ProcessGroup(a.domain_id) as pg, ros_context(a.domain_id) as ctx:
        from relloc_filters.core.attitude.service import node_yaml_path

        proc = pg.start(
            "relloc_filters",
            "attitude_node",
            namespace="/robot1",
            params_file=node_yaml_path(),
            params=overrides or None,
        )
        node = rclpy.create_node("attitude_load_feeder", context=ctx)
        pub_imu = node.create_publisher(Imu, "/robot1/imu/data_raw", qos_profile_sensor_data)
        pub_mag = node.create_publisher(MagneticField, "/robot1/imu/mag", qos_profile_sensor_data)

        ps: Any = None

        def on_diag(m: Any) -> None:
            for st in m.status:
                if "attitude_node" in st.name:
                    kv = {v.key: v.value for v in st.values}
                    if ps is not None and "samples_accepted" in kv:
                        c = ps.cpu_times()
                        th = {t.id: t.user_time + t.system_time for t in ps.threads()}
                        for tid in th:
                            if tid not in names:
                                names[tid] = _thread_name(ps.pid, tid)
                        diag.append(
                            (time.monotonic(), c.user + c.system, int(kv["samples_accepted"]), th)
                        )

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ok = wait_for(
            lambda: (
                pub_imu.get_subscription_count() > 0
                and node.count_publishers("/robot1/imu/data") > 0
            ),
            60.0,
        )
        if not ok:
            print("attitude_node did not come up", file=sys.stderr)
            return 1
        ps = psutil.Process(proc.popen.pid)
        t_warm = time.monotonic() + a.warmup
        imu = Imu()
        imu.header.frame_id = "robot1/imu"
        mm = MagneticField()
        mm.header.frame_id = "robot1/imu"
        period = 1.0 / a.rate
        t0 = time.time()
        k = 0
        sent = 0
        end = a.warmup + seconds
        while True:
            now = time.time() - t0
            if now >= end:
                break
            # publish every sample that is due (catch up when late), then serve callbacks
            while k * period <= now:
                st = t0 + k * period
                stamp = Time(sec=int(st), nanosec=int((st % 1.0) * 1e9))
                i = k % n_pre
                if k % max(1, round(a.rate / 100.0)) == 0:
                    mm.header.stamp = stamp
                    mm.magnetic_field.x, mm.magnetic_field.y, mm.magnetic_field.z = mag[i]
                    pub_mag.publish(mm)
                imu.header.stamp = stamp
                imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = gyro[i]
                la = imu.linear_acceleration
                la.x, la.y, la.z = acc[i]
                pub_imu.publish(imu)
                k += 1
                sent += 1
            ex.spin_once(timeout_sec=0.0005)
        alive = proc.popen.poll() is None
        node.destroy_node()
    window = [d for d in diag if d[0] >= t_warm]
    if len(window) < 2:
        print("too few diagnostics messages in the window", file=sys.stderr)
        return 1
    (w0, c0, n0, th0), (w1, c1, n1, th1) = window[0], window[-1]
    wall, cpu, n_out = w1 - w0, c1 - c0, n1 - n0
    # per thread: the main thread (rclpy's executor), Fast DDS's (named dds.*), the rest
    # (the input layer's draining thread; Python does not name OS threads)
    parts = {"main": 0.0, "dds": 0.0, "other": 0.0}
    for tid, t1 in th1.items():
        comm = names.get(tid, "")
        kind = "main" if tid == proc.popen.pid else "dds" if comm.startswith("dds.") else "other"
        parts[kind] += t1 - th0.get(tid, 0.0)
    res = {
        "rate_target_hz": a.rate,
        "window_s": wall,
        "imu_published_hz": sent / (a.warmup + seconds),
        "estimates_received_hz": n_out / wall,
        "node_cpu_fraction": cpu / wall,
        "node_cpu_per_estimate_us": cpu / max(n_out, 1) * 1e6,
        "cpu_at_1khz": cpu / max(n_out, 1) * 1000.0,
        "thread_cpu_fraction": {k: v / wall for k, v in parts.items()},
        "node_alive": alive,
        "parameter_overrides": {k: str(v) for k, v in overrides.items()},
        "load_average_at_end": list(os.getloadavg()),
    }
    md = "\n".join(
        [
            "# attitude_node CPU load at a 1 kHz IMU (node defaults, one process)",
            "",
            table(
                [
                    "IMU published [Hz]",
                    "samples processed by the node [Hz]",
                    "node CPU [% of a core]",
                    "CPU per estimate [µs]",
                    "projected at 1 kHz [% of a core]",
                    "main / Fast DDS / other threads [% of a core]",
                ],
                [
                    [
                        fmt(res["imu_published_hz"], 0),
                        fmt(res["estimates_received_hz"], 0),
                        fmt(100 * res["node_cpu_fraction"], 1),
                        fmt(res["node_cpu_per_estimate_us"], 1),
                        fmt(100 * res["cpu_at_1khz"], 1),
                        " / ".join(fmt(100 * parts[k] / wall, 1) for k in ("main", "dds", "other")),
                    ]
                ],
            ),
            "",
            "CPU per estimate includes the node's message conversion, checks, filter update,"
            " publish and DDS work; the projected figure scales it to 1000 estimates/s."
            " Threads: rclpy's executor (main), Fast DDS's (receive, events), the others"
            " (the input layer's draining thread, which takes, filters and publishes)."
            + (
                " Parameter overrides: "
                + ", ".join(f"`{k}: {v}`" for k, v in overrides.items())
                + "."
                if overrides
                else ""
            ),
        ]
    )
    if not a.no_write:
        write_result("attitude_node_load", res, md, seed=a.seed, quick=a.quick, t_start=t_start)
    print(md)
    return 0 if alive and math.isfinite(res["cpu_at_1khz"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
