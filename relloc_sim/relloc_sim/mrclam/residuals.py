"""Range/bearing residuals of MRCLAM measurements against Vicon ground truth.

For a measurement by observer l of subject j at time t, with Vicon poses
(x_l, y_l, θ_l) and the target position (x_j, y_j) (a robot's Vicon track or a
surveyed landmark), both in ``world``::

    r_true = ||p_j - p_l||,           α_true = wrap(atan2(y_j - y_l, x_j - x_l) - θ_l)
    e_r    = r_meas - r_true  [m],    e_α    = wrap(α_meas - α_true)  [rad]

Outliers (camera mis-detections, occlusions) are residuals farther than
``k`` robust standard deviations (1.4826 · MAD) from the median in range *or*
bearing; the noise figures of the importer are the standard deviations of the
inliers.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from relloc_filters.geometry import wrap_angle
from relloc_sim.mrclam.loader import (
    LANDMARK_SUBJECTS,
    ROBOT_SUBJECTS,
    MrclamDataset,
)

#: 1.4826 · MAD estimates σ for Gaussian data.
MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class Residuals:
    """Per-measurement residuals (all arrays of shape (M,)).

    Attributes:
        t: measurement time [s]; observer, target: subject numbers;
        range_true [m]; range_res e_r [m]; bearing_res e_α [rad] in (-π, π];
        bearing_meas: the measured bearing α [rad] (where the target was in the image).
    """

    t: NDArray[np.float64]
    observer: NDArray[np.int64]
    target: NDArray[np.int64]
    range_true: NDArray[np.float64]
    range_res: NDArray[np.float64]
    bearing_res: NDArray[np.float64]
    bearing_meas: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass(frozen=True)
class ResidualStats:
    """Summary of :class:`Residuals`.

    Units: range fields [m], bearing fields [rad]. ``*_sigma_robust`` is 1.4826·MAD;
    ``*_std_inlier`` the standard deviation after removing outliers.
    """

    n_measurements: int
    n_evaluated: int
    range_mean: float
    range_std: float
    range_median: float
    range_median_abs: float
    range_sigma_robust: float
    range_std_inlier: float
    bearing_mean: float
    bearing_std: float
    bearing_median: float
    bearing_median_abs: float
    bearing_sigma_robust: float
    bearing_std_inlier: float
    outlier_fraction: float
    outlier_k: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _target_tracks(ds: MrclamDataset, kind: str) -> list[int]:
    if kind == 'robots':
        return [s for s in ROBOT_SUBJECTS if s in ds.robots]
    if kind == 'landmarks':
        return [s for s in LANDMARK_SUBJECTS if s in ds.landmarks]
    raise ValueError(f"kind must be 'robots' or 'landmarks', got {kind!r}")


def compute_residuals(ds: MrclamDataset, kind: str = 'robots', max_gap: float = 0.1) -> Residuals:
    """Residuals of every robot-to-robot (``kind='robots'``) or landmark measurement.

    Measurements whose observer or target Vicon pose is not available within
    ``max_gap`` [s] are left out (counted in :func:`residual_stats` as not evaluated).
    """
    targets = set(_target_tracks(ds, kind))
    cols: dict[str, list[NDArray[Any]]] = {k: [] for k in Residuals.__dataclass_fields__}
    for obs_id, obs in ds.robots.items():
        sel = np.isin(obs.meas_subject, list(targets)) & (obs.meas_subject != obs_id)
        t = obs.meas_t[sel]
        subj = obs.meas_subject[sel]
        p_l, th_l, ok_l = obs.truth_at(t, max_gap)
        p_j = np.zeros_like(p_l)
        ok_j = np.zeros(t.size, dtype=bool)
        for j in np.unique(subj):
            m = subj == j
            if kind == 'robots':
                xy, _, ok = ds.robots[int(j)].truth_at(t[m], max_gap)
            else:
                x, y = ds.landmarks[int(j)][:2]
                xy, ok = np.tile([x, y], (int(m.sum()), 1)), np.ones(int(m.sum()), dtype=bool)
            p_j[m], ok_j[m] = xy, ok
        ok = ok_l & ok_j
        d = p_j - p_l
        r_true = np.hypot(d[:, 0], d[:, 1])
        a_true = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - th_l)
        cols['t'].append(t[ok])
        cols['observer'].append(np.full(int(ok.sum()), obs_id, dtype=np.int64))
        cols['target'].append(subj[ok])
        cols['range_true'].append(r_true[ok])
        cols['range_res'].append(obs.meas_range[sel][ok] - r_true[ok])
        cols['bearing_res'].append(wrap_angle(obs.meas_bearing[sel][ok] - a_true[ok]))
        cols['bearing_meas'].append(wrap_angle(obs.meas_bearing[sel][ok]))
    arrays: dict[str, Any] = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
    order = np.argsort(arrays['t'], kind='stable')
    return Residuals(**{k: v[order] for k, v in arrays.items()})


def count_measurements(ds: MrclamDataset, kind: str = 'robots') -> int:
    """Number of measurements of the given kind (before truth availability)."""
    targets = _target_tracks(ds, kind)
    return int(
        sum(
            int((np.isin(r.meas_subject, targets) & (r.meas_subject != i)).sum())
            for i, r in ds.robots.items()
        )
    )


def outlier_mask(res: Residuals, k: float = 5.0) -> NDArray[np.bool_]:
    """True where range or bearing residual is > k robust σ from its median."""
    mask = np.zeros(len(res), dtype=bool)
    for e in (res.range_res, res.bearing_res):
        med = np.median(e)
        sigma = MAD_TO_SIGMA * np.median(np.abs(e - med))
        mask |= np.abs(e - med) > k * max(sigma, 1e-9)
    return mask


def residual_stats(
    res: Residuals, n_measurements: int | None = None, k: float = 5.0
) -> ResidualStats:
    """Mean, spread, robust spread and outlier fraction of ``res``.

    Args:
        res: residuals (must not be empty).
        n_measurements: measurements before truth selection (default ``len(res)``).
        k: outlier gate in robust standard deviations.
    """
    if len(res) == 0:
        raise ValueError('no residuals to summarise')
    out = outlier_mask(res, k)
    inl = ~out

    def robust(e: NDArray[np.float64]) -> float:
        return float(MAD_TO_SIGMA * np.median(np.abs(e - np.median(e))))

    er, ea = res.range_res, res.bearing_res
    return ResidualStats(
        n_measurements=int(n_measurements if n_measurements is not None else len(res)),
        n_evaluated=len(res),
        range_mean=float(np.mean(er)),
        range_std=float(np.std(er)),
        range_median=float(np.median(er)),
        range_median_abs=float(np.median(np.abs(er))),
        range_sigma_robust=robust(er),
        range_std_inlier=float(np.std(er[inl])),
        bearing_mean=float(np.mean(ea)),
        bearing_std=float(np.std(ea)),
        bearing_median=float(np.median(ea)),
        bearing_median_abs=float(np.median(np.abs(ea))),
        bearing_sigma_robust=robust(ea),
        bearing_std_inlier=float(np.std(ea[inl])),
        outlier_fraction=float(out.mean()),
        outlier_k=float(k),
    )
