"""Tracks, Gaussian mixtures and the serialisable track list (thesis §5.3).

A *track* T_m^l = {x, P, w, A_r} is one Gaussian estimate, kept by fuser F^l,
of the frame of robot A_r:

* ``x`` (8,): (x, y, z [m], θ [rad], vx, vy, vz [m/s], ω [rad/s]) — the pose
  of robot A_r's zero-roll-pitch frame in F^l's zero-roll-pitch frame {L},
  then A_r's own body velocity and turn rate in its own frame (eq. 5.5);
* ``P`` (8, 8): covariance of x, same order, SI units squared;
* ``w``: mixture weight;
* ``robot_id``: A_r.

The tracks of one robot form the Gaussian mixture Gm^{l,i} (§5.3). The
navigation-frame track x^{l,l*} = (p^{l*,l}, θ^{l*,l}, v^l, ω^l) of the own
robot (§5.3.2) is a :class:`Track` with ``kind == KIND_NAVIGATION``.

:class:`TrackList` mirrors relloc_msgs/TrackList (sender id, sequence, stamp,
tracks) so fusers exchange lists without ROS; :mod:`relloc_fuser.msg_conv`
converts it to and from the message.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import TRACK_DIM, wrap_angle

FloatArray = NDArray[np.float64]

KIND_ROBOT = 0  #: Track.KIND_ROBOT: pose of robot robot_id in the sender's body frame
KIND_NAVIGATION = 1  #: Track.KIND_NAVIGATION: sender's pose in its navigation frame
THETA = 3  #: index of the heading in a track state

_ids = itertools.count(1)

#: plausibility bounds of a communicated track (:meth:`TrackList.validate`)
MAX_POSITION = 1e4  # [m]
MAX_SPEED = 100.0  # [m/s]
MAX_TURN_RATE = 100.0  # [rad/s]
MIN_EIGENVALUE = 1e-14  # of the 8x8 covariance, SI units squared
MAX_EIGENVALUE = 1e6
MAX_FRAME_NAME = 64  #: characters of TrackList.navigation_frame


def symmetrize(P: FloatArray) -> FloatArray:
    """(P + Pᵀ)/2."""
    return 0.5 * (P + P.T)


def is_valid_gaussian(x: FloatArray, P: FloatArray, dim: int = TRACK_DIM) -> bool:
    """True if x (dim,) and P (dim, dim) are finite, P symmetric positive definite."""
    if x.shape != (dim,) or P.shape != (dim, dim):
        return False
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
        return False
    if float(np.max(np.abs(P - P.T))) > 1e-9 + 1e-6 * float(np.max(np.abs(P))):
        return False
    try:
        np.linalg.cholesky(symmetrize(P))
    except np.linalg.LinAlgError:
        return False
    return True


@dataclass
class Track:
    """One track {x, P, w, A_r} (§5.3); mutable, owned by one fuser.

    ``common`` holds the common-information statistics (x_c, P_c) of the state
    de-correlation fusion (eq. 5.9), keyed by the source (sender id, kind of
    equivalent measurement); unused by CI fusion. ``velocity_stamp`` is the time
    [s] of the last information on the velocity rows from the tracked robot's own
    frame (its navigation track, eq. 5.8, or a birth from communicated tracks).
    """

    robot_id: int
    x: FloatArray
    P: FloatArray
    w: float = 1.0
    kind: int = KIND_ROBOT
    uid: int = field(default_factory=lambda: next(_ids))
    common: dict[tuple[int, str], tuple[FloatArray, FloatArray]] = field(default_factory=dict)
    last_update: float = -math.inf
    velocity_stamp: float = -math.inf
    confirmed: bool = True

    def __post_init__(self) -> None:
        self.x = np.array(self.x, dtype=float).reshape(TRACK_DIM)
        self.P = np.array(self.P, dtype=float).reshape(TRACK_DIM, TRACK_DIM)
        self.x[THETA] = wrap_angle(self.x[THETA])

    @property
    def heading_var(self) -> float:
        """P_θθ [rad²]."""
        return float(self.P[THETA, THETA])

    def heading_initialized(self, threshold: float) -> bool:
        """True when P_θθ is below ``threshold`` (thesis §5.3.5: 0.003 rad²)."""
        return self.heading_var < threshold

    def copy(self) -> Track:
        """Deep copy with a fresh uid."""
        return Track(
            self.robot_id,
            self.x.copy(),
            self.P.copy(),
            self.w,
            self.kind,
            common={k: (a.copy(), b.copy()) for k, (a, b) in self.common.items()},
            last_update=self.last_update,
            velocity_stamp=self.velocity_stamp,
            confirmed=self.confirmed,
        )


# ----------------------------------------------------------------------------
# Gaussian mixture operations, §5.3.4
# ----------------------------------------------------------------------------


def normalize(tracks: list[Track]) -> None:
    """Scale the weights of one mixture Gm^{l,i} to sum to one (in place)."""
    s = sum(t.w for t in tracks)
    if s <= 0.0 or not math.isfinite(s):
        for t in tracks:
            t.w = 1.0 / len(tracks)
        return
    for t in tracks:
        t.w /= s


def state_difference(a: FloatArray, b: FloatArray) -> FloatArray:
    """a − b of two track states with the heading difference wrapped."""
    d = a - b
    d[THETA] = wrap_angle(d[THETA])
    return d


def mahalanobis2(a: Track, b: Track, rows: slice = slice(0, 4)) -> float:
    """Squared Mahalanobis distance of the ``rows`` of two tracks under P_a + P_b."""
    d = state_difference(a.x, b.x)[rows]
    S = (a.P + b.P)[rows, rows]
    return float(d @ np.linalg.solve(S, d))


def merge(tracks: list[Track]) -> Track:
    """Moment-matched merge of weighted tracks of one robot (§5.3.4).

    The mean heading is the weighted mean of the headings unwrapped around the
    heaviest component; the covariance includes the spread of the means.
    """
    best = max(tracks, key=lambda t: t.w)
    W = sum(t.w for t in tracks)
    ds = [state_difference(t.x, best.x) for t in tracks]
    mean_d = sum(t.w * d for t, d in zip(tracks, ds)) / W
    x = best.x + mean_d
    P = np.zeros((TRACK_DIM, TRACK_DIM))
    for t, d in zip(tracks, ds):
        e = d - mean_d
        P += t.w * (t.P + np.outer(e, e))
    out = best.copy()
    out.x = x
    out.x[THETA] = wrap_angle(x[THETA])
    out.P = symmetrize(P / W)
    out.w = W
    out.uid = best.uid
    out.confirmed = any(t.confirmed for t in tracks)
    return out


def prune(
    tracks: list[Track], p_k: float, merge_distance2: float, max_components: int
) -> list[Track]:
    """Pruning step of §5.3.4 on one mixture Gm^{l,i}.

    Normalise, kill components with w < P_K, merge components whose pose rows
    lie within ``merge_distance2`` (squared Mahalanobis) of the heaviest
    remaining one, keep at most ``max_components``, normalise again.
    """
    if not tracks:
        return []
    normalize(tracks)
    alive = [t for t in tracks if t.w >= p_k]
    if not alive:
        alive = [max(tracks, key=lambda t: t.w)]
    alive.sort(key=lambda t: -t.w)
    out: list[Track] = []
    while alive:
        head = alive[0]
        group = [head]
        rest: list[Track] = []
        for t in alive[1:]:
            (group if mahalanobis2(head, t) < merge_distance2 else rest).append(t)
        out.append(merge(group) if len(group) > 1 else head)
        alive = rest
    out.sort(key=lambda t: -t.w)
    out = out[:max_components]
    normalize(out)
    return out


# ----------------------------------------------------------------------------
# Serialisable track list (mirrors relloc_msgs/TrackList)
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class TrackData:
    """One communicated track, as relloc_msgs/Track (frozen copy)."""

    robot_id: int
    kind: int
    weight: float
    state: tuple[float, ...]
    covariance: tuple[float, ...]  # row-major 8x8
    heading_initialized: bool

    @staticmethod
    def from_fields(m: Any) -> TrackData:
        """Copy of anything with relloc_msgs/Track's fields (a message, an envelope entry).

        Raises ValueError/TypeError on non-numeric fields.
        """
        return TrackData(
            int(m.robot_id),
            int(m.kind),
            float(m.weight),
            tuple(float(v) for v in m.state),
            tuple(float(v) for v in m.covariance),
            bool(m.heading_initialized),
        )

    @property
    def x(self) -> FloatArray:
        return np.array(self.state, dtype=float)

    @property
    def P(self) -> FloatArray:
        return np.array(self.covariance, dtype=float).reshape(TRACK_DIM, TRACK_DIM)

    @staticmethod
    def from_track(t: Track, heading_init_var: float) -> TrackData:
        return TrackData(
            robot_id=int(t.robot_id),
            kind=int(t.kind),
            weight=float(t.w),
            state=tuple(float(v) for v in t.x),
            covariance=tuple(float(v) for v in symmetrize(t.P).reshape(-1)),
            heading_initialized=t.heading_initialized(heading_init_var),
        )

    def to_track(self) -> Track:
        return Track(self.robot_id, self.x, self.P, self.weight, self.kind)


@dataclass(frozen=True)
class TrackList:
    """The track set a fuser broadcasts (relloc_msgs/TrackList without ROS).

    Attributes:
        sender_id: robot id of the sending fuser i.
        sequence: increases by one per list sent.
        stamp: time of validity [s] of every track.
        tracks: the sender's tracks x^{i,j} (KIND_ROBOT) and its navigation
            track x^{i,i*} (KIND_NAVIGATION, robot_id == sender_id).
        navigation_frame: name of the frame the navigation track is in when
            the team shares it (e.g. ``map``: self-localized in a surveyed
            map); "" when it is the sender's own odometry frame. Receivers
            localized in the same frame register it as the identity
            (:mod:`relloc_fuser.core.shared_frame`).
        increments: own measurements of the sender and relayed ones of
            others (``fusion="relay"``, :mod:`relloc_fuser.core.relay`).
        peers: senders whose lists the sender fused recently (receivers relay
            increments of origins a peer does not hear).
    """

    sender_id: int
    sequence: int
    stamp: float
    tracks: tuple[TrackData, ...]
    navigation_frame: str = ""
    increments: tuple[Any, ...] = ()
    peers: tuple[int, ...] = ()

    def navigation_track(self) -> TrackData | None:
        for t in self.tracks:
            if t.kind == KIND_NAVIGATION:
                return t
        return None

    def robot_tracks(self) -> list[TrackData]:
        return [t for t in self.tracks if t.kind == KIND_ROBOT]

    def validate(self) -> str | None:
        """None if well formed, else the reason (used to reject peer lists).

        Beyond shapes and Gaussians, values must be physically plausible:
        positions within ``MAX_POSITION`` m, speeds within ``MAX_SPEED`` m/s,
        turn rates within ``MAX_TURN_RATE`` rad/s, covariance eigenvalues in
        [``MIN_EIGENVALUE``, ``MAX_EIGENVALUE``] (``bad_value``); tracked
        robot ids 1..65535 other than the sender's own robot track
        (``bad_robot_id``); at most one navigation track, of the sender
        (``bad_navigation``).
        """
        if not 1 <= self.sender_id <= 65535:
            return "bad_sender"
        if not math.isfinite(self.stamp):
            return "bad_stamp"
        if (
            not isinstance(self.navigation_frame, str)
            or len(self.navigation_frame) > MAX_FRAME_NAME
        ):
            return "bad_frame"
        n_nav = 0
        for t in self.tracks:
            if len(t.state) != TRACK_DIM or len(t.covariance) != TRACK_DIM * TRACK_DIM:
                return "bad_shape"
            if not (math.isfinite(t.weight) and 0.0 <= t.weight <= 1.0 + 1e-9):
                return "bad_weight"
            if t.kind not in (KIND_ROBOT, KIND_NAVIGATION):
                return "bad_kind"
            if not 1 <= t.robot_id <= 65535:
                return "bad_robot_id"
            if t.kind == KIND_NAVIGATION:
                n_nav += 1
                if t.robot_id != self.sender_id or n_nav > 1:
                    return "bad_navigation"
            elif t.robot_id == self.sender_id:
                return "bad_robot_id"
            x, P = t.x, t.P
            if not is_valid_gaussian(x, P):
                return "bad_covariance"
            if (
                float(np.max(np.abs(x[:3]))) > MAX_POSITION
                or float(np.max(np.abs(x[4:7]))) > MAX_SPEED
                or abs(float(x[7])) > MAX_TURN_RATE
            ):
                return "bad_value"
            ev = np.linalg.eigvalsh(symmetrize(P))
            if float(ev[0]) < MIN_EIGENVALUE or float(ev[-1]) > MAX_EIGENVALUE:
                return "bad_value"
        return None

    def to_dict(self) -> dict[str, Any]:
        return {
            "sender_id": self.sender_id,
            "sequence": self.sequence,
            "stamp": self.stamp,
            "tracks": [t.__dict__.copy() for t in self.tracks],
            "navigation_frame": self.navigation_frame,
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> TrackList:
        return TrackList(
            int(d["sender_id"]),
            int(d["sequence"]),
            float(d["stamp"]),
            tuple(
                TrackData(
                    int(t["robot_id"]),
                    int(t["kind"]),
                    float(t["weight"]),
                    tuple(t["state"]),
                    tuple(t["covariance"]),
                    bool(t["heading_initialized"]),
                )
                for t in d["tracks"]
            ),
            str(d.get("navigation_frame", "")),
        )

    def wire_bytes(self) -> int:
        """Size [B] of the list as relloc_msgs/TrackList in CDR (header ≈ 24 B + frame id)."""
        per_track = 2 + 1 + 8 + 8 * 8 + 64 * 8 + 1 + 4  # fields + alignment
        frame = 4 + len(self.navigation_frame.encode("utf-8")) + 1
        relay = 0
        # fusion="relay", library exchange (fuser_node sends increments in RelayIncrements)
        if self.increments or self.peers:
            relay = 8 + sum(inc.wire_bytes() for inc in self.increments) + 2 * len(self.peers)
        return 24 + 24 + 2 + 4 + 4 + 4 + 4 + frame + len(self.tracks) * per_track + relay
