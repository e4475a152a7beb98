"""Message-free core of ``attitude_node``: filter selection, IMU/magnetometer pairing,
odometry compensation of the accelerometer, input rejection with counters, time-jump
resets, rate and health statistics (no rclpy).

The node calls :meth:`AttitudeService.on_mag` for every magnetometer message,
:meth:`AttitudeService.on_odom` for every odometry message and
:meth:`AttitudeService.on_imu` for every IMU message; the latter returns the estimate to
publish, or None when the sample was rejected. :meth:`AttitudeService.on_imu_batch` takes
the IMU samples of one poll (consecutive in stamp order, no other input between them)
together, with the same results as one :meth:`~AttitudeService.on_imu` call each (bit for
bit; ``test_attitude_batch``): the samples the compiled RINCF can take in one loop
(initialised, heading known, no odometry compensation in use, the magnetic detector's
heading gain reported per sample) go through it and the covariance in one pass each;
every other sample takes the per-sample path.

Input checks use :mod:`relloc_filters.validation`; a rejection is counted in
:attr:`AttitudeService.rejected` as ``<stream>_<reason>`` (stream ``imu``, ``mag`` or
``odom``; reason one of the stable validation reasons: ``non_finite``, ``zero_vector``,
``bad_shape``, ``bad_value``, ``time_backwards``, ``stamp_in_future``,
``stamp_too_old``) and never reaches the filter. A stamp of any stream earlier than the
last accepted one of that stream by more than ``reset_backwards`` (bag loop, simulator
restart), confirmed by ``reset_confirm`` consecutive samples, resets the service: a
fresh filter, no magnetometer/odometry sample kept,
:attr:`AttitudeService.resets` incremented; the sample is then processed as the first
of the new timeline.

Plausibility bounds (issue 20) beside finiteness: gyro ≤ ``MAX_ANGULAR_RATE``,
accelerometer ≤ ``MAX_ACCELERATION``, magnetometer ≤ ``MAX_MAG_FIELD_UT``, odometry
≤ ``MAX_SPEED`` / ``MAX_ANGULAR_RATE`` (:mod:`relloc_filters.validation`), rejected as
``implausible``.

Degenerate magnetometer geometry at (re)initialisation: when the magnetometer sample
is (nearly) parallel to gravity its horizontal part gives no heading. The filter then
starts gravity-only (heading 0, counted ``init_gravity_only``), its published heading
variance is at least :data:`HEADING_UNKNOWN_VAR` while :attr:`AttitudeService.heading_unknown`,
and the first later sample whose magnetometer does define a heading re-initialises
attitude from it, keeping the gyro bias (``heading_acquired``).
"""

from __future__ import annotations

import math
from array import array
from collections import Counter
from collections.abc import Generator, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from relloc_filters import validation
from relloc_filters.core.attitude.base import AttitudeFilter, InvalidSample, cross3
from relloc_filters.core.attitude.compensation import COMPENSATION_MODES, OdomCompensator
from relloc_filters.core.attitude.covariance import DEFAULT_BIAS_STD0, RincfCovariance
from relloc_filters.core.attitude.ekf import EkfAhrs
from relloc_filters.core.attitude.model import AttitudeEstimate, AttitudeNoise, FloatArray
from relloc_filters.core.attitude.ncf import Ncf
from relloc_filters.core.attitude.rincf import ROBUST_EXTENSIONS, Rincf, RincfExtensions
from relloc_filters.core.attitude.rincf_fast import BATCH_HGAIN, MagDisturbance, RincfFast

FILTER_TYPES = ("rincf", "ncf", "ekf")
# [rad²] published heading variance while the heading is unknown: a uniform heading
# on (-π, π] has variance π²/3.
HEADING_UNKNOWN_VAR = math.pi**2 / 3.0
# Smallest horizontal fraction |m × â| / |m| of a magnetometer sample that defines a
# heading at initialisation (sin 3°: a dip up to 87°, the field near a magnetic pole).
MIN_MAG_HORIZONTAL = math.sin(math.radians(3.0))
EXTENSION_PRESETS = ("none", "robust")


@dataclass(frozen=True)
class AttitudeServiceConfig:
    """Configuration of :class:`AttitudeService` (one field per node parameter).

    Attributes:
        filter_type: ``rincf`` (thesis §4.3.5), ``ncf`` (Mahony) or ``ekf`` (MEKF).
        noise: noise figures; the gains are computed from them at start-up.
        use_mag: fuse the magnetometer (9D); False gives the 6D filter.
        mag_timeout: [s] a magnetometer sample older than this (by stamp) is not used.
        init_mag_wait: [s] with ``use_mag``, IMU samples are held back (counted as
            ``waiting_for_mag``) for up to this long after the first one until a magnetometer
            sample arrives, so that the heading is initialised from it.
        rincf_selective: §4.4.4 selective update (RINCF only).
        rincf_high_rate: p1/p2 terms (RINCF only).
        rincf_acc_heading_compensation: see :class:`Rincf` (RINCF only).
        rincf_extensions: ``none`` (thesis form) or ``robust`` (ROBUST_EXTENSIONS).
        odom_compensation: ``off``, ``centripetal`` (ω × v) or ``full`` (ω × v + v̇) removal
            of the platform acceleration from the accelerometer with odometry, see
            :mod:`~relloc_filters.core.attitude.compensation`. Without odometry messages
            it has no effect (the thesis form).
        odom_timeout: [s] odometry older than this (by stamp) is not used.
        max_stamp_future, max_stamp_age: [s] limits of a stamp against the reference
            time ``now`` passed by the caller (the node's clock when it checks stamps
            against it); without ``now`` only the order is checked.
        reset_backwards: [s] a jump back of a stream's stamps by more than this resets ...
        reset_confirm: ... once this many consecutive stamps confirm it (one late message
            is rejected as ``time_backwards``, it does not reset).
        initial_gyro_bias_std: [rad/s] std of the gyro bias at start-up (ω̂_b starts at
            0), the bias block of the initial covariance of the RINCF
            (:class:`~relloc_filters.core.attitude.covariance.RincfCovariance`).
    """

    filter_type: str = "rincf"
    noise: AttitudeNoise = field(default_factory=AttitudeNoise)
    use_mag: bool = True
    mag_timeout: float = 0.1
    init_mag_wait: float = 1.0
    rincf_selective: bool = True
    rincf_high_rate: bool = False
    rincf_acc_heading_compensation: bool = True
    rincf_extensions: str = "robust"
    odom_compensation: str = "full"
    odom_timeout: float = 0.25
    max_stamp_future: float = 0.5
    max_stamp_age: float = 5.0
    reset_backwards: float = 2.0
    reset_confirm: int = 3
    initial_gyro_bias_std: float = DEFAULT_BIAS_STD0

    def __post_init__(self) -> None:
        if self.filter_type not in FILTER_TYPES:
            raise ValueError(f"filter_type must be one of {FILTER_TYPES}, got {self.filter_type!r}")
        if self.rincf_extensions not in EXTENSION_PRESETS:
            raise ValueError(f"rincf_extensions must be one of {EXTENSION_PRESETS}")
        if not (math.isfinite(self.mag_timeout) and self.mag_timeout > 0.0):
            raise ValueError("mag_timeout must be > 0")
        if self.odom_compensation not in COMPENSATION_MODES:
            raise ValueError(f"odom_compensation must be one of {COMPENSATION_MODES}")
        if not (math.isfinite(self.initial_gyro_bias_std) and self.initial_gyro_bias_std >= 0.0):
            raise ValueError("initial_gyro_bias_std must be >= 0")
        for name in ("odom_timeout", "max_stamp_future", "max_stamp_age", "reset_backwards"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be > 0")


#: attitude_node parameters that are noise figures (→ :class:`AttitudeNoise`).
_NOISE_PARAMS = (
    "sample_rate",
    "gyro_noise_density",
    "gyro_bias_random_walk",
    "acc_noise_density",
    "mag_noise_density",
    "mag_field_norm",
)


def config_from_params(params: Mapping[str, Any]) -> AttitudeServiceConfig:
    """:class:`AttitudeServiceConfig` from attitude_node parameters (names of
    config/attitude_node.yaml); missing ones take the defaults. Parameters of the node
    itself (clock check, frames, TF, input budget) are not part of the estimation
    configuration and are ignored here."""
    noise_kw: dict[str, float] = {k: float(params[k]) for k in _NOISE_PARAMS if k in params}
    if "mag_dip_deg" in params:
        noise_kw["mag_dip"] = math.radians(float(params["mag_dip_deg"]))
    noise = replace(AttitudeServiceConfig().noise, **noise_kw)
    fields = set(AttitudeServiceConfig.__dataclass_fields__) - {"noise"}
    cfg_kw = {k: v for k, v in params.items() if k in fields}
    return AttitudeServiceConfig(noise=noise, **cfg_kw)


def node_yaml_path() -> Path:
    """config/attitude_node.yaml: the installed share copy, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("relloc_filters")) / "config" / "attitude_node.yaml"
        if p.is_file():
            return p
    except Exception:  # not installed / no ament index: use the source tree
        pass
    return Path(__file__).resolve().parents[3] / "config" / "attitude_node.yaml"


def load_node_config(path: str | Path | None = None) -> AttitudeServiceConfig:
    """The configuration of attitude_node started with ``--params-file path`` (default: its
    shipped YAML, i.e. the node default that the benchmarks report)."""
    import yaml

    doc = yaml.safe_load(Path(path or node_yaml_path()).read_text())
    params = next(iter(doc.values()))["ros__parameters"]
    return config_from_params(params)


#: Extensions of the ``robust`` preset of attitude_node (RincfFast): the strapdown-frame
#: accelerometer low-pass and the rest (ZARU) bias updates of ROBUST_EXTENSIONS; the
#: magnetometer gates come from :data:`NODE_MAG_MODE` / :data:`NODE_MAG_DISTURBANCE`.
#: Chosen by leave-one-group-out cross-validation on BROAD (relloc_filters.cv_attitude,
#: bench/results/attitude_cv.md).
NODE_EXTENSIONS = replace(ROBUST_EXTENSIONS, mag_norm_tol=None, mag_dip_tol=None)
#: Tolerances (and, for the adaptive mode, the other settings) of the magnetometer test.
NODE_MAG_DISTURBANCE = MagDisturbance(norm_tol=0.15, dip_tol=math.radians(8.0), recovery_gain=1.0)
#: ``fixed``: norm and dip against the values at start-up (gates of RincfExtensions);
#: ``adaptive``: against the adaptively estimated reference of MagDisturbance (heading on
#: the gyro while disturbed, heading-rate cap, start-up convergence).
#: Leave-one-group-out CV on the 21 shared BROAD trials (bench/results/attitude_cv.md,
#: families table): the fixed gates' tolerances 10 %/5°, 15 %/8°, 20 %/10° give 2.27° /
#: 1.51° in-sample (20 %/10°) but 2.40° / 1.54° cross-validated (the attached-magnet
#: fold picks 10 %/5° and loses 0.7-1.8° there); the adaptive detector's settings
#: (tolerances, reference band and time constant, recovery gain) 2.31° / 1.50°
#: in-sample and cross-validated (every fold picks recovery_gain 1, i.e. no raised gain
#: after a disturbance); the earlier 15 %/8° fixed gates 2.34° / 1.54°. Shipped: the
#: adaptive detector, the family whose cross-validated figure is best on both metrics.
NODE_MAG_MODE = "adaptive"

#: Settings of :func:`filter_from_settings` that are MagDisturbance fields; angles in
#: degrees (``*_deg``) for readability of the study tables.
_MAG_SETTINGS = {
    "norm_tol": "norm_tol",
    "dip_tol_deg": "dip_tol",
    "ref_tau": "ref_tau",
    "ref_band": "ref_band",
    "candidate_tau": "candidate_tau",
    "new_field_time": "new_field_time",
    "new_field_rotation": "new_field_rotation",
    "recovery_time": "recovery_time",
    "recovery_gain": "recovery_gain",
    "recovery_rate_max_deg": "recovery_rate_max",
    "start_convergence": "start_convergence",
}
_EXT_SETTINGS = ("acc_gate", "acc_lowpass_tau", "rest_bias", "rest_time", "rest_bias_tau")


def node_settings(cfg: AttitudeServiceConfig) -> dict[str, Any]:
    """The flat settings (JSON-able) of the robust RINCF that :func:`make_filter` builds
    for ``cfg``: noise figures, gain options, extension and detector settings."""
    n = cfg.noise
    out: dict[str, Any] = {k: getattr(n, k) for k in _NOISE_PARAMS}
    out["mag_dip_deg"] = math.degrees(n.mag_dip)
    out["selective"] = cfg.rincf_selective
    out["acc_heading_compensation"] = cfg.rincf_acc_heading_compensation
    out["extensions"] = cfg.rincf_extensions
    for k in _EXT_SETTINGS:
        out[k] = getattr(NODE_EXTENSIONS, k)
    out["mag_mode"] = NODE_MAG_MODE
    for k, field_name in _MAG_SETTINGS.items():
        v = getattr(NODE_MAG_DISTURBANCE, field_name)
        out[k] = math.degrees(v) if k.endswith("_deg") else v
    return out


def filter_from_settings(s: dict[str, Any]) -> AttitudeFilter:
    """RincfFast from flat settings (:func:`node_settings`, possibly overridden).

    ``extensions`` ``none`` gives the thesis' filter; ``robust`` the extensions with
    ``mag_mode`` ``adaptive`` (MagDisturbance) or ``fixed`` (gates ``norm_tol`` and
    ``dip_tol_deg`` against the start-up field, the earlier preset)."""
    noise = AttitudeNoise(
        **{k: float(s[k]) for k in _NOISE_PARAMS}, mag_dip=math.radians(float(s["mag_dip_deg"]))
    )
    kw: dict[str, Any] = {
        "selective": bool(s["selective"]),
        "acc_heading_compensation": bool(s["acc_heading_compensation"]),
    }
    if s["extensions"] == "robust":
        ext = replace(NODE_EXTENSIONS, **{k: s[k] for k in _EXT_SETTINGS})
        if s["mag_mode"] == "fixed":
            ext = replace(
                ext, mag_norm_tol=s["norm_tol"], mag_dip_tol=math.radians(s["dip_tol_deg"])
            )
        else:
            md: dict[str, Any] = {
                f: (math.radians(s[k]) if k.endswith("_deg") else s[k])
                for k, f in _MAG_SETTINGS.items()
            }
            kw["mag_disturbance"] = MagDisturbance(**md)
        kw["extensions"] = ext
    return RincfFast(noise, **kw)


def make_filter(cfg: AttitudeServiceConfig) -> AttitudeFilter:
    """The filter selected by ``cfg`` (gains computed here, from the noise figures)."""
    if cfg.filter_type == "ncf":
        return Ncf(cfg.noise)
    if cfg.filter_type == "ekf":
        return EkfAhrs(cfg.noise)
    if cfg.rincf_high_rate:  # p1/p2 terms: only the numpy reference implements them
        ext = ROBUST_EXTENSIONS if cfg.rincf_extensions == "robust" else RincfExtensions()
        return Rincf(
            cfg.noise,
            selective=cfg.rincf_selective,
            high_rate=True,
            acc_heading_compensation=cfg.rincf_acc_heading_compensation,
            extensions=ext,
        )
    # RINCF on Python floats (equal to the numpy Rincf to 1e-9 rad, ~15x cheaper)
    return filter_from_settings(node_settings(cfg))


class ImuOne(NamedTuple):
    """One result of :meth:`AttitudeService.on_imu_batch` from the per-sample path:
    item ``item`` gave ``estimate`` (None: rejected, counted)."""

    item: int
    estimate: AttitudeEstimate | None


class ImuRun(NamedTuple):
    """Results of :meth:`AttitudeService.on_imu_batch` from one pass of the compiled loop:
    items ``indices`` (increasing) were accepted, with q̂ ``q_wxyz`` (N, 4), ω̂_b
    ``gyro_bias`` (N, 3), their gyro and accelerometer samples ``gyro``, ``acc`` (N, 3,
    as given), ``gyro - gyro_bias`` ``rate`` (N, 3) and the published covariance of
    each (``covariance``, the same array object while it does not change). Everything
    in it is finite (else the items took the per-sample path)."""

    indices: list[int]
    q_wxyz: FloatArray
    gyro_bias: FloatArray
    gyro: FloatArray
    acc: FloatArray
    rate: FloatArray
    covariance: list[FloatArray]


class AttitudeService:
    """Pairs IMU and magnetometer samples, runs the filter, keeps counters."""

    def __init__(self, cfg: AttitudeServiceConfig) -> None:
        self.cfg = cfg
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.mag_accepted = 0
        self.mag_disturbed_count = 0
        self.resets = 0
        self.heading_events: Counter[str] = Counter()
        self.guards = {
            s: validation.StampGuard(
                max_future=cfg.max_stamp_future,
                max_age=cfg.max_stamp_age,
                reset_backwards=cfg.reset_backwards,
                reset_confirm=cfg.reset_confirm,
            )
            for s in ("imu", "mag", "odom")
        }
        self.compensator = OdomCompensator(cfg.odom_compensation, cfg.odom_timeout)
        self._start()

    def _start(self) -> None:
        """(Re)initialise the estimation state; counters survive."""
        self.filter = make_filter(self.cfg)
        #: the propagated error covariance of the RINCF (published instead of the filter's
        #: steady-state design value); None for the other filters and the p1/p2 form
        self.covariance: RincfCovariance | None = None
        f = self.filter
        if isinstance(f, (Rincf, RincfFast)) and not getattr(f, "high_rate", False):
            self.covariance = RincfCovariance(
                self.cfg.noise,
                f.design,
                selective=f.selective,
                acc_heading_compensation=f.acc_heading_compensation,
                acc_lowpass_tau=f.ext.acc_lowpass_tau,
                bias_std0=self.cfg.initial_gyro_bias_std,
            )
        self._mag_fused_t = -math.inf
        self.last: AttitudeEstimate | None = None
        self._mag: FloatArray | None = None
        self._mag_t = -math.inf
        self._dt_ema: float | None = None
        self._t_prev: float | None = None
        self._t_first: float | None = None
        self.waiting_for_mag = 0
        self.heading_unknown = False
        self.compensator.reset()

    def reset(self, stream: str | None = None) -> None:
        """Start afresh (time jumped back on ``stream``); the guards of the other streams
        forget their last stamp so that the new timeline is accepted."""
        for name, g in self.guards.items():
            if name != stream:
                g.forget()
        self._start()
        self.resets += 1

    def _check(self, stream: str, t: float, now: float | None) -> bool:
        """Time checks of ``stream``; True if accepted (a reset has then been done)."""
        try:
            if self.guards[stream].check(t, now) == "reset":
                self.reset(stream)
        except validation.Rejected as e:
            self.rejected[f"{stream}_{e.reason}"] += 1
            return False
        return True

    # -- inputs ------------------------------------------------------------------
    def on_mag(self, t: float, mag: ArrayLike, now: float | None = None) -> bool:
        """Store a magnetometer sample (3,) [µT, body frame]; False (counted) if rejected."""
        try:  # on Python floats (validation.vector3): the reasons of nonzero_vector and
            # bounded_array in their order, ~10x cheaper (100 Hz and more)
            m = np.array(
                validation.vector3(mag, "magnetic field", validation.MAX_MAG_FIELD_UT, nonzero=True)
            )
        except validation.Rejected as e:
            self.rejected[f"mag_{e.reason}"] += 1
            return False
        if not self._check("mag", t, now):
            return False
        self._mag, self._mag_t = m, float(t)
        return True

    def on_odom(
        self, t: float, v_body: ArrayLike, w_body: ArrayLike, now: float | None = None
    ) -> bool:
        """Own body velocity (3,) [m/s] and rate (3,) [rad/s] in {L} (odometry twist).

        Only the velocity is used (ω comes from the gyro); the rate is checked finite.
        """
        try:
            v = validation.bounded_array(v_body, "odometry velocity", validation.MAX_SPEED, (3,))
            validation.bounded_array(
                w_body, "odometry angular velocity", validation.MAX_ANGULAR_RATE, (3,)
            )
        except validation.Rejected as e:
            self.rejected[f"odom_{e.reason}"] += 1
            return False
        if not self._check("odom", t, now):
            return False
        self.compensator.on_odom(float(t), v)
        return True

    def on_imu(
        self, t: float, gyro: ArrayLike, acc: ArrayLike, now: float | None = None
    ) -> AttitudeEstimate | None:
        """Run one filter update with the freshest magnetometer sample (if recent enough)
        and the accelerometer compensated with odometry (if configured and fresh)."""
        try:  # on Python floats (validation.vector3): this runs at the IMU rate
            w = validation.vector3(gyro, "gyro", validation.MAX_ANGULAR_RATE)
            a = validation.vector3(acc, "accelerometer", validation.MAX_ACCELERATION, nonzero=True)
        except validation.Rejected as e:
            self.rejected[f"imu_{e.reason}"] += 1
            return None
        if not self._check("imu", t, now):
            return None
        return self._imu_checked(float(t), w, a)

    # -- the batch path ----------------------------------------------------------------
    def _batchable(self) -> bool:
        """Whether the next IMU samples can go through the compiled loop together: the
        state that :meth:`_imu_checked` would only pass through unchanged."""
        f = self.filter
        return (
            BATCH_HGAIN
            and type(f) is RincfFast
            and f.kernel is not None
            and f.initialised
            and f.t is not None
            and self.covariance is not None
            and not self.heading_unknown
            and self.compensator.t is None  # no odometry: the accelerometer as measured
        )

    def on_imu_batch(
        self,
        items: Sequence[tuple[Any, ...]],
        now: float | None = None,
    ) -> Iterator[ImuOne | ImuRun]:
        """:meth:`on_imu` for each ``(t, gyro, acc)`` and :meth:`on_mag` for each ``(t,
        mag)`` of ``items`` (one poll's samples in stamp order, no odometry between
        them), in order, with the same results and counters (module doc). Yields the
        results in item order, as :class:`ImuOne` (per-sample path; a magnetometer item
        gives None) and :class:`ImuRun` (compiled loop); a caller that resets the service
        between two results (a non-finite output) is seen by the items after it.
        Rejected and magnetometer items of a run yield nothing."""
        n = len(items)
        k = 0
        while k < n:
            if not self._batchable():
                yield self._one(items, k, now)
                k += 1
                continue
            k = yield from self._imu_run(items, k, now)

    def _one(self, items: Sequence[tuple[Any, ...]], j: int, now: float | None) -> ImuOne:
        """Item ``j`` of an :meth:`on_imu_batch` on the per-sample path: a magnetometer
        item ``(t, mag)`` through :meth:`on_mag` (no result), an IMU item through
        :meth:`on_imu`."""
        it = items[j]
        if len(it) == 2:
            self.on_mag(it[0], it[1], now)
            return ImuOne(j, None)
        return ImuOne(j, self.on_imu(it[0], it[1], it[2], now))

    def _imu_run(
        self, items: Sequence[tuple[Any, ...]], k0: int, now: float | None
    ) -> Generator[ImuOne | ImuRun, None, int]:
        """The checks of items k0.. (as :meth:`on_imu`) until one needs the per-sample
        path, the accepted ones through the compiled loop; returns the next item."""
        f = self.filter
        cov = self.covariance
        assert isinstance(f, RincfFast) and cov is not None and f.t is not None
        guard = self.guards["imu"]
        mguard = self.guards["mag"]
        # what the run changes, for the (rare) way back: the checks' rejections are
        # counted only when the run is kept
        snap = (
            guard.last,
            list(guard._pending),
            mguard.last,
            list(mguard._pending),
            array("d", f._S),
            array("d", f._P),
            f.t,
            cov.state(),
            self._mag_fused_t,
            self._mag,
            self._mag_t,
        )
        rejected: list[str] = []
        cfg_mag = self.cfg.use_mag
        use_mag = cfg_mag and self._mag is not None
        mag_row = self._mag.tolist() if use_mag and self._mag is not None else None
        mag_t, timeout = self._mag_t, self.cfg.mag_timeout
        mag_max = validation.MAX_MAG_FIELD_UT
        isfinite = math.isfinite
        w_max, a_max = validation.MAX_ANGULAR_RATE, validation.MAX_ACCELERATION
        vector3 = validation.vector3
        idx: list[int] = []
        T: list[float] = []
        W: list[list[float]] = []
        A: list[list[float]] = []
        M: list[list[float] | None] = []
        MT: list[float] = []  # the stamp of the freshest magnetometer sample at each row
        t_last = f.t
        # StampGuard.check's accepting case inline (a finite float stamp in the clock
        # window, not before the last one): the same verdict and state, else check() itself
        g_future, g_age = guard.max_future, guard.max_age
        tail: tuple[int, float, list[float], list[float], bool] | None = None
        mag_tail: tuple[int, float, list[float]] | None = None
        n = len(items)
        k = k0
        while k < n:
            it = items[k]
            if len(it) == 2:  # a magnetometer sample: on_mag, for the rows after it
                try:
                    mv = vector3(it[1], "magnetic field", mag_max, nonzero=True)
                    mverdict = mguard.check(it[0], now)
                except validation.Rejected as e:
                    rejected.append(f"mag_{e.reason}")
                    k += 1
                    continue
                if mverdict == "reset":
                    mag_tail = (k, float(it[0]), mv)
                    break
                self._mag, self._mag_t = np.array(mv), float(it[0])
                mag_row, mag_t, use_mag = mv, self._mag_t, cfg_mag
                k += 1
                continue
            t, g, a_in = it
            try:
                # vector3's checks; what passes them plainly is taken here, the rest by it
                if type(g) is tuple and len(g) == 3:
                    w = [float(g[0]), float(g[1]), float(g[2])]
                    if not (
                        isfinite(w[0] + w[1] + w[2])
                        and max(abs(w[0]), abs(w[1]), abs(w[2])) <= w_max
                    ):
                        w = vector3(g, "gyro", w_max)
                else:
                    w = vector3(g, "gyro", w_max)
                if type(a_in) is tuple and len(a_in) == 3:
                    a = [float(a_in[0]), float(a_in[1]), float(a_in[2])]
                    if not (
                        isfinite(a[0] + a[1] + a[2])
                        and 1e-12 < max(abs(a[0]), abs(a[1]), abs(a[2])) <= a_max
                    ):
                        a = vector3(a_in, "accelerometer", a_max, nonzero=True)
                else:
                    a = vector3(a_in, "accelerometer", a_max, nonzero=True)
                g_last = guard.last
                if (
                    type(t) is float
                    and isfinite(t)
                    and (now is None or not (t - now > g_future or now - t > g_age))
                    and (g_last is None or not t < g_last)
                ):
                    if guard._pending:
                        guard._pending.clear()
                    guard.last = t
                    verdict = "ok"
                else:
                    verdict = guard.check(t, now)
            except validation.Rejected as e:
                rejected.append(f"imu_{e.reason}")
                k += 1
                continue
            t = float(t)
            aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
            ok = isfinite(t + w[0] * w[0] + w[1] * w[1] + w[2] * w[2] + aa) and aa >= 1e-12
            if verdict == "reset" or not (ok and t > t_last):
                tail = (k, t, w, a, verdict == "reset")  # the per-sample path, after the run
                break
            idx.append(k)
            T.append(t)
            W.append(w)
            A.append(a)
            M.append(mag_row if use_mag and abs(t - mag_t) <= timeout else None)
            MT.append(mag_t)
            t_last = t
            k += 1
        if idx:
            run = self._run_compiled(idx, T, W, A, M, MT)
            if run is None:  # not finite: back to the state before, every item per sample
                (gl, gp, ml, mp, S, P, f.t, cstate, self._mag_fused_t, self._mag, self._mag_t) = (
                    snap
                )
                guard.last, mguard.last = gl, ml  # type: ignore[assignment]
                guard._pending[:] = gp  # type: ignore[index]
                mguard._pending[:] = mp  # type: ignore[index]
                f._S[:] = S  # type: ignore[index]
                f._P[:] = P  # type: ignore[index]
                cov.restore(cstate)  # type: ignore[arg-type]
                stop = tail[0] + 1 if tail is not None else mag_tail[0] + 1 if mag_tail else k
                for j in range(k0, stop):
                    yield self._one(items, j, now)
                return stop
            for r in rejected:
                self.rejected[r] += 1
            yield run
        else:
            for r in rejected:
                self.rejected[r] += 1
        if tail is not None:
            j, t, w, a, reset = tail
            if reset:
                self.reset("imu")
            yield ImuOne(j, self._imu_checked(t, w, a))
            return j + 1
        if mag_tail is not None:  # a jump back of the magnetometer stamps: on_mag's reset
            j, t, mv = mag_tail
            self.reset("mag")
            self._mag, self._mag_t = np.array(mv), t
            yield ImuOne(j, None)
            return j + 1
        return k

    def _run_compiled(
        self,
        idx: list[int],
        T: list[float],
        W: list[list[float]],
        A: list[list[float]],
        M: list[list[float] | None],
        MT: list[float],
    ) -> ImuRun | None:
        """Checked, accepted samples through the compiled loop and the covariance; the
        counters as :meth:`_imu_checked`. None (state to be restored by the caller) if
        anything published would not be finite."""
        f = self.filter
        cov = self.covariance
        assert isinstance(f, RincfFast) and cov is not None and f.t is not None
        f.acc_compensated = False
        t_prev = f.t
        nan3 = [math.nan, math.nan, math.nan]
        has_mag = any(m is not None for m in M)
        Ma = np.array([nan3 if m is None else m for m in M]) if has_mag else None
        Ga = np.array(W)
        Aa = np.array(A)
        q, b, flags, hgain = f.steps(np.array(T), Ga, Aa, Ma)
        rate = Ga - b
        # a NaN or inf anywhere makes the sum so (a finite overflow only costs the redo)
        if not math.isfinite(float(q.sum()) + float(rate.sum())):
            return None
        max_dt = f.max_dt
        dts: list[float] = []
        used: list[bool] = []
        new: list[bool] = []
        fl = flags.tolist()
        fused = self._mag_fused_t
        for i, t in enumerate(T):
            d = t - t_prev
            dts.append(max_dt if max_dt < d else d)  # min(d, max_dt)
            t_prev = t
            u = fl[i] == 1
            used.append(u)
            mt = MT[i]
            new.append(mt != fused)
            if u:
                fused = mt
        covs = cov.update_many(dts, used, new, hgain.tolist(), False, q, rate)
        last = None
        for c in covs:
            if c is not last:
                last = c
                if not math.isfinite(float(c.sum())):
                    return None
        self._mag_fused_t = fused
        m_used = sum(used)
        self.accepted += len(T)
        self.mag_accepted += m_used
        self.mag_disturbed_count += fl.count(2)
        tp, ema = self._t_prev, self._dt_ema
        for t in T:
            if tp is not None:
                dt = t - tp
                ema = dt if ema is None else ema + 0.05 * (dt - ema)
            tp = t
        self._t_prev, self._dt_ema = tp, ema
        est = f.estimate(T[-1], mag_used=fl[-1] == 1, mag_disturbed=fl[-1] == 2)
        object.__setattr__(est, "covariance", covs[-1])
        self.last = est
        return ImuRun(idx, q, b, Ga, Aa, rate, covs)

    def _imu_checked(self, t: float, w: list[float], a: list[float]) -> AttitudeEstimate | None:
        """:meth:`on_imu` after the sample passed the input and stamp checks."""
        mag = None
        fresh = abs(t - self._mag_t) <= self.cfg.mag_timeout
        if self.cfg.use_mag and self._mag is not None and fresh:
            mag = self._mag
        if not self.filter.initialised and self.cfg.use_mag and mag is None:
            if self._t_first is None:
                self._t_first = t
            if t - self._t_first < self.cfg.init_mag_wait:
                self.waiting_for_mag += 1
                return None
        compensated = False
        if self.filter.initialised and self.compensator.t is not None:  # odometry received
            w_c = np.array(w) - self.filter.gyro_bias
            a_platform = self.compensator.platform_acceleration(t, w_c)
            if a_platform is not None:
                a_c = np.array(a) - a_platform
                if float(a_c @ a_c) > 1e-6 * (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]):
                    a, compensated = a_c.tolist(), True
        if isinstance(self.filter, (Rincf, RincfFast)):
            self.filter.acc_compensated = compensated
        mag = self._degenerate_heading_guard(a, mag)
        was_initialised, t_filter = self.filter.initialised, self.filter.t
        try:
            est = self.filter.update(t, w, a, mag)
        except InvalidSample as e:
            # backstop: the checks above leave only a repeated stamp (t == previous t)
            reason = "time_backwards" if e.reason == "out_of_order" else e.reason
            self.rejected[f"imu_{reason}"] += 1
            return None
        if self.covariance is not None:
            est = self._propagate_covariance(est, was_initialised, t_filter, w, a, mag)
        self.accepted += 1
        self.mag_accepted += int(est.mag_used)
        self.mag_disturbed_count += int(est.mag_disturbed)
        if self._t_prev is not None:
            dt = t - self._t_prev
            self._dt_ema = dt if self._dt_ema is None else self._dt_ema + 0.05 * (dt - self._dt_ema)
        self._t_prev = t
        if self.heading_unknown:
            est = self._with_unknown_heading(est)
        self.last = est
        return est

    # -- covariance ------------------------------------------------------------------
    def _propagate_covariance(
        self,
        est: AttitudeEstimate,
        was_initialised: bool,
        t_filter: float | None,
        w: list[float],
        a: list[float],
        mag: FloatArray | None,
    ) -> AttitudeEstimate:
        """Advance :attr:`covariance` by this update (initialise it on the filter's first
        sample) and return ``est`` carrying it."""
        cov = self.covariance
        f = self.filter
        assert cov is not None and isinstance(f, (Rincf, RincfFast))
        if not was_initialised or t_filter is None:
            cov.set_design(f.design, f.selective, f.acc_heading_compensation)  # dip redesign
            cov.initialise(a, mag)
        else:
            dt = min(est.t - t_filter, f.max_dt)
            b = est.gyro_bias
            mag_new = self._mag_t != self._mag_fused_t
            if est.mag_used:
                self._mag_fused_t = self._mag_t
            cov.update(
                dt,
                est.mag_used,
                mag_new,
                getattr(f, "heading_gain", 1.0),
                f.acc_compensated,
                est.q_wxyz,
                (w[0] - b[0], w[1] - b[1], w[2] - b[2]),
            )
        object.__setattr__(est, "covariance", cov.attitude_covariance())
        return est

    # -- degenerate magnetometer geometry ------------------------------------------
    def _degenerate_heading_guard(
        self, acc: ArrayLike, mag: FloatArray | None
    ) -> FloatArray | None:
        """The magnetometer sample to give the filter for this update.

        Before initialisation, a sample that defines no heading (:func:`heading_defined`)
        is withheld: the filter starts gravity-only and the heading is marked unknown.
        While the heading is unknown, the first sample that defines one re-initialises
        the attitude from ``acc`` and it (gyro bias kept) and is then not fused again.
        """
        if mag is None or (self.filter.initialised and not self.heading_unknown):
            return mag
        defined = heading_defined(acc, mag)
        if not defined:
            if not self.filter.initialised:
                self.heading_unknown = True
                self.heading_events["init_gravity_only"] += 1
            return None if self.heading_unknown else mag
        if self.heading_unknown and self.filter.initialised:
            bias = self.filter.gyro_bias.copy()
            self.filter.initialise(np.asarray(acc, dtype=float), mag)
            self.filter.gyro_bias = bias
            if self.covariance is not None:
                f = self.filter
                assert isinstance(f, (Rincf, RincfFast))
                self.covariance.set_design(f.design, f.selective, f.acc_heading_compensation)
                self.covariance.initialise(acc, mag, keep_bias=True)
            self.heading_events["heading_acquired"] += 1
        self.heading_unknown = False
        return mag

    def _with_unknown_heading(self, est: AttitudeEstimate) -> AttitudeEstimate:
        """``est`` with the heading variance (about the earth z axis) raised to at least
        :data:`HEADING_UNKNOWN_VAR` (no covariance stays no covariance: all 0 = unknown)."""
        if est.covariance is None:
            return est
        cov = np.array(est.covariance, dtype=float)
        cov[2, 2] = max(float(cov[2, 2]), HEADING_UNKNOWN_VAR)
        return replace(est, covariance=cov)

    # -- health ------------------------------------------------------------------
    @property
    def rate_hz(self) -> float:
        """Smoothed input rate [Hz] from the accepted stamps (0 before two samples)."""
        return 0.0 if not self._dt_ema else 1.0 / self._dt_ema

    def status(self) -> dict[str, str]:
        """Key/value diagnostics (strings), for diagnostic_msgs/KeyValue."""
        b = self.last.gyro_bias if self.last is not None else np.zeros(3)
        values = {
            "filter": self.cfg.filter_type,
            "rate_hz": f"{self.rate_hz:.2f}",
            "samples_accepted": str(self.accepted),
            "mag_samples_used": str(self.mag_accepted),
            "held_waiting_for_mag": str(self.waiting_for_mag),
            "mag_disturbed": str(bool(self.last is not None and self.last.mag_disturbed)),
            "mag_disturbed_samples": str(self.mag_disturbed_count),
            "gyro_bias_x_rad_s": f"{b[0]:.6f}",
            "gyro_bias_y_rad_s": f"{b[1]:.6f}",
            "gyro_bias_z_rad_s": f"{b[2]:.6f}",
            "odom_compensation": self.cfg.odom_compensation,
            "odom_compensation_state": self.compensator.state,
            "odom_compensated_samples": str(self.compensator.compensated),
            "odom_stale_samples": str(self.compensator.uncompensated_stale),
            "resets_time_jump": str(self.resets),
            "heading_unknown": str(self.heading_unknown),
            "init_gravity_only": str(self.heading_events["init_gravity_only"]),
            "heading_acquired": str(self.heading_events["heading_acquired"]),
        }
        for reason, n in sorted(self.rejected.items()):
            values[f"rejected_{reason}"] = str(n)
        return values


def heading_defined(
    acc: ArrayLike, mag: ArrayLike, min_horizontal: float = MIN_MAG_HORIZONTAL
) -> bool:
    """True if the magnetometer sample ``mag`` has a horizontal part (with respect to
    the accelerometer's up direction ``acc``) of at least ``min_horizontal`` of its norm,
    i.e. its heading is defined (model.initial_attitude would raise otherwise)."""
    a = np.asarray(acc, dtype=float).reshape(3)
    m = np.asarray(mag, dtype=float).reshape(3)
    na, nm = float(np.linalg.norm(a)), float(np.linalg.norm(m))
    if not (math.isfinite(na) and math.isfinite(nm) and na > 0.0 and nm > 0.0):
        return False
    return float(np.linalg.norm(cross3(m / nm, a / na))) >= min_horizontal
