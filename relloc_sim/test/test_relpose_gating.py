"""Outlier gating of relative_pose_node's tracker.

* In demo_3robots the identified sensor produces clutter attributed to real
  targets (a false echo in a TDMA slot carries that slot's transmitter id);
  the gate keeps it out and the filter stays at centimetre accuracy, where an
  ungated filter is dragged off by metres.
* A filter that lost its target (here: the target "teleports", as after a
  wrong association) would gate out every true fix; after
  ``reinit_after_gated`` rejections in a row it starts again and recovers.
"""

from __future__ import annotations

import numpy as np

from relloc_filters.core.relpose.tracker import RelPoseTracker, TrackerConfig
from relloc_sim.core import world
from relloc_sim.core.events import OdomEvent, RangeBearingEvent
from relloc_sim.core.truth import relative_state


def run(cfg: TrackerConfig, t_end: float = 40.0, shift_after: float | None = None):
    sim = world.Simulator("demo_3robots", seed=1)
    tr = RelPoseTracker(cfg)
    errs = []
    for ev in sim.run(t_end):
        if isinstance(ev, OdomEvent) and ev.robot_id == 1:
            tr.on_odom(ev.t, ev.v_body, ev.omega_body)
        elif isinstance(ev, RangeBearingEvent) and ev.observer_id == 1 and ev.target_id == 2:
            r = ev.range + (3.0 if shift_after is not None and ev.t > shift_after else 0.0)
            tr.on_range_bearing(
                ev.t,
                2,
                r,
                ev.azimuth,
                ev.elevation,
                ev.range_var,
                ev.azimuth_var,
                ev.elevation_var,
            )
            if ev.t > 20.0 and 2 in tr.tracks:
                (est,) = [e for e in tr.estimates(ev.t) if e.target_id == 2]
                st = sim.states(ev.t)
                truth = relative_state(st[1], st[2], 1, 2).p
                if shift_after is not None and ev.t > shift_after:
                    truth = truth + 3.0 * truth / np.linalg.norm(truth)
                errs.append(float(np.linalg.norm(est.x[:3] - truth)))
    return tr, np.array(errs)


def test_gate_keeps_identified_clutter_out():
    gated, e_gated = run(TrackerConfig())
    _, e_ungated = run(TrackerConfig(gate_chi2=0.0))
    assert gated.rejected["gate"] >= 2  # the clutter fixes of target 2 in these 40 s
    assert float(np.sqrt(np.mean(e_gated**2))) < 0.06
    assert float(np.max(e_ungated)) > 0.5  # without the gate one echo drags it off


def test_lost_target_restarts_after_consecutive_gated_fixes():
    # from t = 25 s every fix is 3 m further out: a filter that keeps gating would
    # never follow; the restart re-initialises on the new fixes
    tr, errs = run(TrackerConfig(), t_end=40.0, shift_after=25.0)
    assert tr.accepted["reinitialisations_after_gate"] >= 1
    assert float(np.median(errs[-20:])) < 0.1
    _, errs_never = run(TrackerConfig(reinit_after_gated=0), t_end=40.0, shift_after=25.0)
    assert float(np.median(errs_never[-20:])) > 1.0
