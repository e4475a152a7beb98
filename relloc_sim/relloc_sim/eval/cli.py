"""``evaluate``: accuracy and consistency of relative pose estimates per ordered robot pair.

Single run (a bag holding estimates and ``/truth/robotN``)::

    evaluate run_bag --out results/run1 [--estimates relloc/estimates] [--tum]

Each estimator is scored on its own topics (``relloc_sim.eval.estimators``): the
fuser (``/robotN/relloc/estimates``) and the relative-pose filters
(``/robotN/relloc/relative_poses``) get one table each, the same tables the demo
prints; ``--estimates`` picks topics or suffixes (``/relloc/tracks`` scores the
track exchange). Writes ``metrics.json``, ``metrics.md``, ``summary.png``, plots
under ``plots/<estimator>/`` and, with ``--tum``, TUM trajectories
(``tum/<estimator>/est_<l>_<i>.txt``, ``truth_<l>_<i>.txt``) for ``evo``.

Monte Carlo over recorded runs (one bag per seed; per estimator) or over a run function::

    evaluate runs/seed_*/ --out results/mc
    evaluate --runner mypkg.bench:run --seeds 0-49 --out results/mc

``--runner MODULE:FUNC`` names a function ``run(seed) -> {(l, i): (EstimateSeries,
TruthSeries)}`` (see :mod:`relloc_sim.eval.montecarlo`).

User mistakes (no such bag, topic or runner) end with a one-line error (exit 2)
and leave no output folder behind.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from relloc_sim.eval.bagio import load_run, pair_truths
from relloc_sim.eval.estimators import (
    EvaluationError,
    bag_topics,
    estimators_of,
    evaluate_run,
    write_outputs,
)
from relloc_sim.eval.montecarlo import RunData, monte_carlo
from relloc_sim.eval.report import markdown_table, plot_errors, plot_nees, write_json


def parse_seeds(text: str) -> list[int]:
    """``'0-4,7,9'`` → [0, 1, 2, 3, 4, 7, 9] (seeds are non-negative)."""
    seeds: list[int] = []
    for part in (x.strip() for x in text.split(',')):
        if not part:
            continue
        a, sep, b = part.partition('-')
        seeds.extend(range(int(a), int(b) + 1) if sep else [int(a)])
    return seeds


def parse_pair(text: str) -> tuple[int, int]:
    """``'1:2'`` → (1, 2)."""
    a, b = text.split(':')
    return int(a), int(b)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='evaluate', description=__doc__.split('\n\n')[0])
    p.add_argument(
        'bags', nargs='*', help='bag directories (one = single run, several = Monte Carlo)'
    )
    p.add_argument(
        '--runner', help='MODULE:FUNC with run(seed) -> RunData (Monte Carlo over --seeds)'
    )
    p.add_argument('--seeds', default='0-9', help="seeds for --runner, e.g. '0-49' or '1,5,9'")
    p.add_argument('--out', required=True, help='output directory')
    p.add_argument(
        '--estimates',
        nargs='+',
        default=None,
        metavar='TOPIC',
        help='estimate topics or suffixes to score, e.g. relloc/estimates or '
        '/robot1/relloc/relative_poses or /relloc/tracks (default: every RelativePoseArray '
        'topic, one table per estimator)',
    )
    p.add_argument(
        '--pairs', nargs='+', type=parse_pair, default=None, help="pairs 'l:i' (default all)"
    )
    p.add_argument('--pos-tol', type=float, default=0.2, help='convergence position tolerance [m]')
    p.add_argument(
        '--heading-tol-deg', type=float, default=10.0, help='convergence heading tolerance [deg]'
    )
    p.add_argument(
        '--conv-window', type=float, default=1.0, help='[s] RMS window of the convergence test'
    )
    p.add_argument(
        '--states', nargs='+', default=None, help='NEES states (x y z theta; default: estimated)'
    )
    p.add_argument(
        '--purity-gate', type=float, default=1.0, help='[m] track-to-truth gate of track purity'
    )
    p.add_argument('--alpha', type=float, default=0.05, help='χ² significance (two-sided)')
    p.add_argument('--no-plots', action='store_true', help='skip PNG plots')
    p.add_argument('--tum', action='store_true', help='write TUM trajectories for evo')
    p.add_argument('--title', default='', help='title of the markdown table')
    return p


def _load_runner(spec: str) -> Callable[[int], RunData]:
    module, _, func = spec.partition(':')
    if not func:
        raise EvaluationError(f'--runner must be MODULE:FUNC, got {spec!r}')
    try:
        return getattr(importlib.import_module(module), func)  # type: ignore[no-any-return]
    except (ImportError, AttributeError) as e:
        raise EvaluationError(f'--runner {spec}: {e}') from e


def _select(data: RunData, pairs: list[tuple[int, int]] | None) -> RunData:
    return {k: v for k, v in data.items() if pairs is None or k in pairs}


def _metric_kw(args: argparse.Namespace) -> dict[str, Any]:
    return {
        'pos_tol': args.pos_tol,
        'heading_tol': math.radians(args.heading_tol_deg),
        'window': args.conv_window,
        'states': args.states,
        'alpha': args.alpha,
    }


def _single(args: argparse.Namespace, out: Path) -> str:
    """Score one bag per estimator; write the outputs; return the tables."""
    bag = args.bags[0]
    estimators = estimators_of(bag_topics(bag), args.estimates)
    if not estimators:
        raise EvaluationError(f'{bag}: no estimate topics (RelativePoseArray) in the bag')
    results, t_start = evaluate_run(
        bag, estimators, pairs=args.pairs, purity_gate=args.purity_gate, **_metric_kw(args)
    )
    if not results:
        raise EvaluationError(f'{bag}: no estimate with truth of both robots')
    return write_outputs(out, bag, results, t_start, plots=not args.no_plots, tum=args.tum)


def _monte_carlo(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    if args.runner:
        runner = _load_runner(args.runner)
        seeds = parse_seeds(args.seeds)

        def run(seed: int) -> RunData:
            return _select(runner(seed), args.pairs)

        report = _pooled(run, seeds, args, out, 'runner', args.runner)
        return {'mode': 'monte_carlo', 'runner': args.runner, 'estimators': {'runner': report}}
    bags = list(args.bags)
    estimators = estimators_of(bag_topics(bags[0]), args.estimates)
    for bag in bags[1:]:
        bag_topics(bag)  # each one a bag: a one-line error otherwise
    reports = {}
    for est in estimators:

        def run_bag(seed: int, topics: tuple[str, ...] = est.topics) -> RunData:
            estimates, world = load_run(bags[seed], topics)
            return _select(pair_truths(estimates, world), args.pairs)

        reports[est.label] = _pooled(run_bag, range(len(bags)), args, out, est.label, est.title)
    return {'mode': 'monte_carlo', 'bags': bags, 'estimators': reports}


def _pooled(
    run: Callable[[int], RunData],
    seeds: Any,
    args: argparse.Namespace,
    out: Path,
    label: str,
    title: str,
) -> dict[str, Any]:
    """Monte Carlo of one estimator: its summary (title, seeds, pairs); plots unless
    ``--no-plots``."""
    result = monte_carlo(run, list(seeds), **_metric_kw(args))
    if not args.no_plots:
        for (l, i), pmc in result.pairs.items():
            name = f'{title}: robot {l} → robot {i}'
            plot_errors(
                out / 'plots' / label / f'errors_{l}_{i}.png',
                pmc.errors,
                f'{name}, {len(pmc.errors)} runs',
            )
            plot_nees(out / 'plots' / label / f'anees_{l}_{i}.png', pmc.consistency, name)
    return {'title': title, **result.summary()}


def _run(args: argparse.Namespace, out: Path) -> str:
    if len(args.bags) == 1 and not args.runner:
        return _single(args, out)
    report = _monte_carlo(args, out)
    write_json(out / 'metrics.json', report)
    text = '\n'.join(
        markdown_table(r['pairs'], (args.title + ': ' if args.title else '') + r['title'])
        for r in report['estimators'].values()
    )
    (out / 'metrics.md').write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.bags and not args.runner:
        parser.error('give a bag, several bags, or --runner')
    out = Path(args.out)
    existed = out.exists()
    try:
        text = _run(args, out)
    except EvaluationError as e:
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        print(f'evaluate: error: {e}', file=sys.stderr)
        return 2
    print(text)
    print(f'[evaluate] tables {out / "metrics.md"}, metrics {out / "metrics.json"}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
