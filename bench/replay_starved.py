"""One bag through the robot nodes, on an idle share of the machine and starved (issue 15).

    python bench/replay_starved.py [--quick] [--seed K] [--busy N] [--domain-id 192]

A simulated run of ``demo_3robots`` (seed K) is written to a bag offline: each robot's
``imu/data_raw``, ``imu/mag``, ``odom``, ``relloc/range_bearing`` and the truth. The
bag is then played (``play``, bag time on ``/clock``, rate 1) twice through the same
node processes as ``scripts/demo.sh`` (per robot ``attitude_node`` configured for the
simulated IMU, ``relative_pose_node`` and ``fuser_node``, ``use_sim_time``) and
their outputs recorded:

* **idle**: the nodes as the scheduler places them;
* **starved**: every node process pinned to CPU 0 (``taskset -c 0``) beside N busy
  processes pinned there too (``while True: pass``); the player and the recorder are
  not pinned (the inputs arrive on time, the nodes fall behind).

Each run is scored like the demo (:mod:`relloc_sim.eval.estimators`: per estimator and
ordered pair, position/heading RMSE, ANEES and its 95 % bounds) and its
``/diagnostics`` summarized (:mod:`relloc_sim.overload`: inputs lost per stream, lag
p99). Issue 15 asks for every pair consistent in both runs and each pair's position
RMSE within 20 % between them; the table gives both runs and the ratio, the verdict
line says whether that holds. Not part of the test suite (two runs of ~15-25 s of bag
plus process start-up): results in ``bench/results/replay_starved.{json,md}``.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from common import fmt, table, write_result

from relloc_sim.demo import (
    ROBOT_NODES,
    attitude_setup,
    record_topics,
    relative_pose_setup,
    scenario_robot_ids,
    scenario_robot_types,
)
from relloc_sim.procs import ProcessGroup, executable_path, ros_args

SCENARIO = "demo_3robots"
#: the bag's topics: what the robot nodes subscribe to, and the truth
BAG_TOPICS = r"^/(truth/robot\d+|robot\d+/(imu/data_raw|imu/mag|odom|relloc/range_bearing))$"
#: issue 15: position RMSE of a pair may differ by this share between the runs
RMSE_SHARE = 0.20


def write_bag(path: Path, duration: float, seed: int) -> dict[str, int]:
    """The simulated run as a bag (stamps from 100 s: clear of an unset clock)."""
    from relloc_sim.bag.sim_record_cli import write_events
    from relloc_sim.core.world import Simulator

    sim = Simulator(SCENARIO, seed=seed, pair_truth=False)
    return write_events(
        sim.run(duration), path, scenario=sim.scenario, stamp_offset=100.0, topic_filter=BAG_TOPICS
    )


def run_once(bag: Path, out: Path, domain: int, starved: bool, busy: int) -> dict[str, Any]:
    """Play ``bag`` through the nodes once; the recorded bag's scores and overload figures."""
    from relloc_sim.eval.estimators import bag_topics, estimators_of, evaluate_run
    from relloc_sim.overload import from_bag

    ids = scenario_robot_ids(SCENARIO, None)
    types = scenario_robot_types(SCENARIO, ids)
    pin = ["taskset", "-c", "0"] if starved else []
    group = ProcessGroup(domain, log_dir=out / "logs")
    rec_bag = out / "bag"
    t0 = time.monotonic()
    try:
        for k in range(busy if starved else 0):
            group.start_command([*pin, sys.executable, "-c", "while True: pass"], name=f"busy{k}")
        topics = [t for t in record_topics(ids) if t != "/clock"]
        group.start(
            "relloc_sim",
            "record",
            name="recorder",
            args=[*topics, "-o", str(rec_bag), "--timestamps", "header"],
        )
        for rid in ids:
            for package, exe in ROBOT_NODES:
                params: dict[str, Any] = {"use_sim_time": True, "robot_id": rid}
                remaps: dict[str, str] = {}
                if exe == "relative_pose_node":
                    extra, remaps = relative_pose_setup(rid, types)
                    params.update(extra)
                elif exe == "attitude_node":
                    params.update(attitude_setup(SCENARIO, rid))
                argv = [
                    *pin,
                    str(executable_path(package, exe)),
                    *ros_args(f"/robot{rid}", params, None, remaps),
                ]
                group.start_command(argv, name=f"robot{rid}_{exe}")
        time.sleep(3.0)  # discovery between the nodes before the first input
        player = group.start(
            "relloc_sim",
            "play",
            name="player",
            args=[str(bag), "--wait-subscribers", "1", "--wait-timeout", "60"],
        )
        player.popen.wait(timeout=600)
        time.sleep(2.0)  # the last estimates reach the recorder
        played_s = time.monotonic() - t0
    finally:
        group.stop_all(grace=5.0)
    results, _ = evaluate_run(rec_bag, estimators_of(bag_topics(rec_bag)))
    pairs: dict[str, dict[str, Any]] = {}
    for res in results:
        for row in res.rows:
            key = f"{res.estimator.label} {row['observer']}→{row['target']}"
            acc, cons = row["accuracy"], row["consistency"]
            pairs[key] = {
                "position_rmse_m": acc["rmse_position"],
                "heading_rmse_rad": acc["rmse_theta"],
                "anees": cons["anees"],
                "anees_bounds": cons["anees_bounds"],
                "consistent": cons["consistent"],
            }
    rep = from_bag(rec_bag)
    streams = []
    if rep is not None:
        streams = [
            {"node": s.node, "topic": s.topic, "received": s.received, "lost": s.lost,
             "lag_p99_s": s.lag_p99}
            for s in rep.streams
        ]  # fmt: skip
    return {
        "starved": starved,
        "busy_processes": busy if starved else 0,
        "wall_s": played_s,
        "player_exit": player.returncode,
        "pairs": pairs,
        "inputs_lost": sum(s["lost"] for s in streams),
        "lag_p99_max_s": max((s["lag_p99_s"] for s in streams), default=math.nan),
        "streams": streams,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="15 s of bag instead of 30 s")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--busy", type=int, default=4, help="busy processes beside the starved nodes")
    ap.add_argument("--domain-id", type=int, default=192)
    ap.add_argument(
        "--second",
        choices=("starved", "idle"),
        default="starved",
        help="the second run (idle: two idle runs, the scheduling noise without starving)",
    )
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    duration = 15.0 if a.quick else 30.0
    with tempfile.TemporaryDirectory(prefix="relloc-replay-") as tmp:
        bag = Path(tmp) / "input"
        counts = write_bag(bag, duration, a.seed)
        runs = {}
        for name, starved in (("idle", False), ("starved", a.second == "starved")):
            print(f"[replay] {name} ...", flush=True)
            runs[name] = run_once(bag, Path(tmp) / name, a.domain_id, starved, a.busy)
            r = runs[name]
            print(f"[replay] {name}: {len(r['pairs'])} pairs, lost {r['inputs_lost']}", flush=True)
    idle, starved = runs["idle"]["pairs"], runs["starved"]["pairs"]
    rows, ok = [], bool(idle) and set(idle) == set(starved)
    for key in sorted(idle):
        i, s = idle[key], starved.get(key)
        ratio = s["position_rmse_m"] / i["position_rmse_m"] if s else math.nan
        same = s is not None and abs(ratio - 1.0) <= RMSE_SHARE
        good = same and bool(i["consistent"]) and bool(s and s["consistent"])
        ok = ok and good
        rows.append(
            [
                key,
                fmt(i["position_rmse_m"], 3),
                fmt(s["position_rmse_m"], 3) if s else "–",
                fmt(ratio, 2),
                f"{fmt(i['anees'])} ({'yes' if i['consistent'] else 'no'})",
                f"{fmt(s['anees'])} ({'yes' if s['consistent'] else 'no'})" if s else "–",
            ]
        )
    verdict = (
        "every pair consistent in both runs and position RMSE within 20 %: **yes**"
        if ok
        else "every pair consistent in both runs and position RMSE within 20 %: **no**"
    )
    lines = [
        "# One bag through the nodes: idle vs starved (issue 15)",
        "",
        f"`{SCENARIO}`, seed {a.seed}, {duration:.0f} s of bag played at rate 1 through "
        "attitude_node, relative_pose_node and fuser_node of each robot (as the demo). "
        + (
            f"Starved: every node process pinned to CPU 0 beside {a.busy} busy processes "
            "pinned there; player and recorder free."
            if a.second == "starved"
            else "Second run ('starved' columns) idle too: the run-to-run variation alone."
        ),
        "",
        table(
            [
                "estimator pair",
                "RMSE idle [m]",
                "RMSE starved [m]",
                "starved / idle",
                "ANEES idle (consistent)",
                "ANEES starved (consistent)",
            ],
            rows,
        ),
        "",
        verdict,
        "",
        "Inputs lost (publication-sequence gaps and middleware losses, all nodes): "
        f"idle {runs['idle']['inputs_lost']}, starved {runs['starved']['inputs_lost']}; "
        f"largest input lag p99 [s]: idle {fmt(runs['idle']['lag_p99_max_s'], 3)}, "
        f"starved {fmt(runs['starved']['lag_p99_max_s'], 3)}. Wall time per run [s]: "
        f"idle {runs['idle']['wall_s']:.0f}, starved {runs['starved']['wall_s']:.0f}.",
    ]
    md = "\n".join(lines)
    print(md, flush=True)
    write_result(
        "replay_starved" if a.second == "starved" else "replay_idle_twice",
        {"bag_messages": counts, "runs": runs, "rmse_share": RMSE_SHARE, "ok": ok},
        md,
        seed=a.seed,
        quick=a.quick,
        t_start=t_start,
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
