"""Reports: JSON, a markdown table and PNG plots in the style of the thesis' figures.

* ``errors_<l>_<i>.png``: x, y, z, θ errors of observer l's estimate of i with the
  ±3σ band of the estimator (thesis Fig. 5.4, 5.9, 6.9, 6.11).
* ``trajectories_<l>.png``: true and estimated target paths in l's frame {L*}
  (thesis Fig. 5.8 right).
* ``nees_<l>_<i>.png``: (A)NEES over time with its two-sided χ² bounds.

matplotlib runs with the Agg backend (no display needed).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from relloc_sim.eval.metrics import Consistency, ErrorSeries
from relloc_sim.eval.series import EstimateSeries, TruthSeries


def _clean(obj: Any) -> Any:
    """JSON-safe copy: NaN/inf → None, numpy scalars → Python, tuple keys → 'l->i'."""
    if isinstance(obj, dict):
        return {
            (f'{k[0]}->{k[1]}' if isinstance(k, tuple) else str(k)): _clean(v)
            for k, v in obj.items()
        }
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(path: str | Path, data: Any) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_clean(data), indent=2, sort_keys=False) + '\n')
    return path


def _fmt(v: Any, scale: float = 1.0, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return '—'
    return f'{float(v) * scale:.{digits}f}'


def _verdict(consistent: bool | None) -> str:
    return '—' if consistent is None else ('yes' if consistent else 'no')


def markdown_table(pairs: Sequence[Mapping[str, Any]], title: str = '') -> str:
    """A markdown table of pair summaries (``PairMetrics.as_dict`` or ``PairMonteCarlo.summary``).

    Columns follow thesis Table 5.1 (RMSE and mean 3σ per component, mm and degrees)
    after convergence (t ≥ t_conv, t_conv from the run start; Monte Carlo: median),
    plus ANEES over the whole run with its bounds.
    """
    head = (
        'RMSE and mean 3σ after convergence (from t_conv, counted from the run start, to the '
        'end); ANEES over the whole run.\n\n'
        '| pair | runs | t_conv [s] | x RMSE conv. [mm] | x 3σ | y RMSE conv. [mm] | y 3σ '
        '| z RMSE conv. [mm] | z 3σ | θ RMSE conv. [°] | θ 3σ | ANEES (dof) | bounds '
        '| consistent |\n'
        '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n'
    )
    rows = []
    for p in pairs:
        acc = p.get('accuracy_after_convergence') or {}
        cons = p['consistency']
        runs = p.get('runs', 1)
        tconv = p.get('convergence_time', p.get('convergence_time_median'))
        lo, hi = cons['anees_bounds']
        rows.append(
            f'| {p["observer"]}→{p["target"]} | {runs} | {_fmt(tconv, digits=2)} '
            f'| {_fmt(acc.get("rmse_x"), 1e3, 1)} | {_fmt(acc.get("three_sigma_x"), 1e3, 1)} '
            f'| {_fmt(acc.get("rmse_y"), 1e3, 1)} | {_fmt(acc.get("three_sigma_y"), 1e3, 1)} '
            f'| {_fmt(acc.get("rmse_z"), 1e3, 1)} | {_fmt(acc.get("three_sigma_z"), 1e3, 1)} '
            f'| {_fmt(acc.get("rmse_theta"), 180 / math.pi, 2)} '
            f'| {_fmt(acc.get("three_sigma_theta"), 180 / math.pi, 2)} '
            f'| {_fmt(cons["anees"], digits=2)} ({cons["dof"]}) | [{_fmt(lo, digits=2)}, '
            f'{_fmt(hi, digits=2)}] | {_verdict(cons["consistent"])} |'
        )
    out = (f'## {title}\n\n' if title else '') + head + '\n'.join(rows) + '\n'
    return out


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def plot_errors(path: str | Path, runs: Sequence[ErrorSeries], title: str = '') -> Path:
    """Errors (x, y, z [m], θ [°]) with ±3σ bands; several runs overlay thinly."""
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    labels = ['x [m]', 'y [m]', 'z [m]', 'θ [deg]']
    for j, err in enumerate(runs):
        if len(err) == 0:
            continue
        t = err.t - runs[0].t[0]
        s3 = 3.0 * err.sigma()
        for k, ax in enumerate(axes):
            scale = 180.0 / math.pi if k == 3 else 1.0
            alpha = 1.0 if len(runs) == 1 else 0.3
            ax.plot(
                t,
                err.e[:, k] * scale,
                color='C0',
                lw=0.8,
                alpha=alpha,
                label='error' if j == 0 else None,
            )
            if j == 0:
                ax.fill_between(
                    t, -s3[:, k] * scale, s3[:, k] * scale, color='C1', alpha=0.25, label='±3σ'
                )
    for ax, lab in zip(axes, labels):
        ax.set_ylabel(lab)
        ax.grid(True, lw=0.3)
    axes[0].legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel('time [s]')
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_trajectories(
    path: str | Path,
    observer: int,
    pairs: Mapping[int, tuple[EstimateSeries | None, TruthSeries]],
) -> Path:
    """True (solid) and estimated (dashed) target paths in the observer's frame {L*}."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot([0], [0], 'k^', ms=10, label=f'observer {observer}')
    for n, (target, (est, truth)) in enumerate(sorted(pairs.items())):
        c = f'C{n % 10}'
        ax.plot(truth.p[:, 0], truth.p[:, 1], '-', color=c, lw=1.2, label=f'{target} truth')
        if est is not None and len(est):
            ax.plot(est.p[:, 0], est.p[:, 1], '--', color=c, lw=0.9, label=f'{target} estimate')
    ax.set_xlabel(f'x in robot{observer}/base_stabilized [m]')
    ax.set_ylabel('y [m]')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_nees(path: str | Path, cons: Consistency, title: str = '') -> Path:
    """(A)NEES over time with its two-sided χ² bounds."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    t = cons.t - (cons.t[0] if cons.t.size else 0.0)
    label = 'NEES' if cons.n_runs == 1 else f'ANEES ({cons.n_runs} runs)'
    ax.plot(t, cons.anees_t, lw=0.8, label=label)
    ax.plot(t, cons.lo_t, 'k--', lw=0.7, label=f'{100 * (1 - cons.alpha):.0f}% χ² bounds')
    ax.plot(t, cons.hi_t, 'k--', lw=0.7)
    ax.axhline(cons.dof, color='gray', lw=0.5)
    ax.set_yscale('log')
    ax.set_xlabel('time [s]')
    ax.set_ylabel(f'NEES (dof {cons.dof})')
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


_DEG = 180.0 / math.pi


def estimator_table(rows: Sequence[Mapping[str, Any]], title: str) -> str:
    """One estimator's table (the demo's and ``evaluate``'s): whole-run accuracy beside
    the figures after convergence.

    Columns: convergence time t_conv from the run start (error RMS over 1 s below
    0.2 m and 10° from then to the end), position and heading RMSE over the whole
    run and after convergence (t ≥ t_conv), ANEES over the whole run with its
    two-sided 95 % χ² bounds.
    """
    head = (
        f'## {title}\n\n'
        'RMSE: whole run; conv.: from t_conv (counted from the run start) to the end.\n\n'
        '| pair | t_conv [s] | pos RMSE [m] | θ RMSE [°] | pos RMSE conv. [m] | θ RMSE conv. [°] '
        '| ANEES (dof) | 95 % bounds | consistent |\n'
        '|---|---|---|---|---|---|---|---|---|\n'
    )
    lines = []
    for r in rows:
        a, c = r['accuracy'], r['consistency']
        ac = r.get('accuracy_after_convergence') or {}
        lo, hi = c['anees_bounds']
        lines.append(
            f'| {r["observer"]}→{r["target"]} | {_fmt(r["convergence_time"], digits=1)} '
            f'| {_fmt(a["rmse_position"])} | {_fmt(a["rmse_theta"], _DEG, 2)} '
            f'| {_fmt(ac.get("rmse_position"))} | {_fmt(ac.get("rmse_theta"), _DEG, 2)} '
            f'| {_fmt(c["anees"], digits=2)} ({c["dof"]}) | [{_fmt(lo, digits=2)}, '
            f'{_fmt(hi, digits=2)}] | {_verdict(c["consistent"])} |'
        )
    return head + '\n'.join(lines) + '\n'


def with_gaps(t: np.ndarray, *ys: np.ndarray, gap: float) -> tuple[np.ndarray, ...]:
    """``t`` and ``ys`` with a NaN row inserted wherever consecutive times are more
    than ``gap`` [s] apart, so that a plotted line breaks there instead of bridging."""
    t = np.asarray(t, dtype=float)
    cut = np.flatnonzero(np.diff(t) > gap) + 1
    out = [np.insert(t, cut, np.nan)]
    out += [np.insert(np.asarray(y, dtype=float), cut, np.nan, axis=0) for y in ys]
    return tuple(out)


def summary_grid(n_pairs: int) -> tuple[int, int]:
    """(rows, columns) of pair cells for ``n_pairs`` pairs: at most 3 columns up to 9
    pairs, 4 up to 20, 5 beyond (every cell stays ~4 in wide)."""
    cols = min(max(n_pairs, 1), 3 if n_pairs <= 9 else 4 if n_pairs <= 20 else 5)
    return -(-max(n_pairs, 1) // cols), cols


def plot_summary(
    path: str | Path,
    errors: Mapping[str, Mapping[tuple[int, int], ErrorSeries]],
    *,
    t_start: float = 0.0,
    title: str = '',
    heading_linear_deg: float = 2.0,
) -> Path:
    """The run on one page: per ordered pair (grid cell) the position error norm (log
    scale, dashed: 3σ) above the heading error (symmetric log scale, linear within
    ±``heading_linear_deg`` so that converged errors of a degree stay visible; band:
    ±3σ clipped at ±180°) of every estimator.

    Args:
        errors: estimator name (the table's title, used as legend) -> pair -> errors.
        t_start: run start [s]: the time axis is t − t_start.
        title: figure title (scenario, seed, commit).

    Lines break where an estimator published nothing for more than max(1 s, 3×
    its median interval) (thesis Fig. 5.4 style otherwise).
    """
    plt = _pyplot()
    pairs = sorted({pair for per in errors.values() for pair in per})
    rows, cols = summary_grid(len(pairs))
    height = 3.4 * rows + 0.9
    fig = plt.figure(figsize=(4.2 * cols, height))
    outer = fig.add_gridspec(rows, cols, hspace=0.32, wspace=0.28)
    t_end = max(
        (float(e.t[-1]) for per in errors.values() for e in per.values() if len(e)),
        default=t_start + 1.0,
    )
    handles = {}
    for cell, pair in enumerate(pairs):
        r, c = divmod(cell, cols)
        inner = outer[r, c].subgridspec(2, 1, hspace=0.08)
        ax_p = fig.add_subplot(inner[0])
        ax_h = fig.add_subplot(inner[1], sharex=ax_p)
        for k, (name, per) in enumerate(errors.items()):
            err = per.get(pair)
            if err is None or len(err) == 0:
                continue
            dt = np.diff(err.t)
            gap = max(1.0, 3.0 * float(np.median(dt))) if dt.size else 1.0
            sig = err.sigma()
            t, e, s = with_gaps(err.t - t_start, err.e, sig, gap=gap)
            color = f'C{k}'
            (line,) = ax_p.plot(
                t, np.linalg.norm(e[:, :3], axis=1), color=color, lw=0.8, marker='.', ms=2
            )
            handles[name] = line
            ax_p.plot(t, 3.0 * np.linalg.norm(s[:, :3], axis=1), color=color, lw=0.6, ls='--')
            ax_h.plot(t, e[:, 3] * _DEG, color=color, lw=0.8, marker='.', ms=2)
            band = np.minimum(3.0 * s[:, 3] * _DEG, 180.0)
            ax_h.fill_between(t, -band, band, color=color, alpha=0.15, lw=0)
        ax_p.set_yscale('log')
        ax_h.set_yscale('symlog', linthresh=heading_linear_deg)
        ax_h.set_ylim(-200.0, 200.0)
        ticks = [-100.0, -10.0, -heading_linear_deg, 0.0, heading_linear_deg, 10.0, 100.0]
        ax_h.set_yticks(ticks, [f'{v:g}' for v in ticks])
        ax_h.set_xlim(0.0, t_end - t_start)
        ax_p.set_title(f'{pair[0]}→{pair[1]}', fontsize=9, pad=2)
        ax_p.tick_params(labelbottom=False, labelsize=7)
        ax_h.tick_params(labelsize=7)
        for ax in (ax_p, ax_h):
            ax.grid(True, lw=0.3)
        if c == 0:
            ax_p.set_ylabel('|pos. error| [m]\n(dashed 3σ)', fontsize=7)
            ax_h.set_ylabel('heading error [°]\n(band ±3σ)', fontsize=7)
        if r == rows - 1 or cell + cols >= len(pairs):
            ax_h.set_xlabel('t from run start [s]', fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10, y=1.0 - 0.08 / height)
    if handles:
        fig.legend(
            list(handles.values()),
            list(handles),
            loc='upper center',
            ncol=min(len(handles), 3),
            fontsize=8,
            bbox_to_anchor=(0.5, 1.0 - 0.32 / height),
            frameon=False,
        )
    fig.subplots_adjust(
        top=1.0 - 0.85 / height, bottom=0.45 / height, left=0.6 / (4.2 * cols), right=0.98
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
