"""relative_pose_node's core on an MRCLAM excerpt (skipped without ../shared/data), issue 14."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
if not DATA.is_dir():
    DATA = Path("/work/shared/data/mrclam/MRCLAM_Dataset6")

pytestmark = pytest.mark.skipif(
    not DATA.is_dir(), reason=f"MRCLAM dataset 6 not found at {DATA} (../shared/data absent)"
)


@pytest.fixture(scope="module")
def excerpt():
    from relloc_sim import mrclam_eval as me
    from relloc_sim import mrclam_relpose as mr
    from relloc_sim.mrclam.loader import load_dataset

    ds = me.crop(load_dataset(DATA), 0.0, 120.0)
    calib = me.calibrate(ds)
    t0 = min(float(r.odom_t[0]) for r in ds.robots.values())
    ts = np.arange(t0 + 0.5, ds.end_time, 1.0)
    res = mr.run_relpose(ds, calib, ds.end_time, ts, target_velocities="none")
    return mr.summarize_relpose(res)


def test_shipped_yaml_is_the_trackers_default():
    from relloc_filters.core.relpose.tracker import TrackerConfig
    from relloc_sim.mrclam_relpose import shipped_config

    assert shipped_config() == TrackerConfig()


def test_real_data_estimates_are_finite_and_honest(excerpt):
    p = excerpt["pooled"]
    assert p["n"] > 50 and 0.05 < p["coverage"] < 1.0
    for key in ("rmse_position", "rmse_heading", "anees"):
        assert math.isfinite(p[key]), key
    # positions from the fixes: within a metre (dataset 6, first 120 s: 0.3-0.4 m)
    assert p["rmse_position"] < 1.0
    # consistency (4 dof, ideal 4 or below while the heading is a consider state); the
    # issue's figure before the fix was 10.5
    assert p["anees"] < 6.0
    tr = p["tracking"]
    if tr["n"]:
        assert tr["rmse_heading"] < 0.5


def test_report_section_renders(excerpt):
    from relloc_sim.mrclam_relpose import markdown_relpose

    text = "\n".join(markdown_relpose(excerpt))
    assert "relative_pose_node" in text and "ANEES" in text
