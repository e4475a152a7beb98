"""BROAD trial loader and evaluation (Laidig et al., Data 6(7), 2021, CC BY 4.0).

Each ``*.mat`` trial holds ``imu_gyr`` [rad/s], ``imu_acc`` [m/s²], ``imu_mag`` [µT]
(N x 3, body frame), ``opt_quat`` (N x 4, wxyz, optical reference, may contain NaN),
``sampling_rate`` [Hz] and ``movement`` (N x 1 mask of the scored samples).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np
import scipy.io

from relloc_filters.core.attitude.base import AttitudeFilter
from relloc_filters.core.attitude.evaluate import FilterRun, attitude_errors, run_filter
from relloc_filters.core.attitude.model import AttitudeNoise, FloatArray


@dataclass(frozen=True)
class BroadTrial:
    """One BROAD trial (optionally a segment/decimation of it)."""

    name: str
    t: FloatArray
    gyro: FloatArray
    acc: FloatArray
    mag: FloatArray
    q_ref: FloatArray
    movement: FloatArray
    sampling_rate: float
    groups: tuple[str, ...] = ()


#: The variables read from a trial file; any other (e.g. the trailing ``info`` text, which
#: is truncated in some copies) is never decoded.
TRIAL_VARIABLES = ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "sampling_rate", "movement")


class BroadLoadError(ValueError):
    """A trial file that cannot be used (empty, truncated inside a needed variable, missing
    or malformed variables); the message is one line naming the file and the cause."""


def _read_variables(p: Path) -> dict[str, np.ndarray]:
    """The :data:`TRIAL_VARIABLES` of a MAT v5 file (scipy reads only those and stops once
    all are found) or of a v7.3 (HDF5) file when h5py is available."""
    if p.stat().st_size == 0:
        raise BroadLoadError(f"{p.name}: empty file")
    with p.open("rb") as fh:
        head = fh.read(512)
    if head.startswith(b"\x89HDF") or b"MATLAB 7.3" in head[:128]:
        try:
            import h5py  # optional: only for v7.3 files
        except ImportError:
            raise BroadLoadError(f"{p.name}: MAT v7.3 (HDF5) file needs h5py") from None
        try:
            with h5py.File(p, "r") as h:
                # MATLAB stores arrays column-major: transpose to N x k
                return {k: np.asarray(h[k]).T for k in TRIAL_VARIABLES if k in h}
        except (OSError, KeyError) as e:
            raise BroadLoadError(f"{p.name}: unreadable HDF5 ({e})") from None
    try:
        return scipy.io.loadmat(str(p), variable_names=list(TRIAL_VARIABLES))
    except (OSError, ValueError, TypeError, EOFError, scipy.io.matlab.MatReadError) as e:
        raise BroadLoadError(f"{p.name}: unreadable ({type(e).__name__}: {e})") from None


def load_trial(path: str | Path, *, groups: tuple[str, ...] = ()) -> BroadTrial:
    """Load one BROAD .mat trial; raises :class:`BroadLoadError` (one-line message) for a
    file that is empty, truncated inside a needed variable or lacks one."""
    p = Path(path)
    d = _read_variables(p)
    missing = [k for k in TRIAL_VARIABLES if k not in d]
    if missing:
        raise BroadLoadError(f"{p.name}: missing variables {missing} (truncated?)")
    fs = float(np.asarray(d["sampling_rate"], dtype=float).ravel()[0])
    if not (math.isfinite(fs) and fs > 0.0):
        raise BroadLoadError(f"{p.name}: sampling_rate {fs} is not a positive rate")
    gyro = np.asarray(d["imu_gyr"], dtype=float)
    n = gyro.shape[0]
    arrays = {
        "imu_gyr": (gyro, 3),
        "imu_acc": (np.asarray(d["imu_acc"], dtype=float), 3),
        "imu_mag": (np.asarray(d["imu_mag"], dtype=float), 3),
        "opt_quat": (np.asarray(d["opt_quat"], dtype=float), 4),
    }
    for key, (a, cols) in arrays.items():
        if a.ndim != 2 or a.shape != (n, cols):
            raise BroadLoadError(f"{p.name}: {key} has shape {a.shape}, expected ({n}, {cols})")
    movement = np.asarray(d["movement"]).ravel().astype(bool)
    if movement.shape != (n,):
        raise BroadLoadError(f"{p.name}: movement has {movement.size} samples, expected {n}")
    return BroadTrial(
        name=p.stem,
        t=np.arange(n) / fs,
        gyro=gyro,
        acc=arrays["imu_acc"][0],
        mag=arrays["imu_mag"][0],
        q_ref=arrays["opt_quat"][0],
        movement=movement,
        sampling_rate=fs,
        groups=groups,
    )


def list_trials(root: str | Path) -> list[Path]:
    """Sorted ``*.mat`` files in ``root`` (any folder of BROAD trials; unreadable files are
    only found out when loaded, see :func:`try_load_trial`)."""
    return sorted(Path(root).glob("*.mat"))


def trial_groups(root: str | Path) -> dict[str, tuple[str, ...]]:
    """Trial stem → groups from ``root/trials.json`` (empty when absent or unreadable)."""
    tj = Path(root) / "trials.json"
    try:
        info = json.loads(tj.read_text()).get("trials", {})
    except (OSError, ValueError, AttributeError):
        return {}
    return {k: tuple(v.get("groups", ())) for k, v in info.items() if isinstance(v, dict)}


def try_load_trial(
    path: str | Path, *, groups: tuple[str, ...] = (), log: TextIO | None = None
) -> BroadTrial | None:
    """:func:`load_trial`, or None after one line ``skipping <file>: <cause>`` on ``log``
    (stderr by default) for an unusable file: a benchmark never aborts on one."""
    try:
        return load_trial(path, groups=groups)
    except (BroadLoadError, OSError) as e:
        print(f"skipping BROAD trial {e}", file=log if log is not None else sys.stderr)
        return None


def load_all(root: str | Path, *, log: TextIO | None = None) -> list[BroadTrial]:
    """Every readable trial under ``root`` with its groups from trials.json (if present);
    unreadable files are skipped with a one-line message."""
    groups = trial_groups(root)
    trials = (try_load_trial(p, groups=groups.get(p.stem, ()), log=log) for p in list_trials(root))
    return [t for t in trials if t is not None]


def segment(trial: BroadTrial, t_end: float) -> BroadTrial:
    """The first ``t_end`` seconds of a trial (for fast tests)."""
    k = math.ceil(t_end * trial.sampling_rate)
    return BroadTrial(
        name=f"{trial.name}[0:{t_end:g}s]",
        t=trial.t[:k],
        gyro=trial.gyro[:k],
        acc=trial.acc[:k],
        mag=trial.mag[:k],
        q_ref=trial.q_ref[:k],
        movement=trial.movement[:k],
        sampling_rate=trial.sampling_rate,
        groups=trial.groups,
    )


def broad_noise(sampling_rate: float = 285.714) -> AttitudeNoise:
    """Noise figures of the BROAD IMU, measured once from the rest phase (first 9 s) of
    trial 01 only: per-sample standard deviations 0.002 rad/s (gyro), 0.045 m/s² (acc),
    0.7 µT (mag) at 285.7 Hz, i.e. densities σ/√f_s; field norm 42 µT, dip 70°.

    The bias random walk (2e-5 rad/s/√s) is a typical MEMS figure, not measured.
    The accelerometer and magnetometer densities are the *sensor* figures; the effective
    noise a user would add for motion is left to :class:`AttitudeNoise` callers.
    """
    sq = math.sqrt(sampling_rate)
    return AttitudeNoise(
        gyro_noise_density=0.002 / sq,
        gyro_bias_random_walk=2e-5,
        acc_noise_density=0.045 / sq,
        mag_noise_density=0.7 / sq,
        sample_rate=sampling_rate,
        mag_field_norm=42.0,
        mag_dip=math.radians(70.0),
    )


def evaluate_trial(
    f: AttitudeFilter, trial: BroadTrial, *, use_mag: bool = True
) -> tuple[dict[str, float], FilterRun]:
    """Run ``f`` over the trial and score the movement samples.

    Keys without suffix: BROAD's official metric exactly as its example code computes it
    (e = q ⊗ q_ref⁻¹, no alignment; with it VQF 2.1.2 reproduces the 3.27° reference
    average on these nine trials). Keys ending in ``_hc``: after removing one constant
    heading offset per trial (``heading_offset_deg``), see evaluate.py.
    """
    run = run_filter(f, trial.t, trial.gyro, trial.acc, trial.mag if use_mag else None)
    m = attitude_errors(run.q_wxyz, trial.q_ref, trial.movement, compensate_heading=False)
    m.pop("heading_offset_deg")
    hc = attitude_errors(run.q_wxyz, trial.q_ref, trial.movement, compensate_heading=True)
    for k in ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg"):
        m[k.replace("_rmse_deg", "_hc_rmse_deg")] = hc[k]
    m["heading_offset_deg"] = hc["heading_offset_deg"]
    m["us_per_update"] = run.seconds_per_update * 1e6
    m["mag_disturbed_fraction"] = float(np.mean(run.mag_disturbed))
    return m, run
