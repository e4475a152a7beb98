"""Noise figures of the self-localization filters estimated from data (no tuning to results).

Every figure is a statistic of a calibration record (odometry, sightings and a
reference trajectory, e.g. MRCLAM's Vicon), computed the same way on any
record; none is chosen by looking at the filter's final error.

* :func:`odometry_latency` — the delay τ [s] between an odometry sample and
  the motion it describes (MRCLAM logs *commanded* velocities; the robot
  follows about 0.2 s later), the τ minimising the spread of the odometry's
  heading-change error against the reference over short windows.
* :func:`odometry_psd` — spectral densities (q_v [m²/s], q_ω [rad²/s]) of
  the odometry error: the variance of the integrated error over a window T
  divided by T (the window is the time scale the filter has to bridge, the
  typical gap between landmark sightings). Samples beyond 5 robust σ are
  left out, as in the residual statistics of relloc_sim.mrclam.
* :func:`odometry_noise_model` — the same errors with a variance that grows
  with the motion (Thrun et al., Probabilistic Robotics §5.4):
  E[e²] = q₀ T + α ∫|u| dt per window, a robust non-negative least-squares
  fit; the filters then use the PSD q₀ + α|u| (``SelfLocParams.psd``).
* :func:`range_bearing_bias` — the camera's range error that depends on
  where the target is in the image: (r_meas − r)/r = c₀ + c₁ α + c₂ α², a
  robust least-squares fit over the measured bearing α. On MRCLAM 6 a target
  at the edge of the field of view (|α| ≈ 0.5 rad) reads 8-10 % short, one in
  the centre 3-4 % long (c₂ ≈ −0.46, c₀ ≈ 0.033, the same on either half and
  for every robot): the largest part of the "correlated" range error (the
  relative range error's spread 4.4 % → 1.5 % once it is removed). The
  filters divide it out of every measured range (``SelfLocParams.range_bias``,
  :func:`correct_range`); the other figures are fitted to corrected ranges.
* :func:`range_noise_model` — σ_r(r)² = σ₀² + (k r)², a least-squares fit of
  the variance of range residuals binned by true range.
* :func:`ar1_inflation` — errors that are correlated from one sighting to the
  next (lag-1 correlation ρ) carry less information than white errors; the
  white noise with the same information in a long average has variance
  σ²(1 + ρ)/(1 − ρ) (the AR(1) long-run variance). The factor is applied to
  the variances the filters use.
* :func:`frame_correlation` — sightings of *different* landmarks taken in
  one camera frame share part of their error (on MRCLAM 6: bearing
  correlation 0.77-0.78, relative range 0.46-0.49, 1.8-1.9 sightings per
  frame); filters fusing them one by one count that common part n times.
  :func:`frame_inflation` gives the variance factor 1 + (n̄ − 1) ρ_c with
  which n̄ sightings of one frame carry the information of their joint
  (equicorrelated) covariance; it multiplies the AR(1) factor (separable
  correlation in time and across the frame).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import wrap_angle

FloatArray = NDArray[np.float64]

MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class OdometryRecord:
    """One robot's odometry and reference trajectory.

    Attributes:
        odom_t (N,) [s], odom_v (N,) [m/s], odom_w (N,) [rad/s]: odometry samples.
        ref_t (M,) [s], ref_xy (M, 2) [m], ref_theta (M,) [rad]: reference poses.
    """

    odom_t: FloatArray
    odom_v: FloatArray
    odom_w: FloatArray
    ref_t: FloatArray
    ref_xy: FloatArray
    ref_theta: FloatArray


def _inliers(e: FloatArray, k: float = 5.0) -> FloatArray:
    med = float(np.median(e))
    s = MAD_TO_SIGMA * float(np.median(np.abs(e - med)))
    return e[np.abs(e - med) <= k * max(s, 1e-12)]


def odometry_errors(
    rec: OdometryRecord, window: float, latency: float = 0.0, max_gap: float = 0.2
) -> tuple[FloatArray, FloatArray]:
    """Errors of the odometry integrated over consecutive windows against the reference.

    The odometry is integrated with the zero-order hold the filters use and
    shifted by ``latency`` (a sample at t applies from t + latency).

    Returns:
        (e_s (K,) [m] forward-distance errors, e_θ (K,) [rad] heading-change errors).
    """
    t0 = max(rec.ref_t[0], rec.odom_t[0] + latency) + 1.0
    t1 = min(rec.ref_t[-1], rec.odom_t[-1] + latency) - 1.0
    if t1 - t0 < 3.0 * window:
        return np.zeros(0), np.zeros(0)
    tt = np.arange(t0, t1, window)
    th_u = np.unwrap(rec.ref_theta)
    # reference path length along the heading, summed over the reference's own
    # samples (a chord over a whole window would cut the corners of turns)
    th_mid = 0.5 * (th_u[1:] + th_u[:-1])
    inc = np.diff(rec.ref_xy[:, 0]) * np.cos(th_mid) + np.diff(rec.ref_xy[:, 1]) * np.sin(th_mid)
    s_ref = np.concatenate([[0.0], np.cumsum(inc)])
    gap = np.concatenate([[0.0], np.cumsum(np.diff(rec.ref_t) > max_gap)])
    ds = np.diff(np.interp(tt, rec.ref_t, s_ref))
    dth = np.diff(np.interp(tt, rec.ref_t, th_u))
    n_gap = np.diff(np.interp(tt, rec.ref_t, gap))
    dt_o = np.diff(rec.odom_t)
    s_cum = np.concatenate([[0.0], np.cumsum(rec.odom_v[:-1] * dt_o)])
    w_cum = np.concatenate([[0.0], np.cumsum(rec.odom_w[:-1] * dt_o)])
    ds_o = np.diff(np.interp(tt - latency, rec.odom_t, s_cum))
    dth_o = np.diff(np.interp(tt - latency, rec.odom_t, w_cum))
    good = n_gap < 0.5
    return (ds_o - ds)[good], np.asarray(wrap_angle(dth_o - dth))[good]


def odometry_latency(
    records: Sequence[OdometryRecord],
    candidates: Sequence[float] = tuple(np.round(np.arange(0.0, 0.51, 0.05), 3)),
    window: float = 0.5,
) -> float:
    """τ [s] in ``candidates`` minimising the pooled heading-change error variance."""
    best, best_cost = 0.0, np.inf
    for tau in candidates:
        e = [_inliers(odometry_errors(r, window, tau)[1]) for r in records]
        e = [a for a in e if a.size]
        if not e:
            continue
        cost = float(np.var(np.concatenate(e)))
        if cost < best_cost:
            best, best_cost = float(tau), cost
    return best


def odometry_psd(
    records: Sequence[OdometryRecord], window: float = 5.0, latency: float = 0.0
) -> tuple[float, float]:
    """(q_v [m²/s], q_ω [rad²/s]): pooled inlier variance of the window errors / window."""
    es, eth = [], []
    for r in records:
        a, b = odometry_errors(r, window, latency)
        if a.size:
            es.append(_inliers(a))
            eth.append(_inliers(b))
    if not es:
        raise ValueError("no odometry overlapping the reference")
    return float(np.var(np.concatenate(es)) / window), float(np.var(np.concatenate(eth)) / window)


@dataclass(frozen=True)
class OdometryNoise:
    """Motion-dependent odometry noise: PSD q₀ + α |u| of each input.

    Attributes:
        q_v0 [m²/s], q_v_per_m α_v [m²/m]: forward velocity (|u| = |v|);
        q_omega0 [rad²/s], q_omega_per_rad α_ω [rad²/rad]: yaw rate (|u| = |ω|).
    """

    q_v0: float
    q_v_per_m: float
    q_omega0: float
    q_omega_per_rad: float


def _motion_in_windows(
    rec: OdometryRecord, window: float, latency: float, max_gap: float = 0.2
) -> tuple[FloatArray, FloatArray]:
    """(∫|v| dt (K,) [m], ∫|ω| dt (K,) [rad]) of the odometry over the windows of
    :func:`odometry_errors` (same grid, same gap mask)."""
    t0 = max(rec.ref_t[0], rec.odom_t[0] + latency) + 1.0
    t1 = min(rec.ref_t[-1], rec.odom_t[-1] + latency) - 1.0
    if t1 - t0 < 3.0 * window:
        return np.zeros(0), np.zeros(0)
    tt = np.arange(t0, t1, window)
    gap = np.concatenate([[0.0], np.cumsum(np.diff(rec.ref_t) > max_gap)])
    good = np.diff(np.interp(tt, rec.ref_t, gap)) < 0.5
    dt_o = np.diff(rec.odom_t)
    out = []
    for u in (rec.odom_v, rec.odom_w):
        cum = np.concatenate([[0.0], np.cumsum(np.abs(u[:-1]) * dt_o)])
        out.append(np.diff(np.interp(tt - latency, rec.odom_t, cum))[good])
    return out[0], out[1]


def _fit_growth(e: FloatArray, m: FloatArray, window: float, k: float = 5.0) -> tuple[float, float]:
    """(q₀, α) ≥ 0 of E[e²] = q₀ T + α m, NNLS; samples beyond k σ of their own
    predicted σ are left out (three passes), like the 5 σ cut of the other figures.
    The predicted variance is floored at a tenth of the median e² (a fit with
    q₀ = 0 would otherwise cut every window without motion)."""
    from scipy.optimize import nnls

    M = np.column_stack([np.full(e.size, window), m])
    keep = np.ones(e.size, dtype=bool)
    coef = np.zeros(2)
    floor = max(0.1 * float(np.median(e * e)), 1e-12)
    for _ in range(3):
        coef, _ = nnls(M[keep], (e * e)[keep])
        pred = M @ coef
        keep = np.abs(e) <= k * np.sqrt(np.maximum(pred, floor))
    return float(coef[0]), float(coef[1])


def odometry_noise_model(
    records: Sequence[OdometryRecord], window: float = 5.0, latency: float = 0.0
) -> OdometryNoise:
    """Motion-dependent odometry noise fitted to the window errors of all records.

    On MRCLAM 6 (either half, 1-5 s windows) the yaw-rate figure is stable:
    q_ω0 ≈ 1.5-3.5e-4 rad²/s, α_ω ≈ 0.0065-0.0071 rad²/rad.
    """
    es, eth, ms, mth = [], [], [], []
    for r in records:
        a, b = odometry_errors(r, window, latency)
        c, d = _motion_in_windows(r, window, latency)
        if a.size and a.size == c.size:
            es.append(a)
            eth.append(b)
            ms.append(c)
            mth.append(d)
    if not es:
        raise ValueError("no odometry overlapping the reference")
    qv0, av = _fit_growth(np.concatenate(es), np.concatenate(ms), window)
    qw0, aw = _fit_growth(np.concatenate(eth), np.concatenate(mth), window)
    return OdometryNoise(qv0, av, qw0, aw)


def range_bearing_bias(
    range_true: FloatArray, range_meas: FloatArray, bearing: FloatArray, k: float = 5.0
) -> tuple[float, float, float]:
    """(c₀, c₁ [1/rad], c₂ [1/rad²]) of (r_meas − r_true)/r_true = c₀ + c₁ α + c₂ α².

    α is the *measured* bearing (what a filter has). Least squares, three
    passes leaving out residuals beyond ``k`` robust σ (misreads, occlusions).
    """
    r = np.asarray(range_true, float)
    e = (np.asarray(range_meas, float) - r) / r
    a = np.asarray(bearing, float)
    X = np.column_stack([np.ones(a.size), a, a * a])
    keep = np.isfinite(e) & np.isfinite(a)
    if int(keep.sum()) < 10:
        return 0.0, 0.0, 0.0
    coef = np.zeros(3)
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(X[keep], e[keep], rcond=None)
        res = e - X @ coef
        med = float(np.median(res[keep]))
        s = MAD_TO_SIGMA * float(np.median(np.abs(res[keep] - med)))
        keep = np.isfinite(res) & (np.abs(res - med) <= k * max(s, 1e-12))
    return float(coef[0]), float(coef[1]), float(coef[2])


def correct_range(
    r: float | FloatArray, bearing: float | FloatArray, bias: Sequence[float]
) -> float | FloatArray:
    """Measured range r [m] at measured bearing α [rad] divided by 1 + c₀ + c₁ α + c₂ α²."""
    c0, c1, c2 = bias
    return r / (1.0 + c0 + c1 * bearing + c2 * bearing * bearing)


def range_noise_model(
    range_true: FloatArray, range_res: FloatArray, bin_width: float = 1.0, min_count: int = 20
) -> tuple[float, float]:
    """(σ₀ [m], k [m/m]) of σ_r(r)² = σ₀² + (k r)² fitted to binned residual variances.

    Residuals are those of inlier sightings (outliers removed by the caller).
    Non-negative least squares on (1, r²) over bins weighted by their counts.
    """
    r = np.asarray(range_true, float)
    e = np.asarray(range_res, float)
    edges = np.arange(0.0, float(r.max()) + bin_width, bin_width)
    rows, rhs, wts = [], [], []
    for lo, hi in itertools.pairwise(edges):
        m = (r >= lo) & (r < hi)
        if int(m.sum()) < min_count:
            continue
        rm = float(np.mean(r[m]))
        rows.append([1.0, rm * rm])
        rhs.append(float(np.var(e[m])))
        wts.append(float(np.sqrt(m.sum())))
    if len(rows) < 2:
        s = float(np.std(e))
        return s, 0.0
    from scipy.optimize import nnls

    A = np.array(rows) * np.array(wts)[:, None]
    b = np.array(rhs) * np.array(wts)
    coef, _ = nnls(A, b)
    return float(np.sqrt(max(coef[0], 1e-8))), float(np.sqrt(coef[1]))


def lag1_correlation(
    t: FloatArray, stream: FloatArray, e: FloatArray, max_lag: float = 1.0
) -> float:
    """Lag-1 correlation of successive errors ``e`` of the same ``stream`` ≤ max_lag [s] apart.

    Args:
        t: (M,) [s] times, sorted; stream: (M,) int key (e.g. observer·100 + target);
        e: (M,) errors (e.g. relative range errors or bearing errors).
    """
    a, b = [], []
    for key in np.unique(stream):
        m = stream == key
        tk, ek = t[m], e[m]
        c = np.diff(tk) <= max_lag
        a.append(ek[:-1][c])
        b.append(ek[1:][c])
    x, y = np.concatenate(a), np.concatenate(b)
    if x.size < 10:
        return 0.0
    return float(np.corrcoef(x, y)[0, 1])


def ar1_inflation(rho: float, max_factor: float = 100.0) -> float:
    """Variance factor (1 + ρ)/(1 − ρ) of an AR(1) error with lag-1 correlation ρ (≥ 1)."""
    rho = float(np.clip(rho, 0.0, 0.999))
    return float(min((1.0 + rho) / (1.0 - rho), max_factor))


def frame_correlation(
    t: FloatArray,
    observer: FloatArray,
    target: FloatArray,
    e: FloatArray,
    window: float = 0.05,
) -> tuple[float, float]:
    """(ρ_c, n̄): error correlation of one observer's sightings of different targets
    within ``window`` [s] (one camera frame), and the mean sightings per frame.

    Args:
        t: (M,) [s] times, sorted; observer, target: (M,) ids; e: (M,) errors.
    """
    a, b, sizes = [], [], []
    for o in np.unique(observer):
        m = np.flatnonzero(observer == o)
        tk, gk, ek = t[m], target[m], e[m]
        if tk.size == 0:
            continue
        new_frame = np.concatenate([[True], np.diff(tk) > window])
        sizes.append(np.diff(np.flatnonzero(np.concatenate([new_frame, [True]]))))
        c = (~new_frame[1:]) & (gk[1:] != gk[:-1])
        a.append(ek[:-1][c])
        b.append(ek[1:][c])
    n_bar = float(np.mean(np.concatenate(sizes))) if sizes else 1.0
    x = np.concatenate(a) if a else np.zeros(0)
    y = np.concatenate(b) if b else np.zeros(0)
    if x.size < 10:
        return 0.0, n_bar
    return float(np.corrcoef(x, y)[0, 1]), n_bar


def frame_inflation(rho_c: float, n_bar: float) -> float:
    """Variance factor 1 + (n̄ − 1) ρ_c (≥ 1) of sightings sharing a frame (ρ_c in [0, 1])."""
    return float(1.0 + max(n_bar - 1.0, 0.0) * float(np.clip(rho_c, 0.0, 1.0)))
