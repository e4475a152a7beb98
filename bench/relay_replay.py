"""CPU of the relay filter's rewind/replay (``fusion="relay"``) on a synthetic 5-robot stream.

    python bench/relay_replay.py [--seconds 20] [--robots 5] [--delay 0.03] [--profile]

The stream of bench/latency_dds.py without DDS: every robot moves (velocity random
walk), sends 20 Hz odometry and 10 Hz identified sightings of every other robot as
increments in 10 Hz packets (own phase per robot), each packet reaches every other
robot after ``--delay`` s plus up to as much again at random; robot 1's
:class:`~relloc_fuser.core.relay.RelayFilter` logs what arrives and is asked for its
estimate at 10 Hz. Reported: CPU per estimate (p50, p99, mean [ms]), events replayed
per estimate (p50, max) and the filter's counters. ``--profile`` prints a cProfile of
the run. No timing asserts (DESIGN §5).
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import time
from typing import Any

import numpy as np

from relloc_filters.geometry import rot_z, wrap_angle
from relloc_fuser.core.relay import Increment, RelayFilter

DT = 0.05
Q_ODOM = np.array([1e-4] * 3 + [1e-6]) * DT


def _rel(g1: np.ndarray, g2: np.ndarray) -> np.ndarray:
    d = rot_z(g1[2]).T @ np.array([*(g2[:2] - g1[:2]), 0.0])
    return np.array([d[0], d[1], 0.0, wrap_angle(g2[2] - g1[2])])


def stream(seed: int, seconds: float, n: int, delay: float) -> list[tuple[float, str, Any]]:
    """Robot 1's inputs in arrival order: ("own", Increment), ("recv", Increment),
    ("enter", blocks), ("estimate", t), each with its arrival time."""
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
            ev.append((t + 0.0015, "estimate", t + 0.0015))
    ev.sort(key=lambda e: e[0])
    return ev


def run(
    ev: list[tuple[float, str, Any]], filt: RelayFilter | None = None
) -> tuple[list[float], list[int], list[dict[int, tuple[np.ndarray, np.ndarray]]], RelayFilter]:
    """Feed robot 1's filter; CPU [s] and events replayed per estimate, the estimates."""
    f = filt if filt is not None else RelayFilter(1)
    cpu, replayed, ests = [], [], []
    for ta, kind, obj in ev:
        if kind == "own":
            f.add(obj)
        elif kind == "recv":
            f.add(obj, relay=True)
        elif kind == "enter":
            f.enter(ta, obj)
        else:
            n0 = f.counters["events_replayed"]
            c0 = time.process_time()
            est = f.estimate(obj)
            cpu.append(time.process_time() - c0)
            replayed.append(f.counters["events_replayed"] - n0)
            ests.append(est)
            f.take_outgoing(lambda o: False)
    return cpu, replayed, ests, f


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--robots", type=int, default=5)
    ap.add_argument("--delay", type=float, default=0.03)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args(argv)
    ev = stream(a.seed, a.seconds, a.robots, a.delay)
    prof = cProfile.Profile() if a.profile else None
    if prof:
        prof.enable()
    cpu, rep, _, f = run(ev)
    if prof:
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
    ms = np.array(cpu) * 1e3
    print(
        f"estimates {len(ms)}: CPU p50 {np.percentile(ms, 50):.2f} p99 {np.percentile(ms, 99):.2f}"
        f" mean {ms.mean():.2f} ms; events replayed p50 {np.percentile(rep, 50):.0f}"
        f" max {max(rep)}; robots {f.robots}"
    )
    print(dict(sorted(f.counters.items())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
