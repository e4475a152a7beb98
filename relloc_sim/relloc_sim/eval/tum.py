"""TUM trajectory files for ``evo`` (``evo_ape tum truth.txt est.txt``).

One line per pose: ``timestamp tx ty tz qx qy qz qw`` (seconds, metres, Hamilton
quaternion with the scalar *last*, as the TUM RGB-D benchmark defines it). For a
relative pose series the trajectory is the target's pose in the observer's
frame {L*}; the quaternion is the yaw θ about +z.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from relloc_sim.eval.series import EstimateSeries, TruthSeries


def tum_lines(t: ArrayLike, p: ArrayLike, theta: ArrayLike) -> list[str]:
    """TUM lines of poses (N,) t [s], (N, 3) p [m], (N,) θ [rad]."""
    t = np.asarray(t, dtype=float)
    p = np.asarray(p, dtype=float).reshape(-1, 3)
    th = np.asarray(theta, dtype=float)
    qz, qw = np.sin(th / 2.0), np.cos(th / 2.0)
    return [
        f'{t[k]:.9f} {p[k, 0]:.6f} {p[k, 1]:.6f} {p[k, 2]:.6f} 0 0 {qz[k]:.9f} {qw[k]:.9f}'
        for k in range(t.size)
    ]


def last_per_stamp(t: ArrayLike) -> np.ndarray:
    """Indices of the last sample of each stamp of non-decreasing times ``t`` (N,).

    An estimator may publish twice at one (simulated) stamp; a TUM trajectory has
    one pose per timestamp (``evo`` rejects repeated ones), the latest.
    """
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return np.zeros(0, dtype=int)
    return np.flatnonzero(np.append(np.diff(t) > 0.0, True))


def write_tum(path: str | Path, series: EstimateSeries | TruthSeries) -> Path:
    """Write ``series`` as a TUM file, one pose per stamp; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    k = last_per_stamp(series.t)
    lines = tum_lines(series.t[k], series.p[k], series.theta[k])
    path.write_text('\n'.join(lines) + ('\n' if lines else ''))
    return path


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a TUM file written by :func:`write_tum` (planar yaw): t (N,), p (N, 3), θ (N,)."""
    a = np.loadtxt(path, comments='#', ndmin=2)
    if a.size == 0:
        return np.zeros(0), np.zeros((0, 3)), np.zeros(0)
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    theta = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy**2 + qz**2))
    return a[:, 0], a[:, 1:4], theta
