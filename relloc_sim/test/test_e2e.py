"""End to end over a pty, three processes: node_emulator ↔ sensor_node ↔ this test (DDS).

Star and Mesh with 3 nodes; measured errors against the emulator's ground
truth must match the injected noise (thesis σ_r 9.7 mm, σ_az 0.3°, σ_el 0.2°,
ultrasonic AOA 5.8°); Mesh delivers each ordered pair once per cycle nT, Star
once per T. Unplugging the pty mid-run: the node keeps running, reports the
link loss in /diagnostics and resumes publishing.

Tolerances: a sample std of N Gaussian draws has relative standard error
1/sqrt(2N); with N >= 50 the ±30 % band is > 3 standard errors wide (±35 %
for the ultrasonic AOA, N >= 40); means must be within 5 standard errors of
zero. The emulator is seeded, so the draws repeat from run to run.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

import itertools

from relloc_sensor_driver.core.emulator import geometry_from_dict, relative_polar
from relloc_sim.procs import ProcessGroup, ros_context, spin_until, wait_for

DEG = math.pi / 180
GEOMETRY = {
    "robots": {
        1: {"position": [0.0, 0.0, 0.30], "yaw_deg": 0.0},
        2: {"position": [2.5, 1.0, 0.35], "yaw_deg": 120.0},
        3: {"position": [1.0, -2.0, 0.80], "yaw_deg": -60.0},
    }
}
SIGMA_R, SIGMA_AZ, SIGMA_EL, SIGMA_AOA = 0.0096978, 0.3 * DEG, 0.2 * DEG, 5.8005 * DEG

pytestmark = pytest.mark.slow


def _wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


class Collector:
    def __init__(self, node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from relloc_msgs.msg import RangeBearing, RawSensorFrame

        self.rb: list[tuple[float, object]] = []
        self.raw: list[object] = []
        self.diag: list[tuple[float, dict[str, tuple[int, str, dict[str, str]]]]] = []
        qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(
            RangeBearing,
            "/relloc/range_bearing",
            lambda m: self.rb.append((time.monotonic(), m)),
            qos,
        )
        node.create_subscription(RawSensorFrame, "/relloc/raw_frames", self.raw.append, qos)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def _on_diag(self, msg) -> None:
        d = {}
        for s in msg.status:
            key = s.name.rsplit(": ", 1)[-1]
            lvl = s.level if isinstance(s.level, int) else int.from_bytes(s.level, "little")
            d[key] = (lvl, s.message, {kv.key: kv.value for kv in s.values})
        self.diag.append((time.monotonic(), d))


def start_pair(
    group: ProcessGroup, tmp: Path, configuration: str, extra_emu=(), seed=7, xbee="transparent"
):
    geo = tmp / "geometry.yaml"
    geo.write_text(yaml.safe_dump(GEOMETRY))
    link = tmp / "ttyRELLOC0"
    emu = group.start(
        "relloc_sensor_driver",
        "node_emulator",
        args=[
            "--link",
            str(link),
            "--geometry",
            str(geo),
            "--seed",
            str(seed),
            "--xbee-mode",
            xbee,
            *extra_emu,
        ],
        name="emulator",
    )
    # plain argv: node_emulator takes no --ros-args, ProcessGroup.start adds them
    assert wait_for(lambda: "READY" in emu.output() or not emu.alive, 20.0), emu.output()
    assert emu.alive, emu.output()
    node = group.start(
        "relloc_sensor_driver",
        "sensor_node",
        params={
            "port": str(link),
            "configuration": configuration,
            "node_ids": [1, 2, 3],
            "slot_period": 0.1,
            "diagnostics_period": 0.5,
            "reconnect_max_backoff": 0.5,
            "xbee_mode": xbee,
        },
        name="sensor_node",
    )
    return emu, node


def errors_by_source(msgs, poses):
    out = defaultdict(list)
    for m in msgs:
        r, az, el = relative_polar(poses, m.observer_id, m.target_id)
        out["range"].append(m.range - r)
        src = "ir" if m.bearing_source == 1 else "us"
        out[f"{src}_az"].append(_wrap(m.azimuth - az))
        if src == "ir":
            out["ir_el"].append(m.elevation - el)
    return {k: np.asarray(v) for k, v in out.items()}


def check_noise(err, key, sigma, n_min, band=0.30):
    e = err[key]
    assert e.size >= n_min, f"{key}: only {e.size} samples"
    std = float(np.std(e, ddof=1))
    assert (1 - band) * sigma < std < (1 + band) * sigma, f"{key}: std {std} vs injected {sigma}"
    # bias detector: 5 standard errors (a model error, e.g. a wrong extrinsic
    # convention, shows as a bias of degrees, i.e. tens of standard errors)
    assert abs(float(np.mean(e))) < 5 * sigma / math.sqrt(e.size), f"{key}: biased"
    print(f"{key}: N={e.size} std={std:.6g} (injected {sigma:.6g}) mean={np.mean(e):.3g}")
    return std


MESH_PAIRS = {(a, b) for a in (1, 2, 3) for b in (1, 2, 3) if a != b}


@pytest.mark.parametrize(
    ("configuration", "domain", "pairs", "cycle_period", "xbee"),
    [
        ("star", 21, {(2, 1), (3, 1)}, 0.1, "transparent"),
        ("mesh", 22, MESH_PAIRS, 0.3, "transparent"),
        ("mesh", 24, MESH_PAIRS, 0.3, "api_escaped"),
    ],
    ids=["star", "mesh", "mesh-xbee-api"],
)
def test_e2e_configuration(tmp_path, configuration, domain, pairs, cycle_period, xbee):
    duration = 6.5 if configuration == "star" else 9.0
    with ProcessGroup(domain, log_dir=tmp_path / "logs") as group, ros_context(domain) as ctx:
        import rclpy

        sub = rclpy.create_node("e2e_subscriber", context=ctx)
        col = Collector(sub)
        start_pair(group, tmp_path, configuration, xbee=xbee)
        assert spin_until(sub, lambda: len(col.rb) > 5, 30.0), group.processes[-1].output()
        t_first = time.monotonic()
        spin_until(sub, lambda: time.monotonic() - t_first > duration, duration + 5)
        assert all(p.alive for p in group.processes), [p.output() for p in group.processes]
        sub.destroy_node()
        # clean shutdown on SIGINT (no escalation to SIGTERM/SIGKILL)
        codes = group.stop_all()
        assert codes == {"sensor_node": 0, "emulator": 0}, codes
        assert all(p.stop_signal_used == "SIGINT" for p in group.processes)

    msgs = [m for _, m in col.rb]
    poses = geometry_from_dict(GEOMETRY)(0.0)
    # --- TDMA: each ordered pair once per cycle, cycles nT apart
    by_cycle: dict[int, list[tuple[int, int]]] = defaultdict(list)
    stamp_of: dict[int, float] = {}
    for m in msgs:
        by_cycle[m.tdma_cycle].append((m.observer_id, m.target_id))
        if m.tdma_slot == 0:
            stamp_of[m.tdma_cycle] = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
    cycles = sorted(by_cycle)
    inner = cycles[1:-1]
    assert len(inner) >= duration / cycle_period * 0.8
    complete = 0
    for c in inner:
        got = by_cycle[c]
        assert len(got) == len(set(got)), f"cycle {c}: duplicate pair {got}"
        assert set(got) <= pairs
        complete += set(got) == pairs
    # complete unless the (shared, 2-core) machine stalled a process for a slot
    assert complete >= 0.9 * len(inner), f"{complete}/{len(inner)} complete cycles"
    assert {(m.observer_id, m.target_id) for m in msgs} == pairs
    c_sorted = sorted(stamp_of)
    periods = [
        (stamp_of[b] - stamp_of[a]) / (b - a) for a, b in itertools.pairwise(c_sorted) if b > a
    ]
    assert np.median(periods) == pytest.approx(cycle_period, rel=0.03)
    # raw frames are published too, one per report (the two topics' last
    # messages may straddle the end of the collection window)
    assert len(col.raw) >= len(msgs) - 3
    # --- accuracy vs injected noise
    err = errors_by_source(msgs, poses)
    check_noise(err, "range", SIGMA_R, 50)
    check_noise(err, "ir_az", SIGMA_AZ, 50)
    check_noise(err, "ir_el", SIGMA_EL, 50)
    if configuration == "star":  # node 3 sees node 1 below the camera's field of view
        check_noise(err, "us_az", SIGMA_AOA, 40, band=0.35)
    # --- diagnostics: healthy link, nothing rejected
    _, last = col.diag[-1]
    assert last["link"][2]["link_state"] == "up"
    assert int(last["parser"][2]["rejected_bad_crc"]) == 0
    assert float(last["parser"][2]["frame_rate_hz"]) > 0


def test_e2e_unplug_and_replug(tmp_path):
    domain = 23
    with ProcessGroup(domain, log_dir=tmp_path / "logs") as group, ros_context(domain) as ctx:
        import rclpy

        sub = rclpy.create_node("e2e_subscriber", context=ctx)
        col = Collector(sub)
        # emulator pulls the cable 4 s after its start, for 1.5 s; corrupt bytes too
        emu, node = start_pair(
            group, tmp_path, "star", extra_emu=["--unplug", "4.0:1.5", "--p-corrupt", "0.05"]
        )
        pid = node.pid
        assert spin_until(sub, lambda: len(col.rb) > 5, 30.0), node.output()

        def link_state(state: str) -> bool:
            return any(
                d.get("link", (0, "", {}))[2].get("link_state") == state for _, d in col.diag
            )

        assert spin_until(sub, lambda: link_state("down"), 20.0), emu.output() + node.output()
        t_down = next(t for t, d in col.diag if d["link"][2]["link_state"] == "down")
        lvl = next(d["link"][0] for _, d in col.diag if d["link"][2]["link_state"] == "down")
        assert lvl == 2  # ERROR
        n_before = len(col.rb)

        def resumed() -> bool:
            return sum(1 for t, _ in col.rb if t > t_down + 0.3) > 10

        assert spin_until(sub, resumed, 20.0), emu.output() + node.output()
        assert "PLUGGED" in emu.output()
        spin_until(sub, lambda: col.diag[-1][1]["link"][2]["link_state"] == "up", 5.0)
        assert node.alive and node.pid == pid
        _, last = col.diag[-1]
        link = last["link"][2]
        assert int(link["disconnects"]) >= 1 and int(link["connects"]) >= 2
        # corrupted frames are rejected and counted, never published
        assert int(last["parser"][2]["rejected_bad_crc"]) > 0
        sub.destroy_node()
    cycles = [m.tdma_cycle for _, m in col.rb]
    assert len(col.rb) > n_before
    assert cycles[-1] > cycles[n_before - 1]  # cycle counter continues after the reconnect
    poses = geometry_from_dict(GEOMETRY)(0.0)
    err = errors_by_source([m for _, m in col.rb], poses)
    assert np.max(np.abs(err["range"])) < 6 * SIGMA_R  # no corrupted value got through
