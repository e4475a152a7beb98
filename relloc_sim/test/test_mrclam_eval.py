"""Short MRCLAM excerpt through relloc_sim.mrclam_eval (skipped without ../shared/data)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
if not DATA.is_dir():
    DATA = Path("/work/shared/data/mrclam/MRCLAM_Dataset6")

pytestmark = pytest.mark.skipif(
    not DATA.is_dir(), reason=f"MRCLAM dataset 6 not found at {DATA} (../shared/data absent)"
)


@pytest.fixture(scope="module")
def summary():
    from relloc_sim import mrclam_eval as me
    from relloc_sim.mrclam.loader import load_dataset

    ds = load_dataset(DATA)
    calib = me.calibrate(ds)
    settings = me.Settings(duration=100.0, colo_rate=2.0)  # CoLo grid coarser: test time
    res = me.run(ds, calib, settings)
    return me.summarize(res, calib, settings), calib


def test_calibration_is_plausible(summary):
    _, c = summary
    assert 0.1 <= c.latency <= 0.3  # commanded velocity leads the motion
    assert 1e-5 < c.q_v < 1e-2 and 1e-5 < c.q_omega < 1e-2
    assert 0.0 < c.lm_sigma_bearing < 0.05 and 0.0 < c.lm_range_per_m < 0.2
    assert 0.5 < c.lm_rho_range < 1.0  # camera ranges: strongly correlated errors


def test_known_map_beats_dead_reckoning_and_everything_is_finite(summary):
    s, _ = summary
    cfg = s["configs"]
    b = cfg["b_map"]["absolute_mean"]
    dr = cfg["dead_reckoning"]["absolute_mean"]
    assert b["n"] > 300 and dr["n"] > 300
    assert math.isfinite(b["rmse_position"]) and math.isfinite(b["rmse_heading"])
    assert b["rmse_position"] < 0.6 * dr["rmse_position"]
    assert b["mean_position_error"] < 0.25
    assert b["rmse_heading"] < 0.25
    for key in ("a_r2r", "b_map", "c_slam", "centralized"):
        rel = cfg[key]["relative_mean"]
        assert rel["n"] > 0, key
        for k in ("rmse_position", "rmse_heading", "mean_position_error"):
            assert math.isfinite(rel[k]) and rel[k] >= 0.0, (key, k)
        assert rel["rmse_position"] < 5.0, key  # plausible for a 15 m x 8 m room
    # with map self-localization the fuser keeps tracks of more pairs for longer
    assert cfg["b_map"]["relative_mean"]["coverage"] > cfg["a_r2r"]["relative_mean"]["coverage"]


def test_misreads_are_screened_not_fused(summary):
    s, _ = summary
    st = s["counters"]["screen_vs_truth"]["b_map"]
    assert st.get("passed_inlier", 0) > 100
    # the screen rejects few true sightings
    assert st.get("rejected_inlier", 0) <= 0.05 * st["passed_inlier"]
    for r, c in s["counters"]["b_map"].items():
        assert c["selfloc_fused"] > 0, r


def test_fused_never_worse_than_composed_self_poses(summary):
    """(b) refines the composition of exchanged map poses (b'); issue 14 part 2."""
    s, _ = summary
    cfg = s["configs"]
    b, bc = cfg["b_map"]["relative_mean"], cfg["b_composed"]["relative_mean"]
    assert b["n"] > 0 and bc["n"] > 0
    assert b["rmse_position"] <= bc["rmse_position"] + 0.01
    assert b["rmse_heading"] <= bc["rmse_heading"] + 0.01
    cen = s["counters"]["centralized"]
    assert cen["divergences"] >= 0 and isinstance(cen["reinitialized_at_s"], list)


def test_colo_figures_are_the_same_estimates_on_a_finer_grid(summary):
    """CoLo's definitions (issue 14, item 6): the mean position error on the CoLo grid
    pooled over robots / ordered pairs; the same estimates as the 1 Hz figures (the
    estimates do not depend on how often they are queried), so within 15 % of them."""
    s, _ = summary
    colo, cfg = s["colo"], s["configs"]
    assert colo["grid_samples"] >= 170  # ≈ 100 s at 2 Hz (other instants than the 1 Hz grid)
    for key, kind, ref in (
        ("b_map", "absolute", cfg["b_map"]["absolute_mean"]),
        ("b_map", "relative", cfg["b_map"]["relative_mean"]),
        ("b_composed", "relative", cfg["b_composed"]["relative_mean"]),
    ):
        c = colo[key][kind]
        assert c["average_location_deviation"] == pytest.approx(
            ref["mean_position_error"], rel=0.15
        ), (key, kind)
        assert c["coverage"] == pytest.approx(ref["coverage"], abs=0.1), (key, kind)


def test_the_former_command_name_runs_the_evaluation() -> None:
    """Issue 14 runs ``python -m relloc_fuser.mrclam_eval``: the evaluation moved to
    relloc_sim (issue 17), the old name forwards its arguments to it."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "relloc_fuser.mrclam_eval", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "--calibration" in out.stdout and "--split" in out.stdout
    assert "relloc_sim.mrclam_eval" in out.stderr
