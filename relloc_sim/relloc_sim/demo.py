"""The relloc demo: a simulated team, one process per node per robot, end to end.

``scripts/demo.sh`` runs ``python -m relloc_sim.demo``. With no arguments it
runs the ``demo_3robots`` scenario (2 UGVs + 1 MAV): ``sim_node`` stands in for
the hardware, and every robot runs, in its own namespace ``/robotN`` and as
its own process, ``attitude_node``, ``relative_pose_node`` and
``fuser_node``; a recorder writes every estimate, the ground truth and the
team's track exchange into an MCAP rosbag2. ``relative_pose_node`` is told
which targets are MAVs (``holonomic_target_ids``, from the scenario's robot
types) and gets their velocities (:func:`relative_pose_setup`). At the end every process is
stopped (SIGINT, then SIGTERM/SIGKILL if one hangs), the bag is evaluated
and the accuracy table is printed (RMSE and NEES per ordered pair, for the
fuser's estimates and for the relative-pose filters), with the paths of the
bag, the plots and the logs. Ctrl-C stops the run early and still cleans up.

Everything it starts lives in a fresh ROS domain, so two demos (or a demo
and the tests) on one machine never see each other.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import re
import shutil
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from relloc_sim.procs import NodeProcess, ProcessGroup, wait_for

DEFAULT_SCENARIO = "demo_3robots"
#: [s] wall time without simulated progress after which the demo gives up (a stalled or
#: hung simulator); a slowed one keeps publishing progress and is waited for
SIM_STALL_S = 60.0
_PROGRESS = re.compile(r"progress: sim time ([0-9.]+)/")

#: The per-robot pipeline of DESIGN.md §1, in start order: (package, executable).
ROBOT_NODES: tuple[tuple[str, str], ...] = (
    ("relloc_filters", "attitude_node"),
    ("relloc_filters", "relative_pose_node"),
    ("relloc_fuser", "fuser_node"),
)


#: [deg] IR camera pitch (cR_s) of a MAV's sensor node in the hardware emulation: the
#: thesis' node (pitch 7.0 deg, §2.3.3.3) looks about level, and its camera (PixArt,
#: ±15-17 deg vertically, pan only) would not see a ground robot below a MAV flying at
#: 1-2 m (demo_3robots: -8 to -65 deg; 93 % of those fixes ultrasonic azimuth only, 5.8 deg,
#: no elevation). The thesis' elevated aerial node measured the ground nodes to millimetres
#: in z (Table 2.4, node 3), i.e. it saw them: a MAV's node is mounted with the camera
#: looking down. -20 deg (27 deg down from the thesis' calibration) gives 3->1 100 % and
#: 3->2 90 % IR sightings over the demo's 60 s (ours; -10: 100 %/80 %, -30: 49 %/65 %).
MAV_CAMERA_PITCH_DEG = -20.0


def emulation_sensor_setup(
    out: Path, scenario: str, robot_ids: Sequence[int]
) -> tuple[dict[str, float], list[str]]:
    """The hardware emulation's sensor, matched to the scenario's: (emulator_bridge's
    ``sigma_range`` / ``sigma_azimuth`` / ``sigma_elevation``, the ``calibration_files``
    entries ``'id=path'`` written to ``out`` for sensor_node and emulator_bridge alike).

    The emulated nodes measure with the scenario's range/bearing noise (its first robot's;
    the emulator has one noise model for all nodes) instead of Table 2.2's hardware figures
    (IR azimuth 0.3°, the demo's §5.4 sensor 0.115°), and each node's calibration reports
    them: range σ_r and the bearing floor ``sigma_floor`` set to the same figures, the pixel
    noise scaled by the same ratio so that the propagated bearing std stays at the floor.
    So the emulation and the plain demo differ in the measurement path only (serial bytes,
    the driver's inverse models and gates, TDMA, stamps), not in the sensor's quality; the
    emulation's own limits stay (the camera's field of view, ultrasonic azimuth 5.8° where
    the IR marker is out of view). A MAV's camera is pitched to :data:`MAV_CAMERA_PITCH_DEG`.
    """
    from dataclasses import replace

    from relloc_sensor_driver.core.calibration import DEG, NodeCalibration, default_calibration_path
    from relloc_sim.core.scenario import load_scenario

    sc = load_scenario(scenario)
    rb = sc.robot(robot_ids[0]).sensors["range_bearing"]
    noise = {
        "sigma_range": rb.sigma_range,
        "sigma_azimuth": rb.sigma_azimuth,
        "sigma_elevation": rb.sigma_elevation,
    }
    path = default_calibration_path()
    base = NodeCalibration.load(path) if path else NodeCalibration()
    floor = (rb.sigma_azimuth, rb.sigma_elevation)
    scale = min(f / f0 for f, f0 in zip(floor, base.camera.sigma_floor, strict=True))
    entries = []
    for m in robot_ids:
        roll, pitch, yaw = base.camera.rpy
        mav = sc.robot(m).type == "mav"
        cam = replace(
            base.camera,
            rpy=(roll, MAV_CAMERA_PITCH_DEG * DEG if mav else pitch, yaw),
            sigma_floor=floor,
            sigma_px=(base.camera.sigma_px[0] * scale, base.camera.sigma_px[1] * scale),
        )
        cal = replace(
            base,
            camera=cam,
            range=replace(base.range, sigma_r=rb.sigma_range),
            node_id=m,
            source=f"{base.source}; scenario {sc.name}'s range/bearing noise"
            + (f"; camera pitch {MAV_CAMERA_PITCH_DEG:g} deg (MAV mounting)" if mav else "")
            + " (relloc_sim.demo)",
        )
        f = out / f"calibration_node{m}.yaml"
        cal.save(f)
        entries.append(f"{m}={f}")
    return noise, entries


@dataclass
class DemoConfig:
    scenario: str
    duration: float
    robots: int | None
    seed: int
    rate: float
    use_ros2_run: bool
    hardware_emulation: bool
    out: Path
    domain_id: int
    stack: str
    #: fuser_node's ``fusion`` parameter (None: its declared default)
    fusion: str | None = None


def parse_args(argv: Sequence[str] | None = None) -> DemoConfig:
    p = argparse.ArgumentParser(
        prog="scripts/demo.sh",
        description="Run a simulated relloc team end to end and print its accuracy table.",
    )
    p.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        help="scenario name (relloc_sim/config/scenarios) or YAML path "
        f"(default {DEFAULT_SCENARIO})",
    )
    p.add_argument(
        "--duration", type=float, default=40.0, help="simulated seconds to run (default 40)"
    )
    p.add_argument(
        "--robots",
        type=int,
        default=None,
        help="use only the first N robots of the scenario (default: all)",
    )
    p.add_argument("--seed", type=int, default=1, help="random seed of the simulator (default 1)")
    p.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="simulation speed: 1 real time, 2 twice as fast (default 1)",
    )
    p.add_argument(
        "--ros2-run",
        action="store_true",
        help="start nodes with 'ros2 run' (needs a full ROS 2 install)",
    )
    p.add_argument(
        "--hardware-emulation",
        action="store_true",
        help="feed real sensor_node drivers from the byte-level node emulator "
        "over pseudo-terminals instead of publishing range/bearing directly",
    )
    p.add_argument(
        "--stack",
        choices=("full", "sim"),
        default="full",
        help="'full': the whole per-robot pipeline; 'sim': simulator and "
        "echo_node only (a smoke test of DDS)",
    )
    p.add_argument(
        "--out",
        default="results/demo",
        help="output folder; a timestamped run folder is made inside (default results/demo)",
    )
    p.add_argument(
        "--fusion",
        choices=("ci", "sd", "ici", "relay"),
        default=None,
        help="fuser_node's fusion mode (default: the node's declared default)",
    )
    p.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID to use (default: a random free one in 150..199)",
    )
    a = p.parse_args(argv)
    problem = argument_problem(a)
    if problem:  # one line, no usage dump, nothing started and no run folder made
        p.exit(2, f"{p.prog}: error: {problem}\n")
    domain = (
        a.domain_id if a.domain_id is not None else random.Random(os.getpid()).randint(150, 199)
    )
    run_dir = Path(a.out) / time.strftime("%Y%m%d-%H%M%S")
    return DemoConfig(
        scenario=a.scenario,
        duration=a.duration,
        robots=a.robots,
        seed=a.seed,
        rate=a.rate,
        use_ros2_run=a.ros2_run,
        hardware_emulation=a.hardware_emulation,
        out=run_dir,
        domain_id=domain,
        stack=a.stack,
        fusion=a.fusion,
    )


def argument_problem(a: argparse.Namespace) -> str | None:
    """What is wrong with the demo's arguments (None if nothing): checked before
    anything starts, the scenario by loading it."""
    from relloc_sim.core.scenario import ScenarioError, load_scenario

    if not (a.duration > 0 and a.rate > 0) or not math.isfinite(a.duration + a.rate):
        return f"--duration and --rate must be finite and > 0 (got {a.duration:g}, {a.rate:g})"
    if a.robots is not None and a.robots < 2:
        return "--robots must be at least 2"
    if a.ros2_run and shutil.which("ros2") is None:
        return "--ros2-run needs the 'ros2' command (a full ROS 2 install)"
    try:
        n = len(load_scenario(a.scenario).robots)
    except (ScenarioError, OSError) as e:
        return str(e)
    if a.robots is not None and a.robots > n:
        return f"scenario {a.scenario} has {n} robots, --robots {a.robots} asked"
    return None


def scenario_robot_ids(scenario: str, limit: int | None) -> list[int]:
    """Robot ids of the scenario (first ``limit`` of them when given)."""
    from relloc_sim.core.scenario import load_scenario

    ids = [r.id for r in load_scenario(scenario).robots]
    if limit is not None:
        if limit > len(ids):
            raise SystemExit(f"scenario {scenario} has {len(ids)} robots, --robots {limit} asked")
        ids = ids[:limit]
    return ids


def scenario_robot_types(scenario: str, robot_ids: Sequence[int]) -> dict[int, str]:
    """``{id: "ugv" | "mav"}`` of the given robots of the scenario."""
    from relloc_sim.core.scenario import load_scenario

    sc = load_scenario(scenario)
    return {rid: sc.robot(rid).type for rid in robot_ids}


def altitude_setup(types: dict[int, str]) -> dict[str, list[int]]:
    """``altitude_ids`` / ``ground_ids`` of relative_pose_node and fuser_node in a simulated
    team: every MAV's odometry pose z is its height sensor's altitude (scenario
    ``altimeter_sigma``), every UGV stands on the ground with its body origin at z = 0.
    With both a fix without a measured elevation (the IR marker out of the camera's image,
    as for a MAV looking down at a ground robot through the sensor emulation) is placed at
    the relative height. [0] = none."""
    mavs = [m for m, kind in sorted(types.items()) if kind == "mav"]
    ugvs = [m for m, kind in sorted(types.items()) if kind != "mav"]
    return {"altitude_ids": mavs or [0], "ground_ids": ugvs or [0]}


def relative_pose_setup(
    rid: int, types: dict[int, str]
) -> tuple[dict[str, list[int]], dict[str, str]]:
    """(params, remaps) of robot ``rid``'s relative_pose_node in a simulated team.

    Every other MAV of the team moves holonomically (yaw independent of its
    velocity), so it is listed in ``holonomic_target_ids`` (no v_iy = 0, no
    forward-motion initialisation) and, since its relative heading is then
    observable only with its velocity (thesis Table 3.3, S1/S3), in
    ``target_odom_ids`` with ``relloc/target_odom/robot<M>`` remapped to the
    simulator's ``/robot<M>/odom`` (body-frame twist, pose in the gravity-aligned
    ``robotM/odom`` frame, which the node uses to level it). This remap stands in
    for communication: on real robots ``/robot<M>/odom`` is not reachable and
    the MAV's velocity must be relayed to ``relloc/target_odom/robot<M>`` over the
    team's link. UGV targets keep the non-holonomic constraint and get no
    velocities. [0] = none. Altitudes: :func:`altitude_setup` (a MAV target's altitude
    comes with its odometry, as its velocity does).
    """
    mavs = [m for m, kind in sorted(types.items()) if kind == "mav" and m != rid]
    params = {"holonomic_target_ids": mavs or [0], "target_odom_ids": mavs or [0]}
    params.update(altitude_setup(types))
    remaps = {f"relloc/target_odom/robot{m}": f"/robot{m}/odom" for m in mavs}
    return params, remaps


def attitude_setup(scenario: str, rid: int) -> dict[str, Any]:
    """attitude_node noise parameters of robot ``rid``'s simulated IMU and magnetometer.

    The node's shipped figures describe BROAD's IMU (chosen by cross-validation,
    config/attitude_node.yaml); the simulator's sensors are another IMU, and a robot is
    configured with its own sensor's figures as any user would. Above all the gyro bias
    walk: the simulated one (1e-4 rad/s/√s by default) is 20x BROAD's, and a filter
    designed for BROAD tracks it too slowly (roll/pitch off by ~2°, ~0.15 m per 3 m of
    range after levelling). Densities from per-sample σ: σ/√rate. The Earth field's norm
    [µT] and dip [°] from the scenario's world field; no magnetometer: ``use_mag`` false.
    """
    from relloc_sim.core.scenario import load_scenario

    sensors = load_scenario(scenario).robot(rid).sensors
    out: dict[str, Any] = {}
    imu = sensors.get("imu")
    if imu is not None:
        out.update(
            sample_rate=float(imu.rate),
            gyro_noise_density=imu.sigma_gyro / math.sqrt(imu.rate),
            gyro_bias_random_walk=float(imu.gyro_bias_walk),
            acc_noise_density=imu.sigma_accel / math.sqrt(imu.rate),
        )
    mag = sensors.get("mag")
    if mag is None:
        out["use_mag"] = False
    else:
        b = [1e6 * x for x in mag.field_world]  # [µT]
        horizontal = math.hypot(b[0], b[1])
        out.update(
            mag_noise_density=1e6 * mag.sigma / math.sqrt(mag.rate),
            mag_field_norm=math.hypot(horizontal, b[2]),
            mag_dip_deg=math.degrees(math.atan2(-b[2], horizontal)),
        )
    return out


def team_params_yaml(scenario: str, robot_ids: Sequence[int]) -> str:
    """A ROS params file for scripts/team.sh: :func:`attitude_setup` for each robot's
    attitude_node and :func:`altitude_setup` for its relative_pose_node and fuser_node
    (keys ``/robot<N>/<node>``), as the demo sets them."""
    types = scenario_robot_types(scenario, robot_ids)
    per_node = {
        "attitude_node": lambda rid: attitude_setup(scenario, rid),
        "relative_pose_node": lambda rid: altitude_setup(types),
        "fuser_node": lambda rid: altitude_setup(types),
    }
    lines = []
    for rid in robot_ids:
        for node, params in per_node.items():
            lines += [f"/robot{rid}/{node}:", "  ros__parameters:"]
            for k, v in params(rid).items():
                lines.append(f"    {k}: {str(v).lower() if isinstance(v, bool) else repr(v)}")
    return "\n".join(lines) + "\n"


def team_relpose_spec(scenario: str) -> str:
    """``"<id>:<MAV ids>"`` per robot, space separated (``"1:3 2:3 3:"``), for
    scripts/team.sh: the holonomic targets of :func:`relative_pose_setup`."""
    from relloc_sim.core.scenario import load_scenario

    types = {r.id: r.type for r in load_scenario(scenario).robots}
    out = []
    for rid in types:
        ids = relative_pose_setup(rid, types)[0]["holonomic_target_ids"]
        out.append(f"{rid}:" + ",".join(str(m) for m in ids if m > 0))
    return " ".join(out)


def record_topics(robot_ids: Sequence[int]) -> list[str]:
    """Topics a run records (demo and scripts/team.sh): estimates, truth, the
    track exchange, /tf and each robot's inputs."""
    topics = ["/clock", "/relloc/tracks", "/relloc/increments", "/tf", "/tf_static", "/diagnostics"]
    for rid in robot_ids:
        ns = f"/robot{rid}"
        topics += [
            f"/truth/robot{rid}",
            f"{ns}/relloc/estimates",
            f"{ns}/relloc/relative_poses",
            f"{ns}/relloc/range_bearing",
            f"{ns}/odom",
            f"{ns}/imu/data",
        ]
    return topics


class Demo:
    """Starts, watches and stops the processes of one demo run."""

    def __init__(self, cfg: DemoConfig) -> None:
        self.cfg = cfg
        self.cfg.out.mkdir(parents=True, exist_ok=True)
        self.group = ProcessGroup(cfg.domain_id, log_dir=cfg.out / "logs")
        self.robot_ids = scenario_robot_ids(cfg.scenario, cfg.robots)
        self.robot_types = scenario_robot_types(cfg.scenario, self.robot_ids)
        self.bag_dir = cfg.out / "bag"
        self.sim: NodeProcess | None = None
        self.interrupted = False

    def _start(self, package: str, exe: str, **kw: Any) -> NodeProcess:
        if self.cfg.use_ros2_run:
            from relloc_sim.procs import ros_args

            argv = [
                "ros2",
                "run",
                package,
                exe,
                *ros_args(
                    kw.get("namespace"), kw.get("params"), kw.get("params_file"), kw.get("remaps")
                ),
            ]
            return self.group.start_command(argv, name=kw.get("name") or exe)
        return self.group.start(package, exe, **kw)

    def start(self) -> None:
        cfg = self.cfg
        say(f"run folder {cfg.out}  (ROS_DOMAIN_ID={cfg.domain_id})")
        topics = self.record_topics()
        self.recorder = self.group.start(
            "relloc_sim",
            "record",
            name="recorder",
            args=[*topics, "-o", str(self.bag_dir), "--timestamps", "header"],
        )
        for rid in self.robot_ids:
            ns = f"/robot{rid}"
            if cfg.stack == "sim":
                self._start("relloc_sim", "echo_node", namespace=ns, name=f"robot{rid}_echo")
                continue
            for package, exe in ROBOT_NODES:
                # publish_tf: base_link -> base_stabilized and the neighbours on /tf
                params: dict[str, Any] = {"use_sim_time": True, "robot_id": rid, "publish_tf": True}
                remaps: dict[str, str] = {}
                if exe == "relative_pose_node":
                    extra, remaps = relative_pose_setup(rid, self.robot_types)
                    params.update(extra)
                elif exe == "attitude_node":
                    params.update(attitude_setup(cfg.scenario, rid))
                elif exe == "fuser_node":
                    params.update(altitude_setup(self.robot_types))
                    if cfg.fusion is not None:
                        params["fusion"] = cfg.fusion
                self._start(
                    package,
                    exe,
                    namespace=ns,
                    name=f"robot{rid}_{exe}",
                    params=params,
                    remaps=remaps,
                )
        if cfg.hardware_emulation:
            # measurements through the real driver: emulated sensor nodes on a pty,
            # one sensor_node as TDMA coordinator (Mesh) publishing per observer
            link = str(cfg.out.resolve() / "ttyRELLOC0")
            noise, cal_files = emulation_sensor_setup(
                cfg.out.resolve(), cfg.scenario, self.robot_ids
            )
            self._start(
                "relloc_sensor_driver",
                "emulator_bridge",
                name="emulator_bridge",
                params={
                    "node_ids": self.robot_ids,
                    "link": link,
                    "seed": cfg.seed,
                    "use_sim_time": True,  # emulated nodes on the simulator's clock
                    "calibration_files": cal_files,  # the same cameras in both
                    **noise,
                },
            )
            self._start(
                "relloc_sensor_driver",
                "sensor_node",
                name="sensor_node",
                params={
                    "port": link,
                    "node_ids": self.robot_ids,
                    "configuration": "mesh",
                    "calibration_files": cal_files,
                    "range_bearing_topic_format": "/robot{id}/relloc/range_bearing",
                    "frame_id_format": "robot{id}/base_link",
                    "use_sim_time": True,
                },
            )
        say(
            f"started {len(self.group.processes) - 1} node processes for robots "
            f"{self.robot_ids}; starting the simulator"
        )
        self.sim = self._start(
            "relloc_sim",
            "sim_node",
            name="sim_node",
            params={
                "scenario": cfg.scenario,
                "seed": cfg.seed,
                "rate_factor": cfg.rate,
                "duration": cfg.duration,
                "exit_when_done": True,
                "start_delay_s": 2.0,
                "publish_range_bearing": not cfg.hardware_emulation,
            },
        )

    def record_topics(self) -> list[str]:
        return record_topics(self.robot_ids)

    def wait(self) -> bool:
        """Wait for the simulator to finish, printing progress; False if a node died.

        On a loaded machine the simulator slows its clock rather than drop samples
        (achieved rate in the overload report), so there is no wall-time budget for the
        run: the demo gives up only when the simulated time, read from the simulator's
        ``progress:`` log lines, has not advanced for ``SIM_STALL_S`` of wall time.
        """
        assert self.sim is not None
        t0 = time.monotonic()
        last_print, sim_t, advanced_at = 0.0, 0.0, t0
        while self.sim.alive and not self.interrupted:
            now = time.monotonic()
            reported = simulated_time(self.sim.output())
            if reported > sim_t:
                sim_t, advanced_at = reported, now
            if now - advanced_at > SIM_STALL_S:
                say(
                    f"simulator stalled: simulated time stuck at {sim_t:.1f} s for "
                    f"{now - advanced_at:.0f} s of wall time; stopping"
                )
                return False
            dead = [p for p in self.group.processes if not p.alive and p is not self.sim]
            if dead:
                for p in dead:
                    say(
                        f"process {p.name} exited early with code {p.returncode}; "
                        f"last lines:\n{tail(p.output(), 15)}"
                    )
                return False
            if now - t0 - last_print >= 5.0:
                last_print = now - t0
                say(f"  {now - t0:5.0f} s wall, {sim_t:5.1f}/{self.cfg.duration:.0f} s simulated")
            time.sleep(0.2)
        return not self.interrupted and self.sim.returncode == 0

    def stop(self) -> dict[str, int]:
        say("stopping all processes")
        codes = self.group.stop_all(grace=8.0)
        leftovers = [p.name for p in self.group.processes if p.alive]
        if leftovers:
            say(f"WARNING: still alive after stop: {leftovers}")
        return codes


def run_info(cfg: DemoConfig, robot_ids: Sequence[int]) -> dict[str, Any]:
    """How the run was made, stored beside the bag (plot titles, later evaluations)."""
    return {
        "scenario": cfg.scenario,
        "seed": cfg.seed,
        "duration": cfg.duration,
        "rate": cfg.rate,
        "robots": list(robot_ids),
        "fusion": cfg.fusion or "default",
        "made_by": "relloc_sim.demo",
    }


def simulated_time(sim_log: str) -> float:
    """Latest simulated time [s] in sim_node's log (its ``progress:`` lines), 0 if none."""
    found = _PROGRESS.findall(sim_log)
    return float(found[-1]) if found else 0.0


def tail(text: str, n: int) -> str:
    return "\n".join(text.rstrip().splitlines()[-n:])


def say(msg: str) -> None:
    print(f"[demo] {msg}", flush=True)


def evaluate(bag_dir: Path, out: Path) -> int:
    """Score the recorded bag per estimator (relloc_sim.eval.estimators, the same code
    as ``evaluate <bag>``), write the report, print the tables; return pairs scored."""
    from relloc_sim.eval.estimators import bag_topics, estimators_of, evaluate_run, write_outputs

    results, t_start = evaluate_run(bag_dir, estimators_of(bag_topics(bag_dir)))
    if not results:
        say("no estimates were recorded: nothing to evaluate")
        return 0
    print(write_outputs(out, bag_dir, results, t_start), flush=True)
    return sum(len(r.rows) for r in results)


def report_overload(bag_dir: Path, out: Path) -> str:
    """Print the overload warning of the run under its table, if any (and write it to
    ``overload.txt``; :mod:`relloc_sim.overload`: inputs lost or too late, the
    simulator's achieved rate)."""
    from relloc_sim.overload import from_bag, warning_text

    rep = from_bag(bag_dir)
    text = warning_text(rep) if rep is not None else ""
    if text:
        print(text, flush=True)
        (out / "overload.txt").write_text(text + "\n")
    return text


def main(argv: Sequence[str] | None = None) -> int:
    cfg = parse_args(argv)
    demo = Demo(cfg)

    def on_signal(signum: int, _frame: Any) -> None:
        demo.interrupted = True
        say(f"received signal {signum}: stopping")

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    ok = False
    try:
        demo.start()
        ok = demo.wait()
    finally:
        codes = demo.stop()
    bad = {name: c for name, c in codes.items() if c not in (0, -signal.SIGINT)}
    if bad:
        say(f"processes that did not exit cleanly: {bad}")
    if demo.interrupted:
        say(f"interrupted; logs in {cfg.out / 'logs'}")
        return 130
    if not ok:
        say(f"run failed; logs in {cfg.out / 'logs'}")
        return 1
    wait_for(lambda: (demo.bag_dir / "metadata.yaml").exists(), timeout=10.0)
    if cfg.stack == "sim":
        say(f"smoke run done: bag {demo.bag_dir}; echo_node logs in {cfg.out / 'logs'}")
        return 0
    from relloc_sim.eval.estimators import write_run_info

    write_run_info(demo.bag_dir, run_info(cfg, demo.robot_ids))
    n = evaluate(demo.bag_dir, cfg.out)
    say(f"bag: {demo.bag_dir}  (plays back with: relloc_run relloc_sim play {demo.bag_dir})")
    say(f"table: {cfg.out / 'metrics.md'}  summary plot: {cfg.out / 'summary.png'}")
    say(f"per-pair plots: {cfg.out / 'plots'}  logs: {cfg.out / 'logs'}")
    report_overload(demo.bag_dir, cfg.out)
    return 0 if n > 0 else 1


class _OneLineParser(argparse.ArgumentParser):
    """Argument errors in one line (no usage dump): team.sh shows them as its own."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def _team_parser() -> argparse.ArgumentParser:
    p = _OneLineParser(prog="team.sh", add_help=False)
    p.add_argument("step", choices=("plan", "params", "finish"))
    p.add_argument(
        "path", nargs="?", default=None, help="finish: the bag; params: the file to write"
    )
    p.add_argument("--scenario", required=True)
    p.add_argument("--duration", type=float, required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--rate", type=float, required=True)
    return p


def team_main(argv: Sequence[str] | None = None) -> int:
    """scripts/team.sh's Python steps, so that it checks and reports as the demo does.

    ``plan --scenario S --duration D --seed K --rate X``: check the arguments (one
    line on stderr and exit 2 if wrong, before anything starts) and print the
    shell lines ``IDS=…``, ``SPEC=…`` (:func:`team_relpose_spec`) and ``TOPICS=…``.
    ``params --scenario S --out FILE``: write :func:`team_params_yaml`.
    ``finish BAG --scenario …``: store the run description beside the bag and
    print the demo's tables (:func:`evaluate`, into the bag's parent folder).
    """
    p = _team_parser()
    a = p.parse_args(argv)
    a.robots, a.hardware_emulation, a.ros2_run = None, False, False
    problem = argument_problem(a)
    if problem:
        p.exit(2, f"team.sh: error: {problem}\n")
    ids = scenario_robot_ids(a.scenario, None)
    if a.step == "plan":
        print(f"IDS='{' '.join(map(str, ids))}'")
        print(f"SPEC='{team_relpose_spec(a.scenario)}'")
        print(f"TOPICS='{' '.join(record_topics(ids))}'")
        return 0
    if a.step == "params":
        if a.path is None:
            p.exit(2, "team.sh: error: params needs the output file\n")
        Path(a.path).write_text(team_params_yaml(a.scenario, ids))
        return 0
    if a.path is None:
        p.exit(2, "team.sh: error: finish needs the bag folder\n")
    from relloc_sim.eval.estimators import write_run_info

    bag = Path(a.path)
    cfg = DemoConfig(
        a.scenario, a.duration, None, a.seed, a.rate, False, False, bag.parent, 0, "full"
    )
    write_run_info(bag, {**run_info(cfg, ids), "made_by": "scripts/team.sh"})
    n = evaluate(bag, bag.parent)
    report_overload(bag, bag.parent)
    return 0 if n > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
