"""Drive one fuser per robot (and the centralized EKF) from the relloc_sim simulator.

The thesis scenarios live in ``relloc_sim/config/scenarios`` (§5.4.1-§6.3.2).
:func:`run_scenario` feeds every robot's odometry, identified range/bearing
and anonymous scans to its own :class:`~relloc_fuser.core.fuser.Fuser` in the
simulator's event order, exchanges track lists at the given rates and
topology (with optional loss), optionally runs the centralized EKF of §5.2
relative to a reference robot on *all* odometry and measurements, and records
the pose error of every fuser's most likely track against the simulator's
relative truth (:class:`relloc_sim.core.events.RelativeTruthEvent`).

Body-frame measurements of a tilted MAV are levelled (thesis §3.3.4) with the
simulator's true attitude; the attitude filter (RINCF) belongs to
relloc_filters and is outside what these studies evaluate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from relloc_filters.geometry import leveling_rotation, polar_to_cartesian_cov, rot_z, wrap_angle
from relloc_fuser.core.centralized import CentralizedEKF
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams
from relloc_fuser.synthetic import RunResult, Sample, _sample
from relloc_sim.core.events import (
    FRAME_BODY,
    OdomEvent,
    RangeBearingEvent,
    RelativeTruthEvent,
    ScanEvent,
    TruthEvent,
)
from relloc_sim.core.scenario import Scenario, load_scenario
from relloc_sim.core.world import Simulator


@dataclass
class Exchange:
    """Who broadcasts when and to whom.

    ``rates``: Hz per sender (missing: ``default_rate``); ``topology``: sender →
    receivers (None: everyone); ``start``: first broadcast [s]; ``loss``:
    probability a delivery is dropped.
    """

    default_rate: float = 1.0
    rates: dict[int, float] = field(default_factory=dict)
    start: float = 1.5
    topology: dict[int, tuple[int, ...]] | None = None
    loss: float = 0.0
    #: fusion="relay": increment packets per second and sender (0: only in the lists)
    increment_rate: float = 0.0


def _measurement(ev: RangeBearingEvent, q_wxyz: np.ndarray | None) -> Measurement:
    z, R = polar_to_cartesian_cov(
        ev.range,
        ev.azimuth,
        ev.elevation,
        ev.range_var or 1e-4,
        ev.azimuth_var or 4e-6,
        ev.elevation_var or 4e-6,
    )
    if ev.frame == FRAME_BODY and q_wxyz is not None:
        L = leveling_rotation(q_wxyz)
        z, R = L @ z, L @ R @ L.T
    return Measurement(ev.target_id, z, R)


def run_scenario(
    scenario: str | Scenario,
    seed: int,
    exchange: Exchange,
    params: FuserParams | None = None,
    t_end: float | None = None,
    reference: int | None = None,
    observers: tuple[int, ...] | None = None,
    nav_register: bool = True,
    record_every: float = 0.5,
    gaps: tuple[tuple[float, float], ...] = (),
    self_pose_sigma: float | None = None,
    measuring: tuple[int, ...] | None = None,
    range_with_scan: bool = False,
    central_from_fuser: bool = False,
) -> RunResult:
    """Simulate and fuse; see the module docstring.

    Args:
        observers: fusers whose estimates are recorded (None: all).
        gaps: intervals [a, b) without relative measurements (§6.3.1 study).
        self_pose_sigma: if set, every robot gets a SLAM-like pose of itself in
            its navigation frame at 10 Hz with this σ [m] (σ/5 rad on heading).
        measuring: robots whose relative measurements are used (None: all).
        range_with_scan: §6.3.2 simulation 2 — identified ranges combined with the
            observer's anonymous scan of the same instant (or the next one within
            0.15 s: the simulator emits a slot's range before its scan): the detections
            whose range agrees (3σ + 5 cm) become candidate positions of the ranged
            robot at the scan's time, associated by the multi-hypothesis rules
            restricted to it; scans are not used alone.
        central_from_fuser: with ``reference``, a second centralized EKF initialised
            the way the fusers are (issue 16 item 3): at the first recording of the
            reference's fuser (``reference`` in ``observers``) with a
            heading-initialised estimate of every other robot, from those estimates
            (pose (4,) and covariance (4, 4) blocks); it then gets the same odometry
            and sightings as the one started at the truth (``RunResult.central_same``).
    """
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    for r in sc.robots:
        sensors = r.sensors
        if isinstance(sensors, dict):
            sensors.pop("imu", None)  # not used by the fuser; saves simulation time
    sim = Simulator(sc, seed, pair_truth=True)
    params = params or FuserParams()
    ids = sorted(r.id for r in sc.robots)
    fusers = {
        r: Fuser(r, params, seed=seed * 1000 + r, team=tuple(ids), nav_register=nav_register)
        for r in ids
    }
    rng = np.random.default_rng([seed, 99])
    inc_rng = np.random.default_rng([seed, 98])  # own stream: list losses unchanged by packets
    central: CentralizedEKF | None = None
    central_same: CentralizedEKF | None = None
    same_samples: list[Sample] = []
    last_input: dict[int, tuple[np.ndarray, float, np.ndarray]] = {}
    q_true: dict[int, np.ndarray] = {}
    g0: dict[int, np.ndarray] = {}
    last_pose_t: dict[int, float] = {}
    next_tx = dict.fromkeys(ids, exchange.start)
    next_inc = dict.fromkeys(ids, exchange.start)
    bytes_sent = dict.fromkeys(ids, 0)
    samples: list[Sample] = []
    csamples: list[Sample] = []
    next_rec: dict[int, float] = {}
    meas_set = set(measuring) if measuring is not None else set(ids)
    pending_ranges: dict[int, list[RangeBearingEvent]] = {}  # range_with_scan: await the scan
    cpu_f = cpu_c = 0.0
    t_now = 0.0

    def broadcasts(t: float) -> float:
        """Lists due at t are all built first, then delivered (simultaneous broadcasts)."""
        c0 = time.process_time()
        due = []
        for s in ids:
            if t + 1e-9 >= next_tx[s]:
                while t + 1e-9 >= next_tx[s]:
                    next_tx[s] += 1.0 / exchange.rates.get(s, exchange.default_rate)
                lst = fusers[s].track_list(t)
                bytes_sent[s] += lst.wire_bytes()
                due.append((s, lst))
        for s, lst in due:
            rec = ids if exchange.topology is None else exchange.topology.get(s, ())
            for r in rec:
                if r != s and rng.random() >= exchange.loss:
                    fusers[r].fuse(lst)
        if exchange.increment_rate > 0.0:
            for s in ids:
                if t + 1e-9 < next_inc[s]:
                    continue
                while t + 1e-9 >= next_inc[s]:
                    next_inc[s] += 1.0 / exchange.increment_rate
                pkt = fusers[s].increment_packet()
                if pkt is None:
                    continue
                bytes_sent[s] += pkt.wire_bytes()
                rec = ids if exchange.topology is None else exchange.topology.get(s, ())
                for r in rec:
                    if r != s and inc_rng.random() >= exchange.loss:
                        fusers[r].receive_increments(pkt)
        return time.process_time() - c0

    pending: list[OdomEvent] = []

    def flush_central() -> float:
        """Centralized prediction with the trapezoidal input of every robot's new sample."""
        c0 = time.process_time()
        new = {}
        for e in pending:
            q = np.array([e.v_var or 1e-4] * 3 + [e.omega_var or 1e-6]) * 0.05
            new[e.robot_id] = (np.asarray(e.v_body), float(e.omega_body[2]), q)
        last_input.update(new)
        for c in (central, central_same):
            if c is None or not pending:
                continue
            for r, (v, w, q) in new.items():
                old = c.u[r]
                c.set_input(r, 0.5 * (old[:3] + v), 0.5 * (old[3] + w), q)
            c.predict(pending[0].t)
            for r, (v, w, q) in new.items():
                c.set_input(r, v, w, q)
        pending.clear()
        return time.process_time() - c0

    for ev in sim.run(t_end):
        if not isinstance(ev, OdomEvent):
            cpu_c += flush_central()
        if ev.t > t_now + 1e-9:
            cpu_f += broadcasts(t_now)
            t_now = ev.t
        if isinstance(ev, OdomEvent):
            c0 = time.process_time()
            fusers[ev.robot_id].odometry(
                ev.t, ev.v_body, float(ev.omega_body[2]), ev.v_var, ev.omega_var
            )
            cpu_f += time.process_time() - c0
            if reference is not None:
                if pending and pending[0].t != ev.t:
                    cpu_c += flush_central()
                pending.append(ev)
        elif isinstance(ev, TruthEvent):
            q_true[ev.robot_id] = np.asarray(ev.q_wxyz)
            yaw = 2.0 * math.atan2(ev.q_wxyz[3], ev.q_wxyz[0])
            g = np.array([*ev.p_world, yaw])
            if ev.robot_id not in g0:
                g0[ev.robot_id] = g
            if self_pose_sigma is not None and ev.t - last_pose_t.get(ev.robot_id, -1.0) >= 0.099:
                last_pose_t[ev.robot_id] = ev.t
                a = g0[ev.robot_id]
                rel = np.r_[rot_z(a[3]).T @ (g[:3] - a[:3]), wrap_angle(g[3] - a[3])]
                s = self_pose_sigma
                sd = np.array([s, s, s, s / 5.0])
                fusers[ev.robot_id].self_pose(ev.t, rel + rng.normal(size=4) * sd, np.diag(sd**2))
        elif isinstance(ev, RangeBearingEvent):
            if ev.observer_id not in meas_set or any(a <= ev.t < b for a, b in gaps):
                continue
            m = _measurement(ev, q_true.get(ev.observer_id))
            if range_with_scan:
                pending_ranges.setdefault(ev.observer_id, []).append(ev)
                continue
            if ev.target_id != 0:
                c0 = time.process_time()
                for c in (central, central_same):
                    if c is not None:
                        c.predict(ev.t)
                        c.correct(ev.observer_id, ev.target_id, m.z, m.R)
                cpu_c += time.process_time() - c0
            c0 = time.process_time()
            fusers[ev.observer_id].correct(ev.t, [m])
            cpu_f += time.process_time() - c0
        elif isinstance(ev, ScanEvent):
            if ev.observer_id not in meas_set or any(a <= ev.t < b for a, b in gaps):
                continue
            if range_with_scan:
                q_obs = q_true.get(ev.observer_id)
                for rng_ev in pending_ranges.pop(ev.observer_id, []):
                    if ev.t - rng_ev.t > 0.15:
                        continue
                    tol = 3.0 * math.sqrt(2.0 * (rng_ev.range_var or 1e-4)) + 0.05
                    cands = [
                        _measurement(d, q_obs)
                        for d in ev.detections
                        if abs(d.range - rng_ev.range) < tol
                    ]
                    c0 = time.process_time()
                    fusers[ev.observer_id].correct_anonymous(
                        ev.t, cands, robots=(rng_ev.target_id,)
                    )
                    cpu_f += time.process_time() - c0
                continue
            q_obs = q_true.get(ev.observer_id)
            ms = [_measurement(d, q_obs) for d in ev.detections]
            for m in ms:
                m.target_id = 0
            c0 = time.process_time()
            fusers[ev.observer_id].correct_anonymous(ev.t, ms)
            cpu_f += time.process_time() - c0
        elif isinstance(ev, RelativeTruthEvent):
            l = ev.observer_id
            if central is None and reference is not None and l == reference:
                x0 = {i: ev.x[k, :4].copy() for k, i in enumerate(ev.target_ids)}
                central = CentralizedEKF(reference, ids, x0, np.diag([1e-4] * 4))
                central.predict(ev.t)
            if ev.t + 1e-9 < next_rec.get(l, 0.0):
                continue
            next_rec[l] = ev.t + record_every
            if observers is None or l in observers:
                fusers[l].advance(ev.t)
                est = fusers[l].estimates()
                for k, i in enumerate(ev.target_ids):
                    e = est.get(i)
                    if e is not None:
                        samples.append(
                            _sample(
                                ev.t, l, i, e.x[:4], e.P[:4, :4], ev.x[k, :4], e.heading_initialized
                            )
                        )
                others = [i for i in ids if i != l]
                if (
                    central_from_fuser
                    and central_same is None
                    and l == reference
                    and all(i in est and est[i].heading_initialized for i in others)
                ):
                    central_same = CentralizedEKF(
                        l,
                        ids,
                        {i: est[i].x[:4].copy() for i in others},
                        {i: 0.5 * (est[i].P[:4, :4] + est[i].P[:4, :4].T) for i in others},
                    )
                    central_same.predict(ev.t)
                    for rid, (v, w, q) in last_input.items():
                        central_same.set_input(rid, v, w, q)
            if central_same is not None and l == central_same.l:
                central_same.predict(ev.t)
                for k, i in enumerate(ev.target_ids):
                    xc, Pc = central_same.estimate(i)
                    same_samples.append(_sample(ev.t, l, i, xc, Pc, ev.x[k, :4], True))
            if central is not None and l == central.l:
                central.predict(ev.t)
                for k, i in enumerate(ev.target_ids):
                    xc, Pc = central.estimate(i)
                    csamples.append(_sample(ev.t, l, i, xc, Pc, ev.x[k, :4], True))
    cpu_f += broadcasts(t_now)
    return RunResult(samples, csamples, fusers, bytes_sent, t_now, cpu_f, cpu_c, same_samples)
