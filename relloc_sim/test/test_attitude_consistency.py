"""Consistency of the attitude covariance attitude_node reports (issue 17 item 6).

attitude_node publishes ``orientation_covariance`` = the service's
``est.covariance`` (earth-frame rotation error δθ, q̂ = exp(δθ) ⊗ q, [rad²]). Over
a seeded simulated run of ``demo_3robots`` (relloc_sim Simulator, seed 0, the
node's defaults with odometry compensation, 25 s, errors after 8 s) the NEES
ε_k = δθᵀ P⁻¹ δθ (3 dof) of each robot is averaged over time; consistent means the
average over the three robots lies in the two-sided 95 % χ² band for 3 runs
(conservative for time averages, ``relloc_sim.eval.metrics.chi2_interval``).

The covariance is the RINCF's error covariance propagated with the gain actually
applied (relloc_filters.core.attitude.covariance.RincfCovariance, from the initial
uncertainty of one accelerometer/magnetometer sample and the gyro bias std
``initial_gyro_bias_std``, here the simulator's 0.01 rad/s), not the fixed steady-state
design value it used to be (σ 0.036° roll/pitch, 0.11° heading throughout, which gave
per-robot NEES 204, 97 and 5.5 on this run: the start-up heading transient).

Measured (25 s, errors after 8 s, node default with the adaptive magnetometer detector),
mean NEES per robot and their average (band [0.90, 6.34]): seed 0: 4.08, 3.92, 1.03 →
3.01; seed 1: 3.91, 4.34, 1.54 → 3.27; seed 2: 7.21, 3.25, 5.07 → 5.18; seed 3: 5.92,
6.53, 1.79 → 4.75 (with the earlier fixed gates: 2.86, 3.61, 5.04, 4.53). Slightly optimistic
on the UGVs (the odometry-compensated accelerometer carries the differenced odometry's
noise, which the accelerometer figure does not include).
"""

from __future__ import annotations

import numpy as np
from test_attitude_odom import NOISE

from relloc_filters.core.attitude.service import AttitudeService, AttitudeServiceConfig
from relloc_filters.geometry import quat_wxyz_conjugate, quat_wxyz_multiply
from relloc_sim.eval.metrics import chi2_interval


def _rotation_vector(q: np.ndarray) -> np.ndarray:
    """δθ (3,) [rad] of a unit quaternion (w, x, y, z), shortest rotation."""
    q = q if q[0] >= 0.0 else -q
    s = float(np.linalg.norm(q[1:]))
    return np.zeros(3) if s < 1e-12 else 2.0 * np.arctan2(s, q[0]) * q[1:] / s


def _mean_nees_per_robot(seed: int, t_end: float, t_skip: float) -> dict[int, float]:
    from relloc_sim.core.events import ImuEvent, MagEvent, OdomEvent, TruthEvent
    from relloc_sim.core.scenario import load_scenario
    from relloc_sim.core.world import Simulator

    sc = load_scenario("demo_3robots")
    svc = {  # initial bias std: the simulator's (0.01 rad/s)
        r.id: AttitudeService(
            AttitudeServiceConfig(
                noise=NOISE, initial_gyro_bias_std=r.sensors["imu"].gyro_bias_init
            )
        )
        for r in sc.robots
    }
    truth: dict[int, TruthEvent] = {}
    nees: dict[int, list[float]] = {rid: [] for rid in svc}
    for ev in Simulator(sc, seed=seed).run(t_end):
        rid = getattr(ev, "robot_id", 0)
        if rid not in svc:
            continue
        if isinstance(ev, TruthEvent):
            truth[rid] = ev
        elif isinstance(ev, MagEvent):
            svc[rid].on_mag(ev.t, 1e6 * np.asarray(ev.field))
        elif isinstance(ev, OdomEvent):
            svc[rid].on_odom(ev.t, ev.v_body, ev.omega_body)
        elif isinstance(ev, ImuEvent):
            est = svc[rid].on_imu(ev.t, ev.gyro, ev.accel)
            if est is None or est.covariance is None or rid not in truth or ev.t < t_skip:
                continue
            q_err = quat_wxyz_multiply(est.q_wxyz, quat_wxyz_conjugate(truth[rid].q_wxyz))
            e = _rotation_vector(q_err)
            nees[rid].append(float(e @ np.linalg.solve(np.asarray(est.covariance), e)))
    assert all(len(v) > 100 for v in nees.values()), {k: len(v) for k, v in nees.items()}
    return {rid: float(np.mean(v)) for rid, v in nees.items()}


def test_attitude_covariance_is_consistent_on_a_simulated_run() -> None:
    per_robot = _mean_nees_per_robot(seed=0, t_end=25.0, t_skip=8.0)
    lo, hi = chi2_interval(3, n_runs=len(per_robot), alpha=0.05)
    anees = float(np.mean(list(per_robot.values())))
    assert lo <= anees <= hi, (anees, (lo, hi), per_robot)
