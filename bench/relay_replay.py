"""CPU of the relay filter's rewind/replay (``fusion="relay"``) on a synthetic 5-robot stream.

    python bench/relay_replay.py [--seconds 20] [--robots 5] [--delay 0.03] [--profile]
                                 [--no-write]

The stream of bench/latency_dds.py without DDS: every robot moves (velocity random
walk), sends 20 Hz odometry and 10 Hz identified sightings of every other robot as
increments in 10 Hz packets (own phase per robot), each packet reaches every other
robot after ``--delay`` s plus up to as much again at random; robot 1's
:class:`~relloc_fuser.core.relay.RelayFilter` logs what arrives and is asked for its
estimate at 10 Hz. When a declared divergence has emptied the filter, the robots enter
again at the next estimate from the truth with the entry noise (fuser_node re-enters
them from its CI estimates). Reported: CPU per estimate (p50, p99, mean [ms]), CPU per
increment logged and per second of data (logging + estimates, i.e. the filter's whole
cost), events replayed per estimate (p50, max), the filter's counters, and the mean
NEES of the 4 robots' estimates (ideal 4). ``--profile`` prints a cProfile of the run.
Results: ``bench/results/relay_replay.{md,json}`` (``--no-write``: print only). No timing
asserts (DESIGN §5).
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import time
from typing import Any

import numpy as np
from common import fmt, table, write_result

from relloc_filters.geometry import rot_z, wrap_angle
from relloc_fuser.core.relay import Increment, RelayFilter

DT = 0.05
Q_ODOM = np.array([1e-4] * 3 + [1e-6]) * DT


def _rel(g1: np.ndarray, g2: np.ndarray) -> np.ndarray:
    d = rot_z(g1[2]).T @ np.array([*(g2[:2] - g1[:2]), 0.0])
    return np.array([d[0], d[1], 0.0, wrap_angle(g2[2] - g1[2])])


def stream(seed: int, seconds: float, n: int, delay: float) -> list[tuple[float, str, Any]]:
    """Robot 1's inputs in arrival order: ("own", Increment), ("recv", Increment),
    ("enter", blocks), ("estimate", (t, true poses id → (4,))), each with its arrival time."""
    rng = np.random.default_rng(seed)
    ids = list(range(1, n + 1))
    g = {r: np.array([2.0 * math.cos(r), 2.0 * math.sin(r), float(r)]) for r in ids}
    v = {r: np.array([0.3, 0.1]) for r in ids}
    seq = dict.fromkeys(ids, 0)
    queue: dict[int, list[Increment]] = {r: [] for r in ids}
    phase = {r: rng.uniform(0.0, 0.1) for r in ids}
    ev: list[tuple[float, str, Any]] = []
    from relloc_fuser.core.relay import odom_increment, sight_increment

    entered = False
    steps = round(seconds / DT)
    for k in range(steps + 1):
        t = k * DT
        for r in ids:
            if k > 0:
                v_old = v[r].copy()
                v[r] = v[r] + rng.normal(0.0, math.sqrt(0.001 * DT), 2)
                vm = 0.5 * (v_old + v[r])  # the filter's trapezoidal input
                for _ in range(5):
                    th = g[r][2] + 0.5 * vm[1] * DT / 5
                    g[r] = g[r] + DT / 5 * np.array(
                        [math.cos(th) * vm[0], math.sin(th) * vm[0], vm[1]]
                    )
            u = np.array([v[r][0], 0.0, 0.0, v[r][1]])
            u = u + rng.normal(0.0, 1.0, 4) * np.sqrt([1e-4, 1e-4, 1e-4, 1e-6])
            seq[r] += 1
            # stamps of different robots differ (own clocks), as over DDS
            ts = t + 0.001 * r
            inc = odom_increment(r, seq[r], ts, u, Q_ODOM)
            (ev.append((ts, "own", inc)) if r == 1 else queue[r].append(inc))
        if k % 2 == 0:
            for a in ids:
                for b in ids:
                    if a == b:
                        continue
                    d = rot_z(g[a][2]).T @ np.array([*(g[b][:2] - g[a][:2]), 0.0])
                    z = d + rng.normal(0.0, 0.01, 3)
                    seq[a] += 1
                    ts = t + 0.001 * a
                    inc = sight_increment(a, seq[a], ts, b, z, 1e-4 * np.eye(3))
                    (ev.append((ts, "own", inc)) if a == 1 else queue[a].append(inc))
        for r in ids[1:]:
            # 10 Hz packets at the robot's phase
            if math.floor((t - phase[r]) / 0.1) != math.floor((t - DT - phase[r]) / 0.1):
                arrive = t + delay + rng.uniform(0.0, delay)
                for inc in queue[r]:
                    ev.append((arrive, "recv", inc))
                queue[r] = []
        if not entered and t >= 0.5:
            P0 = np.diag([1e-3, 1e-3, 1e-4, 1e-3])
            blocks = {
                r: (_rel(g[1], g[r]) + rng.multivariate_normal(np.zeros(4), P0), P0)
                for r in ids[1:]
            }
            ev.append((t + 0.0015, "enter", blocks))
            entered = True
        if k % 2 == 1:
            truth = {r: _rel(g[1], g[r]) for r in ids[1:]}
            ev.append((t + 0.0015, "estimate", (t + 0.0015, truth)))
    ev.sort(key=lambda e: e[0])
    return ev


P0 = np.diag([1e-3, 1e-3, 1e-4, 1e-3])  #: entry covariance of the stream's robots


def run(
    ev: list[tuple[float, str, Any]], filt: RelayFilter | None = None, seed: int = 0
) -> tuple[
    list[float], list[int], list[dict[int, tuple[np.ndarray, np.ndarray]]], RelayFilter, dict
]:
    """Feed robot 1's filter; CPU [s] and events replayed per estimate, the estimates, the
    filter, and totals (CPU [s] of the whole run, NEES samples, re-entries)."""
    f = filt if filt is not None else RelayFilter(1)
    rng = np.random.default_rng(seed + 1000)
    cpu, replayed, ests, nees = [], [], [], []
    reentries = 0
    entered = False
    c_all = time.process_time()
    for ta, kind, obj in ev:
        if kind == "own":
            f.add(obj)
        elif kind == "recv":
            f.add(obj, relay=True)
        elif kind == "enter":
            f.enter(ta, obj)
            entered = True
        else:
            t, truth = obj
            if entered and not f.robots and not any(e.x is not None for e in f.entries):
                # emptied by a declared divergence: enter again (the node: from CI)
                f.enter(
                    t,
                    {
                        r: (x + rng.multivariate_normal(np.zeros(4), P0), P0)
                        for r, x in truth.items()
                    },
                )
                reentries += 1
            n0 = f.counters["events_replayed"]
            c0 = time.process_time()
            est = f.estimate(t)
            cpu.append(time.process_time() - c0)
            replayed.append(f.counters["events_replayed"] - n0)
            ests.append(est)
            f.take_outgoing(lambda o: False)
            for r, (x, P) in est.items():
                d = x - truth[r]
                d[3] = wrap_angle(d[3])
                nees.append(float(d @ np.linalg.solve(P, d)))
    total = {"cpu_s": time.process_time() - c_all, "nees": nees, "reentries": reentries}
    return cpu, replayed, ests, f, total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--robots", type=int, default=5)
    ap.add_argument("--delay", type=float, default=0.03)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--no-write", action="store_true", help="print only (no results file)")
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    ev = stream(a.seed, a.seconds, a.robots, a.delay)
    prof = cProfile.Profile() if a.profile else None
    if prof:
        prof.enable()
    cpu, rep, _, f, tot = run(ev, seed=a.seed)
    if prof:
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
    ms = np.array(cpu) * 1e3
    n_inc = f.counters["increment_own"] + f.counters["increment_fused"]
    res = {
        "seconds": a.seconds,
        "robots": a.robots,
        "delay_s": a.delay,
        "estimates": len(ms),
        "cpu_per_estimate_ms": {
            "p50": float(np.percentile(ms, 50)),
            "p99": float(np.percentile(ms, 99)),
            "mean": float(ms.mean()),
        },
        "cpu_per_increment_ms": 1e3 * tot["cpu_s"] / max(n_inc, 1),
        "cpu_per_data_second_ms": 1e3 * tot["cpu_s"] / a.seconds,
        "increments": n_inc,
        "events_replayed_per_estimate": {"p50": float(np.percentile(rep, 50)), "max": max(rep)},
        "robots_at_end": f.robots,
        "reentries": tot["reentries"],
        "mean_nees": float(np.mean(tot["nees"])) if tot["nees"] else None,
        "counters": dict(sorted(f.counters.items())),
    }
    c = res["cpu_per_estimate_ms"]
    print(
        f"estimates {len(ms)}: CPU p50 {c['p50']:.2f} p99 {c['p99']:.2f} mean {c['mean']:.2f} ms;"
        f" per increment {res['cpu_per_increment_ms']:.3f} ms, per s of data"
        f" {res['cpu_per_data_second_ms']:.0f} ms; events replayed p50"
        f" {res['events_replayed_per_estimate']['p50']:.0f} max {max(rep)}; robots {f.robots};"
        f" re-entries {tot['reentries']}; mean NEES {fmt(res['mean_nees'])}"
    )
    print(res["counters"])
    if not a.no_write:
        md = "\n".join(
            [
                "# Relay filter CPU: rewind/replay of a synthetic team stream (no DDS)",
                "",
                f"Robot 1's `RelayFilter` ({a.robots} robots, {a.seconds:g} s of data: 20 Hz "
                "odometry and 10 Hz sightings of every other robot per robot, increments in "
                f"10 Hz packets arriving {a.delay:g}-{2 * a.delay:g} s late; estimate asked at "
                "10 Hz). CPU is process time of this process; per increment and per second of "
                "data include logging (`add`) and the estimates. See the script's docstring.",
                "",
                table(
                    [
                        "estimates",
                        "CPU per estimate p50 / p99 / mean [ms]",
                        "CPU per increment [ms]",
                        "CPU per s of data [ms]",
                        "events replayed per estimate p50 / max",
                        "re-entries after divergence",
                        "mean NEES (ideal 4)",
                    ],
                    [
                        [
                            len(ms),
                            f"{fmt(c['p50'])} / {fmt(c['p99'])} / {fmt(c['mean'])}",
                            fmt(res["cpu_per_increment_ms"], 3),
                            fmt(res["cpu_per_data_second_ms"], 0),
                            f"{res['events_replayed_per_estimate']['p50']:.0f} / {max(rep)}",
                            tot["reentries"],
                            fmt(res["mean_nees"]),
                        ]
                    ],
                ),
                "",
                f"Counters: {res['counters']}",
            ]
        )
        write_result("relay_replay", res, md, seed=a.seed, quick=False, t_start=t_start)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
