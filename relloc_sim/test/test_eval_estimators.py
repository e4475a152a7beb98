"""Per-estimator evaluation (relloc_sim.eval.estimators): estimators are never merged,
convergence is counted from the run start, TUM files have one pose per stamp, the
summary plot breaks lines at gaps, and user mistakes give one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_eval_cli import _write_run_bag

from relloc_sim.eval import cli
from relloc_sim.eval.estimators import (
    EvaluationError,
    estimators_of,
    evaluate_run,
    read_run_info,
    run_title,
    write_run_info,
)
from relloc_sim.eval.metrics import evaluate_pair
from relloc_sim.eval.report import summary_grid, with_gaps
from relloc_sim.eval.series import EstimateSeries, TruthSeries
from relloc_sim.eval.tum import last_per_stamp, read_tum, write_tum

RPA = "relloc_msgs/msg/RelativePoseArray"
TOPICS = {
    "/robot1/relloc/estimates": RPA,
    "/robot2/relloc/estimates": RPA,
    "/robot1/relloc/relative_poses": RPA,
    "/robot2/relloc/relative_poses": RPA,
    "/relloc/tracks": "relloc_msgs/msg/TrackList",
    "/truth/robot1/relative_poses": RPA,
    "/truth/robot1": "nav_msgs/msg/Odometry",
}


def test_topics_group_into_estimators_one_per_suffix() -> None:
    est = estimators_of(TOPICS)
    assert [(e.label, e.topics) for e in est] == [
        ("fuser", ("/robot1/relloc/estimates", "/robot2/relloc/estimates")),
        ("filters", ("/robot1/relloc/relative_poses", "/robot2/relloc/relative_poses")),
    ]
    assert est[0].title == "fuser_node (distributed fuser, relloc/estimates)"
    # chosen by suffix or full name; the track exchange only when asked for
    chosen = estimators_of(TOPICS, ["relloc/estimates", "/relloc/tracks"])
    assert [e.label for e in chosen] == ["fuser", "tracks"]
    one = estimators_of(TOPICS, ["/robot2/relloc/relative_poses"])
    assert [(e.label, e.topics) for e in one] == [("filters", ("/robot2/relloc/relative_poses",))]
    with pytest.raises(EvaluationError, match="no estimate topic 'relloc/estimate' in the bag"):
        estimators_of(TOPICS, ["relloc/estimate"])


def test_convergence_time_counts_from_the_run_start() -> None:
    t = np.arange(0.0, 20.0, 0.1)
    truth = TruthSeries(1, 2, t, np.zeros((t.size, 3)), np.zeros(t.size))
    late = t >= 3.0  # the estimator starts 3 s into the run, exact from 5 s on
    tk = t[late]
    p = np.zeros((tk.size, 3))
    p[tk < 5.0, 0] = 1.0
    est = EstimateSeries(1, 2, tk, p, np.zeros(tk.size), np.tile(np.eye(4), (tk.size, 1, 1)))
    metrics, _ = evaluate_pair(est, truth, window=0.0)
    assert metrics.convergence_time == pytest.approx(5.0)  # not 2.0 (from the first estimate)
    assert metrics.accuracy_after_convergence.rmse_x == 0.0
    first, _ = evaluate_pair(est, truth, window=0.0, t_start=3.0)
    assert first.convergence_time == pytest.approx(2.0)


def test_tum_has_one_pose_per_stamp(tmp_path: Path) -> None:
    t = np.array([1.0, 1.0, 2.0, 3.0, 3.0, 3.0, 4.0])
    assert last_per_stamp(t).tolist() == [1, 2, 5, 6]
    p = np.column_stack([np.arange(7.0), np.zeros(7), np.zeros(7)])
    est = EstimateSeries(1, 2, t, p, np.zeros(7), np.tile(np.eye(4), (7, 1, 1)))
    tt, pp, _ = read_tum(write_tum(tmp_path / "est.txt", est))
    assert tt.tolist() == [1.0, 2.0, 3.0, 4.0] and pp[:, 0].tolist() == [1.0, 2.0, 5.0, 6.0]


def test_gaps_break_plotted_lines_and_the_grid_fits_20_pairs() -> None:
    t = np.array([0.0, 0.1, 0.2, 3.0, 3.1])
    tg, yg = with_gaps(t, np.arange(5.0), gap=1.0)
    assert np.isnan(tg[3]) and np.isnan(yg[3]) and tg.size == 6
    assert summary_grid(6) == (2, 3) and summary_grid(20) == (5, 4) and summary_grid(2) == (1, 2)


def test_run_info_titles_the_plot(tmp_path: Path) -> None:
    bag = _write_run_bag(tmp_path / "run", seed=4)
    assert "evaluated with commit" in run_title(bag, read_run_info(bag))
    write_run_info(bag, {"scenario": "demo_3robots", "seed": 7, "duration": 20.0})
    title = run_title(bag, read_run_info(bag))
    assert title.startswith("scenario demo_3robots, seed 7, 20 s, commit ")
    results, t_start = evaluate_run(bag, estimators_of({"/robot1/relloc/relative_poses": RPA}))
    assert t_start == pytest.approx(100.0) and [r.estimator.label for r in results] == ["filters"]


def test_user_mistakes_are_one_line_errors(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert cli.main([str(tmp_path / "no_such_bag"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    bad = tmp_path / "no_such_bag"
    assert err == f"evaluate: error: {bad}: not a rosbag2 directory (no metadata.yaml)"
    assert not out.exists()
    bag = _write_run_bag(tmp_path / "run", seed=5)
    assert cli.main([str(bag), "--out", str(out), "--estimates", "relloc/estimates"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "(it has: /robot1/relloc/relative_poses)" in err
    assert not out.exists()
    assert cli.main(["--runner", "no_such_module:run", "--out", str(out)]) == 2
    assert "no_such_module" in capsys.readouterr().err and not out.exists()
