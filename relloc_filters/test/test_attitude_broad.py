"""BROAD metric (closed forms, no data) and the filters on short BROAD segments
(skipped with a message when ../shared/data/broad is absent)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from relloc_filters.core.attitude.broad import broad_noise, evaluate_trial, load_trial, segment
from relloc_filters.core.attitude.evaluate import attitude_errors
from relloc_filters.core.attitude.rincf import ROBUST_EXTENSIONS, Rincf
from relloc_filters.geometry import quat_wxyz_exp, quat_wxyz_from_rpy, quat_wxyz_multiply

BROAD = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "broad"
if not BROAD.is_dir():
    BROAD = Path("/work/shared/data/broad")


def _refs(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([quat_wxyz_from_rpy(*rng.uniform(-1.0, 1.0, 3)) for _ in range(n)])


def test_metric_closed_forms() -> None:
    q_ref = _refs(50, 1)
    yaw = quat_wxyz_exp([0.0, 0.0, math.radians(10.0)])
    tilt = quat_wxyz_exp([math.radians(5.0), 0.0, 0.0])
    q_yaw = np.array([quat_wxyz_multiply(yaw, q) for q in q_ref])
    m = attitude_errors(q_yaw, q_ref, compensate_heading=False)
    assert m["total_rmse_deg"] == pytest.approx(10.0)
    assert m["heading_rmse_deg"] == pytest.approx(10.0)
    assert m["inclination_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
    m = attitude_errors(q_yaw, q_ref, compensate_heading=True)
    assert m["total_rmse_deg"] == pytest.approx(0.0, abs=1e-5)
    assert m["heading_offset_deg"] == pytest.approx(10.0)
    q_tilt = np.array([quat_wxyz_multiply(tilt, q) for q in q_ref])
    m = attitude_errors(q_tilt, q_ref, compensate_heading=True)
    assert m["inclination_rmse_deg"] == pytest.approx(5.0)
    assert m["heading_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
    # NaN reference rows are ignored; the mask selects rows; sign of q is irrelevant.
    q_ref2 = q_ref.copy()
    q_ref2[::7] = np.nan
    mask = np.arange(50) >= 10
    m = attitude_errors(-q_tilt, q_ref2, mask, compensate_heading=True)
    assert m["total_rmse_deg"] == pytest.approx(5.0)


needs_broad = pytest.mark.skipif(
    not BROAD.is_dir(), reason=f"BROAD data not found at {BROAD} (../shared/data/broad)"
)


@pytest.mark.data
@needs_broad
@pytest.mark.parametrize(
    ("trial", "seconds", "bounds"),
    [
        ("01_undisturbed_slow_rotation_A", 90.0, {"thesis": (3.2, 1.8), "robust": (3.8, 1.8)}),
        ("06_undisturbed_fast_rotation_A", 90.0, {"thesis": (5.7, 2.6), "robust": (4.8, 1.3)}),
    ],
    ids=["trial01", "trial06"],
)
def test_rincf_on_broad_segment(
    trial: str, seconds: float, bounds: dict[str, tuple[float, float]]
) -> None:
    """First 90 s (≈ 80 s scored) of two design trials, BROAD 9D metric: bounds on the
    official total RMSE and on the total after heading-offset removal (measured 2.56/1.44,
    3.03/1.42 on trial 01 and 4.57/2.06, 3.84/1.01 on trial 06)."""
    tr = segment(load_trial(BROAD / f"{trial}.mat"), seconds)
    noise = broad_noise(tr.sampling_rate)
    for name, f in {
        "thesis": Rincf(noise),
        "robust": Rincf(noise, acc_heading_compensation=True, extensions=ROBUST_EXTENSIONS),
    }.items():
        m, run = evaluate_trial(f, tr)
        assert run.rejected == 0
        official, aligned = bounds[name]
        assert m["total_rmse_deg"] < official, f"{trial} {name}: {m}"
        assert m["total_hc_rmse_deg"] < aligned, f"{trial} {name}: {m}"


def _write_tiny_trial(path: Path, n: int = 40, *, extra_info: bool = True) -> None:
    """A small synthetic trial in BROAD's layout (MAT v5), ``info`` last as in BROAD."""
    import scipy.io

    rng = np.random.default_rng(3)
    d = {
        "imu_gyr": rng.normal(0.0, 0.01, (n, 3)),
        "imu_acc": np.tile([0.0, 0.0, 9.81], (n, 1)),
        "imu_mag": np.tile([0.0, 20.0, -40.0], (n, 1)),
        "opt_quat": np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        "sampling_rate": np.array([[100.0]]),
        "movement": np.ones((n, 1), dtype=bool),
    }
    if extra_info:
        d["info"] = "x" * 4000
    scipy.io.savemat(str(path), d, do_compression=False)


def test_loader_tolerates_truncated_info_and_skips_bad_files(tmp_path: Path) -> None:
    """A trailing `info` cut short does not matter; an empty file and a file cut inside
    the sensor data are skipped with one line each; the good trials load."""
    from relloc_filters.core.attitude.broad import (
        BroadLoadError,
        load_all,
        load_trial,
        try_load_trial,
    )

    _write_tiny_trial(tmp_path / "01_good.mat")
    _write_tiny_trial(tmp_path / "02_cut_info.mat")
    raw = (tmp_path / "02_cut_info.mat").read_bytes()
    (tmp_path / "02_cut_info.mat").write_bytes(raw[:-1000])  # inside the 4000-char info
    (tmp_path / "03_empty.mat").write_bytes(b"")
    (tmp_path / "04_cut_data.mat").write_bytes(raw[: len(raw) // 4])
    tr = load_trial(tmp_path / "02_cut_info.mat")
    assert tr.gyro.shape == (40, 3) and tr.sampling_rate == 100.0
    with pytest.raises(BroadLoadError, match="empty"):
        load_trial(tmp_path / "03_empty.mat")
    with pytest.raises(BroadLoadError, match="04_cut_data"):
        load_trial(tmp_path / "04_cut_data.mat")
    import io

    log = io.StringIO()
    assert try_load_trial(tmp_path / "03_empty.mat", log=log) is None
    trials = load_all(tmp_path, log=log)
    assert [t.name for t in trials] == ["01_good", "02_cut_info"]
    lines = log.getvalue().splitlines()
    assert len(lines) == 3 and all(line.startswith("skipping BROAD trial") for line in lines)


def test_bench_runs_on_folder_with_bad_files(tmp_path: Path) -> None:
    """`bench_attitude --broad DIR` on a folder with a truncated and an empty file: the
    readable trials are benchmarked, the others skipped, no abort."""
    from relloc_filters import bench_attitude

    _write_tiny_trial(tmp_path / "01_good.mat", n=300)
    raw = (tmp_path / "01_good.mat").read_bytes()
    (tmp_path / "02_cut_info.mat").write_bytes(raw[:-1000])
    (tmp_path / "03_empty.mat").write_bytes(b"")
    res = bench_attitude.run_broad(tmp_path, ["rincf"], seconds=None, trials=None, jobs=1)
    assert res["trials"] == ["01_good", "02_cut_info"]
    assert res["skipped"] == ["03_empty"]
    assert math.isfinite(res["average"]["rincf"]["total_rmse_deg"])


def test_cross_validation_selects_out_of_fold() -> None:
    """Leave-one-group-out: each fold is scored with the candidate best on the other
    folds; in-sample uses the candidate best on all trials."""
    from relloc_filters.cv_attitude import cross_validate, fold_of

    assert fold_of("28_x", ("all_trials", "disturbed", "stationary_magnet")) == "stationary_magnet"
    assert fold_of("01_x", ("all_trials", "undisturbed", "rotation", "slow")) == "rotation"
    assert fold_of("99_x", ()) == "99_x"
    folds = {"a1": "A", "a2": "A", "b1": "B", "c1": "C"}
    # candidate "p" is best on A and B and over all trials, "q" on C
    tot = {
        "p": {"a1": 1.0, "a2": 1.0, "b1": 1.0, "c1": 3.0},
        "q": {"a1": 2.0, "a2": 2.0, "b1": 2.0, "c1": 0.5},
    }
    res = {
        k: {t: {"total_rmse_deg": v, "total_hc_rmse_deg": v / 2} for t, v in d.items()}
        for k, d in tot.items()
    }
    cv = cross_validate(res, folds)
    assert cv["best_in_sample"] == "p" and cv["in_sample_total_rmse_deg"] == pytest.approx(1.5)
    # fold A: train b1, c1 -> q (1.25 vs 2); fold B: train a*, c1 -> q (1.5 vs 5/3); C -> p
    assert cv["chosen_per_fold"] == {"A": "q", "B": "q", "C": "p"}
    assert cv["cv_total_rmse_deg"] == pytest.approx((2.0 + 2.0 + 2.0 + 3.0) / 4)
    assert cv["cv_total_hc_rmse_deg"] == pytest.approx((2.0 + 2.0 + 2.0 + 3.0) / 8)
