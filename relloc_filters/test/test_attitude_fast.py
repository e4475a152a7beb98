"""RincfFast (scalar floats) against the numpy reference Rincf: the same attitude to 1e-9
rad and the same bias, flags and rejections on a recording that exercises every branch
(motion, a magnetic disturbance, platform acceleration, rest, bad samples); the adaptive
magnetic-disturbance detector; the per-update cost. Seeded, a few seconds."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest

from relloc_filters.core.attitude.base import InvalidSample
from relloc_filters.core.attitude.evaluate import run_filter
from relloc_filters.core.attitude.model import AttitudeNoise, mag_reference
from relloc_filters.core.attitude.rate_cases import RateCaseSensors, simulate_rate_case
from relloc_filters.core.attitude.rincf import ROBUST_EXTENSIONS, Rincf, RincfExtensions
from relloc_filters.core.attitude.rincf_fast import COMPILED, MagDisturbance, RincfFast
from relloc_filters.geometry import quat_wxyz_exp, quat_wxyz_multiply, quat_wxyz_to_rotmat


def _recording(seed: int = 4):
    """20 s of §4.4.3 case 1 with a 3 s magnet (+30 µT), 2 s of +3 m/s² platform
    acceleration, then 6 s at rest; two NaN samples and a repeated stamp."""
    data = simulate_rate_case(1, duration=20.0, sensors=RateCaseSensors(), seed=seed)
    rng = np.random.default_rng(seed)
    gyro, acc, mag = data.gyro.copy(), data.acc.copy(), data.mag.copy()
    mag[500:800] += np.array([30.0, 0.0, 0.0])
    acc[1000:1200] += np.array([3.0, 0.0, 0.0])
    n_rest = 600
    gyro = np.vstack([gyro, 0.01 + rng.normal(0.0, 0.005, (n_rest, 3))])
    acc = np.vstack([acc, acc[-1] + rng.normal(0.0, 0.05, (n_rest, 3))])
    mag = np.vstack([mag, mag[-1] + rng.normal(0.0, 0.5, (n_rest, 3))])
    t = np.arange(len(gyro)) / 100.0
    gyro[300] = np.nan
    acc[301] = 0.0
    t[1500] = t[1499]
    return RateCaseSensors().noise(), t, gyro, acc, mag


CONFIGS = {
    "thesis": {},
    "full_gain": {"selective": False},
    "robust": {"acc_heading_compensation": True, "extensions": ROBUST_EXTENSIONS},
    "gated": {
        "extensions": RincfExtensions(acc_gate=1.0, mag_norm_tol=0.1, rest_bias=True),
    },
}


def _angle(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Row-wise rotation angle [rad] between two (N, 4) quaternion arrays (precise near 0)."""
    w = np.sum(q_a * q_b, axis=1)
    q_b = q_b * np.sign(w)[:, None]
    return 4.0 * np.arcsin(np.clip(0.5 * np.linalg.norm(q_a - q_b, axis=1), 0.0, 1.0))


@pytest.mark.parametrize("name", list(CONFIGS))
def test_fast_equals_reference(name: str) -> None:
    noise, t, gyro, acc, mag = _recording()
    kw = CONFIGS[name]
    ref = run_filter(Rincf(noise, **kw), t, gyro, acc, mag)
    batch = RincfFast(noise, **kw).run(t, gyro, acc, mag)
    single = run_filter(RincfFast(noise, **kw), t, gyro, acc, mag)
    for run in (batch, single):
        assert run.rejected == ref.rejected == 3
        assert float(_angle(run.q_wxyz, ref.q_wxyz).max()) < 1e-9
        assert float(np.abs(run.gyro_bias - ref.gyro_bias).max()) < 1e-9
        assert np.array_equal(run.mag_disturbed, ref.mag_disturbed)
    if kw.get("extensions") is not None and kw["extensions"].mag_norm_tol is not None:
        assert ref.mag_disturbed[520:790].mean() > 0.8  # the gates did fire


def test_fast_equals_reference_with_odometry_compensation_flag() -> None:
    """acc_compensated toggled per sample (as AttitudeService does with odometry)."""
    noise, t, gyro, acc, mag = _recording()
    kw = CONFIGS["robust"]
    ref, fast = Rincf(noise, **kw), RincfFast(noise, **kw)
    worst = 0.0
    for k in range(len(t)):
        ref.acc_compensated = fast.acc_compensated = 800 <= k < 1100
        try:
            e_r = ref.update(t[k], gyro[k], acc[k], mag[k])
        except InvalidSample as e:
            with pytest.raises(InvalidSample, match=e.reason):
                fast.update(t[k], gyro[k], acc[k], mag[k])
            continue
        e_f = fast.update(t[k], gyro[k], acc[k], mag[k])
        worst = max(worst, float(_angle(e_r.q_wxyz[None], e_f.q_wxyz[None])[0]))
        assert e_f.mag_used == e_r.mag_used and e_f.mag_disturbed == e_r.mag_disturbed
        np.testing.assert_allclose(e_f.covariance, e_r.covariance, rtol=1e-12)
    assert worst < 1e-9


#: the node's preset: adaptive magnetic-disturbance detector (RincfFast only, no reference)
ADAPTIVE = {
    "acc_heading_compensation": True,
    "extensions": replace(ROBUST_EXTENSIONS, mag_norm_tol=None, mag_dip_tol=None),
    "mag_disturbance": MagDisturbance(norm_tol=0.1, dip_tol=math.radians(5.0)),
}


@pytest.mark.parametrize("name", [*CONFIGS, "adaptive"])
def test_compiled_step_equals_python_step(name: str) -> None:
    """The compiled step (_rincf_kernel.c, built with the package) against the Python step
    on every branch: batch (its C loop) and per call with the odometry-compensation flag
    toggled. Expected bit-identical (same operations, no fused multiply-add); 1e-12 rad."""
    assert COMPILED, "relloc_filters' _rincf_kernel was not built (C compiler missing?)"
    noise, t, gyro, acc, mag = _recording()
    kw = CONFIGS[name] if name in CONFIGS else ADAPTIVE
    py, c = RincfFast(noise, compiled=False, **kw), RincfFast(noise, compiled=True, **kw)
    assert py.kernel is None and c.kernel is not None
    for f in (py, c):
        for k in range(len(t)):
            f.acc_compensated = 800 <= k < 1100
            try:
                f.update(t[k], gyro[k], acc[k], mag[k])
            except InvalidSample:
                pass
    assert float(_angle(py.q_wxyz[None], c.q_wxyz[None])[0]) < 1e-12
    np.testing.assert_allclose(c.gyro_bias, py.gyro_bias, rtol=0.0, atol=1e-14)
    assert c.rest_duration == py.rest_duration
    assert c.heading_gain == py.heading_gain
    run_py = RincfFast(noise, compiled=False, **kw).run(t, gyro, acc, mag)
    run_c = RincfFast(noise, compiled=True, **kw).run(t, gyro, acc, mag)
    assert run_c.rejected == run_py.rejected == 3
    assert float(_angle(run_c.q_wxyz, run_py.q_wxyz).max()) < 1e-12
    assert float(np.abs(run_c.gyro_bias - run_py.gyro_bias).max()) < 1e-14
    assert np.array_equal(run_c.mag_disturbed, run_py.mag_disturbed)
    if name == "adaptive":
        assert run_c.mag_disturbed[520:790].mean() > 0.8  # the detector did fire


def test_compiled_step_rejects_bad_buffers() -> None:
    """The kernel checks its state/parameter buffers (a layout mismatch is an error)."""
    from array import array

    from relloc_filters.core.attitude import _rincf_kernel

    f = RincfFast(AttitudeNoise(sample_rate=100.0), compiled=True)
    with pytest.raises(ValueError, match="state"):
        _rincf_kernel.step(array("d", [0.0] * 3), f._P, 0.01, [0.0] * 3, [0.0, 0.0, 9.8], None, 0)
    with pytest.raises(ValueError, match="3-sequence"):
        _rincf_kernel.step(f._S, f._P, 0.01, [0.0] * 2, [0.0, 0.0, 9.8], None, 0)


def test_fast_estimate_is_a_regular_frozen_estimate() -> None:
    """The estimate built without the dataclass __init__ equals one built with it, is
    frozen, and owns its arrays (a later update does not change it)."""
    import dataclasses

    from relloc_filters.core.attitude.model import AttitudeEstimate

    f = RincfFast(AttitudeNoise(sample_rate=100.0))
    f.update(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 9.8], [0.0, 20.0, -30.0])
    est = f.update(0.01, [0.1, 0.0, 0.0], [0.0, 0.0, 9.8], [0.0, 20.0, -30.0])
    same = AttitudeEstimate(**{k.name: getattr(est, k.name) for k in dataclasses.fields(est)})
    assert est == same and est.mag_used and not est.mag_disturbed
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.t = 1.0  # type: ignore[misc]
    q = est.q_wxyz.copy()
    f.update(0.02, [0.5, 0.0, 0.0], [0.0, 0.0, 9.8], [0.0, 20.0, -30.0])
    assert np.array_equal(est.q_wxyz, q)
    assert dataclasses.replace(est, covariance=None).covariance is None


def test_fast_rejects_like_reference() -> None:
    f = RincfFast(AttitudeNoise(sample_rate=100.0))
    f.update(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 9.8], [0.0, 20.0, -30.0])
    for args, reason in [
        ((0.01, [math.nan, 0.0, 0.0], [0.0, 0.0, 9.8]), "nan_imu"),
        ((0.01, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]), "zero_acc"),
        ((0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 9.8]), "out_of_order"),
        ((0.01, [1e200, 0.0, 0.0], [0.0, 0.0, 9.8]), "nan_imu"),
    ]:
        with pytest.raises(InvalidSample, match=reason):
            f.update(*args)
    est = f.update(0.01, [0.0, 0.0, 0.0], [0.0, 0.0, 9.8], [math.nan, 0.0, 0.0])
    assert not est.mag_used  # a bad magnetometer sample only drops the magnetometer


def _static_heading_run(det: MagDisturbance, seconds: float, magnet: tuple[float, float]):
    """Still sensor, level, 100 Hz; heading truth 0; a +25 µT magnet along body x during
    ``magnet`` = (start, end) [s]; gyro bias 0.002 rad/s about z unknown to the filter."""
    fs = 100.0
    n = int(seconds * fs)
    rng = np.random.default_rng(7)
    b_e = 45.0 * mag_reference(math.radians(60.0))
    t = np.arange(n) / fs
    gyro = np.array([0.0, 0.0, 0.002]) + rng.normal(0.0, 0.002, (n, 3))
    acc = np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.05, (n, 3))
    mag = b_e + rng.normal(0.0, 0.3, (n, 3))
    on = (t >= magnet[0]) & (t < magnet[1])
    mag[on] += np.array([25.0, 0.0, 0.0])
    noise = AttitudeNoise(sample_rate=fs, mag_field_norm=45.0)
    f = RincfFast(noise, acc_heading_compensation=True, mag_disturbance=det)
    run = f.run(t, gyro, acc, mag)
    heading = np.degrees(2.0 * np.arctan2(run.q_wxyz[:, 3], run.q_wxyz[:, 0]))
    return t, heading, run, on, f


def test_mag_disturbance_holds_heading_and_reconverges_bounded() -> None:
    """A magnet for 10 s: every magnet sample flagged, heading held on the gyro (the
    undetected magnet would pull it by atan(25/22.5) ≈ 48°), re-convergence after it at no
    more than the capped rate."""
    det = MagDisturbance()
    t, heading, run, on, _ = _static_heading_run(det, 40.0, (10.0, 20.0))
    assert run.mag_disturbed[on].mean() > 0.99
    assert not run.mag_disturbed[(t > 2.0) & ~on].any()
    during = np.abs(heading[on]).max()
    assert during < 2.0, during  # gyro hold: the bias (0.1°/s, partly estimated) only
    rate = np.abs(np.diff(heading)) * 100.0
    assert rate[t[1:] > 20.0].max() <= math.degrees(det.recovery_rate_max) + 0.5  # cap [deg/s]
    assert abs(heading[-1]) < min(1.0, abs(heading[on][-1]))  # re-converging (slow bias)


def test_mag_disturbance_adopts_a_new_homogeneous_field() -> None:
    """Started inside a permanently different but homogeneous field (norm 45 → 55 µT after
    1 s, rotating so that the field is seen constant under rotation): after new_field_time
    it becomes the reference and the magnetometer is used again."""
    fs = 100.0
    n = 4000
    rng = np.random.default_rng(2)
    t = np.arange(n) / fs
    w = 0.5 * np.sin(2 * math.pi * 0.1 * t)  # yaw rate [rad/s]
    q = np.array([1.0, 0.0, 0.0, 0.0])
    gyro = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    mag = np.zeros((n, 3))
    for k in range(n):
        R = quat_wxyz_to_rotmat(q)
        field = (45.0 if t[k] < 1.0 else 55.0) * mag_reference(math.radians(60.0))
        gyro[k] = [0.0, 0.0, w[k]]
        acc[k] = R.T @ np.array([0.0, 0.0, 9.81])
        mag[k] = R.T @ field + rng.normal(0.0, 0.2, 3)
        q = quat_wxyz_multiply(q, quat_wxyz_exp([0.0, 0.0, w[k] / fs]))
    det = MagDisturbance(new_field_time=10.0)
    runs = []
    for compiled in (True, False):  # the C loop and the Python step alike
        f = RincfFast(
            AttitudeNoise(sample_rate=fs, mag_field_norm=45.0),
            mag_disturbance=det,
            compiled=compiled,
        )
        run = f.run(t, gyro, acc, mag)
        assert run.mag_disturbed[(t > 1.1) & (t < 10.0)].all()
        assert not run.mag_disturbed[t > 13.0].any()
        assert f.new_fields == 1
        runs.append(run)
    assert np.array_equal(runs[0].q_wxyz, runs[1].q_wxyz)


def test_fast_update_cost() -> None:
    """CPU time per update of the node-default configuration well below the reference's
    (measured: ~6 µs batch vs ~105 µs reference unloaded); a factor 4 leaves room for a
    loaded test machine, the absolute figure is the benchmark's (bench_attitude)."""
    noise, t, gyro, acc, mag = _recording()
    kw = CONFIGS["robust"]
    c0 = time.process_time()
    RincfFast(noise, **kw).run(t, gyro, acc, mag)
    fast = time.process_time() - c0
    c0 = time.process_time()
    run_filter(Rincf(noise, **kw), t[:500], gyro[:500], acc[:500], mag[:500])
    ref = (time.process_time() - c0) * len(t) / 500
    assert fast < ref / 4.0, (fast, ref)
    c0 = time.process_time()
    RincfFast(noise, compiled=False, **kw).run(t, gyro, acc, mag)
    python_step = time.process_time() - c0
    # measured: compiled batch ~0.5 µs vs Python step ~12 µs per sample; factor 4 of margin
    assert fast < python_step / 4.0, (fast, python_step)


def test_node_code_defaults_equal_shipped_yaml() -> None:
    """One configuration: attitude_node without a params file (its PARAMS defaults) is
    the shipped YAML, which is what the benchmarks report as the node default."""
    from relloc_filters.attitude_node import PARAMS
    from relloc_filters.core.attitude.service import (
        config_from_params,
        load_node_config,
        make_filter,
        node_settings,
    )

    shipped = load_node_config()
    code = config_from_params({name: spec[1] for name, spec in PARAMS.items()})
    assert code == shipped
    assert isinstance(make_filter(shipped), RincfFast)
    settings = node_settings(shipped)  # the cross-validated choice (attitude_cv.md)
    assert settings["mag_mode"] == "adaptive" and settings["recovery_gain"] == 1.0
    f = make_filter(shipped)
    assert isinstance(f, RincfFast) and f.mag_dist is not None
    assert f.kernel is not None or not COMPILED  # the compiled step runs the detector too
