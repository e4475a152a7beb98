"""The launch-free shell scripts: scripts/robot.sh and scripts/team.sh start one
process per node, and stop every one of them (no orphans) at the end, on a
signal, and when one node dies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from relloc_sim.procs import wait_for

ROOT = Path(__file__).resolve().parents[2]


def _tree(pid: int, seen: dict[int, psutil.Process]) -> None:
    try:
        for p in psutil.Process(pid).children(recursive=True):
            seen[p.pid] = p
    except psutil.NoSuchProcess:
        pass


def _alive(seen: dict[int, psutil.Process]) -> list[int]:
    out = []
    for p in seen.values():
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p.pid)
        except psutil.NoSuchProcess:
            pass
    return out


def _node_pids(text: str) -> list[int]:
    return [int(w.split(",")[0]) for w in text.split("(pid ")[1:]]


def _robot_sh(
    tmp_path: Path, robot_id: int, nodes: str, *extra: str, new_session: bool = True
) -> subprocess.Popen[str]:
    """scripts/robot.sh for robot ``robot_id`` with ``--nodes nodes`` on domain 139, logs
    in ``tmp_path``, output captured."""
    return subprocess.Popen(
        [
            str(ROOT / "scripts/robot.sh"),
            "--id",
            str(robot_id),
            "--nodes",
            nodes,
            *extra,
            "--domain",
            "139",
            "--log-dir",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=new_session,
    )


def test_team_script_runs_and_leaves_nothing(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [
            str(ROOT / "scripts/team.sh"),
            "--scenario",
            "demo_3robots",
            "--duration",
            "6",
            "--domain",
            "138",
            "--log-dir",
            str(tmp_path),
            "--out",
            str(tmp_path / "runs"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    seen: dict[int, psutil.Process] = {}
    while proc.poll() is None:
        _tree(proc.pid, seen)
        time.sleep(0.3)
    out = proc.communicate()[0]
    assert proc.returncode == 0, out
    assert "simulation finished (code 0)" in out
    node_pids = [
        pid for r in (1, 2, 3) for pid in _node_pids((tmp_path / f"robot{r}.log").read_text())
    ]
    assert len(node_pids) == 9  # attitude, relative pose and fuser per robot
    assert wait_for(
        lambda: not _alive(seen) and not any(psutil.pid_exists(p) for p in node_pids), 10
    )
    fuser_log = (tmp_path / "robot1" / "fuser_node.log").read_text()
    assert "Traceback" not in fuser_log, fuser_log
    # the MAV (robot 3) is a holonomic target of the UGVs' relative_pose_node
    relpose_1 = (tmp_path / "robot1" / "relative_pose_node.log").read_text()
    relpose_3 = (tmp_path / "robot3" / "relative_pose_node.log").read_text()
    assert "holonomic targets 3" in relpose_1, relpose_1
    assert "holonomic targets none" in relpose_3, relpose_3
    # and knows the altitudes as in the demo (MAV: its altimeter, UGVs: on the ground)
    assert "altitude ids 3, ground ids 1,2" in relpose_1, relpose_1
    # it recorded a bag and printed the demo's tables for it, one per estimator
    (run,) = (tmp_path / "runs").iterdir()
    assert (run / "bag" / "metadata.yaml").is_file() and (run / "summary.png").is_file()
    assert "## fuser_node (distributed fuser" in out, out
    assert "## relative_pose_node (IEKF" in out, out
    assert (run / "metrics.md").read_text().split("\n## ")[0].strip() in out
    params = (run / "team_params.yaml").read_text()
    assert "/robot2/fuser_node:\n  ros__parameters:\n    altitude_ids: [3]\n" in params, params


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--duration", "-3"], "--duration and --rate must be finite and > 0"),
        (["--scenario", "demo_3robot"], "no scenario 'demo_3robot'"),
        (["--domain", "999"], "--domain must be an integer 0..232"),
        (["--bogus"], "unknown option --bogus"),
    ],
)
def test_team_script_refuses_bad_arguments_before_starting(
    tmp_path: Path, args: list[str], message: str
) -> None:
    res = subprocess.run(
        [str(ROOT / "scripts/team.sh"), *args, "--out", str(tmp_path / "runs")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2, res
    assert res.stderr.strip().splitlines() == [res.stderr.strip()], res.stderr  # one line
    assert message in res.stderr and "Traceback" not in res.stderr
    assert "[team]" not in res.stdout  # nothing started
    assert not (tmp_path / "runs").exists()


def test_demo_refuses_a_misspelled_scenario_in_one_line(tmp_path: Path) -> None:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "relloc_sim.demo",
            "--scenario",
            "demo_3robot",
            "--out",
            str(tmp_path / "d"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert (
        res.stderr.strip() == (res.stderr.strip().splitlines()[0])
        and "no scenario 'demo_3robot'; ready-made: demo_3robots" in res.stderr
    )
    assert not (tmp_path / "d").exists()


def test_robot_script_stops_all_nodes_on_sigterm(tmp_path: Path) -> None:
    proc = _robot_sh(tmp_path, 9, "attitude,relpose")
    logs = tmp_path / "attitude_node.log"
    assert wait_for(lambda: logs.exists() and "attitude_node" in logs.read_text(), 30)
    seen: dict[int, psutil.Process] = {}
    _tree(proc.pid, seen)
    os.killpg(proc.pid, signal.SIGTERM)
    out = proc.communicate(timeout=30)[0]
    assert "all nodes stopped" in out, out
    pids = _node_pids(out)
    assert len(pids) == 2
    assert wait_for(lambda: not any(psutil.pid_exists(p) for p in pids), 10)


def test_robot_script_stops_the_rest_when_a_node_dies(tmp_path: Path) -> None:
    proc = _robot_sh(tmp_path, 8, "attitude,relpose", new_session=False)
    log = tmp_path / "relative_pose_node.log"
    assert wait_for(lambda: log.exists() and log.read_text().strip() != "", 30)
    time.sleep(1.0)
    out_so_far = (tmp_path / "attitude_node.log").read_text()
    assert "Traceback" not in out_so_far
    victim = next(
        p
        for p in psutil.process_iter(["cmdline"])
        if any("relative_pose_node" in c for c in (p.info["cmdline"] or []))
        and "__ns:=/robot8" in " ".join(p.info["cmdline"] or [])
    )
    victim.kill()
    out = proc.communicate(timeout=30)[0]
    assert proc.returncode != 0
    assert "relative_pose_node exited" in out and "all nodes stopped" in out, out
    assert wait_for(lambda: not any(psutil.pid_exists(p) for p in _node_pids(out)), 10)


def test_robot_script_wires_the_fuser_to_selfloc(tmp_path: Path) -> None:
    """With selfloc_node in --nodes, fuser_node waits for the first self pose and dates
    odometry with selfloc_node's latency (what mrclam_eval evaluates), from a params
    file before the user's --params, so the user's file still overrides it."""
    user = tmp_path / "mine.yaml"
    user.write_text("/**:\n  ros__parameters:\n    p_d: 0.9\n")
    proc = _robot_sh(tmp_path, 7, "fuser,selfloc", "--params", str(user))
    try:

        def fuser_cmdline() -> list[str] | None:
            for p in psutil.process_iter(["cmdline"]):
                c = p.info["cmdline"] or []
                if any(a.endswith("/fuser_node") for a in c) and "__ns:=/robot7" in c:
                    return c
            return None

        assert wait_for(lambda: fuser_cmdline() is not None, 30)
        c = fuser_cmdline()
        assert c is not None
        files = [c[k + 1] for k, a in enumerate(c) if a == "--params-file"]
        wiring = tmp_path / "fuser_selfloc_wiring.yaml"
        assert files[1:] == [str(wiring), str(user)], c
        text = wiring.read_text()
        assert "await_self_pose: true" in text and "odom_latency: 0.2" in text, text
        log = tmp_path / "fuser_node.log"
        # the node took the files (a bad parameter would end it with a traceback)
        assert wait_for(lambda: log.exists() and "fuser_node" in log.read_text(), 30)
        time.sleep(1.0)
        assert fuser_cmdline() is not None and "Traceback" not in log.read_text()
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.communicate(timeout=30)
