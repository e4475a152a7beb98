"""Small seeded kinematic multi-robot simulation driving fusers (thesis §5.4 set-up).

Stands in for ``relloc_sim`` (not yet landed when the fuser was written) for
the fuser's own tests and studies. It reproduces the set-up of §5.4: robots
follow given body-velocity profiles (2.5D unicycles, optional vertical
speed); odometry is the true body velocity plus white noise (σ_v per axis,
σ_ω); every robot measures every other robot within range in polar form
(σ_r, σ_α on azimuth and elevation) with detection probability P_D; fusers
broadcast at per-robot rates from a start time along a given topology.
A :class:`~relloc_fuser.core.centralized.CentralizedEKF` relative to robot
``reference`` can run beside them on all odometry and all measurements.

Time is discrete with step ``dt`` (odometry rate); measurements every
``meas_every`` steps; a broadcast is delivered to its receivers at the time it
is made (the fusers handle delay and loss themselves; loss is simulated).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import polar_to_cartesian_cov, rot_z, wrap_angle
from relloc_fuser.core.centralized import CentralizedEKF
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.tracks import TrackList

FloatArray = NDArray[np.float64]
VelocityProfile = Callable[[float], tuple[float, float, float, float]]  # t -> (vx, vy, vz, ω)


def constant(vx: float = 0.0, omega: float = 0.0, vz: float = 0.0) -> VelocityProfile:
    """Constant body velocity (vx [m/s], ω [rad/s], vz [m/s])."""
    return lambda t: (vx, 0.0, vz, omega)


def oscillating(vx: float, omega: float, period: float, vz: float = 0.0) -> VelocityProfile:
    """Forward speed vx with a turn rate ω·sin(2πt/period) (weaving path)."""
    return lambda t: (
        vx,
        0.0,
        vz * math.cos(2 * math.pi * t / period),
        omega * math.sin(2 * math.pi * t / period),
    )


@dataclass
class RobotSpec:
    """Robot id, initial world pose (x, y, z, θ) and body-velocity profile."""

    robot_id: int
    pose0: tuple[float, float, float, float]
    profile: VelocityProfile


@dataclass
class Scenario:
    """A §5.4-style simulation set-up (noise figures of the thesis as defaults)."""

    robots: list[RobotSpec]
    t_end: float
    dt: float = 0.05
    meas_every: int = 2
    sigma_v: float = 0.01
    sigma_omega: float = 0.001
    sigma_r: float = 0.01
    sigma_alpha: float = 0.002
    p_d: float = 0.9
    sensing_range: float = math.inf
    broadcast_rate: dict[int, float] = field(default_factory=dict)  # default 1 Hz
    broadcast_start: float = 1.5
    topology: dict[int, tuple[int, ...]] | None = None  # sender -> receivers (None: all)
    loss: float = 0.0
    measuring: tuple[int, ...] | None = None  # robots with a relative sensor (None: all)
    anonymous: tuple[int, ...] = ()  # robots whose detections carry no identity
    clutter_rate: float = 0.0  # mean clutter detections per anonymous scan
    gaps: list[tuple[float, float]] = field(default_factory=list)  # no measurements in [a, b)
    self_pose_sigma: float | None = None  # robots receive a SLAM-like pose with this σ [m]


@dataclass
class Truth:
    """World poses (n, 4) and body velocities (n, 4) of all robots at one time."""

    pose: dict[int, FloatArray]
    vel: dict[int, FloatArray]


def relative_truth(truth: Truth, l: int, i: int) -> FloatArray:
    """8-D truth x^{l,i}: pose of i in l's frame, i's body velocity and turn rate."""
    gl, gi = truth.pose[l], truth.pose[i]
    x = np.zeros(8)
    x[:3] = rot_z(gl[3]).T @ (gi[:3] - gl[:3])
    x[3] = wrap_angle(gi[3] - gl[3])
    x[4:] = truth.vel[i]
    return x


@dataclass
class Sample:
    """Error of fuser l's best estimate of robot i at time t (pose rows)."""

    t: float
    l: int
    i: int
    err: FloatArray  # (4,) estimate − truth, heading wrapped
    var: FloatArray  # (4,) diagonal of the estimate's covariance
    nees: float
    initialized: bool


@dataclass
class RunResult:
    samples: list[Sample]
    central: list[Sample]
    fusers: dict[int, Fuser]
    bytes_sent: dict[int, int]
    t_end: float
    cpu_fuser: float = 0.0
    cpu_central: float = 0.0
    #: the centralized EKF initialised like the fusers (``central_from_fuser``): from
    #: the reference's own fuser estimates once it has one of every robot
    central_same: list[Sample] = field(default_factory=list)


def run(
    sc: Scenario,
    seed: int,
    params: FuserParams | None = None,
    reference: int | None = None,
    nav_register: bool = True,
    record_every: float = 0.5,
    record_all: bool = True,
    deliver: Callable[[Fuser, TrackList, float], object] | None = None,
    fusers: dict[int, Fuser] | None = None,
) -> RunResult:
    """Simulate ``sc`` with one fuser per robot; return per-sample errors.

    Args:
        seed: seeds the simulation noise and (seed + robot id) each fuser.
        reference: robot id of a centralized EKF to run beside (None: none).
        record_all: record every fuser's estimates (else only ``reference``'s
            or the first robot's).
        deliver: called as ``deliver(receiver, list, t)`` instead of
            ``receiver.fuse(list)`` for every list that reaches a receiver
            (tests: signing, verification, attackers, lying peers).
        fusers: run these fusers instead of new ones (e.g. to replay a scenario
            into fusers that already ran: a clock jump back to t = 0).
    """
    import time

    rng = np.random.default_rng(seed)
    params = params or FuserParams()
    ids = [r.robot_id for r in sc.robots]
    spec = {r.robot_id: r for r in sc.robots}
    pose = {r.robot_id: np.array(r.pose0, dtype=float) for r in sc.robots}
    if fusers is None:
        fusers = {
            r: Fuser(r, params, seed=seed * 1000 + r, team=tuple(ids), nav_register=nav_register)
            for r in ids
        }
    nav0 = {r: pose[r].copy() for r in ids}
    central: CentralizedEKF | None = None
    if reference is not None:
        x0 = {}
        for r in ids:
            if r == reference:
                continue
            tr = Truth(pose, {k: np.zeros(4) for k in ids})
            x0[r] = relative_truth(tr, reference, r)[:4]
        central = CentralizedEKF(reference, ids, x0, np.diag([1e-4, 1e-4, 1e-4, 1e-4]))
    rates = {r: sc.broadcast_rate.get(r, 1.0) for r in ids}
    next_tx = {r: sc.broadcast_start for r in ids}
    bytes_sent = dict.fromkeys(ids, 0)
    samples: list[Sample] = []
    csamples: list[Sample] = []
    measuring = set(sc.measuring if sc.measuring is not None else ids)
    var_r, var_a = sc.sigma_r**2, sc.sigma_alpha**2
    next_rec = 0.0
    n_steps = round(sc.t_end / sc.dt)
    cpu_f = 0.0
    cpu_c = 0.0
    for k in range(n_steps + 1):
        t = k * sc.dt
        vel = {}
        for r in ids:
            vx, vy, vz, om = spec[r].profile(t)
            vel[r] = np.array([vx, vy, vz, om])
        truth = Truth(pose, vel)
        # odometry
        for r in ids:
            v_m = vel[r][:3] + rng.normal(0.0, sc.sigma_v, 3)
            om_m = vel[r][3] + rng.normal(0.0, sc.sigma_omega)
            c0 = time.process_time()
            fusers[r].odometry(t, v_m, om_m, sc.sigma_v**2, sc.sigma_omega**2)
            cpu_f += time.process_time() - c0
            if central is not None:
                c0 = time.process_time()
                central.predict(t)
                central.set_input(
                    r, v_m, om_m, np.array([sc.sigma_v**2] * 3 + [sc.sigma_omega**2]) * sc.dt
                )
                cpu_c += time.process_time() - c0
            if sc.self_pose_sigma is not None and k % sc.meas_every == 0:
                g = pose[r].copy()
                g0 = nav0[r]
                rel = np.zeros(4)
                rel[:3] = rot_z(g0[3]).T @ (g[:3] - g0[:3])
                rel[3] = wrap_angle(g[3] - g0[3])
                s = sc.self_pose_sigma
                noisy = rel + rng.normal(0.0, 1.0, 4) * np.array([s, s, s, s / 5.0])
                fusers[r].self_pose(t, noisy, np.diag([s * s] * 3 + [(s / 5.0) ** 2]))
        # relative measurements
        in_gap = any(a <= t < b for a, b in sc.gaps)
        if k % sc.meas_every == 0 and t > 0.0 and not in_gap:
            for l in ids:
                if l not in measuring:
                    continue
                ms: list[Measurement] = []
                for i in ids:
                    if i == l:
                        continue
                    x = relative_truth(truth, l, i)
                    rng_true = float(np.linalg.norm(x[:3]))
                    if rng_true > sc.sensing_range or rng.random() > sc.p_d:
                        continue
                    rr = rng_true + rng.normal(0.0, sc.sigma_r)
                    az = math.atan2(x[1], x[0]) + rng.normal(0.0, sc.sigma_alpha)
                    el = math.atan2(x[2], math.hypot(x[0], x[1])) + rng.normal(0.0, sc.sigma_alpha)
                    z, R = polar_to_cartesian_cov(rr, az, el, var_r, var_a, var_a)
                    if central is not None:
                        c0 = time.process_time()
                        central.predict(t)
                        central.correct(l, i, z, R)
                        cpu_c += time.process_time() - c0
                    ms.append(Measurement(0 if l in sc.anonymous else i, z, R))
                if l in sc.anonymous and sc.clutter_rate > 0.0:
                    for _ in range(rng.poisson(sc.clutter_rate)):
                        rr = rng.uniform(0.5, 8.0)
                        az = rng.uniform(-math.pi, math.pi)
                        z, R = polar_to_cartesian_cov(rr, az, 0.0, var_r, var_a, var_a)
                        ms.append(Measurement(0, z, R))
                c0 = time.process_time()
                fusers[l].correct(t, ms)
                cpu_f += time.process_time() - c0
        # broadcasts
        for s in ids:
            if t + 1e-9 >= next_tx[s]:
                next_tx[s] += 1.0 / rates[s]
                c0 = time.process_time()
                lst = fusers[s].track_list(t)
                bytes_sent[s] += lst.wire_bytes()
                receivers = ids if sc.topology is None else sc.topology.get(s, ())
                for r in receivers:
                    if r == s or rng.random() < sc.loss:
                        continue
                    if deliver is None:
                        fusers[r].fuse(lst)
                    else:
                        deliver(fusers[r], lst, t)
                cpu_f += time.process_time() - c0
        # record
        if t + 1e-9 >= next_rec:
            next_rec += record_every
            observers = ids if record_all else [reference if reference is not None else ids[0]]
            for l in observers:
                est = fusers[l].estimates()
                for i in ids:
                    if i == l:
                        continue
                    xt = relative_truth(truth, l, i)
                    e = est.get(i)
                    if e is None:
                        continue
                    samples.append(
                        _sample(t, l, i, e.x[:4], e.P[:4, :4], xt[:4], e.heading_initialized)
                    )
            if central is not None:
                for i in ids:
                    if i == central.l:
                        continue
                    xc, Pc = central.estimate(i)
                    xt = relative_truth(truth, central.l, i)
                    csamples.append(_sample(t, central.l, i, xc, Pc, xt[:4], True))
        # integrate the truth to t + dt
        for r in ids:
            pose[r] = _integrate(pose[r], vel[r], sc.dt)
    return RunResult(samples, csamples, fusers, bytes_sent, sc.t_end, cpu_f, cpu_c)


def _sample(
    t: float, l: int, i: int, x: FloatArray, P: FloatArray, xt: FloatArray, init: bool
) -> Sample:
    e = x - xt
    e[3] = wrap_angle(e[3])
    try:
        nees = float(e @ np.linalg.solve(P, e))
    except np.linalg.LinAlgError:
        nees = math.inf
    return Sample(t, l, i, e, np.diag(P).copy(), nees, init)


def _integrate(g: FloatArray, u: FloatArray, dt: float, n: int = 5) -> FloatArray:
    g = g.copy()
    h = dt / n
    for _ in range(n):
        th_mid = g[3] + 0.5 * h * u[3]
        g[:3] += rot_z(th_mid) @ u[:3] * h
        g[3] = wrap_angle(g[3] + h * u[3])
    return g
