"""DriverCore ↔ emulator over a real pty in one process (no DDS): faults and reconnects."""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable

import numpy as np
import pytest

from relloc_sensor_driver.core.calibration import MeasurementModel
from relloc_sensor_driver.core.driver import DriverCore, SerialLink
from relloc_sensor_driver.core.emulator import (
    Faults,
    NetworkEmulator,
    PtyLink,
    build_emulator,
    geometry_from_dict,
    pump,
    relative_polar,
)
from relloc_sensor_driver.core.protocol import Configuration
from relloc_sensor_driver.core.tdma import TdmaScheduler
from relloc_sensor_driver.emulator_cli import DEFAULT_GEOMETRY

GEO = geometry_from_dict(DEFAULT_GEOMETRY)


class EmulatorThread:
    """Runs a NetworkEmulator on a PtyLink in a background thread.

    The test changes the emulator or the link only through :meth:`call`, which runs
    the change in this thread between two pump iterations. (A lock shared with the
    test thread starved it: this thread re-takes a released lock before the waiting
    thread wakes, so ``with lock:`` waited 0.9 s median, 6 s max, on an idle machine,
    and the driver core, not stepped meanwhile, counted those slots as missed.)
    """

    def __init__(self, emu: NetworkEmulator, link: PtyLink) -> None:
        self.emu, self.link = emu, link
        self.stop = threading.Event()
        self._calls: queue.SimpleQueue[tuple[Callable[[], None], threading.Event]] = (
            queue.SimpleQueue()
        )
        self.thread = threading.Thread(target=self._run, daemon=True)

    def call(self, fn: Callable[[], None], timeout: float = 5.0) -> None:
        """Run ``fn`` in the emulator thread and wait until it has run."""
        done = threading.Event()
        self._calls.put((fn, done))
        assert done.wait(timeout), "emulator thread did not run the call"

    def _run(self) -> None:
        while not self.stop.is_set():
            while not self._calls.empty():
                fn, done = self._calls.get()
                fn()
                done.set()
            if not pump(self.emu, self.link, 0.002, time.monotonic):
                time.sleep(0.002)

    def __enter__(self) -> EmulatorThread:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.link.close()


def run_core(core: DriverCore, seconds: float, until=None) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        core.step(0.01)
        if until is not None and until():
            return


@pytest.fixture
def link(tmp_path):
    lk = PtyLink(tmp_path / "ttyRELLOC0")
    lk.plug()
    yield lk
    lk.close()


def make_core(link_path: str, configuration: Configuration, out: list, slot: float = 0.1):
    return DriverCore(
        SerialLink(link_path, min_backoff=0.05, max_backoff=0.2),
        TdmaScheduler([1, 2, 3], configuration, slot),
        MeasurementModel(),
        on_measurement=lambda m, stamp, t: out.append(m),
    )


def test_mesh_pairs_once_per_cycle_in_process(link):
    emu = build_emulator([1, 2, 3], GEO, seed=3)
    out: list = []
    core = make_core(link.path, Configuration.MESH, out)
    with EmulatorThread(emu, link):
        run_core(core, 3.0)
    per_cycle = Counter(m.cycle for m in out)
    cycles = sorted(per_cycle)[1:-1]
    assert len(cycles) >= 8
    # never more than once per cycle; complete unless the shared machine stalled
    # a process for a whole slot (then the slot is missed and counted as such)
    assert max(per_cycle.values()) <= 6
    complete = sum(per_cycle[c] == 6 for c in cycles)
    assert complete >= len(cycles) - 1 - core.scheduler.stats.missed_slots, per_cycle
    pairs = Counter((m.observer_id, m.target_id) for m in out)
    assert set(pairs) == {(a, b) for a in (1, 2, 3) for b in (1, 2, 3) if a != b}
    assert core.parser.stats.rejected_total == 0
    assert core.scheduler.stats.missed_slots <= 2


def test_faults_are_counted_and_never_published(link):
    faults = Faults(
        p_dropout=0.05,
        p_outlier=0.05,
        p_interference=0.1,
        p_corrupt=0.1,
        p_garbage=0.1,
    )
    emu = build_emulator([1, 2, 3], GEO, faults=faults, seed=5)
    out: list = []
    core = make_core(link.path, Configuration.MESH, out, slot=0.05)
    with EmulatorThread(emu, link):
        run_core(core, 5.0)
    ps, ts, model = core.parser.stats, core.scheduler.stats, core.model
    assert emu.stats.corrupted_frames > 0 and emu.stats.garbage_bytes > 0
    # every corrupted frame is rejected (CRC, or header fields when they were hit)
    hit = ps.rejected["bad_crc"] + ps.rejected["bad_length"] + ps.rejected["unknown_type"]
    hit += ps.rejected["bad_version"] + ps.rejected["truncated"]
    assert hit >= emu.stats.corrupted_frames * 0.9
    assert ps.garbage_bytes > 0
    # dropouts and corrupted reports show up as missing reports
    assert sum(ts.missing_reports.values()) >= emu.stats.dropouts
    # gross errors are rejected by reason
    assert model.rejected["us_saturated"] > 0
    assert model.rejected["range_jump"] + model.rejected["toa_spread"] > 0
    # nothing published is a gross error: all within 6 sigma of the truth in range
    poses = GEO(0.0)
    err = np.array([m.range - relative_polar(poses, m.observer_id, m.target_id)[0] for m in out])
    # ~200 reports in 5 s; ~70 % survive dropouts, corrupted frames and the gates
    assert len(out) > 100
    assert np.max(np.abs(err)) < 0.06
    # the outliers that slip through the gates are rare
    kinds = emu.stats.by_kind
    assert kinds.get("outlier", 0) + kinds.get("interference", 0) > 10


def test_reconnect_after_unplug(link):
    emu = build_emulator([1, 2, 3], GEO, seed=8)
    out: list = []
    core = make_core(link.path, Configuration.STAR, out)
    with EmulatorThread(emu, link) as et:
        run_core(core, 1.5)
        n1 = len(out)
        assert n1 > 15 and core.link.is_open
        et.call(lambda: (link.unplug(), emu.drop_pending()))
        run_core(core, 1.0, until=lambda: not core.link.is_open)
        assert not core.link.is_open and core.link.disconnects == 1
        run_core(core, 0.5)  # port absent: open attempts fail with back-off
        assert core.link.open_failures >= 2
        et.call(link.plug)
        run_core(core, 5.0, until=lambda: len(out) > n1 + 15)
    assert core.link.is_open and core.link.connects == 2
    assert len(out) > n1 + 15
    cycles = [m.cycle for m in out]
    assert cycles[-1] > cycles[n1 - 1] + 10  # schedule kept running, counters continue
    # the ~15 slots that passed while unplugged are not "missed" sync slots
    assert core.scheduler.stats.missed_slots <= 3, core.scheduler.stats


def test_emulator_geometry_callback_api():
    """relloc_sim drives the emulator with its own geometry(t) callback."""
    calls: list[float] = []

    def geometry(t: float):
        calls.append(t)
        return {1: ((0.0, 0.0, 0.3), 0.0), 2: ((3.0 + 0.1 * t, 0.0, 0.3), math.pi)}

    emu = build_emulator([1, 2], geometry, seed=1, heartbeat_period=0.0)
    sched = TdmaScheduler([1, 2], Configuration.STAR, 0.1, clock=lambda: 10.0)
    s = sched.poll()
    assert s is not None
    from relloc_sensor_driver.core.protocol import decode_stream, encode

    emu.t0 = 0.0
    emu.receive(encode(s.sync_message(sched.configuration, 0.1, sched.node_ids)), 10.0)
    frames = decode_stream(emu.due(10.1))
    assert calls == [10.0] and len(frames) == 1
    m, _ = MeasurementModel().process(frames[0].msg, 10.0)
    assert m is not None and m.observer_id == 2 and m.target_id == 1
    # robot 2 at x = 4 m facing -x: robot 1 is 4 m straight ahead
    assert m.range == pytest.approx(4.0, abs=0.05)
    assert abs(m.azimuth) < 0.02


def test_moving_target_measured_at_its_slot_time(link):
    """A circling robot: each published measurement matches the emulator's truth for
    the same (observer, target, cycle), i.e. geometry is sampled at the slot's sync."""
    geo = geometry_from_dict(
        {
            "robots": {
                1: {"position": [0.0, 0.0, 0.3], "yaw_deg": 0.0},
                2: {"circle": {"center": [0.0, 0.0, 0.3], "radius": 2.5, "period_s": 6.0}},
            }
        }
    )
    emu = build_emulator([1, 2], geo, seed=4)
    out: list = []
    core = DriverCore(
        SerialLink(link.path),
        TdmaScheduler([1, 2], Configuration.MESH, 0.1),
        MeasurementModel(),
        on_measurement=lambda m, s, t: out.append(m),
    )
    with EmulatorThread(emu, link):
        run_core(core, 3.0)
    truth = {(t.observer_id, t.target_id, t.cycle): t for t in emu.truth}
    assert len(out) > 20
    err_r, err_az = [], []
    for m in out:
        t = truth[(m.observer_id, m.target_id, m.cycle)]
        err_r.append(m.range - t.range)
        if m.bearing_source == 1:  # IR: 0.3 deg noise
            err_az.append(math.remainder(m.azimuth - t.azimuth, 2 * math.pi))
    # robot 2 moves 2.6 m/s: a one-slot misalignment would be a 6 deg bearing error
    assert len(err_az) > 10
    assert np.max(np.abs(err_r)) < 0.05
    assert np.max(np.abs(err_az)) < 2.0 * math.pi / 180
    assert np.std(err_r) < 0.02
