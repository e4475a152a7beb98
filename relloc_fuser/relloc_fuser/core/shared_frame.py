"""Neighbours localized in the same navigation frame: composed self-poses, refined by sightings.

Thesis §6.2.1 lets a self-localization filter (known-map EKF, SLAM)
propagate the navigation-frame track x^{l,l*}; robots localized in one
surveyed map share that frame, so their navigation frame register entries
x^{l*,i*} are the identity. This module is what the fuser does with such a
neighbour i (our addition; the thesis fuses the communicated tracks with the
robot-to-robot ones by covariance intersection, which on MRCLAM made the
relative poses worse than composing the exchanged self-poses, issue 14).

What is independent of what. The self-pose g_l of the local robot and the
self-pose g_i robot i broadcast come from two filters that fuse *different*
landmark sightings and odometry; they share only the map, which is surveyed
(fixed) — so their errors δ_l, δ_i are independent. A robot-to-robot
sighting z^{l,i} is a third sensor, independent of both. Composing the two
self-poses, x_A = ⊖g_l ⊕ g_i (b' in the evaluation), is therefore a
consistent estimate with covariance J blkdiag(P_l, P_i) Jᵀ, and a sighting is
an independent measurement of the same relative position. What is *not*
independent is the composition at two instants: the self-localization
errors are slowly varying (each filter corrects them only when it sees
landmarks). So the fusion estimates the error state δ = (δ_l, δ_i) (6,)
[m, m, rad, m, m, rad] in the shared frame, modelled as a first-order
Gauss-Markov process whose stationary covariance is the current
blkdiag(P_l, P_i) and whose correlation time τ (``correlation_time``) is the
time the self-localization errors stay correlated:

* prediction over dt: δ̂ ← φ δ̂, P_δ ← φ² P_δ + (1 − φ²) S(t), φ = e^{−dt/τ},
  S(t) = blkdiag(P_l(t), P_i(t)); then P_δ is capped at S(t) (eigenvalues of
  S^{-1/2} P_δ S^{-1/2} clipped at 1), so the fused estimate is never less
  certain than the composition it refines;
* a sighting z (x, y rows) of i: EKF update of δ with
  h(δ) = R(θ_l + δθ_l)ᵀ (p_i + δp_i − p_l − δp_l), gated (χ²₂ at
  ``gate_probability``);
* output: x^{l,i} = ⊖(g_l + δ̂_l) ⊕ (g_i + δ̂_i), covariance J P_δ Jᵀ.

Without sightings δ̂ decays to 0 and P_δ to S: the output *is* the
composition (never worse than the inputs); after a sighting the observer's
heading error — the dominant error of a composed relative position at a few
metres — is corrected for about τ.

A temporarily wrong self-localization (a heading jump, a re-initialization)
shows as sightings that fail the gate against S. After ``inflate_after``
gated sightings of a pair within τ, the prior of that pair is inflated to
λ S with λ chosen so that the last gated innovation is typical
(d² / χ²₂(0.5), capped at ``max_inflation``), δ̂ restarts at 0 and the
sighting is fused: the wrong self-pose is down-weighted instead of passed on,
and the reported covariance says so. λ relaxes to 1 with τ. Counted in
:attr:`SharedFrame.counters`.

A self-pose that is over-confident without being grossly wrong (on MRCLAM 6
the known-map filters' ANEES is 3-6 for 3 dof, so the composition is
over-confident too) shows as sightings that disagree with the composition
more than S predicts, though few are gated. Every sighting is tested
against the composition itself: d²_S = νᵀ(H S Hᵀ + R)⁻¹ν with ν = z − h(g)
(no refinement; capped at the gate), E[d²_S] = 2 when S is right. The pair keeps a running
mean of d²_S / 2 (covariance matching, Mehra 1972) over the last
``nis_memory`` seconds; sightings closer than τ count as a fraction dt/τ of
an independent sample (the composition error persists about τ). Once
``nis_min_samples`` independent samples are in, the mean (at least 1, at
most ``max_inflation``) is a floor of the pair's prior factor λ: the
fused estimate — with or without sightings — is never reported more
confident than the sightings showed the composition to be (counted
``nis_inflated`` when the floor rises above 1 and
:attr:`SharedFrame.nis_factor`).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from relloc_filters.geometry import wrap_angle

from . import models
from .tracks import KIND_NAVIGATION, Track, TrackList

FloatArray = NDArray[np.float64]

#: pose rows (x, y, θ) of an 8-state track
_PLANAR = [0, 1, 3]
#: variance [m²] given to the relative z (planar robots in one map)
_Z_VAR = 1e-6


@dataclass(frozen=True)
class SharedFrameParams:
    """Settings of :class:`SharedFrame`.

    Attributes:
        correlation_time: τ [s] of the Gauss-Markov model of the
            self-localization errors (see the module docstring).
        gate_probability: P_G of the χ²₂ gate of a sighting.
        inflate_after: gated sightings of a pair within τ that trigger the
            inflation of its prior (0 disables).
        max_inflation: cap on the inflation factor λ.
        max_broadcast_age: [s] a neighbour's self-pose older than this is not used.
        exclusive: while the local robot is localized in (or waiting for) a
            shared frame, report neighbours only from this fusion: a
            neighbour that is not (yet, or no longer) localized in it is not
            reported, rather than from its robot-to-robot track (on MRCLAM
            those tracks, before the first landmark fixes, were 3-5 m off
            with an over-confident covariance, issue 14). Its track keeps
            running (association, screening).
        nis_memory: [s] forgetting time of the pair's mean d²_S / 2 (0 disables).
        nis_min_samples: independent samples (in units of τ) before it is used.
    """

    correlation_time: float = 10.0
    gate_probability: float = 0.999
    inflate_after: int = 2
    max_inflation: float = 100.0
    max_broadcast_age: float = 5.0
    exclusive: bool = True
    nis_memory: float = 300.0
    nis_min_samples: float = 5.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.correlation_time) and self.correlation_time > 0.0):
            raise ValueError("correlation_time must be finite and > 0")
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError("gate_probability must be in (0, 1)")
        if self.max_inflation < 1.0:
            raise ValueError("max_inflation must be >= 1")
        if self.nis_memory < 0.0 or self.nis_min_samples < 0.0:
            raise ValueError("nis_memory and nis_min_samples must be >= 0")


def strip_navigation(lst: TrackList) -> TrackList:
    """The list without its navigation track (its pose is not in any frame a peer knows)."""
    return dataclasses.replace(
        lst, tracks=tuple(t for t in lst.tracks if t.kind != KIND_NAVIGATION)
    )


def identity_register(peer: int, var: float = 1e-8) -> Track:
    """Register entry x^{l*,i*} = identity (robot ``peer`` localizes in the same frame)."""
    return Track(peer, np.zeros(8), var * np.eye(8), 1.0, KIND_NAVIGATION)


def replace_pose_rows(nav: Track, g: FloatArray, P: FloatArray) -> None:
    """Make the planar self-pose g = (x, y, θ) (3,), P (3, 3) the pose rows of x^{l,l*}.

    The velocity rows (odometry-corrected by the fuser) are kept; the
    pose-velocity cross-covariance is dropped (the self-localization filter
    does not provide it). z is 0 with variance 1e-6 m² (planar robots).
    """
    nav.x[0], nav.x[1], nav.x[2], nav.x[3] = g[0], g[1], 0.0, g[2]
    nav.P[:4, :] = 0.0
    nav.P[:, :4] = 0.0
    nav.P[np.ix_(_PLANAR, _PLANAR)] = P
    nav.P[2, 2] = _Z_VAR


def compose_planar(gl: FloatArray, gi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(x, y, θ) of ⊖g_l ⊕ g_i (3,) and its Jacobian (3, 6) w.r.t. (g_l, g_i)."""
    c, s = math.cos(gl[2]), math.sin(gl[2])
    d = gi[:2] - gl[:2]
    r = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    J = np.zeros((3, 6))
    Rt = np.array([[c, s], [-s, c]])
    J[:2, :2] = -Rt
    J[:2, 2] = [r[1], -r[0]]
    J[:2, 3:5] = Rt
    J[2, 2] = -1.0
    J[2, 5] = 1.0
    return np.array([r[0], r[1], float(wrap_angle(gi[2] - gl[2]))]), J


@dataclass
class _Peer:
    """Neighbour i: its last self-pose track (8,) in the shared frame, and the error state."""

    t_rx: float  # stamp of the list the self-pose came with
    t: float  # time nav is predicted to
    nav: Track
    t_err: float
    d: FloatArray = field(default_factory=lambda: np.zeros(6))
    P_d: FloatArray | None = None
    inflation: float = 1.0
    gated: list[float] = field(default_factory=list)
    #: running sums of w·d²_S/2 and w (the mean-NIS floor), time of the last sample
    nis_sum: float = 0.0
    nis_weight: float = 0.0
    t_nis: float = -math.inf


def _cap(P: FloatArray, S: FloatArray) -> FloatArray:
    """P with the eigenvalues of S^{-1/2} P S^{-1/2} clipped at 1 (so P ≤ S)."""
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return S.copy()
    Li = np.linalg.inv(L)
    A = Li @ P @ Li.T
    a, V = np.linalg.eigh(0.5 * (A + A.T))
    if a[-1] <= 1.0:
        return P
    A = (V * np.minimum(a, 1.0)) @ V.T
    out = L @ A @ L.T
    return 0.5 * (out + out.T)


class SharedFrame:
    """Relative poses of the neighbours localized in the local robot's navigation frame.

    ``frame`` is that frame's name ("" while the local robot's navigation
    frame is its own odometry frame); :meth:`receive`, :meth:`sighting` and
    :meth:`estimate` take the local navigation track x^{l,l*} (8,) whose pose
    rows the self-localization sets (:func:`replace_pose_rows`).
    """

    def __init__(self, params: SharedFrameParams | None = None, max_dt: float = 0.1) -> None:
        self.params = params or SharedFrameParams()
        self.frame = ""
        self.peers: dict[int, _Peer] = {}
        self.max_dt = max_dt
        self.accel_psd = 0.05
        self.turn_accel_psd = 0.01
        #: sightings fused / gated / inflations, pooled over the peers
        self.counters: Counter = Counter()
        self._gate2 = float(chi2.ppf(self.params.gate_probability, 2))
        self._median2 = float(chi2.ppf(0.5, 2))

    # -- inputs -----------------------------------------------------------
    def receive(self, i: int, nav_i: Track, t: float) -> None:
        """Robot i's self-pose track x^{i,i*} valid at t [s] (from its list)."""
        old = self.peers.get(i)
        tr = Track(i, nav_i.x.copy(), nav_i.P.copy(), 1.0, KIND_NAVIGATION)
        if old is None:
            self.peers[i] = _Peer(t, t, tr, t)
        else:
            old.t_rx, old.t, old.nav = t, t, tr

    def forget(self, i: int) -> None:
        self.peers.pop(i, None)

    def _peer_at(self, pe: _Peer, t: float) -> Track:
        """The peer's self-pose track predicted to t with its own velocity rows (eq. 5.5, u = 0)."""
        if t > pe.t + 1e-9:
            Qn = models.noise_psd(np.zeros(4), self.accel_psd, self.turn_accel_psd)
            x, P = pe.nav.x, pe.nav.P
            steps = max(1, math.ceil((t - pe.t) / self.max_dt))
            h = (t - pe.t) / steps
            for _ in range(steps):
                x, P = models.predict(x, P, np.zeros(4), Qn, h)
            pe.nav = Track(pe.nav.robot_id, x, P, 1.0, KIND_NAVIGATION)
            pe.t = t
        return pe.nav

    def _prior(self, nav_l: Track, pe: _Peer, t: float) -> tuple[FloatArray, FloatArray]:
        """(g_l, g_i) stacked (6,) and S(t) = blkdiag(P_l, P_i) (6, 6)."""
        nav_i = self._peer_at(pe, t)
        g = np.concatenate([nav_l.x[_PLANAR], nav_i.x[_PLANAR]])
        S = np.zeros((6, 6))
        S[:3, :3] = nav_l.P[np.ix_(_PLANAR, _PLANAR)]
        S[3:, 3:] = nav_i.P[np.ix_(_PLANAR, _PLANAR)]
        return g, 0.5 * (S + S.T)

    def _predict(
        self, pe: _Peer, S: FloatArray, t: float, commit: bool = True
    ) -> tuple[FloatArray, FloatArray]:
        """Error state to t (Gauss-Markov, see the module docstring); returns (δ̂, P_δ).

        ``commit``: store the prediction in ``pe`` (a sighting does; an output
        query does not, so the estimate at t does not depend on how often it was
        queried before — the cap P_δ ≤ S applied at every query made the
        covariance shrink with the query rate: on MRCLAM 6, 150 s, relative ANEES
        2.90 queried at 1 Hz, 3.87 queried at 10 Hz beside it).
        """
        tau = self.params.correlation_time
        dt = max(0.0, t - pe.t_err)
        phi = math.exp(-dt / tau)
        floor = self.nis_factor(pe)
        inflation = max(floor, floor + (pe.inflation - floor) * phi)
        Sl = inflation * S
        if pe.P_d is None:
            d, P_d = pe.d, Sl.copy()
        else:
            d = phi * pe.d
            P_d = _cap(phi * phi * pe.P_d + (1.0 - phi * phi) * Sl, Sl)
        if commit:
            pe.inflation, pe.d, pe.P_d = inflation, d, P_d
            pe.t_err = max(pe.t_err, t)
            pe.gated = [tg for tg in pe.gated if t - tg <= tau]
        return d, P_d

    def _usable(self, i: int, t: float) -> _Peer | None:
        pe = self.peers.get(i)
        if not self.frame or pe is None or t - pe.t_rx > self.params.max_broadcast_age:
            return None
        return pe

    def sighting(self, nav_l: Track, i: int, z: FloatArray, R: FloatArray, t: float) -> bool:
        """Fuse a sighting z (3,) [m] of robot i in {L} with covariance R (3, 3) at t.

        Returns False when the pair has no usable self-poses or the sighting was gated.
        """
        pe = self._usable(i, t)
        if pe is None:
            return False
        g, S = self._prior(nav_l, pe, t)
        _, P_d = self._predict(pe, S, t)
        ge = g + pe.d
        xr, J = compose_planar(ge[:3], ge[3:])
        H = J[:2]
        R2 = np.asarray(R, float)[:2, :2]
        nu = np.asarray(z, float)[:2] - xr[:2]
        Sinn = H @ P_d @ H.T + R2
        d2 = float(nu @ np.linalg.solve(Sinn, nu))
        xc, Jc = compose_planar(g[:3], g[3:])
        nu_c = np.asarray(z, float)[:2] - xc[:2]
        d2_s = float(nu_c @ np.linalg.solve(Jc[:2] @ S @ Jc[:2].T + R2, nu_c))
        self._check_nis(pe, min(d2_s, self._gate2), t)
        if d2 > self._gate2:
            self.counters["gated"] += 1
            pe.gated.append(t)
            n = self.params.inflate_after
            if n <= 0 or len(pe.gated) < n:
                return False
            # the self-poses of this pair are wrong beyond their covariance: inflate
            HSH = H @ S @ H.T
            lam = 1.0
            for _ in range(30):  # smallest λ (doubling) that makes the innovation typical
                Si = lam * HSH + R2
                if float(nu @ np.linalg.solve(Si, nu)) <= self._median2 or lam >= 1e6:
                    break
                lam *= 2.0
            pe.inflation = min(self.params.max_inflation, max(pe.inflation, lam))
            pe.d = np.zeros(6)
            pe.P_d = pe.inflation * S
            P_d = pe.P_d
            xr, J = compose_planar(g[:3], g[3:])
            H = J[:2]
            nu = np.asarray(z, float)[:2] - xr[:2]
            Sinn = H @ P_d @ H.T + R2
            pe.gated = []
            self.counters["inflated"] += 1
        K = np.linalg.solve(Sinn, H @ P_d).T
        pe.d = pe.d + K @ nu
        IKH = np.eye(6) - K @ H
        P = IKH @ P_d @ IKH.T + K @ R2 @ K.T
        pe.P_d = 0.5 * (P + P.T)
        self.counters["fused"] += 1
        return True

    def _check_nis(self, pe: _Peer, d2_s: float, t: float) -> None:
        """Add a sighting's d²_S to the pair's running mean (module docstring)."""
        p = self.params
        if p.nis_memory <= 0.0:
            return
        dt = t - pe.t_nis if math.isfinite(pe.t_nis) else p.correlation_time
        if dt <= 0.0:
            return
        w = min(1.0, dt / p.correlation_time)
        decay = math.exp(-dt / p.nis_memory)
        pe.nis_sum = decay * pe.nis_sum + w * 0.5 * d2_s
        pe.nis_weight = decay * pe.nis_weight + w
        pe.t_nis = t
        if self.nis_factor(pe) > 1.0:
            self.counters["nis_inflated"] += 1  # sightings fused with the floor above 1

    def nis_factor(self, pe: _Peer) -> float:
        """The pair's mean-NIS floor of λ (1 until enough samples)."""
        if pe.nis_weight < self.params.nis_min_samples or pe.nis_weight <= 0.0:
            return 1.0
        return float(min(self.params.max_inflation, max(1.0, pe.nis_sum / pe.nis_weight)))

    # -- output -----------------------------------------------------------
    def estimate(self, nav_l: Track, i: int, t: float) -> tuple[FloatArray, FloatArray] | None:
        """x^{l,i} (8,) and its covariance (8, 8) at t, or None without usable self-poses.

        Pose rows from the refined composition; velocity rows are robot i's
        own body velocity from its navigation track (cross-covariance between
        the two blocks dropped: they come from different filters).
        """
        pe = self._usable(i, t)
        if pe is None:
            return None
        g, S = self._prior(nav_l, pe, t)
        d, P_d = self._predict(pe, S, t, commit=False)
        ge = g + d
        xr, J = compose_planar(ge[:3], ge[3:])
        x = np.zeros(8)
        x[0], x[1], x[3] = xr
        x[4:] = pe.nav.x[4:]
        P = np.zeros((8, 8))
        C = J @ P_d @ J.T
        P[np.ix_(_PLANAR, _PLANAR)] = 0.5 * (C + C.T)
        P[2, 2] = _Z_VAR
        P[4:, 4:] = pe.nav.P[4:, 4:]
        return x, P


__all__ = [
    "SharedFrame",
    "SharedFrameParams",
    "compose_planar",
    "identity_register",
    "replace_pose_rows",
    "strip_navigation",
]
