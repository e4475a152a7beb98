"""The README's main command: a short demo run end to end, and Ctrl-C cleanup.

* A short run (20 simulated seconds at twice real time) exits 0, prints the
  accuracy table with finite numbers for every ordered pair of the fuser,
  writes a bag the project's reader opens, and leaves no process behind.
* SIGINT in the middle of a run stops every process it started (checked on
  the whole process tree seen while running) and exits with 130.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from relloc_sim.procs import wait_for


def _start_demo(tmp_path: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "relloc_sim.demo", "--out", str(tmp_path), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _alive(procs: list[psutil.Process]) -> list[str]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(f"{p.pid} {' '.join(p.cmdline()[:3])}")
        except psutil.NoSuchProcess:
            pass
    return out


def _fuser_counters(out: str, tmp_path: Path) -> str:
    """The fusers' last non-zero diagnostics counters in the run's bag (for a failure
    message: resets, refused inputs and missing lists tell a scheduling fault apart)."""
    from relloc_sim.bag.reader import BagReader

    try:
        bag = next(tmp_path.glob("*/bag"))
        last: dict[str, dict[str, str]] = {}
        with BagReader(bag) as reader:
            for m in reader.messages(["/diagnostics"]):
                for st in reader.deserialize(m).status:
                    if st.name.startswith("relloc_fuser:"):
                        last[st.name] = {kv.key: kv.value for kv in st.values}
    except Exception as exc:  # only for the message of a failing test
        return f"(no diagnostics: {exc!r})"
    lines = [
        f"{name}: " + ", ".join(f"{k}={v}" for k, v in kv.items() if v not in ("0", "0.0", ""))
        for name, kv in sorted(last.items())
    ]
    return "\n".join(lines + [ln for ln in out.splitlines() if "WARNING" in ln or "  " in ln[:2]])


@pytest.mark.timeout(600)
def test_short_demo_prints_finite_table_and_cleans_up(tmp_path: Path) -> None:
    duration = 20.0
    demo = _start_demo(tmp_path, "--duration", f"{duration:g}", "--rate", "2", "--domain-id", "135")
    seen: dict[int, psutil.Process] = {}
    # no wall budget of our own: the demo gives up when the simulator stalls (it slows
    # its clock under load: 0.24x of the asked 2x at load 28 took 86 s of wall time)
    deadline = time.monotonic() + 540
    while demo.poll() is None and time.monotonic() < deadline:
        for p in _descendants(demo.pid):
            seen[p.pid] = p
        time.sleep(0.5)
    out = demo.communicate(timeout=30)[0]
    assert demo.returncode == 0, out
    assert len(seen) >= 10, f"expected sim + 9 nodes + recorder, saw {len(seen)}"
    # fuser table: one row per ordered pair of the 3 robots, finite RMSE and ANEES
    fuser = out.split("## fuser_node", 1)[1].split("##", 1)[0]
    rows = re.findall(r"^\| (\d)→(\d) \|(.*)$", fuser, flags=re.M)
    assert {(a, b) for a, b, _ in rows} == {(a, b) for a in "123" for b in "123" if a != b}, fuser
    whole_run_rmse, converged_rmse = [], []
    for _, _, rest in rows:
        cells = [c.strip() for c in rest.split("|")]
        pos_rmse, theta_rmse, anees = cells[1], cells[2], cells[5].split()[0]
        assert all(math.isfinite(float(x)) for x in (pos_rmse, theta_rmse, anees)), rest
        whole_run_rmse.append(float(pos_rmse))
        # after t_conv, for pairs that converged with 5 s of the run left (a pair that
        # converged in the last second is scored on a second just after an episode)
        if cells[0] != "—" and float(cells[0]) <= duration - 5.0:
            converged_rmse.append(float(cells[3]))
    why = f"{fuser}\n{_fuser_counters(out, tmp_path)}"
    # Measured at --rate 2 (20 s, seed 1) with three helpers' jobs on the 2 cores
    # (load 8-14, main at b0e4d97), fuser whole-run position RMSE per pair: 0.030-0.145,
    # 0.024-0.051, 0.019-0.177 and 0.021-0.067 m (medians 0.04-0.08 m); one run with
    # the fusers 2 s behind their inputs (3 lists sent in 20 s) 0.069-0.211 m. Before
    # b0e4d97 idle fresh clones gave 0.08-1.83 m (median 0.51): the node clock lagged
    # the inputs' stamps, so drains refused 50-200 odometry messages as stamp_future,
    # and batches spanning a lagging imu/data stream were left unsorted and reset the
    # fuser (relloc_filters.rosinputs). With two busy loops beside a fresh clone's suite
    # (main at e8f5fcb) one pair had 0.82 m over the whole run from its first 6.5 s
    # (0.023 m after convergence), the others 0.03-0.04 m. In CI (e47dbb8) five pairs
    # converged only at 17.9-18.8 s (heading), whole-run 0.05-0.32 m (median 0.10), one
    # 0.18 m in the 1.2 s after its t_conv: cause not found (no logs); 7 runs at load
    # 8-32 on 2026-12-24: every pair t_conv <= 4 s, whole run 0.02-0.10 m (an 8th, at
    # load 28, was stopped by the demo's former 100 s wall budget). Bounds: whole-run
    # median 0.15 m (about 2x the worst measured median), 1.5 m for any pair's whole
    # run (a start-up episode), and 0.15 m after convergence on every pair that
    # converged with 5 s left (measured: at most 0.08 m).
    assert sorted(whole_run_rmse)[len(whole_run_rmse) // 2] < 0.15, why
    assert max(whole_run_rmse) < 1.5, why
    assert converged_rmse and max(converged_rmse) < 0.15, why
    bag = next(tmp_path.glob("*/bag"))
    _evaluate_gives_the_demo_tables(bag, out, tmp_path)
    from relloc_sim.bag.reader import BagReader

    with BagReader(bag) as reader:
        counts = reader.message_counts
    assert counts.get("/robot1/relloc/estimates", 0) > 10 and counts.get("/truth/robot1", 0) > 10
    _bag_has_both_kinds_of_transform(bag)
    assert not _alive(list(seen.values())), _alive(list(seen.values()))

    # ... and it plays back with the project's player
    import rclpy.node

    from relloc_msgs.msg import RelativePoseArray
    from relloc_sim.procs import ProcessGroup, ros_context, spin_until

    got: list[RelativePoseArray] = []
    with ros_context(137) as ctx, ProcessGroup(137) as group:
        node = rclpy.node.Node("demo_bag_probe", context=ctx)
        node.create_subscription(RelativePoseArray, "/robot1/relloc/estimates", got.append, 100)
        group.start(
            "relloc_sim",
            "play",
            args=[
                str(bag),
                "--rate",
                "10",
                "--wait-subscribers",
                "1",
                "--topics",
                "/robot1/relloc/estimates",
            ],
        )
        assert spin_until(node, lambda: len(got) >= 10, timeout=30), len(got)
        node.destroy_node()
    assert all(m.observer_id == 1 for m in got)


def _bag_has_both_kinds_of_transform(bag: Path) -> None:
    """/tf in the demo bag carries each robot's ``base_link → base_stabilized`` (attitude_node)
    and every neighbour under ``base_stabilized`` from both estimators (fuser_node's
    ``robotN/relloc/robotM``, relative_pose_node's ``robotN/relloc_iekf/robotM``)."""
    from relloc_sim.bag.reader import BagReader

    edges: set[tuple[str, str]] = set()
    with BagReader(bag) as reader:
        for m in reader.messages(["/tf"]):
            edges |= {
                (t.header.frame_id, t.child_frame_id) for t in reader.deserialize(m).transforms
            }
    robots = (1, 2, 3)
    want = {(f"robot{n}/base_link", f"robot{n}/base_stabilized") for n in robots}
    for kind in ("relloc", "relloc_iekf"):
        want |= {
            (f"robot{n}/base_stabilized", f"robot{n}/{kind}/robot{m}")
            for n in robots
            for m in robots
            if m != n
        }
    assert want <= edges, sorted(want - edges)


def _evaluate_gives_the_demo_tables(bag: Path, demo_out: str, tmp_path: Path) -> None:
    """``evaluate <bag>`` prints exactly the demo's tables (one per estimator, scored on
    its own topics only), and the run's description travels with the bag."""
    demo_tables = demo_out[demo_out.index("## ") : demo_out.index("[demo] bag:")].strip()
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "relloc_sim.eval.cli",
            str(bag),
            "--out",
            str(tmp_path / "ev"),
            "--no-plots",
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout[: res.stdout.index("[evaluate]")].strip() == demo_tables
    assert demo_tables.count("## ") == 2  # fuser_node and relative_pose_node
    report = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert report["run"]["scenario"] == "demo_3robots" and report["run"]["seed"] == 1
    from relloc_sim.bag.reader import BagReader

    with BagReader(bag) as reader:
        counts = reader.message_counts
    for label, suffix in (("fuser", "relloc/estimates"), ("filters", "relloc/relative_poses")):
        for row in report["estimators"][label]["pairs"]:
            topic = f"/robot{row['observer']}/{suffix}"
            # at most one sample per message of its own topic: nothing merged in
            assert 0 < row["accuracy"]["n"] <= counts[topic], (label, row["accuracy"]["n"])


@pytest.mark.timeout(120)
def test_ctrl_c_leaves_no_process_behind(tmp_path: Path) -> None:
    demo = _start_demo(tmp_path, "--duration", "120", "--domain-id", "136")
    seen: dict[int, psutil.Process] = {}

    def running() -> bool:
        for p in _descendants(demo.pid):
            seen[p.pid] = p
        return len(seen) >= 10

    assert wait_for(running, timeout=60, interval=0.2), demo.communicate(timeout=5)[0]
    time.sleep(3.0)  # let the nodes get going
    for p in _descendants(demo.pid):
        seen[p.pid] = p
    demo.send_signal(signal.SIGINT)
    out = demo.communicate(timeout=60)[0]
    assert demo.returncode == 130, out
    assert "interrupted" in out
    assert wait_for(lambda: not _alive(list(seen.values())), timeout=10), _alive(
        list(seen.values())
    )


def test_attitude_setup_levels_the_simulated_imu() -> None:
    """The demo's attitude_node figures (attitude_setup) keep roll/pitch within 0.3 deg
    on the simulated IMU; the shipped BROAD figures (gyro bias walk 20x too small for
    it) gave 1-2 deg, i.e. 0.05-0.1 m per 3 m of range after levelling (the round-2
    demo regression). Same service and filter as attitude_node, 30 s of demo_3robots,
    tilt RMS after 15 s: measured 0.09 deg with attitude_setup, 2.8 deg shipped."""
    import numpy as np
    import yaml

    from relloc_filters.core.attitude.service import (
        AttitudeService,
        config_from_params,
        node_yaml_path,
    )
    from relloc_sim.core.events import ImuEvent, MagEvent, OdomEvent
    from relloc_sim.core.world import Simulator
    from relloc_sim.demo import attitude_setup

    def tilt_rms(cfg_of: dict[int, object]) -> float:
        sim = Simulator("demo_3robots", seed=1)
        svc = {r: AttitudeService(cfg) for r, cfg in cfg_of.items()}  # type: ignore[arg-type]
        errs = []
        for e in sim.run(30.0):
            s = svc.get(getattr(e, "robot_id", 0))
            if s is None:
                continue
            if isinstance(e, MagEvent):
                s.on_mag(e.t, 1e6 * np.asarray(e.field))
            elif isinstance(e, OdomEvent):
                s.on_odom(e.t, e.v_body, e.omega_body)
            elif isinstance(e, ImuEvent):
                est = s.on_imu(e.t, e.gyro, e.accel)
                if est is None or e.t < 15.0:
                    continue
                w, x, y, z = est.q_wxyz
                R_est = np.array(
                    [
                        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                    ]
                )
                R_true = sim.states(e.t)[e.robot_id].R_world_body
                g_est, g_true = R_est.T @ [0, 0, 1.0], R_true.T @ [0, 0, 1.0]  # up in body
                errs.append(np.degrees(np.arccos(np.clip(g_est @ g_true, -1.0, 1.0))))
        return float(np.sqrt(np.mean(np.square(errs))))

    params = yaml.safe_load(node_yaml_path().read_text())["/**"]["ros__parameters"]
    shipped = config_from_params(params)
    demo = {
        r: config_from_params({**params, **attitude_setup("demo_3robots", r)}) for r in (1, 2, 3)
    }
    assert tilt_rms(demo) < 0.3
    assert tilt_rms({r: shipped for r in (1, 2, 3)}) > 0.6  # what the check guards against


def test_hardware_emulation_setup_matches_the_scenario_sensor_and_tilts_mav_cameras(
    tmp_path: Path,
):
    """--hardware-emulation: the emulated nodes measure with the scenario's range/bearing
    noise and every node's calibration (written for both emulator_bridge and sensor_node)
    reports it, so the driver's IR fixes are consistent with what was injected (normalised
    azimuth/elevation errors of unit variance); a MAV's camera is pitched down, so the
    emulated MAV sees the ground robots' IR markers (demo_3robots seed 0, 60 s: 3->1 100 %,
    3->2 >= 85 % IR, against 4 % / 10 % with the thesis' level camera); both nodes get
    altitude_ids = MAVs, ground_ids = UGVs."""
    import numpy as np
    from scipy.stats import chi2

    from relloc_sensor_driver.core.calibration import MeasurementModel, NodeCalibration
    from relloc_sensor_driver.core.emulator import EmulatedNode, Noise, relative_position
    from relloc_sim.core.scenario import load_scenario
    from relloc_sim.core.world import Simulator
    from relloc_sim.demo import (
        MAV_CAMERA_PITCH_DEG,
        altitude_setup,
        emulation_sensor_setup,
        relative_pose_setup,
        scenario_robot_types,
    )

    types = scenario_robot_types("demo_3robots", [1, 2, 3])
    assert altitude_setup(types) == {"altitude_ids": [3], "ground_ids": [1, 2]}
    assert relative_pose_setup(1, types)[0]["altitude_ids"] == [3]
    noise, entries = emulation_sensor_setup(tmp_path, "demo_3robots", [1, 2, 3])
    rb = load_scenario("demo_3robots").robot(1).sensors["range_bearing"]
    assert noise == {
        "sigma_range": rb.sigma_range,
        "sigma_azimuth": rb.sigma_azimuth,
        "sigma_elevation": rb.sigma_elevation,
    }
    cals = {int(nid): NodeCalibration.load(path) for nid, path in (e.split("=") for e in entries)}
    assert sorted(cals) == [1, 2, 3]
    level_pitch = NodeCalibration().camera.rpy[1]
    assert math.degrees(cals[3].camera.rpy[1]) == pytest.approx(MAV_CAMERA_PITCH_DEG)
    assert cals[1].camera.rpy[1] == pytest.approx(level_pitch)
    for cal in cals.values():
        assert cal.range.sigma_r == pytest.approx(rb.sigma_range)
        assert cal.camera.sigma_floor == pytest.approx((rb.sigma_azimuth, rb.sigma_elevation))
    injected = Noise(sigma_r=rb.sigma_range, sigma_az=rb.sigma_azimuth, sigma_el=rb.sigma_elevation)
    sim = Simulator("demo_3robots")
    ir: dict[tuple[str, int], int] = {}
    z2: list[float] = []  # squared normalised IR bearing errors of the matched sensor
    for name, cal in (("down", cals[3]), ("level", NodeCalibration())):
        node = EmulatedNode(
            3, cal, injected if name == "down" else None, rng=np.random.default_rng(0)
        )
        model = MeasurementModel({3: cal})
        for k in range(0, 600, 3):
            st = sim.states(0.1 * k)
            poses = {r: (tuple(s.p_world), float(s.yaw)) for r, s in st.items()}
            for tx in (1, 2):
                rep, truth = node.measure(relative_position(poses, 3, tx), k, 0, tx, 0.1 * k)
                m, _ = model.process(rep, 0.1 * k)  # type: ignore[arg-type]
                seen = m is not None and m.bearing_source == 1
                ir[name, tx] = ir.get((name, tx), 0) + int(seen)
                if seen and name == "down":
                    d_az = math.remainder(m.azimuth - truth.azimuth, math.tau)
                    z2 += [
                        d_az**2 / m.azimuth_variance,
                        (m.elevation - truth.elevation) ** 2 / m.elevation_variance,
                    ]
    assert ir["down", 1] >= 195 and ir["down", 2] >= 170
    assert ir["level", 1] <= 30 and ir["level", 2] <= 40
    n = len(z2)
    assert chi2.ppf(0.001, n) / n < float(np.mean(z2)) < chi2.ppf(0.999, n) / n, np.mean(z2)


def test_demo_fusion_option_and_increments_recorded() -> None:
    """--fusion sets fuser_node's fusion (absent: the node's declared default, not
    passed) and is kept in relloc_run.json; the bag records /relloc/increments, what
    an in-process replay of a relay run needs."""
    from relloc_sim.demo import parse_args, record_topics, run_info

    cfg = parse_args(["--fusion", "relay", "--duration", "5"])
    assert cfg.fusion == "relay" and run_info(cfg, [1, 2])["fusion"] == "relay"
    assert parse_args(["--duration", "5"]).fusion is None
    assert "/relloc/increments" in record_topics([1, 2])
