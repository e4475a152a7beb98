"""Consistency of the attitude covariance the service publishes (issue 17 item 6).

Monte Carlo over seeded runs of a synthetic IMU whose noise is exactly the filter's noise
figures (the node's shipped YAML at its 100 Hz design rate): white gyro/accelerometer/
magnetometer noise of those densities, a bias random walk, an initial bias drawn with
``initial_gyro_bias_std``, a random initial attitude, a constant body rate (so that the
Î_ω term of the propagation matters). The NEES ε = δθᵀ P⁻¹ δθ (3 dof) of the published
covariance, averaged over the runs at fixed times (start-up, transient, steady, during
and after a magnetic disturbance), must lie in the two-sided 95 % χ² band of the average
of ``RUNS`` independent χ²(3) values.

Measured (16 runs, seeds 0-15): ANEES 2.96-3.05 at the five times for both the thesis
form (no extensions) and the node default (accelerometer low-pass τ = 3 s, ZARU, fixed
magnetometer gates), band [1.92, 4.31]. With the sim test's larger noise figures
(test_attitude_odom.NOISE, 30 runs, 20 s) the node default gave 3.4-5.8 (the lag model
of the low-pass is first order, covariance.RincfCovariance) and 363 at 20 s with the
steady-state design covariance that was published before.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from relloc_filters.core.attitude.covariance import (
    _COV_KERNEL,
    HEADING_UNKNOWN_VAR,
    RincfCovariance,
    initial_attitude_covariance,
)
from relloc_filters.core.attitude.gains import rincf_design
from relloc_filters.core.attitude.model import AttitudeNoise
from relloc_filters.core.attitude.service import AttitudeService, load_node_config
from relloc_filters.geometry import (
    quat_wxyz_conjugate,
    quat_wxyz_exp,
    quat_wxyz_log,
    quat_wxyz_multiply,
)

RUNS = 16
FS = 100.0
DURATION = 12.0
BIAS_STD0 = 0.01  # [rad/s] initial bias std, drawn and configured alike
OMEGA = np.array([0.2, -0.1, 0.3])  # [rad/s] constant body rate
DIP = math.radians(60.0)
#: [s] the magnetometer reads a field 40 % stronger (a magnet) during this interval
DISTURBED = (6.0, 9.0)
#: times [s] at which the NEES is taken: start-up, transient, steady, disturbed, after
TIMES = (0.05, 1.0, 5.5, 8.9, 11.9)


def _rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q)ᵀ v row by row (q (n, 4) unit wxyz, v (n, 3)): v − 2w (u × v) + 2u × (u × v)."""
    w, u = q[:, :1], q[:, 1:]
    uv = np.cross(u, v)
    return v - 2.0 * w * uv + 2.0 * np.cross(u, uv)


def _run(
    cfg, seed: int, disturbed: tuple[float, float] = DISTURBED
) -> tuple[np.ndarray, np.ndarray]:
    """(NEES at TIMES (len(TIMES),), published heading σ [rad] per sample (n,))."""
    rng = np.random.default_rng(seed)
    noise = cfg.noise
    n = int(DURATION * FS)
    dt = 1.0 / FS
    svc = AttitudeService(cfg)
    q0 = quat_wxyz_exp(rng.normal(size=3) * np.array([0.3, 0.3, 3.0]))
    b = rng.normal(size=3) * BIAS_STD0 + np.cumsum(
        rng.normal(size=(n, 3)) * noise.gyro_bias_random_walk * math.sqrt(dt), axis=0
    )
    gyro = OMEGA + b + rng.normal(size=(n, 3)) * noise.gyro_noise_density * math.sqrt(FS)
    n_acc = rng.normal(size=(n, 3)) * noise.acc_noise_density * math.sqrt(FS)
    n_mag = rng.normal(size=(n, 3)) * noise.mag_noise_density * math.sqrt(FS)
    b_e = noise.mag_field_norm * np.array([0.0, math.cos(DIP), -math.sin(DIP)])
    up = np.array([0.0, 0.0, noise.gravity])
    # truth q(t) = q0 ⊗ exp(ω t), vectorised: quaternion product with (cos, sin·axis)
    t_all = np.arange(n) * dt
    angle = float(np.linalg.norm(OMEGA)) * t_all
    e = np.column_stack(
        [np.cos(0.5 * angle), np.outer(np.sin(0.5 * angle), OMEGA / np.linalg.norm(OMEGA))]
    )
    w0, x0, y0, z0 = q0
    w, x, y, z = e.T
    q_true = np.column_stack(
        [
            w0 * w - x0 * x - y0 * y - z0 * z,
            w0 * x + x0 * w + y0 * z - z0 * y,
            w0 * y - x0 * z + y0 * w + z0 * x,
            w0 * z + x0 * y - y0 * x + z0 * w,
        ]
    )
    on = (t_all >= disturbed[0]) & (t_all < disturbed[1])
    field = np.where(on[:, None], 1.4, 1.0) * b_e
    acc = _rotate_inverse(q_true, np.broadcast_to(up, (n, 3)))
    mag = _rotate_inverse(q_true, field)
    acc += n_acc
    mag += n_mag
    at = {round(t * FS): i for i, t in enumerate(TIMES)}
    nees = np.zeros(len(TIMES))
    sigma_h = np.zeros(n)
    for k in range(n):
        t = float(t_all[k])
        svc.on_mag(t, mag[k].tolist())
        est = svc.on_imu(t, gyro[k].tolist(), acc[k].tolist())
        assert est is not None and est.covariance is not None
        P = est.covariance
        sigma_h[k] = math.sqrt(P[2, 2])
        if k in at:
            err = quat_wxyz_log(quat_wxyz_multiply(est.q_wxyz, quat_wxyz_conjugate(q_true[k])))
            nees[at[k]] = float(err @ np.linalg.solve(P, err))
    return nees, sigma_h


def _band(runs: int) -> tuple[float, float]:
    return chi2.ppf(0.025, 3 * runs) / runs, chi2.ppf(0.975, 3 * runs) / runs


@pytest.fixture(scope="module")
def thesis_form():
    cfg = replace(load_node_config(), rincf_extensions="none", initial_gyro_bias_std=BIAS_STD0)
    return [_run(cfg, seed) for seed in range(RUNS)]


@pytest.fixture(scope="module")
def node_default():
    cfg = replace(load_node_config(), initial_gyro_bias_std=BIAS_STD0)
    return [_run(cfg, seed) for seed in range(RUNS)]


def test_thesis_form_covariance_is_consistent_from_start_up_to_after_a_disturbance(
    thesis_form,
) -> None:
    anees = np.mean([r[0] for r in thesis_form], axis=0)
    lo, hi = _band(RUNS)
    assert np.all((anees >= lo) & (anees <= hi)), (dict(zip(TIMES, anees)), (lo, hi))


def test_node_default_covariance_is_consistent(node_default) -> None:
    anees = np.mean([r[0] for r in node_default], axis=0)
    lo, hi = _band(RUNS)
    assert np.all((anees >= lo) & (anees <= hi)), (dict(zip(TIMES, anees)), (lo, hi))


def test_heading_variance_is_inflated_while_the_magnetometer_is_disturbed(node_default) -> None:
    # against the same runs without the disturbance: heading on the gyro alone for 3 s.
    # (Not monotone within the stretch: after the start-up's raised heading gain the
    # heading and bias errors are correlated, and the open-loop variance
    # P_ψψ − t P_ψβ + t²/4 P_ββ first falls.) Measured: 3.70° against 3.52° at 9 s (the
    # bias is still uncertain 9 s after start-up; the NEES at 8.9 s checks the level).
    cfg = replace(load_node_config(), initial_gyro_bias_std=BIAS_STD0)
    clean = np.mean([_run(cfg, seed, (0.0, 0.0))[1] for seed in range(RUNS)], axis=0)
    sigma_h = np.mean([r[1] for r in node_default], axis=0)
    k0, k1 = int(DISTURBED[0] * FS), int(DISTURBED[1] * FS) - 1
    np.testing.assert_allclose(sigma_h[: k0 - 1], clean[: k0 - 1], rtol=1e-12)
    assert sigma_h[k1] > clean[k1], (sigma_h[k1], clean[k1])


def test_start_up_heading_variance_is_that_of_one_magnetometer_sample() -> None:
    cfg = load_node_config()
    n = cfg.noise
    acc = np.array([0.0, 0.0, n.gravity])
    mag = np.array([0.0, math.cos(DIP), -math.sin(DIP)])
    P = initial_attitude_covariance(acc, mag, n)
    r_a = (n.acc_noise_density / n.gravity) ** 2 * n.sample_rate
    r_m = (n.mag_noise_density / n.mag_field_norm) ** 2 * n.sample_rate
    # level, field north: tilt = accelerometer direction noise; heading = the east
    # component of the field over its horizontal part, plus the roll error times tan δ
    assert P[0, 0] == pytest.approx(r_a, rel=1e-4)
    assert P[1, 1] == pytest.approx(r_a, rel=1e-4)
    assert P[2, 2] == pytest.approx(r_m / math.cos(DIP) ** 2 + r_a * math.tan(DIP) ** 2, rel=1e-4)
    P6 = initial_attitude_covariance(acc, None, n)
    assert P6[2, 2] == HEADING_UNKNOWN_VAR and P6[0, 2] == 0.0


def test_steady_state_of_the_propagation_is_the_design_covariance_for_the_optimal_gain() -> None:
    # with the full (non-selective) DARE gain, Î_ω = 0, no low-pass and a fresh
    # magnetometer sample per step, the propagation converges to the design's
    # a-posteriori covariance (noise figures with a fast heading loop: 80 s to 1e-7)
    noise = AttitudeNoise(
        gyro_noise_density=5e-4,
        gyro_bias_random_walk=1e-4,
        acc_noise_density=5e-3,
        sample_rate=100.0,
        mag_field_norm=50.0,
        mag_dip=DIP,
    )
    design = rincf_design(noise, selective=False)
    cov = RincfCovariance(noise, design, selective=False, acc_heading_compensation=False)
    cov.initialise([0.0, 0.0, 9.8], [0.0, math.cos(DIP), -math.sin(DIP)])
    for _ in range(8000):
        cov.update(noise.dt, True, True, 1.0, False, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(cov.P, design.P_post, rtol=1e-5, atol=1e-15)


def test_propagation_stays_bounded_at_broad_rotation_rates() -> None:
    # BROAD reaches 16 rad/s; a first-order exp(Δt[Î_ω]×) grows by √(1 + |Î_ω Δt|²) per
    # step and blew the covariance up to 1e20 rad² within 90 s (trial 07)
    cfg = load_node_config()
    design = rincf_design(cfg.noise, selective=True)
    cov = RincfCovariance(
        cfg.noise, design, selective=True, acc_heading_compensation=True, acc_lowpass_tau=3.0
    )
    cov.initialise([0.0, 0.0, 9.8], [0.0, math.cos(DIP), -math.sin(DIP)])
    P0 = cov.attitude_covariance().copy()
    # measured: the attitude σ rises to 4° (bias hardly observable while spinning) and
    # settles at 0.04°/0.07° (tilt/heading) after 120 s, below the start-up 1.3°
    for k in range(12000):  # 120 s at 100 Hz
        cov.update(0.01, True, k % 3 == 0, 1.0, False, [1.0, 0.0, 0.0, 0.0], [9.0, -9.0, 9.0])
    assert np.all(np.isfinite(cov.P_aug))
    assert np.max(np.linalg.eigvalsh(cov.attitude_covariance())) < np.max(np.linalg.eigvalsh(P0))


@pytest.mark.skipif(_COV_KERNEL is None, reason="_rincf_kernel.cov_propagate not built")
def test_compiled_propagation_equals_the_numpy_one() -> None:
    """The compiled ``cov_propagate`` against the numpy form, every branch (9D/6D, a new
    magnetometer sample, a heading-gain factor, low-pass on/off, odometry-compensated
    samples, fast rotation) over 3000 propagations of both: equal to 1e-12 relative."""
    noise = AttitudeNoise(sample_rate=FS)
    rng = np.random.default_rng(3)
    for tau in (3.0, None):
        a = RincfCovariance(
            noise, rincf_design(noise), selective=True, acc_heading_compensation=True,
            acc_lowpass_tau=tau, compiled=True,
        )  # fmt: skip
        b = RincfCovariance(
            noise, rincf_design(noise), selective=True, acc_heading_compensation=True,
            acc_lowpass_tau=tau, compiled=False,
        )  # fmt: skip
        for c in (a, b):
            c.initialise([0.1, 0.2, 9.8], [0.0, 20.0, -40.0])
        for k in range(3000):
            q = rng.normal(size=4)
            q /= np.linalg.norm(q)
            w = rng.normal(0.0, 5.0, 3) * (k % 3 == 0)
            args = (
                float(rng.uniform(0.001, 0.012)),
                bool(rng.random() < 0.7),
                bool(rng.random() < 0.2),
                1.0 if rng.random() < 0.8 else float(rng.random()),
                bool(rng.random() < 0.1),
            )
            a.update(*args, q, w)
            b.update(*args, q, w)
            scale = float(np.abs(b.P_aug).max())
            assert np.max(np.abs(a.P_aug - b.P_aug)) <= 1e-12 * scale
            assert np.max(np.abs(a.attitude_covariance() - b.attitude_covariance())) <= 1e-12 * (
                float(np.abs(b.attitude_covariance()).max())
            )
