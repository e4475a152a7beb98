"""Consistency of the attitude covariance attitude_node reports (issue 17 item 6).

attitude_node publishes ``orientation_covariance`` = the service's
``est.covariance`` (earth-frame rotation error δθ, q̂ = exp(δθ) ⊗ q, [rad²]). Over
a seeded simulated run of ``demo_3robots`` (relloc_sim Simulator, seed 0, the
node's defaults with odometry compensation, 25 s, errors after 8 s) the NEES
ε_k = δθᵀ P⁻¹ δθ (3 dof) of each robot is averaged over time; consistent means the
average over the three robots lies in the two-sided 95 % χ² band for 3 runs
(conservative for time averages, ``relloc_sim.eval.metrics.chi2_interval``).

Measured (seeds 0 and 1, 30 s): it does not hold. The reported covariance is the
RINCF's fixed steady-state design value (σ 0.036° roll/pitch, 0.11° heading) while
the errors are 0.04-0.16° RMS in tilt and 0.1-1.1° in heading (UGVs: turning,
magnetometer); NEES per robot 5-114 (seed 0, 25 s, as here: 204, 97, 5.5). Kept as
a strict xfail: it turns into a failure the day the covariance becomes consistent,
and then the mark goes.

Where the errors come from (seed 0, 60 s, RMS [deg] roll / pitch / heading per window;
reported σ 0.036 / 0.037 / 0.11 throughout): 8-20 s 0.08/0.05/1.79, 0.22/0.13/1.07,
0.08/0.04/0.09 (robots 1-3; heading means +1.7° and +1.0°); 20-40 s 0.04/0.03/0.31,
0.04/0.08/0.42, 0.03/0.03/0.21; 40-60 s 0.03/0.03/0.18, 0.04/0.08/0.47, 0.04/0.07/0.15.
Most of the NEES is the start-up transient (heading initialised from one magnetometer
sample, ~1° of noise at these figures, decaying with the heading time constant of the
fixed gain), which a covariance propagated with the gain actually used (P⁺ = Φ P Φᵀ + W,
Φ = (I − KC)F, from an initial P of one sample's noise) would report; after it heading
is still 1.5-4x σ (moving robots), which needs more than propagation.
"""

from __future__ import annotations

import numpy as np
import pytest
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
    svc = {r.id: AttitudeService(AttitudeServiceConfig(noise=NOISE)) for r in sc.robots}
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


@pytest.mark.xfail(
    strict=True,
    reason="reported attitude covariance is the fixed steady-state design value: NEES 5-204 "
    "(3 dof) on demo_3robots; see the module docstring",
)
def test_attitude_covariance_is_consistent_on_a_simulated_run() -> None:
    per_robot = _mean_nees_per_robot(seed=0, t_end=25.0, t_skip=8.0)
    lo, hi = chi2_interval(3, n_runs=len(per_robot), alpha=0.05)
    anees = float(np.mean(list(per_robot.values())))
    assert lo <= anees <= hi, (anees, (lo, hi), per_robot)
