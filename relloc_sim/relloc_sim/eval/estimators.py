"""Per-estimator evaluation of one recorded run: what the demo and ``evaluate`` report.

A run records several estimators side by side (DESIGN.md §1): each robot's
``relative_pose_node`` on ``/robotN/relloc/relative_poses`` and its
``fuser_node`` on ``/robotN/relloc/estimates``, plus the fusers' track exchange
on ``/relloc/tracks``. They are scored separately: an *estimator* is the set of
topics ``/robotN/<suffix>`` with the same suffix (one per robot) or a single
topic outside the robot namespaces; its pairs (observer l → target i) come only
from its own topics, never merged with another estimator's.

Times: the *run start* is the first ``/truth/robotN`` stamp (the simulator
publishes truth from t = 0); convergence times are counted from it, so an
estimator that starts late converges late (``metrics.convergence_time``).
"""

from __future__ import annotations

import json
import re
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from relloc_sim.bag.reader import BagReader
from relloc_sim.eval.bagio import RELATIVE_POSE_ARRAY, TRACK_LIST, load_run, pair_truths
from relloc_sim.eval.metrics import ErrorSeries, PairMetrics, evaluate_pair, track_purity
from relloc_sim.eval.series import EstimateSeries, TrackSeries, TruthSeries, relative_truth

Pair = tuple[int, int]

#: Known estimators: topic suffix -> (label, title). The label names files and JSON
#: keys; the title heads the table and is the plot legend.
KNOWN_ESTIMATORS: dict[str, tuple[str, str]] = {
    "relloc/estimates": ("fuser", "fuser_node (distributed fuser, relloc/estimates)"),
    "relloc/relative_poses": (
        "filters",
        "relative_pose_node (IEKF, relloc/relative_poses)",
    ),
    "/relloc/tracks": ("tracks", "fuser_node track exchange (/relloc/tracks)"),
}
_ROBOT_TOPIC = re.compile(r"^/robot\d+/(.+)$")

#: File beside a bag's metadata.yaml describing how the run was made (demo, team.sh).
RUN_INFO_FILE = "relloc_run.json"


class EvaluationError(ValueError):
    """A user mistake (no such bag, no such topic): reported in one line."""


@dataclass(frozen=True)
class Estimator:
    """One estimator of a run: a label, a title and its topics (one per robot)."""

    label: str
    title: str
    topics: tuple[str, ...]


def _group_key(topic: str) -> str:
    m = _ROBOT_TOPIC.match(topic)
    return m.group(1) if m else topic


def estimators_of(
    topic_types: Mapping[str, str], chosen: Sequence[str] | None = None
) -> list[Estimator]:
    """The estimators among a bag's topics.

    Args:
        topic_types: topic -> message type of the bag.
        chosen: topics or suffixes (``relloc/estimates``) to score; default every
            RelativePoseArray topic outside ``/truth/`` (the track exchange
            ``/relloc/tracks`` only when chosen: it is the fuser's broadcast, at a
            lower rate, not an estimator output of its own).

    Raises:
        EvaluationError: a chosen name matches no estimate topic of the bag.
    """
    estimate_topics = sorted(
        t
        for t, ty in topic_types.items()
        if ty in (RELATIVE_POSE_ARRAY, TRACK_LIST) and not t.startswith("/truth/")
    )
    if chosen is None:
        topics = [t for t in estimate_topics if topic_types[t] == RELATIVE_POSE_ARRAY]
    else:
        topics = []
        for name in chosen:
            hits = [t for t in estimate_topics if name in (t, _group_key(t))]
            if not hits:
                raise EvaluationError(
                    f"no estimate topic {name!r} in the bag (it has: "
                    f"{', '.join(estimate_topics) or 'none'})"
                )
            topics += [t for t in hits if t not in topics]
    groups: dict[str, list[str]] = {}
    for t in topics:
        groups.setdefault(_group_key(t), []).append(t)
    out = []
    known = list(KNOWN_ESTIMATORS)
    for key in sorted(groups, key=lambda k: (known.index(k) if k in known else len(known), k)):
        label, title = KNOWN_ESTIMATORS.get(key, (re.sub(r"\W+", "_", key).strip("_"), key))
        out.append(Estimator(label, title, tuple(groups[key])))
    return out


@dataclass
class EstimatorResult:
    """Scores of one estimator: one ``PairMetrics.as_dict`` row per ordered pair."""

    estimator: Estimator
    rows: list[dict[str, Any]] = field(default_factory=list)
    metrics: dict[Pair, PairMetrics] = field(default_factory=dict)
    errors: dict[Pair, ErrorSeries] = field(default_factory=dict)
    estimates: dict[Pair, EstimateSeries] = field(default_factory=dict)
    truths: dict[Pair, TruthSeries] = field(default_factory=dict)
    purity: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        e = self.estimator
        return {
            "title": e.title,
            "topics": list(e.topics),
            "pairs": self.rows,
            "purity": self.purity,
        }


def bag_topics(bag: str | Path) -> dict[str, str]:
    """Topic -> type of a bag; EvaluationError when ``bag`` is not a bag directory."""
    path = Path(bag)
    if not (path / "metadata.yaml").is_file():
        raise EvaluationError(f"{bag}: not a rosbag2 directory (no metadata.yaml)")
    with BagReader(path) as reader:
        return dict(reader.topics)


def evaluate_run(
    bag: str | Path,
    estimators: Sequence[Estimator],
    *,
    pairs: Sequence[Pair] | None = None,
    purity_gate: float = 1.0,
    **metric_kw: Any,
) -> tuple[list[EstimatorResult], float]:
    """Score every estimator of a recorded run.

    Args:
        bag: rosbag2 directory with the estimates and ``/truth/robotN``.
        estimators: from :func:`estimators_of`.
        pairs: ordered pairs to keep (default all with truth of both robots).
        purity_gate: [m] track-to-truth gate of the track purity.
        metric_kw: ``pos_tol``, ``heading_tol``, ``window``, ``states``, ``alpha`` of
            :func:`relloc_sim.eval.metrics.evaluate_pair`.

    Returns:
        (results in the order of ``estimators``, run start [s]); estimators without
        a scored pair are left out.
    """
    results = []
    t_start = float("nan")
    for est in estimators:
        estimates, world = load_run(bag, est.topics)
        if world:
            t_start = min(float(w.t[0]) for w in world.values() if len(w.t))
        res = EstimatorResult(est)
        for (l, i), (series, truth) in sorted(pair_truths(estimates, world).items()):
            if pairs is not None and (l, i) not in pairs:
                continue
            pm, err = evaluate_pair(series, truth, t_start=t_start, **metric_kw)
            res.rows.append(pm.as_dict())
            res.metrics[(l, i)] = pm
            res.errors[(l, i)] = err
            res.estimates[(l, i)] = series
            res.truths[(l, i)] = truth
        if res.rows:
            res.purity = _purity(res.estimates, world, purity_gate)
            results.append(res)
    return results, t_start


def _purity(
    estimates: Mapping[Pair, EstimateSeries], world: Mapping[int, Any], gate: float
) -> dict[str, Any]:
    """Track purity per observer: every estimate series is a track, its label the target id.

    ``label_match`` is the share of tracks whose dominant true target is their label
    (1 for a correct identity-aware estimator; meaningful for anonymous ones).
    """
    out: dict[str, Any] = {}
    for l in sorted({k[0] for k in estimates}):
        if l not in world:
            continue
        tracks = [
            TrackSeries(l, i, e.t, e.p) for (ll, i), e in sorted(estimates.items()) if ll == l
        ]
        truths = {j: relative_truth(world[l], w) for j, w in world.items() if j != l}
        res = track_purity(tracks, truths, gate=gate)
        d = res.as_dict()
        d["label_match"] = float(
            sum(1 for tid, v in res.per_track.items() if v["target"] == tid) / max(len(tracks), 1)
        )
        out[str(l)] = d
    return out


def source_commit() -> str:
    """Short commit id of the relloc source tree (``-dirty`` with local changes), or "unknown"."""
    here = Path(__file__).resolve().parent
    try:
        res = subprocess.run(
            ["git", "-C", str(here), "describe", "--always", "--dirty", "--abbrev=8"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return res.stdout.strip() if res.returncode == 0 and res.stdout.strip() else "unknown"


def write_run_info(bag: Path, info: Mapping[str, Any]) -> Path:
    """Store how a run was made (scenario, seed, ...) beside the bag's metadata."""
    path = bag / RUN_INFO_FILE
    path.write_text(json.dumps({**info, "commit": source_commit()}, indent=2) + "\n")
    return path


def read_run_info(bag: str | Path) -> dict[str, Any]:
    """What :func:`write_run_info` stored ({} for bags made otherwise)."""
    path = Path(bag) / RUN_INFO_FILE
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def run_title(bag: str | Path, info: Mapping[str, Any]) -> str:
    """Plot title: scenario, seed, duration and commit of the run; for a bag made
    otherwise its path and the commit that evaluated it."""
    if "scenario" not in info:
        return f"{Path(bag)} (evaluated with commit {source_commit()})"
    parts = [f"scenario {info['scenario']}"]
    for key, fmt in (("seed", "seed {}"), ("duration", "{:g} s"), ("robots", "robots {}")):
        if key in info:
            value = info[key]
            parts.append(fmt.format(", ".join(map(str, value)) if key == "robots" else value))
    parts.append(f"commit {info.get('commit', 'unknown')}")
    return ", ".join(parts)


def tables_text(results: Sequence[EstimatorResult]) -> str:
    """The tables the demo and ``evaluate`` print: one per estimator."""
    from relloc_sim.eval.report import estimator_table

    return "\n".join(estimator_table(r.rows, r.estimator.title) for r in results)


def write_outputs(
    out: Path,
    bag: str | Path,
    results: Sequence[EstimatorResult],
    t_start: float,
    *,
    plots: bool = True,
    tum: bool = False,
) -> str:
    """Write a run's report into ``out``; returns the tables (:func:`tables_text`).

    * ``metrics.json``: per estimator its title, topics, per-pair metrics and purity;
    * ``metrics.md``: the tables, then per estimator the per-component table
      (thesis Table 5.1 style, after convergence);
    * ``summary.png``: every pair and estimator on one page (report.plot_summary),
      titled with the run's scenario, seed and commit;
    * with ``plots``: ``plots/<label>/errors_<l>_<i>.png``, ``nees_<l>_<i>.png``,
      ``trajectories_<l>.png``;
    * with ``tum``: ``tum/<label>/est_<l>_<i>.txt`` and ``truth_<l>_<i>.txt`` (one pose
      per stamp) for ``evo``.
    """
    from relloc_sim.eval import report
    from relloc_sim.eval.tum import write_tum

    info = read_run_info(bag)
    out.mkdir(parents=True, exist_ok=True)
    report.write_json(
        out / "metrics.json",
        {
            "mode": "single",
            "bag": str(bag),
            "run": info,
            "run_start": t_start,
            "estimators": {r.estimator.label: r.as_dict() for r in results},
        },
    )
    text = tables_text(results)
    details = [
        report.markdown_table(r.rows, f"{r.estimator.title}: per component") for r in results
    ]
    (out / "metrics.md").write_text(text + "\n" + "\n".join(details))
    report.plot_summary(
        out / "summary.png",
        {r.estimator.title: r.errors for r in results},
        t_start=t_start if t_start == t_start else 0.0,
        title=run_title(bag, info),
    )
    for r in results:
        label = r.estimator.label
        by_observer: dict[int, dict[int, Any]] = {}
        for row in r.rows:
            l, i = row["observer"], row["target"]
            by_observer.setdefault(l, {})[i] = (r.estimates[(l, i)], r.truths[(l, i)])
            name = f"{r.estimator.title}: robot {l} → robot {i}"
            if plots:
                folder = out / "plots" / label
                report.plot_errors(folder / f"errors_{l}_{i}.png", [r.errors[(l, i)]], name)
                report.plot_nees(folder / f"nees_{l}_{i}.png", r.metrics[(l, i)].consistency, name)
            if tum:
                write_tum(out / "tum" / label / f"est_{l}_{i}.txt", r.estimates[(l, i)])
                write_tum(out / "tum" / label / f"truth_{l}_{i}.txt", r.truths[(l, i)])
        if plots:
            for l, pairs in by_observer.items():
                report.plot_trajectories(out / "plots" / label / f"trajectories_{l}.png", l, pairs)
    return text
