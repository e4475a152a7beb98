"""The camera's bearing-dependent range bias (SelfLocParams.range_bias): fit and correction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relloc_fuser.selfloc import calibration as cal
from relloc_fuser.selfloc.ekf import REJECTED, LandmarkEKF, SelfLocParams
from relloc_fuser.selfloc.models import range_bearing

BIAS = (0.034, -0.0034, -0.46)  # MRCLAM 6's camera: 8-10 % short at |α| ≈ 0.55 rad


def test_fit_recovers_the_bias_despite_misreads():
    rng = np.random.default_rng(3)
    r = rng.uniform(1.0, 6.0, 4000)
    a = rng.uniform(-0.6, 0.6, 4000)
    meas = (
        r * (1.0 + BIAS[0] + BIAS[1] * a + BIAS[2] * a * a) * (1 + 0.01 * rng.standard_normal(4000))
    )
    meas[:100] *= 0.5  # misread / occluded targets
    c = cal.range_bearing_bias(r, meas, a)
    assert np.allclose(c, BIAS, atol=(2e-3, 2e-3, 6e-3))
    back = cal.correct_range(meas[100:], a[100:], c)
    assert np.std(back / r[100:] - 1.0) < 0.011  # only the white 1 % is left


def test_params_validate_and_correct():
    p = SelfLocParams(range_bias=[0.03, 0.0, -0.5])  # type: ignore[arg-type]
    assert p.range_bias == (0.03, 0.0, -0.5)
    assert math.isclose(p.corrected_range(1.03, 0.0), 1.0)
    assert math.isclose(p.corrected_range(0.905, 0.5), 1.0)
    # beyond the fitted field of view the bias at its edge (0.7 rad), not the quadratic's
    assert math.isclose(p.corrected_range(1.0, 2.5), p.corrected_range(1.0, 0.7))
    assert math.isnan(SelfLocParams(range_bias=(-0.95, 0.0, 0.0)).corrected_range(1.0, 0.0))
    with pytest.raises(ValueError):
        SelfLocParams(range_bias=(0.0, math.nan, 0.0))
    with pytest.raises(ValueError):
        SelfLocParams(range_bias=(0.0, 0.0))  # type: ignore[arg-type]


def _static_run(params: SelfLocParams) -> tuple[np.ndarray, LandmarkEKF]:
    """A robot at rest at g among 4 landmarks that it sees at ±0.5 rad and 0 (biased ranges)."""
    g = np.array([0.0, 0.0, 0.0])
    lm = {6: (3.0, 1.64), 7: (3.0, -1.64), 8: (4.0, 0.0), 9: (2.5, 0.0)}
    ekf = LandmarkEKF(
        lm, params, initial_pose=(g + np.array([0.1, -0.1, 0.02]), np.diag([0.04, 0.04, 0.01]))
    )
    rng = np.random.default_rng(0)
    t = 0.0
    for _ in range(300):
        t += 0.1
        ekf.odometry(t, 0.0, 0.0)
        for j, m in lm.items():
            z, _, _ = range_bearing(g, np.asarray(m))
            a = float(z[1])
            rm = z[0] * (1 + BIAS[0] + BIAS[1] * a + BIAS[2] * a * a) + 0.01 * rng.standard_normal()
            ekf.sighting(t, j, rm, a + 0.002 * rng.standard_normal())
    return g, ekf


def test_the_filter_divides_the_bias_out():
    base = SelfLocParams(q_v=1e-6, q_omega=1e-6, sigma_range=0.03, sigma_bearing=0.01)
    g, with_bias = _static_run(SelfLocParams(**{**base.as_dict(), "range_bias": BIAS}))
    _, without = _static_run(base)
    e_with = float(np.hypot(*(with_bias.x[:2] - g[:2])))
    e_without = float(np.hypot(*(without.x[:2] - g[:2])))
    assert e_with < 0.01 < 0.05 < e_without  # ~10 cm off without: the edge landmarks read short
    assert with_bias.rejected.get("gate", 0) == 0


def test_a_range_the_bias_model_cannot_correct_is_rejected():
    ekf = LandmarkEKF({6: (1.0, 0.0)}, SelfLocParams(range_bias=(-0.95, 0.0, 0.0)))
    out = ekf.sighting(0.0, 6, 1.0, 0.0)
    assert out.status == REJECTED and out.reason == "bad_range"
