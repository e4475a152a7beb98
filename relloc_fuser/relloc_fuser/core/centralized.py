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

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from relloc_filters.geometry import rot_z, wrap_angle

FloatArray = NDArray[np.float64]

NAV = 0  #: id used for the navigation frame block {L*}
_EZ = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


@lru_cache(maxsize=64)
def _nis_limit(probability: float, window: int) -> float:
    """χ²_{3·window} quantile at ``probability`` over ``window`` (the monitor's bound; a
    replayed filter copies its monitor at every snapshot, and scipy's ppf costs 0.35 ms)."""
    return float(chi2.ppf(probability, 3 * window)) / window


@dataclass(frozen=True)
class _Layout:
    """Index structure of one team layout (l, block order, input order, state size):
    built once, shared by every filter (and every replayed copy) with that layout.

    ``F_flat``: flat indices into F (n, n) of ``F[rows, rows + 1]``, ``F[rows + 1, rows]``,
    ``F[rows, rows + 3]``, ``F[rows + 1, rows + 3]``; ``G0``: G (n, 4 · robots) with its
    constant entries (the local input's −1s, the own input's z and heading 1s); ``G_flat``:
    flat indices of its variable entries, ``G[rows, c_l + 3]`` = p_y, ``G[rows + 1, c_l + 3]``
    = −p_x, then for the robot blocks ``G[r, c]`` = cos θ, ``G[r, c + 1]`` = −sin θ,
    ``G[r + 1, c]`` = sin θ, ``G[r + 1, c + 1]`` = cos θ (the layout of the dense form,
    eq. 5.1)."""

    n: int
    m: int
    ids: tuple[int, ...]
    rows: NDArray[np.intp]
    eye: FloatArray
    F_flat: NDArray[np.intp]
    G0: FloatArray
    G_flat: NDArray[np.intp]


_LAYOUTS: dict[tuple[int, tuple[int, ...], tuple[int, ...], int], _Layout] = {}


def _layout(l: int, order: tuple[int, ...], ids: tuple[int, ...], n: int) -> _Layout:
    key = (l, order, ids, n)
    lay = _LAYOUTS.get(key)
    if lay is not None:
        return lay
    if len(_LAYOUTS) > 512:
        _LAYOUTS.clear()
    m = len(order)
    rows = 4 * np.arange(m)
    col = {r: 4 * k for k, r in enumerate(ids)}
    mm = 4 * len(ids)
    cl = col[l]
    F_flat = np.concatenate(
        (rows * n + rows + 1, (rows + 1) * n + rows, rows * n + rows + 3, (rows + 1) * n + rows + 3)
    )
    G0 = np.zeros((n, mm))
    for a in range(3):
        G0[rows + a, cl + a] = -1.0
    G0[rows + 3, cl + 3] = -1.0
    rr = rows[1:]  # the robot blocks (order[0] is NAV)
    cc = np.array([col[r] for r in order[1:]], dtype=np.intp)
    if rr.size:
        G0[rr + 2, cc + 2] = 1.0
        G0[rr + 3, cc + 3] = 1.0
    G_flat = np.concatenate(
        (
            rows * mm + cl + 3,
            (rows + 1) * mm + cl + 3,
            rr * mm + cc,
            rr * mm + cc + 1,
            (rr + 1) * mm + cc,
            (rr + 1) * mm + cc + 1,
        )
    )
    eye = np.eye(n)
    for arr in (rows, eye, F_flat, G0, G_flat):
        arr.setflags(write=False)
    lay = _LAYOUTS[key] = _Layout(n, m, ids, rows, eye, F_flat, G0, G_flat)
    return lay


def _inv3(S: FloatArray) -> FloatArray:
    """Inverse of a 3 × 3 matrix by its adjugate in plain floats (numpy's inv costs ≈ 10 µs
    of call overhead on 3 × 3; equal to it to rounding for the well-conditioned innovation
    covariances here, S ≥ R); falls back to numpy for a (near-)singular S."""
    (a, b, c), (d, e, f), (g, h, i) = S.tolist()
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    if not abs(det) > 1e-300:
        return np.asarray(np.linalg.inv(S), dtype=np.float64)
    r = 1.0 / det
    return np.array(
        (
            (A * r, (c * h - b * i) * r, (b * f - c * e) * r),
            (B * r, (a * i - c * g) * r, (c * d - a * f) * r),
            (C * r, (b * g - a * h) * r, (a * e - b * d) * r),
        )
    )


_COLUMNS: dict[tuple[int, int], NDArray[np.intp]] = {}


def _columns(kt: int, ko: int) -> NDArray[np.intp]:
    """State columns a sighting's H touches: the target's position (kt..kt+2, kt ≥ 0),
    then the observer's pose (ko..ko+3, ko ≥ 0); −1: the block is robot l (no state)."""
    cols = _COLUMNS.get((kt, ko))
    if cols is None:
        c = ([kt, kt + 1, kt + 2] if kt >= 0 else []) + (
            [ko, ko + 1, ko + 2, ko + 3] if ko >= 0 else []
        )
        cols = _COLUMNS[(kt, ko)] = np.array(c, dtype=np.intp)
        cols.setflags(write=False)
    return cols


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
        self._limit = _nis_limit(float(self.nis_probability), int(self.window))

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
            or (full and math.fsum(self.nis) / self.window > self._limit)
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

    def _layout(self) -> _Layout:
        return _layout(self.l, tuple(self.order), tuple(self.u), len(self.x))

    def _blocks(self, lay: _Layout | None = None) -> tuple[np.ndarray, ...]:
        """Per pose block of :attr:`order` (NAV first): its first state row, p (m, 3), θ
        (m,), cos θ, sin θ, the block's input (m, 4) (NAV: zero) and the local input (4,)."""
        lay = lay or self._layout()
        m = lay.m
        xb = self.x[: 4 * m].reshape(m, 4)
        uc = self._inputs()
        U = np.zeros((m, 4))
        if m > 1:
            U[1:] = [uc[r] for r in self.order[1:]]
        th = xb[:, 3]
        return lay.rows, xb[:, :3], th, np.cos(th), np.sin(th), U, np.asarray(uc[self.l], float)

    def _f(self, blocks: tuple[np.ndarray, ...] | None = None) -> FloatArray:
        """The drift f of :meth:`_f_F_G` alone (the midpoint step needs no Jacobians)."""
        _, p, _, c, s, U, ul = self._blocks() if blocks is None else blocks
        m = len(c)
        f = np.zeros(len(self.x))
        fb = f[: 4 * m].reshape(m, 4)
        # R_θ v_i − v_l − ω_l [e_z]× p and ω_i − ω_l per block, all blocks at once
        fb[:, 0] = (c * U[:, 0] - s * U[:, 1]) - ul[0] + ul[3] * p[:, 1]
        fb[:, 1] = (s * U[:, 0] + c * U[:, 1]) - ul[1] - ul[3] * p[:, 0]
        fb[:, 2] = U[:, 2] - ul[2]
        fb[:, 3] = U[:, 3] - ul[3]
        return f

    def _f_F_G(
        self, lay: _Layout | None = None, blocks: tuple[np.ndarray, ...] | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Drift f (n,), its Jacobian F (n, n) and the input noise map G (n, 4 · robots)
        of eq. (5.1), all pose blocks at once, and the input noise PSD: the diagonal of Q
        (4 · robots,), in the order of :attr:`u` (Q = diag of it).

        F and G are written at flat indices computed once per team layout (:class:`_Layout`):
        ``F[rows, rows + 1]`` etc. as fancy-indexed assignments cost ≈ 10 numpy calls more
        per step (the relay filter predicts ≈ 100 steps a second per replayed second)."""
        lay = lay or self._layout()
        n = lay.n
        blocks = blocks or self._blocks(lay)
        _, p, _, c, s, U, ul = blocks
        f = self._f(blocks)
        F = np.zeros((n, n))
        # F: −ω_l [e_z]× on the position block, ∂(R_θ v_i)/∂θ in the heading column
        F.reshape(-1)[lay.F_flat] = np.concatenate(
            (
                np.full(lay.m, ul[3]),
                np.full(lay.m, -ul[3]),
                -s * U[:, 0] - c * U[:, 1],
                c * U[:, 0] - s * U[:, 1],
            )
        )
        # G: the local input (−I, −[e_z]× p, −1) in every block (constant part in the
        # template) and the block's own robot input (R_θ, 1), not for NAV
        G = lay.G0.copy()
        G.reshape(-1)[lay.G_flat] = np.concatenate((p[:, 1], -p[:, 0], c[1:], -s[1:], s[1:], c[1:]))
        if self.scale_index:
            # u_true = (1 + δ) u_odom: f uses the corrected inputs, F gets ∂f/∂δ
            raw_l = self.u[self.l]
            sl = self.scale_index[self.l]
            for r in self.order:
                k = self.index[r]
                pk, th = self.x[k : k + 3], self.x[k + 3]
                F[k : k + 3, sl] -= raw_l[:3]
                F[k : k + 3, sl + 1] -= raw_l[3] * (_EZ @ pk)
                F[k + 3, sl + 1] -= raw_l[3]
                if r != NAV:
                    si = self.scale_index[r]
                    F[k : k + 3, si] += rot_z(th) @ self.u[r][:3]
                    F[k + 3, si + 1] += self.u[r][3]
        q = np.concatenate([self.q[r] for r in lay.ids])
        return f, F, G, q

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
        lay = self._layout()
        while t - self.t > 1e-12:
            dt = min(max_dt, t - self.t)
            blocks = self._blocks(lay)
            f, F, G, q = self._f_F_G(lay, blocks)
            # mean: midpoint rule on the exact kinematics
            x0 = self.x
            self.x = x0 + 0.5 * dt * f
            if self.scale_index:
                f2 = self._f()  # the corrected inputs depend on the midpoint's scales
            else:
                _, _, _, _, _, U, ul = blocks
                m = lay.m
                th = self.x[3 : 4 * m : 4]
                f2 = self._f(
                    (
                        lay.rows,
                        self.x[: 4 * m].reshape(m, 4)[:, :3],
                        th,
                        np.cos(th),
                        np.sin(th),
                        U,
                        ul,
                    )
                )
            self.x = x0 + dt * f2
            self._wrap_headings()
            Fdt = F * dt
            Phi = lay.eye + Fdt + 0.5 * Fdt @ Fdt
            Qc = (G * q) @ G.T  # G Q Gᵀ, Q diagonal
            FQ = F @ Qc
            Qd = Qc * dt + 0.5 * (FQ + FQ.T) * dt**2
            for k in self.scale_index.values():
                Qd[k, k] += self.scale_psd * dt
                Qd[k + 1, k + 1] += self.scale_psd * dt
            P = Phi @ self.P @ Phi.T + Qd
            self.P = 0.5 * (P + P.T)
            self.t += dt
        self.t = t

    def correct(
        self, observer: int, target: int, z: FloatArray, R: FloatArray, gate: float | None = None
    ) -> bool:
        """EKF correction, eq. (5.4), with z^{i,j} (3,) [m] in {I} and covariance R (3, 3).

        With ``gate`` (squared Mahalanobis), an innovation beyond it is rejected
        (real data: camera mis-detections). Returns True if applied. Every
        innovation goes to the divergence monitor (:attr:`diverged`).

        H is nonzero only in the columns of the two pose blocks (the observer's
        position and heading, the target's position), so the gain is built from
        those ≤ 7 columns of P: P Hᵀ = P[:, c] H_cᵀ, S = H_c (P Hᵀ)[c] + R, and the
        Joseph form (I − KH) P (I − KH)ᵀ + K R Kᵀ is applied expanded,
        P − A − Aᵀ + K S Kᵀ with A = K (P Hᵀ)ᵀ (the same matrix: H P Hᵀ + R = S), with
        no n × n identity or n × n product with H (test_centralized_lean: equal to
        the dense form to 1e-12).
        """
        x = self.x
        l = self.l
        if observer == l:
            ko = -1
            pix = piy = piz = thi = 0.0
        else:
            ko = self.index[observer]
            pix, piy, piz, thi = x[ko : ko + 4].tolist()
        if target == l:
            kt = -1
            pjx = pjy = pjz = 0.0
        else:
            kt = self.index[target]
            pjx, pjy, pjz = x[kt : kt + 3].tolist()
        c, s = math.cos(thi), math.sin(thi)
        dx, dy, dz = pjx - pix, pjy - piy, pjz - piz
        # y = R_θiᵀ (p_j − p_i); its Jacobian: R_θiᵀ for p_j, −R_θiᵀ for p_i,
        # (dR_θi/dθ)ᵀ (p_j − p_i) for θ_i
        cols = _columns(kt, ko)
        hrow = ([c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]) if kt >= 0 else ([], [], [])
        Hl = (
            [*hrow[0], -c, -s, 0.0, -s * dx + c * dy],
            [*hrow[1], s, -c, 0.0, -c * dx - s * dy],
            [*hrow[2], 0.0, 0.0, -1.0, 0.0],
        ) if ko >= 0 else hrow  # fmt: skip
        H = np.array(Hl)
        PHt = self.P[:, cols] @ H.T
        S = H @ PHt[cols] + R
        z0, z1, z2 = np.asarray(z, float).tolist()
        n0, n1, n2 = z0 - (c * dx + s * dy), z1 - (-s * dx + c * dy), z2 - dz
        nu = np.array((n0, n1, n2))
        Si = _inv3(S)
        d2 = float(nu @ Si @ nu)
        if gate is not None and d2 > gate:
            self.diverged |= self.monitor.record(d2, True)
            return False
        self.diverged |= self.monitor.record(d2, False)
        K = PHt @ Si.T
        self.x = x + K @ nu
        A = K @ PHt.T
        P = self.P - A - A.T + (K @ S) @ K.T
        self.P = 0.5 * (P + P.T)
        self._wrap_headings()
        return True

    def _wrap_headings(self) -> None:
        """Every pose block's heading into (−π, π] (:func:`wrap_angle`, all at once)."""
        hk = slice(3, 4 * len(self.order), 4)
        self.x[hk] = wrap_angle(self.x[hk])

    def estimate(self, robot_id: int) -> tuple[FloatArray, FloatArray]:
        """Pose (4,) and covariance (4, 4) of robot i in {L}."""
        k = self.index[robot_id]
        return self.x[k : k + 4].copy(), self.P[k : k + 4, k : k + 4].copy()
