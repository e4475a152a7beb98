"""The relative pose tracker on the simulator's thesis §4.4.1 scenarios (relloc_sim).

The simulator (relloc_sim.core.world) produces the observer's odometry and
polar fixes exactly as the node would receive them (body frame, TDMA Star at
10 Hz, σ_r = 1 cm, σ_az = σ_el = 2 mrad) and the 8-D relative ground truth.
"""

from __future__ import annotations

import numpy as np
import pytest

world = pytest.importorskip("relloc_sim.core.world")

from relloc_filters.core.relpose.scenarios import generate_case  # noqa: E402
from relloc_filters.core.relpose.tracker import (  # noqa: E402
    STATUS_TRACKING,
    RelPoseTracker,
    TrackerConfig,
)
from relloc_filters.geometry import cartesian_to_polar, wrap_angle  # noqa: E402
from relloc_sim.core.events import (  # noqa: E402
    OdomEvent,
    RangeBearingEvent,
    RelativeTruthEvent,
)

T_END = 40.0


@pytest.fixture(scope="module", params=[2, 3], ids=["case2", "case3"])
def sim_events(request):
    sim = world.Simulator(f"thesis_4_4_1_case{request.param}", seed=1, pair_truth=True)
    keep = (OdomEvent, RangeBearingEvent, RelativeTruthEvent)
    return request.param, [e for e in sim.run(T_END) if isinstance(e, keep)]


def _run(events, kind):
    tr = RelPoseTracker(TrackerConfig(filter_type=kind))
    errs = []
    for ev in events:
        if isinstance(ev, OdomEvent) and ev.robot_id == 1:
            tr.on_odom(ev.t, ev.v_body, ev.omega_body)
        elif isinstance(ev, RangeBearingEvent) and ev.observer_id == 1:
            tr.on_range_bearing(
                ev.t,
                ev.target_id,
                ev.range,
                ev.azimuth,
                ev.elevation,
                ev.range_var,
                ev.azimuth_var,
                ev.elevation_var,
            )
        elif (
            isinstance(ev, RelativeTruthEvent)
            and ev.observer_id == 1
            and 2 in tr.tracks
            and ev.t >= tr.latest_t
            and ev.t > 15.0
        ):
            (e,) = tr.estimates(ev.t)
            d = e.x - ev.x[list(ev.target_ids).index(2)]
            d[3] = wrap_angle(d[3])
            errs.append(d)
    return tr, np.array(errs)


@pytest.mark.parametrize("kind", ["iekf", "ekf"])
def test_thesis_scenarios_from_the_simulator(sim_events, kind):
    case, events = sim_events
    tr, err = _run(events, kind)
    pos = float(np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1))))
    head = float(np.sqrt(np.mean(err[:, 3] ** 2)))
    print(f"sim case {case} {kind}: position RMSE {pos:.3f} m, heading RMSE {head:.3f} rad")
    assert pos < 0.1
    assert head < 0.2
    assert tr.accepted["lemma3_initialisations"] == 1
    assert tr.estimates()[0].status == STATUS_TRACKING
    assert not tr.rejected


def test_lemma3_initialisation_picks_the_forward_solution():
    """Target heading ~π from the thesis' θ̂ = 0 guess: the window fit starts near the truth."""
    data = generate_case(2, 3.0, target_start=(3.0, 1.0, 0.5, 3.0))
    tr = RelPoseTracker(TrackerConfig(init_window=1.0))
    rng = np.random.default_rng(0)
    created = None
    for k, t in enumerate(data.t):
        tr.on_odom(t, data.u[k, :3], [0.0, 0.0, data.u[k, 3]])
        y = data.x[k, :3] + rng.normal(0.0, 0.01, 3)
        tr.on_range_bearing(t, 2, *cartesian_to_polar(y), 1e-4, 1e-4, 1e-4)
        if created is None and 2 in tr.tracks:
            created = (k, tr.tracks[2].buf.filter.state())
    assert created is not None
    k, x0 = created
    assert data.t[k] == pytest.approx(1.0, abs=0.06)
    # chord heading ≈ mid-window heading: within ω T/2 = 0.25 rad plus noise
    assert abs(wrap_angle(x0[3] - data.x[k, 3])) < 0.4
    assert x0[4] == pytest.approx(data.x[k, 4], abs=0.2)
