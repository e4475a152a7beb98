"""The lean CentralizedEKF (block-sparse correction, layout-cached prediction) equals the
dense textbook form of §5.2 (eq. 5.3/5.4) to rounding, on a seeded 5-robot stream.

The reference below is the dense implementation the filter had before (3 × n H, n × n
identity and Joseph product, F and G assembled by fancy indexing, Q as a diagonal
matrix); both filters get the same inputs, sightings (l as observer and as target,
some gated) and steps, with and without odometry scale states.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from relloc_filters.geometry import rot_z, rot_z_derivative
from relloc_fuser.core.centralized import NAV, CentralizedEKF


def _dense_F_G(e: CentralizedEKF) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n = len(e.x)
    ids = list(e.u)
    col = {r: 4 * k for k, r in enumerate(ids)}
    G = np.zeros((n, 4 * len(ids)))
    F = np.zeros((n, n))
    uc = e._inputs()
    ul = uc[e.l]
    f = np.zeros(n)
    cl = col[e.l]
    for r in e.order:
        k = e.index[r]
        p, th = e.x[k : k + 3], e.x[k + 3]
        ui = np.zeros(4) if r == NAV else uc[r]
        Rt = rot_z(th)
        f[k : k + 3] = Rt @ ui[:3] - ul[:3] - ul[3] * np.array([-p[1], p[0], 0.0])
        f[k + 3] = ui[3] - ul[3]
        F[k, k + 1], F[k + 1, k] = ul[3], -ul[3]
        F[k : k + 3, k + 3] = rot_z_derivative(th) @ ui[:3]
        G[k : k + 3, cl : cl + 3] = -np.eye(3)
        G[k : k + 3, cl + 3] = -np.array([-p[1], p[0], 0.0])
        G[k + 3, cl + 3] = -1.0
        if r != NAV:
            G[k : k + 3, col[r] : col[r] + 3] = Rt
            G[k + 3, col[r] + 3] = 1.0
    if e.scale_index:
        raw_l = e.u[e.l]
        sl = e.scale_index[e.l]
        ez = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        for r in e.order:
            k = e.index[r]
            p, th = e.x[k : k + 3], e.x[k + 3]
            F[k : k + 3, sl] -= raw_l[:3]
            F[k : k + 3, sl + 1] -= raw_l[3] * (ez @ p)
            F[k + 3, sl + 1] -= raw_l[3]
            if r != NAV:
                si = e.scale_index[r]
                F[k : k + 3, si] += rot_z(th) @ e.u[r][:3]
                F[k + 3, si + 1] += e.u[r][3]
    Q = np.diag(np.concatenate([e.q[r] for r in ids]))
    return f, F, G, Q


def _dense_f(e: CentralizedEKF) -> np.ndarray:
    return _dense_F_G(e)[0]


def _dense_predict(e: CentralizedEKF, t: float, max_dt: float = 0.1) -> None:
    assert e.t is not None
    while t - e.t > 1e-12:
        dt = min(max_dt, t - e.t)
        f, F, G, Q = _dense_F_G(e)
        x0 = e.x.copy()
        e.x = x0 + 0.5 * dt * f
        e.x = x0 + dt * _dense_f(e)
        e._wrap_headings()
        Phi = np.eye(len(e.x)) + F * dt + 0.5 * (F * dt) @ (F * dt)
        Qc = G @ Q @ G.T
        Qd = Qc * dt + 0.5 * (F @ Qc + (F @ Qc).T) * dt**2
        for k in e.scale_index.values():
            Qd[k, k] += e.scale_psd * dt
            Qd[k + 1, k + 1] += e.scale_psd * dt
        e.P = Phi @ e.P @ Phi.T + Qd
        e.P = 0.5 * (e.P + e.P.T)
        e.t += dt
    e.t = t


def _dense_correct(
    e: CentralizedEKF, i: int, j: int, z: np.ndarray, R: np.ndarray, gate: float
) -> bool:
    n = len(e.x)
    H = np.zeros((3, n))

    def pose(r: int) -> tuple[np.ndarray, float]:
        if r == e.l:
            return np.zeros(3), 0.0
        k = e.index[r]
        return e.x[k : k + 3], float(e.x[k + 3])

    pi, thi = pose(i)
    pj, _ = pose(j)
    y = rot_z(thi).T @ (pj - pi)
    if j != e.l:
        H[:, e.index[j] : e.index[j] + 3] = rot_z(thi).T
    if i != e.l:
        k = e.index[i]
        H[:, k : k + 3] = -rot_z(thi).T
        H[:, k + 3] = rot_z_derivative(thi).T @ (pj - pi)
    S = H @ e.P @ H.T + R
    nu = z - y
    d2 = float(nu @ np.linalg.solve(S, nu))
    e.diverged |= e.monitor.record(d2, d2 > gate)
    if d2 > gate:
        return False
    K = np.linalg.solve(S, H @ e.P).T
    e.x = e.x + K @ nu
    IKH = np.eye(n) - K @ H
    e.P = IKH @ e.P @ IKH.T + K @ R @ K.T
    e.P = 0.5 * (e.P + e.P.T)
    e._wrap_headings()
    return True


@pytest.mark.parametrize("scales", [False, True])
def test_lean_filter_equals_dense_form(scales: bool) -> None:
    rng = np.random.default_rng(7)
    ids = [1, 2, 3, 4, 5]
    x0 = {r: np.array([2.0 * np.cos(r), 2.0 * np.sin(r), 0.1 * r, 0.7 * r - 2.0]) for r in ids[1:]}
    sc = {r: (np.array([0.05, -0.08]), np.diag([0.01, 0.01])) for r in ids} if scales else None
    lean = CentralizedEKF(1, ids, x0, np.diag([0.04, 0.04, 0.01, 0.05]), scales=sc, scale_psd=1e-4)
    lean.t = 0.0
    dense = copy.deepcopy(lean)
    n_gated = n_fused = 0
    t = 0.0
    for step in range(150):
        if step % 3 == 0:
            r = int(rng.choice(ids))
            v, w = rng.normal(0.0, 0.3, 3), float(rng.normal(0.0, 0.3))
            q = np.array([1e-4, 2e-4, 5e-5, 1e-6]) * rng.uniform(0.5, 2.0)
            for e in (lean, dense):
                e.set_input(r, v, w, q)
        t += float(rng.uniform(0.001, 0.15))
        lean.predict(t, max_dt=0.05)
        _dense_predict(dense, t, max_dt=0.05)
        for _ in range(int(rng.integers(0, 4))):
            i, j = (int(a) for a in rng.choice(ids, 2, replace=False))
            xi = np.zeros(4) if i == 1 else dense.x[dense.index[i] : dense.index[i] + 4]
            xj = np.zeros(4) if j == 1 else dense.x[dense.index[j] : dense.index[j] + 4]
            z = rot_z(xi[3]).T @ (xj[:3] - xi[:3]) + rng.normal(0.0, 0.05, 3)
            if rng.uniform() < 0.1:
                z = z + 1.0  # gated
            A = rng.normal(0.0, 0.03, (3, 3))
            R = A @ A.T + 1e-3 * np.eye(3)
            ok = lean.correct(i, j, z, R, gate=16.0)
            assert ok == _dense_correct(dense, i, j, z, R, 16.0)
            n_fused += ok
            n_gated += not ok
        scale = max(1.0, float(np.max(np.abs(dense.P))))
        assert np.max(np.abs(lean.x - dense.x)) < 1e-9
        assert np.max(np.abs(lean.P - dense.P)) < 1e-12 * scale
        assert lean.diverged == dense.diverged
    assert n_fused > 100 and n_gated > 5
