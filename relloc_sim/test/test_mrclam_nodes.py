"""The product path is the evaluated path: an MRCLAM excerpt through the node classes (issue 14).

Five ``SelfLocNode`` + five ``FuserNode`` instances (known map, the shipped
parameter files' settings plus the evaluation's calibration; the fuser in its
shipped fusion mode ``relay`` — increment packets at its ``relay_rate`` — and
in ``ci``) are built
in-process; the test calls their subscription callbacks and timers in data
time order and hands every published message to its subscribers directly
(no DDS, no spinning; stamps shifted to just before the wall clock, which the
nodes check them against, and the fusers' clock is the data time):
odometry and landmark sightings to the selfloc nodes,
their ``relloc/self_pose`` to the fuser nodes, robot sightings to the fuser
nodes, the track lists and increment packets to the other fusers. The fusers' published relative
estimates are scored against Vicon and compared with
``relloc_sim.mrclam_eval`` (configuration b) on the same excerpt.

The evaluation takes its fuser settings from fuser_node.yaml
(``relloc_sim.mrclam_eval.Settings``), so the nodes get no fuser overrides
but the deployment's wiring of selfloc_node to fuser_node (``await_self_pose``,
``odom_latency``) and the replay's input rate bounds.

Differences between the two paths, by design of the evaluation: it screens
robot sightings against the landmark map (the nodes have no screen) and
samples the fusers at fixed times (the nodes publish at their latest input).
Skipped without ../shared/data.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
if not DATA.is_dir():
    DATA = Path("/work/shared/data/mrclam/MRCLAM_Dataset6")

pytestmark = pytest.mark.skipif(
    not DATA.is_dir(), reason=f"MRCLAM dataset 6 not found at {DATA} (../shared/data absent)"
)
rclpy = pytest.importorskip("rclpy")

#: the excerpt [s from the dataset start]: every robot gets its first landmark fix in it
WINDOW = (200.0, 250.0)


def _pose_error(gl, gi, est):
    from relloc_filters.geometry import pose_compose, pose_inverse

    truth = pose_compose(pose_inverse(gl), gi)
    return np.hypot(est[0] - truth[0], est[1] - truth[1])


@pytest.mark.parametrize("fusion", ["relay", "ci"])
def test_nodes_reproduce_the_evaluation(fusion):
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter

    from relloc_filters.validation import RateLimiter
    from relloc_fuser.fuser_node import FuserNode
    from relloc_fuser.msg_conv import sec_to_stamp
    from relloc_fuser.selfloc_node import SelfLocNode
    from relloc_msgs.msg import RangeBearing
    from relloc_sim import mrclam_eval as me
    from relloc_sim.mrclam.loader import load_dataset

    full = load_dataset(DATA)
    calib = me.calibrate(me.crop(full, 0.0, WINDOW[0]))  # calibrated before the excerpt
    ds = me.crop(full, *WINDOW)
    settings = me.Settings(configs=("b_map",), centralized=False, seed=1, colo_rate=0.0)
    assert settings.fuser["fusion"] == "relay"  # the evaluation runs the node's default
    settings.fuser["fusion"] = fusion
    summary = me.summarize(me.run(ds, calib, settings), calib, settings)
    ev = summary["configs"]["b_map"]["relative_mean"]

    ids = sorted(ds.robots)
    slp = calib.landmark_params(settings.gate_probability, settings.seed)
    lm = sorted(ds.landmarks)
    P = Parameter
    rclpy.init()
    selfloc: dict[int, SelfLocNode] = {}
    fusers: dict[int, FuserNode] = {}
    published: list[tuple[int, float, object]] = []
    now = [0.0]
    try:
        for rid in ids:
            selfloc[rid] = SelfLocNode(
                namespace=f"/robot{rid}",
                parameter_overrides=[
                    P("robot_id", value=rid),
                    P("landmark_ids", value=lm),
                    P("landmark_x", value=[float(ds.landmarks[j][0]) for j in lm]),
                    P("landmark_y", value=[float(ds.landmarks[j][1]) for j in lm]),
                    P("landmark_std", value=[float(ds.landmarks[j][2]) for j in lm]),
                    P("q_v", value=slp.q_v),
                    P("q_omega", value=slp.q_omega),
                    P("q_v_per_m", value=slp.q_v_per_m),
                    P("q_omega_per_rad", value=slp.q_omega_per_rad),
                    P("sigma_range", value=slp.sigma_range),
                    P("range_sigma_per_m", value=slp.range_sigma_per_m),
                    P("sigma_bearing", value=slp.sigma_bearing),
                    P("range_bias", value=list(slp.range_bias)),
                    P("odom_latency", value=calib.latency),
                    P("seed", value=settings.seed),
                    P("max_input_rate", value=1e5),  # the replay runs faster than real time
                    P("max_input_age", value=1e6),
                ],
            )
            fusers[rid] = FuserNode(
                namespace=f"/robot{rid}",
                parameter_overrides=[
                    P("robot_id", value=rid),
                    P("seed", value=settings.seed + rid),
                    P("fusion", value=fusion),
                    P("await_self_pose", value=True),
                    P("odom_latency", value=calib.latency),
                    P("max_input_rate", value=1e5),
                ],
            )
        # wiring: published messages go straight to their subscribers
        for rid in ids:
            fn = fusers[rid]
            selfloc[rid].pose_pub.publish = fn._on_self_pose  # type: ignore[method-assign]
            fn._now = lambda: now[0]  # type: ignore[method-assign]

            def to_team(msg, sender=rid):
                for j, other in fusers.items():
                    if j != sender:
                        other._on_tracks(msg)

            fn.tracks_pub.publish = to_team  # type: ignore[method-assign]
            fn.est_pub.publish = lambda msg, r=rid: published.append(  # type: ignore[method-assign]
                (r, now[0], msg)
            )
            fn.marker_pub.publish = lambda msg: None  # type: ignore[method-assign]
            if fusion == "relay":

                def to_peers(msg, sender=rid):
                    for j, other in fusers.items():
                        if j != sender:
                            other._on_increments(msg)

                fn.inc_pub.publish = to_peers  # type: ignore[method-assign]
                # the replay runs faster than real time: no wall-clock packet budget
                fn._limits["increments"] = RateLimiter(1e9, burst=1e9)

        # events in data time order: (t, order, kind, robot, index)
        ev_list: list[tuple[float, int, str, int, int]] = []
        t0 = min(float(r.odom_t[0]) for r in ds.robots.values())
        t_end = max(float(r.odom_t[-1]) for r in ds.robots.values())
        dec = {}
        for rid in ids:
            r = ds.robots[rid]
            ev_list += [(float(t), 0, "odom", rid, k) for k, t in enumerate(r.odom_t)]
            dec[rid] = me._decimate(r.odom_t, r.odom_v, r.odom_w, settings.fuser_odom_rate)
            ev_list += [(float(t), 1, "fodom", rid, k) for k, t in enumerate(dec[rid][0])]
            for k, (t, j) in enumerate(zip(r.meas_t, r.meas_subject, strict=True)):
                if j >= 6:
                    ev_list.append((float(t), 2, "lm", rid, k))
                elif 1 <= j <= 5 and j != rid:
                    ev_list.append((float(t), 3, "rr", rid, k))
        for t in np.arange(t0 + 0.1, t_end, 0.1):
            ev_list += [(float(t), 4, "pose", rid, 0) for rid in ids]
        for t in np.arange(t0 + 1.0, t_end, 1.0):
            ev_list += [(float(t), 5, "exch", rid, 0) for rid in ids]
        for t in np.arange(t0 + 0.5, t_end, 1.0):
            ev_list += [(float(t), 6, "est", rid, 0) for rid in ids]
        if fusion == "relay":
            rate = settings.increment_rate
            for t in np.arange(t0 + 0.5 / rate, t_end, 1.0 / rate):
                ev_list += [(float(t), 7, "inc", rid, 0) for rid in ids]
        ev_list.sort()
        off = time.time() - t_end - 5.0  # data stamps just behind the wall clock
        period = 1.0 / settings.fuser_odom_rate
        for t_data, _, kind, rid, k in ev_list:
            t = t_data + off
            now[0] = t
            r = ds.robots[rid]
            if kind in ("odom", "fodom"):
                m = Odometry()
                m.header.stamp = sec_to_stamp(t)
                if kind == "odom":
                    m.twist.twist.linear.x = float(r.odom_v[k])
                    m.twist.twist.angular.z = float(r.odom_w[k])
                    selfloc[rid]._on_odom(m)
                else:
                    _, dv, dw = dec[rid]
                    m.twist.twist.linear.x, m.twist.twist.angular.z = float(dv[k]), float(dw[k])
                    C = np.zeros((6, 6))
                    qv, qw = calib.psd(float(dv[k]), float(dw[k]))
                    C[0, 0] = C[1, 1] = C[2, 2] = qv / period
                    C[5, 5] = qw / period
                    m.twist.covariance = C.reshape(-1)
                    fusers[rid]._on_odom(m)
            elif kind in ("lm", "rr"):
                m = RangeBearing()
                m.header.stamp = sec_to_stamp(t)
                m.observer_id, m.target_id = rid, int(r.meas_subject[k])
                m.range, m.azimuth = float(r.meas_range[k]), float(r.meas_bearing[k])
                if kind == "lm":
                    selfloc[rid]._on_landmark(m)
                else:
                    var_r, var_b = calib.robot_noise(m.range)
                    m.range_variance, m.azimuth_variance = var_r, var_b
                    m.elevation_variance = var_b
                    fusers[rid]._on_rb(m)
            elif kind == "pose":
                selfloc[rid]._publish()
            elif kind == "exch":
                fusers[rid]._broadcast()
            elif kind == "inc":
                fusers[rid]._send_increments()
            else:
                fusers[rid]._publish_estimates()
        counters = {rid: dict(fusers[rid].fuser.shared.counters) for rid in ids}
        relayed = sum(
            fusers[rid].fuser.relay.counters["increment_fused"]
            for rid in ids
            if fusers[rid].fuser.relay is not None
        )
        modes = {fusers[rid].params.fusion for rid in ids}
        frames = {rid: fusers[rid].fuser.shared.frame for rid in ids}
        debug = {
            rid: (
                selfloc[rid].filter.initialized,
                selfloc[rid].n_published,
                dict(fusers[rid].rejected),
                dict(fusers[rid].fuser.rejected),
            )
            for rid in ids
        }
    finally:
        for n in [*selfloc.values(), *fusers.values()]:
            n.destroy_node()
        rclpy.shutdown()

    assert modes == {fusion}
    if fusion == "relay":
        assert relayed > 0  # the increment packets reached the peers' relay filters
    assert set(frames.values()) == {"map"}, debug  # every fuser localized in the shared frame
    assert sum(c.get("fused", 0) for c in counters.values()) > 0  # sightings refined poses
    err = []
    for rid, _t, msg in published:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec - off
        gl = me._truth_pose(ds, rid, stamp)
        for p in msg.poses:
            j = int(p.target_id)
            gi = me._truth_pose(ds, j, stamp)
            if gl is None or gi is None:
                continue
            est = (p.pose.pose.position.x, p.pose.pose.position.y)
            err.append(_pose_error(gl, gi, est))
    assert len(err) > 0.5 * ev["n"]
    rmse_nodes = float(np.sqrt(np.mean(np.square(err))))
    # same filters, same inputs: the product's figure is the evaluation's within 10 % (+2 cm
    # for the nodes' unscreened sightings and publish-at-latest-input sampling)
    assert abs(rmse_nodes - ev["rmse_position"]) <= 0.1 * ev["rmse_position"] + 0.02, (
        rmse_nodes,
        ev["rmse_position"],
    )
