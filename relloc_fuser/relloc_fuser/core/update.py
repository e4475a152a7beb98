"""Kalman, covariance-intersection (CI, ICI) and state-de-correlation updates (thesis §5.2-5.3).

All functions take a state x (n,), covariance P (n, n), a measurement z (m,)
with covariance R (m, m) and a linear(ised) H (m, n). ``angle_index`` names
the entry of z that is a heading [rad]; its innovation is wrapped to (−π, π].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import wrap_angle

FloatArray = NDArray[np.float64]

_LOG2PI = math.log(2.0 * math.pi)
_TWO_PI = 2.0 * math.pi
_EYE: dict[int, FloatArray] = {}


def _wrap(a: float) -> float:
    """Scalar :func:`relloc_filters.geometry.wrap_angle` (same formula), no array round trip."""
    return math.pi - (math.pi - a) % _TWO_PI


def _eye(n: int) -> FloatArray:
    """A shared, read-only identity matrix (n, n)."""
    e = _EYE.get(n)
    if e is None:
        e = np.eye(n)
        e.flags.writeable = False
        _EYE[n] = e
    return e


@dataclass(frozen=True)
class Innovation:
    """ν = z − Hx (m,), S = HPHᵀ + R (m, m), d² = νᵀS⁻¹ν, log N(ν; 0, S)."""

    nu: FloatArray
    S: FloatArray
    d2: float
    log_likelihood: float


def innovation(
    x: FloatArray,
    P: FloatArray,
    z: FloatArray,
    R: FloatArray,
    H: FloatArray,
    angle_index: int | None = None,
) -> Innovation:
    """Innovation, its covariance, Mahalanobis distance and Gaussian log-likelihood.

    Raises numpy.linalg.LinAlgError when S is not positive definite.
    """
    nu = z - H @ x
    if angle_index is not None:
        nu[angle_index] = _wrap(float(nu[angle_index]))
    S = H @ P @ H.T + R
    S = 0.5 * (S + S.T)
    L = np.linalg.cholesky(S)
    a = np.linalg.solve(L, nu)
    d2 = float(a @ a)
    logdet = 2.0 * math.fsum(map(math.log, L.diagonal().tolist()))
    ll = -0.5 * (d2 + logdet + len(z) * _LOG2PI)
    return Innovation(nu, S, d2, ll)


def kalman_update(
    x: FloatArray,
    P: FloatArray,
    z: FloatArray,
    R: FloatArray,
    H: FloatArray,
    angle_index: int | None = None,
    state_angle_index: int | None = 3,
    consider: tuple[int, ...] = (),
) -> tuple[FloatArray, FloatArray]:
    """EKF correction, eq. (5.4): K = PHᵀS⁻¹, x += Kν, P = (I − KH)P (Joseph form).

    Joseph form (I−KH)P(I−KH)ᵀ + KRKᵀ equals eq. (5.4)'s (I−KH)P for the
    optimal gain and stays symmetric positive definite in floating point.

    ``consider``: state indices treated as consider (Schmidt) states — their
    rows of K are zeroed, so their mean and variance are not corrected, while
    the Joseph form keeps every covariance, including their cross-covariances
    with the corrected states, exact for that suboptimal gain.
    """
    nu = z - H @ x
    if angle_index is not None:
        nu[angle_index] = _wrap(float(nu[angle_index]))
    HP = H @ P
    S = HP @ H.T + R
    S = 0.5 * (S + S.T)
    np.linalg.cholesky(S)  # S must be positive definite (raises LinAlgError), as in innovation()
    K = np.linalg.solve(S, HP).T
    if consider:
        K[list(consider), :] = 0.0
    x_new = x + K @ nu
    if state_angle_index is not None:
        x_new[state_angle_index] = _wrap(float(x_new[state_angle_index]))
    IKH = _eye(len(x)) - K @ H
    P_new = IKH @ P @ IKH.T + K @ R @ K.T
    return x_new, 0.5 * (P_new + P_new.T)


def ci_posterior_logdet(P: FloatArray, R: FloatArray, H: FloatArray, w: float) -> float:
    """log |(w P⁻¹ + (1−w) Hᵀ R⁻¹ H)⁻¹|, the objective of eq. (5.10).

    Computed in covariance form, |(I − K H) P/w| with K the gain of P/w and
    R/(1−w), which needs no inverse of a rank-deficient R.
    """
    Pw = P / w
    Rw = R / (1.0 - w)
    S = H @ Pw @ H.T + Rw
    K = np.linalg.solve(S, H @ Pw).T
    Pn = (np.eye(P.shape[0]) - K @ H) @ Pw
    sign, logdet = np.linalg.slogdet(0.5 * (Pn + Pn.T))
    return float(logdet) if sign > 0 else math.inf


def _ci_eigenvalues(P: FloatArray, R: FloatArray, H: FloatArray) -> FloatArray:
    """The n eigenvalues λ_k ≥ 0 of Lᵀ Hᵀ R⁻¹ H L (P = L Lᵀ), ascending.

    Computed as those of the m×m matrix C⁻¹ H P Hᵀ C⁻ᵀ (R = C Cᵀ), which has
    the same non-zero eigenvalues (AB and BA), plus n − m zeros. When R is
    not positive definite the n×n form of the original derivation is used.
    """
    n, m = P.shape[0], R.shape[0]
    try:
        C = np.linalg.cholesky(0.5 * (R + R.T))
    except np.linalg.LinAlgError:
        L = np.linalg.cholesky(0.5 * (P + P.T))
        HL = H @ L
        M = HL.T @ np.linalg.solve(R, HL)
        return np.clip(np.linalg.eigvalsh(0.5 * (M + M.T)), 0.0, None)
    A = np.linalg.solve(C, H @ P @ H.T)  # C⁻¹ H P Hᵀ
    M = np.linalg.solve(C, A.T)  # C⁻¹ (C⁻¹ H P Hᵀ)ᵀ = C⁻¹ H P Hᵀ C⁻ᵀ
    lam = np.clip(np.linalg.eigvalsh(0.5 * (M + M.T)), 0.0, None)
    if n > m:
        lam = np.concatenate([np.zeros(n - m), lam])
    return lam


def ci_weight(
    P: FloatArray, R: FloatArray, H: FloatArray, eps: float = 1e-4, tol: float = 1e-9
) -> float:
    """ω = argmin_{0≤ω≤1} |(ωP⁻¹ + (1−ω)HᵀR⁻¹H)⁻¹|, eq. (5.10), thesis §5.3.6.

    With P = L Lᵀ and λ_k the n eigenvalues of (HL)ᵀ R⁻¹ (HL) (n − m of them
    zero), the objective is log|P| + f(ω) with

        f(ω) = −Σ_k log(λ_k + ω(1−λ_k)),
        f′(ω) = −Σ_k (1−λ_k)/(λ_k + ω(1−λ_k)),
        f″(ω) = Σ_k ((1−λ_k)/(λ_k + ω(1−λ_k)))² ≥ 0

    (equal to :func:`ci_posterior_logdet`, checked in the tests): f is convex
    on (0, 1] (each term is minus the log of a positive affine function), so
    its minimum on [eps, 1−eps] is the end point where f′ does not change
    sign, or else the unique root of the increasing f′. That root is found by
    Newton's method on f′ safeguarded by bisection: the bracket [lo, hi] with
    f′(lo) < 0 < f′(hi) shrinks every step, and a Newton step leaving it, or
    one after a step that did not halve |f′|, is replaced by its midpoint, so
    it cannot diverge and converges quadratically near the root (3-6
    iterations; it stops when the step is below ``tol`` in ω). The end points
    are excluded because P/ω or R/(1−ω) diverge there.

    Edge cases: all λ_k = 0 (no information in the measurement) gives
    f′ < 0 everywhere, ω = 1 − eps; all λ_k = 1 makes f constant, any ω is
    optimal and 0.5 is returned.
    """
    lam = _ci_eigenvalues(P, R, H).tolist()  # n ≤ 8 numbers: plain floats are faster
    a = [1.0 - v for v in lam]  # f′(ω) = −Σ a/(λ + ω a)
    if not any(abs(v) > 1e-12 for v in a):
        return 0.5
    lo, hi = eps, 1.0 - eps
    pairs = list(zip(lam, a, strict=True))

    def d1(w: float) -> float:
        return -math.fsum(ak / (lk + w * ak) for lk, ak in pairs)

    g_lo = d1(lo)
    if g_lo >= 0.0:
        return lo
    g_hi = d1(hi)
    if g_hi <= 0.0:
        return hi
    # rtsafe (Numerical Recipes §9.4): Newton, bisection when the step leaves
    # the bracket or the previous step did not at least halve |f′|
    w = 0.5 * (lo + hi)
    dx_old = hi - lo
    for _ in range(100):
        q = [ak / (lk + w * ak) for lk, ak in pairs]
        g = -math.fsum(q)
        h = math.fsum(v * v for v in q)
        if g < 0.0:
            lo = w
        elif g > 0.0:
            hi = w
        else:
            return w
        w_new = w - g / h
        if not lo < w_new < hi or abs(2.0 * g) > abs(dx_old * h):
            w_new = 0.5 * (lo + hi)
        dx_old = w_new - w
        if abs(dx_old) < tol:
            return w_new
        w = w_new
    return w


def ci_update(
    x: FloatArray,
    P: FloatArray,
    z: FloatArray,
    R: FloatArray,
    H: FloatArray,
    angle_index: int | None = None,
    state_angle_index: int | None = 3,
) -> tuple[FloatArray, FloatArray, float]:
    """Covariance-intersection update, eq. (5.10), thesis §5.3.6.

    P ← P/ω, R ← R/(1−ω) with ω minimising the determinant of the fused
    covariance, then the Kalman correction. Consistent for any unknown cross
    correlation between the track and the equivalent measurement.

    Returns:
        (x, P, ω).
    """
    w = ci_weight(P, R, H)
    x_new, P_new = kalman_update(x, P / w, z, R / (1.0 - w), H, angle_index, state_angle_index)
    return x_new, P_new, w


def _ici_terms(S: FloatArray, R: FloatArray) -> list[float]:
    """Eigenvalues r_k of R in the coordinates where S = HPHᵀ is the identity (m numbers).

    With S = L Lᵀ, the r_k are those of L⁻¹ R L⁻ᵀ. In that basis S, R and
    Γ(ω) = ωS + (1−ω)R are all diagonal (S → I, R → diag r, Γ → diag(ω + (1−ω)r)).
    Raises numpy.linalg.LinAlgError when S is not positive definite.
    """
    L = np.linalg.cholesky(0.5 * (S + S.T))
    A = np.linalg.solve(L, R)
    M = np.linalg.solve(L, A.T)
    return np.linalg.eigvalsh(0.5 * (M + M.T)).tolist()


def ici_weight(
    P: FloatArray, R: FloatArray, H: FloatArray, eps: float = 0.0, tol: float = 1e-9
) -> float:
    """ω = argmin_{0≤ω≤1} log|P_ICI(ω)| of :func:`ici_update` (determinant, as eq. 5.10's CI).

    By the matrix determinant lemma, log|P_ICI| = log|P| − log|I + M S| with
    S = HPHᵀ and M = R⁻¹ − Γ⁻¹; in the basis of :func:`_ici_terms` (r_k the
    eigenvalues of R relative to S, D_k = ω + (1−ω) r_k)

        log|P_ICI(ω)| = log|P| − Σ_k log q_k,   q_k = 1 + 1/r_k − 1/D_k > 0,
        d/dω Σ log q_k = Σ_k (1 − r_k) / (D_k² q_k).

    Each q_k is concave in ω (−1/D_k of a positive affine D_k) and positive,
    so Σ log q_k is concave and its derivative decreasing: the optimum is an
    end point where the derivative does not change sign, or its unique root,
    found by bisection to ``tol``. Unlike CI's, the end points are admissible
    (Γ stays positive definite): ω = 0 keeps the track unchanged, ω = 1 takes
    the measurement's Hx-part (:func:`ici_update`); they are optimal whenever
    one side is the more certain in every direction (every r_k ≥ 1 or ≤ 1),
    where ICI, like CI, just keeps the better estimate.
    All r_k = 1 (equal covariances): the objective is constant, 0.5.
    """
    r = _ici_terms(H @ P @ H.T, R)
    if not any(abs(v - 1.0) > 1e-12 for v in r):
        return 0.5
    r = [max(v, 1e-300) for v in r]

    def d1(w: float) -> float:
        out = 0.0
        for rk in r:
            D = w + (1.0 - w) * rk
            q = 1.0 + 1.0 / rk - 1.0 / D
            out += (1.0 - rk) / (D * D * q)
        return out

    lo, hi = eps, 1.0 - eps
    if d1(lo) <= 0.0:
        return lo
    if d1(hi) >= 0.0:
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if d1(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def ici_update(
    x: FloatArray,
    P: FloatArray,
    z: FloatArray,
    R: FloatArray,
    H: FloatArray,
    angle_index: int | None = None,
    state_angle_index: int | None = 3,
    w: float | None = None,
) -> tuple[FloatArray, FloatArray, float]:
    """Inverse covariance intersection (ICI) of a track and an equivalent measurement.

    Noack, Sijs, Reinhardt, Hanebeck, "Decentralized data fusion with inverse
    covariance intersection", Automatica 79 (2017): two estimates (x_a, P_a),
    (x_b, P_b) whose correlation is unknown are fused as

        P⁻¹ = P_a⁻¹ + P_b⁻¹ − Γ⁻¹,   Γ = ω P_a + (1−ω) P_b,
        x = K x_a + L x_b,  K = P (P_a⁻¹ − ω Γ⁻¹),  L = P (P_b⁻¹ − (1−ω) Γ⁻¹).

    Here in the measurement form of eq. (5.10) (our derivation): the track
    (x, P) of n states and an equivalent measurement z = Hx + v, cov v = R
    (m ≤ n rows), the unknown common information a matrix C (m×m) about Hx::

        P_ICI⁻¹ = P⁻¹ + Hᵀ (R⁻¹ − Γ⁻¹) H,   Γ = ω HPHᵀ + (1−ω) R,
        x_ICI = x + P_ICI Hᵀ (R⁻¹ − (1−ω) Γ⁻¹) ν,   ν = z − Hx,

    which is the formula above for H = I, x_a = x, x_b = z. Computed in
    covariance form without P⁻¹ (Woodbury, M = R⁻¹ − Γ⁻¹, S = HPHᵀ):
    P_ICI = P − PHᵀ (I + M S)⁻¹ M HP.

    When it is conservative (the assumption): the two informations share an
    unknown common part and are otherwise independent, P⁻¹ = A + HᵀCH,
    R⁻¹ = B + C with A, B, C ⪰ 0 and the common part's errors identical in
    both (cross-covariance P Hᵀ C R). Then C ⪯ R⁻¹ and HᵀCH ⪯ P⁻¹, i.e.
    C ⪯ (HPHᵀ)⁻¹, so C⁻¹ ⪰ Γ for every ω ∈ [0, 1] and P_ICI ⪰ the true
    error covariance (the tests check it for random admissible C). Every
    ω is conservative; it minimises log|P_ICI| (:func:`ici_weight`).
    ICI is never less informative than CI: P_ICI(ω) ⪯ P_CI(1−ω)
    (operator convexity, Γ⁻¹ ⪯ ω S⁻¹ + (1−ω) R⁻¹). At ω → 0, P_ICI → P
    (the measurement is discarded); at ω → 1, the Hx-part of the track is
    replaced by the measurement — CI's two end points, with ω ↔ 1−ω.

    In the thesis' relative frames this structure holds for what the lists
    carry over and over: the relative measurements a robot took that reach a
    peer directly and again through relays, and a receiver's own earlier
    list echoed back inside the sender's tracks (double counting of the same
    information, the case CI exists for). It does not hold exactly for
    errors that are common without being information: the process noise of
    the tracked robot's motion, predicted independently by both fusers
    (eq. 5.5), and the linearisation of the frame compositions (⊕, ⊖ of
    eq. 5.8) that maps the common part through different Jacobians. There
    ICI may be optimistic where CI is not; the Monte Carlo tests of the
    thesis studies measure it (``test_fuser_ici.py``).

    Falls back to :func:`ci_update` when R or HPHᵀ is not positive definite.

    Returns:
        (x, P, ω).
    """
    S = H @ P @ H.T
    try:
        np.linalg.cholesky(0.5 * (R + R.T))
        if w is None:
            w = ici_weight(P, R, H)
        Ri = np.linalg.inv(R)
        Gi = np.linalg.inv(w * S + (1.0 - w) * R)
    except np.linalg.LinAlgError:
        return ci_update(x, P, z, R, H, angle_index, state_angle_index)
    M = Ri - Gi
    HP = H @ P
    m = len(z)
    P_new = P - HP.T @ np.linalg.solve(_eye(m) + M @ S, M @ HP)
    P_new = 0.5 * (P_new + P_new.T)
    nu = z - H @ x
    if angle_index is not None:
        nu[angle_index] = _wrap(float(nu[angle_index]))
    x_new = x + P_new @ (H.T @ ((Ri - (1.0 - w) * Gi) @ nu))
    if state_angle_index is not None:
        x_new[state_angle_index] = _wrap(float(x_new[state_angle_index]))
    return x_new, P_new, w


def ci_update_partial(
    x: FloatArray,
    P: FloatArray,
    z: FloatArray,
    R: FloatArray,
    H: FloatArray,
    angle_index: int | None = None,
    state_angle_index: int | None = 3,
) -> tuple[FloatArray, FloatArray, float]:
    """Covariance intersection on the observed states only; the others as consider states.

    Our variant of eq. (5.10) for equivalent measurements that observe a
    subset o of the states (the columns of H that are not zero, e.g. the
    velocity rows of the navigation fusion, H = [0 I_4]). Plain CI scales the
    whole P by 1/ω, so every fusion of such a measurement multiplies the
    variance of the states it does not observe (heading, position) by 1/ω
    (≈ 1.8 per list on MRCLAM, where a converged heading was lost within
    seconds of the last sighting while the 1 Hz velocity lists kept arriving).
    Here

    1. ω minimises |P_oo'| of the observed block alone (eq. 5.10 on the m×m
       marginal), and the observed block is CI-updated with it (P_oo/ω,
       R/(1−ω));
    2. the unobserved states u are Schmidt (consider) states: their rows of
       the gain are zero, so their mean and covariance P_uu are unchanged,
       and the Joseph form gives the cross-covariance P_uo(I − K_o)ᵀ.

    The scaled prior (P with P_oo/ω) is ≥ P, so the result is positive
    definite. Not using the velocity list to correct pose rows through the
    track's cross-covariance is deliberate: that correlation comes from the
    constant-velocity model, and conditioning on it (tried) made MRCLAM
    tracks overconfident (configuration (a), 900 s: mean 3-D NEES 12.5
    against 6.5 with this form). Full-rank H is plain :func:`ci_update`.

    Returns:
        (x, P, ω).
    """
    n = P.shape[0]
    o = np.flatnonzero(np.any(H != 0.0, axis=0))
    if o.size == n:
        return ci_update(x, P, z, R, H, angle_index, state_angle_index)
    u = tuple(int(k) for k in np.setdiff1d(np.arange(n), o))
    Poo = P[np.ix_(o, o)]
    w = ci_weight(Poo, R, H[:, o])
    Ps = P.copy()
    Ps[np.ix_(o, o)] = Poo / w
    x_new, P_new = kalman_update(
        x, Ps, z, R / (1.0 - w), H, angle_index, state_angle_index, consider=u
    )
    return x_new, P_new, w


def sd_decorrelate(
    z: FloatArray,
    R: FloatArray,
    x_c: FloatArray,
    P_c: FloatArray,
    angle_index: int | None = None,
) -> tuple[FloatArray, FloatArray] | None:
    """State de-correlation of an equivalent measurement, eq. (5.9), thesis §5.3.6.

    Removes the common information (x_c, P_c) — the previous equivalent
    measurement from the same source, predicted to now — in information form::

        R_d⁻¹ = R⁻¹ − P_c⁻¹,   R_d⁻¹ z_d = R⁻¹ z − P_c⁻¹ x_c

    (eq. 5.9 as printed has misplaced inverses; this is the additive
    information-form identity it states in words). Returns None when the new
    information R_d⁻¹ is not positive definite (nothing new to fuse).
    """
    try:
        Ri = np.linalg.inv(R)
        Pci = np.linalg.inv(P_c)
    except np.linalg.LinAlgError:
        return None
    Id = Ri - Pci
    Id = 0.5 * (Id + Id.T)
    ev = np.linalg.eigvalsh(Id)
    if ev.min() <= 1e-9 * max(1.0, ev.max()):
        return None
    d = x_c.copy()
    if angle_index is not None:
        # express x_c on the same branch of the heading as z
        d[angle_index] = z[angle_index] - wrap_angle(z[angle_index] - x_c[angle_index])
    R_d = np.linalg.inv(Id)
    z_d = R_d @ (Ri @ z - Pci @ d)
    return z_d, 0.5 * (R_d + R_d.T)
