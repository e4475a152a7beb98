"""The RINCF of :mod:`.rincf` on Python floats: the node's filter, ~10x cheaper per sample.

Same equations, same gains (steady-state DARE, computed once by :func:`.gains.rincf_design`
at construction and again at initialisation for the measured dip), same extensions; the
numpy implementation :class:`.rincf.Rincf` is kept as the readable reference and the test
suite checks that both give the same attitude to 1e-9 rad. What changes is only the
arithmetic: quaternions, rotation matrices and the 6x5 gain product are written out on
``float`` scalars with :mod:`math`, so one update is a few hundred float operations
instead of ~60 small-array numpy calls (each ~1 µs of call overhead). That step exists
twice, line for line: :meth:`RincfFast._step_py` (Python) and ``_rincf_kernel.c`` (C, an
optional extension built with the package, used by default when present; the state S
and parameters P are float64 buffers both read). Both give bit-identical results (no
fused multiply-add: ``-ffp-contract=off``); the tests check it. Measured on a loaded
machine (bench/attitude_cost.py): 8 µs per :meth:`update` call and 0.6 µs per sample in
:meth:`run` compiled, 27 / 23 µs with the Python step.

Two ways in:

* :meth:`RincfFast.update` — the :class:`.base.AttitudeFilter` interface (one sample,
  returns an :class:`.model.AttitudeEstimate`), what ``attitude_node`` calls;
* :meth:`RincfFast.run` — a whole recording (arrays), the batch path of the benchmarks.

Supported: the constant-gain filter with or without the §4.4.4 selective update and the
accelerometer heading compensation, every :class:`.rincf.RincfExtensions` field, and the
adaptive magnetic-disturbance detector :class:`MagDisturbance` (an extension beyond the
reference, see there). Not supported: the p1/p2 high-rate terms (use :class:`.rincf.Rincf`).
"""

from __future__ import annotations

import math
import time
from array import array
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from relloc_filters.core.attitude.base import AttitudeFilter, InvalidSample
from relloc_filters.core.attitude.evaluate import FilterRun
from relloc_filters.core.attitude.gains import RincfDesign, rincf_design
from relloc_filters.core.attitude.model import (
    AttitudeEstimate,
    AttitudeNoise,
    FloatArray,
    initial_attitude,
    mag_reference,
)
from relloc_filters.core.attitude.rincf import RincfExtensions, gain_blocks

try:  # the compiled step (_rincf_kernel.c), built with the package; optional
    import relloc_filters.core.attitude._rincf_kernel as _rincf_kernel
except ImportError:  # pragma: no cover - no compiler at build time: the Python step
    _rincf_kernel = None  # type: ignore[assignment]

# Layout of the state S (float64): q̂, q_I, q_δ (wxyz), ω̂_b, the {I} low-passed specific
# force, the rest-detection low-passes of ω and a, the rest duration [s]; the state of
# MagDisturbance: reference and candidate norm/dip, candidate time and rotation,
# disturbed time, recovery time left, time since initialisation, last heading-gain
# factor, number of new fields adopted.
S_Q, S_QI, S_QD, S_B, S_AI, S_WLP, S_ALP, S_REST = 0, 4, 8, 12, 15, 18, 21, 24
(S_NREF, S_DREF, S_NCAND, S_DCAND, S_CTIME, S_CROT, S_DTIME, S_RECOV, S_TINIT) = range(25, 34)
S_HGAIN, S_NEWF, S_LEN = 34, 35, 36
# Layout of the parameters P (float64) of the compiled step (see _pack_params).
(P_KA, P_KACC, P_KB, P_KB_HEADING_ONLY, P_BE_C, P_BE_S, P_DT_NOM, P_LOWPASS, P_TAU) = (
    0,
    12,
    24,
    42,
    43,
    44,
    45,
    46,
    47,
)
(P_ACC_GATE_ON, P_ACC_GATE, P_ACC_NORM_REF, P_NORM_GATE_ON, P_NORM_TOL, P_NORM_REF) = (
    48,
    49,
    50,
    51,
    52,
    53,
)
(P_DIP_GATE_ON, P_DIP_TOL, P_DIP_REF, P_SELECTIVE, P_REST_BIAS) = (54, 55, 56, 57, 58)
(P_REST_GYRO_MAX2, P_REST_GYRO_TOL2, P_REST_ACC_TOL2, P_REST_TIME, P_REST_LP_TAU) = (
    59,
    60,
    61,
    62,
    63,
)
P_REST_BIAS_TAU = 64
# MagDisturbance settings (P_MD_ON 0: the fixed gates above) and the heading time constant
(P_MD_ON, P_MD_NORM_TOL, P_MD_DIP_TOL, P_MD_REF_TAU, P_MD_REF_BAND, P_MD_CAND_TAU) = range(65, 71)
(P_MD_NF_TIME, P_MD_NF_ROT, P_MD_REC_TIME, P_MD_REC_GAIN, P_MD_RATE_MAX) = range(71, 76)
P_MD_START, P_TAU_H, P_LEN = 76, 77, 78
#: whether the compiled step is available (else every RincfFast runs the Python step)
COMPILED = _rincf_kernel is not None and (_rincf_kernel.S_LEN, _rincf_kernel.P_LEN) == (
    S_LEN,
    P_LEN,
)
#: the compiled batch loop also reports the heading-gain factor of every sample (what
#: :meth:`RincfFast.steps` and the batch path of AttitudeService need)
BATCH_HGAIN = COMPILED and getattr(_rincf_kernel, "RUN_HGAIN", 0) == 1


def _initial_state() -> array:
    """S at rest: identity attitudes, zero bias, zero low-passes."""
    s = array("d", bytes(8 * S_LEN))
    s[S_Q] = s[S_QI] = s[S_QD] = 1.0
    s[S_HGAIN] = 1.0
    return s


@dataclass(frozen=True)
class MagDisturbance:
    """Magnetic-disturbance detector against an adaptively estimated reference (extension).

    A magnetometer sample is *disturbed* when its field norm ‖m‖ or its dip
    δ = −asin(ẑ·R̂ m̂) (the angle of the field below the horizontal of the current attitude
    estimate) departs from the reference (‖m‖_ref, δ_ref) by more than the tolerances. A
    homogeneous earth field has one norm and one dip everywhere; a nearby magnet or iron
    changes at least one of them, except for the rare distortion that keeps both (which
    no magnetometer-only test can see). Disturbed samples are not fused: heading and its
    bias run on the gyro alone.

    * Reference: starts at the first sample (initialisation) and follows the samples
      that are *clearly* undisturbed — within ``ref_band`` times the tolerances — with a
      first-order low-pass of time constant ``ref_tau`` (slow drift of the sensor or of
      the local field is followed; a disturbance is not, nor one that stays just inside
      the tolerances, which would otherwise pull the reference towards it and let the
      next, larger one pass).
    * New field: if the filter starts in, or moves into, a field that is homogeneous but
      different from the reference (e.g. started next to a steel desk), every sample is
      disturbed. A candidate (‖m‖_c, δ_c) follows the disturbed samples with time
      constant ``candidate_tau``; once the samples have stayed within the tolerances of
      the candidate for ``new_field_time`` seconds, *while the sensor rotates* (rotation
      by more than ``new_field_rotation`` [rad] in total: a field that is constant under
      rotation is homogeneous, a magnet fixed to the body is not), the candidate becomes
      the reference.
    * Bounded re-convergence: for ``recovery_time`` seconds after a disturbed stretch
      the magnetometer's heading correction is multiplied by ``recovery_gain`` (the gyro
      drift accumulated while disturbed is removed faster), and the heading correction
      rate is capped at ``recovery_rate_max`` [rad/s] throughout, so that a bad sample
      cannot jump the heading.
    * Start-up (``start_convergence``): the heading is initialised from one sample (its
      noise, ~σ_m/‖m_h‖ rad, would otherwise decay with the steady heading time constant
      τ_h of the DARE gain, tens of seconds). For t < τ_h after initialisation the
      heading gain is multiplied by τ_h/t: the gain of the running mean of the samples so
      far, i.e. the Kalman gain from an uninformative start, until it meets the steady one.

    Attributes:
        norm_tol: relative tolerance of ‖m‖ against ‖m‖_ref.
        dip_tol: [rad] tolerance of δ against δ_ref.
        ref_tau: [s] time constant of the reference low-pass.
        ref_band: fraction (0, 1] of the tolerances within which a sample updates the
            reference (1: every accepted sample).
        candidate_tau: [s] time constant of the candidate low-pass.
        new_field_time: [s] consistency time before a new field is adopted.
        new_field_rotation: [rad] rotation needed during that time.
        recovery_time: [s] duration of the raised heading gain after a disturbance.
        recovery_gain: factor on the heading correction during recovery (≥ 1).
        recovery_rate_max: [rad/s] cap on the heading correction rate.
        start_convergence: raise the heading gain after initialisation (above).
    """

    norm_tol: float = 0.1
    dip_tol: float = math.radians(5.0)
    ref_tau: float = 60.0
    ref_band: float = 0.5
    candidate_tau: float = 2.0
    new_field_time: float = 20.0
    new_field_rotation: float = 1.0
    recovery_time: float = 3.0
    recovery_gain: float = 3.0
    recovery_rate_max: float = math.radians(10.0)
    start_convergence: bool = True

    def __post_init__(self) -> None:
        for name in ("norm_tol", "dip_tol", "ref_tau", "candidate_tau", "new_field_time"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"MagDisturbance.{name} must be finite and > 0, got {v}")
        if not (0.0 < self.ref_band <= 1.0):
            raise ValueError(f"MagDisturbance.ref_band must be in (0, 1], got {self.ref_band}")
        if not (self.recovery_gain >= 1.0 and self.recovery_rate_max > 0.0):
            raise ValueError("recovery_gain must be >= 1 and recovery_rate_max > 0")


class RincfFast(AttitudeFilter):
    """RINCF (thesis §4.3.5, §4.4.4 selective update) with scalar state; see module doc.

    Args:
        noise: noise figures (the gain design's only input).
        selective: §4.4.4 selective update.
        acc_heading_compensation: see :class:`.rincf.Rincf`.
        extensions: :class:`.rincf.RincfExtensions` (default: none, the thesis' filter).
        mag_disturbance: adaptive detector; when given it replaces the fixed gates
            ``extensions.mag_norm_tol``/``mag_dip_tol`` (which must then be None).
        redesign_for_dip: recompute the gains at initialisation for the measured dip.
        max_dt: longest prediction step [s].
        compiled: run the compiled step (``_rincf_kernel``, same equations, same result
            bit for bit); None = when it is available; False = the Python step.
    """

    name = "rincf"

    def __init__(
        self,
        noise: AttitudeNoise,
        *,
        selective: bool = True,
        acc_heading_compensation: bool = False,
        extensions: RincfExtensions | None = None,
        mag_disturbance: MagDisturbance | None = None,
        redesign_for_dip: bool = True,
        max_dt: float = 0.1,
        compiled: bool | None = None,
    ) -> None:
        self._S = _initial_state()  # before the base class sets q̂ and ω̂_b through it
        self._Sv = np.frombuffer(self._S)  # numpy view of S (cheap copies of q̂, ω̂_b)
        self._P = array("d", bytes(8 * P_LEN))
        super().__init__(noise, max_dt=max_dt)
        self.selective = selective
        self.acc_heading_compensation = acc_heading_compensation
        self.ext = extensions if extensions is not None else RincfExtensions()
        self.mag_dist = mag_disturbance
        if mag_disturbance is not None and (
            self.ext.mag_norm_tol is not None or self.ext.mag_dip_tol is not None
        ):
            raise ValueError("mag_disturbance replaces the fixed gates: set them to None")
        self.redesign_for_dip = redesign_for_dip
        if compiled and not COMPILED:
            raise ValueError("compiled step unavailable (not built)")
        use_c = COMPILED if compiled is None else compiled
        #: the compiled step function, or None (Python step)
        self.kernel = _rincf_kernel.step if use_c else None
        self.acc_compensated = False
        e = self.ext
        self._tau = e.acc_lowpass_tau
        self._acc_gate = e.acc_gate
        self._rest_gyro_max2 = e.rest_gyro_max**2
        self._rest_gyro_tol2 = e.rest_gyro_tol**2
        self._rest_acc_tol2 = e.rest_acc_tol**2
        self._alpha_dt = math.nan
        self._alpha = 0.0
        self._reset_state()
        self._set_design(rincf_design(noise, selective=selective))

    # -- gains -------------------------------------------------------------------
    def _set_design(self, design: RincfDesign) -> None:
        self.design = design
        K_a, K_b, K_acc = gain_blocks(
            design, selective=self.selective, acc_heading_compensation=self.acc_heading_compensation
        )
        # 𝓔_a = up × R̂ŷ_a has no z component: only the first two columns of K_a matter.
        self._Ka = tuple(float(v) for v in K_a[:, :2].ravel())
        self._Kb = tuple(float(v) for v in K_b.ravel())
        self._Kacc = tuple(float(v) for v in K_acc[:, :2].ravel())
        self._kb_heading_only = not np.any(K_b[[0, 1, 3, 4], :])
        self._cov_9d = 4.0 * design.P_post[:3, :3]
        cov_6d = 4.0 * design.P_post_acc[:3, :3]
        cov_6d[2, 2] = self._cov_9d[2, 2]
        self._cov_6d = cov_6d
        # steady heading time constant τ_h [s]: a heading error ψ gives 𝓔_b,z ≈ cos δ ψ,
        # corrected by 2 K_b[2, 2] 𝓔_b,z per nominal step (φ = −2 δμ̂)
        k_h = 2.0 * abs(float(K_b[2, 2])) * float(design.b_e[1])
        self._tau_h = design.dt / k_h if k_h > 0.0 else 0.0
        self._pack_params()

    def _pack_params(self) -> None:
        """P of the compiled step from the gains, references and extension settings (after
        every change of any of them: design, initialisation, new magnetic reference)."""
        e = self.ext
        P = self._P
        P[P_KA : P_KA + 12] = array("d", self._Ka)
        P[P_KACC : P_KACC + 12] = array("d", self._Kacc)
        P[P_KB : P_KB + 18] = array("d", self._Kb)
        P[P_KB_HEADING_ONLY] = float(self._kb_heading_only)
        P[P_BE_C], P[P_BE_S] = self._be_c, self._be_s
        P[P_DT_NOM] = self.dt_nominal
        P[P_LOWPASS] = float(self._tau is not None)
        P[P_TAU] = self._tau if self._tau is not None else 0.0
        gate_on = self._acc_gate is not None and self.acc_norm_ref is not None
        P[P_ACC_GATE_ON] = float(gate_on)
        P[P_ACC_GATE] = self._acc_gate if self._acc_gate is not None else 0.0
        P[P_ACC_NORM_REF] = self.acc_norm_ref if self.acc_norm_ref is not None else 0.0
        P[P_NORM_GATE_ON] = float(e.mag_norm_tol is not None and bool(self.mag_norm_ref))
        P[P_NORM_TOL] = e.mag_norm_tol if e.mag_norm_tol is not None else 0.0
        P[P_NORM_REF] = self.mag_norm_ref or 0.0
        P[P_DIP_GATE_ON] = float(e.mag_dip_tol is not None and self.dip_ref is not None)
        P[P_DIP_TOL] = e.mag_dip_tol if e.mag_dip_tol is not None else 0.0
        P[P_DIP_REF] = self.dip_ref if self.dip_ref is not None else 0.0
        P[P_SELECTIVE] = float(self.selective)
        P[P_REST_BIAS] = float(e.rest_bias)
        P[P_REST_GYRO_MAX2] = self._rest_gyro_max2
        P[P_REST_GYRO_TOL2] = self._rest_gyro_tol2
        P[P_REST_ACC_TOL2] = self._rest_acc_tol2
        P[P_REST_TIME] = e.rest_time
        P[P_REST_LP_TAU] = e.rest_lp_tau
        P[P_REST_BIAS_TAU] = e.rest_bias_tau
        md = self.mag_dist
        P[P_MD_ON] = float(md is not None)
        if md is not None:
            P[P_MD_NORM_TOL], P[P_MD_DIP_TOL] = md.norm_tol, md.dip_tol
            P[P_MD_REF_TAU], P[P_MD_REF_BAND] = md.ref_tau, md.ref_band
            P[P_MD_CAND_TAU] = md.candidate_tau
            P[P_MD_NF_TIME], P[P_MD_NF_ROT] = md.new_field_time, md.new_field_rotation
            P[P_MD_REC_TIME], P[P_MD_REC_GAIN] = md.recovery_time, md.recovery_gain
            P[P_MD_RATE_MAX] = md.recovery_rate_max
            P[P_MD_START] = float(md.start_convergence)
        P[P_TAU_H] = self._tau_h

    def on_initialised(self) -> None:
        if self.redesign_for_dip and self.dip_ref is not None:
            self._set_design(
                rincf_design(replace(self.noise, mag_dip=self.dip_ref), selective=self.selective)
            )

    # -- state as numpy views (the AttitudeFilter attributes) -------------------------
    @property  # type: ignore[override]
    def q_wxyz(self) -> FloatArray:
        return np.array(self._S[S_Q : S_Q + 4])

    @q_wxyz.setter
    def q_wxyz(self, q: ArrayLike) -> None:
        self._S[S_Q : S_Q + 4] = array("d", np.asarray(q, dtype=float).reshape(4).tolist())

    @property  # type: ignore[override]
    def gyro_bias(self) -> FloatArray:
        return np.array(self._S[S_B : S_B + 3])

    @gyro_bias.setter
    def gyro_bias(self, b: ArrayLike) -> None:
        self._S[S_B : S_B + 3] = array("d", np.asarray(b, dtype=float).reshape(3).tolist())

    @property
    def rest_duration(self) -> float:
        """[s] time the rest conditions have held (ZARU extension)."""
        return self._S[S_REST]

    @property
    def new_fields(self) -> int:
        """Number of times a new homogeneous field was adopted (MagDisturbance)."""
        return int(self._S[S_NEWF])

    @property
    def heading_gain(self) -> float:
        """Factor on the magnetometer heading correction of the last step (MagDisturbance
        recovery / start-up convergence; 1 otherwise), for the covariance propagation."""
        return self._S[S_HGAIN]

    @property
    def _be_c(self) -> float:  # b_e = (0, cos δ, −sin δ): cos δ, in P (the step reads it)
        return self._P[P_BE_C]

    @_be_c.setter
    def _be_c(self, v: float) -> None:
        self._P[P_BE_C] = v

    @property
    def _be_s(self) -> float:
        return self._P[P_BE_S]

    @_be_s.setter
    def _be_s(self, v: float) -> None:
        self._P[P_BE_S] = v

    @property
    def at_rest(self) -> bool:
        """Whether the ZARU bias update is active."""
        return self.ext.rest_bias and self._S[S_REST] >= self.ext.rest_time

    def _reset_state(self) -> None:
        # q_I (gyro-only strapdown attitude), q_δ (all corrections, q̂ = q_δ ⊗ q_I), the
        # low-passed specific force in {I}, the rest detection: all in S, reset; q̂, ω̂_b kept
        q, b = self._S[S_Q : S_Q + 4], self._S[S_B : S_B + 3]
        self._S = _initial_state()
        self._Sv = np.frombuffer(self._S)
        self._S[S_Q : S_Q + 4], self._S[S_B : S_B + 3] = q, b
        self.acc_norm_ref: float | None = None
        self._be_c = 1.0  # b_e = (0, cos δ, −sin δ)
        self._be_s = 0.0
        # the MagDisturbance state (S_NREF ... S_NEWF) starts at 0 with S

    def initialise(self, acc: FloatArray, mag: FloatArray | None) -> None:
        q, dip = initial_attitude(acc, mag)
        self._reset_state()
        self.q_wxyz = q
        self.gyro_bias = np.zeros(3)
        if mag is not None:
            self.dip_ref = dip
            self.mag_norm_ref = float(np.linalg.norm(mag))
            self.b_e = mag_reference(dip)
            S = self._S
            S[S_NREF] = S[S_NCAND] = self.mag_norm_ref
            S[S_DREF] = S[S_DCAND] = dip
        self._be_c = float(self.b_e[1])
        self._be_s = float(-self.b_e[2])
        a = [float(v) for v in acc]
        self.acc_norm_ref = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        S = self._S
        S[S_QI : S_QI + 4] = S[S_Q : S_Q + 4]
        S[S_AI : S_AI + 3] = array("d", _rotate(S[S_Q : S_Q + 4].tolist(), a))
        S[S_ALP : S_ALP + 3] = array("d", a)
        self.initialised = True
        self.on_initialised()
        self._pack_params()

    # -- interface ---------------------------------------------------------------------
    def predict(self, gyro: FloatArray, dt: float) -> None:  # pragma: no cover - see step
        raise NotImplementedError("RincfFast runs prediction and correction in step()")

    def correct(
        self, t: float, gyro: FloatArray, acc: FloatArray, mag: FloatArray | None, dt: float
    ) -> AttitudeEstimate:  # pragma: no cover - see step
        raise NotImplementedError("RincfFast runs prediction and correction in step()")

    def update(
        self, t: float, gyro: ArrayLike, acc: ArrayLike, mag: ArrayLike | None = None
    ) -> AttitudeEstimate:
        """One sample (see :meth:`.base.AttitudeFilter.update`: same checks and reasons)."""
        g = _floats3(gyro)
        a = _floats3(acc)
        m = None if mag is None else _floats3(mag)
        t = float(t)
        aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
        if not math.isfinite(t + g[0] * g[0] + g[1] * g[1] + g[2] * g[2] + aa):
            raise InvalidSample("nan_imu")
        if aa < 1e-12:
            raise InvalidSample("zero_acc")
        if m is not None:
            mm = m[0] * m[0] + m[1] * m[1] + m[2] * m[2]
            if not (math.isfinite(mm) and mm >= 1e-18):
                m = None
        if self.t is not None and t <= self.t:
            raise InvalidSample("out_of_order")
        if not self.initialised:
            self.initialise(np.array(a), None if m is None else np.array(m))
            self.t = t
            return self.estimate(t, mag_used=m is not None)
        assert self.t is not None
        dt = min(t - self.t, self.max_dt)
        self.t = t
        kernel = self.kernel
        if kernel is not None:
            flags = kernel(self._S, self._P, dt, g, a, m, self.acc_compensated)
        else:
            flags = self._step_py(dt, g, a, m)
        return self.estimate(t, mag_used=flags == 1, mag_disturbed=flags == 2)

    def run(
        self, t: FloatArray, gyro: FloatArray, acc: FloatArray, mag: FloatArray | None
    ) -> FilterRun:
        """Batch path: the whole recording (t (N,), gyro/acc/mag (N, 3)) in one call, same
        result as N calls of :meth:`update` (a rejected sample repeats the last estimate).
        With the compiled step, the samples after initialisation run in its C loop."""
        n = len(t)
        ta = np.ascontiguousarray(t, dtype=float).reshape(n)
        ga = np.ascontiguousarray(gyro, dtype=float).reshape(n, 3)
        aa_ = np.ascontiguousarray(acc, dtype=float).reshape(n, 3)
        ma = None if mag is None else np.ascontiguousarray(mag, dtype=float).reshape(n, 3)
        q_out = np.empty((n, 4))
        b_out = np.empty((n, 3))
        flags = np.zeros(n, dtype=np.uint8)
        batch_c = self.kernel is not None and not self.acc_compensated
        rejected = 0
        step = self.step
        isfinite = math.isfinite
        S = self._S
        k = 0
        t0 = time.perf_counter()
        while k < n:
            if batch_c and self.initialised:
                assert self.t is not None
                rej, self.t = _rincf_kernel.run(
                    self._S, self._P, ta[k:], ga[k:], aa_[k:], None if ma is None else ma[k:],
                    self.max_dt, self.t, q_out[k:], b_out[k:], flags[k:],
                )  # fmt: skip
                rejected += rej
                break
            tk = float(ta[k])
            g = ga[k].tolist()
            a = aa_[k].tolist()
            m = None if ma is None else ma[k].tolist()
            prev = self.t
            aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
            ok = isfinite(tk + g[0] * g[0] + g[1] * g[1] + g[2] * g[2] + aa) and aa >= 1e-12
            ok = ok and (prev is None or tk > prev)
            if not ok:
                rejected += 1
            else:
                if m is not None:
                    mm = m[0] * m[0] + m[1] * m[1] + m[2] * m[2]
                    if not (isfinite(mm) and mm >= 1e-18):
                        m = None
                if prev is None:
                    self.initialise(np.array(a), None if m is None else np.array(m))
                else:
                    dt = tk - prev
                    if dt > self.max_dt:
                        dt = self.max_dt
                    flags[k] = step(dt, g, a, m)
                self.t = tk
            S = self._S
            q_out[k] = S[S_Q : S_Q + 4]
            b_out[k] = S[S_B : S_B + 3]
            k += 1
        elapsed = time.perf_counter() - t0
        return FilterRun(q_out, b_out, flags == 2, rejected, elapsed / max(n, 1))

    def steps(
        self, t: FloatArray, gyro: FloatArray, acc: FloatArray, mag: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, Any, FloatArray]:
        """Samples that pass :meth:`update`'s checks (t increasing after :attr:`t`, finite,
        accelerometer not zero; a magnetometer row that is not finite or ~0 means none)
        in one call of the compiled loop, with the same result as :meth:`update` for each
        (bit for bit). Returns q̂ (N, 4), ω̂_b (N, 3), flags (N,) (0 no magnetometer,
        1 used, 2 disturbed) and :attr:`heading_gain` (N,) after every sample. Needs the
        compiled step (:data:`BATCH_HGAIN`), an initialised filter and an uncompensated
        accelerometer (:attr:`acc_compensated` False); raises ValueError if a sample was
        rejected (the state then includes the others: callers check first)."""
        if not (BATCH_HGAIN and self.kernel is not None and self.initialised):
            raise ValueError("steps() needs the compiled step and an initialised filter")
        if self.acc_compensated or self.t is None:
            raise ValueError("steps(): compensated accelerometer or no previous stamp")
        n = len(t)
        q_out = np.empty((n, 4))
        b_out = np.empty((n, 3))
        flags = np.zeros(n, dtype=np.uint8)
        hgain = np.empty(n)
        rejected, self.t = _rincf_kernel.run(
            self._S, self._P, t, gyro, acc, mag, self.max_dt, self.t, q_out, b_out, flags, hgain
        )
        if rejected:
            raise ValueError(f"steps(): {rejected} samples rejected by the filter's checks")
        return q_out, b_out, flags, hgain

    def estimate(
        self,
        t: float,
        *,
        mag_used: bool = False,
        mag_disturbed: bool = False,
        acc_weight: float = 1.0,
    ) -> AttitudeEstimate:
        """Snapshot of the current state (as the base class, without its extra copies).

        Built without the frozen dataclass' ``__init__`` (one ``object.__setattr__`` per
        field, a quarter of a per-call update): the same fields set in its ``__dict__``."""
        Sv = self._Sv
        est = _new_estimate(AttitudeEstimate)
        est.__dict__.update(
            t=t,
            q_wxyz=Sv[S_Q : S_Q + 4].copy(),
            gyro_bias=Sv[S_B : S_B + 3].copy(),
            covariance=self._cov_9d if self.mag_norm_ref is not None else self._cov_6d,
            mag_used=mag_used,
            mag_disturbed=mag_disturbed,
            acc_weight=acc_weight,
        )
        return est

    def attitude_covariance(self) -> FloatArray:
        """As :meth:`.rincf.Rincf.attitude_covariance`."""
        return self._cov_9d if self.mag_norm_ref is not None else self._cov_6d

    # -- the filter ----------------------------------------------------------------------
    def step(self, dt: float, g: list[float], a: list[float], m: list[float] | None) -> int:
        """Prediction over dt [s] with gyro g, correction with accelerometer a and
        magnetometer m (body frame, floats; m None = 6D). Returns 0 (no magnetometer),
        1 (magnetometer used) or 2 (magnetometer disturbed). The compiled step when
        :attr:`kernel` is set, else :meth:`_step_py`."""
        if self.kernel is not None:
            return self.kernel(self._S, self._P, dt, g, a, m, self.acc_compensated)
        return self._step_py(dt, g, a, m)

    def _step_py(self, dt: float, g: list[float], a: list[float], m: list[float] | None) -> int:
        """:meth:`step` in Python. Equations: see :mod:`.rincf`; written out on floats,
        state in S (this is the hot path: no helper calls on the common path); the
        compiled step (_rincf_kernel.c) is this function line by line."""
        sqrt = math.sqrt
        S = self._S
        bx, by, bz = S[S_B], S[S_B + 1], S[S_B + 2]
        gx, gy, gz = g
        # -- prediction, eq. 4.15: q ⊗ exp((ω_m − ω̂_b) Δt) ------------------------------
        ox = (gx - bx) * dt
        oy = (gy - by) * dt
        oz = (gz - bz) * dt
        ang = sqrt(ox * ox + oy * oy + oz * oz)
        if ang < 1e-12:
            ew, ex, ey, ez = 1.0, 0.5 * ox, 0.5 * oy, 0.5 * oz
            n_e = sqrt(ew * ew + ex * ex + ey * ey + ez * ez)
            ew, ex, ey, ez = ew / n_e, ex / n_e, ey / n_e, ez / n_e
        else:
            ew = math.cos(0.5 * ang)
            s = math.sin(0.5 * ang) / ang
            ex, ey, ez = s * ox, s * oy, s * oz
        lowpass = self._tau is not None
        k0 = S_QI if lowpass else S_Q
        pw, px, py, pz = S[k0], S[k0 + 1], S[k0 + 2], S[k0 + 3]
        w = pw * ew - px * ex - py * ey - pz * ez
        x = pw * ex + px * ew + py * ez - pz * ey
        y = pw * ey - px * ez + py * ew + pz * ex
        z = pw * ez + px * ey - py * ex + pz * ew
        n_q = sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / n_q, x / n_q, y / n_q, z / n_q
        ax, ay, az = a
        a_norm = sqrt(ax * ax + ay * ay + az * az)
        if lowpass:
            iw, ix, iy, iz = S[S_QI], S[S_QI + 1], S[S_QI + 2], S[S_QI + 3] = w, x, y, z
            dw, dx, dy, dz = S[S_QD], S[S_QD + 1], S[S_QD + 2], S[S_QD + 3]
            w = dw * iw - dx * ix - dy * iy - dz * iz
            x = dw * ix + dx * iw + dy * iz - dz * iy
            y = dw * iy - dx * iz + dy * iw + dz * ix
            z = dw * iz + dx * iy - dy * ix + dz * iw
            n_q = sqrt(w * w + x * x + y * y + z * z)
            w, x, y, z = w / n_q, x / n_q, y / n_q, z / n_q
            # specific force in {I}: R_{q_I} a
            aix = (1.0 - 2.0 * (iy * iy + iz * iz)) * ax + 2.0 * (ix * iy - iw * iz) * ay
            aix += 2.0 * (ix * iz + iw * iy) * az
            aiy = 2.0 * (ix * iy + iw * iz) * ax + (1.0 - 2.0 * (ix * ix + iz * iz)) * ay
            aiy += 2.0 * (iy * iz - iw * ix) * az
            aiz = 2.0 * (ix * iz - iw * iy) * ax + 2.0 * (iy * iz + iw * ix) * ay
            aiz += (1.0 - 2.0 * (ix * ix + iy * iy)) * az
        # -- correction: R̂ of the predicted q̂ --------------------------------------------
        r00 = 1.0 - 2.0 * (y * y + z * z)
        r01 = 2.0 * (x * y - w * z)
        r02 = 2.0 * (x * z + w * y)
        r10 = 2.0 * (x * y + w * z)
        r11 = 1.0 - 2.0 * (x * x + z * z)
        r12 = 2.0 * (y * z - w * x)
        r20 = 2.0 * (x * z - w * y)
        r21 = 2.0 * (y * z + w * x)
        r22 = 1.0 - 2.0 * (x * x + y * y)
        if not lowpass or self.acc_compensated:
            if lowpass:  # compensated sample: restart the {I} low-pass from it
                S[S_AI], S[S_AI + 1], S[S_AI + 2] = aix, aiy, aiz
            aex = (r00 * ax + r01 * ay + r02 * az) / a_norm
            aey = (r10 * ax + r11 * ay + r12 * az) / a_norm
        else:
            # low-pass in {I} (α = 1 − exp(−Δt/τ), cached for the last Δt), then to {E} by q_δ
            if dt != self._alpha_dt:
                self._alpha_dt = dt
                self._alpha = 1.0 - math.exp(-dt / self._tau)  # type: ignore[operator]
            alpha = self._alpha
            Ax, Ay, Az = S[S_AI], S[S_AI + 1], S[S_AI + 2]
            Ax += alpha * (aix - Ax)
            Ay += alpha * (aiy - Ay)
            Az += alpha * (aiz - Az)
            S[S_AI], S[S_AI + 1], S[S_AI + 2] = Ax, Ay, Az
            aex = (1.0 - 2.0 * (dy * dy + dz * dz)) * Ax + 2.0 * (dx * dy - dw * dz) * Ay
            aex += 2.0 * (dx * dz + dw * dy) * Az
            aey = 2.0 * (dx * dy + dw * dz) * Ax + (1.0 - 2.0 * (dx * dx + dz * dz)) * Ay
            aey += 2.0 * (dy * dz - dw * dx) * Az
            aez = 2.0 * (dx * dz - dw * dy) * Ax + 2.0 * (dy * dz + dw * dx) * Ay
            aez += (1.0 - 2.0 * (dx * dx + dy * dy)) * Az
            n_a = sqrt(aex * aex + aey * aey + aez * aez)
            aex, aey = aex / n_a, aey / n_a
        # 𝓔_a = up × R̂ŷ_a = (−a_e,y, a_e,x, 0), weighted by w_a
        ea0 = -aey
        ea1 = aex
        w_a = 1.0
        if self._acc_gate is not None and self.acc_norm_ref is not None:
            d = (a_norm - self.acc_norm_ref) / self._acc_gate
            w_a = 1.0 / (1.0 + d * d)
            ea0 *= w_a
            ea1 *= w_a
        flags = 0
        boost = 1.0
        if m is not None:
            mx, my, mz = m
            m_norm = sqrt(mx * mx + my * my + mz * mz)
            mex = (r00 * mx + r01 * my + r02 * mz) / m_norm
            mey = (r10 * mx + r11 * my + r12 * mz) / m_norm
            mez = (r20 * mx + r21 * my + r22 * mz) / m_norm
            md = self.mag_dist
            if md is None:
                flags = 2 if self._mag_gates(m_norm, mez) else 1
            else:
                S[S_TINIT] += dt
                dip = -math.asin(max(-1.0, min(1.0, mez)))
                n_ref = S[S_NREF]
                if abs(m_norm - n_ref) > md.norm_tol * n_ref or abs(dip - S[S_DREF]) > md.dip_tol:
                    self._mag_disturbed_step(m_norm, dip, dt, ang)
                    flags = 2
                else:
                    if (
                        abs(m_norm - n_ref) <= md.ref_band * md.norm_tol * n_ref
                        and abs(dip - S[S_DREF]) <= md.ref_band * md.dip_tol
                    ):  # clearly undisturbed: the reference follows (slowly)
                        k = dt / md.ref_tau
                        S[S_NREF] = n_ref + k * (m_norm - n_ref)
                        S[S_DREF] += k * (dip - S[S_DREF])
                    flags = 1
                    if S[S_DTIME] > 0.0 or S[S_RECOV] > 0.0 or S[S_TINIT] < self._tau_h:
                        boost = self._mag_recovery(dt)
        S[S_HGAIN] = boost
        (ka00, ka01, ka10, ka11, ka20, ka21, ka30, ka31, ka40, ka41, ka50, ka51) = (
            self._Ka if flags == 1 else self._Kacc
        )
        # x̂ = −(K_a 𝓔_a + K_b 𝓔_b); only its products with the scale Δt/Δt_nom are used
        c2 = -2.0 * dt / self.dt_nominal  # φ = −2 δμ̂ · scale, δμ̂ = −(K 𝓔)
        p0 = -c2 * (ka00 * ea0 + ka01 * ea1)
        p1 = -c2 * (ka10 * ea0 + ka11 * ea1)
        p2 = -c2 * (ka20 * ea0 + ka21 * ea1)
        h3 = ka30 * ea0 + ka31 * ea1
        h4 = ka40 * ea0 + ka41 * ea1
        h5 = ka50 * ea0 + ka51 * ea1
        if flags == 1:
            # 𝓔_b = b_e × R̂ŷ_b, b_e = (0, c, −s)
            c, s = self._P[P_BE_C], self._P[P_BE_S]
            eb0 = c * mez + s * mey
            eb1 = -s * mex
            eb2 = -c * mex
            kb = self._Kb
            if self._kb_heading_only:  # selective: magnetometer rows 0, 1, 3, 4 are zero
                p2_b = -c2 * (kb[6] * eb0 + kb[7] * eb1 + kb[8] * eb2)
                h5 += kb[15] * eb0 + kb[16] * eb1 + kb[17] * eb2
            else:
                p0 += -c2 * (kb[0] * eb0 + kb[1] * eb1 + kb[2] * eb2)
                p1 += -c2 * (kb[3] * eb0 + kb[4] * eb1 + kb[5] * eb2)
                p2_b = -c2 * (kb[6] * eb0 + kb[7] * eb1 + kb[8] * eb2)
                h3 += kb[9] * eb0 + kb[10] * eb1 + kb[11] * eb2
                h4 += kb[12] * eb0 + kb[13] * eb1 + kb[14] * eb2
                h5 += kb[15] * eb0 + kb[16] * eb1 + kb[17] * eb2
            p2 += p2_b
            if md is not None:  # MagDisturbance: recovery gain and heading-rate cap
                p2 += (boost - 1.0) * p2_b
                cap = md.recovery_rate_max * dt
                if p2 > cap:
                    p2 = cap
                elif p2 < -cap:
                    p2 = -cap
        # q̂ = exp(φ) ⊗ q̂⁻; selective: exp(φ_z e_z) ⊗ exp((φ_x, φ_y, 0)) ⊗ q̂⁻
        if self.selective:
            ew, ex, ey, ez = _exp(p0, p1, 0.0)
            fw, fz = _exp_z(p2)
            ew, ex, ey, ez = fw * ew, fw * ex - fz * ey, fw * ey + fz * ex, fz * ew
        else:
            ew, ex, ey, ez = _exp(p0, p1, p2)
        if lowpass:
            tw, tx, ty, tz = S[S_QD], S[S_QD + 1], S[S_QD + 2], S[S_QD + 3]
        else:
            tw, tx, ty, tz = w, x, y, z
        w = ew * tw - ex * tx - ey * ty - ez * tz
        x = ew * tx + ex * tw + ey * tz - ez * ty
        y = ew * ty - ex * tz + ey * tw + ez * tx
        z = ew * tz + ex * ty - ey * tx + ez * tw
        n_q = sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / n_q, x / n_q, y / n_q, z / n_q
        if lowpass:
            S[S_QD], S[S_QD + 1], S[S_QD + 2], S[S_QD + 3] = w, x, y, z
            tw, tx, ty, tz = w, x, y, z
            w = tw * iw - tx * ix - ty * iy - tz * iz
            x = tw * ix + tx * iw + ty * iz - tz * iy
            y = tw * iy - tx * iz + ty * iw + tz * ix
            z = tw * iz + tx * iy - ty * ix + tz * iw
            n_q = sqrt(w * w + x * x + y * y + z * z)
            w, x, y, z = w / n_q, x / n_q, y / n_q, z / n_q
        S[S_Q], S[S_Q + 1], S[S_Q + 2], S[S_Q + 3] = w, x, y, z
        # ω̂_b = ω̂_b − R̂ᵀ β̂, β̂ = scale · x̂[3:] = c2/2 · (K 𝓔)[3:]
        hb = 0.5 * c2
        h3 *= hb
        h4 *= hb
        h5 *= hb
        bx -= r00 * h3 + r10 * h4 + r20 * h5
        by -= r01 * h3 + r11 * h4 + r21 * h5
        bz -= r02 * h3 + r12 * h4 + r22 * h5
        ext = self.ext
        if ext.rest_bias:
            # zero-angular-rate update (as Rincf._rest_update)
            alpha = dt / ext.rest_lp_tau
            if alpha > 1.0:
                alpha = 1.0
            wl0, wl1, wl2 = S[S_WLP], S[S_WLP + 1], S[S_WLP + 2]
            al0, al1, al2 = S[S_ALP], S[S_ALP + 1], S[S_ALP + 2]
            wl0 += alpha * (gx - wl0)
            wl1 += alpha * (gy - wl1)
            wl2 += alpha * (gz - wl2)
            al0 += alpha * (ax - al0)
            al1 += alpha * (ay - al1)
            al2 += alpha * (az - al2)
            S[S_WLP], S[S_WLP + 1], S[S_WLP + 2] = wl0, wl1, wl2
            S[S_ALP], S[S_ALP + 1], S[S_ALP + 2] = al0, al1, al2
            d0, d1, d2 = gx - wl0, gy - wl1, gz - wl2
            e0, e1, e2 = ax - al0, ay - al1, az - al2
            if (
                wl0 * wl0 + wl1 * wl1 + wl2 * wl2 < self._rest_gyro_max2
                and d0 * d0 + d1 * d1 + d2 * d2 < self._rest_gyro_tol2
                and e0 * e0 + e1 * e1 + e2 * e2 < self._rest_acc_tol2
            ):
                S[S_REST] += dt
            else:
                S[S_REST] = 0.0
            if S[S_REST] >= ext.rest_time:
                k = dt / ext.rest_bias_tau
                if k > 1.0:
                    k = 1.0
                bx += k * (wl0 - bx)
                by += k * (wl1 - by)
                bz += k * (wl2 - bz)
        S[S_B], S[S_B + 1], S[S_B + 2] = bx, by, bz
        return flags

    def _mag_gates(self, m_norm: float, mez: float) -> bool:
        """The fixed gates of :class:`.rincf.RincfExtensions` (against the start values)."""
        ext = self.ext
        if ext.mag_norm_tol is not None and self.mag_norm_ref:
            if abs(m_norm / self.mag_norm_ref - 1.0) > ext.mag_norm_tol:
                return True
        if ext.mag_dip_tol is not None and self.dip_ref is not None:
            dip = -math.asin(max(-1.0, min(1.0, mez)))
            if abs(dip - self.dip_ref) > ext.mag_dip_tol:
                return True
        return False

    def _mag_disturbed_step(self, m_norm: float, dip: float, dt: float, rot: float) -> None:
        """:class:`MagDisturbance` bookkeeping of a disturbed sample: disturbance timer and
        the new-field candidate (adopted as the reference when consistent long enough
        under rotation). ``rot`` [rad] is the gyro rotation of this step."""
        md = self.mag_dist
        assert md is not None
        S = self._S
        S[S_DTIME] += dt
        S[S_RECOV] = 0.0
        n_c, d_c = S[S_NCAND], S[S_DCAND]
        if abs(m_norm - n_c) <= md.norm_tol * n_c and abs(dip - d_c) <= md.dip_tol:
            S[S_CTIME] += dt
            S[S_CROT] += rot
        else:
            S[S_CTIME] = S[S_CROT] = 0.0
        k = dt / md.candidate_tau
        if k > 1.0:
            k = 1.0
        S[S_NCAND] = n_c + k * (m_norm - n_c)
        S[S_DCAND] = d_c + k * (dip - d_c)
        if S[S_CTIME] >= md.new_field_time and S[S_CROT] >= md.new_field_rotation:
            S[S_NREF], S[S_DREF] = S[S_NCAND], S[S_DCAND]
            # new field adopted: b_e for its dip (the gains stay those of the start-up dip)
            self._P[P_BE_C] = math.cos(S[S_DREF])
            self._P[P_BE_S] = math.sin(S[S_DREF])
            S[S_CTIME] = S[S_CROT] = 0.0
            S[S_NEWF] += 1.0

    def _mag_recovery(self, dt: float) -> float:
        """Heading-gain factor of an accepted sample after a disturbed stretch or soon
        after initialisation (:class:`MagDisturbance`)."""
        md = self.mag_dist
        assert md is not None
        S = self._S
        if S[S_DTIME] > 0.0:  # first accepted sample after a disturbance
            S[S_RECOV] = md.recovery_time
            S[S_DTIME] = 0.0
            S[S_NCAND], S[S_DCAND] = S[S_NREF], S[S_DREF]
            S[S_CTIME] = S[S_CROT] = 0.0
        boost = 1.0
        if S[S_RECOV] > 0.0:
            S[S_RECOV] -= dt
            boost = md.recovery_gain
        if md.start_convergence and S[S_TINIT] < self._tau_h:
            v = self._tau_h / S[S_TINIT]
            if v > boost:
                boost = v
        return boost


_new_estimate = object.__new__


def _floats3(v: ArrayLike) -> list[float]:
    """A 3-vector as a flat list of numbers (InvalidSample ``bad_shape`` otherwise): a
    float64 array's ``tolist()`` or the caller's own flat list/tuple (not copied, never
    mutated; ints and numpy scalars are numbers the step accepts)."""
    out: Any = v.tolist() if type(v) is np.ndarray else v
    if type(out) is not list and type(out) is not tuple:
        out = np.asarray(v, dtype=float).ravel().tolist()
    if len(out) != 3 or type(out[0]) in (list, tuple):
        raise InvalidSample("bad_shape")
    return out  # type: ignore[no-any-return]


def _rotate(q: list[float], v: list[float]) -> list[float]:
    """R_q v for a unit quaternion q (wxyz) and a 3-vector v."""
    w, x, y, z = q
    vx, vy, vz = v
    return [
        (1.0 - 2.0 * (y * y + z * z)) * vx
        + 2.0 * (x * y - w * z) * vy
        + 2.0 * (x * z + w * y) * vz,
        2.0 * (x * y + w * z) * vx
        + (1.0 - 2.0 * (x * x + z * z)) * vy
        + 2.0 * (y * z - w * x) * vz,
        2.0 * (x * z - w * y) * vx
        + 2.0 * (y * z + w * x) * vy
        + (1.0 - 2.0 * (x * x + y * y)) * vz,
    ]


def _exp(p0: float, p1: float, p2: float) -> tuple[float, float, float, float]:
    """exp(φ) (as :func:`relloc_filters.geometry.quat_wxyz_exp`), φ = (p0, p1, p2) [rad]."""
    ang = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if ang < 1e-12:
        ew, ex, ey, ez = 1.0, 0.5 * p0, 0.5 * p1, 0.5 * p2
        n_e = math.sqrt(ew * ew + ex * ex + ey * ey + ez * ez)
        return ew / n_e, ex / n_e, ey / n_e, ez / n_e
    s = math.sin(0.5 * ang) / ang
    return math.cos(0.5 * ang), s * p0, s * p1, s * p2


def _exp_z(p2: float) -> tuple[float, float]:
    """(w, z) of exp(p2 e_z)."""
    if abs(p2) < 1e-12:
        n_e = math.sqrt(1.0 + 0.25 * p2 * p2)
        return 1.0 / n_e, 0.5 * p2 / n_e
    return math.cos(0.5 * p2), math.sin(0.5 * p2)
