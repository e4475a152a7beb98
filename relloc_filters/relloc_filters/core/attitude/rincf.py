"""Right invariant nonlinear complementary filter (RINCF), thesis §4.3.5.

Filter equations (thesis §4.3.5, discrete form used here, one step per sample)::

    prediction   q̂⁻ = q̂ ⊗ exp((ω_m − ω̂_b) Δt)                           (eq. 4.15)
    output       ŷ_a = −R̂ᵀ g_e,  ŷ_b = R̂ᵀ b_e                              (eq. 4.16)
    error        𝓔 = (R̂(ŷ_a × y_a), R̂(ŷ_b × y_b)) = (−g_e × R̂y_a, b_e × R̂y_b)
    correction   x̂ = (δμ̂, β̂) = −K 𝓔                   (K from gains.rincf_design)
                 q̂ = exp(−2 δμ̂) ⊗ q̂⁻                   (right-invariant: left product)
                 ω̂_b = ω̂_b − R̂ᵀ β̂                      (= q̂⁻¹ ⊗ L_ω𝓔 ⊗ q̂ of §4.3.5)

Linearisation behind the sign of K (our derivation; the thesis omits it): with
μ = q̂ ⊗ q⁻¹ ≈ (1, δμ), R̂ ≈ (I + 2[δμ]×) R and unit vectors,
``R̂ y_a = −(I + 2[δμ]×) g_e + R̂ ν_a`` so ``𝓔_a = −2[g_e]×² δμ − [g_e]× R̂ν_a``, and
likewise ``𝓔_b = −2[b_e]×² δμ + [b_e]× R̂ν_b``: 𝓔 = −(C x + N ν) with the C, N of
Table 4.2. The correction removes the estimated error on the group, exp(−2δμ̂) being
the inverse of μ̂ (δμ is half the rotation angle).

Options:

* ``selective`` (§4.4.4): magnetometer only corrects heading, accelerometer only roll and
  pitch (blocks of K zeroed). Because the error lives in {E}, a heading-only correction
  is a left rotation about the earth z axis, which leaves roll and pitch exactly unchanged.
* ``high_rate`` (§4.3.5): bias gains K_β,a + p1[Î_ω]×, K_β,b + p2[Î_ω]× with
  Î_ω = R̂(ω_m − ω̂_b); under ``selective`` the zeroed blocks stay zero. The linear gain
  function was fitted for |Î_ω| ≤ ω_max, so Î_ω is saturated at ω_max (BROAD reaches
  16 rad/s, where the unsaturated term is 50x the constant bias gain and diverges).
  Measured: no significant change on the §4.4.3 cases, much worse on BROAD (the DARE at
  constant Î_ω assumes a rate held long enough to reach steady state), hence off by
  default; kept for the thesis' comparison.
* Extensions (not in the thesis, off in the thesis preset, see :class:`RincfExtensions`):
  accelerometer down-weighting by |‖a‖ − g|, magnetometer disturbance rejection by
  field-norm and dip gating, and zero-angular-rate bias updates at rest.

Gains are designed for Δt_nom = 1/f_s; for a different Δt the correction is scaled by
Δt/Δt_nom, the first-order continuous-discrete equivalence (K ∝ Δt for small gains).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from relloc_filters.core.attitude.base import AttitudeFilter, cross3, integrate_gyro, rotate_left
from relloc_filters.core.attitude.gains import (
    DEFAULT_OMEGA_MAX,
    NoiseJacobian,
    RincfDesign,
    rincf_design,
)
from relloc_filters.core.attitude.model import (
    UP,
    AttitudeEstimate,
    AttitudeNoise,
    FloatArray,
)
from relloc_filters.geometry import quat_wxyz_multiply, quat_wxyz_to_rotmat, skew


@dataclass(frozen=True)
class RincfExtensions:
    """Robustness extensions that keep the RINCF structure (all off = the thesis' filter).

    Attributes:
        acc_gate: [m/s²] accelerometer weight w_a = 1/(1 + (|‖a‖ − g₀|/acc_gate)²),
            g₀ the norm seen at initialisation; None disables (w_a = 1).
        acc_lowpass_tau: [s] low-pass the accelerometer in the gyro-strapdown
            ("almost inertial") frame before it enters 𝓔_a; None disables. See
            :meth:`Rincf.correct`.
        mag_norm_tol: relative tolerance of ‖m‖ against the norm at initialisation; a
            sample outside it is flagged disturbed and not used; None disables.
        mag_dip_tol: [rad] tolerance of the dip of R̂ y_b against the dip at
            initialisation; None disables.
        rest_bias: enable zero-angular-rate updates (ZARU) of ω̂_b at rest.
        rest_gyro_max: [rad/s] rest needs ‖ω_lp‖ below this (2°/s: larger than any
            plausible MEMS bias, smaller than real motion; a steady turn is not rest) ...
        rest_gyro_tol: [rad/s] ... ‖ω_m − ω_lp‖ to stay below this ...
        rest_acc_tol: [m/s²] ... and ‖a − a_lp‖ below this ...
        rest_time: [s] ... for this long (ω_lp, a_lp low-passed with ``rest_lp_tau``).
        rest_lp_tau: [s] time constant of the rest-detection low-pass filters.
        rest_bias_tau: [s] time constant of ω̂_b → ω_lp while at rest.
    """

    acc_gate: float | None = None
    acc_lowpass_tau: float | None = None
    mag_norm_tol: float | None = None
    mag_dip_tol: float | None = None
    rest_bias: bool = False
    rest_gyro_max: float = 0.035
    rest_gyro_tol: float = 0.035
    rest_acc_tol: float = 0.5
    rest_time: float = 1.5
    rest_lp_tau: float = 0.5
    rest_bias_tau: float = 1.0

    @property
    def any(self) -> bool:
        """Whether any extension is enabled."""
        return (
            self.acc_gate is not None
            or self.acc_lowpass_tau is not None
            or self.mag_norm_tol is not None
            or self.mag_dip_tol is not None
            or self.rest_bias
        )


#: Extension settings used for BROAD and as the node's "robust" preset. Chosen on BROAD
#: trials 01, 06, 10 and 28 only (see bench_attitude): 3 s low-pass of the specific force
#: in the strapdown frame, magnetometer gates from the field statistics of trials 01/06
#: (norm within 15 %, dip within 8° of the values at start-up), ZARU bias updates at rest.
#: The |‖a‖ − g| weight is available but off: it did not help on those trials.
ROBUST_EXTENSIONS = RincfExtensions(
    acc_lowpass_tau=3.0,
    mag_norm_tol=0.15,
    mag_dip_tol=math.radians(8.0),
    rest_bias=True,
)


def gain_blocks(
    design: RincfDesign, *, selective: bool, acc_heading_compensation: bool
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(K_a, K_b, K_acc): the 6x3 accelerometer and magnetometer blocks of the 9D gain and
    the 6x3 gain of the 6D (accelerometer-only) update. Under ``selective`` with
    ``acc_heading_compensation`` the accelerometer columns of the heading rows (δμ_z, β_z)
    are taken back from the full gain (see :class:`Rincf`)."""
    K = design.K
    if selective and acc_heading_compensation:
        K = K.copy()
        K[np.ix_([2, 5], [0, 1, 2])] = design.K_full[np.ix_([2, 5], [0, 1, 2])]
    return K[:, :3].copy(), K[:, 3:].copy(), design.K_acc.copy()


class Rincf(AttitudeFilter):
    """RINCF of thesis §4.3.5 with the §4.4.4 selective update and the p1/p2 extension.

    Args:
        noise: noise figures (the only tuning input).
        selective: zero the K blocks of §4.4.4 (default True, as in the thesis' experiment).
        high_rate: use the p1/p2 angular-rate terms.
        omega_max: ω_max [rad/s] of the p1/p2 design.
        noise_jacobian: ``"thesis"`` or ``"isotropic"`` (see gains.py).
        extensions: :class:`RincfExtensions`; default none (the thesis' filter).
        redesign_for_dip: recompute K at initialisation for the dip measured then.
        acc_heading_compensation: under ``selective``, keep the accelerometer columns of
            the heading rows (δμ_z, β_z). They do not make the accelerometer observe
            heading; they cancel the heading error a tilt error about the horizontal
            field direction induces in 𝓔_b (tan δ times the tilt error). The magnetometer
            still cannot touch roll/pitch. Off = the thesis' §4.4.4 form.
    """

    name = "rincf"

    def __init__(
        self,
        noise: AttitudeNoise,
        *,
        selective: bool = True,
        high_rate: bool = False,
        omega_max: float = DEFAULT_OMEGA_MAX,
        noise_jacobian: NoiseJacobian = "thesis",
        extensions: RincfExtensions | None = None,
        redesign_for_dip: bool = True,
        acc_heading_compensation: bool = False,
        max_dt: float = 0.1,
    ) -> None:
        super().__init__(noise, max_dt=max_dt)
        self.selective = selective
        self.high_rate = high_rate
        self.omega_max = omega_max
        self.noise_jacobian: NoiseJacobian = noise_jacobian
        self.ext = extensions if extensions is not None else RincfExtensions()
        self.redesign_for_dip = redesign_for_dip
        self.acc_heading_compensation = acc_heading_compensation
        self.design: RincfDesign = rincf_design(
            noise, selective=selective, omega_max=omega_max, noise_jacobian=noise_jacobian
        )
        self._set_gain_blocks()
        self.acc_norm_ref: float | None = None
        self._w_lp = np.zeros(3)
        self._a_lp = np.zeros(3)
        self.rest_duration = 0.0
        self.at_rest = False
        #: set by the caller per sample: the accelerometer sample has had the platform
        #: acceleration removed (odometry compensation), so the ``acc_lowpass_tau``
        #: extension, whose only job is to average that acceleration out, is bypassed
        #: for it (its lag, ~τ times the gyro-bias error, would remain the largest error).
        self.acc_compensated = False

    def _set_gain_blocks(self) -> None:
        self.K_a, self.K_b, self.K_acc = gain_blocks(
            self.design,
            selective=self.selective,
            acc_heading_compensation=self.acc_heading_compensation,
        )
        self._cov_9d = 4.0 * self.design.P_post[:3, :3]
        cov_6d = 4.0 * self.design.P_post_acc[:3, :3]
        cov_6d[2, 2] = self._cov_9d[2, 2]
        self._cov_6d = cov_6d

    def on_initialised(self) -> None:
        if self.redesign_for_dip and self.dip_ref is not None:
            noise = replace(self.noise, mag_dip=self.dip_ref)
            self.design = rincf_design(
                noise,
                selective=self.selective,
                omega_max=self.omega_max,
                noise_jacobian=self.noise_jacobian,
            )
            self._set_gain_blocks()

    def initialise(self, acc: FloatArray, mag: FloatArray | None) -> None:
        super().initialise(acc, mag)
        self.acc_norm_ref = float(np.linalg.norm(acc))
        # q̂ = q_δ ⊗ q_I: q_I integrates the gyro only, q_δ carries all corrections.
        self.q_inertial = self.q_wxyz.copy()
        self.q_delta = np.array([1.0, 0.0, 0.0, 0.0])
        self._acc_inertial = quat_wxyz_to_rotmat(self.q_inertial) @ acc
        self._w_lp = np.zeros(3)
        self._a_lp = acc.copy()
        self.rest_duration = 0.0

    def predict(self, gyro: FloatArray, dt: float) -> None:
        if self.ext.acc_lowpass_tau is None:
            self.q_wxyz = integrate_gyro(self.q_wxyz, gyro - self.gyro_bias, dt)
        else:
            self.q_inertial = integrate_gyro(self.q_inertial, gyro - self.gyro_bias, dt)
            q = quat_wxyz_multiply(self.q_delta, self.q_inertial)
            self.q_wxyz = q / math.sqrt(float(q @ q))

    def _mag_disturbed(self, m_e: FloatArray, m_norm: float) -> bool:
        ext = self.ext
        if ext.mag_norm_tol is not None and self.mag_norm_ref:
            if abs(m_norm / self.mag_norm_ref - 1.0) > ext.mag_norm_tol:
                return True
        if ext.mag_dip_tol is not None and self.dip_ref is not None:
            dip = -math.asin(max(-1.0, min(1.0, float(m_e[2]))))
            if abs(dip - self.dip_ref) > ext.mag_dip_tol:
                return True
        return False

    def _rest_update(self, gyro: FloatArray, acc: FloatArray, dt: float) -> None:
        """Zero-angular-rate update: at rest the gyro reads its bias (extension)."""
        ext = self.ext
        alpha = min(1.0, dt / ext.rest_lp_tau)
        self._w_lp += alpha * (gyro - self._w_lp)
        self._a_lp += alpha * (acc - self._a_lp)
        dw = gyro - self._w_lp
        da = acc - self._a_lp
        still = float(self._w_lp @ self._w_lp) < ext.rest_gyro_max**2
        if still and float(dw @ dw) < ext.rest_gyro_tol**2 and float(da @ da) < ext.rest_acc_tol**2:
            self.rest_duration += dt
        else:
            self.rest_duration = 0.0
        self.at_rest = self.rest_duration >= ext.rest_time
        if self.at_rest:
            self.gyro_bias += min(1.0, dt / ext.rest_bias_tau) * (self._w_lp - self.gyro_bias)

    def correct(
        self, t: float, gyro: FloatArray, acc: FloatArray, mag: FloatArray | None, dt: float
    ) -> AttitudeEstimate:
        ext = self.ext
        scale = dt / self.dt_nominal
        R = quat_wxyz_to_rotmat(self.q_wxyz)
        a_norm = math.sqrt(float(acc @ acc))
        if ext.acc_lowpass_tau is None:
            a_e = R @ (acc / a_norm)
        elif self.acc_compensated:
            # platform acceleration already removed: use the sample as it is and restart
            # the strapdown-frame low-pass from it for when compensation stops
            self._acc_inertial = quat_wxyz_to_rotmat(self.q_inertial) @ acc
            a_e = R @ (acc / a_norm)
        else:
            # Extension: low-pass the specific force in the strapdown frame {I} of q_I,
            # where gravity is (almost) constant and the platform's own acceleration
            # averages to Δv/τ; then map it to {E} with q_δ. The corrections act on q_δ
            # only (left product = right-invariant correction), so the filtered signal
            # does not depend on them and the low-pass adds no lag to the correction loop.
            alpha = 1.0 - math.exp(-dt / ext.acc_lowpass_tau)
            a_i = quat_wxyz_to_rotmat(self.q_inertial) @ acc
            self._acc_inertial += alpha * (a_i - self._acc_inertial)
            a_e = quat_wxyz_to_rotmat(self.q_delta) @ self._acc_inertial
            a_e = a_e / math.sqrt(float(a_e @ a_e))
        # 𝓔_a = R̂(ŷ_a × y_a) = (−g_e) × R̂ y_a, with −g_e = up for unit vectors.
        E_a = cross3(UP, a_e)
        w_a = 1.0
        if ext.acc_gate is not None and self.acc_norm_ref is not None:
            d = (a_norm - self.acc_norm_ref) / ext.acc_gate
            w_a = 1.0 / (1.0 + d * d)
        mag_used = False
        disturbed = False
        if mag is not None:
            m_norm = math.sqrt(float(mag @ mag))
            m_e = R @ (mag / m_norm)
            disturbed = self._mag_disturbed(m_e, m_norm)
            mag_used = not disturbed
        if mag_used:
            assert mag is not None
            E_b = cross3(self.b_e, m_e)  # 𝓔_b = R̂(ŷ_b × y_b) = b_e × R̂ y_b
            K_a, K_b = self.K_a, self.K_b
            if self.high_rate:
                K_a, K_b = self._high_rate_gains(R, gyro)
            x_hat = -scale * (w_a * (K_a @ E_a) + K_b @ E_b)
        else:
            K_a = self.K_acc
            x_hat = -scale * w_a * (K_a @ E_a)
        # q̂ = exp(−2 δμ̂) ⊗ q̂⁻ ; ω̂_b = ω̂_b − R̂ᵀ β̂
        if ext.acc_lowpass_tau is None:
            self.q_wxyz = self._apply_correction(self.q_wxyz, -2.0 * x_hat[:3])
        else:
            self.q_delta = self._apply_correction(self.q_delta, -2.0 * x_hat[:3])
            q = quat_wxyz_multiply(self.q_delta, self.q_inertial)
            self.q_wxyz = q / math.sqrt(float(q @ q))
        self.gyro_bias = self.gyro_bias - R.T @ x_hat[3:]
        if ext.rest_bias:
            self._rest_update(gyro, acc, dt)
        return self.estimate(t, mag_used=mag_used, mag_disturbed=disturbed, acc_weight=w_a)

    def _apply_correction(self, q_wxyz: FloatArray, phi: FloatArray) -> FloatArray:
        """exp(φ) ⊗ q, φ the earth-frame correction; under ``selective`` as two factors
        exp(φ_z e_z) ⊗ exp((φ_x, φ_y, 0)) ⊗ q, heading outermost.

        Both equal exp(φ) ⊗ q to first order; the split form makes the §4.4.4 property
        exact: a left rotation about e_z leaves R_qᵀ e_z (roll, pitch) unchanged, whereas
        exp of the summed vector would leak ~|φ_xy||φ_z| of heading into tilt per step.
        """
        if not self.selective:
            return rotate_left(q_wxyz, phi)
        q = rotate_left(q_wxyz, np.array([phi[0], phi[1], 0.0]))
        return rotate_left(q, np.array([0.0, 0.0, phi[2]]))

    def _high_rate_gains(self, R: FloatArray, gyro: FloatArray) -> tuple[FloatArray, FloatArray]:
        """K_β blocks with the p1/p2 terms at Î_ω = R̂(ω_m − ω̂_b), thesis §4.3.5."""
        I_w = R @ (gyro - self.gyro_bias)
        nw = math.sqrt(float(I_w @ I_w))
        if nw > self.omega_max:  # the gain function was fitted for |Î_ω| ≤ ω_max
            I_w = I_w * (self.omega_max / nw)
        S = skew(I_w)
        K_a = self.K_a.copy()
        K_b = self.K_b.copy()
        K_a[3:, :] += self.design.p1 * S
        K_b[3:, :] += self.design.p2 * S
        if self.selective:
            K_b[[0, 1, 3, 4], :] = 0.0
            if not self.acc_heading_compensation:
                K_a[[2, 5], :] = 0.0
        return K_a, K_b

    def attitude_covariance(self) -> FloatArray:
        """Steady-state covariance of the earth-frame rotation error: 4 P_δμ (δθ = 2δμ).

        The design's 9D covariance once a magnetometer sample initialised the filter,
        else the 6D one (whose heading entry is the 9D value: the 6D heading variance
        grows without bound and a steady state does not exist)."""
        return self._cov_9d if self.mag_norm_ref is not None else self._cov_6d
