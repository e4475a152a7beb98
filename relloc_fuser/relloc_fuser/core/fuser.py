"""The fuser F^l of one robot, thesis §5.3 (Figure 5.2) and §6.2.

One :class:`Fuser` per robot holds a Gaussian mixture Gm^{l,i} of tracks per
neighbour i, the navigation-frame track x^{l,l*} and the navigation frame
register T^{l*}. Its sub-modules run in the order of Figure 5.2:

1. local registration (§5.3.1) — :meth:`Fuser._birth`;
2. prediction (§5.3.2, eq. 5.5) — :meth:`Fuser.advance`;
3. correction (§5.3.3, weight rules 5.6/5.7) — :meth:`Fuser.correct`;
   anonymous measurements (§6.2.2 rules 1-6) — :meth:`Fuser.correct_anonymous`;
4. pruning (§5.3.4) — :func:`relloc_fuser.core.tracks.prune`;
5. global registration (§5.3.5, Algorithm 1) — :meth:`Fuser._register`;
6. fusion (§5.3.6, eq. 5.8-5.10) — :meth:`Fuser.fuse`;
   navigation frame register (§6.2.1, Algorithm 2) — :meth:`Fuser._nav_register`.

Time: every input carries its time of validity t [s]; the fuser predicts its
tracks to t first (prediction rate p ≤ correction rate c ≤ fusion rate f in
the thesis' terms is whatever the inputs deliver). Inputs older than the
fuser's time are rejected and counted (``rejected``), never applied.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import (
    pose_compose,
    pose_compose_jacobians,
    pose_inverse,
    pose_inverse_jacobian,
    rot_z,
    wrap_angle,
)
from relloc_filters.validation import Rejected, StampGuard

from . import models
from .equivalent import (
    INDIRECT,
    INDIRECT_VELOCITY,
    MUTUAL,
    NAVIGATION,
    EquivalentMeasurement,
    indirect_fusion,
    mutual_fusion,
    navigation_fusion,
)
from .neighbourhood import Neighbourhood
from .params import FuserParams
from .registration import RegPoint, ransac_register
from .relay import Increment, IncrementPacket, RelayFilter
from .shared_frame import (
    SharedFrame,
    SharedFrameParams,
    identity_register,
    replace_pose_rows,
    strip_navigation,
)
from .tracks import (
    KIND_NAVIGATION,
    THETA,
    Track,
    TrackData,
    TrackList,
    is_valid_gaussian,
    prune,
)
from .update import (
    ci_update,
    ci_update_partial,
    ici_update,
    innovation,
    kalman_update,
    sd_decorrelate,
)

FloatArray = NDArray[np.float64]

_ORIGIN_COV = 1e-8 * np.eye(3)

#: [s] a robot enters the relay filter no sooner than this after the heaviest
#: component of its CI mixture was first heading-initialised (not "without a break":
#: the variance hovers about the 0.003 rad² trigger, and a robot whose heading comes
#: only with its lists, every 3.3 s in §5.4.2, dips under it for a moment). At start-up the
#: registration (§5.3.5) can pass the heading test with a wrong heading for a few
#: tenths of a second (DDS demo, relay, seed 2: 1 → 2 116° off with σ 1.7° from 1.05 s
#: to 1.45 s); CI corrected it by the next fixes, but the relay filter, predicting
#: robot 2 with its odometry in that frame, held it (position error growing 0.9 m/s,
#: σ 9 mm, NEES 5000-9000) until its monitor declared divergence at 1.5 s.
RELAY_ENTRY_SETTLE = 2.0


@dataclass
class Measurement:
    """A Cartesian relative position z (3,) [m] in {L} with covariance R (3, 3).

    ``target_id`` is the measured robot (0 for anonymous detections).
    ``R_correlated``: the part of R (3, 3) [m²] whose error is not white but
    shared by the observer's fixes over seconds (the levelling error of the
    attitude, :func:`relloc_filters.rangebearing.tilt_covariance`); None = R is
    white. The local filters use R as it is; the relay filter bounds the shared
    part (:class:`~relloc_fuser.core.relay.SharedErrorBound`).
    """

    target_id: int
    z: FloatArray
    R: FloatArray
    R_correlated: FloatArray | None = None


@dataclass
class Estimate:
    """Most likely component of Gm^{l,i}: state (8,), covariance (8, 8), weight, #components."""

    robot_id: int
    x: FloatArray
    P: FloatArray
    w: float
    n_components: int
    heading_initialized: bool


@dataclass
class FuseReport:
    """What one :meth:`Fuser.fuse` call did (for diagnostics and tests)."""

    accepted: bool
    reason: str = ""
    registered: bool = False
    fused: Counter = field(default_factory=Counter)
    births: int = 0


class Fuser:
    """Distributed relative localization fuser F^l (thesis ch. 5, §6.2).

    Args:
        robot_id: l, id of the robot running the fuser (1..65535).
        params: :class:`FuserParams`.
        seed: seed of the generator used for random birth headings and RANSAC sampling.
        team: robot ids known to be in the team (for anonymous births,
            rule 6); extended by every id seen in communicated lists.
        nav_register: enable the navigation frame register of §6.2.1.
        shared: settings of the neighbours in a shared navigation frame
            (:mod:`relloc_fuser.core.shared_frame`).
    """

    def __init__(
        self,
        robot_id: int,
        params: FuserParams | None = None,
        seed: int = 0,
        team: tuple[int, ...] = (),
        nav_register: bool = True,
        shared: SharedFrameParams | None = None,
    ) -> None:
        if not 1 <= robot_id <= 65535:
            raise ValueError("robot_id must be 1..65535")
        self.id = robot_id
        self.params = params or FuserParams()
        self.rng = np.random.default_rng(seed)
        self.t: float | None = None
        p = self.params
        P0 = np.diag([1e-10] * 4 + [p.birth_speed_var] * 3 + [p.birth_turn_var])
        #: x^{l,l*}: own pose in the navigation frame {L*} and own velocity (§5.3.2).
        self.nav = Track(robot_id, np.zeros(8), P0, 1.0, KIND_NAVIGATION)
        #: Gm^{l,i} per neighbour id i.
        self.mixtures: dict[int, list[Track]] = {}
        #: navigation frame register T^{l*}: x^{l*,i*} per neighbour (§6.2.1).
        self.register: dict[int, Track] = {}
        self.use_nav_register = nav_register
        self.team: set[int] = set(team) - {robot_id}
        self.u = np.zeros(4)
        self.q_u = np.array([p.default_var_v] * 3 + [p.default_var_omega]) * 0.05
        self._odom_t: float | None = None
        self._odom_period = 0.05
        self.sequence = 0
        self.last_sequence: dict[int, int] = {}
        self.last_exchange: dict[int, float] = {}
        self.last_stamp: dict[int, float] = {}
        self.rejected: Counter = Counter()
        self.max_position_std = 1.0
        #: peer consistency check (see :meth:`_peer_verdict`): quarantine end time per peer
        self.quarantined_until: dict[int, float] = {}
        #: times each peer was put into quarantine
        self.quarantines: Counter = Counter()
        self._fail_streak: Counter = Counter()
        self._pass_streak: Counter = Counter()
        self._last_fail: dict[int, float] = {}
        #: verdicts of the peer consistency check ("pass", "fail", "unknown")
        self.verdicts: Counter = Counter()
        self._tracked_since: dict[int, float] = {}
        #: fuser time each team member was last named (team cap eviction order)
        self._team_seen: dict[int, float] = {}
        #: clean resets after time jumped back (:meth:`check_clock`)
        self.resets = 0
        self._clock = StampGuard(
            max_future=math.inf,
            max_age=math.inf,
            reset_backwards=p.time_jump_reset if p.time_jump_reset > 0.0 else math.inf,
            allow_out_of_order=True,
            reset_confirm=p.time_jump_confirm,
        )
        self._clock_seen: float | None = None
        #: uids of the local tracks whose heading counts as registered (:meth:`_registered`)
        self._heading_locked: set[int] = set()
        #: per target, the scan (measurement stamp) of the last correction: see correct()
        self._scans: dict[int, _Scan] = {}
        #: the robots this fuser works on (bounded work per robot, issue 19)
        self.hood = Neighbourhood(
            robot_id,
            p.neighbourhood_k,
            p.neighbourhood_range,
            p.neighbourhood_keep,
            p.neighbourhood_slack,
            p.trust_heading_var,
        )
        #: neighbours self-localized in the same navigation frame (set_navigation_pose)
        self.shared = SharedFrame(shared, self.params.max_dt)
        self.shared.accel_psd, self.shared.turn_accel_psd = p.accel_psd, p.turn_accel_psd
        #: send lists without the navigation track until the first set_navigation_pose
        self.await_navigation_pose = False
        #: fusion="relay": centralized-equivalent filter on relayed increments (core.relay)
        self.relay: RelayFilter | None = None
        if p.fusion == "relay":
            self.relay = RelayFilter(
                robot_id, p.relay_window, p.accel_psd, p.turn_accel_psd,
                max_position_std=self.max_position_std, max_delay=p.relay_max_delay,
            )  # fmt: skip
        #: fuser time of the last accepted list per sender, and the peers it says it hears
        self._peers_of: dict[int, frozenset[int]] = {}
        #: fusion="relay": fuser time of the last admitted increment packet per sender
        self._heard_increments: dict[int, float] = {}
        #: fusion="relay": per robot, when its leading CI component was first seen
        #: heading-initialised (RELAY_ENTRY_SETTLE)
        self._relay_fit_since: dict[int, float] = {}

    def check_clock(self, t: float) -> bool:
        """Watch the stamps of own inputs; True if time jumped back and the fuser was reset.

        A stamp more than ``time_jump_reset`` seconds before the latest one,
        confirmed by ``time_jump_confirm`` consecutive such stamps
        (:class:`relloc_filters.validation.StampGuard`), resets the fuser
        (counted as ``time_jump_reset``); until then the old-timeline inputs
        are rejected as stale by the callers. Calling twice with the same
        stamp counts once. After a reset the fuser's time is the confirming
        stamp, never unset: whatever happens to the confirming input, the next
        one is judged against it.
        """
        if not math.isfinite(t) or t == self._clock_seen:
            return False
        self._clock_seen = t
        try:
            verdict = self._clock.check(t)
        except Rejected:
            return False
        if verdict != "reset":
            return False
        self.reset(t)
        self.rejected["time_jump_reset"] += 1
        return True

    def reset(self, t: float | None = None) -> None:
        """Forget every track, the navigation track, the register and all peer state.

        Kept: id, parameters, random generator, team, counters and the
        sequence number (it keeps increasing; receivers accept a newer
        sequence). The fuser's time becomes ``t`` (None: the next input
        starts it).
        """
        keep = (self.rng, set(self.team), self.rejected, self.sequence, self.resets + 1)
        keep2 = (self.quarantines, self.verdicts, self.max_position_std, self._clock)
        keep3 = self._clock_seen
        keep4 = self.await_navigation_pose
        relay = self.relay
        self.__init__(  # type: ignore[misc]
            self.id,
            self.params,
            team=(),
            nav_register=self.use_nav_register,
            shared=self.shared.params,
        )
        self.rng, self.team, self.rejected, self.sequence, self.resets = keep
        self.quarantines, self.verdicts, self.max_position_std, self._clock = keep2
        self._clock_seen = keep3
        self.t = t
        self.await_navigation_pose = keep4
        if relay is not None:
            relay.reset(t)
            self.relay = relay

    # ------------------------------------------------------------------
    # heading initialization with hysteresis (trigger of Algorithm 1, §5.3.5)
    # ------------------------------------------------------------------

    def _registered(self, tr: Track) -> bool:
        """Does the heading of local track ``tr`` need no (re-)registration? Hysteresis.

        Thesis §5.3.5 registers a robot's tracks while the variance of their
        orientation is above 0.003 rad² (``heading_init_var``): the purpose
        is to replace the *random* heading mean a track is born with
        (§5.3.1, variance π²/3) by the closed form of Algorithm 1; "the
        fusion scheme only requires an adjustment of the mean". Read
        literally, that re-registers converged tracks for ever here: the
        turn-rate noise of the prediction (``turn_accel_psd`` 0.01 rad²/s³)
        adds ≈ 0.0033 rad² per second, so at 1 Hz exchange a converged track
        reaches ≈ 0.006 rad² by the time the next list arrives (its actual
        heading error is ≈ 0.005 rad). Each list then ran RANSAC and
        overwrote the filtered heading mean with the two-correspondence
        closed form, whose own error (position noise over a baseline of a
        few metres, ≈ 0.02-0.05 rad) is several times larger, and fused the
        same list on top of it.

        Our rule: a track becomes initialized when its heading variance
        falls below ``heading_init_var`` (the thesis' criterion, unchanged
        for new tracks and hypotheses) and stays initialized until the
        variance exceeds ``trust_heading_var`` (0.05 rad², σ ≈ 13°: the
        level at which communicated headings stop being fused, i.e. where
        the fusion's linearisation is no longer trusted). A track that
        never converged (random birth, re-headed motion hypothesis) is
        registered exactly as before; a converged one only after it has
        really lost its heading (no measurement or list for ~15 s). The
        state is a set of track uids (merges keep the uid of the heaviest
        component), rebuilt from the live tracks by :meth:`_update_locks`.
        """
        v = tr.heading_var
        if v < self.params.heading_init_var:
            return True
        return tr.uid in self._heading_locked and v < self.params.trust_heading_var

    def _update_locks(self) -> None:
        """Recompute the hysteresis set of :meth:`_registered` over the live tracks."""
        self._heading_locked = {
            tr.uid for mix in self.mixtures.values() for tr in mix if self._registered(tr)
        }

    # ------------------------------------------------------------------
    # prediction, §5.3.2
    # ------------------------------------------------------------------

    def _Q(self) -> FloatArray:
        return models.noise_psd(self.q_u, self.params.accel_psd, self.params.turn_accel_psd)

    def advance(self, t: float) -> bool:
        """Predict every track to time t [s] (eq. 5.5); False (no-op) if t is in the past.

        Bounded cost (issue 20): at most ``max_predict_steps`` steps whatever
        the gap; a gap beyond ``max_predict_gap`` resets the fuser instead
        (``gap_reset``; see :class:`FuserParams`) and starts its time at t.
        """
        if not math.isfinite(t):
            self.rejected["bad_time"] += 1
            return False
        if self.t is None:
            self.t = t
            return True
        if t < self.t - 1e-9:
            return False
        p = self.params
        gap = t - self.t
        if gap > p.max_predict_gap:
            self.reset(t)
            self.rejected["gap_reset"] += 1
            return True
        Q = self._Q()
        Qn = models.noise_psd(np.zeros(4), p.accel_psd, p.turn_accel_psd)
        zero = np.zeros(4)
        # steps of max_dt (the last one shorter); equal longer steps beyond max_predict_steps
        h_max = max(p.max_dt, gap / max(1, p.max_predict_steps))
        while t - self.t > 1e-12:
            dt = min(h_max, t - self.t)
            tracks = [tr for mix in self.mixtures.values() for tr in mix]
            if tracks:  # all tracks in one vectorised step (same u, Q, dt)
                X, P = models.predict_batch(
                    np.array([tr.x for tr in tracks]),
                    np.array([tr.P for tr in tracks]),
                    self.u,
                    Q,
                    dt,
                )
                for k, tr in enumerate(tracks):
                    tr.x, tr.P = X[k], P[k]
                    for key, (xc, Pc) in list(tr.common.items()):
                        tr.common[key] = models.predict(xc, Pc, self.u, Q, dt)
            # the navigation track: same model with u = 0 ({L*} is ground fixed)
            self.nav.x, self.nav.P = models.predict(self.nav.x, self.nav.P, zero, Qn, dt)
            self.t += dt
        self.t = t
        self._drop_lost()
        return True

    def _drop_lost(self) -> None:
        """Delete components whose position standard deviation exceeds ``max_position_std``."""
        lim = self.max_position_std**2

        def kept(P: FloatArray) -> bool:
            if not np.all(np.isfinite(P)):
                self.rejected["track_non_finite"] += 1  # last resort: never kept, never raised
                return False
            # Gershgorin: no eigenvalue of a symmetric matrix exceeds max_i Σ_j |P_ij|,
            # so the eigendecomposition is needed only near the limit
            if float(np.abs(P).sum(axis=1).max()) < lim:
                return True
            return float(np.linalg.eigvalsh(P)[-1]) < lim

        for rid in list(self.mixtures):
            mix = [tr for tr in self.mixtures[rid] if kept(tr.P[:3, :3])]
            if mix:
                self.mixtures[rid] = mix
            else:
                del self.mixtures[rid]
        for rid in self.hood.refresh(self.mixtures, self.t or 0.0):  # outside the neighbourhood
            self.mixtures.pop(rid, None)
            self.register.pop(rid, None)

    def odometry(
        self, t: float, v: FloatArray, omega: float, var_v: float = 0.0, var_omega: float = 0.0
    ) -> bool:
        """Own velocity (v [m/s] body frame (3,), ω [rad/s]) at t: input of eq. (5.5).

        Predicts to t with the mean of the previous and this sample (trapezoidal
        hold: second-order accurate, where holding the previous sample lags by
        half a period and biases the heading by (dt/2)·Δω), then corrects the
        velocity rows of x^{l,l*} with the odometry (H = [0 I_4]) and holds it
        as the input until the next sample (measurements in between are
        predicted with it). Variances 0 mean unknown (defaults).
        """
        self.check_clock(t)
        v = np.asarray(v, dtype=float).reshape(3)
        if not (np.all(np.isfinite(v)) and math.isfinite(omega)):
            self.rejected["odom_nan"] += 1
            return False
        u_new = np.concatenate([v, [omega]])
        u_held = self.u
        if self._odom_t is not None:
            self.u = 0.5 * (u_held + u_new)
        ok = self.advance(t)
        self.u = u_held
        if not ok:
            self.rejected["odom_stale"] += 1
            return False
        vv = var_v if var_v > 0.0 else self.params.default_var_v
        vo = var_omega if var_omega > 0.0 else self.params.default_var_omega
        if self._odom_t is not None and t > self._odom_t:
            self._odom_period = 0.9 * self._odom_period + 0.1 * min(t - self._odom_t, 1.0)
        self._odom_t = t
        self.u = u_new
        self.q_u = np.array([vv] * 3 + [vo]) * self._odom_period
        z = self.u.copy()
        R = np.diag([vv] * 3 + [vo])
        self.nav.x, self.nav.P = kalman_update(self.nav.x, self.nav.P, z, R, models.H_VELOCITY)
        if self.relay is not None:
            self.relay.own_odometry(t, u_new, np.array([vv] * 3 + [vo]) * self._odom_period)
        return True

    def self_pose(self, t: float, pose: FloatArray, P_pose: FloatArray) -> bool:
        """Self-localization (SLAM) pose (x, y, z, θ) of {L} in {L*} with covariance (4, 4), §6.2.1.

        Corrects the pose rows of the navigation track x^{l,l*} (H = [I_4 0]).
        """
        self.check_clock(t)
        pose = np.asarray(pose, dtype=float).reshape(4)
        P_pose = np.asarray(P_pose, dtype=float).reshape(4, 4)
        if not is_valid_gaussian(pose, P_pose, 4):
            self.rejected["pose_invalid"] += 1
            return False
        if not self.advance(t):
            self.rejected["pose_stale"] += 1
            return False
        self.nav.x, self.nav.P = kalman_update(
            self.nav.x, self.nav.P, pose, P_pose, models.H_POSE, angle_index=3
        )
        return True

    def set_navigation_pose(
        self, t: float, pose: FloatArray, P_pose: FloatArray, frame: str = ""
    ) -> bool:
        """Self-localization pose g = (x, y, θ) (3,), P (3, 3) *replaces* the pose rows of x^{l,l*}.

        The thesis: SLAM "is used as the filter that propagates the
        navigation frame track" (§6.2.1) — so the pose is not fused into the
        track as an independent measurement each time (:meth:`self_pose`
        does that, and counts the same information again at every sample).
        ``frame`` names the navigation frame when the team shares it (e.g.
        ``map``, a surveyed map); it goes out with the track lists, and
        neighbours in the same frame are handled by
        :mod:`relloc_fuser.core.shared_frame`. "" = the robot's own frame.
        """
        self.check_clock(t)
        pose = np.asarray(pose, dtype=float).reshape(3)
        P_pose = np.asarray(P_pose, dtype=float).reshape(3, 3)
        if not is_valid_gaussian(pose, P_pose, 3) or len(frame) > 64:
            self.rejected["pose_invalid"] += 1
            return False
        if not self.advance(t):
            self.rejected["pose_stale"] += 1
            return False
        replace_pose_rows(self.nav, pose, P_pose)
        if frame != self.shared.frame:
            # every register entry was relative to the old frame
            self.register.clear()
            self.shared.peers.clear()
            self.shared.frame = frame
        self.await_navigation_pose = False
        return True

    def _shared_frame_intake(self, i: int, frame: str, nav_i: Track | None) -> None:
        """Register neighbour i as localized in our frame (identity entry), or forget that."""
        sh = self.shared
        if nav_i is not None and frame and frame == sh.frame:
            if i not in sh.peers:
                self.register[i] = identity_register(i)
            assert self.t is not None
            sh.receive(i, nav_i, self.t)
        elif i in sh.peers:
            sh.forget(i)
            self.register.pop(i, None)

    # ------------------------------------------------------------------
    # local registration and correction, §5.3.1, §5.3.3
    # ------------------------------------------------------------------

    def _birth(self, target: int, z: FloatArray, R: FloatArray, w_max: float) -> Track:
        """Local registration, §5.3.1: a track at the measured position, random heading.

        Weight P_B · w_max, w_max = max(w ∈ Gm^{l,i}) (1 for the first track) of the
        mixture as it was before this scan's correction (normalised weights): a
        fix that a component did not absorb is a hypothesis as good as P_B times
        the best *prior* one, not times the best one after eq. (5.7) has multiplied
        it by P_D N/λ (~10⁶ for a centimetre fix). Taken after the update, a clutter
        fix of an identified robot (same id, metres away, in the same scan as its
        true fix) was born with P_B/(1 + P_B) = 47 % of the weight and could be
        published (demo, robot 2 → 1: 2.8 m off for 0.6 s). Heading drawn
        uniformly with variance π²/3 (that of the uniform distribution), unknown
        velocity and turn rate zero-mean with the birth variances.
        """
        p = self.params
        x = np.zeros(8)
        x[:3] = z
        x[THETA] = self.rng.uniform(-math.pi, math.pi)
        P = np.zeros((8, 8))
        P[:3, :3] = R
        P[3, 3] = p.birth_heading_var
        P[4:7, 4:7] = p.birth_speed_var * np.eye(3)
        P[7, 7] = p.birth_turn_var
        tr = Track(target, x, P, p.p_b * w_max, confirmed=False)
        tr.last_update = self.t if self.t is not None else 0.0
        return tr

    def correct(self, t: float, measurements: list[Measurement]) -> bool:
        """Correction of §5.3.3 with measurements of known identity taken at t.

        Per target robot i, every component of Gm^{l,i} is gated (χ²_3 at P_G)
        against the measurements of i; the nearest in-gate one updates it (EKF,
        eq. 5.4 with H = [I_3 0]) and its weight follows eq. (5.7),
        w ← w P_D N(ν; 0, S)/λ; a component without measurement follows
        eq. (5.6), w ← w(1 − P_D P_G); a measurement absorbed by no component
        starts a new one (rule 3, §5.3.1). Then the mixture is pruned (§5.3.4).
        Anonymous measurements (target_id 0) go to :meth:`correct_anonymous`.
        """
        self.check_clock(t)
        measurements = self.hood.admit_measurements(measurements, self.mixtures, self.t or t)
        good = []
        for m in measurements:
            if not _plausible_measurement(m):
                self.rejected["measurement_invalid"] += 1
                continue
            if m.target_id == self.id:
                self.rejected["measurement_self"] += 1
                continue
            good.append(m)
        p = self.params
        lag = 0.0 if self.t is None else self.t - t
        if lag > 1e-9:  # out of sequence: applied at the fuser's time (see _late_model)
            if lag > p.max_list_age or any(m.target_id == 0 for m in good):
                self.rejected["measurement_stale"] += len(good)
                return False
            self.rejected["measurement_late"] += len(good)  # counted, not refused
        elif not self.advance(t):
            self.rejected["measurement_stale"] += len(good)
            return False
        else:
            lag = 0.0
        anon = [m for m in good if m.target_id == 0]
        known = [m for m in good if m.target_id != 0]
        if self.relay is not None:
            for m in known:
                self.relay.own_sighting(t, m.target_id, m.z, m.R, m.R_correlated)
        by_target: dict[int, list[Measurement]] = {}
        for m in known:
            by_target.setdefault(m.target_id, []).append(m)
        gate = p.gate(3)
        birth_gate = p.gate_birth(3)
        t_now = self.t if self.t is not None else t
        for target, ms in by_target.items():
            if not self._admit(target):
                continue
            self._team_add(target)
            mix = self.mixtures.get(target, [])
            scan = self._scans.get(target)
            if scan is None or scan.t != t:  # a new scan of this target
                scan = _Scan(t, max((tr.w for tr in mix), default=1.0))
                self._scans[target] = scan
            absorbed = [False] * len(ms)
            new: list[Track] = []
            for tr in mix:
                best = None
                H, shift, R_add = self._late_model(tr, lag)
                for k, m in enumerate(ms):
                    inn = innovation(tr.x, tr.P, m.z - shift, m.R + R_add, H)
                    if inn.d2 < birth_gate:
                        absorbed[k] = True  # plausibly from this track: no birth
                    if inn.d2 < gate and (best is None or inn.d2 < best[1].d2):
                        best = (k, inn)
                if best is None:
                    if id(tr) not in scan.detected:  # detected earlier in this scan: no miss
                        tr.w *= 1.0 - p.p_d * p.p_g  # eq. (5.6)
                    continue
                k, inn = best
                m = ms[k]
                tr.x, tr.P = self._position_update(
                    t_now,
                    tr.x,
                    tr.P,
                    m.z - shift,
                    m.R + R_add,
                    self._velocity_known(tr, t_now),
                    H if lag > 0.0 else None,
                )
                tr.w *= p.p_d * math.exp(inn.log_likelihood) / p.clutter_density  # eq. (5.7)
                tr.confirmed = tr.confirmed or id(tr) not in scan.born  # seen in a 2nd scan
                tr.last_update = t_now
                scan.detected.add(id(tr))
            for k, m in enumerate(ms):
                if not absorbed[k]:
                    # a late fix is where the robot was lag seconds ago: its unknown
                    # velocity (birth variance) spreads it over lag·σ_v now
                    R_b = m.R + p.birth_speed_var * lag**2 * np.eye(3)
                    born = self._birth(target, m.z, R_b, scan.w_max / scan.scale)
                    scan.born.add(id(born))
                    new.append(born)
            total = sum(tr.w for tr in mix + new)
            self.mixtures[target] = prune(mix + new, p.p_k, p.merge_distance2, p.max_components)
            if total > 0.0 and math.isfinite(total):
                scan.scale *= total  # prune normalised by it: later fixes of the scan see it
            kept = {id(tr) for tr in self.mixtures[target]}
            scan.detected &= kept
            scan.born &= kept
        for m in known:
            if m.target_id in self.shared.peers:
                self.shared.sighting(self.nav, m.target_id, m.z, m.R, t_now)
        if anon:
            self.correct_anonymous(t, anon)
        else:
            self._update_locks()
        return True

    def _late_model(self, tr: Track, lag: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(H, shift, R_add) of a position fix taken ``lag`` seconds before the fuser's time.

        Out-of-sequence update (Bar-Shalom 2002, algorithm B1; our addition: the thesis
        processes inputs in arrival order): the fix observes the track's state at
        t − lag, x_d ≈ x̂_d + Φ (x − x̂) + w (:func:`~relloc_fuser.core.models.retrodiction`),
        so z = H_p x_d + v is, against the current state, a linear measurement with
        H = H_p Φ, z − shift with shift = H_p x̂_d − H x̂, and noise R + H_p Q_d H_pᵀ.
        Before this the node applied fixes up to ``reorder_tolerance`` (0.2 s) late at
        the fuser's time as if current: 8–16 cm of target motion against a σ of 1–2 cm
        (``late_clamped``, 11–24 per robot in a loaded 20 s demo). ``lag`` 0: the plain
        H_p, no shift, no added noise.
        """
        H_p = models.H_POSITION
        if lag <= 0.0:
            return H_p, np.zeros(3), np.zeros((3, 3))
        x_d, Phi, Q_d = models.retrodiction(tr.x, self.u, self._Q(), lag, self.params.max_dt)
        H = H_p @ Phi
        return H, H_p @ x_d - H @ tr.x, H_p @ Q_d @ H_p.T

    def _velocity_known(self, tr: Track, t: float) -> bool:
        """Has tr's robot told its own velocity within ``velocity_info_age``?"""
        return t - tr.velocity_stamp <= self.params.velocity_info_age

    def _position_update(
        self,
        t: float,
        x: FloatArray,
        P: FloatArray,
        z: FloatArray,
        R: FloatArray,
        velocity_known: bool = False,
        H: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Local position correction of one track: EKF (eq. 5.4) or the IEKF of §4.3.2.

        ``H``: the measurement matrix when it is not H_p = [I_3 0] (an out-of-sequence
        fix, :meth:`_late_model`); such a fix takes the EKF form.

        Heading and body velocity as consider states (our correction to eq. 5.4,
        ``consider_heading``): the track's velocity is in the tracked robot's body
        frame (eq. 5.5), so position fixes observe R(θ)·v^i but neither θ nor v^i
        alone. A plain EKF linearised at (θ̂, v̂^i) nevertheless reads heading
        information into that unobservable direction (P_θθ fell from 3.3 to
        0.16 rad² on fixes alone in ``test_fuser_heading_consider``), and learns a
        body velocity in the frame of a random heading, which the robot's own
        velocity (navigation fusion, eq. 5.8) then no longer gates with. So while
        the robot has not told its own velocity within ``velocity_info_age`` and
        P_θθ ≥ ``heading_init_var``, the correction updates the position rows only
        (Schmidt update: K rows of θ, v^i, ω^i zeroed, Joseph form, cross-covariances
        kept). Once v^i is known, R(θ)·v^i does observe θ and the plain correction
        applies; the non-holonomic prior, when on, also makes θ observable from
        motion and disables this.
        """
        p = self.params
        if p.local_update == "iekf" and H is None:
            from relloc_filters.core.relpose.iekf import Iekf25

            f = Iekf25(t, x, P)
            f.update_position(t, z, R)
            x, P = f.state(), f.covariance()
        else:
            consider: tuple[int, ...] = ()
            if (
                p.consider_heading
                and not velocity_known
                and p.nonholonomic_var <= 0.0
                and P[THETA, THETA] >= p.heading_init_var
            ):
                consider = (THETA, 4, 5, 6, 7)
            H = models.H_POSITION if H is None else H
            x, P = kalman_update(x, P, z, R, H, consider=consider)
        if self.params.nonholonomic_var > 0.0:
            H = np.zeros((2, 8))
            H[0, 5] = H[1, 6] = 1.0
            x, P = kalman_update(x, P, np.zeros(2), self.params.nonholonomic_var * np.eye(2), H)
        return x, P

    def correct_anonymous(
        self, t: float, measurements: list[Measurement], robots: tuple[int, ...] | None = None
    ) -> bool:
        """Multi-hypothesis track management of §6.2.2.1 (rules 1-6) for one scan.

        For every robot i and component m of Gm^{l,i} (heaviest first):

        1. no in-gate measurement: w ← w(1 − P_D P_G);
        2. one: EKF update with it, w ← w P_D N/λ; the measurement is flagged;
        3. several: the nearest updates the component, every other in-gate
           measurement branches a new component updated with it;
        4. several: a "false alarm" branch keeps the prior with w(1 − P_D P_G);
        5. measurements used by a component of robot i are not offered to the
           other components of i;
        6. a measurement in no gate starts one track for every team member.

        The hypothesis count is bounded by pruning (P_K, merging) and
        ``max_hypotheses`` components per robot.

        ``robots`` restricts the association to these robots (e.g. the
        candidates of one identified range among anonymous bearings, §6.3.2
        simulation 2): only their mixtures are gated and rule 6 starts tracks
        for them only. None means every robot of the team.
        """
        self.check_clock(t)
        valid = [m for m in measurements if _plausible_measurement(m)]
        self.rejected["measurement_invalid"] += len(measurements) - len(valid)
        measurements = valid
        if not self.advance(t):
            self.rejected["measurement_stale"] += len(measurements)
            return False
        p = self.params
        gate = p.gate(3)
        used_any = [False] * len(measurements)
        candidates = set(self.team) if robots is None else set(robots)
        for rid in list(self.mixtures):
            if rid not in candidates:
                continue
            mix = sorted(self.mixtures[rid], key=lambda tr: -tr.w)
            claimed: set[int] = set()
            out: list[Track] = []
            for tr in mix:
                ins = []
                for k, m in enumerate(measurements):
                    if k in claimed:
                        continue
                    inn = innovation(tr.x, tr.P, m.z, m.R, models.H_POSITION)
                    if inn.d2 < gate:
                        ins.append((inn.d2, k, inn))
                if not ins:
                    tr.w *= 1.0 - p.p_d * p.p_g  # rule 1
                    out.append(tr)
                    continue
                ins.sort(key=lambda a: a[0])
                prior = tr.copy()
                for n, (_, k, inn) in enumerate(ins):
                    m = measurements[k]
                    br = tr if n == 0 else prior.copy()
                    br.x, br.P = self._position_update(
                        t, prior.x, prior.P, m.z, m.R, self._velocity_known(prior, t)
                    )
                    br.w = prior.w * p.p_d * math.exp(inn.log_likelihood) / p.clutter_density
                    br.confirmed = prior.confirmed or t > prior.last_update
                    br.last_update = t
                    out.append(br)  # rules 2 and 3
                    claimed.add(k)  # rule 5
                    used_any[k] = True
                if len(ins) > 1:
                    fa = prior.copy()
                    fa.w = prior.w * (1.0 - p.p_d * p.p_g)  # rule 4
                    out.append(fa)
            self.mixtures[rid] = prune(
                out, p.p_k, p.merge_distance2, min(p.max_components, p.max_hypotheses)
            )
        for k, m in enumerate(measurements):
            if used_any[k]:
                continue
            for rid in sorted(candidates - {self.id}):  # rule 6
                if not self._admit(rid):
                    continue
                mix = self.mixtures.get(rid, [])
                w_max = max((tr.w for tr in mix), default=1.0)
                mix = [*mix, self._birth(rid, m.z, m.R, w_max)]
                self.mixtures[rid] = prune(
                    mix, p.p_k, p.merge_distance2, min(p.max_components, p.max_hypotheses)
                )
        self._update_locks()
        return True

    # ------------------------------------------------------------------
    # communication
    # ------------------------------------------------------------------

    def track_list(self, t: float | None = None, increments: bool = True) -> TrackList:
        """The list F^l broadcasts (its tracks x^{l,j} and x^{l,l*}) at t (default: now).

        ``fusion="relay"``: with ``increments`` the list also carries the queued
        increments (library exchange); a sender whose lists cannot carry them
        (relloc_msgs/TrackList: fuser_node sends them in RelayIncrements) passes False.

        Only confirmed components are sent (:meth:`estimates`): a tentative one, born
        from a single fix that may be clutter, gave a receiver's registration
        (Algorithm 1) its "track of me" and with it a relative heading 170° off with
        a 7° σ for a few tenths of a second (default demo, fuser 2→1 ANEES 23).
        """
        if t is not None:
            self.advance(t)
        self.sequence += 1
        thr = self.params.heading_init_var
        data = [TrackData.from_track(self.nav, thr)]
        for rid in sorted(self.mixtures):
            for tr in self.mixtures[rid]:
                if tr.confirmed:
                    data.append(TrackData.from_track(tr, thr))
        lst = TrackList(
            self.id, self.sequence, float(self.t or 0.0), tuple(data), self.shared.frame
        )
        if self.relay is not None and increments:
            lst = dataclasses.replace(
                lst, increments=self.relay.take_outgoing(self._relay_wanted), peers=self._peers()
            )
        return strip_navigation(lst) if self.await_navigation_pose else lst

    def _predict_comm(self, lst: TrackList, dt: float) -> tuple[Track | None, list[Track]]:
        """Communicated tracks as local copies, predicted by dt [s] with the sender's velocity.

        dt < 0 (a list stamped after the receiver's time): predicted back
        (:func:`~relloc_fuser.core.models.retrodict`). At most 100 steps (dt
        is bounded by ``max_list_age`` and the intake's future bound).
        """
        nav_d = lst.navigation_track()
        nav = nav_d.to_track() if nav_d is not None else None
        u_i = nav.x[4:8].copy() if nav is not None else np.zeros(4)
        P_u = nav.P[4:8, 4:8] if nav is not None else np.diag([1.0, 1.0, 1.0, 0.25])
        tracks = [d.to_track() for d in lst.robot_tracks()]
        if dt != 0.0:
            Q = models.noise_psd(
                np.diag(P_u) * self._odom_period, self.params.accel_psd, self.params.turn_accel_psd
            )
            Qn = models.noise_psd(np.zeros(4), self.params.accel_psd, self.params.turn_accel_psd)
            step = models.predict if dt > 0.0 else models.retrodict
            steps = min(max(1, math.ceil(abs(dt) / self.params.max_dt)), 100)
            h = abs(dt) / steps
            for _ in range(steps):
                for tr in tracks:
                    tr.x, tr.P = step(tr.x, tr.P, u_i, Q, h)
                if nav is not None:
                    nav.x, nav.P = step(nav.x, nav.P, np.zeros(4), Qn, h)
        return nav, tracks

    def fuse(self, lst: TrackList) -> FuseReport:
        """Incorporate a communicated track list (§5.3.5-5.3.6, §6.2).

        Rejects (and counts by reason) own lists, malformed lists, replays or
        reordered lists (sequence not above the last one of that sender), and
        lists older than ``max_list_age``. The accepted list is predicted to the
        fuser's time with the sender's velocity, globally registered if the
        sender's track is missing or a component of it is not heading-initialized
        (Algorithm 1; initialized with hysteresis, see :meth:`_registered`),
        then fused: navigation, mutual and indirect frame fusion (eq. 5.8) with
        CI (eq. 5.10) or SD (eq. 5.9), and finally the navigation frame
        register (Algorithm 2).
        """
        p = self.params
        if lst.sender_id == self.id:
            return FuseReport(False, "own")
        admitted = self.hood.admit_list(lst, self.mixtures, self.t or lst.stamp)
        if admitted is None:  # sender outside the neighbourhood (counted in hood.skipped)
            return FuseReport(False, "outside_neighbourhood")
        lst = admitted
        reason = lst.validate()
        if reason is not None:
            self.rejected[reason] += 1
            return FuseReport(False, reason)
        lst = self._limit_new_robots(lst)
        last = self.last_sequence.get(lst.sender_id)
        if last is not None and lst.sequence <= last:
            # a lower sequence with a newer stamp is a restarted peer, not a replay
            if lst.stamp <= self.last_stamp.get(lst.sender_id, -math.inf):
                self.rejected["out_of_order"] += 1
                return FuseReport(False, "out_of_order")
            self.rejected["peer_restarted"] += 1
        if self.t is None:
            # no own input yet: a list must not start the receiver's clock (issue 20)
            self.rejected["no_local_time"] += 1
            return FuseReport(False, "no_local_time")
        # a list stamped after the own latest input is predicted back (age < 0),
        # never allowed to move the receiver's clock (DESIGN §6 "Time")
        age = self.t - lst.stamp
        if age > p.max_list_age:
            self.rejected["stale"] += 1
            return FuseReport(False, "stale")
        if -age > p.max_list_age:
            # the receiver's own inputs stopped well before the list: too far to predict back
            self.rejected["ahead"] += 1
            return FuseReport(False, "ahead")
        i = lst.sender_id
        nav_i, comm = self._predict_comm(lst, age)
        if p.consistency_check and nav_i is not None and not self._velocity_consistent(i, nav_i):
            self.rejected["inconsistent_velocity"] += 1
            return FuseReport(False, "inconsistent_velocity")
        if p.consistency_check:
            refusal = self._peer_gatekeeper(i, comm)
            if refusal is not None:
                self.rejected[refusal] += 1
                return FuseReport(False, refusal)
        # replay state only for lists that pass (issue 20: a lie must not block the truth)
        self.last_sequence[lst.sender_id] = lst.sequence
        self.last_stamp[lst.sender_id] = lst.stamp
        self.last_exchange[lst.sender_id] = self.t
        for rid in (i, *(d.robot_id for d in lst.tracks if d.robot_id != self.id)):
            self._team_add(rid)
        rep = FuseReport(True)
        if self.relay is not None:
            self._relay_receive(i, lst.increments, lst.peers)
        trust = p.trust_heading_var

        # -- global registration, Algorithm 1 ---------------------------------
        self._update_locks()
        mix_i = self.mixtures.get(i, [])
        adjusted: set[int] = set()  # communicated tracks whose heading registration set
        if not mix_i or any(not self._registered(tr) for tr in mix_i):
            rep.registered = self._register(i, comm, nav_i, rep, adjusted)

        # -- fusion, eq. (5.8)-(5.10) ---------------------------------------------
        if nav_i is not None and i in self.mixtures:
            em = navigation_fusion(nav_i.x, nav_i.P, i)
            self._fuse_equivalent(em, rep, birth=self._heading_from_motion(i, em))
        for k, c in enumerate(comm):
            if c.robot_id == self.id:
                if not (c.heading_initialized(trust) or k in adjusted):
                    continue  # the position of ⊖x^{i,l} hinges on an unknown heading
                em = mutual_fusion(c.x, c.P, i, c.w)
                birth = None
                if c.heading_initialized(trust) and nav_i is not None:
                    x = np.concatenate([em.z, nav_i.x[4:8]])
                    P = np.zeros((8, 8))
                    P[:4, :4] = em.R
                    P[4:, 4:] = nav_i.P[4:8, 4:8]
                    birth = (x, P)
                self._fuse_equivalent(em, rep, birth=birth)
        for k, c in enumerate(comm):
            if c.robot_id == self.id or c.robot_id == i:
                continue
            trusted = c.heading_initialized(trust) or k in adjusted
            for tr in list(self.mixtures.get(i, [])):
                if not self._registered(tr) or tr.w < 0.05:  # hysteresis, as Algorithm 1
                    continue
                em = indirect_fusion(
                    tr.x, tr.P, c.x, c.P, c.robot_id, i, tr.w, c.w, position_only=not trusted
                )
                birth = None
                if trusted and em.z_full is not None and em.R_full is not None:
                    birth = (em.z_full, em.R_full)
                self._fuse_equivalent(em, rep, birth=birth)
                if trusted and em.z_full is not None and em.R_full is not None:
                    # j's own velocity as i knows it (our addition, see equivalent.py)
                    H = models.H_VELOCITY
                    emv = EquivalentMeasurement(
                        INDIRECT_VELOCITY,
                        c.robot_id,
                        H @ em.z_full,
                        H @ em.R_full @ H.T,
                        H,
                        None,
                        1.0,
                        i,
                    )
                    self._fuse_equivalent(emv, rep, birth=None)
        self._shared_frame_intake(i, lst.navigation_frame, nav_i)
        if self.use_nav_register and nav_i is not None:
            self._nav_register(i, nav_i, rep)
        for rid in list(self.mixtures):
            self.mixtures[rid] = prune(
                self.mixtures[rid], p.p_k, p.merge_distance2, p.max_components
            )
        self._update_locks()
        if self.relay is not None:
            self._relay_enter()
        return rep

    # ------------------------------------------------------------------
    # measurement relay (fusion="relay", core.relay; issue 16)
    # ------------------------------------------------------------------

    def increment_packet(self) -> IncrementPacket | None:
        """The increments queued since the last list or packet (``fusion="relay"``), or None."""
        if self.relay is None or self.t is None:
            return None
        incs = self.relay.take_outgoing(self._relay_wanted)
        return IncrementPacket(self.id, float(self.t), incs, self._peers())

    def receive_increments(self, pkt: IncrementPacket) -> int:
        """Log a peer's increment packet; returns the increments newly logged.

        Only from senders whose track lists this fuser accepts (not
        quarantined, inside the neighbourhood); duplicates are dropped by
        (origin, sequence) in :meth:`RelayFilter.add`.
        """
        if self.relay is None or self.t is None or pkt.sender_id == self.id:
            return 0
        i = pkt.sender_id
        if self.quarantined_until.get(i, -math.inf) > self.t or not self._admit(i):
            self.rejected["increments_refused"] += 1
            return 0
        self._heard_increments[i] = self.t
        self.relay.counters["increment_duplicate"] += pkt.duplicates
        n0 = self.relay.counters["increment_fused"]
        self._relay_receive(i, pkt.increments, pkt.peers)
        self._relay_enter()
        return self.relay.counters["increment_fused"] - n0

    def increment_known(self, origin: int, sequence: int) -> bool:
        """(origin, sequence) already logged by the relay filter (a duplicate)."""
        return self.relay is not None and (origin, sequence) in self.relay.seen

    def _heard(self) -> set[int]:
        """Senders heard directly within 3 s: an accepted list or an admitted increment
        packet. The packets count: they come at ``relay_rate`` while lists are throttled
        and refused for reasons that say nothing about the link (registration, a stale
        list on a loaded node), and a peer that hears j only through lists was told by
        its neighbours to relay j's increments back to everyone who already has them
        (DDS bench, 5 robots all in range: 4815 of 14264 received increments new)."""
        now = float(self.t or 0.0)
        out = {r for r, s in self.last_exchange.items() if now - s <= 3.0}
        out.update(r for r, s in self._heard_increments.items() if now - s <= 3.0)
        return out

    def _peers(self) -> tuple[int, ...]:
        return tuple(sorted(self._heard()))

    def _relay_receive(
        self, sender: int, increments: tuple[Increment, ...], peers: tuple[int, ...]
    ) -> None:
        """Log the increments of an accepted list or packet; keep them for relaying.

        Which are relayed is decided when the next packet or list is built
        (:meth:`_relay_wanted`).
        """
        assert self.relay is not None and self.t is not None
        self._peers_of[sender] = frozenset(int(p) for p in peers[:256])
        for inc in increments[:20000]:
            if not isinstance(inc, Increment):
                self.rejected["increment_invalid"] += 1
                continue
            self.relay.add(inc, relay=True)

    def _relay_wanted(self, origin: int) -> bool:
        """Relay origin j's increments iff a peer p heard within 3 s (p ≠ j) does not list
        j among the peers it hears itself: two-hop (and, by repetition, multi-hop)
        delivery without flooding a fully connected team."""
        return any(
            p != origin and p in self._peers_of and origin not in self._peers_of[p]
            for p in self._heard()
        )

    def _relay_enter(self) -> None:
        """Robots the relay filter can take over: CI estimate heading-initialised (first
        :data:`RELAY_ENTRY_SETTLE` s ago or more), converged, odometry and identified
        sightings relayed."""
        assert self.relay is not None and self.t is not None
        inside = set(self.relay.robots)
        thr = self.params.heading_init_var
        blocks = {}
        for rid, mix in self.mixtures.items():
            if (
                rid in inside
                or not mix
                or not self.relay.has_odometry(rid, self.t)
                or not self.relay.has_sightings(rid, self.t)
            ):
                continue
            b = max(mix, key=lambda tr: tr.w)
            if not b.heading_initialized(thr):
                continue
            first = self._relay_fit_since.setdefault(rid, self.t)
            if (
                self.t - first >= RELAY_ENTRY_SETTLE
                and b.w >= 0.9 * sum(tr.w for tr in mix)
                and float(np.trace(b.P[:3, :3])) < 0.1
            ):
                blocks[rid] = (b.x[:4].copy(), b.P[:4, :4].copy())
        self.relay.enter(self.t, blocks)

    # ------------------------------------------------------------------
    # peer consistency check (issue 8 item 2; our addition to the thesis)
    # ------------------------------------------------------------------

    def _peer_verdict(self, i: int, comm: list[Track]) -> str:
        """Does peer i's list agree with the converged local estimates? "pass"/"fail"/"unknown".

        For every robot r in i's list, its heaviest communicated component is
        turned into the equivalent measurement the fusion would use (mutual
        ⊖x^{i,l} for r = l, indirect x^{l,i} ⊕ x^{i,r} otherwise, eq. 5.8) and
        tested against the heaviest local component of its target with the
        χ²_4 gate at ``consistency_p`` (pose rows, innovation covariance
        P_local + R_eq; CI-fused estimates are correlated with the peer's, so
        the test is conservative). Only pairs where every track involved is
        heading-initialized (local ones at ``heading_init_var``, communicated
        ones at ``trust_heading_var``) are tested: an unconverged local heading
        is the local filter's fault, not the peer's; so are local tracks
        younger than ``consistency_warmup`` (initial hypotheses). Exception: the mutual
        track is tested on its position rows (χ²_3) when the local heading of
        i is unconverged, because that heading is learnt mostly from i's own
        lists (refusing them lets it diverge) while the local position of i
        comes from the own sensor. "fail": more than half of
        the tested pairs out of gate; "pass": none; "unknown": nothing
        testable or a minority out of gate.
        """
        p = self.params
        thr, trust = p.heading_init_var, p.trust_heading_var
        t = self.t if self.t is not None else 0.0
        for r in list(self._tracked_since):
            if r not in self.mixtures:
                del self._tracked_since[r]
        for r in self.mixtures:
            self._tracked_since.setdefault(r, t)
        best = {
            r: max(mix, key=lambda tr: tr.w)
            for r, mix in self.mixtures.items()
            if mix and t - self._tracked_since[r] >= p.consistency_warmup
        }
        b_i = best.get(i)
        if b_i is None:
            return "unknown"
        heaviest: dict[int, Track] = {}
        for c in comm:
            if c.robot_id not in heaviest or c.w > heaviest[c.robot_id].w:
                heaviest[c.robot_id] = c
        tested = failed = 0
        for r, c in heaviest.items():
            if r == i or not c.heading_initialized(trust):
                continue
            if r == self.id:
                em = mutual_fusion(c.x, c.P, i, c.w)
                local = b_i
                if not b_i.heading_initialized(thr):
                    # i's heading in {L} comes mostly from i's own lists: test positions only
                    em = EquivalentMeasurement(
                        em.kind, i, em.z[:3], em.R[:3, :3], em.H[:3], None, em.source_weight, i
                    )
            else:
                b_r = best.get(r)
                if b_r is None or not (
                    b_r.heading_initialized(thr) and b_i.heading_initialized(thr)
                ):
                    continue
                em = indirect_fusion(b_i.x, b_i.P, c.x, c.P, r, i, b_i.w, c.w)
                local = b_r
            try:
                inn = innovation(local.x, local.P, em.z, em.R, em.H, em.angle_index)
            except np.linalg.LinAlgError:
                continue
            tested += 1
            failed += int(not inn.d2 < p.gate_consistency(len(em.z)))
        if tested == 0:
            return "unknown"
        if 2 * failed > tested:
            return "fail"
        return "pass" if failed == 0 else "unknown"

    def _peer_gatekeeper(self, i: int, comm: list[Track]) -> str | None:
        """Quarantine rule; None to fuse i's list, else the reason it is not fused.

        * A failing list (:meth:`_peer_verdict`) is not fused
          (``inconsistent``); ``quarantine_after`` failures in a row (lists
          of unknown verdict in between do not break the run, agreeing ones
          do) quarantine the peer for ``quarantine_time`` seconds: none of
          its lists is fused (``quarantined``), whatever their verdict.
        * Blame: if another peer's list also failed within ``blame_window``
          seconds, the disagreement is more likely the local estimate's (two
          peers lying together is the less likely explanation): the failure
          is counted as ``consistency_local_suspect``, not held against i,
          and the list is fused (it may be what repairs the local estimate).
        * Release: when the time is up, or earlier after ``release_after``
          agreeing lists in a row (a peer that recovered from its own fault
          is useful again at once; the timer releases a peer whose lists can
          no longer be tested, e.g. while the local tracks re-converge).
        """
        p = self.params
        t = self.t if self.t is not None else 0.0
        verdict = self._peer_verdict(i, comm)
        self.verdicts[verdict] += 1
        if verdict == "fail":
            blame_local = any(
                j != i and t - tf <= p.blame_window for j, tf in self._last_fail.items()
            )
            self._last_fail[i] = t
            if blame_local and i not in self.quarantined_until:
                self.rejected["consistency_local_suspect"] += 1
                verdict = "unknown"
        if verdict == "pass":
            self._fail_streak[i] = 0
            self._pass_streak[i] += 1
        elif verdict == "fail":
            self._pass_streak[i] = 0
            self._fail_streak[i] += 1
        until = self.quarantined_until.get(i)
        if until is not None:
            if t >= until or self._pass_streak[i] >= p.release_after:
                del self.quarantined_until[i]
                self._fail_streak[i] = 0
                self.rejected["quarantine_released"] += 1
            else:
                return "quarantined"
        if verdict != "fail":
            return None
        if self._fail_streak[i] >= p.quarantine_after:
            self.quarantined_until[i] = t + p.quarantine_time
            self.quarantines[i] += 1
            self._pass_streak[i] = 0
        return "inconsistent"

    # ------------------------------------------------------------------
    # bounds on id-keyed state and on insiders (issue 20; our addition)
    # ------------------------------------------------------------------

    def _admit(self, rid: int) -> bool:
        """May robot ``rid`` have a mixture? At most ``max_robots`` (see :class:`FuserParams`).

        A new id beyond the cap evicts the mixture updated least recently if that
        one is older than ``velocity_info_age`` (``robot_evicted``), else it is
        refused (``robot_cap``): a flood of made-up target ids cannot displace
        the robots being tracked, and memory and per-input cost stay bounded.
        """
        if rid in self.mixtures or len(self.mixtures) < self.params.max_robots:
            return True

        def last(r: int) -> float:
            return max((tr.last_update for tr in self.mixtures[r]), default=-math.inf)

        victim = min(self.mixtures, key=last)
        if (self.t or 0.0) - last(victim) > self.params.velocity_info_age:
            del self.mixtures[victim]
            self.register.pop(victim, None)
            self.rejected["robot_evicted"] += 1
            return True
        self.rejected["robot_cap"] += 1
        return False

    def _team_add(self, rid: int) -> None:
        """Add ``rid`` to the team (rule 6 births for every member), at most ``max_robots``.

        Beyond the cap, the member heard least recently that has no mixture
        makes room; if every member has one, ``rid`` is not added (``team_cap``).
        The same pass bounds the per-peer tables of the exchange.
        """
        now = self.t or 0.0
        self._team_seen[rid] = now
        if rid in self.team or rid == self.id:
            return
        if len(self.team) >= self.params.max_robots:
            spare = [r for r in self.team if r not in self.mixtures]
            if not spare:
                self.rejected["team_cap"] += 1
                self._team_seen.pop(rid, None)
                return
            old = min(spare, key=lambda r: self._team_seen.get(r, -math.inf))
            self.team.discard(old)
            self._team_seen.pop(old, None)
        self.team.add(rid)
        self._prune_peer_tables()

    def _prune_peer_tables(self) -> None:
        """Keep the per-sender tables at most 2 × ``max_robots`` entries (oldest dropped)."""
        cap = 2 * self.params.max_robots
        if len(self.last_exchange) <= cap and len(self._team_seen) <= cap:
            return
        keep = set(self.mixtures) | self.team
        for table in (
            self.last_exchange, self.last_sequence, self.last_stamp, self._last_fail,
            self._team_seen, self._heard_increments,
        ):  # fmt: skip
            for r in [r for r in table if r not in keep]:
                del table[r]
        for counter in (self._fail_streak, self._pass_streak):
            for r in [r for r in counter if r not in keep]:
                del counter[r]

    def _limit_new_robots(self, lst: TrackList) -> TrackList:
        """Drop the tracks of robots beyond the first ``max_new_robots`` this list introduces.

        An insider with the team key could plant hundreds of phantom robots in
        one list (issue 20: 500 accepted at once). Ids the receiver does not
        track yet are admitted at most ``max_new_robots`` per list (lowest ids
        first, ``new_robots_deferred`` counts the tracks held back): a genuine
        list of a large team still introduces everyone within a few lists.
        """
        known = set(self.mixtures) | {self.id, lst.sender_id}
        new = sorted({d.robot_id for d in lst.tracks} - known)
        if len(new) <= self.params.max_new_robots:
            return lst
        allowed = known | set(new[: self.params.max_new_robots])
        kept = tuple(d for d in lst.tracks if d.robot_id in allowed)
        self.rejected["new_robots_deferred"] += len(lst.tracks) - len(kept)
        return dataclasses.replace(lst, tracks=kept)

    def _velocity_consistent(self, i: int, nav_i: Track) -> bool:
        """Does the speed i reports for itself agree with the local track of i? (issue 20)

        The horizontal speed |v^i_xy| of i's navigation track (its own odometry,
        navigation fusion eq. 5.8) is compared with that of the heaviest local
        component of Gm^{l,i}: speed does not depend on the unknown heading, and
        the local track observes it from the own position fixes (ṗ = R_θ v^i − …).
        Tested only when that component is older than ``consistency_warmup`` and
        its speed σ is below 0.5 m/s; a difference above ``max_nav_speed_gap``
        plus 4 σ (both) fails. What it cannot catch: a lie the local track has
        already absorbed (a member that lies consistently from the start).
        """
        mix = self.mixtures.get(i)
        since = self._tracked_since.get(i)
        t = self.t or 0.0
        if not mix or since is None or t - since < self.params.consistency_warmup:
            return True
        best = max(mix, key=lambda tr: tr.w)

        def speed(x: FloatArray, P: FloatArray) -> tuple[float, float]:
            v = x[4:6]
            s = float(np.hypot(v[0], v[1]))
            u = v / s if s > 1e-9 else np.array([1.0, 0.0])
            return s, float(u @ P[4:6, 4:6] @ u)

        s_l, var_l = speed(best.x, best.P)
        if var_l > 0.25:
            return True
        s_i, var_i = speed(nav_i.x, nav_i.P)
        return abs(s_l - s_i) <= self.params.max_nav_speed_gap + 4.0 * math.sqrt(var_l + var_i)

    def quarantined_peers(self) -> list[int]:
        """Peers whose lists are currently not fused (peer consistency check)."""
        t = self.t if self.t is not None else 0.0
        return sorted(i for i, until in self.quarantined_until.items() if t < until)

    def _heading_from_motion(
        self, i: int, em: EquivalentMeasurement
    ) -> tuple[FloatArray, FloatArray] | None:
        """A re-headed hypothesis of robot i for when its own velocity fails every gate.

        Our decision (the thesis leaves this case to gating): a local track
        observes i's motion direction in {L}, R_θ v (that is what position
        tracking sees), but with an unobservable or wrong-branch heading its
        (θ, v) split can be off by any angle (e.g. π). When the navigation
        frame fusion (i's odometry v^i) is out of gate for every component, a
        new component keeps the observed direction and solves the heading:
        θ' = atan2(R_θ v) − atan2(v^i) (horizontal parts), v := v^i, with
        heading variance (σ²_v,track + σ²_v,odom)/|v|² (at least
        4 × ``heading_init_var``, so registration and fusion still refine
        it). None when either speed is below 0.05 m/s (direction undefined).
        """
        mix = self.mixtures.get(i, [])
        if not mix:
            return None
        best = max(mix, key=lambda tr: tr.w)
        v_l = (rot_z(best.x[THETA]) @ best.x[4:7])[:2]
        v_i = em.z[:2]
        s_l, s_i = float(np.linalg.norm(v_l)), float(np.linalg.norm(v_i))
        if min(s_l, s_i) < 0.05:
            return None
        x = best.x.copy()
        x[THETA] = wrap_angle(math.atan2(v_l[1], v_l[0]) - math.atan2(v_i[1], v_i[0]))
        x[4:8] = em.z
        P = best.P.copy()
        var_v = float(np.trace(best.P[4:6, 4:6]) + np.trace(em.R[:2, :2]))
        P[THETA, :] = 0.0
        P[:, THETA] = 0.0
        P[THETA, THETA] = max(var_v / s_i**2, 4.0 * self.params.heading_init_var)
        P[4:8, :] = 0.0
        P[:, 4:8] = 0.0
        P[4:8, 4:8] = em.R
        return x, P

    def _register(
        self, i: int, comm: list[Track], nav_i: Track | None, rep: FuseReport, adjusted: set[int]
    ) -> bool:
        """Global track registration (Algorithm 1, §5.3.5) of the local set and i's set.

        On success: creates the track of i if missing (pose x̃^{l,i}, velocity from
        i's navigation track); sets the heading mean of every local track of an
        inlier robot r that is not initialized (:meth:`_registered`, with
        hysteresis) to that of x̃ ⊕ x^{i,r}, and the
        heading mean of every non-initialized communicated track x^{i,r} to
        that of ⊖x̃ ⊕ x^{l,r} (for r = l: −θ̃), each only from a side whose
        heading is known (the thesis does not say; a random birth heading
        carries nothing to copy). Only means change, as the
        thesis says; the covariances stay large, and the fusion that follows
        turns the now well-linearised equivalent measurements into heading
        information. Returns True on success.
        """
        p = self.params
        local_tracks: list[Track] = [tr for mix in self.mixtures.values() for tr in mix]
        local = [RegPoint(self.id, np.zeros(3), _ORIGIN_COV, -1)] + [
            RegPoint(tr.robot_id, tr.x[:3], tr.P[:3, :3], k) for k, tr in enumerate(local_tracks)
        ]
        remote = [RegPoint(i, np.zeros(3), _ORIGIN_COV, -1)] + [
            RegPoint(c.robot_id, c.x[:3], c.P[:3, :3], k) for k, c in enumerate(comm)
        ]
        sols = ransac_register(
            local, remote, self.rng, p.ransac_iterations, p.ransac_distance_tol, p.min_inliers
        )
        if not sols:
            return False
        s = sols[0]
        g = s.pose
        thr = p.heading_init_var
        if i not in self.mixtures and self._admit(i):
            x = np.zeros(8)
            x[:4] = g
            P = np.zeros((8, 8))
            P[:4, :4] = s.P
            if nav_i is not None:
                x[4:] = nav_i.x[4:8]
                P[4:, 4:] = nav_i.P[4:8, 4:8]
            else:
                P[4:, 4:] = np.diag([p.birth_speed_var] * 3 + [p.birth_turn_var])
            tr = Track(i, x, P, p.p_b)
            tr.last_update = self.t or 0.0
            if nav_i is not None:
                tr.velocity_stamp = tr.last_update
            self.mixtures[i] = [tr]
            rep.births += 1
        # a heading is copied across only from a side that knows it: a frame origin,
        # a registered local track, an initialized communicated one. Copying the
        # random birth heading of an uninitialized one (§5.3.1) over a half-converged
        # track set it 76-137° off, and the fusion that followed locked it there
        # (σ 0.3°): 7 of 30 seeds of the demo scenario, in-process, at t ≈ 1.6 s.
        for lk, ck in s.inliers:
            ltr = local_tracks[lk] if lk >= 0 else None
            c = comm[ck] if ck >= 0 else None
            local_known = ltr is None or self._registered(ltr)
            comm_known = c is None or c.heading_initialized(thr)
            if ltr is not None and not local_known and comm_known:
                g_c = np.zeros(4) if c is None else c.x[:4]
                ltr.x[THETA] = pose_compose(g, g_c)[3]
            if c is not None and not comm_known and local_known:
                g_l = np.zeros(4) if ltr is None else ltr.x[:4]
                c.x[THETA] = pose_compose(pose_inverse(g), g_l)[3]
                adjusted.add(ck)
        # uninitialized local tracks of i that were not inliers (other hypotheses)
        for tr in self.mixtures.get(i, []):
            if not self._registered(tr) and np.linalg.norm(tr.x[:3] - g[:3]) < 3.0 * (
                p.ransac_distance_tol + math.sqrt(np.trace(tr.P[:3, :3]))
            ):
                tr.x[THETA] = g[3]
        return True

    def _fuse_equivalent(
        self,
        em: EquivalentMeasurement,
        rep: FuseReport,
        birth: tuple[FloatArray, FloatArray] | None,
    ) -> None:
        """Gate, fuse (CI, ICI or SD) and weight-update one equivalent measurement (§5.3.6).

        The weight rules are those of the local correction with P_D = 1 (a
        communicated track is always "detected"): in-gate components get
        w ← w · w_src · N(z_eq; Hx, HPHᵀ + R_eq)/λ, out-of-gate ones
        w ← w(1 − P_G). If no component is in gate and ``birth`` is given
        (a communicated fully initialized track), a new component with that
        state and covariance starts with weight P_B · max w.
        """
        p = self.params
        target = em.target_id
        if target == self.id:
            return
        mix = self.mixtures.get(target, [])
        gate = p.gate(len(em.z))
        absorbed = False
        for tr in mix:
            try:
                inn = innovation(tr.x, tr.P, em.z, em.R, em.H, em.angle_index)
            except np.linalg.LinAlgError:
                continue
            if inn.d2 < p.gate_birth(len(em.z)):
                absorbed = True  # plausibly the same robot: no new component
            if inn.d2 >= gate:
                if em.kind != INDIRECT_VELOCITY:
                    tr.w *= 1.0 - p.p_g
                continue
            key = (em.source_id, em.kind)
            if p.fusion == "sd":
                prev = tr.common.get(key)
                zR: tuple[FloatArray, FloatArray] | None = (em.z, em.R)
                if prev is not None:
                    xc, Pc = prev
                    zR = sd_decorrelate(em.z, em.R, em.H @ xc, em.H @ Pc @ em.H.T, em.angle_index)
                # the new equivalent measurement is the common information from now on
                xc_new = tr.x.copy()
                Pc_new = tr.P.copy()
                idx = np.flatnonzero(em.H.any(axis=0))
                xc_new[idx] = em.z
                Pc_new[np.ix_(idx, idx)] = em.R
                tr.common[key] = (xc_new, Pc_new)
                if zR is not None:
                    tr.x, tr.P = kalman_update(tr.x, tr.P, zR[0], zR[1], em.H, em.angle_index)
            elif not em.H[:, :4].any() and (
                p.ci_partial
                or (p.ci_partial_handover and not self._velocity_known(tr, self.t or 0.0))
            ):
                # velocity-only lists (navigation fusion, j's velocity from i): the pose
                # rows are consider states, not scaled by 1/ω (FuserParams.ci_partial)
                tr.x, tr.P, _ = ci_update_partial(tr.x, tr.P, em.z, em.R, em.H, em.angle_index)
            else:
                # "ici": inverse covariance intersection; the partial branch above stays CI
                upd = ici_update if p.fusion == "ici" else ci_update
                tr.x, tr.P, _ = upd(tr.x, tr.P, em.z, em.R, em.H, em.angle_index)
            if em.kind != INDIRECT_VELOCITY:
                tr.w *= (
                    em.source_weight * math.exp(min(inn.log_likelihood, 700.0)) / p.clutter_density
                )
                tr.confirmed = True  # a peer's estimate agrees with it
            tr.last_update = self.t or 0.0
            if em.H[:, 4:].any():
                tr.velocity_stamp = tr.last_update
            rep.fused[em.kind] += 1
        if not absorbed and birth is not None and em.kind in (NAVIGATION, MUTUAL, INDIRECT):
            x, P = birth
            if (mix or self._admit(target)) and is_valid_gaussian(x, P):
                w = p.p_b * (max(tr.w for tr in mix) if mix else 1.0)
                tr = Track(target, x.copy(), P.copy(), w)
                tr.last_update = tr.velocity_stamp = self.t or 0.0
                mix = [*mix, tr]
                rep.births += 1
        if mix:
            self.mixtures[target] = prune(mix, p.p_k, p.merge_distance2, p.max_components)

    # ------------------------------------------------------------------
    # navigation frame register, §6.2.1, Algorithm 2
    # ------------------------------------------------------------------

    def _nav_register(self, i: int, nav_i: Track, rep: FuseReport) -> None:
        """Algorithm 2 for one communicating robot i.

        x^{l*,i*} = x^{l*,l} ⊕ x^{l,i} ⊕ ⊖x^{i*,i} (pose rows, 4-D), with the
        covariance propagated through the three Jacobians. If the register has
        no entry for i and the best track of i is heading-initialized, this
        initializes it (step 1); otherwise it CI-updates the register entry
        (step 2, navigation frame correction) and then CI-updates every
        component of Gm^{l,i} with the equivalent measurement
        z_eq^{l,i} = ⊖x^{l*,l} ⊕ x^{l*,i*} ⊕ x^{i*,i} (step 3, platform
        frame correction). The register entries are ground-fixed frames, so
        they are not predicted. Step 2 uses the fused track of i, which step 3
        of earlier exchanges built from the register; CI keeps this loop
        consistent whatever the correlation.
        """
        thr = self.params.heading_init_var
        mix = self.mixtures.get(i, [])
        best = max(mix, key=lambda tr: tr.w) if mix else None
        g_ll = self.nav.x[:4]
        P_ll = self.nav.P[:4, :4]
        g_ii = nav_i.x[:4]
        P_ii = nav_i.P[:4, :4]
        inv_ii = pose_inverse(g_ii)
        J_inv_ii = pose_inverse_jacobian(g_ii)
        if best is not None and best.heading_initialized(thr):
            a = pose_compose(g_ll, best.x[:4])
            Ja1, Ja2 = pose_compose_jacobians(g_ll, best.x[:4])
            b = pose_compose(a, inv_ii)
            Jb1, Jb2 = pose_compose_jacobians(a, inv_ii)
            P = (
                Jb1 @ Ja1 @ P_ll @ Ja1.T @ Jb1.T
                + Jb1 @ Ja2 @ best.P[:4, :4] @ Ja2.T @ Jb1.T
                + Jb2 @ J_inv_ii @ P_ii @ J_inv_ii.T @ Jb2.T
            )
            P = 0.5 * (P + P.T)
            reg = self.register.get(i)
            if reg is None:
                x8 = np.zeros(8)
                x8[:4] = b
                P8 = np.eye(8) * 1e-6
                P8[:4, :4] = P
                self.register[i] = Track(i, x8, P8, 1.0, KIND_NAVIGATION)
                return
            inn = innovation(reg.x[:4], reg.P[:4, :4], b, P, np.eye(4), 3)
            if inn.d2 < self.params.gate(4):
                x4, P4, _ = ci_update(reg.x[:4], reg.P[:4, :4], b, P, np.eye(4), 3, 3)
                reg.x[:4], reg.P[:4, :4] = x4, P4
        reg = self.register.get(i)
        if reg is None or not mix:
            return
        # step 3: platform frame correction
        g_ls = pose_inverse(g_ll)
        J_ls = pose_inverse_jacobian(g_ll)
        a = pose_compose(g_ls, reg.x[:4])
        Ja1, Ja2 = pose_compose_jacobians(g_ls, reg.x[:4])
        z = pose_compose(a, g_ii)
        Jb1, Jb2 = pose_compose_jacobians(a, g_ii)
        R = (
            Jb1 @ Ja1 @ J_ls @ P_ll @ J_ls.T @ Ja1.T @ Jb1.T
            + Jb1 @ Ja2 @ reg.P[:4, :4] @ Ja2.T @ Jb1.T
            + Jb2 @ P_ii @ Jb2.T
        )
        em = EquivalentMeasurement("register", i, z, 0.5 * (R + R.T), models.H_POSE, 3, 1.0, i)
        self._fuse_equivalent(em, rep, birth=None)

    # ------------------------------------------------------------------
    # outputs
    # ------------------------------------------------------------------

    def estimates(self) -> dict[int, Estimate]:
        """The most likely confirmed component of every mixture Gm^{l,i}.

        Confirmed (:class:`~relloc_fuser.core.tracks.Track`): not a component born
        from a single local fix that nothing has seen again (the tentative/confirmed
        track logic of target tracking, e.g. Blackman & Popoli 1999, §6; the thesis
        publishes the heaviest component). Under the birth rule P_B · max w
        (§5.3.1), a clutter fix attributed to robot i in a slot where i's true fix was
        missed is born with P_B/(P_B + 1 − P_D P_G) = 83 % of the weight; published, it
        put the demo's estimates 5-7 m off for a few tenths of a second about twice
        a run. A robot whose mixture has no confirmed component yet (its first fix
        only, possibly clutter: 3.8 m off at the start of one demo) has no estimate:
        it appears one scan (a TDMA cycle) later.

        For a neighbour localized in our shared navigation frame, the
        composition of the two self-poses refined by our sightings of it
        (:class:`relloc_fuser.core.shared_frame.SharedFrame`) instead — and
        only those while we are in (or wait for) a shared frame
        (``SharedFrameParams.exclusive``).
        """
        out = {}
        thr = self.params.heading_init_var
        sh = self.shared
        exclusive = sh.params.exclusive and (bool(sh.frame) or self.await_navigation_pose)
        for rid, mix in self.mixtures.items():
            mix = [
                tr
                for tr in mix
                if tr.confirmed and np.all(np.isfinite(tr.x)) and np.all(np.isfinite(tr.P))
            ]
            if not mix or exclusive:
                continue
            b = max(mix, key=lambda tr: tr.w)
            out[rid] = Estimate(
                rid, b.x.copy(), b.P.copy(), b.w, len(mix), b.heading_initialized(thr)
            )
        if self.t is not None:
            for rid in list(self.shared.peers):
                est = self.shared.estimate(self.nav, rid, self.t)
                if est is not None:
                    n = len(self.mixtures.get(rid, []))
                    out[rid] = Estimate(rid, est[0], est[1], 1.0, max(n, 1), True)
        if self.relay is not None and self.t is not None and not exclusive:
            for rid, (x4, P4) in self.relay.estimate(self.t).items():
                e = out.get(rid)
                if e is not None and e.heading_initialized and _more_certain(e.P[:4, :4], P4):
                    # CI knows more (e.g. anonymous scans, which the relay does not carry;
                    # a robot the relay only predicts): both are consistent, serve CI
                    continue
                x = np.zeros(8) if e is None else e.x.copy()
                P = np.diag([0.0] * 4 + [1.0] * 4) if e is None else e.P.copy()
                x[:4] = x4
                P[:4, :4] = P4
                P[:4, 4:] = P[4:, :4] = 0.0  # the relay filter has no velocity states
                n = 1 if e is None else e.n_components
                # TRACKING only while the heading is known (a robot the filter only
                # predicts, e.g. cut off from its odometry, loses it)
                out[rid] = Estimate(rid, x, P, 1.0, n, bool(P4[3, 3] < thr))
        return out

    def n_tracks(self) -> int:
        return sum(len(m) for m in self.mixtures.values())


def _more_certain(Pa: FloatArray, Pb: FloatArray) -> bool:
    """Pose covariance Pa (4, 4) smaller than Pb: position and heading variances both.

    Comparing blocks, not a determinant, keeps [m²] and [rad²] apart; an estimate
    less certain in one and more in the other is not "more certain".
    """
    return bool(np.trace(Pa[:3, :3]) < np.trace(Pb[:3, :3]) and Pa[3, 3] < Pb[3, 3])


#: bounds of a Cartesian measurement (issue 20): |z| [m], eigenvalues of R [m²]
_MAX_Z = 1e4
_R_EIG = (1e-14, 1e6)


@dataclass
class _Scan:
    """One scan of one target robot in :meth:`Fuser.correct`: its fixes with one stamp.

    The sensor publishes every fix of a TDMA slot as its own message, so one
    scan (all fixes of robot i taken at time t: the true one and clutter
    attributed to i) reaches :meth:`Fuser.correct` in several calls. Handled one
    call at a time, a clutter fix would find the component the true fix just
    updated outside its gate, multiply that component's weight by the miss factor
    1 − P_D P_G (eq. 5.6) and be born with P_B/(1 + P_B·0.19) ≈ 83 % of the
    weight. Together (the thesis' scan, §5.3.3) the true fix multiplies its
    component's weight by P_D N/λ (~10⁶) before the mixture is normalised and the
    clutter birth, P_B · max w (§5.3.1), is pruned. This record makes the calls
    of one scan equal to that: components ``detected`` in the scan take no miss
    factor, and births are weighted P_B · ``w_max`` / ``scale``, with ``w_max`` the
    largest weight before the scan and ``scale`` the product of the
    normalisations (:func:`prune`) applied since. Components ``born`` in the scan
    are not confirmed by another fix of it.
    """

    t: float
    w_max: float
    scale: float = 1.0
    detected: set[int] = field(default_factory=set)
    born: set[int] = field(default_factory=set)


def _plausible_measurement(m: Measurement) -> bool:
    """z finite within ``_MAX_Z``, R symmetric positive definite with eigenvalues in ``_R_EIG``."""
    z, R = np.asarray(m.z, float), np.asarray(m.R, float)
    if not is_valid_gaussian(z, R, 3) or float(np.max(np.abs(z))) > _MAX_Z:
        return False
    ev = np.linalg.eigvalsh(0.5 * (R + R.T))
    return bool(_R_EIG[0] <= ev[0] and ev[-1] <= _R_EIG[1])


def wrap_state(x: FloatArray) -> FloatArray:
    """Copy of a track state with θ wrapped to (−π, π]."""
    y = x.copy()
    y[THETA] = wrap_angle(y[THETA])
    return y


__all__ = ["NAVIGATION", "Estimate", "FuseReport", "Fuser", "Measurement", "wrap_state"]
