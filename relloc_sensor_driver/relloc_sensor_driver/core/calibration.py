"""Calibrated measurement models of the sensor node, thesis §2.3.3.

Frames (thesis §2.3.3.3, Fig. 2.10), REP 103 axes:

* ``{S}`` ultrasonic array frame: origin at the array centre, x forward
  (receiver 0 faces about +x, see :class:`AoaModel`), z up. Range, azimuth
  and elevation are published in {S}.
* ``{P}`` pan frame: {S} rotated about z_S by the pan servo angle ψ.
* ``{C}`` IR camera frame, fixed to {P}: x along the optical axis, y left,
  z up; ``x_C = cR_s · x_P + cp_s``. The thesis calibrates the six extrinsic
  parameters ``[cR_s cp_s]`` "with incremental rotation" of the pan motor, so
  the pan rotation is a known input: ``x_P = R_z(ψ)ᵀ x_S`` (our reading of
  §2.3.3.3; it is the only one with six constant extrinsics).
* ``cR_s = R_z(yaw) R_y(pitch) R_x(roll)`` from the thesis' (roll, pitch, yaw).

Models:

* Range, Eq. (2.1), thesis §2.3.3.1: ``r = C_air·t_r + b_r``. ``t_r`` is the
  earliest TOA of the array: the receiver facing the transmitter has the
  direct path; the others are prone to multi-path (thesis §2.3.3.2).
* Ultrasonic AOA, Eq. (2.3), thesis §2.3.3.2: ``α = m_AOA·Δt_r + b_AOA`` for
  the receiver pair with the *minimum* TOA difference. The thesis does not say
  which pairs compete; we take the two pairs that contain the earliest
  receiver (whose ±45° coarse direction resolves the front/back ambiguity a
  pair has) and use the one with the smaller |Δt_r|, i.e. the pair the source
  is most nearly broadside to, where eq. (2.2) is closest to linear.
* IR bearing, Eq. (2.4), thesis §2.3.3.3: pinhole ``b_px = K_c [cR_s cp_s] x``
  with ``b_px = [1, x_px, y_px]ᵀ`` and ``K_c = [[1,0,0],[cc_x,f_x,0],[cc_y,0,f_y]]``,
  i.e. ``u = cc_x + f_x·y_C/x_C``, ``v = cc_y + f_y·z_C/x_C``. The pixel ray is
  intersected with the sphere of the ultrasonic range around {S}'s origin,
  which removes the parallax of the camera's 2-3 cm offset exactly.

The combination (thesis §2.3.1, §2.5): range always from ultrasound; bearing
from IR when the marker is seen and plausible, otherwise ultrasonic AOA
(azimuth only: the planar array does not observe elevation, which is then
reported as 0 with the variance ``elevation_sigma_us``, a decision of ours
covering the receivers' vertical beam, see docs).

Units: SI inside (m, s, rad, px). The YAML keeps the thesis' units where the
thesis tables use them, with the unit in the key name (``*_deg``,
``*_deg_per_ms``, ``*_mm``).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from relloc_filters.geometry import (
    cartesian_to_polar,
    quat_wxyz_from_rpy,
    quat_wxyz_to_rotmat,
    rot_z,
    wrap_angle,
)

from .protocol import MeasurementReport, Role, Status

FloatArray = NDArray[np.float64]
DEG = math.pi / 180.0

BEARING_IR = 1  # == relloc_msgs/RangeBearing.BEARING_IR
BEARING_ULTRASONIC = 2  # == relloc_msgs/RangeBearing.BEARING_ULTRASONIC


def _wrap(a: float) -> float:
    return float(wrap_angle(a))


# ------------------------------------------------------------------------ range (2.1)


@dataclass(frozen=True)
class RangeModel:
    """Eq. (2.1), thesis §2.3.3.1: ``r = C_air·t_r + b_r + ν_r``, ν_r ~ N(0, σ_r²).

    Attributes:
        c_air: [m/s] speed of sound (thesis 0.34 mm/µs ± 4.7e-5).
        b_r: [m] bias (thesis −384.23 mm ± 0.77).
        sigma_r: [m] noise std (thesis 9.6978 mm).
    """

    c_air: float = 340.0
    b_r: float = -0.38423
    sigma_r: float = 0.0096978

    def range(self, t_r: float) -> float:
        """[m] range from the earliest TOA ``t_r`` [s]; Eq. (2.1)."""
        return self.c_air * t_r + self.b_r

    def toa(self, r: float) -> float:
        """[s] inverse of :meth:`range`: ``t_r = (r − b_r)/C_air``."""
        return (r - self.b_r) / self.c_air


# -------------------------------------------------------------------------- AOA (2.3)


@dataclass(frozen=True)
class AoaModel:
    """Eq. (2.3), thesis §2.3.3.2: ``α = m_AOA·Δt_r + b_AOA + ν_AOA`` per receiver pair.

    Attributes:
        pairs: (4, 2) receiver indices (i, j) of each pair; ``Δt_r = t_i − t_j``.
        m: (4,) [rad/s] gradients (thesis [−492 −385 −540 −348] °/ms).
        b: (4,) [rad] biases in {S} (thesis [64.24 153.70 −51.25 −148.39]°).
        sigma: [rad] ν_AOA std (thesis 5.8005°, 0.2-5 m).
        max_offset: [rad] |m·Δt| beyond this is outside the pair's linear
            sector and rejected as an outlier (gross multipath).
        max_dt: [s] largest physical TOA difference between two receivers
            (array aperture / C_air plus detection jitter); used by the
            inverse model for the receivers not in the selected pair.

    The default pair order reproduces the thesis table: pair k's bias is the
    broadside direction of receivers (i, j), receivers lying near azimuths
    7°, 109°, 183° and 260° (the midpoints of the adjacent biases).
    """

    pairs: tuple[tuple[int, int], ...] = ((1, 0), (2, 1), (0, 3), (3, 2))
    m: tuple[float, ...] = tuple(v * DEG * 1e3 for v in (-492.0, -385.0, -540.0, -348.0))
    b: tuple[float, ...] = tuple(v * DEG for v in (64.24, 153.70, -51.25, -148.39))
    sigma: float = 5.8005 * DEG
    max_offset: float = 65.0 * DEG
    max_dt: float = 250e-6

    def select_pair(self, toa: Sequence[float] | FloatArray) -> tuple[int, float] | None:
        """(pair index, Δt_r [s]) used by eq. (2.3), or None if no pair is usable.

        The earliest receiver's two pairs compete; the one with min |Δt_r| wins.
        """
        t = np.asarray(toa, dtype=float)
        if np.count_nonzero(np.isfinite(t)) < 2:
            return None
        k = int(np.nanargmin(t))
        best: tuple[int, float] | None = None
        for p, (i, j) in enumerate(self.pairs):
            if k not in (i, j) or not (math.isfinite(t[i]) and math.isfinite(t[j])):
                continue
            dt = float(t[i] - t[j])
            if best is None or abs(dt) < abs(best[1]):
                best = (p, dt)
        return best

    def azimuth(self, toa: Sequence[float] | FloatArray) -> float | None:
        """[rad] α_AOA in {S} from the 4 TOAs [s]; Eq. (2.3). None if unusable."""
        sel = self.select_pair(toa)
        if sel is None:
            return None
        p, dt = sel
        offset = self.m[p] * dt
        if abs(offset) > self.max_offset:
            return None
        return _wrap(offset + self.b[p])

    def toas(self, alpha: float, t_first: float) -> tuple[float, float, float, float]:
        """Inverse of eq. (2.3): 4 TOAs [s] whose forward model gives ``alpha``.

        The pair with the smallest |Δt_r| = |α − b|/|m| is set exactly; its earlier
        receiver gets ``t_first`` (so :class:`RangeModel` sees it). The other pair
        of that receiver gets the difference its own line predicts, clipped into
        (|Δt_r|, max_dt], and the opposite receiver arrives last (max_dt): the
        forward model then selects the same pair and returns ``alpha``.
        """
        dts = [_wrap(alpha - b) / m for b, m in zip(self.b, self.m)]
        p = int(np.argmin(np.abs(dts)))
        i, j = self.pairs[p]
        dt = dts[p]
        t = [math.nan] * 4
        first, second = (i, j) if dt <= 0 else (j, i)
        t[first] = t_first
        t[second] = t_first + abs(dt)
        # the competing pair of the earliest receiver
        for q, (a, c) in enumerate(self.pairs):
            if q == p or first not in (a, c):
                continue
            other = c if a == first else a
            if math.isnan(t[other]):
                lo = abs(dt) + 2e-6
                t[other] = t_first + min(max(abs(dts[q]), lo), max(self.max_dt, lo + 1e-6))
        for k in range(4):
            if math.isnan(t[k]):
                t[k] = t_first + max(self.max_dt, abs(dt) + 4e-6)
        return (t[0], t[1], t[2], t[3])


# ----------------------------------------------------------------------- camera (2.4)


def rotation_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """(3, 3) ``R_z(yaw) R_y(pitch) R_x(roll)`` [rad]."""
    return quat_wxyz_to_rotmat(quat_wxyz_from_rpy(roll, pitch, yaw))


@dataclass(frozen=True)
class CameraModel:
    """Eq. (2.4), thesis §2.3.3.3: pinhole IR camera on the pan servo.

    Attributes:
        f: (f_x, f_y) [px] (thesis [1345.0 −1346.1]).
        cc: (cc_x, cc_y) [px] image centre (thesis [650.0 401.6]).
        rpy: (roll, pitch, yaw) [rad] of cR_s (thesis [1.4 7.0 4.8]°).
        p: (3,) [m] cp_s, position of {S} (pan frame) in {C} (thesis [0.07 −20.4 21.50] mm).
        sigma_px: (σ_u, σ_v) [px] (thesis Σ_px = diag(5.17², 3.71²)).
        image_size: (width, height) [px]: a projection outside is "not seen".
        sigma_floor: (σ_az, σ_el) [rad] lower bound of the reported bearing std
            (thesis Table 2.2: 0.3°, 0.2°, which include effects beyond Σ_px).
    """

    f: tuple[float, float] = (1345.0, -1346.1)
    cc: tuple[float, float] = (650.0, 401.6)
    rpy: tuple[float, float, float] = (1.4 * DEG, 7.0 * DEG, 4.8 * DEG)
    p: tuple[float, float, float] = (0.07e-3, -20.4e-3, 21.50e-3)
    sigma_px: tuple[float, float] = (5.17, 3.71)
    image_size: tuple[int, int] = (1024, 768)
    sigma_floor: tuple[float, float] = (0.3 * DEG, 0.2 * DEG)

    @functools.cached_property
    def R_cs(self) -> FloatArray:
        """(3, 3) cR_s: vectors of the pan frame {P} → camera frame {C} (cached)."""
        return rotation_rpy(*self.rpy)

    def to_camera(self, x_s: FloatArray, pan: float) -> FloatArray:
        """(3,) or (N, 3) points in {S} [m] → {C}: ``x_C = cR_s R_z(ψ)ᵀ x_S + cp_s``."""
        R = self.R_cs @ rot_z(pan).T
        return np.asarray(x_s, dtype=float) @ R.T + np.asarray(self.p)

    def project(self, x_s: FloatArray, pan: float) -> tuple[float, float, bool]:
        """Eq. (2.4): pixel (u, v) [px] of a point ``x_s`` (3,) [m] in {S}, and whether
        it is in front of the camera and inside the image."""
        x_c = self.to_camera(x_s, pan)
        if x_c[0] <= 1e-6:
            return math.nan, math.nan, False
        u = self.cc[0] + self.f[0] * x_c[1] / x_c[0]
        v = self.cc[1] + self.f[1] * x_c[2] / x_c[0]
        inside = 0.0 <= u < self.image_size[0] and 0.0 <= v < self.image_size[1]
        return float(u), float(v), bool(inside)

    def ray(self, u: float, v: float, pan: float) -> tuple[FloatArray, FloatArray]:
        """Pixel ray in {S}: origin (3,) [m] (camera centre) and unit direction (3,)."""
        d_c = np.array([1.0, (u - self.cc[0]) / self.f[0], (v - self.cc[1]) / self.f[1]])
        R_sc = rot_z(pan) @ self.R_cs.T  # {C} → {S}
        origin = R_sc @ (-np.asarray(self.p))
        d = R_sc @ d_c
        return origin, d / np.linalg.norm(d)

    def point(self, u: float, v: float, pan: float, r: float | None) -> FloatArray:
        """(3,) [m] point in {S} on the pixel ray at distance ``r`` from {S}'s origin
        (inverse of :meth:`project` given the ultrasonic range). With ``r`` None,
        or no intersection, the unit ray direction is returned (far field)."""
        o, d = self.ray(u, v, pan)
        if r is None:
            return d
        # |o + λ d| = r, λ > 0
        b = float(o @ d)
        disc = b * b - (float(o @ o) - r * r)
        if disc < 0:
            return d
        lam = -b + math.sqrt(disc)
        return o + lam * d

    def bearing(self, u: float, v: float, pan: float, r: float | None) -> tuple[float, float]:
        """(azimuth, elevation) [rad] of the marker in {S} from its pixel; Eq. (2.4)."""
        _, az, el = cartesian_to_polar(self.point(u, v, pan, r))
        return float(az), float(el)

    def bearing_variance(
        self, u: float, v: float, pan: float, r: float | None
    ) -> tuple[float, float]:
        """(var_az, var_el) [rad²]: J Σ_px Jᵀ with J = ∂(az, el)/∂(u, v) by central
        differences (±0.5 px), floored at ``sigma_floor``²."""
        h = 0.5
        a_up, e_up = self.bearing(u + h, v, pan, r)
        a_um, e_um = self.bearing(u - h, v, pan, r)
        a_vp, e_vp = self.bearing(u, v + h, pan, r)
        a_vm, e_vm = self.bearing(u, v - h, pan, r)
        J = np.array(
            [
                [_wrap(a_up - a_um) / (2 * h), _wrap(a_vp - a_vm) / (2 * h)],
                [(e_up - e_um) / (2 * h), (e_vp - e_vm) / (2 * h)],
            ]
        )
        S = J @ np.diag(np.square(self.sigma_px)) @ J.T
        return (
            max(float(S[0, 0]), self.sigma_floor[0] ** 2),
            max(float(S[1, 1]), self.sigma_floor[1] ** 2),
        )

    def pixel_for_bearing(
        self, azimuth: float, elevation: float, r: float, pan: float
    ) -> tuple[float, float, bool]:
        """Inverse of :meth:`bearing`: pixel of the point at (r, az, el) in {S}."""
        ce = math.cos(elevation)
        x_s = r * np.array([ce * math.cos(azimuth), ce * math.sin(azimuth), math.sin(elevation)])
        return self.project(x_s, pan)


# ------------------------------------------------------------------------ node model


@dataclass(frozen=True)
class Gates:
    """Gross-outlier rejection thresholds (decisions of ours, see docs/calibration.md).

    Attributes:
        range_min, range_max: [m] plausible range (thesis: detection range 9 m).
        max_toa_spread: [s] max − min of the valid TOAs; a larger spread means
            an early false pulse (40 kHz burst leaking through) or multipath.
        ir_us_gate: [rad] max |IR azimuth − ultrasonic AOA| when both exist
            (≈ 5 σ_AOA); beyond it one of them is a reflection.
        jump_window: per (observer, target) pair, number of recent raw ranges
            whose median a new range is compared with (0 disables).
        jump_threshold: [m] allowed |r − median| plus ``jump_speed``·Δt.
        jump_speed: [m/s] max relative speed of two robots.
    """

    range_min: float = 0.1
    range_max: float = 9.5
    max_toa_spread: float = 400e-6
    ir_us_gate: float = 30.0 * DEG
    jump_window: int = 5
    jump_threshold: float = 0.3
    jump_speed: float = 3.0


@dataclass(frozen=True)
class NodeCalibration:
    """All calibrated models of one sensor node (thesis §2.3.3).

    ``node_id`` 0 marks the default calibration that applies to any node.
    ``elevation_sigma_us`` [rad] is the elevation std reported when only the
    ultrasonic array gave a bearing (it cannot observe elevation).
    """

    node_id: int = 0
    range: RangeModel = field(default_factory=RangeModel)
    aoa: AoaModel = field(default_factory=AoaModel)
    camera: CameraModel = field(default_factory=CameraModel)
    gates: Gates = field(default_factory=Gates)
    elevation_sigma_us: float = 25.0 * DEG
    source: str = "thesis §2.3.3 identified parameters"

    # -- YAML ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        r, a, c, g = self.range, self.aoa, self.camera, self.gates
        return {
            "node_id": self.node_id,
            "source": self.source,
            "range": {
                "c_air_m_per_s": r.c_air,
                "b_r_m": r.b_r,
                "sigma_r_m": r.sigma_r,
            },
            "ultrasonic_aoa": {
                "pairs": [list(p) for p in a.pairs],
                "m_aoa_deg_per_ms": [v / DEG / 1e3 for v in a.m],
                "b_aoa_deg": [v / DEG for v in a.b],
                "sigma_aoa_deg": a.sigma / DEG,
                "max_offset_deg": a.max_offset / DEG,
                "max_dt_s": a.max_dt,
                "elevation_sigma_deg": self.elevation_sigma_us / DEG,
            },
            "camera": {
                "f_px": list(c.f),
                "cc_px": list(c.cc),
                "rpy_deg": [v / DEG for v in c.rpy],
                "p_mm": [v * 1e3 for v in c.p],
                "sigma_px": list(c.sigma_px),
                "image_size_px": list(c.image_size),
                "sigma_floor_deg": [v / DEG for v in c.sigma_floor],
            },
            "gates": {
                "range_min_m": g.range_min,
                "range_max_m": g.range_max,
                "max_toa_spread_s": g.max_toa_spread,
                "ir_us_gate_deg": g.ir_us_gate / DEG,
                "jump_window": g.jump_window,
                "jump_threshold_m": g.jump_threshold,
                "jump_speed_m_per_s": g.jump_speed,
            },
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> NodeCalibration:
        """Build from :meth:`to_dict`'s layout; missing keys keep the thesis defaults."""
        base = cls()
        r = d.get("range", {}) or {}
        a = d.get("ultrasonic_aoa", {}) or {}
        c = d.get("camera", {}) or {}
        g = d.get("gates", {}) or {}
        rm = RangeModel(
            c_air=float(r.get("c_air_m_per_s", base.range.c_air)),
            b_r=float(r.get("b_r_m", base.range.b_r)),
            sigma_r=float(r.get("sigma_r_m", base.range.sigma_r)),
        )
        am = AoaModel(
            pairs=tuple((int(p[0]), int(p[1])) for p in a.get("pairs", base.aoa.pairs)),
            m=tuple(
                float(v) * DEG * 1e3
                for v in a.get("m_aoa_deg_per_ms", [v / DEG / 1e3 for v in base.aoa.m])
            ),
            b=tuple(float(v) * DEG for v in a.get("b_aoa_deg", [v / DEG for v in base.aoa.b])),
            sigma=float(a.get("sigma_aoa_deg", base.aoa.sigma / DEG)) * DEG,
            max_offset=float(a.get("max_offset_deg", base.aoa.max_offset / DEG)) * DEG,
            max_dt=float(a.get("max_dt_s", base.aoa.max_dt)),
        )
        if len(am.pairs) != len(am.m) or len(am.m) != len(am.b):
            raise ValueError("ultrasonic_aoa: pairs, m_aoa_deg_per_ms, b_aoa_deg differ in length")
        if any(not (0 <= i < 4 and 0 <= j < 4 and i != j) for i, j in am.pairs):
            raise ValueError("ultrasonic_aoa.pairs: receiver indices must be distinct, 0..3")
        bc = base.camera
        cm = CameraModel(
            f=_pair(c.get("f_px", bc.f)),
            cc=_pair(c.get("cc_px", bc.cc)),
            rpy=_triple([float(v) * DEG for v in c.get("rpy_deg", [v / DEG for v in bc.rpy])]),
            p=_triple([float(v) * 1e-3 for v in c.get("p_mm", [v * 1e3 for v in bc.p])]),
            sigma_px=_pair(c.get("sigma_px", bc.sigma_px)),
            image_size=(
                int(c.get("image_size_px", bc.image_size)[0]),
                int(c.get("image_size_px", bc.image_size)[1]),
            ),
            sigma_floor=_pair(
                [
                    float(v) * DEG
                    for v in c.get("sigma_floor_deg", [v / DEG for v in bc.sigma_floor])
                ]
            ),
        )
        if cm.f[0] == 0 or cm.f[1] == 0:
            raise ValueError("camera.f_px must be non-zero")
        bg = base.gates
        gm = Gates(
            range_min=float(g.get("range_min_m", bg.range_min)),
            range_max=float(g.get("range_max_m", bg.range_max)),
            max_toa_spread=float(g.get("max_toa_spread_s", bg.max_toa_spread)),
            ir_us_gate=float(g.get("ir_us_gate_deg", bg.ir_us_gate / DEG)) * DEG,
            jump_window=int(g.get("jump_window", bg.jump_window)),
            jump_threshold=float(g.get("jump_threshold_m", bg.jump_threshold)),
            jump_speed=float(g.get("jump_speed_m_per_s", bg.jump_speed)),
        )
        return cls(
            node_id=int(d.get("node_id", 0)),
            range=rm,
            aoa=am,
            camera=cm,
            gates=gm,
            elevation_sigma_us=float(a.get("elevation_sigma_deg", base.elevation_sigma_us / DEG))
            * DEG,
            source=str(d.get("source", "")),
        )

    @classmethod
    def load(cls, path: str | Path) -> NodeCalibration:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh) or {}
        return cls.from_dict(data)

    def save(self, path: str | Path, extra: Mapping[str, Any] | None = None) -> None:
        """Write YAML (``extra``: e.g. the fit report, stored under ``fit``)."""
        d = self.to_dict()
        if extra:
            d.update(extra)
        d = _plain(d)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write("# relloc_sensor_driver node calibration (thesis §2.3.3 models)\n")
            yaml.safe_dump(d, fh, sort_keys=False)

    def with_node_id(self, node_id: int) -> NodeCalibration:
        return replace(self, node_id=node_id)


def load_calibration_files(entries: Sequence[str]) -> dict[int, NodeCalibration]:
    """Per-node calibrations from ``'id=path'`` entries (sensor_node's and emulator_bridge's
    ``calibration_files``); empty entries are skipped, others must be ``'<digits>=<path>'``."""
    out: dict[int, NodeCalibration] = {}
    for e in entries:
        if not e.strip():
            continue
        nid_s, sep, path = e.partition("=")
        if not sep or not nid_s.strip().isdigit():
            raise ValueError(f"calibration_files entry {e!r} is not 'id=path'")
        out[int(nid_s)] = NodeCalibration.load(path.strip()).with_node_id(int(nid_s))
    return out


def _plain(v: Any) -> Any:
    """YAML-safe copy: numpy scalars/arrays to Python, floats to 10 significant digits."""
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple | np.ndarray):
        return [_plain(x) for x in v]
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return float(f"{float(v):.10g}")
    return v


def _pair(v: Sequence[Any]) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))


def _triple(v: Sequence[Any]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def default_calibration_path() -> Path | None:
    """``share/relloc_sensor_driver/config/calibration_default.yaml`` if installed,
    else the source tree's copy."""
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("relloc_sensor_driver"))
        cand = p / "config" / "calibration_default.yaml"
        if cand.is_file():
            return cand
    except Exception:
        pass
    cand = Path(__file__).resolve().parents[2] / "config" / "calibration_default.yaml"
    return cand if cand.is_file() else None


# ------------------------------------------------------------------- combination


@dataclass(frozen=True)
class Measurement:
    """Calibrated range/bearing of ``target_id`` seen by ``observer_id`` in {S}.

    Attributes mirror relloc_msgs/RangeBearing: range [m], azimuth/elevation
    [rad], variances [m², rad²], bearing_source BEARING_IR / BEARING_ULTRASONIC.
    """

    observer_id: int
    target_id: int
    range: float
    azimuth: float
    elevation: float
    range_variance: float
    azimuth_variance: float
    elevation_variance: float
    bearing_source: int
    cycle: int
    slot: int
    us_azimuth: float | None = None  # ultrasonic AOA, kept for diagnostics/fitting


REJECT_REASONS = (
    "not_receiver",
    "us_saturated",
    "no_toa",
    "range_out_of_bounds",
    "toa_spread",
    "no_bearing",
    "ir_us_disagree",
    "range_jump",
    "wrong_transmitter",
)


class MeasurementModel:
    """Turns :class:`MeasurementReport`s into :class:`Measurement`s (thesis §2.3.3).

    Stateful only for the gross-outlier range-jump gate (per observer/target pair).
    ``calibrations``: node_id → NodeCalibration; ``default`` for the others.
    Counters: ``rejected[reason]``, ``ir_dropped[reason]`` (IR ignored, US used).
    """

    def __init__(
        self,
        calibrations: Mapping[int, NodeCalibration] | None = None,
        default: NodeCalibration | None = None,
    ) -> None:
        self.calibrations = dict(calibrations or {})
        self.default = default or NodeCalibration()
        self.rejected: dict[str, int] = {r: 0 for r in REJECT_REASONS}
        self.ir_dropped: dict[str, int] = {
            "ir_saturated": 0,
            "servo_fault": 0,
            "ir_far_off_us": 0,
        }
        self.accepted = 0
        self._history: dict[tuple[int, int], deque[tuple[float, float]]] = {}

    def calibration(self, node_id: int) -> NodeCalibration:
        return self.calibrations.get(node_id, self.default)

    def _reject(self, reason: str) -> tuple[None, str]:
        self.rejected[reason] += 1
        return None, reason

    def process(self, rep: MeasurementReport, t: float = 0.0) -> tuple[Measurement | None, str]:
        """(measurement, "") or (None, reason). ``t`` [s]: slot time for the jump gate."""
        cal = self.calibration(rep.node_id)
        g = cal.gates
        if rep.role != Role.RECEIVE or rep.transmitter_id in (0, rep.node_id):
            return self._reject("not_receiver")
        if rep.status & Status.US_SATURATED:
            return self._reject("us_saturated")
        toa = np.asarray(rep.toa, dtype=float)
        valid = toa[np.isfinite(toa)]
        if valid.size == 0:
            return self._reject("no_toa")
        t_r = float(valid.min())
        # Eq. (2.1), thesis §2.3.3.1
        r = cal.range.range(t_r)
        if not g.range_min <= r <= g.range_max:
            return self._reject("range_out_of_bounds")
        if valid.size >= 2 and float(valid.max()) - t_r > g.max_toa_spread:
            return self._reject("toa_spread")
        # Eq. (2.3), thesis §2.3.3.2
        alpha = cal.aoa.azimuth(toa)
        use_ir = bool(rep.ir_seen) and math.isfinite(rep.ir_u) and math.isfinite(rep.ir_v)
        if use_ir and rep.status & Status.IR_SATURATED:
            self.ir_dropped["ir_saturated"] += 1
            use_ir = False
        if use_ir and rep.status & Status.SERVO_FAULT:
            self.ir_dropped["servo_fault"] += 1
            use_ir = False
        if use_ir:
            # Eq. (2.4), thesis §2.3.3.3
            az, el = cal.camera.bearing(rep.ir_u, rep.ir_v, rep.pan_angle, r)
            if alpha is not None and abs(_wrap(az - alpha)) > g.ir_us_gate:
                return self._reject("ir_us_disagree")
            var_az, var_el = cal.camera.bearing_variance(rep.ir_u, rep.ir_v, rep.pan_angle, r)
            source = BEARING_IR
        elif alpha is not None:
            az, el = alpha, 0.0
            var_az, var_el = cal.aoa.sigma**2, cal.elevation_sigma_us**2
            source = BEARING_ULTRASONIC
        else:
            return self._reject("no_bearing")
        if not self._jump_ok((rep.node_id, rep.transmitter_id), r, t, g):
            return self._reject("range_jump")
        self.accepted += 1
        return (
            Measurement(
                observer_id=rep.node_id,
                target_id=rep.transmitter_id,
                range=r,
                azimuth=_wrap(az),
                elevation=el,
                range_variance=cal.range.sigma_r**2,
                azimuth_variance=var_az,
                elevation_variance=var_el,
                bearing_source=source,
                cycle=rep.cycle,
                slot=rep.slot,
                us_azimuth=alpha,
            ),
            "",
        )

    def _jump_ok(self, key: tuple[int, int], r: float, t: float, g: Gates) -> bool:
        """Median gate on the recent *raw* ranges of the pair (robust while fewer than
        half of them are outliers); inactive until 3 ranges are known."""
        if g.jump_window <= 0:
            return True
        hist = self._history.setdefault(key, deque(maxlen=g.jump_window))
        ok = True
        recent = [(tr, rr) for tr, rr in hist if t - tr <= 5.0]
        if len(recent) >= 3:
            med = float(np.median([rr for _, rr in recent]))
            dt = max(0.0, t - recent[-1][0])
            ok = abs(r - med) <= g.jump_threshold + g.jump_speed * dt
        hist.append((t, r))
        return ok
