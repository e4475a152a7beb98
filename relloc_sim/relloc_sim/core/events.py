"""Events: the common currency of the simulator, the offline bag runner and the filters.

Every event is a frozen dataclass carrying its time of validity ``t`` [s] (sim
time, or the message stamp when read from a bag), the robot id(s) it concerns
(integers 1..65535; 0 means unknown/anonymous) and its payload in SI units.
Vector fields are read-only float64 numpy arrays of shape (3,), REP 103 axes
(x forward, y left, z up). Quaternions are scalar-first ``q_wxyz``.

Frames (REP 105, thesis §3.3.4):

* ``robotN/base_link`` — body frame {L} of robot N.
* ``robotN/base_stabilized`` — its zero-roll-pitch frame {L*}: same origin,
  same yaw as the body, z along the world's up axis.
* ``world`` — the simulator's inertial frame (ground truth only).

Events are totally ordered by :func:`sort_key` (time, then a fixed kind order,
then robot id), which is how the simulator and the offline runner interleave
streams deterministically.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: target_id of an anonymous detection (RangeBearing.ID_UNKNOWN).
ID_UNKNOWN = 0

#: ``RangeBearingEvent.frame`` values.
FRAME_BODY = "base_link"
FRAME_STABILIZED = "base_stabilized"

#: bearing source codes, identical to relloc_msgs/RangeBearing.BEARING_*.
BEARING_UNKNOWN = 0
BEARING_IR = 1
BEARING_ULTRASONIC = 2
BEARING_OTHER = 3


def _vec3(value: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.array(value, dtype=np.float64).reshape(-1)
    if a.shape != (3,):
        raise ValueError(f"{name} must have 3 elements, got shape {np.shape(value)}")
    a.setflags(write=False)
    return a


def _vec4(value: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.array(value, dtype=np.float64).reshape(-1)
    if a.shape != (4,):
        raise ValueError(f"{name} must have 4 elements, got shape {np.shape(value)}")
    a.setflags(write=False)
    return a


class _ArrayEq:
    """Field-wise equality that compares numpy arrays element-wise (exactly)."""

    __slots__ = ()

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for f in fields(self):  # type: ignore[arg-type]
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, slots=True)
class RangeBearingEvent:
    """One inter-robot relative measurement in polar form (thesis §2.3.3, eq. 3.11).

    The target's marker position in the observer's measurement frame is::

        p = range * (cos(elevation) cos(azimuth), cos(elevation) sin(azimuth), sin(elevation))

    **Frame.** ``frame`` names the observer frame the angles are expressed in,
    ``robot<observer_id>/<frame>``:

    * ``FRAME_BODY`` (``base_link``, the default): the observer's body frame {L}.
      This is what a body-mounted sensor measures; for a MAV with roll/pitch
      the filters level it into {L*} with their attitude estimate,
      y_p* = R_{l*,l} y_p (thesis §3.3.4). The simulator always produces
      body-frame measurements (for a UGV on flat ground {L} = {L*}).
    * ``FRAME_STABILIZED`` (``base_stabilized``): already levelled, {L*}.

    Attributes:
        t: time of validity [s] (the TDMA slot time or scan time).
        observer_id: robot id of the observer l (1..65535).
        target_id: robot id of the target i; ``ID_UNKNOWN`` (0) for anonymous
            (laser-like) detections and for clutter of anonymous sensors.
        range: r [m], > 0.
        azimuth: α [rad] in (-π, π], counter-clockwise about +z from +x.
        elevation: β [rad] in [-π/2, π/2], positive above the x-y plane.
        range_var, azimuth_var, elevation_var: noise variances [m², rad², rad²]
            of the polar model; 0 means unknown; +inf means "not measured"
            (a range-only sensor reports azimuth = elevation = 0 with
            infinite variance).
        tdma_cycle: TDMA cycle counter (thesis §2.3.4); 0 if not from a TDMA network.
        tdma_slot: slot index within the cycle.
        frame: ``FRAME_BODY`` or ``FRAME_STABILIZED`` (see above).
        bearing_source: ``BEARING_*`` code (RangeBearing.msg).
    """

    t: float
    observer_id: int
    target_id: int
    range: float
    azimuth: float
    elevation: float
    range_var: float
    azimuth_var: float
    elevation_var: float
    tdma_cycle: int = 0
    tdma_slot: int = 0
    frame: str = FRAME_BODY
    bearing_source: int = BEARING_UNKNOWN

    def __post_init__(self) -> None:
        if self.frame not in (FRAME_BODY, FRAME_STABILIZED):
            raise ValueError(f"frame must be {FRAME_BODY!r} or {FRAME_STABILIZED!r}")

    def position(self) -> NDArray[np.float64]:
        """Cartesian target position (3,) [m] in ``frame`` (thesis eq. 3.12, y_p)."""
        ce = np.cos(self.elevation)
        return self.range * np.array(
            [ce * np.cos(self.azimuth), ce * np.sin(self.azimuth), np.sin(self.elevation)]
        )


@dataclass(frozen=True, slots=True)
class ScanEvent:
    """All detections of one anonymous (laser-like) scan of one observer (thesis §6.2.2).

    The multi-hypothesis association assigns each detection of a scan to at most
    one robot and models clutter per scan, so a scan is delivered whole, even
    when empty ("looked, saw nothing" drives the missed-detection weight rule,
    eq. 5.6). Maps to relloc_msgs/RangeBearingArray.

    Attributes:
        t: scan time [s]; every detection has the same ``t``.
        observer_id: robot id of the observer.
        detections: the detections (target_id 0), in body frame of the observer.
        frame: frame of the detections, as in :class:`RangeBearingEvent`.
    """

    t: float
    observer_id: int
    detections: tuple[RangeBearingEvent, ...] = ()
    frame: str = FRAME_BODY


@dataclass(frozen=True, slots=True, eq=False)
class ImuEvent(_ArrayEq):
    """Raw IMU sample (sensor_msgs/Imu on ``imu/data_raw``), body frame {L}.

    Attributes:
        t: sample time [s].
        robot_id: robot id.
        gyro: angular rate ω_m (3,) [rad/s] in the body frame, including bias and noise.
        accel: specific force f = R^T (a − g) (3,) [m/s²] in the body frame, with
            g = (0, 0, −9.81) in the world: at rest it reads (0, 0, +9.81).
    """

    t: float
    robot_id: int
    gyro: NDArray[np.float64]
    accel: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "gyro", _vec3(self.gyro, "gyro"))
        object.__setattr__(self, "accel", _vec3(self.accel, "accel"))


@dataclass(frozen=True, slots=True, eq=False)
class MagEvent(_ArrayEq):
    """Magnetometer sample (sensor_msgs/MagneticField on ``imu/mag``), body frame {L}.

    Attributes:
        t: sample time [s].
        robot_id: robot id.
        field: magnetic flux density (3,) [T] in the body frame, including
            disturbances and noise.
    """

    t: float
    robot_id: int
    field: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "field", _vec3(self.field, "field"))


@dataclass(frozen=True, slots=True, eq=False)
class OdomEvent(_ArrayEq):
    """Own velocities as odometry / optical flow give them (nav_msgs/Odometry twist on ``odom``).

    These are the inputs v_l, ω_l of the relative motion model (thesis eq. 3.10,
    §3.2.3.2), expressed in the robot's body frame {L}.

    Attributes:
        t: sample time [s].
        robot_id: robot id.
        v_body: linear velocity (3,) [m/s] in the body frame.
        omega_body: angular velocity (3,) [rad/s] in the body frame.
        v_var: per-axis variance of ``v_body`` [m²/s²]; 0 means unknown.
        omega_var: per-axis variance of ``omega_body`` [rad²/s²]; 0 means unknown.
        p_odom: dead-reckoned position (3,) [m] in the robot's navigation frame
            ``robotN/odom`` (its zero-roll-pitch frame at start), or None if the
            source gives velocities only.
        q_odom_wxyz: dead-reckoned attitude (4,) in ``robotN/odom``, or None.
        z_var: variance [m²] of ``p_odom``'s z when a height sensor measures it (the
            altitude above the ground, :class:`~relloc_sim.core.scenario.OdomConfig`
            ``altimeter_sigma``); 0: z dead-reckoned (unknown variance).
    """

    t: float
    robot_id: int
    v_body: NDArray[np.float64]
    omega_body: NDArray[np.float64]
    v_var: float = 0.0
    omega_var: float = 0.0
    p_odom: NDArray[np.float64] | None = None
    q_odom_wxyz: NDArray[np.float64] | None = None
    z_var: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "v_body", _vec3(self.v_body, "v_body"))
        object.__setattr__(self, "omega_body", _vec3(self.omega_body, "omega_body"))
        if self.p_odom is not None:
            object.__setattr__(self, "p_odom", _vec3(self.p_odom, "p_odom"))
        if self.q_odom_wxyz is not None:
            object.__setattr__(self, "q_odom_wxyz", _vec4(self.q_odom_wxyz, "q_odom_wxyz"))


@dataclass(frozen=True, slots=True, eq=False)
class TruthEvent(_ArrayEq):
    """Ground-truth state of one robot (nav_msgs/Odometry on ``/truth/robotN``).

    Attributes:
        t: time [s].
        robot_id: robot id.
        p_world: position (3,) [m] of the body origin in ``world``.
        q_wxyz: unit quaternion (4,), scalar first, rotating body vectors into
            ``world`` (v_world = R(q) v_body).
        v_body: linear velocity (3,) [m/s] w.r.t. world, expressed in the body frame.
        omega_body: angular velocity (3,) [rad/s] w.r.t. world, in the body frame.
    """

    t: float
    robot_id: int
    p_world: NDArray[np.float64]
    q_wxyz: NDArray[np.float64]
    v_body: NDArray[np.float64]
    omega_body: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "p_world", _vec3(self.p_world, "p_world"))
        q = _vec4(self.q_wxyz, "q_wxyz")
        n = float(np.linalg.norm(q))
        if not np.isfinite(n) or abs(n - 1.0) > 1e-6:
            raise ValueError(f"q_wxyz must be a unit quaternion, norm is {n}")
        object.__setattr__(self, "q_wxyz", q)
        object.__setattr__(self, "v_body", _vec3(self.v_body, "v_body"))
        object.__setattr__(self, "omega_body", _vec3(self.omega_body, "omega_body"))


@dataclass(frozen=True, slots=True, eq=False)
class RelativeTruthEvent(_ArrayEq):
    """True 2.5D relative states of all other robots seen from one observer (thesis eq. 5.5).

    Row j of ``x`` is x^{l,i} = (x, y, z, θ, vx, vy, vz, ω) of target
    ``target_ids[j]``: position [m] in the observer's zero-roll-pitch frame
    {L*} (``robotN/base_stabilized``), heading of {I*} relative to {L*} [rad],
    the target's own velocity in {I*} [m/s] and its yaw rate [rad/s]. See
    :mod:`relloc_sim.core.truth`.

    Attributes:
        t: time [s].
        observer_id: robot id l.
        target_ids: ids i, ascending.
        x: relative states, shape (len(target_ids), 8).
    """

    t: float
    observer_id: int
    target_ids: tuple[int, ...]
    x: NDArray[np.float64]

    def __post_init__(self) -> None:
        x = np.array(self.x, dtype=np.float64).reshape(len(self.target_ids), 8)
        x.setflags(write=False)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "target_ids", tuple(int(i) for i in self.target_ids))


Event = (
    RangeBearingEvent
    | ScanEvent
    | ImuEvent
    | MagEvent
    | OdomEvent
    | TruthEvent
    | RelativeTruthEvent
)

#: tie-break order of kinds at equal time: truth first (so a consumer can grade
#: what follows), then proprioception, then exteroception.
_KIND_ORDER: dict[type, int] = {
    TruthEvent: 0,
    RelativeTruthEvent: 1,
    ImuEvent: 2,
    MagEvent: 3,
    OdomEvent: 4,
    RangeBearingEvent: 5,
    ScanEvent: 6,
}


def robot_of(event: Event) -> int:
    """Robot id the event belongs to: the observer for relative measurements."""
    if isinstance(event, (RangeBearingEvent, ScanEvent, RelativeTruthEvent)):
        return event.observer_id
    return event.robot_id


def sort_key(event: Event) -> tuple[float, int, int, int]:
    """Deterministic total-order key: (t, kind, robot id, target id)."""
    target = event.target_id if isinstance(event, RangeBearingEvent) else 0
    return (event.t, _KIND_ORDER[type(event)], robot_of(event), target)


def as_dict(event: Event) -> dict[str, Any]:
    """Plain-Python dict of an event (arrays to lists), e.g. for JSON dumps."""
    out: dict[str, Any] = {"kind": type(event).__name__}
    for f in fields(event):
        v = getattr(event, f.name)
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, tuple):
            v = [as_dict(x) for x in v]
        out[f.name] = v
    return out


__all__ = [
    "BEARING_IR",
    "BEARING_OTHER",
    "BEARING_ULTRASONIC",
    "BEARING_UNKNOWN",
    "FRAME_BODY",
    "FRAME_STABILIZED",
    "ID_UNKNOWN",
    "Event",
    "ImuEvent",
    "MagEvent",
    "OdomEvent",
    "RangeBearingEvent",
    "RelativeTruthEvent",
    "ScanEvent",
    "TruthEvent",
    "as_dict",
    "robot_of",
    "sort_key",
]
