"""Monte Carlo evaluation over seeds (thesis §5.4.3: 50 runs, average results).

A *run* is anything that maps a seed to estimates and truth per ordered pair::

    def run(seed: int) -> RunData: ...     # {(observer, target): (EstimateSeries, TruthSeries)}

(a simulator + filter pipeline fed through the offline runner, or a recorded bag
per seed). :func:`monte_carlo` calls it for every seed, with a text progress bar
on stderr, and pools the pairs' errors: RMSE over all runs' samples after each
run's convergence, per-time ANEES with the N-run χ² bounds, convergence-time
statistics.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np

from relloc_sim.eval.metrics import (
    AccuracyStats,
    Consistency,
    ErrorSeries,
    accuracy,
    consistency,
    convergence_time,
    errors,
)
from relloc_sim.eval.series import EstimateSeries, TruthSeries

Pair = tuple[int, int]
RunData = dict[Pair, tuple[EstimateSeries, TruthSeries]]


class ProgressBar:
    """Plain-text progress bar, redrawn in place (``\\r``) on a terminal, one line per
    update otherwise (logs stay readable)."""

    def __init__(
        self, total: int, label: str = 'runs', stream: TextIO | None = None, width: int = 30
    ):
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream
        self.width = width
        self.start = time.monotonic()
        self.done = 0

    def update(self, done: int, note: str = '') -> None:
        self.done = done
        if self.stream is None:
            return
        frac = done / self.total
        fill = round(frac * self.width)
        elapsed = time.monotonic() - self.start
        eta = f'{elapsed / done * (self.total - done):6.1f}s' if done else '     ?'
        line = (
            f'[{"#" * fill}{"." * (self.width - fill)}] {done}/{self.total} {self.label} '
            f'{elapsed:6.1f}s elapsed, ETA {eta} {note}'
        )
        tty = getattr(self.stream, 'isatty', lambda: False)()
        self.stream.write(('\r' + line) if tty else (line + '\n'))
        if tty and done >= self.total:
            self.stream.write('\n')
        self.stream.flush()


@dataclass(frozen=True)
class PairMonteCarlo:
    """Pooled results of one ordered pair over the runs.

    Attributes:
        errors: per-run error series (runs where the pair had no estimate are absent).
        convergence_times: per-run convergence time [s] (NaN = did not converge).
        accuracy: pooled RMSE/3σ over every run's samples after its convergence.
        consistency: ANEES over the runs (per-time and time-averaged, χ² bounds).
    """

    observer: int
    target: int
    errors: list[ErrorSeries]
    convergence_times: list[float]
    accuracy: AccuracyStats
    consistency: Consistency

    def summary(self) -> dict[str, Any]:
        ct = np.asarray(self.convergence_times, dtype=float)
        conv = ct[np.isfinite(ct)]
        return {
            'observer': self.observer,
            'target': self.target,
            'runs': len(self.errors),
            'converged_runs': int(conv.size),
            'convergence_time_mean': float(conv.mean()) if conv.size else float('nan'),
            'convergence_time_median': float(np.median(conv)) if conv.size else float('nan'),
            'convergence_time_max': float(conv.max()) if conv.size else float('nan'),
            'accuracy_after_convergence': self.accuracy.__dict__.copy(),
            'consistency': self.consistency.summary(),
        }


@dataclass
class MonteCarloResult:
    """All pairs of a Monte Carlo study."""

    seeds: list[int]
    pairs: dict[Pair, PairMonteCarlo] = field(default_factory=dict)
    seconds: float = 0.0

    def summary(self) -> dict[str, Any]:
        return {
            'seeds': self.seeds,
            'seconds': self.seconds,
            'pairs': [self.pairs[k].summary() for k in sorted(self.pairs)],
        }


def pool_pair(
    errs: Sequence[ErrorSeries],
    *,
    pos_tol: float = 0.2,
    heading_tol: float = float(np.deg2rad(10.0)),
    window: float = 1.0,
    states: Sequence[str] | None = None,
    alpha: float = 0.05,
    t_starts: Sequence[float | None] | None = None,
) -> PairMonteCarlo:
    """Pool the error series of one pair from several runs.

    ``t_starts``: per run, the start of the run [s] from which its convergence time
    is counted (default: its first error sample).
    """
    if not errs:
        raise ValueError('no runs to pool')
    starts = [
        (s if s is not None else (float(e.t[0]) if len(e) else 0.0))
        for e, s in zip(errs, t_starts if t_starts is not None else [None] * len(errs))
    ]
    ct = [
        convergence_time(e, pos_tol, heading_tol, t_start=s, window=window)
        for e, s in zip(errs, starts)
    ]
    after = [e.window(s + c) for e, c, s in zip(errs, ct, starts) if np.isfinite(c) and len(e)]
    if after:
        pooled = ErrorSeries(
            errs[0].observer,
            errs[0].target,
            np.concatenate([a.t for a in after]),
            np.concatenate([a.e for a in after]),
            np.concatenate([a.P for a in after]),
        )
    else:
        pooled = errs[0].window(np.inf)
    return PairMonteCarlo(
        errs[0].observer,
        errs[0].target,
        list(errs),
        ct,
        accuracy(pooled),
        consistency(errs, states, alpha),
    )


def monte_carlo(
    run: Callable[[int], RunData],
    seeds: Iterable[int],
    *,
    progress: TextIO | bool | None = True,
    pos_tol: float = 0.2,
    heading_tol: float = float(np.deg2rad(10.0)),
    window: float = 1.0,
    states: Sequence[str] | None = None,
    alpha: float = 0.05,
    max_gap: float = 0.5,
) -> MonteCarloResult:
    """Run ``run(seed)`` for every seed and pool the pairs (see module docstring).

    ``progress``: a text stream for the progress bar, True for stderr, None/False for none.
    """
    seeds = list(seeds)
    stream = sys.stderr if progress is True else (progress or None)
    bar = ProgressBar(len(seeds), 'runs', stream)
    bar.update(0)
    start = time.monotonic()
    per_pair: dict[Pair, list[ErrorSeries]] = {}
    starts: dict[Pair, list[float]] = {}
    for k, seed in enumerate(seeds, 1):
        data = run(seed)
        for pair, (est, truth) in sorted(data.items()):
            per_pair.setdefault(pair, []).append(errors(est, truth, max_gap))
            starts.setdefault(pair, []).append(float(truth.t[0]) if len(truth) else float('nan'))
        bar.update(k, f'seed={seed}')
    result = MonteCarloResult(seeds=seeds)
    for pair, errs in sorted(per_pair.items()):
        result.pairs[pair] = pool_pair(
            errs,
            pos_tol=pos_tol,
            heading_tol=heading_tol,
            window=window,
            states=states,
            alpha=alpha,
            t_starts=[s if np.isfinite(s) else None for s in starts[pair]],
        )
    result.seconds = time.monotonic() - start
    return result
