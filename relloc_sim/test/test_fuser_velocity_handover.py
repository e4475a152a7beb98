"""The first velocity a robot tells about itself must not make its position certain.

Before a neighbour's navigation track arrives its body velocity is unknown and, with
the consider update, stays at the zero-mean prior; the prediction nevertheless builds a
position-velocity cross-covariance through R(θ̂) at a meaningless θ̂. When the
neighbour's own velocity is then fused (navigation frame fusion, eq. 5.8), that
correlation must not turn the velocity into position information: in the demo scenario
(a MAV at 0.8 m/s, fixes every 0.3 s) it took the position σ from 0.2 m to 0.017 m
while the error stayed 0.25 m (pose NEES 380).
"""

from __future__ import annotations

import numpy as np
import pytest

from relloc_sim.studies.simrun import Exchange, run_scenario


@pytest.mark.parametrize("seed", [0, 3, 5])
def test_first_navigation_fusion_keeps_position_honest(seed: int) -> None:
    res = run_scenario(
        "demo_3robots", seed, Exchange(default_rate=1.0, start=1.0), t_end=4.0, record_every=0.1
    )
    ss = [s for s in res.samples if s.l == 1 and s.i == 3 and s.t >= 0.5]
    assert len(ss) > 20
    nees = np.array([s.nees for s in ss])
    assert np.all(np.isfinite(nees))
    assert nees.max() < 40.0, [(round(s.t, 1), round(s.nees, 1)) for s in ss if s.nees >= 40.0]
