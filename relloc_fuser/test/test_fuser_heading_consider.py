"""Local position fixes carry no heading information (Schmidt update until velocity known).

A track's velocity lives in the tracked robot's body frame (eq. 5.5), so position fixes
alone observe only R(θ)·v^i, never θ itself: with the body velocity unknown the heading
is unobservable from the local sensor. A plain EKF correction linearised at the
current (θ̂, v̂^i) nevertheless shrinks P_θθ (the classic spurious-information effect of
EKF linearisation on an unobservable direction); here, with no list ever received, the
heading variance must stay large and the position track must still be accurate.
"""

from __future__ import annotations

import math

import numpy as np

from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams


def _run(params: FuserParams, seconds: float = 30.0) -> tuple[list[float], list[float]]:
    """Static observer 1, target 2 on a 2 m circle at 0.4 m/s; 10 Hz fixes, σ 1 cm."""
    rng = np.random.default_rng(3)
    f = Fuser(1, params, seed=7, team=(1, 2))
    R = (0.01**2) * np.eye(3)
    heading_var, pos_err = [], []
    w = 0.4 / 2.0
    for k in range(int(seconds * 10)):
        t = 0.1 * k
        f.odometry(t, np.zeros(3), 0.0, 1e-6, 1e-8)
        p = np.array([3.0 + 2.0 * math.cos(w * t), 2.0 * math.sin(w * t), 0.0])
        f.correct(t, [Measurement(2, p + rng.normal(size=3) * 0.01, R)])
        est = f.estimates().get(2)
        if est is not None and t > 5.0:
            heading_var.append(float(est.P[3, 3]))
            pos_err.append(float(np.linalg.norm(est.x[:3] - p)))
    return heading_var, pos_err


def test_position_fixes_do_not_make_heading_known() -> None:
    hv, pe = _run(FuserParams())
    assert min(hv) > 0.5, f"heading variance fell to {min(hv):.3g} rad² from positions alone"
    assert np.sqrt(np.mean(np.square(pe))) < 0.05


def test_nonholonomic_prior_does_inform_heading() -> None:
    """With the non-holonomic pseudo-measurement on, motion direction is heading: learnt."""
    hv, pe = _run(FuserParams(nonholonomic_var=1e-4))
    assert hv[-1] < 0.05
    assert np.sqrt(np.mean(np.square(pe))) < 0.05


def test_plain_ekf_invents_heading_information() -> None:
    """The thesis' plain eq. (5.4) correction (consider_heading off) shows the effect."""
    hv, _ = _run(FuserParams(consider_heading=False))
    assert min(hv) < 0.3
