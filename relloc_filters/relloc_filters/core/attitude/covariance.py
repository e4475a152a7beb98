"""Error covariance of the RINCF propagated with the gain it actually applies.

The RINCF (thesis §4.3.5) runs a *constant* gain K, the steady-state Kalman gain of the
linearised right-invariant error system (Steps 5–6, :mod:`.gains`). Its steady-state
covariance (``design.P_post``) is what the filter would report after a long, undisturbed
run; it says nothing about the start-up (heading from one magnetometer sample, unknown
gyro bias), about a magnetic disturbance (heading on the gyro alone), or about the
selective update (§4.4.4), whose gain is no longer the optimal one the DARE covariance
belongs to. :class:`RincfCovariance` therefore propagates the covariance of the error
x = (δμ, β) (earth frame, see :mod:`.gains`) through the same linear error system, with
the gain the filter applies at each sample (any gain, so the Joseph form)::

    prediction  x⁻ = F x + w,   F = [[I, −½Δt I], [0, exp(Δt [Î_ω]×)]]  (A of §4.3.5)
                Cov w = diag(¼ σ_g² Δt I, σ_b² Δt I)       (M Q Mᵀ Δt² of §4.3.5)
    correction  x⁺ = (I − G C) x⁻ − G_a n_a − G_b n_b,   G = s K,  s = Δt/Δt_nom
                P⁺ = (I − GC) P⁻ (I − GC)ᵀ + G_a Σ_a G_aᵀ + G_b Σ_b G_bᵀ − cross terms

with C of Table 4.2 (constant in the invariant frame: the reason the propagation is cheap
and exact for the linearised system), n = N ν the output noise, Σ_a = N_a R_a N_aᵀ,
R_a = (σ_a/g)²/Δt per sample (the continuous-discrete equivalence of :mod:`.model`,
equal to the design's R at Δt_nom). Unlike the thesis' steady-state design this keeps
Î_ω = R̂(ω_m − ω̂_b) in A (thesis §4.3.5 error dynamics): while the platform turns, the
earth-frame bias error rotates with it.

Which gain: K = [K_a K_b] (``gain_blocks``: selective, accelerometer heading
compensation) when the magnetometer sample was fused, K_acc (heading rows zero) when
there was none or it was judged disturbed — the heading variance then grows with the
gyro noise and the bias uncertainty, which is the inflation a disturbance calls for.
The heading-gain factor of :class:`.rincf_fast.MagDisturbance` (recovery, start-up)
scales the heading row of G_b.

A magnetometer sample fused at several IMU steps (magnetometer slower than the IMU, the
freshest sample within ``mag_timeout`` reused) carries the *same* noise each time: the
cross-covariance S = Cov(x, n_b) of the state with the held sample's noise is kept and
reset when a new sample arrives (its variance fixed at its first use, (σ_m/‖b‖)²/Δt).

Initial covariance (not the steady state): the attitude block by linearising
:func:`.model.initial_attitude` (tilt from one accelerometer sample, heading from one
magnetometer sample) with the per-sample noise of those samples; without a magnetometer
the heading variance is that of a uniform heading, π²/3; the bias block
``bias_std0²`` I (the initial estimate is ω̂_b = 0; the MEKF baseline uses the same
figure, :class:`.ekf.EkfAhrs`).

Not modelled (stated, not hidden): the accelerometer low-pass extension (its output is
treated as one fresh sample per step, conservative for the white part of the noise),
the ZARU rest bias updates (they only reduce the bias error: conservative), the
heading-rate cap of MagDisturbance and the acceleration weight (off in the node
default). Reported: δθ = 2 δμ, so Cov δθ = 4 P_δμ.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from relloc_filters.core.attitude.gains import RincfDesign, rincf_matrices
from relloc_filters.core.attitude.model import AttitudeNoise, FloatArray, initial_attitude
from relloc_filters.core.attitude.rincf import gain_blocks
from relloc_filters.core.attitude.rincf_fast import _rincf_kernel, _rotate
from relloc_filters.geometry import (
    quat_wxyz_conjugate,
    quat_wxyz_log,
    quat_wxyz_multiply,
    so3_exp,
)

#: the compiled propagation (``_rincf_kernel.cov_propagate``, the numpy one's arithmetic
#: summed in index order), when the kernel is built and has it
_COV_KERNEL = getattr(_rincf_kernel, "cov_propagate", None) if _rincf_kernel is not None else None
#: the 3x3 identity (read-only): one array instead of an ``np.eye(3)`` per use in the
#: propagation (a twelfth of its cost; the same values, so the same result bit for bit)
_I3 = np.eye(3)
_I3.setflags(write=False)
#: [rad²] variance of a heading uniform on (−π, π]: the heading before any magnetometer.
HEADING_UNKNOWN_VAR = math.pi**2 / 3.0
#: [rad/s] default std of the initial gyro bias per axis (ω̂_b starts at 0): 0.5 °/s, a
#: MEMS gyro's turn-on bias (the MEKF baseline's bias_std0).
DEFAULT_BIAS_STD0 = math.radians(0.5)


def initial_attitude_covariance(
    acc: ArrayLike, mag: ArrayLike | None, noise: AttitudeNoise, dt: float | None = None
) -> FloatArray:
    """3x3 covariance [rad²] of the earth-frame rotation error of
    :func:`.model.initial_attitude` (acc, mag), from the per-sample noise of both samples.

    First order: J = ∂δθ/∂(â, m̂) by central differences (δθ = log(q(â + h e_i) ⊗ q⁻¹)),
    Cov = J diag(r_a I, r_m I) Jᵀ with r_a = (σ_a/g)²/Δt, r_m = (σ_m/‖b‖)²/Δt the
    variances of one component of the unit vectors (Δt default 1/f_s). Without ``mag``
    the heading row/column is replaced by :data:`HEADING_UNKNOWN_VAR` on the diagonal.
    """
    a = np.asarray(acc, dtype=float).reshape(3)
    a = a / float(np.linalg.norm(a))
    m = None if mag is None else np.asarray(mag, dtype=float).reshape(3)
    if m is not None:
        m = m / float(np.linalg.norm(m))
    dt = noise.dt if dt is None else dt
    r_a = (noise.acc_noise_density / noise.gravity) ** 2 / dt
    r_m = (noise.mag_noise_density / noise.mag_field_norm) ** 2 / dt
    q0, _ = initial_attitude(a, m)
    q0_inv = quat_wxyz_conjugate(q0)
    h = 1e-6
    cols = []
    variances = []

    def attitude(a_: FloatArray, m_: FloatArray | None) -> FloatArray:
        return initial_attitude(a_, m_)[0]

    for i in range(6 if m is not None else 3):
        dv = np.zeros(3)
        dv[i % 3] = h
        if i < 3:  # accelerometer direction
            qp, qm, r = attitude(a + dv, m), attitude(a - dv, m), r_a
        else:  # magnetometer direction
            assert m is not None
            qp, qm, r = attitude(a, m + dv), attitude(a, m - dv), r_m
        dp = quat_wxyz_log(quat_wxyz_multiply(qp, q0_inv))
        dm = quat_wxyz_log(quat_wxyz_multiply(qm, q0_inv))
        cols.append((dp - dm) / (2.0 * h))
        variances.append(r)
    J = np.array(cols).T  # (3, 3 or 6)
    P = J @ np.diag(variances) @ J.T
    if m is None:
        P[2, :] = P[:, 2] = 0.0
        P[2, 2] = HEADING_UNKNOWN_VAR
    return 0.5 * (P + P.T)


# Layout of the augmented error state of RincfCovariance (15): x = (δμ, β) of the RINCF,
# the low-pass lag e and low-passed noise ν̄ of the accelerometer extension, the noise n_b
# of the held magnetometer sample.
_MU, _BETA, _LAG, _NU, _NB, _N = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 9),
    slice(9, 12),
    slice(12, 15),
    15,
)


class RincfCovariance:
    """Covariance of the RINCF error x = (δμ, β), propagated with the applied gain (module
    doc), at the design rate.

    Propagated: the 15x15 covariance of z = (δμ, β, e, ν̄, n_b):

    * e: the lag of the accelerometer low-pass extension (``acc_lowpass_tau`` = τ,
      :class:`.rincf.Rincf`). The specific force is low-passed in the strapdown frame {I}
      of the gyro-only attitude q_I, so the filter sees the attitude error that q_I had
      about τ ago: the output error is C_a(δμ − e) with ė = −½β + ½w_g − e/τ (e follows
      the gyro-driven part of δμ, not the corrections, which act on q_δ only). Without
      the extension, or for an odometry-compensated sample (which bypasses and restarts
      the low-pass), e = 0.
    * ν̄: the accelerometer noise after the same low-pass (ν̄⁺ = γ ν̄ + (1 − γ) ν,
      γ = exp(−Δt/τ)): coloured, its variance ≈ Δt/(2τ) of one sample's; without the
      low-pass ν̄ = ν, a fresh sample per step.
    * n_b: the noise of the magnetometer sample last fused; a sample reused over several
      IMU steps brings the same noise again; a new one resets it (variance at first use).

    One step of Δt: z⁻ = Φ z + w (prediction, A of §4.3.5 with Î_ω, and the two
    low-pass recursions), z⁺ = U z⁻ with U the correction by the applied gain
    G = (Δt/Δt_nom) K: δμ, β −= G_a (C_a(δμ − e) + N_a ν̄) + G_b (C_b δμ + N_b n_b).

    Samples are accumulated and propagated together once ``period`` [s] of them (default
    the design Δt_nom) has gathered or the gain mode changes: N steps with gain s_k K are
    one step with gain (Σ s_k) K to first order in K (the continuous-discrete equivalence
    by which the filter scales its gain by Δt/Δt_nom; K Δt/Δt_nom ≲ 10⁻² here), with the
    noise of N samples (variance / ΣΔt). This keeps the cost per sample of a 1 kHz IMU at
    a tenth of one propagation; the reported covariance lags by < ``period``.

    Args:
        noise: the filter's noise figures (its gain design input).
        design: the filter's :class:`.gains.RincfDesign` (the one after initialisation,
            redesigned for the measured dip).
        selective, acc_heading_compensation: the filter's gain options (``gain_blocks``).
        acc_lowpass_tau: [s] the filter's accelerometer low-pass (None: none).
        bias_std0: [rad/s] std of the initial gyro bias per axis.
        period: [s] propagation interval (default Δt_nom).
        compiled: propagate with the compiled ``cov_propagate`` of ``_rincf_kernel`` (the
            same matrices, products summed in index order: equal to the numpy form to
            rounding, ~1e-16 relative); None = when it is built; False = numpy.
    """

    def __init__(
        self,
        noise: AttitudeNoise,
        design: RincfDesign,
        *,
        selective: bool,
        acc_heading_compensation: bool,
        acc_lowpass_tau: float | None = None,
        bias_std0: float = DEFAULT_BIAS_STD0,
        period: float | None = None,
        compiled: bool | None = None,
    ) -> None:
        if compiled and _COV_KERNEL is None:
            raise ValueError("compiled=True but _rincf_kernel.cov_propagate is not built")
        self.kernel = _COV_KERNEL if compiled is not False else None
        if not (math.isfinite(bias_std0) and bias_std0 >= 0.0):
            raise ValueError(f"bias_std0 must be finite and >= 0, got {bias_std0}")
        self.noise = noise
        self.bias_std0 = float(bias_std0)
        self.tau = acc_lowpass_tau
        self.dt_nominal = noise.dt
        self.period = noise.dt if period is None else float(period)
        self._Phi = np.eye(_N)
        self._U = np.eye(_N)
        self.set_design(design, selective, acc_heading_compensation)
        self.P_aug: FloatArray = np.zeros((_N, _N))
        self.initialised = False
        self._cov: FloatArray = np.zeros((3, 3))
        self._clear_pending()

    def _clear_pending(self) -> None:
        self._pending_dt = 0.0
        self._pending_mode: tuple[bool, bool] | None = None
        self._pending_new = False
        self._pending_hg = 0.0

    def set_design(
        self, design: RincfDesign, selective: bool, acc_heading_compensation: bool
    ) -> None:
        """Gains and output matrices of ``design`` (after a redesign for the dip)."""
        K_a, K_b, K_acc = gain_blocks(
            design, selective=selective, acc_heading_compensation=acc_heading_compensation
        )
        self.K_a, self.K_b, self.K_acc = K_a, K_b, K_acc
        _, C, _, N = rincf_matrices(design.g_e, design.b_e)
        self.C_a, self.C_b = C[:3, :3], C[3:, :3]
        self.N_a, self.N_b = N[:3, :3], N[3:, 3:]
        n = self.noise
        # per-component variances of the unit vectors for Δt = 1 s (divided by Δt)
        self._r_a1 = (n.acc_noise_density / n.gravity) ** 2
        self._r_b1 = (n.mag_noise_density / n.mag_field_norm) ** 2
        self._q_mu = 0.25 * n.gyro_noise_density**2
        self._q_beta = n.gyro_bias_random_walk**2
        # the compiled propagation's constants (layout COV_* of _rincf_kernel.c)
        self._consts = np.concatenate(
            [np.ravel(m) for m in (K_a, K_b, K_acc, self.C_a, self.C_b, self.N_a, self.N_b)]
            + [np.array([self._r_b1, self._q_mu, self._q_beta, self._r_a1])]
        ).astype(float)

    def initialise(self, acc: ArrayLike, mag: ArrayLike | None, *, keep_bias: bool = False) -> None:
        """P at the filter's initialisation from ``acc``/``mag`` (attitude block of
        :func:`initial_attitude_covariance`, δμ = δθ/2); ``keep_bias`` keeps the bias
        block of the running filter (a heading re-initialisation keeps ω̂_b)."""
        P = np.zeros((_N, _N))
        P[_MU, _MU] = 0.25 * initial_attitude_covariance(acc, mag, self.noise)
        if keep_bias and self.initialised:
            P[_BETA, _BETA] = self.P_aug[_BETA, _BETA]
        else:
            P[_BETA, _BETA] = self.bias_std0**2 * np.eye(3)
        # the low-pass starts from the initialisation sample: its noise is ν̄
        P[_NU, _NU] = self._r_a1 / self.dt_nominal * np.eye(3)
        self.P_aug = P
        self.initialised = True
        self._clear_pending()
        self._cov = 4.0 * P[_MU, _MU]

    @property
    def P(self) -> FloatArray:
        """6x6 covariance of x = (δμ, β) at the last propagation."""
        return self.P_aug[:6, :6]

    def update(
        self,
        dt: float,
        mag_used: bool,
        mag_new: bool,
        heading_gain: float,
        acc_compensated: bool,
        q_wxyz: ArrayLike,
        omega_body: ArrayLike,
    ) -> None:
        """Account for one filter step of Δt [s]: ``mag_used`` (the 9D gain, else the
        accelerometer-only one), ``mag_new`` (the fused magnetometer sample was not fused
        before), ``heading_gain`` (factor on the magnetometer heading row),
        ``acc_compensated`` (the accelerometer sample bypassed the low-pass); q̂ and the
        bias-corrected rate ω_m − ω̂_b [rad/s] (body) give Î_ω = R̂(ω_m − ω̂_b) when the
        accumulated steps are propagated."""
        mode = (mag_used, acc_compensated)
        if self._pending_mode is not None and mode != self._pending_mode:
            self._propagate(q_wxyz, omega_body)
        self._pending_dt += dt
        self._pending_mode = mode
        self._pending_new = self._pending_new or (mag_used and mag_new)
        self._pending_hg += heading_gain * dt
        if self._pending_dt >= self.period:
            self._propagate(q_wxyz, omega_body)

    def update_many(
        self,
        dt: list[float],
        mag_used: list[bool],
        mag_new: list[bool],
        heading_gain: list[float],
        acc_compensated: bool,
        q_wxyz: FloatArray,
        omega_body: FloatArray,
    ) -> list[FloatArray]:
        """:meth:`update` for N consecutive steps (lists of their arguments; q̂ (N, 4) and
        ω_m − ω̂_b (N, 3) rows per step), the same arithmetic in the same order; returns
        :meth:`attitude_covariance` after each step (the batch path of the attitude
        service: one call per poll instead of one per sample)."""
        out: list[FloatArray] = []
        append = out.append
        period = self.period
        # the pending sums in locals, written back before each propagation (which reads
        # and clears them) and at the end
        pdt, pmode = self._pending_dt, self._pending_mode
        pnew, phg = self._pending_new, self._pending_hg
        cov = self._cov
        modes = {True: (True, acc_compensated), False: (False, acc_compensated)}
        for k in range(len(dt)):
            d = dt[k]
            used = mag_used[k]
            mode = modes[used]
            if pmode is not None and mode != pmode:
                self._pending_dt, self._pending_mode = pdt, pmode
                self._pending_new, self._pending_hg = pnew, phg
                self._propagate(q_wxyz[k], omega_body[k])
                pdt, pmode, pnew, phg = 0.0, None, False, 0.0
                cov = self._cov
            pdt += d
            pmode = mode
            pnew = pnew or (used and mag_new[k])
            phg += heading_gain[k] * d
            if pdt >= period:
                self._pending_dt, self._pending_mode = pdt, pmode
                self._pending_new, self._pending_hg = pnew, phg
                self._propagate(q_wxyz[k], omega_body[k])
                pdt, pmode, pnew, phg = 0.0, None, False, 0.0
                cov = self._cov
            append(cov)
        self._pending_dt, self._pending_mode = pdt, pmode
        self._pending_new, self._pending_hg = pnew, phg
        return out

    def state(self) -> tuple[object, ...]:
        """A copy of everything :meth:`update` changes (for :meth:`restore`)."""
        return (
            self.P_aug.copy(),
            self._cov,
            self.initialised,
            self._pending_dt,
            self._pending_mode,
            self._pending_new,
            self._pending_hg,
        )

    def restore(self, state: tuple[object, ...]) -> None:
        """Back to a :meth:`state`."""
        P, cov, init, pdt, pmode, pnew, phg = state
        self.P_aug = P.copy()  # type: ignore[attr-defined]
        self._cov = cov  # type: ignore[assignment]
        self.initialised = bool(init)
        self._pending_dt = pdt  # type: ignore[assignment]
        self._pending_mode = pmode  # type: ignore[assignment]
        self._pending_new = bool(pnew)
        self._pending_hg = phg  # type: ignore[assignment]

    def _propagate(self, q_wxyz: ArrayLike, omega_body: ArrayLike) -> None:
        dt = self._pending_dt
        if dt <= 0.0 or self._pending_mode is None:
            self._clear_pending()
            return
        mag_used, compensated = self._pending_mode
        heading_gain = self._pending_hg / dt
        new = self._pending_new
        self._clear_pending()
        wx, wy, wz = _rotate(
            np.asarray(q_wxyz, dtype=float).tolist(), np.asarray(omega_body, dtype=float).tolist()
        )
        s = dt / self.dt_nominal
        lowpass = self.tau is not None and not compensated
        gamma = math.exp(-dt / self.tau) if lowpass else 0.0  # type: ignore[operator]
        if self.kernel is not None:
            P_new = np.empty((_N, _N))
            self.kernel(
                self.P_aug, self._consts, P_new, dt, s, gamma, heading_gain, wx, wy, wz,
                lowpass, mag_used, new,
            )  # fmt: skip
            self.P_aug = P_new
            self._cov = _capped_heading(4.0 * P_new[_MU, _MU])
            return
        self._propagate_py(dt, s, gamma, lowpass, mag_used, new, heading_gain, wx, wy, wz)

    def _propagate_py(
        self,
        dt: float,
        s: float,
        gamma: float,
        lowpass: bool,
        mag_used: bool,
        new: bool,
        heading_gain: float,
        wx: float,
        wy: float,
        wz: float,
    ) -> None:
        """The propagation in numpy (what the compiled ``cov_propagate`` computes)."""
        # -- prediction Φ, noise W -----------------------------------------------------
        Phi = self._Phi
        Phi[_MU, _BETA] = Phi[_LAG, _BETA] = -0.5 * dt * _I3
        # β̇ = [Î_ω]× β: the exact rotation exp(Δt [Î_ω]×) (I + Δt [Î_ω]× would grow by
        # √(1 + |Î_ω Δt|²) per step: unstable at BROAD's 16 rad/s)
        Phi[_BETA, _BETA] = so3_exp(np.array([wx, wy, wz]) * dt)
        Phi[_LAG, _LAG] = Phi[_NU, _NU] = gamma * _I3
        P = self.P_aug
        if not lowpass:  # e = 0 (restarted/no low-pass): drop its correlations
            Phi[_LAG, _BETA] = 0.0
        if mag_used and new:
            P[_NB, :] = 0.0
            P[:, _NB] = 0.0
            P[_NB, _NB] = self._r_b1 / dt * _I3
        P = Phi @ P @ Phi.T
        q_mu = self._q_mu * dt
        q_mu_I = q_mu * _I3
        P[_MU, _MU] += q_mu_I
        if lowpass:  # the gyro noise drives q_I, hence δμ and e alike
            P[_MU, _LAG] += q_mu_I
            P[_LAG, _MU] += q_mu_I
            P[_LAG, _LAG] += q_mu_I
        P[_BETA, _BETA] += self._q_beta * dt * _I3
        P[_NU, _NU] += (1.0 - gamma) ** 2 * self._r_a1 / dt * _I3
        # -- correction by the applied gain ----------------------------------------------
        if mag_used:
            G_a = s * self.K_a
            G_b = s * self.K_b
            if heading_gain != 1.0:
                G_b = G_b.copy()
                G_b[2] *= heading_gain
        else:
            G_a = s * self.K_acc
            G_b = None
        U = self._U
        GaCa = G_a @ self.C_a
        U[:6, _MU] = -GaCa
        U[:6, _LAG] = GaCa
        U[:6, _NU] = -G_a @ self.N_a
        if G_b is not None:
            U[:6, _MU] -= G_b @ self.C_b
            U[:6, _NB] = -G_b @ self.N_b
        else:
            U[:6, _NB] = 0.0
        U[_MU, _MU] += _I3
        P = U @ P @ U.T
        self.P_aug = 0.5 * (P + P.T)
        self._cov = _capped_heading(4.0 * self.P_aug[_MU, _MU])

    def attitude_covariance(self) -> FloatArray:
        """3x3 covariance [rad²] of the earth-frame rotation-vector error δθ = 2 δμ (the
        same array until the next propagation)."""
        return self._cov


def _capped_heading(cov: FloatArray) -> FloatArray:
    """``cov`` (3x3 [rad²]) with the heading variance capped at :data:`HEADING_UNKNOWN_VAR`
    (no heading is less known than a uniform one; without a magnetometer the linear
    propagation would grow it without bound), its row and column scaled alike (a
    congruence: positive definite stays so)."""
    if cov[2, 2] <= HEADING_UNKNOWN_VAR:
        return cov
    c = math.sqrt(HEADING_UNKNOWN_VAR / cov[2, 2])
    cov = cov.copy()
    cov[2, :] *= c
    cov[:, 2] *= c
    return cov
