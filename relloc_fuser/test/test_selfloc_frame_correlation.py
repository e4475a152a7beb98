"""calibration.frame_correlation / frame_inflation: errors shared by the sightings of one frame."""

from __future__ import annotations

import numpy as np

from relloc_fuser.selfloc import calibration as cal


def _frames(rho: float, n_frames: int = 4000, seed: int = 0):
    """Two observers, 1-3 landmarks per frame at 5 Hz, error = common + own part."""
    rng = np.random.default_rng(seed)
    t, obs, tgt, e = [], [], [], []
    for o in (1, 2):
        for k in range(n_frames):
            n = int(rng.integers(1, 4))
            c = rng.normal(0.0, np.sqrt(rho))
            for m, j in enumerate(rng.choice(np.arange(6, 21), n, replace=False)):
                t.append(0.2 * k + 1e-3 * m)  # one frame: within a few ms
                obs.append(o)
                tgt.append(j)
                e.append(c + rng.normal(0.0, np.sqrt(1.0 - rho)))
    order = np.argsort(t, kind="stable")
    return tuple(np.asarray(a, float)[order] for a in (t, obs, tgt, e))


def test_frame_correlation_recovers_the_common_part_and_the_frame_size() -> None:
    rho, n_bar = cal.frame_correlation(*_frames(0.6))
    assert abs(rho - 0.6) < 0.05
    assert abs(n_bar - 2.0) < 0.05
    rho0, _ = cal.frame_correlation(*_frames(0.0))
    assert abs(rho0) < 0.05


def test_frame_inflation_is_the_information_of_an_equicorrelated_frame() -> None:
    # n sightings with correlation rho: the information of their mean is n / (1 + (n-1) rho)
    n, rho = 3, 0.5
    C = (1 - rho) * np.eye(n) + rho * np.ones((n, n))
    info = float(np.ones(n) @ np.linalg.solve(C, np.ones(n)))
    assert np.isclose(n / cal.frame_inflation(rho, n), info)
    assert cal.frame_inflation(-0.3, 2.0) == 1.0 and cal.frame_inflation(0.9, 1.0) == 1.0
