"""Measurement relay of information increments (``fusion = "relay"``, issue 16).

CI (eq. 5.10, §5.3.6) never double-counts but discards the correlation
structure; measured, it leaves every fuser ≈ 4.7× the RMSE of the centralized
EKF of §5.2 (``bench/results/fusion_modes.md``), and inverse CI does not
close the gap (ω at an end point in 87 % of fusions). This module exchanges
what is *independent* instead of what is fused:

* an **increment** is one of a robot's own measurements — an odometry sample
  u^j = (v^j, ω^j) with its noise PSD, or an identified sighting z^{j,k}
  (eq. 5.2) with R — numbered per originating robot j by a sequence s;
* the increments ride on the track lists; each receiver l fuses every
  (origin, sequence) **once**, whatever path (direct, relayed over two hops,
  repeated list) it arrived over: duplicates are dropped by their key;
* l keeps a joint EKF relative to itself over the robots whose increments it
  holds — the centralized filter of §5.2 (eq. 5.1-5.4,
  :class:`~relloc_fuser.core.centralized.CentralizedEKF`) fed with the
  relayed measurements — and fuses increments in stamp order: one that is
  older than the filter's time is merged by rewinding to the snapshot before
  it and replaying the log.

This is the "centralized-equivalent" decentralized estimator of Leung,
Barfoot and Liu (IEEE T-RO 26(1), 2010: every robot reconstructs the
centralized estimate from the measurements it has received, with checkpoints
to absorb delayed ones), i.e. measurement dissemination rather than estimate
fusion (the channel filter of Grime and Durrant-Whyte, Control Eng. Practice
2(5), 1994, exchanges the same information in information form). In the
thesis' relative frames nothing changes in the filter: robot l's filter state
is x = (x^{l,l*}, x^{l,i}, …) of eq. (5.1), so l's filter *is* the centralized
EKF relative to l, and with every increment delivered its estimate equals
that of §5.2 (tested).

Why it stays consistent (and where it falls back):

* every increment is a measurement with independent noise; fusing each once
  in an EKF cannot double-count, however many paths it took;
* a lost list (or a sender that never relays it) only removes measurements:
  the filter stays consistent. Missing odometry of robot j is covered by
  predicting j past its last known sample with the held input and input
  noise that adds the variance V(τ) of the held input's error for the time τ
  since that sample, measured on j's own odometry at that horizon
  (:class:`HoldError`; the CV model's a·τ³/3, ``accel_psd``, ``turn_accel_psd``,
  before enough samples and beyond 1.6 s); when the samples arrive later the
  log is replayed with them;
* increments older than the log window (``relay_window``) are dropped and
  counted (``increment_late``), and so are those stamped more than the replay
  bound ``max_delay`` before the newest one (``increment_too_late``, see
  :class:`RelayFilter`): information lost, not double-counted;
* estimates do not depend on arrival order or on when they are asked: one
  replay per estimate from the last snapshot before the oldest time the new
  increments change (:meth:`RelayFilter.add`), the prediction to the asked
  time on a copy;
* a robot enters the filter (peer joining) from l's CI mixture estimate
  (§5.3, consistent but correlated with the filter through earlier
  measurements): the stacked covariance of (filter, new blocks) is bounded
  by CI over the blocks, diag(P_f/w_0, P_1/w_1, …) with Σw = 1, which holds
  for any cross-covariance; sightings of the robot from before its entry are
  never fused (they are in the mixture estimate already). A robot whose
  position σ exceeds ``max_position_std`` (peer left) is marginalized out;
* whatever the filter does not cover — robots without increments or without
  identified sightings (anonymous scans are not relayed: a robot only
  predicted does not enter, :meth:`RelayFilter.has_sightings`), relayed
  tracks without provenance, old lists — stays with the CI fuser of §5.3,
  which keeps running beside it and serves its estimates there (and wherever
  its estimate is the more certain, :meth:`Fuser.estimates`); a declared
  divergence (:class:`~relloc_fuser.core.centralized.DivergenceMonitor`)
  empties the filter and it starts again from the CI estimates.

Frames and units: z^{j,k} (3,) [m] in the observer's zero-roll-pitch frame
{J}, R (3, 3) [m²]; u = (v (3,) [m/s] body, ω [rad/s]), PSD q (4,) [m²/s,
rad²/s]; poses (x, y, z, θ) of eq. (5.1) in {L}. No rclpy.
"""

from __future__ import annotations

import bisect
import copy
import hashlib
import hmac
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from .centralized import CentralizedEKF, DivergenceMonitor

FloatArray = NDArray[np.float64]

ODOM = 0  #: increment kind: odometry sample (values: v (3), ω, q (4))
SIGHT = 1  #: increment kind: identified sighting (values: z (3), R upper triangle (6))
#: wire size [B] of one increment as relloc_msgs/RelayIncrement: origin u16, kind u8,
#: target u16, sequence u32, stamp f64, values float32[] (length u32 + 4 B each)
WIRE_HEADER = 2 + 1 + 2 + 4 + 8 + 4
_N_VALUES = {ODOM: 8, SIGHT: 9}
_IU = np.triu_indices(3)


@dataclass(frozen=True)
class Increment:
    """One own measurement of robot ``origin`` (see the module docstring).

    ``values``: ODOM (v_x, v_y, v_z, ω, q_v, q_v, q_v, q_ω); SIGHT (z (3),
    upper triangle of R row-major (6)). ``target``: sighted robot (SIGHT), 0 (ODOM).
    """

    origin: int
    sequence: int
    t: float
    kind: int
    target: int
    values: tuple[float, ...]

    @property
    def key(self) -> tuple[int, int]:
        return (self.origin, self.sequence)

    def wire_bytes(self) -> int:
        return WIRE_HEADER + 4 * len(self.values)

    def valid(self) -> bool:
        """Well formed and physically plausible (a receiver drops anything else).

        Plain Python on the 8 or 9 values (no arrays: every received increment
        is checked); R positive definite by its leading principal minors
        (Sylvester's criterion), the same set as its smallest eigenvalue > 0.
        """
        if self.kind not in _N_VALUES or len(self.values) != _N_VALUES[self.kind]:
            return False
        if not (1 <= self.origin <= 65535 and self.sequence >= 0 and math.isfinite(self.t)):
            return False
        v = self.values
        if not all(math.isfinite(a) for a in v):
            return False
        if self.kind == ODOM:
            return (
                abs(v[0]) < 50.0 and abs(v[1]) < 50.0 and abs(v[2]) < 50.0 and abs(v[3]) < 20.0
                and v[4] > 0 and v[5] > 0 and v[6] > 0 and v[7] > 0
            )  # fmt: skip
        if not 1 <= self.target <= 65535 or self.target == self.origin:
            return False
        if math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) > 1e4:
            return False
        a, b, c, d, e, f = v[3:9]  # R = [[a, b, c], [b, d, e], [c, e, f]]
        m2 = a * d - b * b
        m3 = a * (d * f - e * e) - b * (b * f - c * e) + c * (b * e - c * d)
        return a > 0.0 and m2 > 0.0 and m3 > 0.0


def sight_R(inc: Increment, copy: bool = True) -> FloatArray:
    """R (3, 3) of a SIGHT increment (built once per increment: replays reuse it;
    ``copy`` False: the shared read-only array)."""
    R = inc.__dict__.get("_R")
    if R is None:
        a, b, c, d, e, f = inc.values[3:9]
        R = np.array([[a, b, c], [b, d, e], [c, e, f]], float)
        R.setflags(write=False)
        object.__setattr__(inc, "_R", R)
    return R.copy() if copy else R


def sight_z(inc: Increment) -> FloatArray:
    """z (3,) of a SIGHT increment, built once (read-only)."""
    z = inc.__dict__.get("_z")
    if z is None:
        z = np.array(inc.values[:3], float)
        z.setflags(write=False)
        object.__setattr__(inc, "_z", z)
    return z


def odom_arrays(inc: Increment) -> tuple[FloatArray, FloatArray]:
    """(u (4,), q (4,)) of an ODOM increment, built once (replays reuse them; read-only)."""
    uq = inc.__dict__.get("_uq")
    if uq is None:
        u, q = np.array(inc.values[:4], float), np.array(inc.values[4:8], float)
        u.setflags(write=False)
        q.setflags(write=False)
        uq = (u, q)
        object.__setattr__(inc, "_uq", uq)
    return uq


def odom_increment(origin: int, seq: int, t: float, u: FloatArray, q: FloatArray) -> Increment:
    vals = tuple(float(a) for a in np.concatenate([np.asarray(u, float), np.asarray(q, float)]))
    return Increment(origin, seq, float(t), ODOM, 0, vals)


def sight_increment(
    origin: int, seq: int, t: float, target: int, z: FloatArray, R: FloatArray
) -> Increment:
    Rs = 0.5 * (np.asarray(R, float) + np.asarray(R, float).T)
    vals = tuple(float(a) for a in np.concatenate([np.asarray(z, float), Rs[_IU]]))
    return Increment(origin, seq, float(t), SIGHT, int(target), vals)


@dataclass(frozen=True)
class IncrementPacket:
    """Increments sent between track lists (``relay_rate``): sender, its time, what it hears.

    Lists at the thesis' throttled rate (2 Hz, 0.3 Hz) would make the
    increments 0.5-3.3 s old on arrival; the filter then extrapolates the
    peers' motion over that latency (measured: 3× the centralized RMSE at
    2 Hz). The increments are small and carry no fused state, so they go on
    their own at ``relay_rate``; lists still carry what is left in the queue.
    """

    sender_id: int
    stamp: float
    increments: tuple[Increment, ...]
    peers: tuple[int, ...] = ()
    #: increments :func:`unpack` left out as already known (``known``), not built
    duplicates: int = 0

    def wire_bytes(self) -> int:
        """CDR size [B]: header ≈ 24 + sender 2 + stamp 8 + two sequence lengths."""
        return 24 + 2 + 8 + 8 + sum(i.wire_bytes() for i in self.increments) + 2 * len(self.peers)


class HoldError:
    """Variance of the error of holding one robot's odometry input, from its own samples.

    Past a peer's last received sample the filter predicts it with that input
    held (module docstring). Holding u(0) over τ misplaces the integrated motion
    by e(τ) = ∫₀^τ (u(s) − u(0)) ds, whose variance V(τ) the filter must add. A
    random-walk model of u (PSD a: V = a·τ³/3) with a fitted to the input's
    change over a fixed lag overstates V for a smooth input by far at short τ
    (V ∝ τ⁴ there: robot 3 of §5.4.2, a figure-eight, got a heading σ 3.2× the
    centralized one for the same error, ANEES 2.04, at the 0.1-0.2 s latency of
    the 10 Hz increments). So V is measured, not modelled: for every new sample
    n and each horizon h of ``HORIZONS``, the sample k latest at or before
    t_n − h gives e = (S_n − S_k) − u_k·τ_k, τ_k = t_n − t_k, with S the
    trapezoidal integral of the samples. White sample noise (variance σ² =
    q/Δt, q the PSD, Δt the sample period) contributes σ²(τ_k² − Δt²/2) (the
    held sample's coefficient Δt/2 − τ_k, the others' Δt); the rest,
    D = e² − σ²(τ_k² − Δt²/2), is the input's own change. Exponential
    averages (weight ``alpha``) of D and τ_k per horizon, interpolated linearly
    in τ (D(0) = 0, non-decreasing), give V(τ) = ``margin``·D(τ) + σ²τ² − q·τ
    (the held sample's noise; the filter's input noise adds q·τ already); the
    largest of the three velocity components is used for all three. Beyond the
    last horizon, and before 1/``alpha`` samples, D grows like the CV bound's
    a_b·τ³/3 (``accel_psd``, ``turn_accel_psd``); V is never below ``floor`` times
    that (a peer that starts moving after standing still).

    ``alpha`` 0.01 (≈ 100 samples, 5 s of 20 Hz odometry) and ``margin`` 2 are
    set a priori, not fitted to a benchmark: at the 0.1-0.2 s horizons of the
    10 Hz increments the average holds ≈ 25-50 independent windows (relative
    standard error √(2/25) ≈ 0.3 of a second moment), and the margin covers
    that spread and motion changing faster than the average follows.
    """

    HORIZONS = (0.05, 0.1, 0.2, 0.4, 0.8, 1.6)  #: [s]

    def __init__(self, alpha: float = 0.01, margin: float = 2.0, floor: float = 0.01) -> None:
        self.alpha, self.margin, self.floor = alpha, margin, floor
        self.t: list[float] = []
        self.u: list[FloatArray] = []
        self.S: list[FloatArray] = []  # ∫ u from the first kept sample [m, rad]
        nh = len(self.HORIZONS)
        self.e2 = np.zeros((nh, 4))
        self.tau = np.array(self.HORIZONS, float)
        self.n = np.zeros(nh)
        self.q = np.zeros(4)  # PSD of the newest sample [m²/s, rad²/s]
        self.period = 0.0  # exponential average of the sample spacing [s]
        self._table: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._knots: list[float] = []

    def add(self, t: float, u: FloatArray, q: FloatArray) -> None:
        """A sample u (4,) with noise PSD q (4,) at t; only samples newer than the last count."""
        u = np.asarray(u, float)
        if self.t and t <= self.t[-1]:
            return
        S = np.zeros(4) if not self.t else self.S[-1] + 0.5 * (self.u[-1] + u) * (t - self.t[-1])
        q = np.asarray(q, float)
        if self.t:
            dt = t - self.t[-1]
            self.period = (
                dt if self.period == 0.0 else (1 - self.alpha) * self.period + self.alpha * dt
            )
        self.q = q
        self.t.append(float(t))
        self.u.append(u)
        self.S.append(S)
        # every horizon at once (the same element-wise arithmetic as one at a time)
        js, ks = [], []
        for j, h in enumerate(self.HORIZONS):
            k = bisect.bisect_right(self.t, t - h) - 1
            if k >= 0:
                js.append(j)
                ks.append(k)
        if js:
            tk = np.array([self.t[k] for k in ks])
            span = t - tk
            e = (S - np.array([self.S[k] for k in ks])) - np.array([self.u[k] for k in ks]) * span[
                :, None
            ]
            dt = max(self.period, 1e-3)
            x = e**2 - (q / dt)[None, :] * (span**2 - 0.5 * dt**2)[:, None]
            a = np.where(self.n[js] > 0, self.alpha, 1.0)
            self.e2[js] = (1.0 - a)[:, None] * self.e2[js] + a[:, None] * x
            self.tau[js] = (1.0 - a) * self.tau[js] + a * span
            self.n[js] += 1
        keep = bisect.bisect_left(self.t, t - 2.0 * self.HORIZONS[-1])
        if keep > 100:
            del self.t[:keep], self.u[:keep], self.S[:keep]
        self._table = None

    def _tables(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(τ knots, D at the knots, the held sample's q per component) of :meth:`variance`,
        rebuilt only after a new sample."""
        tab = self._table
        if tab is None:
            e = np.maximum(self.e2, 0.0)
            e = np.column_stack([e[:, :3].max(axis=1)] * 3 + [e[:, 3]])
            e = np.maximum.accumulate(e, axis=0)
            ts = np.concatenate([[0.0], self.tau])
            vs = np.vstack([np.zeros(4), e])
            q = np.array([self.q[:3].max()] * 3 + [self.q[3]])
            tab = self._table = (ts, vs, q)
            self._knots = ts.tolist()
        return tab

    def variance(self, tau: float, bound: FloatArray) -> FloatArray:
        """V(τ) (4,) [m²/s² · s², rad²] of holding the last input over τ ≥ 0 s."""
        tau = max(float(tau), 0.0)
        cv = np.asarray(bound, float) * tau**3 / 3.0
        if self.n[-1] < 1.0 / self.alpha:
            return cv
        ts, vs, q = self._tables()
        if tau <= ts[-1]:
            # np.interp of each column, all four at once (its formula: the knot itself,
            # else slope · (τ − τ_j) + D_j on the interval τ_j ≤ τ < τ_{j+1})
            tl = self._knots
            j = bisect.bisect_right(tl, tau) - 1
            if j >= len(tl) - 1 or tau == tl[j]:
                d = vs[j]
            else:
                d = (vs[j + 1] - vs[j]) / (tl[j + 1] - tl[j]) * (tau - tl[j]) + vs[j]
        else:
            d = vs[-1] + np.asarray(bound, float) * (tau**3 - ts[-1] ** 3) / 3.0
        held = np.maximum(q / max(self.period, 1e-3) * tau**2 - q * tau, 0.0)
        return np.maximum(self.margin * d + held, self.floor * cv)


class SharedErrorBound:
    """Covariance to relay an own fix with when part of its error is shared over seconds.

    A fix is levelled into {L*} with the robot's attitude estimate (thesis
    §3.3.4); the estimate's tilt error δϑ moves it by [y*]× δϑ, covariance
    R_c = [y*]× Σ_tilt [y*]×ᵀ (:func:`relloc_filters.rangebearing.tilt_covariance`),
    which fuser_node adds to R as if it were white. It is not: in a relay demo
    bag (default scenario, attitude_node against the truth) the tilt error was
    0.06-0.22° rms with an autocorrelation of 0.5-0.9 at a 5 s lag, the same
    error in every fix the robot takes for seconds, mostly along z (a 0.2° pitch
    error moves a fix at 5 m by 1.7 cm). The CI fuser's CV model forgets in a
    few seconds; the relay filter, driven by odometry, averages hundreds of
    fixes and took the shared error for white noise: z errors 1.3-3 cm,
    ANEES 7-19 on the six pairs, 3.8-5.1 with the true attitude (in-process
    replay of the bag through three FuserNodes).

    Bound: model the shared error as exponentially correlated with variance
    R_c and time constant τ. The mean of the fixes of a span T (rate ρ) then
    has the shared-error variance (2τ/T)(1 − (τ/T)(1 − e^{−T/τ}))·R_c ≤
    min(1, 2τ/T)·R_c (Gelb, *Applied Optimal Estimation*, 1974, §3.8, the
    first-order Markov process). Relaying each fix with R + (n − 1)·R_c,
    n = 2τρ, reports (2τ/T)·R_c for that mean, at least the true value for every
    T: each fix carries 1/n of the shared information, the equal-weight
    covariance intersection of the n fixes one correlation span holds
    (Julier and Uhlmann, ACC 1997: Σ ω_i = 1 bounds any correlation). ρ is the
    rate of this robot's own identified fixes over the last 2τ (at least 1 s
    of history is assumed, so the first fixes are not relayed as white).
    Without a correlated part (R_c None or 0, e.g. a fix already in
    base_stabilized) nothing changes.
    """

    def __init__(self, correlation_time: float = 20.0) -> None:
        self.tau = float(correlation_time)
        self.stamps: list[float] = []

    def factor(self, t: float) -> float:
        """n = 2τρ (≥ 1) for an own fix at t, counted with it."""
        if self.tau <= 0.0:
            return 1.0
        span = 2.0 * self.tau
        if not self.stamps or t >= self.stamps[-1]:
            self.stamps.append(float(t))
        else:
            bisect.insort(self.stamps, float(t))
        newest = self.stamps[-1]
        del self.stamps[: bisect.bisect_left(self.stamps, newest - span)]
        k0 = bisect.bisect_left(self.stamps, t - span)
        k1 = bisect.bisect_right(self.stamps, t)
        history = min(span, max(t - self.stamps[0], 1.0))
        return max(1.0, (k1 - k0) / history * span)

    def covariance(self, t: float, R: FloatArray, R_correlated: FloatArray | None) -> FloatArray:
        """R + (n − 1)·R_c (3, 3) [m²] of an own fix at t (R includes R_c once)."""
        n = self.factor(t)
        if R_correlated is None or not np.any(R_correlated):
            return np.asarray(R, float)
        Rc = 0.5 * (np.asarray(R_correlated, float) + np.asarray(R_correlated, float).T)
        return np.asarray(R, float) + (n - 1.0) * Rc


def bearing_bias_covariance(z: FloatArray, sigma: float, elevation: bool = True) -> FloatArray:
    """Covariance (3, 3) [m²] that a bearing bias of σ [rad] puts on a fix z (3,) [m] in
    {L*}: a rotation δφ moves it by −[z]× δφ, so with E[δφ δφᵀ] = σ² I,
    σ² [z]× [z]×ᵀ = σ² (|z|² I − z zᵀ) (no range part). ``elevation`` False (a fix
    whose height does not come from a measured elevation, e.g. placed at the robots'
    relative height): the azimuth's part alone, a rotation about the vertical,
    σ² w wᵀ with w = e_z × z.

    The share of a fix's error that is the same in the observer's fixes for seconds
    besides the levelling error (:class:`SharedErrorBound` bounds both): the sensor's
    calibration residual and the observer's rotation during the uncertainty of a
    slot's measurement instant (the ultrasonic flight takes up to 26 ms at 9 m). In the
    hardware-emulation demo (default scenario, seed 2, robots turning at 0.15-0.33
    rad/s) the IR azimuth errors of single pairs had means of 0.02-0.2° over 40 s
    against a 0.3° σ: the relay filter, whose heading σ reached 0.05°, took them for
    white and reported heading errors of 2.3-2.9σ (ANEES 8.5-15.4 from t = 8 s on
    the four pairs with robot 2; the relative_pose_node, σ 20 mm, 1.4-3.2).
    """
    z = np.asarray(z, float)
    if not elevation:
        w = np.array([-z[1], z[0], 0.0])
        return float(sigma) ** 2 * np.outer(w, w)
    return float(sigma) ** 2 * (float(z @ z) * np.eye(3) - np.outer(z, z))


@dataclass
class _Entry:
    """A robot entering (x, P given) or leaving (x None) the filter at time t."""

    t: float
    robot: int
    x: FloatArray | None = None
    P: FloatArray | None = None
    w: float = 1.0  # CI weight of the new block (the filter so far: 1 - Σ w of the group)


@dataclass
class _State:
    """Filter at time ``t``, every log event stamped ≤ t processed; odometry bookkeeping."""

    t: float
    ekf: CentralizedEKF | None
    last_u: dict[int, tuple[float, FloatArray, FloatArray]]  # robot → (t, u (4,), q (4,))


def _copy_state(s: _State) -> _State:
    ekf = None
    if s.ekf is not None:
        ekf = copy.copy(s.ekf)
        ekf.x, ekf.P = s.ekf.x.copy(), s.ekf.P.copy()
        ekf.u, ekf.q = dict(s.ekf.u), dict(s.ekf.q)
        ekf.index = dict(s.ekf.index)
        ekf.order = list(s.ekf.order)
        # its own monitor: a replay from this state re-records the sightings after it
        # (shared, every replay counted them again: 3 false sightings became 16 gated)
        ekf.monitor = s.ekf.monitor.copy()
    return _State(s.t, ekf, dict(s.last_u))


class RelayFilter:
    """Robot l's centralized-equivalent filter on relayed increments (module docstring).

    Args:
        local_id: l.
        window: [s] log kept for replays; increments older than the newest
            stamp minus this are dropped (``increment_late``).
        accel_psd, turn_accel_psd: noise of the extrapolation past a robot's
            last known odometry sample (the fuser's CV model, eq. 5.5).
        tilt_correlation_time: [s] τ of :class:`SharedErrorBound` (0: fixes relayed
            with their R as if all of it were white).
        gate_probability: sightings beyond this χ²_3 quantile are not fused.
        max_position_std: [m] a robot less certain than this leaves the filter.
        max_delay: [s] replay bound: an increment stamped more than this before
            the newest one logged is dropped (``increment_too_late``), not merged
            by a replay. A replay costs every event after the late one, so
            without a bound a node that falls behind makes its peers' replays
            longer, they fall behind and send theirs later in turn (measured over
            DDS: the replayed span grew from 0.1 s to 9.5 s). Dropped, not fused at
            the present with an out-of-sequence method: an odometry increment is an
            input, not a measurement (no OOSM update exists for it), and an OOSM
            update of a sighting needs the cross-covariance of the present state
            with the state at its stamp, which in this nonlinear joint filter is
            what the replay computes; an approximation of it could count the same
            information twice, a dropped increment only loses it (consistent).
            A peer whose increments all come later than this is only predicted,
            its odometry soon counts as missing (:meth:`has_odometry`) and the
            CI fuser serves it. 1 s: ten increment packets (``relay_rate``
            10 Hz) or two hops at the packet rate with margin; capped at ``window``.
    """

    def __init__(
        self,
        local_id: int,
        window: float = 8.0,
        accel_psd: float = 0.01,
        turn_accel_psd: float = 0.01,
        gate_probability: float = 0.99999,
        max_position_std: float = 1.0,
        snapshot_spacing: float = 0.04,
        max_step: float = 0.1,
        tilt_correlation_time: float = 20.0,
        max_delay: float = 1.0,
    ) -> None:
        self.l = local_id
        self.window = window
        self.max_delay = min(float(max_delay), float(window))
        self.accel_psd = accel_psd
        self.turn_accel_psd = turn_accel_psd
        self._bound = np.array([accel_psd] * 3 + [turn_accel_psd], float)
        self._bound.setflags(write=False)
        self.gate = float(chi2.ppf(gate_probability, 3))
        self.max_position_std = max_position_std
        self.snapshot_spacing = snapshot_spacing
        self.max_step = max_step
        self.counters: Counter = Counter()
        self._own_seq = 0
        #: own fixes' shared levelling error, bounded when they are relayed
        self.shared_error = SharedErrorBound(tilt_correlation_time)
        self.outbox: list[Increment] = []  # own increments not yet sent
        self.forward: list[Increment] = []  # received increments to relay in the next list
        self.reset(None)

    # -- state ---------------------------------------------------------------

    def reset(self, t: float | None) -> None:
        """Empty filter and log (divergence, fuser reset); own sequence numbers keep counting."""
        self.seen: set[tuple[int, int]] = set()
        self.events: list[tuple[tuple[float, int, int, int], Increment]] = []
        self.entries: list[_Entry] = []
        self.latest_odom: dict[int, float] = {}
        #: per robot: the newest odometry stamp dropped as too late (a gap in its samples)
        self.odom_gap: dict[int, float] = {}
        #: per robot: newest identified sighting it took or was the target of
        self.latest_sight: dict[int, float] = {}
        #: per robot: how fast its odometry input changes (extrapolation noise)
        self.motion: dict[int, HoldError] = {}
        self.base = _State(t if t is not None else -math.inf, None, {})
        self.snapshots: list[_State] = []
        self.head: _State = _copy_state(self.base)
        self.dirty_from: float = -math.inf if t is None else t
        self.newest = -math.inf

    @property
    def robots(self) -> list[int]:
        """Robots in the filter at the head."""
        return [] if self.head.ekf is None else list(self.head.ekf.order[1:])

    # -- inputs ----------------------------------------------------------------

    def _own(self, inc: Increment) -> None:
        self.outbox.append(inc)
        self.add(inc)

    def own_odometry(self, t: float, u: FloatArray, q: FloatArray) -> None:
        """Own odometry sample u = (v (3,), ω) with PSD q (4,) at t."""
        self._own_seq += 1
        self._own(odom_increment(self.l, self._own_seq, t, u, q))

    def own_sighting(
        self,
        t: float,
        target: int,
        z: FloatArray,
        R: FloatArray,
        R_correlated: FloatArray | None = None,
    ) -> None:
        """Own identified sighting z^{l,target} (3,) with R (3, 3) at t; ``R_correlated``
        (3, 3): the part of R shared with the robot's other fixes (levelling error),
        bounded by :class:`SharedErrorBound` in the increment (here and at every peer)."""
        self._own_seq += 1
        R = self.shared_error.covariance(t, R, R_correlated)
        self._own(sight_increment(self.l, self._own_seq, t, target, z, R))

    def take_outgoing(self, relay: Callable[[int], bool] | None = None) -> tuple[Increment, ...]:
        """Own increments since the last list, then the received ones ``relay(origin)``
        says a peer lacks (None: all); both queues emptied. Deciding at send time uses
        the newest knowledge of who hears whom."""
        fwd = [i for i in self.forward if relay is None or relay(i.origin)]
        out = tuple(self.outbox) + tuple(fwd)
        self.outbox, self.forward = [], []
        return out

    def add(self, inc: Increment, relay: bool = False) -> bool:
        """Log one increment (own or received); False if duplicate, invalid or too late."""
        if inc.key in self.seen:
            self.counters["increment_duplicate"] += 1
            return False
        if inc.t <= self.base.t:
            self.counters["increment_late"] += 1
            return False
        if inc.t < self.newest - self.max_delay:
            # beyond the replay bound (class docstring): dropped, never replayed; a gap
            # in a robot's odometry is predicted with the held input's noise
            self.counters["increment_too_late"] += 1
            if inc.kind == ODOM:
                self.odom_gap[inc.origin] = max(self.odom_gap.get(inc.origin, -math.inf), inc.t)
            return False
        if not inc.valid():
            self.counters["increment_invalid"] += 1
            return False
        self.seen.add(inc.key)
        # the oldest time whose processing this increment changes: its stamp, and for
        # the origin's newest odometry sample the one before it (the steps between were
        # predicted with the held input's extra noise, :meth:`_predict`; in stamp order
        # with the sample known they have none)
        dirty = inc.t
        if inc.kind == ODOM:
            # (no further back than the replay bound: older steps keep that noise)
            prev = self.latest_odom.get(inc.origin, inc.t)
            dirty = min(dirty, max(prev, self.newest - self.max_delay))
        key = (inc.t, inc.kind, inc.origin, inc.sequence)
        bisect.insort(self.events, (key, inc), key=lambda e: e[0])
        if inc.kind == SIGHT:
            for r in (inc.origin, inc.target):
                self.latest_sight[r] = max(self.latest_sight.get(r, -math.inf), inc.t)
        if inc.kind == ODOM:
            self.latest_odom[inc.origin] = max(self.latest_odom.get(inc.origin, -math.inf), inc.t)
            v = inc.values
            self.motion.setdefault(inc.origin, HoldError()).add(
                inc.t, np.asarray(v[:4]), np.asarray(v[4:])
            )
        self.dirty_from = min(self.dirty_from, dirty)
        self.newest = max(self.newest, inc.t)
        self.counters["increment_fused" if inc.origin != self.l else "increment_own"] += 1
        if relay:
            self.forward.append(inc)
        return True

    def enter(self, t: float, blocks: dict[int, tuple[FloatArray, FloatArray]]) -> None:
        """Robots entering at t with pose (4,) and covariance (4, 4) from the CI fuser."""
        pending = {e.robot for e in self.entries if e.x is not None}
        pending -= {e.robot for e in self.entries if e.x is None}
        blocks = {r: b for r, b in blocks.items() if r not in pending}
        if not blocks or t <= self.base.t:
            return
        w_old = 0.9 if self.robots else 0.0
        w = (1.0 - w_old) / len(blocks)
        for r, (x, P) in sorted(blocks.items()):
            self.entries.append(_Entry(t, r, np.asarray(x, float), np.asarray(P, float), w))
        self.entries.sort(key=lambda e: e.t)
        self.dirty_from = min(self.dirty_from, t)
        self.counters["robot_entered"] += len(blocks)

    def has_odometry(self, r: int, t: float, max_age: float = 0.5) -> bool:
        return t - self.latest_odom.get(r, -math.inf) <= max_age

    def has_sightings(self, r: int, t: float, max_age: float = 2.0) -> bool:
        """An identified sighting by or of r logged within ``max_age`` s: without any,
        the filter would only predict r (anonymous scans are not relayed) and CI,
        which has them, knows more."""
        return t - self.latest_sight.get(r, -math.inf) <= max_age

    # -- filter ------------------------------------------------------------------

    def estimate(self, t: float) -> dict[int, tuple[FloatArray, FloatArray]]:
        """Pose (4,) and covariance (4, 4) in {L} of every robot in the filter at t."""
        self._bring_to(t)
        if self.head.ekf is None:
            return {}
        # the prediction from the last event to t on a copy: the head stays at its
        # events, so the estimate does not depend on when (or how often) it is asked
        out = _copy_state(self.head)
        self._predict(out, t)
        ekf = out.ekf
        assert ekf is not None
        return {r: ekf.estimate(r) for r in ekf.order[1:]}

    def _bring_to(self, t: float) -> None:
        """Head := every event stamped ≤ t processed, by one replay from the last snapshot
        before the oldest time a new increment changes (:meth:`add`), or straight on."""
        if self.dirty_from <= self.head.t:
            self._rewind(self.dirty_from)
            self.counters["rewinds"] += 1
        self._replay(max(t, self.head.t))
        self.dirty_from = math.inf
        self._prune(t)

    def _rewind(self, t0: float) -> None:
        """Head := the last snapshot before t0 (strictly: it has not seen events at t0)."""
        k = bisect.bisect_left([s.t for s in self.snapshots], t0)
        if k == 0:
            self.head = _copy_state(self.base)
            self.snapshots = []
        else:
            self.head = _copy_state(self.snapshots[k - 1])
            del self.snapshots[k:]

    def _replay(self, t_end: float) -> None:
        """Process the log after the head's time up to t_end (stamp order).

        Per stamp: prediction with the trapezoidal input of the robots whose
        odometry sample is at that stamp, then their new inputs, robots
        entering/leaving, sightings; a snapshot after the group every
        ``snapshot_spacing`` s.
        """
        h = self.head
        i = bisect.bisect_right(self.events, h.t, key=lambda e: e[0][0])
        i0 = i
        j = bisect.bisect_right([e.t for e in self.entries], h.t)
        while True:
            t_ev = self.events[i][0][0] if i < len(self.events) else math.inf
            t_en = self.entries[j].t if j < len(self.entries) else math.inf
            t_next = min(t_ev, t_en)
            if t_next > t_end:
                break
            group_en = []
            while j < len(self.entries) and self.entries[j].t == t_next:
                group_en.append(self.entries[j])
                j += 1
            group = []
            while i < len(self.events) and self.events[i][0][0] == t_next:
                group.append(self.events[i][1])
                i += 1
            odo = [e for e in group if e.kind == ODOM]
            # trapezoidal input over the interval ending at a sample (as simrun feeds §5.2);
            # the inputs are set directly (CentralizedEKF.set_input's copies, once per
            # sample and replay, cost more than the filter step of a short interval)
            ekf = h.ekf
            if ekf is not None:
                for e in odo:
                    if e.origin in ekf.u and e.origin in h.last_u:
                        u_new, q_new = odom_arrays(e)
                        ekf.u[e.origin] = 0.5 * (h.last_u[e.origin][1] + u_new)
                        ekf.q[e.origin] = q_new
            self._predict(h, t_next)
            for e in odo:
                u_new, q_new = odom_arrays(e)
                h.last_u[e.origin] = (e.t, u_new, q_new)
                if h.ekf is not None and e.origin in h.ekf.u:
                    h.ekf.u[e.origin] = u_new
                    h.ekf.q[e.origin] = q_new
            if group_en:
                self._apply_entries(h, group_en)
            for e in group:
                if e.kind == SIGHT:
                    self._sight(h, e)
            if h.ekf is not None and h.ekf.diverged:
                self.counters["divergence"] += 1
                self.reset(t_next)
                return
            if not self.snapshots or t_next - self.snapshots[-1].t >= self.snapshot_spacing:
                self.snapshots.append(_copy_state(h))
        self.counters["events_replayed"] += i - i0

    def _predict(self, h: _State, t: float) -> None:
        if t <= h.t:
            return
        ekf = h.ekf
        if ekf is None:
            h.t = t
            return
        if ekf.t is None:
            ekf.t = h.t
        bound = self._bound
        while t - ekf.t > 1e-12:
            dt = min(self.max_step, t - ekf.t)
            mid = ekf.t + 0.5 * dt
            held = {}
            for r in ekf.u:
                last = self.latest_odom.get(r, -math.inf)
                if last >= mid and mid <= self.odom_gap.get(r, -math.inf):
                    # samples around mid were dropped (too late): held since the last one
                    last = h.last_u[r][0] if r in h.last_u else -math.inf
                if last < mid:  # no later sample known: extrapolate, held input's error
                    q0 = h.last_u[r][2] if r in h.last_u else np.array([1e-4] * 3 + [1e-6])
                    held[r] = ekf.q[r]
                    ekf.q[r] = q0 + self._hold_rate(r, ekf.t - last, dt, bound)
            ekf.predict(ekf.t + dt, max_dt=dt + 1e-9)
            for r, q in held.items():
                ekf.q[r] = q
        ekf.t = t
        h.t = t

    def _hold_rate(self, r: int, s1: float, dt: float, bound: FloatArray) -> FloatArray:
        """Input noise PSD (4,) that adds robot r's held-input error V (:class:`HoldError`)
        over the step from s1 to s1 + dt [s] after its last sample: (V(s2) − V(s1)) / dt,
        the time since the sample capped at the log window (beyond it: the CV bound's rate
        at the window, as with no sample at all)."""
        W = self.window
        if not math.isfinite(s1) or s1 >= W:
            return bound * W**2
        m = self.motion.get(r)
        s2 = min(max(s1, 0.0) + dt, W)
        s1 = max(s1, 0.0)
        if m is None:
            dv = bound * (s2**3 - s1**3) / 3.0
        else:
            dv = m.variance(s2, bound) - m.variance(s1, bound)
        return np.maximum(dv, 0.0) / dt

    def _sight(self, h: _State, e: Increment) -> None:
        ekf = h.ekf
        if ekf is None:
            return
        idx, l = ekf.index, self.l
        if (e.origin not in idx and e.origin != l) or (e.target not in idx and e.target != l):
            self.counters["sighting_outside_filter"] += 1
            return
        ok = ekf.correct(e.origin, e.target, sight_z(e), sight_R(e, copy=False), self.gate)
        if not ok:
            self.counters["sighting_gated"] += 1

    def _apply_entries(self, h: _State, group: list[_Entry]) -> None:
        ekf = h.ekf
        if ekf is None:
            ekf = CentralizedEKF(
                self.l, [self.l], {}, np.eye(4), DivergenceMonitor(max_gated_in_window=5)
            )
            ekf.t = h.t
            if self.l in h.last_u:
                ekf.set_input(
                    self.l, h.last_u[self.l][1][:3], h.last_u[self.l][1][3], h.last_u[self.l][2]
                )
        new = list(
            {g.robot: g for g in group if g.x is not None and g.robot not in ekf.index}.values()
        )
        leave = [g.robot for g in group if g.x is None and g.robot in ekf.index]
        if leave:
            ekf = _without(ekf, leave)
        if new:
            ekf = _with(ekf, new, h.last_u)
        h.ekf = ekf if len(ekf.order) > 1 else None

    def _prune(self, t: float) -> None:
        """Marginalize robots lost to the filter; move the base forward to t − window."""
        ekf = self.head.ekf
        if ekf is not None:
            lim = self.max_position_std**2
            gone = [r for r in ekf.order[1:] if np.trace(ekf.estimate(r)[1][:3, :3]) > lim]
            if gone:
                leave = [_Entry(self.head.t, r) for r in gone]
                self.entries += leave
                self.entries.sort(key=lambda e: e.t)
                self.counters["robot_left"] += len(gone)
                self._apply_entries(self.head, leave)
        t_base = t - self.window
        k = bisect.bisect_right([s.t for s in self.snapshots], t_base)
        if k > 0:
            self.base = self.snapshots[k - 1]
            del self.snapshots[: k - 1]
            cut = bisect.bisect_right(self.events, self.base.t, key=lambda e: e[0][0])
            for _, inc in self.events[:cut]:
                self.seen.discard(inc.key)
            del self.events[:cut]
            self.entries = [e for e in self.entries if e.t > self.base.t]
            # keys below the base stay refused as late (their stamps are older than the base)


def _with(
    ekf: CentralizedEKF, new: list[_Entry], last_u: dict[int, tuple[float, FloatArray, FloatArray]]
) -> CentralizedEKF:
    """The filter with robots added, covariance bounded by CI over the blocks (module doc)."""
    old = ekf.order[1:]
    ids = [ekf.l, *old, *(g.robot for g in new)]
    x0 = {r: ekf.estimate(r)[0] for r in old}
    x0.update({g.robot: g.x for g in new if g.x is not None})
    out = CentralizedEKF(ekf.l, ids, x0, np.eye(4), ekf.monitor)
    n = len(ekf.x)
    w_old = 1.0 - sum(g.w for g in new)
    out.x[:n] = ekf.x
    out.P[:] = 0.0
    out.P[:4, :4] = ekf.P[:4, :4]
    if old:
        out.P[4:n, 4:n] = ekf.P[4:n, 4:n] / max(w_old, 1e-3)
    for g in new:
        k = out.index[g.robot]
        assert g.P is not None
        out.P[k : k + 4, k : k + 4] = 0.5 * (g.P + g.P.T) / g.w
    out.u = {r: ekf.u.get(r, np.zeros(4)) for r in ids}
    out.q = {r: ekf.q.get(r, np.array([1e-4] * 3 + [1e-6])) for r in ids}
    for g in new:
        if g.robot in last_u:
            out.u[g.robot] = last_u[g.robot][1].copy()
            out.q[g.robot] = last_u[g.robot][2].copy()
    out.t = ekf.t
    return out


def _without(ekf: CentralizedEKF, gone: list[int]) -> CentralizedEKF:
    """The filter with robots marginalized out (rows and columns deleted: exact)."""
    keep = [r for r in ekf.order[1:] if r not in gone]
    ids = [ekf.l, *keep]
    out = CentralizedEKF(ekf.l, ids, {r: ekf.estimate(r)[0] for r in keep}, np.eye(4), ekf.monitor)
    idx = np.concatenate(
        [np.arange(ekf.index[r], ekf.index[r] + 4) for r in ekf.order if r not in gone]
    )
    out.x = ekf.x[idx].copy()
    out.P = ekf.P[np.ix_(idx, idx)].copy()
    out.u = {r: ekf.u[r] for r in ids}
    out.q = {r: ekf.q[r] for r in ids}
    out.t = ekf.t
    return out


# ----------------------------------------------------------------------------- wire form
#: the most increments one packet may carry (a receiver refuses more: ``too_many``)
MAX_PACKET_INCREMENTS = 20000


@dataclass(frozen=True)
class PackedIncrements:
    """The arrays of relloc_msgs/RelayIncrements (see the .msg for units)."""

    sender_id: int
    stamp: float
    origin: NDArray[np.uint16]
    sequence: NDArray[np.uint32]
    stamps: NDArray[np.float64]
    kind: NDArray[np.uint8]
    target: NDArray[np.uint16]
    values: NDArray[np.float32]
    peers: NDArray[np.uint16]

    def canonical_bytes(self) -> bytes:
        """What the HMAC covers: a domain tag, the sender, its stamp and every array."""
        parts = [
            b"relloc RelayIncrements v1",
            int(self.sender_id).to_bytes(2, "big"),
            np.float64(self.stamp).tobytes(),
        ]
        for a, dt in (
            (self.origin, "<u2"),
            (self.sequence, "<u4"),
            (self.stamps, "<f8"),
            (self.kind, "u1"),
            (self.target, "<u2"),
            (self.values, "<f4"),
            (self.peers, "<u2"),
        ):
            b = np.asarray(a, dtype=dt).tobytes()
            parts += [len(b).to_bytes(4, "big"), b]
        return b"".join(parts)

    def sign(self, secret: bytes) -> bytes:
        return hmac.new(secret, self.canonical_bytes(), hashlib.sha256).digest()

    def verify(self, secret: bytes, tag: bytes) -> bool:
        return hmac.compare_digest(self.sign(secret), bytes(tag))


def pack(pkt: IncrementPacket) -> PackedIncrements:
    """IncrementPacket → the message's arrays (values as float32)."""
    incs = pkt.increments
    return PackedIncrements(
        int(pkt.sender_id),
        float(pkt.stamp),
        np.array([i.origin for i in incs], np.uint16),
        np.array([i.sequence for i in incs], np.uint32),
        np.array([i.t for i in incs], np.float64),
        np.array([i.kind for i in incs], np.uint8),
        np.array([i.target for i in incs], np.uint16),
        np.array([v for i in incs for v in i.values], np.float32),
        np.array(pkt.peers, np.uint16),
    )


def unpack(
    p: PackedIncrements, known: Callable[[int, int], bool] | None = None
) -> IncrementPacket | str:
    """The message's arrays → IncrementPacket, or the reason it is malformed.

    Lengths must agree (one entry per increment, 8 or 9 values by kind); each
    increment is checked again (:meth:`Increment.valid`) when the filter logs it.
    ``known(origin, sequence)``: True for a key the receiver has logged already;
    those increments are counted in ``duplicates`` and not built (a cheap key
    check before any per-increment work; the packet's signature covers all of it).
    """
    n = len(p.origin)
    if n > MAX_PACKET_INCREMENTS or len(p.peers) > 256:
        return "too_many"
    if not (len(p.sequence) == len(p.stamps) == len(p.kind) == len(p.target) == n):
        return "bad_shape"
    if not (1 <= int(p.sender_id) <= 65535 and math.isfinite(float(p.stamp))):
        return "bad_sender"
    kinds = np.asarray(p.kind, int)
    if np.any((kinds != ODOM) & (kinds != SIGHT)):
        return "bad_kind"
    sizes = np.where(kinds == ODOM, _N_VALUES[ODOM], _N_VALUES[SIGHT])
    if int(sizes.sum()) != len(p.values):
        return "bad_shape"
    ends = np.cumsum(sizes).tolist()
    origin, seq = np.asarray(p.origin).tolist(), np.asarray(p.sequence).tolist()
    keep = [k for k in range(n) if known is None or not known(origin[k], seq[k])]
    vals = np.asarray(p.values, np.float64).tolist()
    stamps, kl, target = (
        np.asarray(p.stamps, np.float64).tolist(),
        kinds.tolist(),
        np.asarray(p.target).tolist(),
    )
    sz = sizes.tolist()
    incs = tuple(
        Increment(
            origin[k], seq[k], stamps[k], kl[k], target[k], tuple(vals[ends[k] - sz[k] : ends[k]])
        )
        for k in keep
    )
    return IncrementPacket(
        int(p.sender_id), float(p.stamp), incs, tuple(int(x) for x in p.peers), n - len(keep)
    )
