"""MRCLAM dataset 6: robot-to-robot and landmark residuals against Vicon truth.

Needs ../shared/data/mrclam/MRCLAM_Dataset6 (skips with a message when absent).
The numbers are printed (``pytest -s``) and asserted to be plausible for the
dataset's monocular camera (Leung et al., IJRR 2011).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest

from relloc_sim.mrclam import importer
from relloc_sim.mrclam.loader import load_dataset, wrap_angle
from relloc_sim.mrclam.residuals import (
    compute_residuals,
    count_measurements,
    outlier_mask,
    residual_stats,
)

#: ../shared/data next to the repository, unless RELLOC_MRCLAM_DIR says otherwise.
DATA = Path(
    os.environ.get(
        'RELLOC_MRCLAM_DIR',
        Path(__file__).resolve().parents[3] / 'shared' / 'data' / 'mrclam' / 'MRCLAM_Dataset6',
    )
)

pytestmark = [
    pytest.mark.data,
    pytest.mark.skipif(
        not (DATA / 'Barcodes.dat').exists(),
        reason=f'MRCLAM dataset 6 not found at {DATA} (set RELLOC_MRCLAM_DIR); skipping',
    ),
]


@pytest.fixture(scope='module')
def dataset():
    return load_dataset(DATA)


def test_loader_shapes_and_barcode_mapping(dataset):
    assert sorted(dataset.robots) == [1, 2, 3, 4, 5]
    assert len(dataset.landmarks) == 15
    assert dataset.barcodes[5] == 1 and dataset.barcodes[25] == 20
    duration = dataset.end_time - dataset.start_time
    assert 700.0 < duration < 1000.0
    for r in dataset.robots.values():
        assert np.all(np.diff(r.truth_t) >= 0) and np.all(np.diff(r.odom_t) >= 0)
        assert r.truth_xy.shape == (r.truth_t.size, 2)
        known = r.meas_subject > 0
        # every known subject is the Barcodes.dat image of its barcode
        inv = {s: b for b, s in dataset.barcodes.items()}
        assert all(
            inv[int(s)] == int(b) for s, b in zip(r.meas_subject[known], r.meas_barcode[known])
        )
        assert known.mean() > 0.99


def test_robot_to_robot_residuals_are_plausible(dataset):
    res = compute_residuals(dataset, 'robots')
    stats = residual_stats(res, count_measurements(dataset, 'robots'))
    print('\nMRCLAM6 robot-to-robot residuals vs Vicon:', json.dumps(stats.as_dict(), indent=1))
    assert stats.n_evaluated > 0.9 * stats.n_measurements > 3000
    assert stats.range_median_abs < 0.1
    assert abs(stats.range_median) < 0.05
    assert stats.bearing_median_abs < np.deg2rad(1.0)
    assert abs(stats.bearing_median) < np.deg2rad(0.5)
    assert 0.0 < stats.outlier_fraction < 0.10
    # the importer's documented noise figures match the inlier spread (within 25 %)
    assert stats.range_std_inlier == pytest.approx(importer.ROBOT_RANGE_SIGMA, rel=0.25)
    assert stats.bearing_std_inlier == pytest.approx(importer.ROBOT_BEARING_SIGMA, rel=0.25)
    # residuals of a wrong mapping (e.g. target shifted to another robot) are not plausible
    wrong = compute_residuals_with_shuffled_targets(dataset)
    assert np.median(np.abs(wrong)) > 1.0


def compute_residuals_with_shuffled_targets(dataset) -> np.ndarray:
    """Range residuals when every robot target j is replaced by j % 5 + 1 (a broken mapping)."""
    out = []
    for obs_id, r in dataset.robots.items():
        sel = (r.meas_subject >= 1) & (r.meas_subject <= 5) & (r.meas_subject != obs_id)
        for j in np.unique(r.meas_subject[sel]):
            wrong = int(j) % 5 + 1
            if wrong == obs_id:
                wrong = wrong % 5 + 1
            m = sel & (r.meas_subject == j)
            p_l, _, ok_l = r.truth_at(r.meas_t[m])
            p_j, _, ok_j = dataset.robots[wrong].truth_at(r.meas_t[m])
            ok = ok_l & ok_j
            out.append(r.meas_range[m][ok] - np.linalg.norm(p_j - p_l, axis=1)[ok])
    return np.concatenate(out)


def test_landmark_residuals_are_plausible(dataset):
    res = compute_residuals(dataset, 'landmarks')
    stats = residual_stats(res, count_measurements(dataset, 'landmarks'))
    print('\nMRCLAM6 landmark residuals vs Vicon/survey:', json.dumps(stats.as_dict(), indent=1))
    assert stats.n_evaluated > 10000
    assert stats.range_median_abs < 0.15
    assert stats.bearing_median_abs < np.deg2rad(1.0)
    assert stats.outlier_fraction < 0.05
    assert stats.range_std_inlier == pytest.approx(importer.LANDMARK_RANGE_SIGMA, rel=0.25)
    assert stats.bearing_std_inlier == pytest.approx(importer.LANDMARK_BEARING_SIGMA, rel=0.25)


def test_world_tracks_give_relative_truth_consistent_with_measurements(dataset):
    """Residuals formed through eval.relative_truth agree with the residual module's."""
    from relloc_sim.eval.series import relative_truth
    from relloc_sim.mrclam.loader import world_tracks

    tracks = world_tracks(dataset)
    r3 = dataset.robots[3]
    sel = r3.meas_subject == 5
    rel = relative_truth(tracks[3], tracks[5], r3.meas_t[sel])
    rng_res = r3.meas_range[sel] - np.linalg.norm(rel.p, axis=1)
    brg_res = wrap_angle(r3.meas_bearing[sel] - np.arctan2(rel.p[:, 1], rel.p[:, 0]))
    res = compute_residuals(dataset, 'robots')
    m = (res.observer == 3) & (res.target == 5)
    assert np.median(np.abs(rng_res)) == pytest.approx(
        np.median(np.abs(res.range_res[m])), abs=0.01
    )
    assert np.median(np.abs(brg_res)) == pytest.approx(
        np.median(np.abs(res.bearing_res[m])), abs=0.002
    )


def test_outlier_gate_flags_injected_outliers(dataset):
    res = compute_residuals(dataset, 'robots')
    base = outlier_mask(res)
    rng = np.random.default_rng(7)
    idx = rng.choice(np.flatnonzero(~base), size=50, replace=False)
    bad = res.bearing_res.copy()
    bad[idx] = wrap_angle(bad[idx] + 0.5)
    res2 = dataclasses.replace(res, bearing_res=bad)
    assert outlier_mask(res2)[idx].all()


def test_imported_bag_of_dataset6_residuals(dataset, tmp_path):
    """The residuals graded from the importer's bag of the whole run equal the text files'."""
    from relloc_sim.mrclam.loader import dataset_from_bag

    path = tmp_path / 'mrclam6'
    # Vicon at 50 Hz is plenty for interpolation at camera times; odometry thinned to 1 Hz
    importer.import_dataset(dataset, path, truth_rate=50.0, odom_rate=1.0)
    from_bag = dataset_from_bag(path)
    assert sorted(from_bag.robots) == [1, 2, 3, 4, 5] and len(from_bag.landmarks) == 15
    res = compute_residuals(from_bag, 'robots')
    stats = residual_stats(res, count_measurements(from_bag, 'robots'))
    print('\nMRCLAM6 bag robot-to-robot residuals:', json.dumps(stats.as_dict(), indent=1))
    ref = residual_stats(
        compute_residuals(dataset, 'robots'), count_measurements(dataset, 'robots')
    )
    assert stats.n_measurements == ref.n_measurements
    assert abs(stats.n_evaluated - ref.n_evaluated) <= 0.02 * ref.n_evaluated
    assert stats.range_median_abs < 0.1
    assert stats.range_median_abs == pytest.approx(ref.range_median_abs, abs=0.005)
    assert stats.bearing_median_abs == pytest.approx(ref.bearing_median_abs, abs=0.001)
    assert stats.outlier_fraction == pytest.approx(ref.outlier_fraction, abs=0.01)
