"""MRCLAM evaluation: every robot runs the fuser (+ self-localization) offline, thesis §6.3.1.

Usage::

    python -m relloc_sim.mrclam_eval ../shared/data/mrclam/MRCLAM_Dataset6 \
        --out bench/results/mrclam_dataset6 [--duration 120 | --quick]

No DDS: the fuser library (:class:`relloc_fuser.core.fuser.Fuser`) of every
robot is driven directly in timestamp order, and the robots' fusers exchange
their track lists at ``exchange_rate`` (1 Hz). Configurations:

* ``a_r2r`` — robot-to-robot range/bearing and odometry only (the fuser of
  step 5, navigation track from odometry);
* ``b_map`` — plus the known-map landmark EKF (:class:`~relloc_fuser.selfloc.ekf.LandmarkEKF`)
  of every robot as its navigation-frame track x^{l,l*} in ``map`` (§6.2.1);
* ``c_slam`` — plus EKF SLAM (:class:`~relloc_fuser.selfloc.ekf.EkfSlam`) in
  each robot's start frame, brought together by the navigation frame
  register (Algorithm 2);
* ``centralized`` — the centralized EKF of §5.2 (relloc_fuser.core.centralized)
  over all robots' odometry and robot-to-robot sightings, relative to robot 1,
  initialized from the known-map self-localization fixes of all robots (no
  ground truth), with every robot's odometry scale errors in its state,
  started from that robot's known-map filter estimate (``centralized_scales``);
* ``dead_reckoning`` — odometry integrated from the Vicon start pose (the
  baseline figure of the CoLo benchmark, 1.92 m RMSE on dataset 6).

Fuser settings are fuser_node's shipped defaults (``config/fuser_node.yaml``
read through :mod:`relloc_fuser.node_config`, the functions the node builds its
settings with): fusion mode ``relay`` (increment packets at ``relay_rate``), the
peer consistency check, lists at ``broadcast_rate``, the bearing bias the node
adds to every fix's covariance (``bearing_bias_sigma``). The deployment wiring of
selfloc_node to fuser_node that the YAML cannot ship (``await_self_pose``, the
calibrated ``odom_latency``) is :attr:`Settings.await_self_pose` and the
calibration. ``--fuser NAME=VALUE`` changes one for a comparison (the report
says so). In (b), every neighbour is reported from the shared-frame fusion
(exclusive while the robot is in or waits for the ``map`` frame), so the relay
filter runs but what is scored is the same in ``relay`` and ``ci``.

What is taken from ground truth (Vicon) and where:

* **calibration** (before the run, like the residual statistics of
  relloc_sim.mrclam): odometry latency and noise spectral densities, range
  and bearing noise models and their AR(1) correlation — see
  :mod:`relloc_fuser.selfloc.calibration`. Never on the data scored
  (:func:`protocols`): by default the shipped figures
  (:data:`SHIPPED_CALIBRATION`, fit once on all of dataset 6, the
  selfloc_node.yaml defaults) score any other sub-dataset out of sample by
  construction; dataset 6 itself, their source, is scored by the half split
  in both directions (calibrate on one half, score the other).
  ``--split first|second|both``, ``--calibration DIR`` (another sub-dataset),
  ``--calibration in-sample`` (the former default, flagged in the report);
* **metrics only**: errors are computed against Vicon; SLAM's start frame is
  placed in the room with the Vicon start pose to score its absolute error;
  dead reckoning starts at the Vicon start pose.

No filter is initialized from or fed with a ground-truth pose or heading:
the known-map filters initialize from their first landmark sightings, SLAM
and the fusers from nothing, and every heading is estimated.

Known-map robots share the navigation frame ``map``; their navigation frame
register entries x^{l*,i*} are therefore the identity, which the evaluation
declares to the fuser through the product API, as ``selfloc_node`` +
``fuser_node`` do: the self-localization pose *replaces* the pose rows of
the fuser's navigation track (:meth:`Fuser.set_navigation_pose` with frame
``map``; the thesis: SLAM "is used as the filter that propagates the
navigation frame track", §6.2.1), the track lists carry the frame name, and
neighbours in the same frame are fused by
:mod:`relloc_fuser.core.shared_frame`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from relloc_filters.geometry import (
    polar_to_cartesian_cov,
    pose_compose,
    pose_compose_jacobians,
    pose_inverse,
    pose_inverse_jacobian,
    wrap_angle,
)
from relloc_fuser.core.centralized import CentralizedEKF
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams
from relloc_fuser.core.relay import bearing_bias_covariance
from relloc_fuser.core.shared_frame import SharedFrameParams, compose_planar
from relloc_fuser.node_config import fuser_params, load_node_params, shared_params
from relloc_fuser.selfloc import calibration as cal
from relloc_fuser.selfloc.ekf import EkfSlam, LandmarkEKF, SelfLocParams
from relloc_fuser.selfloc.models import motion, motion_jacobians, process_noise
from relloc_fuser.selfloc.screening import RobotSightingScreen, ScreenParams

FloatArray = NDArray[np.float64]

#: published figures on MRCLAM dataset 6 (CoLo benchmark, as shipped: landmarks,
#: known initial poses, heading from ground truth): average absolute position error [m]
REFERENCE = {
    "LS-Cen (centralized)": 0.124,
    "LS-BDA": 0.130,
    "GS-CI (distributed)": 0.261,
    "dead reckoning (RMSE)": 1.92,
}

CONFIGS = ("a_r2r", "b_map", "c_slam")
#: row order of the report tables (configurations and the references beside them)
REPORT_ORDER = ("a_r2r", "b_map", "b_composed", "c_slam", "centralized", "dead_reckoning")


# ---------------------------------------------------------------------------
# calibration
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Calibration:
    """Noise figures from a calibration record (see :mod:`relloc_fuser.selfloc.calibration`).

    Units: latency [s]; q_v [m²/s]; q_omega [rad²/s]; σ [m] or [rad]; k [m/m];
    rho: lag-1 correlations; inflation: variance factors (1 + ρ)/(1 − ρ).
    q_v, q_omega: one PSD over all windows (:func:`cal.odometry_psd`, kept for
    the relative pose node's tracker); q_v0 + q_v_per_m |v| and q_omega0 +
    q_omega_per_rad |ω|: the motion-dependent model
    (:func:`cal.odometry_noise_model`) the self-localization filters, the
    fusers' odometry and the centralized EKF use (:meth:`psd`).
    """

    source: str
    latency: float
    q_v: float
    q_omega: float
    odometry_window: float
    lm_sigma_range0: float
    lm_range_per_m: float
    lm_sigma_bearing: float
    lm_rho_range: float
    lm_rho_bearing: float
    rr_sigma_range0: float
    rr_range_per_m: float
    rr_sigma_bearing: float
    rr_rho_range: float
    rr_rho_bearing: float
    q_v0: float = 0.0
    q_v_per_m: float = 0.0
    q_omega0: float = 0.0
    q_omega_per_rad: float = 0.0
    #: correlation of the relative range / bearing errors of different landmarks in one
    #: camera frame and the mean landmark sightings per frame (cal.frame_correlation;
    #: 0, 0, 1 in records without them: no frame inflation)
    lm_rho_frame_range: float = 0.0
    lm_rho_frame_bearing: float = 0.0
    lm_frame_size: float = 1.0
    #: (c₀, c₁, c₂) of the landmark range bias over the measured bearing
    #: (cal.range_bearing_bias; 0 in records without it: no correction); the
    #: landmark figures above are those of the corrected ranges
    lm_range_bias0: float = 0.0
    lm_range_bias1: float = 0.0
    lm_range_bias2: float = 0.0

    def psd(self, v: float, omega: float) -> tuple[float, float]:
        """(q_v [m²/s], q_ω [rad²/s]) of the odometry noise at input (v [m/s], ω [rad/s])."""
        if self.q_v_per_m == 0.0 and self.q_omega_per_rad == 0.0 and self.q_v0 == 0.0:
            return self.q_v, self.q_omega  # a record without the motion model
        return (
            max(self.q_v0, Q_FLOOR[0]) + self.q_v_per_m * abs(v),
            max(self.q_omega0, Q_FLOOR[1]) + self.q_omega_per_rad * abs(omega),
        )

    def landmark_params(self, gate_probability: float, seed: int) -> SelfLocParams:
        """Self-localization parameters: σ² inflated by the AR(1) and frame factors."""
        n = self.lm_frame_size
        fr = math.sqrt(
            cal.ar1_inflation(self.lm_rho_range) * cal.frame_inflation(self.lm_rho_frame_range, n)
        )
        fb = math.sqrt(
            cal.ar1_inflation(self.lm_rho_bearing)
            * cal.frame_inflation(self.lm_rho_frame_bearing, n)
        )
        q_v, q_w = self.psd(0.0, 0.0)
        return SelfLocParams(
            q_v=q_v,
            q_omega=q_w,
            q_v_per_m=self.q_v_per_m,
            q_omega_per_rad=self.q_omega_per_rad,
            sigma_range=self.lm_sigma_range0 * fr,
            range_sigma_per_m=self.lm_range_per_m * fr,
            sigma_bearing=self.lm_sigma_bearing * fb,
            range_bias=(self.lm_range_bias0, self.lm_range_bias1, self.lm_range_bias2),
            gate_probability=gate_probability,
            seed=seed,
        )

    def robot_noise(self, r: float, inflated: bool = True) -> tuple[float, float]:
        """(var_r [m²], var_α [rad²]) of a robot-to-robot sighting at range r [m].

        ``inflated``: with the AR(1) factors (for filters fusing the stream);
        without them, the error of one sighting (for one-shot tests).
        """
        fr = cal.ar1_inflation(self.rr_rho_range) if inflated else 1.0
        fb = cal.ar1_inflation(self.rr_rho_bearing) if inflated else 1.0
        var_r = (self.rr_sigma_range0**2 + (self.rr_range_per_m * r) ** 2) * fr
        return var_r, self.rr_sigma_bearing**2 * fb


#: [m²/s], [rad²/s] floor of the motion model's intercepts (the fit may give 0:
#: MRCLAM's robots at rest do not move; a positive floor keeps P well-posed)
Q_FLOOR = (1e-6, 1e-6)


#: The package's noise figures: :func:`calibrate` on all of MRCLAM dataset 6 (900 s, the
#: figures of relloc_fuser/config/selfloc_node.yaml). The evaluation's default on any other
#: sub-dataset: the scored data never fit them (out of sample by construction). The
#: MRCLAM robots, cameras and Vicon room are the same in every sub-dataset; the figures are
#: sensor properties a robot carries, not something it can fit at run time (no Vicon).
SHIPPED_CALIBRATION = Calibration(
    source="shipped: calibrate() on all of MRCLAM_Dataset6 (900 s)",
    latency=0.2,
    q_v=2.859e-4,
    q_omega=7.228e-4,
    odometry_window=5.0,
    lm_sigma_range0=0.0001,
    lm_range_per_m=0.01484,
    lm_sigma_bearing=0.01134,
    lm_rho_range=0.8844,
    lm_rho_bearing=0.6344,
    rr_sigma_range0=0.05615,
    rr_range_per_m=0.03330,
    rr_sigma_bearing=0.008992,
    rr_rho_range=0.9582,
    rr_rho_bearing=0.5567,
    q_v0=0.0,
    q_v_per_m=0.006409,
    q_omega0=2.402e-4,
    q_omega_per_rad=0.007136,
    lm_rho_frame_range=0.7669,
    lm_rho_frame_bearing=0.7791,
    lm_frame_size=1.905,
    lm_range_bias0=0.03403,
    lm_range_bias1=-0.003425,
    lm_range_bias2=-0.4596,
)
#: [s, Unix] recording start of the shipped figures' source (MRCLAM dataset 6): a dataset
#: with this start is the calibration source, scored by the half split instead
SHIPPED_SOURCE_START = 1248444175.103


def same_recording(ds: Any, start: float) -> bool:
    """Whether ``ds`` is the recording that started at ``start`` [s, Unix] (1 ms)."""
    return abs(float(ds.start_time) - start) < 1e-3


@dataclass(frozen=True)
class Protocol:
    """One scored run: noise figures, the window scored and the sentence stating it."""

    name: str
    calib: Calibration
    score_window: tuple[float, float] | None
    statement: str
    in_sample: bool = False


def protocols(
    ds: Any, calibration: str | None = None, split: str | None = None, load: Any = None
) -> list[Protocol]:
    """The runs of the evaluation protocol for ``ds`` (issue 14, item 6).

    * ``split`` ``first`` / ``second``: calibrate on that half of ``ds``, score the other
      (the filters run from the start, as a robot would); ``both``: the two directions;
    * ``calibration`` a directory: calibrate on that sub-dataset (``in-sample`` if it is
      the scored recording itself); ``shipped``: :data:`SHIPPED_CALIBRATION`;
      ``in-sample``: calibrate on ``ds`` itself (flagged, for comparison only);
    * neither (the default): the shipped figures, unless ``ds`` is their source
      (dataset 6), which is then scored by the half split in both directions.
    """
    length = ds.end_time - ds.start_time
    half = 0.5 * length
    name = Path(str(ds.path)).name

    def halves(which: str) -> Protocol:
        if which == "first":
            c, w = calibrate(crop(ds, 0.0, half)), (half, length + 1.0)
        else:
            c, w = calibrate(crop(ds, half, length + 1.0)), (0.0, half)
        return Protocol(
            f"calib_{which}",
            c,
            w,
            f"noise figures calibrated on the {which} half of {name}, the other half "
            f"[{w[0]:.0f}, {min(w[1], length):.0f}) s scored (out of sample; the filters "
            "run from the start)",
        )

    if split is not None and calibration is not None:
        raise ValueError("--split and --calibration exclude each other")
    if split in ("first", "second"):
        return [halves(split)]
    if split == "both":
        return [halves("first"), halves("second")]
    if split is not None:
        raise ValueError(f"split: first, second or both, got {split!r}")
    if calibration is None:
        if same_recording(ds, SHIPPED_SOURCE_START):
            return [halves("first"), halves("second")]
        calibration = "shipped"
    if calibration == "shipped":
        insample = same_recording(ds, SHIPPED_SOURCE_START)
        return [
            Protocol(
                "shipped",
                SHIPPED_CALIBRATION,
                None,
                "shipped noise figures (relloc_sim.mrclam_eval.SHIPPED_CALIBRATION, calibrated "
                f"on all of MRCLAM dataset 6), all of {name} scored "
                + ("(IN-SAMPLE: this is their source)" if insample else "(out of sample)"),
                insample,
            )
        ]
    if calibration == "in-sample":
        return [
            Protocol(
                "in_sample",
                calibrate(ds),
                None,
                f"noise figures calibrated on {name} itself and all of it scored (IN-SAMPLE, "
                "for comparison only)",
                True,
            )
        ]
    if load is None:
        from relloc_sim.mrclam.loader import load_dataset as load
    other = load(calibration)
    insample = same_recording(other, float(ds.start_time))
    return [
        Protocol(
            "calibration_dir",
            calibrate(other),
            None,
            f"noise figures calibrated on {Path(calibration).name}, all of {name} scored "
            + ("(IN-SAMPLE: the same recording)" if insample else "(out of sample)"),
            insample,
        )
    ]


def crop(ds: Any, t0: float, t1: float) -> Any:
    """The sub-dataset restricted to [t0, t1) [s from its start] (every stream of every robot)."""
    from relloc_sim.mrclam.loader import MrclamDataset, RobotData

    a, b = ds.start_time + t0, ds.start_time + t1
    robots = {}
    for rid, r in ds.robots.items():
        mo = (r.odom_t >= a) & (r.odom_t < b)
        mg = (r.truth_t >= a) & (r.truth_t < b)
        mm = (r.meas_t >= a) & (r.meas_t < b)
        robots[rid] = RobotData(
            r.robot_id,
            r.odom_t[mo],
            r.odom_v[mo],
            r.odom_w[mo],
            r.truth_t[mg],
            r.truth_xy[mg],
            r.truth_theta[mg],
            r.meas_t[mm],
            r.meas_barcode[mm],
            r.meas_subject[mm],
            r.meas_range[mm],
            r.meas_bearing[mm],
        )
    return MrclamDataset(Path(f"{ds.path}[{t0:g}s,{t1:g}s)"), robots, ds.barcodes, ds.landmarks)


def calibrate(ds: Any, odometry_window: float = 5.0) -> Calibration:
    """Estimate every noise figure of :class:`Calibration` from one MRCLAM sub-dataset."""
    from relloc_sim.mrclam.residuals import compute_residuals, outlier_mask

    recs = [
        cal.OdometryRecord(r.odom_t, r.odom_v, r.odom_w, r.truth_t, r.truth_xy, r.truth_theta)
        for r in ds.robots.values()
    ]
    latency = cal.odometry_latency(recs)
    q_v, q_w = cal.odometry_psd(recs, odometry_window, latency)
    om = cal.odometry_noise_model(recs, odometry_window, latency)
    out: dict[str, float] = {}
    for kind, pre in (("landmarks", "lm"), ("robots", "rr")):
        res = compute_residuals(ds, kind)
        if pre == "lm":  # the bearing-dependent range bias first, the rest on corrected ranges
            ok = ~outlier_mask(res)
            bias = cal.range_bearing_bias(
                res.range_true[ok], res.range_true[ok] + res.range_res[ok], res.bearing_meas[ok]
            )
            r_corr = cal.correct_range(res.range_true + res.range_res, res.bearing_meas, bias)
            res = replace(res, range_res=np.asarray(r_corr) - res.range_true)
            out.update(lm_range_bias0=bias[0], lm_range_bias1=bias[1], lm_range_bias2=bias[2])
        ok = ~outlier_mask(res)
        s0, k = cal.range_noise_model(res.range_true[ok], res.range_res[ok])
        key = (res.observer[ok] * 1000 + res.target[ok]).astype(float)  # one stream per pair
        out[f"{pre}_sigma_range0"] = s0
        out[f"{pre}_range_per_m"] = k
        out[f"{pre}_sigma_bearing"] = float(np.std(res.bearing_res[ok]))
        out[f"{pre}_rho_range"] = cal.lag1_correlation(
            res.t[ok], key, res.range_res[ok] / res.range_true[ok]
        )
        out[f"{pre}_rho_bearing"] = cal.lag1_correlation(res.t[ok], key, res.bearing_res[ok])
        if pre == "lm":
            obs, tgt = res.observer[ok].astype(float), res.target[ok].astype(float)
            rho_r, n_bar = cal.frame_correlation(
                res.t[ok], obs, tgt, res.range_res[ok] / res.range_true[ok]
            )
            rho_b, _ = cal.frame_correlation(res.t[ok], obs, tgt, res.bearing_res[ok])
            out.update(lm_rho_frame_range=rho_r, lm_rho_frame_bearing=rho_b, lm_frame_size=n_bar)
    return Calibration(
        source=str(ds.path),
        latency=latency,
        q_v=q_v,
        q_omega=q_w,
        odometry_window=odometry_window,
        q_v0=om.q_v0,
        q_v_per_m=om.q_v_per_m,
        q_omega0=om.q_omega0,
        q_omega_per_rad=om.q_omega_per_rad,
        **out,
    )


# ---------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------


@lru_cache(maxsize=1)
def _node_params() -> tuple[tuple[str, Any], ...]:
    return tuple(load_node_params().items())


def _node() -> dict[str, Any]:
    """fuser_node's shipped parameters (config/fuser_node.yaml, installed or source copy)."""
    return dict(_node_params())


@dataclass
class Settings:
    """Everything the run used besides the calibration (recorded in the results)."""

    #: [Hz] track lists between fusers (fuser_node ``broadcast_rate``)
    exchange_rate: float = field(default_factory=lambda: float(_node()["broadcast_rate"]))
    #: [Hz] increment packets between fusers with fusion="relay" (fuser_node
    #: ``relay_rate``; not used by the other fusion modes)
    increment_rate: float = field(default_factory=lambda: float(_node()["relay_rate"]))
    fuser_odom_rate: float = 10.0  # [Hz] odometry to the fusers (block averages)
    #: [rad] bearing error shared by an observer's fixes, added to the fusers' R as
    #: fuser_node does (its ``bearing_bias_sigma``)
    bearing_bias_sigma: float = field(
        default_factory=lambda: float(_node().get("bearing_bias_sigma", 0.0))
    )
    sample_rate: float = 1.0  # [Hz] evaluation samples (offset by half a period)
    gate_probability: float = 0.999  # self-localization and screening gates
    seed: int = 0
    duration: float | None = None  # [s] from the dataset start; None = all
    centralized: bool = True
    #: the centralized EKF carries every robot's odometry scale errors (δ_v, δ_ω),
    #: started from its known-map filter's estimates (CentralizedEKF ``scales``)
    centralized_scales: bool = True
    #: fuser parameters: fuser_node's shipped defaults (config/fuser_node.yaml through
    #: relloc_fuser.node_config, as the node builds them: fusion mode ``relay``, no
    #: ``ci_partial``, no differential-drive prior, the peer consistency check on) —
    #: the product path is the evaluated path (issue 14). Until round 7 the
    #: evaluation ran settings of its own here: fusion ``ci`` (the library default),
    #: ``ci_partial`` on and, for (b), ``nonholonomic_var`` 1e-4; ``--fuser`` sets
    #: them again for a comparison (recorded in the report)
    fuser: dict[str, Any] = field(default_factory=lambda: asdict(fuser_params(_node())))
    #: the wiring of selfloc_node to fuser_node in (b) and (c), which fuser_node.yaml
    #: cannot ship (it also serves robots without self-localization): the fuser waits
    #: for the first self-pose before it reports neighbours or sends its navigation
    #: track (fuser_node ``await_self_pose: true``), and its odometry is delayed by the
    #: calibrated latency (``odom_latency``, selfloc_node's). False: the node's YAML
    #: value, for comparison
    await_self_pose: bool = True
    #: per-configuration changes to ``fuser`` (none by default)
    fuser_config: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: [m] a track is dropped beyond this position σ (the library's default; the
    #: fuser engineer's studies.mrclam uses 3 m: more coverage, larger errors)
    max_position_std: float = 1.0
    #: settings of the neighbours in the shared ``map`` frame (b), see
    #: relloc_fuser.core.shared_frame.SharedFrameParams (fuser_node's defaults)
    shared: dict[str, Any] = field(default_factory=lambda: asdict(shared_params(_node())))
    #: [s from the dataset start] only samples in [t0, t1) are scored (None: all);
    #: the filters run over everything before, as a robot would
    score_window: tuple[float, float] | None = None
    #: configurations run (a subset of CONFIGS; b' and the centralized EKF need b_map)
    configs: tuple[str, ...] = CONFIGS
    #: [Hz] CoLo-definition figures (:func:`colo_figures`): grid rate (0 = not computed)
    colo_rate: float = 10.0
    #: [s from the dataset start] CoLo's time window; None = the scored window (all of
    #: the data in-sample). CoLo-AT runs a chosen duration from the dataset start; the
    #: window of its published dataset-6 figures could not be confirmed offline.
    colo_window: tuple[float, float] | None = None


@dataclass
class _Robot:
    rid: int
    fuser: Fuser
    selfloc: LandmarkEKF | EkfSlam | None
    screen: RobotSightingScreen


@dataclass
class _Series:
    t: list[float] = field(default_factory=list)
    e: list[FloatArray] = field(default_factory=list)
    P: list[FloatArray] = field(default_factory=list)


def _decimate(t: FloatArray, v: FloatArray, w: FloatArray, rate: float) -> tuple[FloatArray, ...]:
    """Block averages of the zero-order-hold odometry over 1/rate [s] blocks (same integral)."""
    if t.size < 2:
        return t, v, w
    T = 1.0 / rate
    edges = np.arange(t[0], t[-1] + T, T)
    dt = np.diff(np.append(t, t[-1]))
    s = np.concatenate([[0.0], np.cumsum(v * dt)])
    a = np.concatenate([[0.0], np.cumsum(w * dt)])
    tt = np.append(t, t[-1])
    S = np.interp(edges, tt, s)
    A = np.interp(edges, tt, a)
    return edges[:-1], np.diff(S) / T, np.diff(A) / T


def _truth_pose(ds: Any, rid: int, t: float) -> FloatArray | None:
    xy, th, ok = ds.robots[rid].truth_at(np.array([t]))
    if not ok[0]:
        return None
    return np.array([xy[0, 0], xy[0, 1], 0.0, th[0]])


def _relative(gl: FloatArray, gi: FloatArray) -> FloatArray:
    return pose_compose(pose_inverse(gl), gi)


def run(ds: Any, calib: Calibration, settings: Settings, log: Any = None) -> dict[str, Any]:
    """Run every configuration on ``ds`` and return the metrics (see :func:`summarize`)."""
    wall0 = time.time()
    configs = tuple(c for c in CONFIGS if c in settings.configs)
    ids = sorted(ds.robots)
    t0 = min(float(r.odom_t[0]) for r in ds.robots.values())
    t_start = ds.start_time
    t_end = ds.end_time if settings.duration is None else t_start + settings.duration
    fps = {
        c: FuserParams(**{**settings.fuser, **settings.fuser_config.get(c, {})}) for c in configs
    }
    slp = calib.landmark_params(settings.gate_probability, settings.seed)
    lm_map = {k: v for k, v in ds.landmarks.items()}
    sp = ScreenParams(gate_probability=settings.gate_probability)

    def make(config: str, rid: int) -> _Robot:
        f = Fuser(
            rid,
            fps[config],
            seed=settings.seed + rid,
            team=tuple(ids),
            shared=SharedFrameParams(**settings.shared),
        )
        f.max_position_std = settings.max_position_std
        sl: LandmarkEKF | EkfSlam | None = None
        if config == "b_map":
            sl = LandmarkEKF(lm_map, slp)
            f.await_navigation_pose = settings.await_self_pose
        elif config == "c_slam":
            sl = EkfSlam(slp)
            f.await_navigation_pose = settings.await_self_pose
        return _Robot(rid, f, sl, RobotSightingScreen(sp))

    teams = {c: {rid: make(c, rid) for rid in ids} for c in configs}

    # ---- events: (t, kind, robot, index) ----------------------------------
    K_ODOM, K_FODOM, K_LM, K_RR, K_EXCH, K_SAMPLE, K_COLO = range(7)
    ev_t, ev_k, ev_r, ev_i = [], [], [], []
    dec: dict[int, tuple[FloatArray, ...]] = {}
    for rid in ids:
        r = ds.robots[rid]
        m = r.odom_t + calib.latency <= t_end
        ev_t.append(r.odom_t[m] + calib.latency)
        ev_k.append(np.full(int(m.sum()), K_ODOM))
        ev_r.append(np.full(int(m.sum()), rid))
        ev_i.append(np.flatnonzero(m))
        dec[rid] = _decimate(r.odom_t, r.odom_v, r.odom_w, settings.fuser_odom_rate)
        td = dec[rid][0] + calib.latency
        m = td <= t_end
        ev_t.append(td[m])
        ev_k.append(np.full(int(m.sum()), K_FODOM))
        ev_r.append(np.full(int(m.sum()), rid))
        ev_i.append(np.flatnonzero(m))
        subj = r.meas_subject
        for kind, sel in ((K_LM, subj >= 6), (K_RR, (subj >= 1) & (subj <= 5) & (subj != rid))):
            sel = sel & (r.meas_t <= t_end)
            ev_t.append(r.meas_t[sel])
            ev_k.append(np.full(int(sel.sum()), kind))
            ev_r.append(np.full(int(sel.sum()), rid))
            ev_i.append(np.flatnonzero(sel))
    tx = np.arange(t0 + 1.0 / settings.exchange_rate, t_end, 1.0 / settings.exchange_rate)
    ts = np.arange(t0 + 0.5 / settings.sample_rate, t_end, 1.0 / settings.sample_rate)
    if settings.score_window is not None:  # honest protocol: score only the held-out part
        w0, w1 = settings.score_window
        ts = ts[(ts >= t_start + w0) & (ts < t_start + w1)]
    tc = np.zeros(0)
    if settings.colo_rate > 0.0:  # CoLo's definitions: a 10 Hz grid over its window
        tc = np.arange(t0 + 0.5 / settings.colo_rate, t_end, 1.0 / settings.colo_rate)
        cw = settings.colo_window or settings.score_window
        if cw is not None:
            tc = tc[(tc >= t_start + cw[0]) & (tc < t_start + cw[1])]
    K_INC = 7
    t_inc = (
        np.arange(t0 + 0.5 / settings.increment_rate, t_end, 1.0 / settings.increment_rate)
        if settings.increment_rate > 0.0 and any(fps[c].fusion == "relay" for c in configs)
        else np.zeros(0)
    )
    for arr, kind in ((tx, K_EXCH), (ts, K_SAMPLE), (tc, K_COLO), (t_inc, K_INC)):
        ev_t.append(arr)
        ev_k.append(np.full(arr.size, kind))
        ev_r.append(np.zeros(arr.size, dtype=int))
        ev_i.append(np.arange(arr.size))
    T = np.concatenate(ev_t)
    Kk = np.concatenate(ev_k)
    Rr = np.concatenate(ev_r)
    Ii = np.concatenate(ev_i)
    order = np.lexsort((Kk, T))

    # ---- centralized EKF (started from the b_map fixes) -------------------
    cen: CentralizedEKF | None = None

    def _scales(team: dict[int, _Robot]) -> dict[int, tuple[FloatArray, FloatArray]] | None:
        """Odometry scale errors (δ_v, δ_ω) and covariance of every known-map filter."""
        if not settings.centralized_scales:
            return None
        out = {}
        for rid2, rb in team.items():
            if rb.selfloc is None:
                return None
            out[rid2] = (rb.selfloc.x[3:5].copy(), rb.selfloc.P[3:5, 3:5].copy())
        return out

    cen_rejected: Counter = Counter()
    cen_fused = 0
    cen_reinit: list[float] = []  # [s from the start] re-initializations after divergence
    gate3 = float(chi2.ppf(settings.gate_probability, 3))
    # input PSDs (calib.psd); lateral velocity noise 1e-2 of the forward (nonholonomic)
    last_u: dict[int, tuple[float, float]] = {rid: (0.0, 0.0) for rid in ids}

    # ---- outputs -----------------------------------------------------------
    rel: dict[str, dict[tuple[int, int], _Series]] = {
        c: {(l, i): _Series() for l in ids for i in ids if l != i}
        for c in (*configs, "centralized", "b_composed")
    }
    #: (b') what the exchanged map poses alone give: ⊖g_l(t) ⊕ ĝ_i(t), with ĝ_i the
    #: pose robot i broadcast at the last exchange, predicted with its odometry then
    broadcast: dict[int, tuple[float, FloatArray, FloatArray, tuple[float, float]]] = {}
    absol: dict[str, dict[int, _Series]] = {
        c: {rid: _Series() for rid in ids} for c in ("b_map", "c_slam", "dead_reckoning")
    }
    colo_rel = {c: {p: _Series() for p in pairs} for c, pairs in rel.items()}
    colo_abs = {c: {rid: _Series() for rid in ids} for c in absol}
    slam_anchor: dict[int, FloatArray] = {}
    dr: dict[int, FloatArray] = {}
    dr_last: dict[int, tuple[float, float, float]] = {}
    n_exch = 0

    def robot_meas(rid: int, k: int) -> tuple[int, FloatArray, FloatArray, FloatArray]:
        r = ds.robots[rid]
        rng, b = float(r.meas_range[k]), float(r.meas_bearing[k])
        var_r, var_b = calib.robot_noise(rng)
        z, R = polar_to_cartesian_cov(rng, b, 0.0, var_r, var_b, var_b)
        v1r, v1b = calib.robot_noise(rng, inflated=False)
        _, R1 = polar_to_cartesian_cov(rng, b, 0.0, v1r, v1b, v1b)
        return int(r.meas_subject[k]), z, R, R1

    # truth labels of robot sightings, to score the screen (metrics only)
    labels = _label_robot_sightings(ds)
    screen_truth: dict[str, Counter] = {c: Counter() for c in configs}

    def record(t: float, rel_out: Any, abs_out: Any) -> None:
        """Score every configuration at t [s] into rel_out / abs_out (series per pair / robot)."""
        truth = {j: _truth_pose(ds, j, t) for j in ids}
        for c in configs:
            for rb in teams[c].values():
                rb.fuser.advance(t)
                gl = truth[rb.rid]
                if gl is None:
                    continue
                for j, est in rb.fuser.estimates().items():
                    gi = truth.get(j)
                    if gi is None or j == rb.rid or (rb.rid, j) not in rel_out[c]:
                        continue
                    _add_rel(
                        rel_out[c][(rb.rid, j)], t, est.x[:4], est.P[:4, :4], _relative(gl, gi)
                    )
                if rb.selfloc is not None and rb.selfloc.initialized:
                    g, P = rb.selfloc.pose()
                    if c == "b_map":
                        _add_abs(abs_out[c][rb.rid], t, g, P, gl)
                    else:
                        a = slam_anchor.get(rb.rid)
                        if a is None:
                            g0 = _truth_pose(ds, rb.rid, t0)
                            if g0 is None:
                                continue
                            a = slam_anchor[rb.rid] = np.array([g0[0], g0[1], g0[3]])
                        _add_abs(abs_out[c][rb.rid], t, _compose3(a, g), _anchored_cov(a, g, P), gl)
        for l in ids if "b_map" in teams else ():
            sl = teams["b_map"][l].selfloc
            if sl is None or not sl.initialized or truth[l] is None:
                continue
            gl_est, Pl = sl.pose()
            for i, (tb, gb, Pb, (vb, wb)) in broadcast.items():
                tl, ti = truth[l], truth[i]
                if i == l or tl is None or ti is None:
                    continue
                gi_est, Pi = _predict_broadcast(gb, Pb, vb, wb, t - tb, calib)
                x, P = _compose_poses(gl_est, Pl, gi_est, Pi)
                _add_rel(rel_out["b_composed"][(l, i)], t, x, P, _relative(tl, ti))
        if cen is not None:
            cen.predict(t)
            for l in ids:
                for i in ids:
                    tl, ti = truth[l], truth[i]
                    if l == i or tl is None or ti is None:
                        continue
                    x, P = _centralized_pair(cen, l, i)
                    _add_rel(rel_out["centralized"][(l, i)], t, x, P, _relative(tl, ti))
        for rid2, g in dr.items():
            gl = truth[rid2]
            if gl is not None:
                _add_abs(abs_out["dead_reckoning"][rid2], t, g, np.eye(3), gl)

    progress_every = max(1, order.size // 20)
    for n_ev, e in enumerate(order):
        t, kind, rid, k = float(T[e]), int(Kk[e]), int(Rr[e]), int(Ii[e])
        if log is not None and n_ev % progress_every == 0:
            log(f"  {100 * n_ev / order.size:5.1f} %  t = {t - t_start:7.1f} s")
        if kind == K_ODOM:
            r = ds.robots[rid]
            v, w = float(r.odom_v[k]), float(r.odom_w[k])
            for c in configs:
                sl = teams[c][rid].selfloc
                if sl is None:
                    continue
                sl.odometry(t, v, w)
            # dead reckoning of the raw odometry from the Vicon start pose (baseline)
            tr = float(r.odom_t[k])
            if rid not in dr:
                g = _truth_pose(ds, rid, tr)
                if g is not None:
                    dr[rid] = np.array([g[0], g[1], g[3]])
                    dr_last[rid] = (tr, v, w)
            else:
                tp, vp, wp = dr_last[rid]
                dr[rid] = motion(dr[rid], vp, wp, tr - tp)
                dr_last[rid] = (tr, v, w)
        elif kind == K_FODOM:
            _, dv, dw = dec[rid]
            v, w = float(dv[k]), float(dw[k])
            period = 1.0 / settings.fuser_odom_rate
            qv, qw = calib.psd(v, w)
            for c in configs:
                rb = teams[c][rid]
                rb.fuser.odometry(t, np.array([v, 0.0, 0.0]), w, qv / period, qw / period)
                if rb.selfloc is not None and rb.selfloc.initialized:
                    g, P = rb.selfloc.pose()
                    rb.fuser.set_navigation_pose(t, g, P, "map" if c == "b_map" else "")
            if cen is not None:
                cen.predict(t)
                cen.set_input(rid, np.array([v, 0.0, 0.0]), w, np.array([qv, 1e-2 * qv, 1e-10, qw]))
            last_u[rid] = (v, w)
        elif kind == K_LM:
            r = ds.robots[rid]
            for c in configs:
                sl = teams[c][rid].selfloc
                if sl is None:
                    continue
                sl.sighting(
                    t, int(r.meas_subject[k]), float(r.meas_range[k]), float(r.meas_bearing[k])
                )
        elif kind == K_RR:
            target, z, R, R1 = robot_meas(rid, k)
            # fuser_node adds the bearing bias an observer's fixes share for seconds to
            # each fix's R and its correlated part (fuser_node._measurement); the
            # centralized EKF, the evaluation's reference, keeps R
            B = bearing_bias_covariance(z, settings.bearing_bias_sigma)
            screened: str | None = None  # (b)'s screen verdict, reused by the centralized EKF
            for c in configs:
                rb = teams[c][rid]
                lms = None
                if rb.selfloc is not None and rb.selfloc.initialized:
                    lms = rb.selfloc.landmarks_in_body()
                reason = rb.screen.check(target, z, R, rb.fuser.mixtures.get(target, []), lms, R1)
                lab = labels.get((rid, k))
                if lab is not None:
                    screen_truth[c][("rejected_" if reason else "passed_") + lab] += 1
                if c == "b_map":
                    screened = reason
                if reason is None:
                    rb.fuser.correct(t, [Measurement(target, z, R + B, B)])
            if cen is not None and screened is not None:
                cen_rejected["screen"] += 1
            elif cen is not None:
                cen.predict(t)
                if cen.correct(rid, target, z, R, gate=gate3):
                    cen_fused += 1
                else:
                    cen_rejected["gate"] += 1
                if cen.diverged:
                    init = _centralized_initial(teams["b_map"], ids)
                    if init is not None:
                        cen.reinitialize(*init, scales=_scales(teams["b_map"]))
                        cen_reinit.append(t - t_start)
        elif kind == K_EXCH:
            n_exch += 1
            for rb in teams.get("b_map", {}).values():
                if rb.selfloc is not None and rb.selfloc.initialized:
                    g, P = rb.selfloc.pose()
                    broadcast[rb.rid] = (t, g, P, last_u[rb.rid])
            for c in configs:
                lists = [rb.fuser.track_list(t) for rb in teams[c].values()]
                for rb in teams[c].values():
                    for lst in lists:
                        if lst.sender_id != rb.rid:
                            rb.fuser.fuse(lst)
            if cen is None and settings.centralized and "b_map" in teams:
                init = _centralized_initial(teams["b_map"], ids)
                if init is not None:
                    cen = CentralizedEKF(
                        ids[0], ids, *init, scales=_scales(teams["b_map"]), scale_psd=slp.scale_psd
                    )
                    cen.predict(t)
                    for j, (v, w) in last_u.items():
                        qv, qw = calib.psd(v, w)
                        cen.set_input(
                            j, np.array([v, 0.0, 0.0]), w, np.array([qv, 1e-2 * qv, 1e-10, qw])
                        )
        elif kind == K_INC:
            for c in configs:
                pkts = [rb.fuser.increment_packet() for rb in teams[c].values()]
                for rb in teams[c].values():
                    for pkt in pkts:
                        if pkt is not None and pkt.sender_id != rb.rid:
                            rb.fuser.receive_increments(pkt)
        elif kind == K_SAMPLE:
            record(t, rel, absol)
        elif kind == K_COLO:
            record(t, colo_rel, colo_abs)
    wall = time.time() - wall0
    counters: dict[str, Any] = {}
    for c in configs:
        counters[c] = {
            str(rb.rid): {
                "screen_rejected": dict(rb.screen.rejected),
                "screen_passed": rb.screen.passed,
                "fuser_rejected": dict(rb.fuser.rejected),
                "selfloc_rejected": dict(rb.selfloc.rejected) if rb.selfloc is not None else {},
                "selfloc_fused": int(sum(rb.selfloc.accepted.values())) if rb.selfloc else 0,
                "landmarks_seen": rb.selfloc.landmarks_seen() if rb.selfloc else 0,
                "shared_frame": dict(rb.fuser.shared.counters),
            }
            for rb in teams[c].values()
        }
    counters["centralized"] = {
        "fused": cen_fused,
        "rejected": dict(cen_rejected),
        "divergences": int(cen.monitor.counters["divergence"]) if cen is not None else 0,
        "reinitialized_at_s": cen_reinit,
    }
    counters["screen_vs_truth"] = {c: dict(v) for c, v in screen_truth.items()}
    return {
        "rel": rel,
        "abs": absol,
        "colo_rel": colo_rel,
        "colo_abs": colo_abs,
        "n_colo_samples": int(tc.size),
        "counters": counters,
        "wall_time_s": wall,
        "exchanges": n_exch,
        "n_samples": int(ts.size),
        "dataset": str(ds.path),
        "t_start": t_start,
        "t_end": t_end,
    }


def _label_robot_sightings(ds: Any, near: float = 0.5) -> dict[tuple[int, int], str]:
    """Truth label of every robot sighting (observer, row): misread / outlier / inlier.

    ``misread``: the sighted point (from the observer's Vicon pose) is within
    ``near`` [m] of a landmark and more than 2·``near`` from the target's Vicon
    position (a landmark barcode read as a robot's); ``outlier``: a residual
    beyond 5 robust σ (relloc_sim.mrclam.residuals) that is not a misread;
    ``inlier`` otherwise. Sightings without Vicon are not labelled.
    """
    from relloc_sim.mrclam.residuals import compute_residuals, outlier_mask

    res = compute_residuals(ds, "robots")
    out = outlier_mask(res)
    lm = np.array([v[:2] for v in ds.landmarks.values()]).reshape(-1, 2)
    labels: dict[tuple[int, int], str] = {}
    for o, r in ds.robots.items():
        sel = np.flatnonzero((r.meas_subject >= 1) & (r.meas_subject <= 5) & (r.meas_subject != o))
        if sel.size == 0:
            continue
        t = r.meas_t[sel]
        xy, th, ok = r.truth_at(t)
        a = th + r.meas_bearing[sel]
        p = xy + r.meas_range[sel, None] * np.column_stack([np.cos(a), np.sin(a)])
        for n, kk in enumerate(sel):
            k = int(kk)
            j = int(r.meas_subject[k])
            if not ok[n] or j not in ds.robots:
                continue
            pj, _, okj = ds.robots[j].truth_at(t[n : n + 1])
            if not okj[0]:
                continue
            d_lm = float(np.min(np.linalg.norm(lm - p[n], axis=1))) if lm.size else np.inf
            if d_lm < near and float(np.linalg.norm(pj[0] - p[n])) > 2.0 * near:
                labels[(int(o), k)] = "misread"
            else:
                labels[(int(o), k)] = "inlier"
    key = {
        (int(o), float(tt), int(j)): bool(b)
        for o, tt, j, b in zip(res.observer, res.t, res.target, out, strict=True)
    }
    for (o2, k2), lab in list(labels.items()):
        r = ds.robots[o2]
        if lab == "inlier" and key.get((o2, float(r.meas_t[k2]), int(r.meas_subject[k2]))):
            labels[(o2, k2)] = "outlier"
    return labels


def _compose3(a: FloatArray, g: FloatArray) -> FloatArray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array(
        [a[0] + c * g[0] - s * g[1], a[1] + s * g[0] + c * g[1], float(wrap_angle(a[2] + g[2]))]
    )


#: [m], [rad] standard deviation of the tie of a SLAM start frame to the room (the
#: Vicon start pose): without it the first samples of a SLAM run, whose own
#: covariance is ~0 by definition of the frame, score a meaningless NEES (1e6)
SLAM_ANCHOR_STD = (0.01, 0.01)


def _anchored_cov(a: FloatArray, g: FloatArray, P: FloatArray) -> FloatArray:
    """Covariance (3, 3) of a ⊕ g: g's P rotated into the room plus the anchor's uncertainty."""
    c, s = math.cos(a[2]), math.sin(a[2])
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    Ja = np.eye(3)
    Ja[0, 2] = -s * g[0] - c * g[1]
    Ja[1, 2] = c * g[0] - s * g[1]
    sp, sa = SLAM_ANCHOR_STD
    Pa = np.diag([sp**2, sp**2, sa**2])
    return Rz @ P @ Rz.T + Ja @ Pa @ Ja.T


def _add_rel(s: _Series, t: float, x: FloatArray, P: FloatArray, truth: FloatArray) -> None:
    e = x - truth
    e[2] = 0.0  # planar robots: z is not scored
    e[3] = float(wrap_angle(e[3]))
    P = P.copy()
    P[2, :] = 0.0
    P[:, 2] = 0.0
    s.t.append(t)
    s.e.append(e)
    s.P.append(P)


def _add_abs(s: _Series, t: float, g: FloatArray, P: FloatArray, truth: FloatArray) -> None:
    e = np.array([g[0] - truth[0], g[1] - truth[1], 0.0, float(wrap_angle(g[2] - truth[3]))])
    P4 = np.zeros((4, 4))
    idx = [0, 1, 3]
    P4[np.ix_(idx, idx)] = P
    s.t.append(t)
    s.e.append(e)
    s.P.append(P4)


def _centralized_initial(
    team: dict[int, _Robot], ids: list[int]
) -> tuple[dict[int, FloatArray], FloatArray] | None:
    """Initial poses x^{l,i} (4,) relative to robot ids[0] and their joint covariance.

    From the known-map fixes g_k (3,), P_k of all robots (independent
    filters): x^{l,i} = ⊖g_l ⊕ g_i, covariance J blkdiag(P_1..P_N) Jᵀ — the
    blocks are correlated through robot l's fix. z: 0 with variance 1e-6 m².
    None while a robot has no fix.
    """
    poses = {}
    for rid, rb in team.items():
        sl = rb.selfloc
        if sl is None or not sl.initialized:
            return None
        poses[rid] = sl.pose()
    l = ids[0]
    others = ids[1:]
    col = {r: 3 * k for k, r in enumerate(ids)}
    S = np.zeros((3 * len(ids), 3 * len(ids)))
    for r in ids:
        S[col[r] : col[r] + 3, col[r] : col[r] + 3] = poses[r][1]
    J = np.zeros((4 * len(others), 3 * len(ids)))
    x0 = {}
    for k, i in enumerate(others):
        xr, Ji = compose_planar(poses[l][0], poses[i][0])
        x0[i] = np.array([xr[0], xr[1], 0.0, xr[2]])
        rows = [4 * k, 4 * k + 1, 4 * k + 3]
        J[np.ix_(rows, range(col[l], col[l] + 3))] = Ji[:, :3]
        J[np.ix_(rows, range(col[i], col[i] + 3))] = Ji[:, 3:]
    P0 = J @ S @ J.T
    for k in range(len(others)):
        P0[4 * k + 2, 4 * k + 2] = 1e-6
    return x0, 0.5 * (P0 + P0.T)


def _predict_broadcast(
    g: FloatArray, P: FloatArray, v: float, w: float, dt: float, calib: Calibration
) -> tuple[FloatArray, FloatArray]:
    """A broadcast pose (3,), P (3, 3) predicted by dt [s] with the odometry held at broadcast."""
    if dt <= 0.0:
        return g, P
    F, G = motion_jacobians(g, v, w, dt)
    return motion(g, v, w, dt), F @ P @ F.T + process_noise(G, *calib.psd(v, w), dt)


def _compose_poses(
    gl: FloatArray, Pl: FloatArray, gi: FloatArray, Pi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """x^{l,i} = ⊖g_l ⊕ g_i (4,) and its covariance (4, 4) from independent planar poses."""
    a = np.array([gl[0], gl[1], 0.0, gl[2]])
    b = np.array([gi[0], gi[1], 0.0, gi[2]])
    idx = [0, 1, 3]
    Pa = np.zeros((4, 4))
    Pb = np.zeros((4, 4))
    Pa[np.ix_(idx, idx)] = Pl
    Pb[np.ix_(idx, idx)] = Pi
    inv = pose_inverse(a)
    J_inv = pose_inverse_jacobian(a)
    J1, J2 = pose_compose_jacobians(inv, b)
    C = J1 @ J_inv @ Pa @ J_inv.T @ J1.T + J2 @ Pb @ J2.T
    C[2, 2] = 1e-6
    return pose_compose(inv, b), C


def _centralized_pair(ekf: CentralizedEKF, l: int, i: int) -> tuple[FloatArray, FloatArray]:
    """x^{l,i} = ⊖x^{1,l} ⊕ x^{1,i} (4,) and its covariance from the joint EKF covariance."""
    ref = ekf.l
    if l == ref:
        return ekf.estimate(i)
    kl = ekf.index[l]
    xl = ekf.x[kl : kl + 4]
    inv = pose_inverse(xl)
    J_inv = pose_inverse_jacobian(xl)
    if i == ref:
        return inv, J_inv @ ekf.P[kl : kl + 4, kl : kl + 4] @ J_inv.T
    ki = ekf.index[i]
    xi = ekf.x[ki : ki + 4]
    J1, J2 = pose_compose_jacobians(inv, xi)
    idx = np.r_[kl : kl + 4, ki : ki + 4]
    P = ekf.P[np.ix_(idx, idx)]
    J = np.hstack([J1 @ J_inv, J2])
    return pose_compose(inv, xi), J @ P @ J.T


# ---------------------------------------------------------------------------
# metrics and reports
# ---------------------------------------------------------------------------


def _error_series(observer: int, target: int, s: _Series) -> Any:
    from relloc_sim.eval.metrics import ErrorSeries

    if not s.t:
        return ErrorSeries(observer, target, np.zeros(0), np.zeros((0, 4)), np.zeros((0, 4, 4)))
    return ErrorSeries(observer, target, np.array(s.t), np.array(s.e), np.array(s.P))


def _pair_stats(err: Any, n_samples: int, with_cov: bool = True) -> dict[str, Any]:
    from relloc_sim.eval.metrics import accuracy, consistency

    if len(err) == 0:
        return {"n": 0, "coverage": 0.0}
    acc = accuracy(err)
    pos = np.linalg.norm(err.e[:, :2], axis=1)
    out: dict[str, Any] = {
        "n": len(err),
        "coverage": len(err) / max(n_samples, 1),
        "rmse_position": acc.rmse_planar,
        "mean_position_error": float(np.mean(pos)),
        "rmse_heading": acc.rmse_theta,
    }
    if with_cov:
        cons = consistency([err], states=("x", "y", "theta"))
        out["anees"] = cons.anees
        out["anees_bounds"] = [cons.anees_lo, cons.anees_hi]
        out["nees_fraction_inside"] = cons.fraction_inside
    return out


def summarize(
    res: dict[str, Any], calib: Calibration, settings: Settings, protocol: str | None = None
) -> dict[str, Any]:
    """Metrics per configuration: per ordered pair, per robot, and averages.

    ``protocol``: the sentence stating where the noise figures come from and what is
    scored (:class:`Protocol`); by default inferred from the calibration's source.
    """
    n_samples = int(res["n_samples"])
    out: dict[str, Any] = {
        "dataset": str(res.get("dataset", calib.source)),
        "calibration_source": calib.source,
        "duration_s": res["t_end"] - res["t_start"],
        "wall_time_s": res["wall_time_s"],
        "reference_dataset6": REFERENCE,
        "calibration": asdict(calib),
        "selfloc_params": calib.landmark_params(settings.gate_probability, settings.seed).as_dict(),
        "settings": asdict(settings),
        "protocol": protocol
        or (
            f"noise figures calibrated on {calib.source}; scored "
            + (
                "on the same data (in-sample)"
                if settings.score_window is None and calib.source == res.get("dataset")
                else (
                    f"on [{settings.score_window[0]:.0f}, {settings.score_window[1]:.0f}) s"
                    if settings.score_window is not None
                    else "on all of it"
                )
            )
        ),
        "ground_truth_use": [
            "calibration of noise figures (odometry latency and PSD, range/bearing "
            "noise models, their AR(1) correlation and their correlation within a camera "
            "frame) on the calibration data the protocol names, never on the data scored",
            "error metrics (all)",
            "SLAM start frame placed in the room at the Vicon start pose (absolute metric only)",
            "dead-reckoning baseline starts at the Vicon start pose",
        ],
        "configs": {},
        "counters": res["counters"],
    }
    for c, pairs in res["rel"].items():
        per_pair: dict[str, Any] = {}
        for (l, i), s in sorted(pairs.items()):
            per_pair[f"{l}->{i}"] = _pair_stats(_error_series(l, i, s), n_samples)
        entry: dict[str, Any] = {"pairs": per_pair}
        entry["relative_mean"] = _average(per_pair)
        if c in res["abs"]:
            per_robot = {
                str(r): _pair_stats(_error_series(r, 0, s), n_samples)
                for r, s in sorted(res["abs"][c].items())
            }
            entry["absolute"] = per_robot
            entry["absolute_mean"] = _average(per_robot)
        out["configs"][c] = entry
    out["colo"] = colo_figures(res)
    dr = {
        str(r): _pair_stats(_error_series(r, 0, s), n_samples, with_cov=False)
        for r, s in sorted(res["abs"]["dead_reckoning"].items())
    }
    out["configs"]["dead_reckoning"] = {"absolute": dr, "absolute_mean": _average(dr)}
    return out


def colo_figures(res: dict[str, Any]) -> dict[str, Any]:
    """Figures in CoLo's definitions (Chen & Mehta, ICRA 2019, CoLo-AT's analysis).

    On the ``colo_rate`` grid (10 Hz) over CoLo's window: "average location
    deviation" = the mean Euclidean position error [m] pooled over the samples
    of all robots (absolute) or all 20 ordered pairs (relative), beside its
    RMSE and the fraction of grid samples with an estimate (coverage).
    """
    n = max(int(res.get("n_colo_samples", 0)), 1)
    out: dict[str, Any] = {"grid_samples": int(res.get("n_colo_samples", 0))}
    for key, series in (
        ("relative", res.get("colo_rel", {})),
        ("absolute", res.get("colo_abs", {})),
    ):
        for c, per in series.items():
            errs = [np.linalg.norm(np.asarray(s.e)[:, :2], axis=1) for s in per.values() if s.t]
            if not errs:
                continue
            e = np.concatenate(errs)
            out.setdefault(c, {})[key] = {
                "average_location_deviation": float(np.mean(e)),
                "rmse": float(np.sqrt(np.mean(e * e))),
                "coverage": float(e.size / (n * len(per))),
                "n": int(e.size),
            }
    return out


def _average(d: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Pooled averages: RMSE pooled over samples (sqrt of mean of MSE weighted by n)."""
    items = [v for v in d.values() if v.get("n", 0) > 0]
    if not items:
        return {"n": 0}
    n = np.array([v["n"] for v in items], dtype=float)
    out: dict[str, Any] = {
        "n": int(n.sum()),
        "coverage": float(np.mean([v["coverage"] for v in d.values()])),
    }
    for key in ("rmse_position", "rmse_heading"):
        out[key] = float(np.sqrt(np.sum(n * np.array([v[key] ** 2 for v in items])) / n.sum()))
    out["mean_position_error"] = float(
        np.sum(n * np.array([v["mean_position_error"] for v in items])) / n.sum()
    )
    if "anees" in items[0]:
        out["anees_mean_of_pairs"] = float(np.mean([v["anees"] for v in items]))
        out["anees_median_of_pairs"] = float(np.median([v["anees"] for v in items]))
    return out


def markdown(summary: dict[str, Any]) -> str:
    """The results table and the settings, as markdown."""
    cfg = summary["configs"]
    names = {
        "a_r2r": "(a) robot-to-robot only (fuser)",
        "b_map": "(b) + known-map landmark EKF",
        "b_composed": "(b') exchanged map poses composed (no fuser)",
        "c_slam": "(c) + EKF SLAM",
        "centralized": "centralized EKF (§5.2), robot-to-robot",
        "dead_reckoning": "dead reckoning (from Vicon start pose)",
    }

    def f(v: Any, d: int = 3) -> str:
        return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{d}f}"

    lines = [
        f"# MRCLAM evaluation — {Path(summary['dataset']).name}",
        "",
        f"**Protocol: {summary['protocol']}.**",
        "",
        f"Duration {summary['duration_s']:.0f} s, wall time {summary['wall_time_s']:.0f} s. "
        "Heading estimated by every filter (never taken from ground truth). Ground truth is used "
        "for: " + "; ".join(summary["ground_truth_use"]) + ".",
        "",
        "| configuration | abs. mean err [m] | abs. RMSE [m] | abs. heading RMSE [rad] | "
        "abs. ANEES | rel. mean err [m] | rel. RMSE [m] | rel. heading RMSE [rad] | "
        "rel. ANEES (median of pairs) | rel. coverage |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key in REPORT_ORDER:
        e = cfg.get(key, {})
        a = e.get("absolute_mean", {})
        r = e.get("relative_mean", {})
        lines.append(
            f"| {names[key]} | {f(a.get('mean_position_error'))} | {f(a.get('rmse_position'))} | "
            f"{f(a.get('rmse_heading'))} | {f(a.get('anees_mean_of_pairs'), 2)} | "
            f"{f(r.get('mean_position_error'))} | {f(r.get('rmse_position'))} | "
            f"{f(r.get('rmse_heading'))} | {f(r.get('anees_median_of_pairs'), 2)} | "
            f"{f(r.get('coverage'), 2)} |"
        )
    colo = summary.get("colo", {})
    if colo.get("grid_samples"):
        st0 = summary["settings"]
        win = st0.get("colo_window") or st0.get("score_window")
        lines += [
            "",
            f"In CoLo's definitions ({st0.get('colo_rate', 10.0):g} Hz grid, "
            + (f"window [{win[0]:.0f}, {win[1]:.0f}) s" if win else "the whole run")
            + ", pooled over the 5 robots / 20 ordered pairs; average location deviation = "
            "mean Euclidean position error):",
            "",
            "| configuration | abs. avg. location deviation [m] | abs. RMSE [m] | "
            "rel. avg. location deviation [m] | rel. RMSE [m] | rel. coverage |",
            "|---|---|---|---|---|---|",
        ]
        for key in REPORT_ORDER:
            e = colo.get(key)
            if not e:
                continue
            a = e.get("absolute", {})
            r = e.get("relative", {})
            lines.append(
                f"| {names[key]} | {f(a.get('average_location_deviation'))} | "
                f"{f(a.get('rmse'))} | {f(r.get('average_location_deviation'))} | "
                f"{f(r.get('rmse'))} | {f(r.get('coverage'), 2)} |"
            )
    cc = summary["counters"].get("centralized", {})
    if cc:
        rej = cc.get("rejected", {})
        at = ", ".join(f"{v:.0f}" for v in cc.get("reinitialized_at_s", []))
        lines += [
            "",
            f"Centralized EKF: {cc.get('fused', 0)} sightings fused, {rej.get('gate', 0)} gated, "
            f"{rej.get('screen', 0)} removed by (b)'s screen; divergence detected "
            f"{cc.get('divergences', 0)} times"
            + (f", re-initialized from the known-map fixes at {at} s" if at else "")
            + " (relloc_fuser.core.centralized.DivergenceMonitor).",
        ]
    sf: Counter[str] = Counter()
    for rob in summary["counters"].get("b_map", {}).values():
        sf.update(rob.get("shared_frame", {}))
    if sf:
        lines += [
            "",
            f"(b) shared-frame fusion (relloc_fuser.core.shared_frame): {sf['fused']} sightings "
            f"fused into the composed self-poses, {sf['gated']} gated, {sf['inflated']} "
            "inflations of a pair's self-pose prior after repeated gated sightings.",
        ]
    st = summary["settings"]
    node_fp = asdict(fuser_params(_node()))
    over = {k: v for k, v in st["fuser"].items() if node_fp.get(k, v) != v}
    cfg_over = "; ".join(
        f"{k}: " + ", ".join(f"{n} = {v}" for n, v in d.items())
        for k, d in st.get("fuser_config", {}).items()
    )
    lines += [
        "",
        "Fuser settings on this data: fuser_node's shipped defaults "
        "(config/fuser_node.yaml via relloc_fuser.node_config)"
        + (
            ", changed by --fuser: " + ", ".join(f"{n} = {v}" for n, v in over.items())
            if over
            else ""
        )
        + f"; fusion = {st['fuser'].get('fusion')}"
        + (
            f" (increment packets at {st['increment_rate']:g} Hz)"
            if st["fuser"].get("fusion") == "relay"
            else ""
        )
        + f"; await_self_pose = {st.get('await_self_pose')} in (b)/(c) (the selfloc_node "
        "wiring; fuser_node.yaml ships false), odometry delayed by the calibrated latency"
        + f"; track lists exchanged at {st['exchange_rate']:g} Hz; "
        f"ci_partial = {st['fuser'].get('ci_partial')}; nonholonomic_var = "
        f"{st['fuser'].get('nonholonomic_var')}; consistency_check = "
        f"{st['fuser'].get('consistency_check')}"
        + (f"; per configuration: {cfg_over}" if cfg_over else "")
        + f"; tracks dropped beyond a position σ of {st['max_position_std']:g} m. "
        "Robot-to-robot sightings are sparse (camera field of view): a pair is sighted in "
        "2-22 % of the seconds, with gaps of up to 440 s, so (a) tracks a neighbour only "
        "around sightings and its relative heading drifts between them (the thesis, §5.4, "
        "left these measurements out for this reason).",
    ]
    lines += [
        "",
        "Reference figures (CoLo, dataset 6, landmarks + known initial poses + "
        "ground-truth heading; average absolute position error):",
        "",
    ]
    for k, v in summary["reference_dataset6"].items():
        lines.append(f"* {k}: {v} m")
    lines += [
        "",
        "## Per robot, absolute (b) / (c)",
        "",
        "| robot | (b) mean [m] | (b) RMSE [m] | (b) heading RMSE [rad] | (c) RMSE [m] "
        "| dead reckoning RMSE [m] |",
        "|---|---|---|---|---|---|",
    ]
    for rid in sorted(cfg["dead_reckoning"]["absolute"]):
        b = cfg.get("b_map", {}).get("absolute", {}).get(rid, {})
        c = cfg.get("c_slam", {}).get("absolute", {}).get(rid, {})
        d = cfg["dead_reckoning"]["absolute"].get(rid, {})
        lines.append(
            f"| {rid} | {f(b.get('mean_position_error'))} | {f(b.get('rmse_position'))} | "
            f"{f(b.get('rmse_heading'))} | {f(c.get('rmse_position'))} | "
            f"{f(d.get('rmse_position'))} |"
        )
    lines += [
        "",
        "## Per ordered pair, relative position RMSE [m] / heading RMSE [rad] / ANEES",
        "",
        "| pair | (a) | (b) | (c) | centralized |",
        "|---|---|---|---|---|",
    ]
    for pair in next(iter(cfg[k]["pairs"] for k in cfg if "pairs" in cfg[k])):
        row = [pair]
        for key in ("a_r2r", "b_map", "c_slam", "centralized"):
            p = cfg.get(key, {}).get("pairs", {}).get(pair, {})
            row.append(
                f"{f(p.get('rmse_position'))} / {f(p.get('rmse_heading'))} / {f(p.get('anees'), 1)}"
            )
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "## Settings", "", "```json"]
    import json

    lines.append(
        json.dumps(
            {
                "calibration": summary["calibration"],
                "selfloc_params": summary["selfloc_params"],
                "settings": summary["settings"],
            },
            indent=2,
            default=str,
        )
    )
    lines += ["```", ""]
    return "\n".join(lines)


def relpose_section(
    ds: Any, calib: Calibration, settings: Settings, target_velocities: str, log: Any = None
) -> dict[str, Any]:
    """relative_pose_node (one tracker per robot, shipped YAML) on the same data, scored at
    the same 1 Hz samples as the fusers (:mod:`relloc_sim.mrclam_relpose`)."""
    from relloc_sim.mrclam_relpose import run_relpose, summarize_relpose

    t_end = ds.end_time if settings.duration is None else ds.start_time + settings.duration
    t0 = min(float(r.odom_t[0]) for r in ds.robots.values())
    ts = np.arange(t0 + 0.5 / settings.sample_rate, t_end, 1.0 / settings.sample_rate)
    if settings.score_window is not None:
        w0, w1 = settings.score_window
        ts = ts[(ts >= ds.start_time + w0) & (ts < ds.start_time + w1)]
    if log is not None:
        log(f"relative_pose_node: target velocities {target_velocities}")
    res = run_relpose(
        ds,
        calib,
        t_end,
        ts,
        target_velocities=target_velocities,
        exchange_rate=settings.exchange_rate,
    )
    out = summarize_relpose(res)
    out["target_velocities"] = target_velocities
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dataset", help="MRCLAM sub-dataset directory (e.g. .../MRCLAM_Dataset6)")
    ap.add_argument(
        "--out", default="bench/results/mrclam", help="output path prefix (.json/.md added)"
    )
    ap.add_argument("--duration", type=float, default=None, help="seconds of data from the start")
    ap.add_argument("--quick", action="store_true", help="same as --duration 120")
    ap.add_argument(
        "--calibration",
        default=None,
        metavar="DIR|shipped|in-sample",
        help="noise figures: calibrated on sub-dataset DIR, the shipped ones (calibrated on "
        "dataset 6), or in-sample (fit on the scored data: comparison only). Default: shipped, "
        "or on dataset 6 (their source) the half split in both directions",
    )
    ap.add_argument(
        "--split",
        choices=("first", "second", "both"),
        default=None,
        help="honest protocol on one sub-dataset: calibrate on this half, score the other",
    )
    ap.add_argument("--no-centralized", action="store_true")
    ap.add_argument(
        "--colo-rate", type=float, default=10.0, help="[Hz] CoLo-definition grid (0 = off)"
    )
    ap.add_argument(
        "--colo-window",
        default=None,
        metavar="T0,T1",
        help="[s from the dataset start] CoLo's window (default: the scored window)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--configs",
        default=",".join(CONFIGS),
        help="comma-separated subset of " + ",".join(CONFIGS),
    )
    ap.add_argument("--max-position-std", type=float, default=1.0, help="[m] fuser track-drop σ")
    ap.add_argument(
        "--exchange-rate",
        type=float,
        default=None,
        help="[Hz] track lists between the fusers (default: fuser_node broadcast_rate)",
    )
    ap.add_argument(
        "--relpose-target-velocities",
        choices=("none", "track_lists", "off"),
        default="track_lists",
        help="relative_pose_node section: neighbour velocities as the fusers exchange them "
        "in their TrackLists (default; chosen on dataset 6's first half: TRACKING on 2 %% of "
        "its samples at 0.39 rad heading RMSE, ANEES 3.0), none (the node's own default), "
        "or off (section not run)",
    )
    ap.add_argument(
        "--fuser",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a fuser parameter of fuser_node.yaml's defaults for every configuration "
        "(comparison only, e.g. fusion=ci; the report records it)",
    )
    ap.add_argument(
        "--await-self-pose",
        choices=("true", "false"),
        default="true",
        help="fuser_node await_self_pose in (b)/(c): true (the selfloc_node wiring, default) "
        "or false (fuser_node.yaml's value; comparison)",
    )
    ap.add_argument(
        "--shared",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a SharedFrameParams field (development; the report records it)",
    )
    args = ap.parse_args(argv)
    from relloc_sim.eval.report import write_json
    from relloc_sim.mrclam.loader import load_dataset

    ds = load_dataset(args.dataset)
    runs = protocols(ds, args.calibration, args.split)
    settings = Settings(
        duration=120.0 if args.quick else args.duration,
        centralized=not args.no_centralized,
        await_self_pose=args.await_self_pose == "true",
        seed=args.seed,
        max_position_std=args.max_position_std,
        **({} if args.exchange_rate is None else {"exchange_rate": args.exchange_rate}),
        configs=tuple(c for c in args.configs.split(",") if c),
        colo_rate=args.colo_rate,
        colo_window=(
            tuple(float(v) for v in args.colo_window.split(","))  # type: ignore[arg-type]
            if args.colo_window
            else None
        ),
    )
    for kv in args.fuser:
        name, _, val = kv.partition("=")
        settings.fuser[name] = _parse_like(settings.fuser[name], val)
    for kv in args.shared:
        name, _, val = kv.partition("=")
        settings.shared[name] = type(settings.shared[name])(float(val))

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    summaries: dict[str, dict[str, Any]] = {}
    mds: list[str] = []
    for prot in runs:
        log(f"protocol: {prot.statement}")
        st = replace(settings, score_window=prot.score_window)
        res = run(ds, prot.calib, st, log)
        summary = summarize(res, prot.calib, st, prot.statement)
        if args.relpose_target_velocities != "off":
            summary["relative_pose_node"] = relpose_section(
                ds, prot.calib, st, args.relpose_target_velocities, log
            )
        md = markdown(summary)
        if "relative_pose_node" in summary:
            from relloc_sim.mrclam_relpose import markdown_relpose

            md += "\n".join(markdown_relpose(summary["relative_pose_node"])) + "\n"
        summaries[prot.name] = summary
        mds.append(md)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if len(runs) == 1:
        write_json(out.with_suffix(".json"), summaries[runs[0].name])
        md = mds[0]
    else:
        write_json(
            out.with_suffix(".json"),
            {"protocol": [p.statement for p in runs], "runs": summaries},
        )
        md = "\n".join([*protocol_table(runs, summaries), *mds])
    out.with_suffix(".md").write_text(md)
    print(md)
    return 0


def _parse_like(old: Any, val: str) -> Any:
    """``val`` converted to the type of ``old`` (bool: true/false/1/0)."""
    if isinstance(old, bool):
        if val.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"not a bool: {val!r}")
        return val.lower() in ("true", "1")
    return type(old)(val)


def protocol_table(runs: list[Protocol], summaries: dict[str, dict[str, Any]]) -> list[str]:
    """Header of a several-run report: the protocol of each run and its main figures."""

    def g(s: dict[str, Any], cfg: str, part: str, key: str) -> str:
        v = s.get("configs", {}).get(cfg, {}).get(part, {}).get(key)
        return "—" if v is None or not math.isfinite(v) else f"{v:.3f}"

    name = Path(str(next(iter(summaries.values()))["dataset"])).name
    lines = [
        f"# MRCLAM evaluation — {name}, {len(runs)} runs",
        "",
        "**Protocol: the noise figures are never fit on the data scored.**",
        "",
    ]
    lines += [f"* run {k + 1}: {p.statement}." for k, p in enumerate(runs)]
    lines += ["", "| figure | " + " | ".join(f"run {k + 1}" for k in range(len(runs))) + " |"]
    lines.append("|---|" + "---|" * len(runs))
    rows = (
        ("(b) relative RMSE [m]", "b_map", "relative_mean", "rmse_position"),
        (
            "(b') composed self-poses, relative RMSE [m]",
            "b_composed",
            "relative_mean",
            "rmse_position",
        ),
        ("(b) relative ANEES, median of pairs", "b_map", "relative_mean", "anees_median_of_pairs"),
        (
            "(b') relative ANEES, median of pairs",
            "b_composed",
            "relative_mean",
            "anees_median_of_pairs",
        ),
        ("(b) absolute mean error [m]", "b_map", "absolute_mean", "mean_position_error"),
        ("centralized EKF relative RMSE [m]", "centralized", "relative_mean", "rmse_position"),
        ("(c) SLAM absolute RMSE [m]", "c_slam", "absolute_mean", "rmse_position"),
        ("(c) SLAM absolute ANEES", "c_slam", "absolute_mean", "anees_mean_of_pairs"),
        ("(a) relative RMSE [m]", "a_r2r", "relative_mean", "rmse_position"),
    )
    for label, cfg, part, key in rows:
        lines.append(
            f"| {label} | " + " | ".join(g(summaries[p.name], cfg, part, key) for p in runs) + " |"
        )

    def div(s: dict[str, Any]) -> str:
        c = s["counters"].get("centralized", {})
        return str(c.get("divergences", "—")) if c.get("fused", 0) else "—"

    lines += [
        "| centralized divergences detected | "
        + " | ".join(div(summaries[p.name]) for p in runs)
        + " |",
        "",
    ]
    return lines


if __name__ == "__main__":
    raise SystemExit(main())
