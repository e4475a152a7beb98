"""Accuracy and consistency metrics of relative pose estimates.

Errors are ``e = ĝ − g`` per component of the pose (x, y, z, θ) in the observer's
frame {L*}, the heading error wrapped to (−π, π] (``relloc_filters.geometry.
pose_difference``'s Euclidean difference). The thesis reports RMSE with the mean
3σ bound per component (Table 5.1, §5.4.3) and error plots with ±3σ bands
(Fig. 5.4-5.10, 6.9, 6.11); consistency is judged with the normalized estimation
error squared (Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to
Tracking and Navigation*, 2001, §5.4.2):

    ε_k = e_kᵀ P_k⁻¹ e_k ~ χ²(n)                         (NEES, n = number of states)
    ε̄_k = (1/N) Σ_runs ε_k,   N ε̄_k ~ χ²(N n)            (ANEES over N Monte Carlo runs)

with the two-sided (1 − α) interval of ε̄_k being
[χ²_{N n}(α/2) / N, χ²_{N n}(1 − α/2) / N].
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from relloc_filters.geometry import wrap_angle
from relloc_sim.eval.series import POSE_STATES, EstimateSeries, TrackSeries, TruthSeries

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ErrorSeries:
    """Estimation errors of one ordered pair at the estimate times with valid truth.

    Attributes:
        observer, target: robot ids.
        t: (K,) [s].
        e: (K, 4) errors ĝ − g over (x, y, z, θ) [m, m, m, rad]; θ wrapped.
        P: (K, 4, 4) the estimator's covariance at those times.
    """

    observer: int
    target: int
    t: FloatArray
    e: FloatArray
    P: FloatArray

    def __len__(self) -> int:
        return int(self.t.size)

    def window(self, t_from: float | None = None, t_to: float | None = None) -> ErrorSeries:
        """The samples with ``t_from <= t <= t_to``."""
        m = np.ones(self.t.size, dtype=bool)
        if t_from is not None:
            m &= self.t >= t_from
        if t_to is not None:
            m &= self.t <= t_to
        return ErrorSeries(self.observer, self.target, self.t[m], self.e[m], self.P[m])

    def sigma(self) -> FloatArray:
        """(K, 4) standard deviations from ``P`` [m, rad]."""
        return np.sqrt(np.maximum(np.diagonal(self.P, axis1=1, axis2=2), 0.0))


def errors(est: EstimateSeries, truth: TruthSeries, max_gap: float = 0.5) -> ErrorSeries:
    """Errors of ``est`` against ``truth`` interpolated at the estimate times.

    Estimates without truth within ``max_gap`` [s] are left out.
    """
    if (est.observer, est.target) != (truth.observer, truth.target):
        raise ValueError(
            f'pair mismatch: estimate {est.observer}->{est.target}, '
            f'truth {truth.observer}->{truth.target}'
        )
    p, th, ok = truth.at(est.t, max_gap)
    e = np.column_stack([est.p - p, wrap_angle(est.theta - th)])
    return ErrorSeries(est.observer, est.target, est.t[ok], e[ok], est.P[ok])


def estimated_states(P: FloatArray, states: Sequence[str] | None = None) -> list[int]:
    """Indices (into x, y, z, θ) used for NEES.

    Default: every state whose variance is > 0 in all samples, so that a planar
    estimator leaving z at variance 0 ("not estimated") is scored on (x, y, θ).
    """
    if states is not None:
        return [POSE_STATES.index(s) for s in states]
    if P.shape[0] == 0:
        return list(range(4))
    var = np.diagonal(P, axis1=1, axis2=2)
    return [k for k in range(4) if np.all(var[:, k] > 0.0)]


def nees(err: ErrorSeries, states: Sequence[str] | None = None) -> tuple[FloatArray, int]:
    """NEES ε_k = e_kᵀ P_k⁻¹ e_k over the chosen states.

    Returns:
        (K,) NEES values and the number of states n (their χ² degrees of freedom).
    """
    idx = estimated_states(err.P, states)
    if not idx or len(err) == 0:
        return np.zeros(len(err)), len(idx)
    e = err.e[:, idx]
    P = err.P[:, idx][:, :, idx]
    x = np.linalg.solve(P, e[:, :, None])[:, :, 0]
    return np.einsum('ki,ki->k', e, x), len(idx)


def chi2_interval(dof: int, n_runs: int | FloatArray = 1, alpha: float = 0.05) -> tuple[Any, Any]:
    """Two-sided (1 − α) interval of the average of ``n_runs`` independent χ²(dof) values.

    For NEES (n_runs = 1) this is [χ²_dof(α/2), χ²_dof(1 − α/2)]; for ANEES over N
    runs, [χ²_{N·dof}(α/2) / N, χ²_{N·dof}(1 − α/2) / N] (Bar-Shalom et al. 2001,
    eq. 5.4.2-6). ``n_runs`` may be an array (per-time run counts).
    """
    n = np.asarray(n_runs, dtype=np.float64)
    lo = chi2.ppf(alpha / 2.0, n * dof) / n
    hi = chi2.ppf(1.0 - alpha / 2.0, n * dof) / n
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


@dataclass(frozen=True)
class AccuracyStats:
    """RMSE and mean 3σ per component (thesis Table 5.1) of one pair.

    Units: m for x, y, z, position (‖p‖) and planar (‖(x, y)‖); rad for θ.
    """

    n: int
    rmse_x: float
    rmse_y: float
    rmse_z: float
    rmse_theta: float
    rmse_position: float
    rmse_planar: float
    mean_abs_theta: float
    max_position_error: float
    three_sigma_x: float
    three_sigma_y: float
    three_sigma_z: float
    three_sigma_theta: float


def accuracy(err: ErrorSeries) -> AccuracyStats:
    """RMSE of every component and the mean 3σ bound over the samples of ``err``."""
    if len(err) == 0:
        nan = float('nan')
        return AccuracyStats(0, *([nan] * 12))
    e = err.e
    r = np.sqrt(np.mean(e**2, axis=0))
    s3 = 3.0 * np.mean(err.sigma(), axis=0)
    pos = np.linalg.norm(e[:, :3], axis=1)
    return AccuracyStats(
        n=len(err),
        rmse_x=float(r[0]),
        rmse_y=float(r[1]),
        rmse_z=float(r[2]),
        rmse_theta=float(r[3]),
        rmse_position=float(np.sqrt(np.mean(pos**2))),
        rmse_planar=float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))),
        mean_abs_theta=float(np.mean(np.abs(e[:, 3]))),
        max_position_error=float(np.max(pos)),
        three_sigma_x=float(s3[0]),
        three_sigma_y=float(s3[1]),
        three_sigma_z=float(s3[2]),
        three_sigma_theta=float(s3[3]),
    )


def convergence_time(
    err: ErrorSeries,
    pos_tol: float = 0.2,
    heading_tol: float = float(np.deg2rad(10.0)),
    t_start: float | None = None,
    window: float = 1.0,
) -> float:
    """Time [s] from ``t_start`` until the position and heading errors stay within tolerance.

    With r_k the RMS of ‖e_p‖ (and of e_θ) over the samples in [t_k, t_k + ``window``],
    the estimate has converged at the first sample k after which every r_j ≤ ``pos_tol``
    [m] (and ≤ ``heading_tol`` [rad]) up to the end of the series. The window keeps
    single noise spikes of a converged estimator from postponing convergence;
    ``window = 0`` judges every sample on its own. ``t_start`` defaults to the first
    sample time. NaN if the end of the series is outside tolerance or it is empty.
    """
    n = len(err)
    if n == 0:
        return float('nan')
    sq_p = np.sum(err.e[:, :3] ** 2, axis=1)
    sq_h = err.e[:, 3] ** 2
    end = np.maximum(np.searchsorted(err.t, err.t + window, side='right'), np.arange(n) + 1)
    count = end - np.arange(n)
    cs_p = np.concatenate([[0.0], np.cumsum(sq_p)])
    cs_h = np.concatenate([[0.0], np.cumsum(sq_h)])
    r_p = np.sqrt((cs_p[end] - cs_p[:-1]) / count)
    r_h = np.sqrt((cs_h[end] - cs_h[:-1]) / count)
    ok = (r_p <= pos_tol) & (r_h <= heading_tol)
    if not ok[-1]:
        return float('nan')
    bad = np.flatnonzero(~ok)
    k = 0 if bad.size == 0 else int(bad[-1]) + 1
    t0 = err.t[0] if t_start is None else t_start
    return float(err.t[k] - t0)


@dataclass(frozen=True)
class Consistency:
    """NEES / ANEES of one pair over one or more runs.

    Attributes:
        dof: number of states scored (n).
        n_runs: number of runs N.
        t: (K,) common time grid [s] (the first run's error times).
        anees_t: (K,) ε̄_k, the average NEES over the runs that have sample k.
        runs_t: (K,) number of runs contributing to each k.
        lo_t, hi_t: (K,) two-sided χ² bounds of ε̄_k for ``runs_t`` runs.
        fraction_inside: share of k with lo_t ≤ ε̄_k ≤ hi_t (≈ 1 − α if consistent).
        anees: time average of ε̄_k.
        anees_lo, anees_hi: χ² interval for an average of N runs (applied to the time
            average this is conservative: time averaging only narrows the spread).
        alpha: significance level.
    """

    dof: int
    n_runs: int
    t: FloatArray
    anees_t: FloatArray
    runs_t: FloatArray
    lo_t: FloatArray
    hi_t: FloatArray
    fraction_inside: float
    anees: float
    anees_lo: float
    anees_hi: float
    alpha: float

    @property
    def consistent(self) -> bool:
        """ANEES inside its two-sided bounds."""
        return bool(self.anees_lo <= self.anees <= self.anees_hi)

    def summary(self) -> dict[str, Any]:
        return {
            'dof': self.dof,
            'n_runs': self.n_runs,
            'anees': self.anees,
            'anees_bounds': [self.anees_lo, self.anees_hi],
            'consistent': self.consistent if self.dof else None,  # None: no covariance given
            'fraction_inside': self.fraction_inside,
            'alpha': self.alpha,
        }


def consistency(
    runs: Sequence[ErrorSeries],
    states: Sequence[str] | None = None,
    alpha: float = 0.05,
    time_tol: float | None = None,
) -> Consistency:
    """ANEES of one pair over Monte Carlo runs (or NEES of a single run).

    Samples of the other runs are matched to the first run's times by nearest time
    within ``time_tol`` [s] (default: half the first run's median sample spacing).
    The state set is chosen once from all runs (see :func:`estimated_states`).
    """
    if not runs:
        raise ValueError('no runs')
    P_all = np.concatenate([r.P for r in runs]) if any(len(r) for r in runs) else runs[0].P
    idx = estimated_states(P_all, states)
    names = [POSE_STATES[k] for k in idx]
    ref = runs[0].t
    if time_tol is None:
        time_tol = 0.5 * float(np.median(np.diff(ref))) if ref.size > 1 else 1e-6
    grid = np.full((len(runs), ref.size), np.nan)
    for j, r in enumerate(runs):
        if len(r) == 0 or ref.size == 0:
            continue
        eps, _ = nees(r, names)
        i = np.clip(np.searchsorted(r.t, ref), 1, max(r.t.size - 1, 1))
        i0 = np.clip(i - 1, 0, r.t.size - 1)
        i1 = np.clip(i, 0, r.t.size - 1)
        pick = np.where(np.abs(r.t[i0] - ref) <= np.abs(r.t[i1] - ref), i0, i1)
        close = np.abs(r.t[pick] - ref) <= time_tol
        grid[j, close] = eps[pick[close]]
    runs_t = np.sum(np.isfinite(grid), axis=0).astype(np.float64)
    have = runs_t > 0
    anees_t = np.full(ref.size, np.nan)
    anees_t[have] = np.nanmean(grid[:, have], axis=0)
    dof = len(idx)
    lo_t = np.full(ref.size, np.nan)
    hi_t = np.full(ref.size, np.nan)
    if dof and have.any():
        lo_t[have], hi_t[have] = chi2_interval(dof, runs_t[have], alpha)
    inside = (anees_t >= lo_t) & (anees_t <= hi_t)
    n_runs = len(runs)
    lo, hi = chi2_interval(dof, n_runs, alpha) if dof else (float('nan'), float('nan'))
    return Consistency(
        dof=dof,
        n_runs=n_runs,
        t=ref,
        anees_t=anees_t,
        runs_t=runs_t,
        lo_t=lo_t,
        hi_t=hi_t,
        fraction_inside=float(np.mean(inside[have])) if have.any() else float('nan'),
        anees=float(np.mean(anees_t[have])) if have.any() else float('nan'),
        anees_lo=float(lo),
        anees_hi=float(hi),
        alpha=alpha,
    )


@dataclass(frozen=True)
class TrackPurity:
    """Track purity of the (anonymous) tracks of one observer.

    Attributes:
        per_track: ``{track_id: {'target': dominant target id (0 = none), 'purity': share of
            the track's samples assigned to it, 'samples': n, 'switches': assignment changes}}``.
        purity: Σ dominant samples / Σ samples over all tracks (sample-weighted).
        false_fraction: share of samples near no true target (false tracks / clutter).
        targets_tracked: the set of dominant targets (each ideally tracked once).
        gate: assignment gate [m].
    """

    per_track: dict[int, dict[str, Any]] = field(default_factory=dict)
    purity: float = float('nan')
    false_fraction: float = float('nan')
    targets_tracked: list[int] = field(default_factory=list)
    gate: float = 1.0

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d['per_track'] = {str(k): v for k, v in self.per_track.items()}
        return d


def track_purity(
    tracks: Sequence[TrackSeries],
    truths: Mapping[int, TruthSeries],
    gate: float = 1.0,
    max_gap: float = 0.5,
) -> TrackPurity:
    """Purity of tracks whose identity the estimator does not know (thesis §6.2.2, §6.3.2).

    Every track sample is assigned to the true target nearest to it (Euclidean in
    {L*}) if that is within ``gate`` [m], else to 0 (no target). A track's dominant
    target is its most frequent non-zero assignment; its purity is the share of
    its samples assigned to that target.

    Args:
        tracks: tracks of one observer.
        truths: ``{target_id: TruthSeries}`` of that observer's true neighbours.
    """
    per: dict[int, dict[str, Any]] = {}
    total = dominant_total = none_total = 0
    for tr in tracks:
        n = tr.t.size
        best = np.zeros(n, dtype=np.int64)
        best_d = np.full(n, np.inf)
        for tid, truth in truths.items():
            p, _, ok = truth.at(tr.t, max_gap)
            d = np.where(ok, np.linalg.norm(tr.p - p, axis=1), np.inf)
            better = (d < best_d) & (d <= gate)
            best[better], best_d[better] = tid, d[better]
        counts = Counter(int(b) for b in best if b != 0)
        dom, dom_n = counts.most_common(1)[0] if counts else (0, 0)
        per[tr.track_id] = {
            'target': dom,
            'purity': dom_n / n if n else float('nan'),
            'samples': n,
            'switches': int(np.count_nonzero(np.diff(best))) if n > 1 else 0,
        }
        total += n
        dominant_total += dom_n
        none_total += int(np.count_nonzero(best == 0))
    return TrackPurity(
        per_track=per,
        purity=dominant_total / total if total else float('nan'),
        false_fraction=none_total / total if total else float('nan'),
        targets_tracked=sorted({v['target'] for v in per.values() if v['target']}),
        gate=gate,
    )


@dataclass(frozen=True)
class PairMetrics:
    """Everything reported for one ordered pair (observer → target)."""

    observer: int
    target: int
    accuracy: AccuracyStats
    accuracy_after_convergence: AccuracyStats
    convergence_time: float
    consistency: Consistency

    def as_dict(self) -> dict[str, Any]:
        return {
            'observer': self.observer,
            'target': self.target,
            'convergence_time': self.convergence_time,
            'accuracy': asdict(self.accuracy),
            'accuracy_after_convergence': asdict(self.accuracy_after_convergence),
            'consistency': self.consistency.summary(),
        }


def evaluate_pair(
    est: EstimateSeries,
    truth: TruthSeries,
    *,
    pos_tol: float = 0.2,
    heading_tol: float = float(np.deg2rad(10.0)),
    window: float = 1.0,
    states: Sequence[str] | None = None,
    alpha: float = 0.05,
    max_gap: float = 0.5,
    t_start: float | None = None,
) -> tuple[PairMetrics, ErrorSeries]:
    """Accuracy (all samples and after convergence), convergence time and NEES of one pair.

    The convergence time is counted from ``t_start`` [s], the start of the run
    (default: the first truth sample, where the simulator starts), not from the
    first estimate: an estimator that starts late is charged for it.
    """
    err = errors(est, truth, max_gap)
    if t_start is None:
        t_start = float(truth.t[0]) if len(truth) else (float(err.t[0]) if len(err) else 0.0)
    t_conv = convergence_time(err, pos_tol, heading_tol, t_start=t_start, window=window)
    after = err.window(t_start + t_conv) if np.isfinite(t_conv) else err.window(np.inf)
    cons = consistency([err], states, alpha)
    metrics = PairMetrics(est.observer, est.target, accuracy(err), accuracy(after), t_conv, cons)
    return metrics, err
