"""Centralized multi-robot EKF relative to robot l, thesis §5.2 (eq. 5.1-5.4).

The reference the distributed fuser is judged against. The stacked state is
x = (x^{l,l*}, x^{l,i_1}, …, x^{l,i_{N-1}}) with pose blocks x^{l,i} =
(p^{l,i} (3) [m], θ^{l,i} [rad]) of every robot's zero-roll-pitch frame in
{L}; x^{l,l*} is the navigation frame {L*} seen from {L}. All velocities are
inputs (eq. 5.1): every robot's odometry u^i = (v^i, ω^i) is delivered to the
filter, which is what the centralized scheme requires of the network.

Dynamics, eq. (5.1), for block i (for i = l*: v^{l*} = ω^{l*} = 0)::

    ṗ^{l,i} = R_θ^{l,i} (v^i + w_vi) − (v^l + w_vl) − (ω^l + w_ωl) e_z × p^{l,i}
    θ̇^{l,i} = (ω^i + w_ωi) − (ω^l + w_ωl)

Covariance prediction, eq. (5.3), Ṗ = FP + PFᵀ + GQGᵀ, discretised like the
fuser (Φ = I + F dt + F²dt²/2, Q_d = GQGᵀ dt + (FGQGᵀ + GQGᵀFᵀ) dt²/2).
Deviation: eq. (5.3) writes G and Q block-diagonal per robot, but the local
robot's input noise (w_vl, w_ωl) drives every block at once; we keep the
shared columns of G, otherwise the filter would ignore the correlation it
creates and be overconfident. Correction, eq. (5.4), for a measurement
z^{i,j} = R_θ^{l,i}ᵀ (p^{l,j} − p^{l,i}) + ν of robot j taken by robot i in
its frame {I} (eq. 5.2), with the Joseph form of the covariance update.

Cost per prediction step is O(N³) (dense 4N×4N products); that is the
scaling the distributed fuser avoids.

Odometry scale errors (our addition, issue 14, optional: ``scales``): real
odometry is off by a few to 20 % (MRCLAM's is the commanded velocity; the
known-map filters estimate δ_ω of −5 to −13 % on dataset 6). Taken as is, a
robot's relative heading drifts by δ_ω·∫ω between sightings while the filter
believes its white input noise, and it gates the sightings that would
correct it. With ``scales`` the state is followed by (δ_v, δ_ω) of every
robot (u_true = (1 + δ) u_odom, random walk ``scale_psd``): f uses the
corrected inputs and F carries ∂f/∂δ, so the sightings estimate the scale
errors and the covariance carries their effect.

Initial covariance (our addition, issue 14): per robot, or the full joint
matrix — initial poses computed from one reference (e.g. every robot's
known-map fix composed with robot l's) are correlated through that
reference, and a block-diagonal or shared P0 misstates it.

Divergence (our addition, issue 14): the thesis' EKF has no defence against
a wrong linearisation point; on real data (sparse sightings, odometry scale
errors of 10-20 %) its relative headings drift between sightings until the
gate rejects the sightings that would correct them, and it never recovers.
:class:`DivergenceMonitor` watches the normalised innovations: a run of
``max_consecutive_gated`` gated sightings, or a windowed mean NIS above the
χ² quantile at ``nis_probability``, declares divergence
(:attr:`CentralizedEKF.diverged`, counted); the owner then re-initializes
the filter (:meth:`CentralizedEKF.reinitialize`) from an independent source
of initial poses — never silently continues.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from relloc_filters.geometry import rot_z, rot_z_derivative, wrap_angle

FloatArray = NDArray[np.float64]

NAV = 0  #: id used for the navigation frame block {L*}
_EZ = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


@dataclass
class DivergenceMonitor:
    """Innovation statistics of the sightings (see the module docstring).

    Attributes:
        max_consecutive_gated: gated sightings in a row that declare divergence.
        window: sightings in the windowed mean NIS (3 dof each).
        nis_probability: the windowed mean NIS must stay below the χ²_{3·window}
            quantile at this probability, divided by ``window``.
        max_gated_in_window: None (default): a gated sighting enters the windowed
            mean at its NIS (capped at 10³), so a single one declares divergence.
            A number k: the mean is over the fused sightings only, and k gated
            among the last ``window`` sightings declare divergence. The relay
            filter (core.relay) uses k = 5: its sightings include clutter that
            carries an identity (a TDMA slot attributes whatever its receivers
            hear to the slot's transmitter; the demo simulates 0.02 false
            detections per slot), and with the default each such fix emptied
            the filter (replayed demo bag: 13-14 restarts per robot in 40 s).
    """

    max_consecutive_gated: int = 5
    window: int = 20
    nis_probability: float = 0.9999
    max_gated_in_window: int | None = None
    consecutive_gated: int = 0
    nis: deque = field(default_factory=deque)
    gated: deque = field(default_factory=deque)
    counters: Counter = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self.nis = deque(maxlen=self.window)
        self.gated = deque(maxlen=self.window)
        self._limit = float(chi2.ppf(self.nis_probability, 3 * self.window)) / self.window

    def record(self, d2: float, gated: bool) -> bool:
        """One sighting's squared Mahalanobis distance; True when divergence is declared."""
        self.counters["gated" if gated else "fused"] += 1
        self.consecutive_gated = self.consecutive_gated + 1 if gated else 0
        k = self.max_gated_in_window
        self.gated.append(gated)
        if k is None or not gated:
            self.nis.append(min(d2, 1e3))
        full = len(self.nis) == self.window
        if (
            self.consecutive_gated >= self.max_consecutive_gated
            or (full and float(np.mean(self.nis)) > self._limit)
            or (k is not None and sum(self.gated) >= k)
        ):
            self.counters["divergence"] += 1
            self.reset()
            return True
        return False

    def reset(self) -> None:
        self.consecutive_gated = 0
        self.nis.clear()
        self.gated.clear()

    def copy(self) -> DivergenceMonitor:
        """An independent copy (settings, window and counters): a filter state that is
        checkpointed and replayed (core.relay) carries its own monitor."""
        out = DivergenceMonitor(
            max_consecutive_gated=self.max_consecutive_gated,
            window=self.window,
            nis_probability=self.nis_probability,
            max_gated_in_window=self.max_gated_in_window,
            consecutive_gated=self.consecutive_gated,
        )
        out.nis.extend(self.nis)
        out.gated.extend(self.gated)
        out.counters = Counter(self.counters)
        return out


class CentralizedEKF:
    """Centralized EKF of §5.2 over a team, relative to robot ``local_id``.

    Args:
        local_id: l.
        robot_ids: all team members (including l).
        x0: initial pose (4,) of each robot i ≠ l in {L} (dict id → pose).
        P0: initial pose covariance: one (4, 4) for all, a dict id → (4, 4),
            or the joint (4(N−1), 4(N−1)) matrix of the robot blocks in the
            order of ``robot_ids`` without l.
        monitor: divergence monitor (default :class:`DivergenceMonitor`).
        scales: odometry scale errors (δ_v, δ_ω) of every robot, id → (estimate (2,),
            covariance (2, 2)): the state then carries them (see the module
            docstring); None (default): the thesis' filter, odometry taken as is.
        scale_psd: [1/s] random-walk spectral density of the scale errors.
    """

    def __init__(
        self,
        local_id: int,
        robot_ids: list[int],
        x0: dict[int, FloatArray],
        P0: FloatArray | dict[int, FloatArray],
        monitor: DivergenceMonitor | None = None,
        scales: dict[int, tuple[FloatArray, FloatArray]] | None = None,
        scale_psd: float = 0.0,
    ) -> None:
        self.l = local_id
        self.order = [NAV] + [r for r in robot_ids if r != local_id]
        self.index = {r: 4 * k for k, r in enumerate(self.order)}
        n = 4 * len(self.order)
        #: state row of robot r's (δ_v, δ_ω) (empty without scale states)
        self.scale_index: dict[int, int] = {}
        if scales is not None:
            self.scale_index = {r: n + 2 * k for k, r in enumerate(robot_ids)}
            n += 2 * len(robot_ids)
        self.scale_psd = float(scale_psd)
        self.x = np.zeros(n)
        self.P = np.zeros((n, n))
        self._set_state(x0, P0)
        self._set_scales(scales)
        self.u: dict[int, FloatArray] = {r: np.zeros(4) for r in robot_ids}
        self.q: dict[int, FloatArray] = {r: np.array([1e-6] * 3 + [1e-8]) for r in robot_ids}
        self.t: float | None = None
        self.monitor = monitor or DivergenceMonitor()
        #: divergence declared since the last re-initialization
        self.diverged = False
        self.n_reinitializations = 0

    def reinitialize(
        self,
        x0: dict[int, FloatArray],
        P0: FloatArray | dict[int, FloatArray],
        scales: dict[int, tuple[FloatArray, FloatArray]] | None = None,
    ) -> None:
        """Start again from poses x0 (id → (4,)) in {L} with covariance P0 (see the class).

        With scale states: from ``scales`` if given, else the current scale estimates
        and their covariance (uncorrelated with the new poses).
        """
        kept = {
            r: (self.x[k : k + 2].copy(), self.P[k : k + 2, k : k + 2].copy())
            for r, k in self.scale_index.items()
        }
        self._set_state(x0, P0)
        self._set_scales(scales if scales is not None else (kept or None))
        self.monitor.reset()
        self.diverged = False
        self.n_reinitializations += 1

    def _set_state(self, x0: dict[int, FloatArray], P0: FloatArray | dict[int, FloatArray]) -> None:
        n = 4 * len(self.order)  # the pose blocks (scale states follow, _set_scales)
        self.x = np.zeros(len(self.x))
        self.P = np.zeros((len(self.x), len(self.x)))
        self.P[:4, :4] = 1e-10 * np.eye(4)
        robots = self.order[1:]
        if isinstance(P0, dict):
            for r in robots:
                k = self.index[r]
                self.P[k : k + 4, k : k + 4] = np.asarray(P0[r], float)
        else:
            P0 = np.asarray(P0, float)
            if P0.shape == (4, 4):
                for r in robots:
                    k = self.index[r]
                    self.P[k : k + 4, k : k + 4] = P0
            elif P0.shape == (n - 4, n - 4):
                self.P[4:n, 4:n] = 0.5 * (P0 + P0.T)
            else:
                raise ValueError(f"P0 must be (4, 4) or ({n - 4}, {n - 4}), got {P0.shape}")
        for r in robots:
            k = self.index[r]
            self.x[k : k + 4] = np.asarray(x0[r], float).reshape(4)

    def _set_scales(self, scales: dict[int, tuple[FloatArray, FloatArray]] | None) -> None:
        if not self.scale_index or scales is None:
            return
        for r, k in self.scale_index.items():
            d, Pd = scales[r]
            self.x[k : k + 2] = np.asarray(d, float).reshape(2)
            self.P[k : k + 2, :] = 0.0
            self.P[:, k : k + 2] = 0.0
            self.P[k : k + 2, k : k + 2] = np.asarray(Pd, float).reshape(2, 2)

    def scale(self, robot_id: int) -> tuple[FloatArray, FloatArray]:
        """(δ_v, δ_ω) (2,) of robot i and their covariance (2, 2) (scale states only)."""
        k = self.scale_index[robot_id]
        return self.x[k : k + 2].copy(), self.P[k : k + 2, k : k + 2].copy()

    def set_input(self, robot_id: int, v: FloatArray, omega: float, q: FloatArray) -> None:
        """Odometry u^i = (v [m/s] (3,), ω [rad/s]) of robot i with noise PSD q (4,)."""
        self.u[robot_id] = np.concatenate([np.asarray(v, float).reshape(3), [omega]])
        self.q[robot_id] = np.asarray(q, float).reshape(4)

    def _blocks(self) -> tuple[np.ndarray, ...]:
        """Per pose block of :attr:`order` (NAV first): its first state row, p (m, 3), θ
        (m,), cos θ, sin θ, the block's input (m, 4) (NAV: zero) and the local input (4,)."""
        m = len(self.order)
        rows = 4 * np.arange(m)
        xb = self.x[: 4 * m].reshape(m, 4)
        uc = self._inputs()
        U = np.zeros((m, 4))
        for b, r in enumerate(self.order):
            if r != NAV:
                U[b] = uc[r]
        th = xb[:, 3]
        return rows, xb[:, :3], th, np.cos(th), np.sin(th), U, np.asarray(uc[self.l], float)

    def _f(self, blocks: tuple[np.ndarray, ...] | None = None) -> FloatArray:
        """The drift f of :meth:`_f_F_G` alone (the midpoint step needs no Jacobians)."""
        rows, p, _, c, s, U, ul = self._blocks() if blocks is None else blocks
        f = np.zeros(len(self.x))
        # R_θ v_i − v_l − ω_l [e_z]× p and ω_i − ω_l per block, all blocks at once
        f[rows] = (c * U[:, 0] - s * U[:, 1]) - ul[0] + ul[3] * p[:, 1]
        f[rows + 1] = (s * U[:, 0] + c * U[:, 1]) - ul[1] - ul[3] * p[:, 0]
        f[rows + 2] = U[:, 2] - ul[2]
        f[rows + 3] = U[:, 3] - ul[3]
        return f

    def _f_F_G(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Drift f (n,), its Jacobian F (n, n) and the input noise map G (n, 4 · robots)
        of eq. (5.1), all pose blocks at once, and the input noise PSD Q."""
        n = len(self.x)
        ids = list(self.u)
        col = {r: 4 * k for k, r in enumerate(ids)}
        m = 4 * len(ids)
        blocks = self._blocks()
        rows, p, _, c, s, U, ul = blocks
        f = self._f(blocks)
        F = np.zeros((n, n))
        G = np.zeros((n, m))
        cl = col[self.l]
        # F: −ω_l [e_z]× on the position block, ∂(R_θ v_i)/∂θ in the heading column
        F[rows, rows + 1] = ul[3]
        F[rows + 1, rows] = -ul[3]
        F[rows, rows + 3] = -s * U[:, 0] - c * U[:, 1]
        F[rows + 1, rows + 3] = c * U[:, 0] - s * U[:, 1]
        # G: the local input (−I, −[e_z]× p, −1) in every block ...
        for a in range(3):
            G[rows + a, cl + a] = -1.0
        G[rows, cl + 3] = p[:, 1]
        G[rows + 1, cl + 3] = -p[:, 0]
        G[rows + 3, cl + 3] = -1.0
        # ... and the block's own robot input (R_θ, 1), not for NAV
        own = np.array([r != NAV for r in self.order])
        rr, sv, cv = rows[own], s[own], c[own]
        cc = np.array([col[r] for r in self.order if r != NAV], dtype=int)
        if rr.size:
            G[rr, cc] = cv
            G[rr, cc + 1] = -sv
            G[rr + 1, cc] = sv
            G[rr + 1, cc + 1] = cv
            G[rr + 2, cc + 2] = 1.0
            G[rr + 3, cc + 3] = 1.0
        if self.scale_index:
            # u_true = (1 + δ) u_odom: f uses the corrected inputs, F gets ∂f/∂δ
            raw_l = self.u[self.l]
            sl = self.scale_index[self.l]
            for r in self.order:
                k = self.index[r]
                p, th = self.x[k : k + 3], self.x[k + 3]
                F[k : k + 3, sl] -= raw_l[:3]
                F[k : k + 3, sl + 1] -= raw_l[3] * (_EZ @ p)
                F[k + 3, sl + 1] -= raw_l[3]
                if r != NAV:
                    si = self.scale_index[r]
                    F[k : k + 3, si] += rot_z(th) @ self.u[r][:3]
                    F[k + 3, si + 1] += self.u[r][3]
        Q = np.diag(np.concatenate([self.q[r] for r in ids]))
        return f, F, G, Q

    def _inputs(self) -> dict[int, FloatArray]:
        """Every robot's input (4,), corrected by its scale estimate when the state has one."""
        if not self.scale_index:
            return self.u
        out = {}
        for r, u in self.u.items():
            k = self.scale_index[r]
            out[r] = np.concatenate([u[:3] * (1.0 + self.x[k]), [u[3] * (1.0 + self.x[k + 1])]])
        return out

    def predict(self, t: float, max_dt: float = 0.1) -> None:
        """Prediction to t [s], eq. (5.1)/(5.3), in steps ≤ max_dt."""
        if self.t is None:
            self.t = t
            return
        while t - self.t > 1e-12:
            dt = min(max_dt, t - self.t)
            f, F, G, Q = self._f_F_G()
            # mean: midpoint rule on the exact kinematics
            x0 = self.x.copy()
            self.x = x0 + 0.5 * dt * f
            f2 = self._f()
            self.x = x0 + dt * f2
            self._wrap_headings()
            Fdt = F * dt
            Phi = np.eye(len(self.x)) + Fdt + 0.5 * Fdt @ Fdt
            Qc = G @ Q @ G.T
            FQ = F @ Qc
            Qd = Qc * dt + 0.5 * (FQ + FQ.T) * dt**2
            for k in self.scale_index.values():
                Qd[k, k] += self.scale_psd * dt
                Qd[k + 1, k + 1] += self.scale_psd * dt
            self.P = Phi @ self.P @ Phi.T + Qd
            self.P = 0.5 * (self.P + self.P.T)
            self.t += dt
        self.t = t

    def correct(
        self, observer: int, target: int, z: FloatArray, R: FloatArray, gate: float | None = None
    ) -> bool:
        """EKF correction, eq. (5.4), with z^{i,j} (3,) [m] in {I} and covariance R (3, 3).

        With ``gate`` (squared Mahalanobis), an innovation beyond it is rejected
        (real data: camera mis-detections). Returns True if applied. Every
        innovation goes to the divergence monitor (:attr:`diverged`).
        """
        n = len(self.x)
        H = np.zeros((3, n))

        def pose(r: int) -> tuple[FloatArray, float]:
            if r == self.l:
                return np.zeros(3), 0.0
            k = self.index[r]
            return self.x[k : k + 3], float(self.x[k + 3])

        pi, thi = pose(observer)
        pj, _ = pose(target)
        Ri = rot_z(thi)
        y = Ri.T @ (pj - pi)
        if target != self.l:
            k = self.index[target]
            H[:, k : k + 3] = Ri.T
        if observer != self.l:
            k = self.index[observer]
            H[:, k : k + 3] = -Ri.T
            H[:, k + 3] = rot_z_derivative(thi).T @ (pj - pi)
        S = H @ self.P @ H.T + R
        nu = np.asarray(z, float) - y
        d2 = float(nu @ np.linalg.solve(S, nu))
        if gate is not None and d2 > gate:
            self.diverged |= self.monitor.record(d2, True)
            return False
        self.diverged |= self.monitor.record(d2, False)
        K = np.linalg.solve(S, H @ self.P).T
        self.x = self.x + K @ nu
        IKH = np.eye(n) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ R @ K.T
        self.P = 0.5 * (self.P + self.P.T)
        self._wrap_headings()
        return True

    def _wrap_headings(self) -> None:
        """Every pose block's heading into (−π, π] (:func:`wrap_angle`, all at once)."""
        hk = [self.index[r] + 3 for r in self.order]
        self.x[hk] = wrap_angle(self.x[hk])

    def estimate(self, robot_id: int) -> tuple[FloatArray, FloatArray]:
        """Pose (4,) and covariance (4, 4) of robot i in {L}."""
        k = self.index[robot_id]
        return self.x[k : k + 4].copy(), self.P[k : k + 4, k : k + 4].copy()
