"""Scenario files: robots, trajectories, sensors, TDMA timing — parsing and validation.

A scenario is a YAML mapping (see ``relloc_sim/config/scenarios/*.yaml``)::

    name: demo_3robots
    description: free text
    reference: "thesis §5.4.2"        # where the scenario comes from
    duration: 60.0                    # [s] default run length
    metadata: {...}                   # free-form, not interpreted (e.g. fuser broadcast rates)
    tdma: {mode: mesh, slot: 0.1}     # identified range/bearing network timing (thesis §2.3.4)
    sensor_defaults:                  # sensor parameters shared by all robots
      range_bearing: {sigma_range: 0.01, sigma_azimuth: 0.002, p_detect: 0.9}
      imu: {rate: 100.0}
    robots:
      - id: 1
        type: ugv                     # ugv | mav
        trajectory: {type: circle, center: [0, 0], radius: 2.0, speed: 0.5}
        sensors: {range_bearing: {}, imu: {}, odom: {sigma_v: 0.02}}

A robot without a ``sensors`` key carries every sensor of ``sensor_defaults``;
with one, exactly the listed sensors (their values override the defaults key
by key; ``{}`` or null keeps the defaults). ``truth`` is always produced.

Every mapping is checked against a schema: unknown keys, wrong types,
non-positive noise, probabilities outside [0, 1] and inconsistent limits raise
:class:`ScenarioError` with the dotted path of the offending entry.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from relloc_sim.core import trajectories as tr


class ScenarioError(ValueError):
    """A scenario file or mapping is invalid; the message names the entry."""


# ----------------------------------------------------------------------------
# A tiny schema checker
# ----------------------------------------------------------------------------

_REQUIRED = object()


@dataclass(frozen=True)
class _F:
    """Schema field: kind, default (``_REQUIRED`` if mandatory), extra check."""

    kind: str  # float | int | bool | str | vec2 | vec3 | vec4 | floats | matrix | map | any
    default: Any = _REQUIRED
    check: Callable[[Any], str | None] | None = None
    choices: tuple[str, ...] = ()


def _pos(v: Any) -> str | None:
    return None if v > 0.0 else "must be > 0"


def _nonneg(v: Any) -> str | None:
    return None if v >= 0.0 else "must be >= 0"


def _prob(v: Any) -> str | None:
    return None if 0.0 <= v <= 1.0 else "must be in [0, 1]"


def _robot_id(v: Any) -> str | None:
    return None if 1 <= v <= 65535 else "robot ids are 1..65535"


def _coerce(value: Any, f: _F, path: str) -> Any:
    k = f.kind
    if k == "any" or k == "map":
        if k == "map" and value is not None and not isinstance(value, Mapping):
            raise ScenarioError(f"{path}: expected a mapping, got {type(value).__name__}")
        return value
    if k == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{path}: expected a number, got {value!r}")
        out: Any = float(value)
        if not math.isfinite(out):
            raise ScenarioError(f"{path}: must be finite, got {value!r}")
    elif k == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path}: expected an integer, got {value!r}")
        out = int(value)
    elif k == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(f"{path}: expected true/false, got {value!r}")
        out = value
    elif k == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: expected a string, got {value!r}")
        if f.choices and value not in f.choices:
            raise ScenarioError(f"{path}: {value!r} is not one of {', '.join(f.choices)}")
        out = value
    elif k in ("vec2", "vec3", "vec4", "floats"):
        n = {"vec2": 2, "vec3": 3, "vec4": 4}.get(k)
        if not isinstance(value, (list, tuple)) or (n is not None and len(value) != n):
            want = f"a list of {n} numbers" if n else "a list of numbers"
            raise ScenarioError(f"{path}: expected {want}, got {value!r}")
        out = tuple(_coerce(x, _F("float"), f"{path}[{j}]") for j, x in enumerate(value))
    elif k == "matrix":
        if not isinstance(value, (list, tuple)) or not value:
            raise ScenarioError(f"{path}: expected a non-empty list of rows, got {value!r}")
        rows = [_coerce(r, _F("floats"), f"{path}[{j}]") for j, r in enumerate(value)]
        if len({len(r) for r in rows}) != 1:
            raise ScenarioError(f"{path}: rows must all have the same length")
        out = tuple(rows)
    else:  # pragma: no cover - schema bug
        raise AssertionError(k)
    if f.check is not None:
        vals = out if isinstance(out, tuple) and k != "matrix" else (out,)
        for x in vals:
            msg = f.check(x)
            if msg:
                raise ScenarioError(f"{path}: {msg} (got {value!r})")
    return out


def _validate(data: Any, schema: Mapping[str, _F], path: str) -> dict[str, Any]:
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{path}: expected a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - set(schema))
    if unknown:
        raise ScenarioError(
            f"{path}: unknown key(s) {', '.join(map(repr, unknown))}; "
            f"allowed: {', '.join(sorted(schema))}"
        )
    out: dict[str, Any] = {}
    for key, f in schema.items():
        p = f"{path}.{key}" if path else key
        if key in data:
            out[key] = _coerce(data[key], f, p)
        elif f.default is _REQUIRED:
            raise ScenarioError(f"{p}: required key is missing")
        else:
            out[key] = f.default
    return out


# ----------------------------------------------------------------------------
# Sensor configurations
# ----------------------------------------------------------------------------

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class PolarSensorConfig:
    """Range/bearing sensor (identified TDMA network node, or anonymous laser-like).

    Polar noise model of thesis §5.4: r̃ = r + ν_r, α̃ = α + ν_α, β̃ = β + ν_β,
    independent zero-mean Gaussians (thesis defaults σ_r = 0.01 m,
    σ_α = 0.002 rad). A target inside the field of view and range limits is
    detected with probability ``p_detect`` (P_D); each scan/slot adds a
    Poisson(``clutter_rate``) number of false detections uniform over the
    measurement space [range_min, range_max] × azimuth FOV × elevation FOV.

    Attributes:
        rate: scan rate [Hz] (anonymous sensor, or identified sensor when
            the scenario's TDMA mode is ``none``); ignored under TDMA.
        sigma_range [m], sigma_azimuth [rad], sigma_elevation [rad]: noise std, > 0.
        p_detect: detection probability P_D of a target in view.
        clutter_rate: mean number of false detections per scan (per TDMA slot).
        range_min, range_max: range limits [m].
        azimuth_min, azimuth_max: horizontal field of view [rad] about body +z,
            from +x, −π ≤ min < max ≤ π (full circle by default).
        elevation_min, elevation_max: vertical field of view [rad].
        bearing_source: RangeBearing.BEARING_* code to report.
        range_only: report range only (thesis §6.3.2 simulation 2: range with
            known correspondence). Azimuth and elevation are then 0 with
            variance +inf ("no bearing information"); gating still uses the
            FOV.
    """

    rate: float = 10.0
    sigma_range: float = 0.01
    sigma_azimuth: float = 0.002
    sigma_elevation: float = 0.002
    p_detect: float = 1.0
    clutter_rate: float = 0.0
    range_min: float = 0.05
    range_max: float = 50.0
    azimuth_min: float = -math.pi
    azimuth_max: float = math.pi
    elevation_min: float = -math.pi / 2
    elevation_max: float = math.pi / 2
    bearing_source: int = 3
    range_only: bool = False

    @property
    def measurement_volume(self) -> float:
        """Volume V of the measurement space [m·rad²] (range × azimuth × elevation)."""
        return (
            (self.range_max - self.range_min)
            * (self.azimuth_max - self.azimuth_min)
            * (self.elevation_max - self.elevation_min)
        )

    @property
    def clutter_density(self) -> float:
        """Spatial clutter density λ/V [1/(m·rad²)] per scan, uniform in measurement space."""
        return self.clutter_rate / self.measurement_volume


_POLAR_SCHEMA: dict[str, _F] = {
    "rate": _F("float", 10.0, _pos),
    "sigma_range": _F("float", 0.01, _pos),
    "sigma_azimuth": _F("float", 0.002, _pos),
    "sigma_elevation": _F("float", 0.002, _pos),
    "p_detect": _F("float", 1.0, _prob),
    "clutter_rate": _F("float", 0.0, _nonneg),
    "clutter_density": _F("float", None, _nonneg),
    "range_min": _F("float", 0.05, _nonneg),
    "range_max": _F("float", 50.0, _pos),
    "fov_azimuth": _F("float", None, _pos),
    "azimuth_min": _F("float", -math.pi),
    "azimuth_max": _F("float", math.pi),
    "fov_elevation": _F("float", None, _pos),
    "elevation_min": _F("float", -math.pi / 2),
    "elevation_max": _F("float", math.pi / 2),
    "bearing_source": _F("int", 3, lambda v: None if 0 <= v <= 3 else "must be 0..3"),
    "range_only": _F("bool", False),
}


def _polar(d: Mapping[str, Any], path: str) -> PolarSensorConfig:
    v = _validate(d, _POLAR_SCHEMA, path)
    if v["fov_azimuth"] is not None:  # symmetric full width, e.g. π for a 180° laser
        if v["fov_azimuth"] > TWO_PI + 1e-12:
            raise ScenarioError(f"{path}.fov_azimuth: at most 2π")
        v["azimuth_min"], v["azimuth_max"] = -v["fov_azimuth"] / 2, v["fov_azimuth"] / 2
    if v["fov_elevation"] is not None:
        if v["fov_elevation"] > math.pi + 1e-12:
            raise ScenarioError(f"{path}.fov_elevation: at most π")
        v["elevation_min"], v["elevation_max"] = -v["fov_elevation"] / 2, v["fov_elevation"] / 2
    if not -math.pi - 1e-12 <= v["azimuth_min"] < v["azimuth_max"] <= math.pi + 1e-12:
        raise ScenarioError(f"{path}: need -π <= azimuth_min < azimuth_max <= π")
    if not -math.pi / 2 - 1e-12 <= v["elevation_min"] < v["elevation_max"] <= math.pi / 2 + 1e-12:
        raise ScenarioError(f"{path}: need -π/2 <= elevation_min < elevation_max <= π/2")
    if not v["range_min"] < v["range_max"]:
        raise ScenarioError(f"{path}: need range_min < range_max")
    density = v.pop("clutter_density")
    v.pop("fov_azimuth")
    v.pop("fov_elevation")
    cfg = PolarSensorConfig(**v)
    if density is not None:
        if "clutter_rate" in (d or {}):
            raise ScenarioError(f"{path}: give clutter_rate or clutter_density, not both")
        cfg = PolarSensorConfig(**{**v, "clutter_rate": density * cfg.measurement_volume})
    return cfg


@dataclass(frozen=True)
class ImuConfig:
    """Gyroscope + accelerometer (``imu/data_raw``), body frame.

    ω̃ = ω + b_g + ν_g with the bias a random walk ḃ_g = w_b (thesis §4.3.5
    gyro model), b_g(0) ~ N(0, gyro_bias_init²); f̃ = Rᵀ(a − g) + b_a + ν_a.

    Attributes:
        rate: [Hz].
        sigma_gyro: white noise std per sample [rad/s], > 0.
        gyro_bias_init: std of the initial bias per axis [rad/s], >= 0.
        gyro_bias_walk: bias random-walk intensity [rad/s/√s], >= 0.
        sigma_accel: white noise std per sample [m/s²], > 0.
        accel_bias: std of the constant accelerometer bias per axis [m/s²], >= 0.
    """

    rate: float = 100.0
    sigma_gyro: float = 0.005
    gyro_bias_init: float = 0.01
    gyro_bias_walk: float = 1e-4
    sigma_accel: float = 0.05
    accel_bias: float = 0.0


@dataclass(frozen=True)
class MagDisturbance:
    """Local field disturbance: a Gaussian bump ΔB exp(−|p − c|²/(2 s²)) in world [T]."""

    center: tuple[float, float, float]
    field: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class MagConfig:
    """Magnetometer (``imu/mag``): B̃ = Rᵀ (B_world + Σ disturbances(p)) + b_hard + ν.

    Attributes:
        rate: [Hz].
        field_world: Earth field in world [T] (default ≈ 20 µT horizontal towards
            magnetic north = world +y, the ENU convention of REP 103; 43 µT down).
        sigma: white noise std per axis [T], > 0.
        hard_iron: constant body-frame offset [T] (motors, frame).
        disturbances: local world-fixed disturbances (power lines, steel).
    """

    rate: float = 50.0
    field_world: tuple[float, float, float] = (0.0, 2.0e-5, -4.3e-5)
    sigma: float = 5.0e-7
    hard_iron: tuple[float, float, float] = (0.0, 0.0, 0.0)
    disturbances: tuple[MagDisturbance, ...] = ()


@dataclass(frozen=True)
class OdomConfig:
    """Own velocities (``odom`` twist): ṽ = v_body + ν_v, ω̃ = ω_body + ν_ω, per axis.

    Thesis §5.4 process noise: σ_vx = 0.01 m/s, σ_ω = 0.001 rad/s.

    ``altimeter_sigma`` [m] > 0 gives a MAV a height sensor (thesis §2.3.2: the aerial
    robots' ultrasonic height measurement): its odometry pose z is then the measured
    altitude above the ground (z = 0), σ per sample, instead of dead-reckoned from the
    start; 0 = none. UGVs ignore it (planar odometry).
    """

    rate: float = 20.0
    sigma_v: float = 0.01
    sigma_omega: float = 0.001
    altimeter_sigma: float = 0.0


@dataclass(frozen=True)
class TruthConfig:
    """Ground-truth sampling rate [Hz] (``/truth/robotN``)."""

    rate: float = 50.0


_IMU_SCHEMA = {
    "rate": _F("float", 100.0, _pos),
    "sigma_gyro": _F("float", 0.005, _pos),
    "gyro_bias_init": _F("float", 0.01, _nonneg),
    "gyro_bias_walk": _F("float", 1e-4, _nonneg),
    "sigma_accel": _F("float", 0.05, _pos),
    "accel_bias": _F("float", 0.0, _nonneg),
}
_MAG_SCHEMA = {
    "rate": _F("float", 50.0, _pos),
    "field_world": _F("vec3", (0.0, 2.0e-5, -4.3e-5)),
    "sigma": _F("float", 5.0e-7, _pos),
    "hard_iron": _F("vec3", (0.0, 0.0, 0.0)),
    "disturbances": _F("any", ()),
}
_DIST_SCHEMA = {
    "center": _F("vec3"),
    "field": _F("vec3"),
    "radius": _F("float", _REQUIRED, _pos),
}
_ODOM_SCHEMA = {
    "rate": _F("float", 20.0, _pos),
    "sigma_v": _F("float", 0.01, _pos),
    "sigma_omega": _F("float", 0.001, _pos),
    "altimeter_sigma": _F("float", 0.0, _nonneg),
}
_TRUTH_SCHEMA = {"rate": _F("float", 50.0, _pos)}

SENSOR_NAMES = ("range_bearing", "laser", "imu", "mag", "odom", "truth")


def _mag(d: Mapping[str, Any], path: str) -> MagConfig:
    v = _validate(d, _MAG_SCHEMA, path)
    dist = v["disturbances"] or ()
    if not isinstance(dist, (list, tuple)):
        raise ScenarioError(f"{path}.disturbances: expected a list")
    v["disturbances"] = tuple(
        MagDisturbance(**_validate(x, _DIST_SCHEMA, f"{path}.disturbances[{j}]"))
        for j, x in enumerate(dist)
    )
    return MagConfig(**v)


_SENSOR_PARSERS: dict[str, Callable[[Mapping[str, Any], str], Any]] = {
    "range_bearing": _polar,
    "laser": lambda d, p: _polar({"bearing_source": 3, **(d or {})}, p),
    "imu": lambda d, p: ImuConfig(**_validate(d, _IMU_SCHEMA, p)),
    "mag": _mag,
    "odom": lambda d, p: OdomConfig(**_validate(d, _ODOM_SCHEMA, p)),
    "truth": lambda d, p: TruthConfig(**_validate(d, _TRUTH_SCHEMA, p)),
}


# ----------------------------------------------------------------------------
# Trajectories
# ----------------------------------------------------------------------------

_COMMON_TRAJ = {"type": _F("str"), "start_time": _F("float", 0.0, _nonneg)}
_UGV_EXTRA = {"height": _F("float", 0.0)}
_MAV_EXTRA = {
    "altitude": _F("map", None),
    "yaw_mode": _F("str", "tangent", choices=("tangent", "fixed", "rate")),
    "yaw0": _F("float", 0.0),
    "yaw_rate": _F("float", 0.0),
    "tilt": _F("bool", True),
}
_ALT_SCHEMA = {
    "z0": _F("float", 1.0),
    "climb_rate": _F("float", 0.0),
    "amplitude": _F("float", 0.0, _nonneg),
    "period": _F("float", 10.0, _pos),
    "phase": _F("float", 0.0),
}
_PATHS: dict[str, dict[str, _F]] = {
    "stationary": {"position": _F("vec2"), "yaw": _F("float", 0.0)},
    "circle": {
        "center": _F("vec2", (0.0, 0.0)),
        "radius": _F("float", _REQUIRED, _pos),
        "speed": _F("float", _REQUIRED, _pos),
        "phase": _F("float", 0.0),
        "clockwise": _F("bool", False),
    },
    "figure_eight": {
        "center": _F("vec2", (0.0, 0.0)),
        "size_x": _F("float", _REQUIRED, _pos),
        "size_y": _F("float", _REQUIRED, _pos),
        "period": _F("float", _REQUIRED, _pos),
        "phase": _F("float", 0.0),
        "rotation": _F("float", 0.0),
    },
    "waypoints": {
        "points": _F("matrix"),
        "speed": _F("float", _REQUIRED, _pos),
        "loop": _F("bool", True),
    },
    "segments": {
        "segments": _F("matrix"),
        "start": _F("vec2", (0.0, 0.0)),
        "yaw0": _F("float", 0.0),
        "loop": _F("bool", False),
    },
    "smooth_random": {
        "bounds": _F("vec4"),
        "speed": _F("float", _REQUIRED, _pos),
        "seed": _F("int", 0),
        "n_points": _F("int", 8, lambda v: None if v >= 3 else "must be >= 3"),
        "min_separation": _F("float", 1.0, _pos),
    },
}
_RATE_PROFILE = {
    "type": _F("str"),
    "amplitude": _F("vec3"),
    "frequency": _F("vec3", check=_nonneg),
    "phase": _F("vec3", (0.0, 0.0, 0.0)),
    "position": _F("vec3", (0.0, 0.0, 0.0)),
}


def build_trajectory(spec: Mapping[str, Any], robot_type: str, path: str) -> tr.Trajectory:
    """Trajectory object of a validated robot type from a trajectory mapping."""
    if not isinstance(spec, Mapping) or "type" not in spec:
        raise ScenarioError(f"{path}: expected a mapping with a 'type'")
    kind = spec["type"]
    if not isinstance(kind, str):  # a list or mapping is unhashable in the lookups below
        raise ScenarioError(f"{path}.type: expected a string, got {type(kind).__name__}")
    if kind == "rate_profile":
        v = _validate(spec, _RATE_PROFILE, path)
        return tr.RateProfileTrajectory(
            v["amplitude"], v["frequency"], v["phase"], position=v["position"]
        )
    if kind not in _PATHS:
        raise ScenarioError(
            f"{path}.type: {kind!r} is not one of {', '.join([*_PATHS, 'rate_profile'])}"
        )
    extra = _UGV_EXTRA if robot_type == "ugv" else _MAV_EXTRA
    v = _validate(spec, {**_COMMON_TRAJ, **extra, **_PATHS[kind]}, path)
    try:
        planar: tr.PlanarPath
        if kind == "stationary":
            planar = tr.StationaryPath(v["position"], v["yaw"])
        elif kind == "circle":
            planar = tr.CirclePath(v["center"], v["radius"], v["speed"], v["phase"], v["clockwise"])
        elif kind == "figure_eight":
            planar = tr.FigureEightPath(
                v["center"], v["size_x"], v["size_y"], v["period"], v["phase"], v["rotation"]
            )
        elif kind == "waypoints":
            planar = tr.WaypointPath(v["points"], v["speed"], v["loop"])
        elif kind == "segments":
            planar = tr.SegmentsPath(v["segments"], v["start"], v["yaw0"], v["loop"])
        else:
            planar = tr.SmoothRandomPath(
                v["bounds"], v["speed"], v["seed"], v["n_points"], v["min_separation"]
            )
    except ValueError as e:
        raise ScenarioError(f"{path}: {e}") from e
    if robot_type == "ugv":
        return tr.UgvTrajectory(planar, v["height"], v["start_time"])
    alt = tr.AltitudeProfile(**_validate(v["altitude"], _ALT_SCHEMA, f"{path}.altitude"))
    return tr.MavTrajectory(
        planar,
        alt,
        yaw_mode=v["yaw_mode"],
        yaw0=v["yaw0"],
        yaw_rate=v["yaw_rate"],
        tilt=v["tilt"],
        start_time=v["start_time"],
    )


# ----------------------------------------------------------------------------
# Scenario
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class TdmaConfig:
    """Timing of the identified range/bearing network (thesis §2.3.4, Fig. 2.14-2.15).

    * ``star``: one fixed transmitter; every other node measures it each slot
      T; the cycle is T (tdma_cycle counts slots, tdma_slot = 0).
    * ``mesh``: the transmitting role cycles through the n nodes of ``order``,
      one per slot; the cycle is nT (tdma_cycle = k // n, tdma_slot = k % n).
    * ``none``: no TDMA; each node measures every other robot at its own
      ``rate`` (the idealised all-pairs sensing of thesis §5.4).

    Measurements are stamped at the slot start t_k = offset + k T.
    """

    mode: str = "none"
    slot: float = 0.1
    transmitter: int = 0
    order: tuple[int, ...] = ()
    offset: float = 0.0


_TDMA_SCHEMA = {
    "mode": _F("str", "none", choices=("none", "star", "mesh")),
    "slot": _F("float", 0.1, _pos),
    "transmitter": _F("int", 0),
    "order": _F("any", None),
    "offset": _F("float", 0.0, _nonneg),
}


@dataclass(frozen=True)
class RobotConfig:
    """One robot: id (namespace ``/robot<id>``), type, trajectory and sensors."""

    id: int
    type: str
    trajectory: tr.Trajectory
    trajectory_spec: Mapping[str, Any]
    sensors: Mapping[str, Any]

    @property
    def name(self) -> str:
        """Namespace / frame prefix, ``robot<id>``."""
        return f"robot{self.id}"


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Build with :func:`load_scenario` or :meth:`from_dict`."""

    name: str
    robots: tuple[RobotConfig, ...]
    duration: float = 60.0
    description: str = ""
    reference: str = ""
    tdma: TdmaConfig = field(default_factory=TdmaConfig)
    metadata: Mapping[str, Any] = field(default_factory=dict)
    source: Mapping[str, Any] = field(default_factory=dict)

    def robot(self, robot_id: int) -> RobotConfig:
        """The robot with id ``robot_id`` (KeyError if absent)."""
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise KeyError(robot_id)

    @property
    def robot_ids(self) -> tuple[int, ...]:
        return tuple(r.id for r in self.robots)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        """Validate a parsed YAML mapping (raises :class:`ScenarioError`)."""
        top = _validate(
            data,
            {
                "name": _F("str"),
                "description": _F("str", ""),
                "reference": _F("str", ""),
                "duration": _F("float", 60.0, _pos),
                "metadata": _F("map", None),
                "tdma": _F("map", None),
                "sensor_defaults": _F("map", None),
                "robots": _F("any"),
            },
            "",
        )
        defaults = top["sensor_defaults"] or {}
        bad = sorted(set(defaults) - set(SENSOR_NAMES))
        if bad:
            raise ScenarioError(
                f"sensor_defaults: unknown sensor(s) {', '.join(map(repr, bad))}; "
                f"allowed: {', '.join(SENSOR_NAMES)}"
            )
        robots_raw = top["robots"]
        if not isinstance(robots_raw, list) or not robots_raw:
            raise ScenarioError("robots: expected a non-empty list")
        robots: list[RobotConfig] = []
        for j, rd in enumerate(robots_raw):
            p = f"robots[{j}]"
            r = _validate(
                rd,
                {
                    "id": _F("int", _REQUIRED, _robot_id),
                    "type": _F("str", _REQUIRED, choices=("ugv", "mav")),
                    "trajectory": _F("map"),
                    "sensors": _F("any", None),
                },
                p,
            )
            if any(x.id == r["id"] for x in robots):
                raise ScenarioError(f"{p}.id: duplicate robot id {r['id']}")
            traj = build_trajectory(r["trajectory"], r["type"], f"{p}.trajectory")
            if isinstance(traj, tr.RateProfileTrajectory) and r["type"] != "mav":
                raise ScenarioError(f"{p}.trajectory: rate_profile needs type mav")
            sens_raw = r["sensors"]
            if sens_raw is None:
                sens_raw = {k: {} for k in defaults}
            if not isinstance(sens_raw, Mapping):
                raise ScenarioError(f"{p}.sensors: expected a mapping of sensor name to settings")
            sensors: dict[str, Any] = {}
            for name in (*sens_raw, "truth"):
                if name in sensors:
                    continue
                if name not in SENSOR_NAMES:
                    raise ScenarioError(
                        f"{p}.sensors: unknown sensor {name!r}; allowed: {', '.join(SENSOR_NAMES)}"
                    )
                over = sens_raw.get(name) or {}
                base = defaults.get(name) or {}
                if not isinstance(over, Mapping) or not isinstance(base, Mapping):
                    raise ScenarioError(f"{p}.sensors.{name}: expected a mapping")
                sensors[name] = _SENSOR_PARSERS[name]({**base, **over}, f"{p}.sensors.{name}")
            robots.append(RobotConfig(r["id"], r["type"], traj, dict(r["trajectory"]), sensors))
        ids = tuple(r.id for r in robots)
        t = _validate(top["tdma"], _TDMA_SCHEMA, "tdma")
        nodes = tuple(r.id for r in robots if "range_bearing" in r.sensors)
        order = t["order"]
        if order is None:
            order = nodes
        elif not isinstance(order, list) or not all(
            isinstance(x, int) and not isinstance(x, bool) for x in order
        ):
            raise ScenarioError("tdma.order: expected a list of robot ids")
        for x in order:
            if x not in nodes:
                raise ScenarioError(f"tdma.order: robot {x} has no range_bearing sensor")
        if t["mode"] == "star":
            tx = t["transmitter"] or (nodes[0] if nodes else 0)
            if tx not in nodes:
                raise ScenarioError(f"tdma.transmitter: robot {tx} has no range_bearing sensor")
            t["transmitter"] = tx
        if t["mode"] == "mesh" and len(order) < 2:
            raise ScenarioError("tdma: mesh mode needs at least two range_bearing nodes")
        if len(set(ids)) != len(ids):  # pragma: no cover - checked above
            raise ScenarioError("robots: duplicate ids")
        t["order"] = tuple(order)
        return cls(
            name=top["name"],
            robots=tuple(robots),
            duration=top["duration"],
            description=top["description"],
            reference=top["reference"],
            tdma=TdmaConfig(**t),
            metadata=dict(top["metadata"] or {}),
            source=dict(data),
        )


def scenario_dir() -> Path:
    """Directory of the ready-made scenarios (source tree or installed share)."""
    here = Path(__file__).resolve().parents[2] / "config" / "scenarios"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("relloc_sim")) / "config" / "scenarios"
    except Exception:  # pragma: no cover - no ament index
        return here


def list_scenarios() -> list[str]:
    """Names of the ready-made scenarios."""
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by ready-made name (``demo_3robots``) or file path."""
    p = Path(name_or_path)
    if not p.suffix:
        p = scenario_dir() / f"{name_or_path}.yaml"
    if not p.is_file():
        raise ScenarioError(
            f"no scenario {str(name_or_path)!r}; ready-made: {', '.join(list_scenarios())}"
        )
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise ScenarioError(f"{p}: not valid YAML: {e}") from e
    try:
        return Scenario.from_dict(data)
    except ScenarioError as e:
        raise ScenarioError(f"{p.name}: {e}") from e
