"""Global track registration, Algorithm 1, thesis §5.3.5.

RANSAC binary registration of the local track set T^l and one communicated
set T^i: find the pose x̃^{l,i} = (p̃, θ̃) of frame {I} in {L} such that the
positions of matching tracks (same robot id A_r) agree,
p^{l,r} ≈ p̃ + R_θ̃ p^{i,r}. Both sets are augmented with their frame
origins (a track at 0 with A_r = l in T^l and A_r = i in T^i), so a mutual
pair — l sees i and i sees l — is already two correspondences.

Hypothesis from two correspondences (v1 ↔ v3, v2 ↔ v4), step 2.2::

    θ̃ = atan2(p_v12) − atan2(p_v34),   p̃ = p_v2 − R_θ̃ p_v4

with p_v12 = p_v2 − p_v1, p_v34 = p_v4 − p_v3 (horizontal components for the
angles; the z row of p̃ follows from the same equation since R_θ̃ keeps z).

Decisions where the thesis is vague:

* Step 2.1 requires ``||p_v1 − p_v2|| = ||p_v3 − p_v4||``; we accept the
  pair when the horizontal lengths differ by less than ``distance_tol`` and
  the horizontal baseline is at least ``min_baseline`` (a short baseline makes
  θ̃ ill-conditioned).
* Inliers are correspondences whose transformed positions agree within a
  Mahalanobis gate on P_a + R P_b Rᵀ + tol² I; each robot id counts once.
* The thesis accepts "more than two inliers". With the origins added a
  two-robot team has exactly two correspondences, and the two-correspondence
  solution is exact once the distance check passed, so ``min_inliers``
  defaults to 2 (the hypothesis pair itself); any further common robot must
  then agree or the hypothesis loses to one it does agree with.
* Iterations are bounded: all putative pairs when there are at most
  ``max_iterations`` of them, else ``max_iterations`` seeded random samples.
  A failed registration is simply re-attempted at the next exchange.
* The covariance of x̃ (needed to create tracks of robots the local robot has
  never seen) is propagated to first order from the position covariances of
  the four sampled tracks (analytic Jacobian of the closed form, 12 inputs;
  a test checks it against the numerical one).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import rot_z

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RegPoint:
    """A track position used for registration: robot id, p (3,) [m], its covariance (3, 3)."""

    robot_id: int
    p: FloatArray
    P: FloatArray
    key: int = -1  # index of the track in its set (−1 for the frame origin)


@dataclass(frozen=True)
class Registration:
    """A registration solution x̃^{l,i} = (p̃, θ̃) (4,), its covariance (4, 4), inliers."""

    pose: FloatArray
    P: FloatArray
    inliers: tuple[tuple[int, int], ...]  # (local key, communicated key) pairs
    inlier_robots: frozenset[int]
    residual: float


_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """Scalar :func:`relloc_filters.geometry.wrap_angle` (same formula, no array round trip)."""
    return math.pi - (math.pi - a) % _TWO_PI


def _closed_form(p1: FloatArray, p2: FloatArray, p3: FloatArray, p4: FloatArray) -> FloatArray:
    """Step 2.2: x̃ = (p̃, θ̃) (4,) from the correspondences p1 ↔ p3, p2 ↔ p4."""
    d12 = p2 - p1
    d34 = p4 - p3
    th = _wrap(math.atan2(d12[1], d12[0]) - math.atan2(d34[1], d34[0]))
    pt = p2 - rot_z(th) @ p4
    return np.array([pt[0], pt[1], pt[2], th])


def _closed_form_jacobian(
    p1: FloatArray, p2: FloatArray, p3: FloatArray, p4: FloatArray, th: float
) -> FloatArray:
    """∂x̃/∂(p1, p2, p3, p4) (4, 12) of :func:`_closed_form`, analytically.

    With ∂atan2(y, x)/∂(x, y) = (−y, x)/(x² + y²):
    ∂θ̃/∂p2 = −∂θ̃/∂p1 = (−y12, x12, 0)/|d12|²,
    ∂θ̃/∂p4 = −∂θ̃/∂p3 = −(−y34, x34, 0)/|d34|², and from p̃ = p2 − R_θ̃ p4:
    ∂p̃/∂p_k = δ_k2 I − δ_k4 R_θ̃ − (R′_θ̃ p4) ∂θ̃/∂p_k.
    """
    d12 = p2 - p1
    d34 = p4 - p3
    g12 = np.array([-d12[1], d12[0], 0.0]) / float(d12[0] ** 2 + d12[1] ** 2)
    g34 = np.array([-d34[1], d34[0], 0.0]) / float(d34[0] ** 2 + d34[1] ** 2)
    c, s = math.cos(th), math.sin(th)
    dRp4 = np.array([-s * p4[0] - c * p4[1], c * p4[0] - s * p4[1], 0.0])  # R′_θ p4
    J = np.zeros((4, 12))
    J[3, 0:3], J[3, 3:6], J[3, 6:9], J[3, 9:12] = -g12, g12, g34, -g34
    J[:3, :] = -np.outer(dRp4, J[3, :])
    J[:3, 3:6] += np.eye(3)
    J[:3, 9:12] -= rot_z(th)
    return J


def _closed_form_cov(pts: list[RegPoint], pose: FloatArray) -> FloatArray:
    """First-order covariance (4, 4) of x̃ from the position covariances of the 4 sampled points."""
    J = _closed_form_jacobian(pts[0].p, pts[1].p, pts[2].p, pts[3].p, float(pose[3]))
    P = np.zeros((4, 4))
    for n, q in enumerate(pts):
        Jn = J[:, 3 * n : 3 * n + 3]
        P += Jn @ q.P @ Jn.T
    return 0.5 * (P + P.T) + 1e-9 * np.eye(4)


def ransac_register(
    local: list[RegPoint],
    comm: list[RegPoint],
    rng: np.random.Generator,
    max_iterations: int = 60,
    distance_tol: float = 0.2,
    min_inliers: int = 2,
    min_baseline: float = 0.3,
    gate2: float = 11.34,
) -> list[Registration]:
    """Algorithm 1 step 2-3: independent registration solutions, best first.

    Args:
        local: positions of T^l in {L} incl. the origin of {L} (robot id l).
        comm: positions of T^i in {I} incl. the origin of {I} (robot id i).
        rng: seeded generator for the sampling.
        gate2: squared-Mahalanobis inlier gate (default χ²_3 at 0.99).

    Returns:
        Solutions with at least ``min_inliers`` distinct inlier robots, the
        most supported first; solutions closer than (distance_tol, 0.1 rad) to
        a better one are dropped (step 3, "independent solutions").
    """
    corr = [(a, b) for a in local for b in comm if a.robot_id == b.robot_id]
    pairs = [
        (c1, c2) for c1, c2 in itertools.combinations(corr, 2) if c1[0].robot_id != c2[0].robot_id
    ]
    if not pairs:
        return []
    if len(pairs) > max_iterations:
        idx = rng.choice(len(pairs), size=max_iterations, replace=False)
        pairs = [pairs[int(k)] for k in idx]
    tol2 = distance_tol**2
    # the correspondences as arrays: positions (K, 3) and covariances (K, 3, 3)
    A = np.array([a.p for a, _ in corr])
    B = np.array([b.p for _, b in corr])
    PA = np.array([a.P for a, _ in corr]) + tol2 * np.eye(3)
    PB = np.array([b.P for _, b in corr])
    rid = [a.robot_id for a, _ in corr]
    keys = [(a.key, b.key) for a, b in corr]
    sols: list[Registration] = []
    for (a1, b1), (a2, b2) in pairs:
        d12 = (a2.p - a1.p)[:2]
        d34 = (b2.p - b1.p)[:2]
        n12, n34 = math.hypot(d12[0], d12[1]), math.hypot(d34[0], d34[1])
        if min(n12, n34) < min_baseline or abs(n12 - n34) > distance_tol:
            continue
        pose = _closed_form(a1.p, a2.p, b1.p, b2.p)
        R = rot_z(pose[3])
        # inlier test of every correspondence at once: e = p_a − (p̃ + R p_b),
        # S = P_a + R P_b Rᵀ + tol² I
        E = A - (pose[:3] + B @ R.T)
        S = PA + R @ PB @ R.T
        d2s = np.einsum("ki,ki->k", E, np.linalg.solve(S, E[:, :, None])[:, :, 0])
        inl: list[tuple[int, int]] = []
        robots: set[int] = set()
        res = 0.0
        for k in np.flatnonzero(d2s < gate2):
            if rid[k] not in robots:
                inl.append(keys[k])
                robots.add(rid[k])
                res += float(d2s[k])
        if len(robots) < min_inliers:
            continue
        P = _closed_form_cov([a1, a2, b1, b2], pose)
        sols.append(Registration(pose, P, tuple(inl), frozenset(robots), res))
    sols.sort(key=lambda s: (-len(s.inlier_robots), s.residual))
    out: list[Registration] = []
    for s in sols:
        dup = any(
            np.linalg.norm(s.pose[:3] - o.pose[:3]) < distance_tol
            and abs(_wrap(s.pose[3] - o.pose[3])) < 0.1
            for o in out
        )
        if not dup:
            out.append(s)
    return out
