"""Parameters of the fuser (thesis §5.3, §5.4 values as defaults)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Any

from scipy.stats import chi2


@lru_cache(maxsize=64)
def _gate(p_g: float, dim: int) -> float:
    return float(chi2.ppf(p_g, dim))


@dataclass(frozen=True)
class FuserParams:
    """Tunable constants of a fuser F^l.

    Attributes:
        p_d: detection probability P_D of the relative sensor (weight rules 5.6/5.7).
        p_g: gate probability P_G; the gate is the χ² quantile at P_G of the
            innovation's dimension.
        p_b: track birth probability P_B (§5.3.1): a new component gets
            weight P_B · max(w ∈ Gm^{l,i}).
        p_k: track kill probability P_K (§5.3.4): normalised weights below it die.
        p_birth_gate: probability of the wider gate that decides whether a
            measurement (or equivalent measurement) is "absorbed" by a track;
            only measurements outside it for every component start tracks.
        clutter_density: λ [1/m³], spatial density of the Poisson clutter (eq. 5.7).
        merge_distance2: squared Mahalanobis distance (pose rows) under which two
            components of one mixture are merged (§5.3.4).
        max_components: cap on the components of one mixture (lowest weights dropped).
        heading_init_var: heading variance [rad²] under which a track counts as
            heading-initialized; above it global registration is triggered
            (§5.3.5: 0.003 rad²) — for a local track, until its variance has
            once fallen below it; from then on only above ``trust_heading_var``
            (hysteresis, :meth:`relloc_fuser.core.fuser.Fuser._registered`).
        trust_heading_var: heading variance [rad²] under which a communicated
            track's heading is fused (mutual/indirect pose rows) and may start
            tracks; above it only its position is used. Looser than
            ``heading_init_var``: a robot that never measures (thesis §6.3.2's
            P01) learns its neighbours only from such tracks, and a Gaussian
            with σ_θ ≈ 13° still linearises well over a few metres. It is
            also the level above which an initialized local track counts as
            having lost its heading and is registered again.
        birth_heading_var: heading variance [rad²] of a new track, π²/3 is the
            variance of the uniform distribution on (−π, π] (§5.3.1).
        birth_speed_var: variance [m²/s²] of each unknown velocity component of a new track.
        birth_turn_var: variance [rad²/s²] of the unknown turn rate of a new track.
        accel_psd: spectral density [m²/s³] of the neighbour's acceleration
            noise ε_v̇ in eq. (5.5) (constant-velocity model).
        turn_accel_psd: spectral density [rad²/s³] of ε_ω̇ (constant-turn-rate model).
        default_var_v: odometry velocity variance [m²/s²] when odometry gives 0 (unknown);
            thesis σ_v = 0.01 m/s.
        default_var_omega: odometry turn-rate variance [rad²/s²] when unknown; σ_ω = 0.001 rad/s.
        fusion: "ci" (covariance intersection, eq. 5.10), "sd" (state
            de-correlation, eq. 5.9) or "ici" (inverse covariance
            intersection, Noack et al. 2017, our addition:
            :func:`relloc_fuser.core.update.ici_update`; velocity-only lists
            that take the ``ci_partial`` path, and the navigation frame
            register of Algorithm 2, stay CI), or "relay": the CI fuser plus
            the measurement relay of :mod:`relloc_fuser.core.relay` (each
            robot's own odometry and sightings travel with its lists, fused
            once per (origin, sequence) in a centralized-equivalent joint
            EKF; its estimates replace the CI ones for the robots it covers).
        relay_window: [s] log the relay filter keeps to merge late increments
            (≥ the longest interval between lists of any peer, plus relays).
        relay_max_delay: [s] replay bound of the relay filter: increments stamped
            more than this before the newest one are dropped and counted
            (``increment_too_late``, :class:`~relloc_fuser.core.relay.RelayFilter`).
        ci_partial: with ``fusion="ci"``, an equivalent measurement of velocity
            rows only (navigation fusion, eq. 5.8, and the indirect velocity)
            is CI-fused on those rows while the pose rows are consider
            (Schmidt) states (:func:`relloc_fuser.core.update.ci_update_partial`,
            our change), instead of eq. (5.10)'s scaling of the whole
            covariance by 1/ω. That scaling multiplies the variance of the
            unobserved heading and position by 1/ω (≈ 1.8 on MRCLAM) at every
            list, so between sparse sightings a converged heading was lost
            within seconds and the track dropped (MRCLAM dataset 6, 900 s,
            configuration (a): coverage 0.11 -> 0.44, pair heading RMSE
            1.14 -> 0.79 rad). Default False (the thesis' eq. 5.10 for every
            list): with dense sightings the simulation studies lose a little
            with it (--quick: §5.4.3 median heading ratio to the centralized
            EKF 5.28 -> 5.93, §6.3.2 1->4 heading RMSE 0.0088 -> 0.0105 rad;
            §5.4.2 3 × 40 s: 1->3 0.126 -> 0.128 rad). Turn it on where
            sightings are sparse and intermittent (fuser_node ships it off, and so
            relloc_sim.mrclam_eval runs it since it takes the node's settings).
        ci_partial_handover: the partial form of ``ci_partial`` for the velocity
            lists that reach a track whose robot's velocity is not known
            (``velocity_info_age``), whatever ``ci_partial``: the first
            velocity a robot tells about itself. Before it, the prediction
            has built a position-velocity cross-covariance through R(θ̂) at a
            meaningless θ̂, and eq. (5.10) turns the velocity into position
            information through it (demo_3robots, a MAV at 0.8 m/s: position σ
            0.2 -> 0.017 m with a 0.25 m error, pose NEES 380;
            ``test_fuser_velocity_handover``).
        local_update: "ekf" (eq. 5.4 with H = [I_3 0]) or "iekf": the invariant
            EKF correction of relloc_filters (thesis §4.3.2) applied to the
            track, as §5.1's note allows (the track's Euclidean covariance is
            converted to the invariant error and back at every update).
        nonholonomic_var: if > 0, every local correction of a track is followed
            by the pseudo-measurement v_y = v_z = 0 of the neighbour's own
            velocity with this variance [m²/s²] (ground robots: thesis Table
            3.3 note 1 — the constraint makes the heading locally observable);
            0 (default) leaves the transverse velocity free, as eq. (5.5).
        consider_heading: while a track's P_θθ ≥ ``heading_init_var`` and its
            robot's own velocity is unknown, its local EKF position correction
            leaves heading, body velocity and turn rate untouched (Schmidt
            update, ``Fuser._position_update``): position fixes alone carry no
            heading information, and the plain eq. (5.4) update invents some.
            False: the thesis' plain EKF correction.
        velocity_info_age: [s] how long the tracked robot's own velocity (from its
            navigation track) counts as known; while it does, position fixes
            observe the heading and ``consider_heading`` does not apply.
        ransac_iterations: bound on the RANSAC hypotheses of Algorithm 1.
        ransac_distance_tol: tolerance [m] of the distance check of step 2.1
            and of the inlier test.
        min_inliers: correspondences a registration must explain (see
            :mod:`.registration` for why 2, not "more than two").
        max_dt: longest prediction step [s]; longer gaps are split.
        max_predict_steps: bound on the steps of one prediction (issue 20: the
            cost of :meth:`Fuser.advance` is bounded over any gap). Gaps up to
            ``max_predict_steps · max_dt`` run in steps of ``max_dt``; longer
            ones in ``max_predict_steps`` equal steps.
        max_predict_gap: [s] a gap longer than this between own inputs (the
            fuser was starved: no odometry, no measurement) is not predicted:
            every neighbour track would exceed the 1 m position limit long
            before (σ grows as sqrt(q_a dt³/3): 1.8 m after 30 s at the default
            ``accel_psd``), so the fuser resets (``gap_reset`` in ``rejected``)
            and restarts its time at the new input.
        max_robots: bound on the robots tracked at once (mixtures Gm^{l,i}, the
            team set and the navigation frame register): a new id beyond it
            evicts the mixture updated least recently (``robot_evicted``), or is
            refused (``robot_cap``) when every tracked robot was updated within
            ``velocity_info_age``.
        max_new_robots: bound on the robots one communicated list may introduce
            (ids the receiver does not track yet); a list naming more is
            rejected (``too_many_new_robots``): an insider with the team key
            cannot plant hundreds of phantom robots at once.
        max_nav_speed_gap: [m/s] the navigation-track velocity of a list (the
            sender's own odometry, eq. 5.8) is tested against the receiver's
            track of the sender: a horizontal speed differing by more than this
            plus 4 σ (both covariances) is ``inconsistent_velocity`` and the list
            is rejected, when the receiver's track has a velocity estimate of
            its own (σ_v < 0.5 m/s) and is older than ``consistency_warmup``.
        max_list_age: communicated lists older than this [s] are rejected.
        max_hypotheses: bound on the components created by anonymous measurements per robot.
        consistency_check: run the peer consistency check of :meth:`Fuser.fuse`
            (issue 8 item 2; not in the thesis): a peer whose lists keep
            disagreeing with the local estimates is quarantined. Off in the
            library so the thesis studies reproduce; fuser_node turns it on.
            It refuses lists, so it hurts where the local estimate is the
            one that is wrong with a small covariance: with it on, the
            §6.3.2 anonymous run and the §6.3.1 gap run of the tests fail
            (a wrong anonymous hypothesis or a drifted track rejects the
            lists that would repair it) — leave it off there.
        consistency_p: probability of the χ²_4 gate of that check (pose rows
            of the equivalent measurement against the converged local track).
        quarantine_after: consecutive failing lists that quarantine a peer.
        quarantine_time: quarantine length [s] (fuser time); a peer is also
            released earlier after ``release_after`` consecutive agreeing lists.
        release_after: consecutive agreeing lists that end a quarantine.
        blame_window: [s] a failure is blamed on the local estimate, not on the
            peer, when another peer's list failed within this window.
        consistency_warmup: [s] local mixtures younger than this are not used
            by the check (their hypotheses are still settling).
        time_jump_reset: [s] own inputs (odometry, measurements, self pose)
            stamped this far before the latest one mean time jumped back (bag
            loop, simulator reset): the fuser resets (:meth:`Fuser.reset`);
            0 disables.
        time_jump_confirm: consecutive such inputs needed (one late message
            does not reset).
        neighbourhood_k: bounded work per robot (issue 19, our addition; see
            :mod:`relloc_fuser.core.neighbourhood`): the fuser tracks and fuses only
            the k nearest robots by current estimate (plus ``neighbourhood_keep``);
            lists of other senders are refused, their tracks in admitted lists and
            their measurements skipped before any linear algebra, their mixtures
            deleted. 0 = no count bound (with range 0: the thesis' all-to-all).
            Default 8: teams up to 9 robots are unchanged; bench/scale.py measures
            the accuracy inside the neighbourhood against all-to-all.
        neighbourhood_range: [m] only robots within this distance (current
            estimate) are members; 0 = any distance.
        neighbourhood_keep: robot ids always in the neighbourhood (not counted in k).
        neighbourhood_slack: exit hysteresis in ranks: a member is dropped when it
            ranks beyond k + slack. Default 0: the entry margin (a robot enters a
            full neighbourhood only 10 % nearer than the k-th member) already keeps
            two robots at the boundary from swapping places every second, and the
            fuser tracks exactly k robots.
        list_budget: [lists/s] most peer lists fused per second by the node's fair
            scheduler (:class:`relloc_fuser.core.schedule.ListScheduler`: newest list
            per sender, oldest-waiting sender first); 0 = no budget. Default 16 =
            k neighbours at 2 Hz: with lists at 1 Hz it never binds (a lower budget
            costs accuracy: at 4 lists/s, 10 neighbours, the heading RMSE inside the
            neighbourhood went from 0.04 to 0.85 rad in bench/scale.py's study,
            because tracks re-register between lists); it bounds the work when
            peers send faster or more robots crowd the neighbourhood.
    """

    p_d: float = 0.9
    p_g: float = 0.9
    p_b: float = 0.9
    p_k: float = 0.001
    p_birth_gate: float = 0.999
    clutter_density: float = 1e-3
    merge_distance2: float = 1.0
    max_components: int = 8
    heading_init_var: float = 0.003
    trust_heading_var: float = 0.05
    birth_heading_var: float = 3.289868133696453
    birth_speed_var: float = 1.0
    birth_turn_var: float = 0.25
    accel_psd: float = 0.01
    turn_accel_psd: float = 0.01
    default_var_v: float = 1e-4
    default_var_omega: float = 1e-6
    fusion: str = "ci"
    relay_window: float = 8.0
    relay_max_delay: float = 1.0
    ci_partial: bool = False
    ci_partial_handover: bool = True
    local_update: str = "ekf"
    nonholonomic_var: float = 0.0
    consider_heading: bool = True
    velocity_info_age: float = 10.0
    ransac_iterations: int = 60
    ransac_distance_tol: float = 0.2
    min_inliers: int = 2
    max_dt: float = 0.1
    max_predict_steps: int = 50
    max_predict_gap: float = 30.0
    max_robots: int = 64
    max_new_robots: int = 8
    max_nav_speed_gap: float = 0.5
    max_list_age: float = 2.0
    max_hypotheses: int = 6
    consistency_check: bool = False
    consistency_p: float = 0.9999
    quarantine_after: int = 3
    quarantine_time: float = 30.0
    release_after: int = 3
    blame_window: float = 5.0
    consistency_warmup: float = 5.0
    time_jump_reset: float = 2.0
    time_jump_confirm: int = 3
    neighbourhood_k: int = 8
    neighbourhood_range: float = 0.0
    neighbourhood_keep: tuple[int, ...] = ()
    neighbourhood_slack: int = 0
    list_budget: float = 16.0

    def __post_init__(self) -> None:
        for name in ("p_d", "p_g", "p_b"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {v}")
        if not 0.0 <= self.p_k < 1.0:
            raise ValueError("p_k must be in [0, 1)")
        if self.clutter_density <= 0.0:
            raise ValueError("clutter_density must be > 0")
        if self.fusion not in ("ci", "sd", "ici", "relay"):
            raise ValueError("fusion must be 'ci', 'sd', 'ici' or 'relay'")
        if not 0.5 <= self.relay_window <= 60.0:
            raise ValueError("relay_window must be in [0.5, 60] s")
        if not 0.1 <= self.relay_max_delay <= self.relay_window:
            raise ValueError("relay_max_delay must be in [0.1 s, relay_window]")
        if not 0.0 < self.consistency_p < 1.0:
            raise ValueError("consistency_p must be in (0, 1)")
        if self.quarantine_after < 1 or self.release_after < 1:
            raise ValueError("quarantine_after and release_after must be >= 1")
        if self.local_update not in ("ekf", "iekf"):
            raise ValueError("local_update must be 'ekf' or 'iekf'")
        if self.neighbourhood_k < 0 or self.neighbourhood_slack < 0:
            raise ValueError("neighbourhood_k and neighbourhood_slack must be >= 0")
        if not self.neighbourhood_range >= 0.0 or not self.list_budget >= 0.0:
            raise ValueError("neighbourhood_range and list_budget must be >= 0")
        object.__setattr__(
            self, "neighbourhood_keep", tuple(int(r) for r in self.neighbourhood_keep)
        )

    def gate_consistency(self, dim: int) -> float:
        """χ²_dim quantile at ``consistency_p`` (peer consistency check)."""
        return _gate(self.consistency_p, dim)

    def gate_birth(self, dim: int) -> float:
        """χ²_dim quantile at ``p_birth_gate``: outside it for every component, a track is born."""
        return _gate(self.p_birth_gate, dim)

    def gate(self, dim: int) -> float:
        """χ²_dim quantile at P_G: the squared Mahalanobis gate of a dim-D innovation."""
        return _gate(self.p_g, dim)

    def replace(self, **kw: Any) -> FuserParams:
        """Copy with some fields changed."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d.update(kw)
        return FuserParams(**d)
