"""The evaluation protocol of relloc_sim.mrclam_eval: noise figures never fit on the data scored.

The data-dependent tests skip without ../shared/data (MRCLAM dataset 6).
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from relloc_sim import mrclam_eval as me

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
if not DATA.is_dir():
    DATA = Path("/work/shared/data/mrclam/MRCLAM_Dataset6")
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"MRCLAM dataset 6 not at {DATA}")


def test_another_recording_is_scored_with_the_shipped_figures() -> None:
    """A held-out sub-dataset given alone: shipped figures, all of it scored, out of sample."""
    ds = SimpleNamespace(path="/x/MRCLAM_Dataset7", start_time=1.0e9, end_time=1.0e9 + 800.0)
    (p,) = me.protocols(ds)
    assert p.calib is me.SHIPPED_CALIBRATION and p.score_window is None
    assert not p.in_sample and "out of sample" in p.statement
    with pytest.raises(ValueError):
        me.protocols(ds, calibration="shipped", split="first")


def test_shipped_figures_are_the_selfloc_node_defaults() -> None:
    """The product path is the evaluated path: selfloc_node.yaml carries the same figures."""
    y = yaml.safe_load((ROOT / "relloc_fuser/config/selfloc_node.yaml").read_text())
    node = y["/**"]["ros__parameters"]
    slp = me.SHIPPED_CALIBRATION.landmark_params(0.999, 0)
    for name in ("q_omega", "q_v_per_m", "q_omega_per_rad", "sigma_range", "sigma_bearing"):
        assert math.isclose(getattr(slp, name), node[name], rel_tol=0.03), name
    assert math.isclose(node["range_sigma_per_m"], slp.range_sigma_per_m, rel_tol=0.03)
    assert math.isclose(node["odom_latency"], me.SHIPPED_CALIBRATION.latency)


@needs_data
def test_dataset6_default_is_the_half_split_both_ways_and_shipped_is_its_calibration() -> None:
    from relloc_sim.mrclam.loader import load_dataset

    ds = load_dataset(DATA)
    assert me.same_recording(ds, me.SHIPPED_SOURCE_START)
    runs = me.protocols(ds)
    assert [p.name for p in runs] == ["calib_first", "calib_second"]
    half = 0.5 * (ds.end_time - ds.start_time)
    assert runs[0].score_window == (half, ds.end_time - ds.start_time + 1.0)
    assert runs[1].score_window == (0.0, half)
    assert "[0s,450s)" in runs[0].calib.source and "[450s," in runs[1].calib.source
    assert not any(p.in_sample for p in runs)
    # the shipped constant is calibrate() on all of dataset 6 (4 significant digits)
    full = me.calibrate(ds)
    for k, v in vars(me.SHIPPED_CALIBRATION).items():
        if k != "source":
            assert math.isclose(v, getattr(full, k), rel_tol=2e-3, abs_tol=1e-12), k
    (p,) = me.protocols(ds, calibration="shipped")
    assert p.in_sample and "IN-SAMPLE" in p.statement
    (p,) = me.protocols(ds, calibration=str(DATA))
    assert p.in_sample
