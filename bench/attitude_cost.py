"""Cost per update of attitude_node's filter (node default, shipped YAML), one Python process.

    python bench/attitude_cost.py [--quick] [--samples 20000] [--repeats 5]

Rows (µs per sample, best of ``--repeats`` runs, process CPU time and wall time):

* ``node_default`` per call: ``RincfFast.update`` once per sample (as attitude_node's
  callback calls it), compiled step (``_rincf_kernel``);
* ``node_default`` batch: ``RincfFast.run`` over the recording (the C loop);
* the same two with the Python step (``compiled=False``, the fallback when the package
  was built without a C compiler);
* ``AttitudeService.on_imu``: the node's message-free core per IMU sample (input checks,
  magnetometer pairing, odometry compensation bookkeeping, filter update), magnetometer
  at a tenth of the IMU rate;
* ``Rincf`` numpy reference per call (a tenth of the samples);
* VQF 2.1.2 (compiled) per call from Python and batched (``updateBatch``), if installed.

Equality: the largest rotation angle [rad] between the compiled, Python and numpy
reference outputs over the whole recording (required ≤ 1e-9 rad by issue 18).

Data: §4.4.3 rate case 1 (relloc_filters.core.attitude.rate_cases), 100 Hz, seeded.
With ``--broad DIR`` also every readable BROAD trial there: compiled against Python step
(batch), largest angle [rad], and the node default's official / heading-aligned total
RMSE (mean of per-trial, as bench/attitude_peers.py) from the compiled run.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from common import DATA, fmt, table, write_result

from relloc_filters.core.attitude.broad import list_trials, try_load_trial
from relloc_filters.core.attitude.evaluate import attitude_errors, run_filter
from relloc_filters.core.attitude.rate_cases import RateCaseSensors, simulate_rate_case
from relloc_filters.core.attitude.rincf import ROBUST_EXTENSIONS, Rincf
from relloc_filters.core.attitude.rincf_fast import COMPILED, RincfFast
from relloc_filters.core.attitude.service import (
    AttitudeService,
    filter_from_settings,
    load_node_config,
    node_settings,
)


def _angle(q_a: np.ndarray, q_b: np.ndarray) -> float:
    """Largest rotation angle [rad] between two (N, 4) quaternion arrays."""
    w = np.sum(q_a * q_b, axis=1)
    q_b = q_b * np.sign(w)[:, None]
    d = np.clip(0.5 * np.linalg.norm(q_a - q_b, axis=1), 0.0, 1.0)
    return float((4.0 * np.arcsin(d)).max())


def _best(fn: Callable[[], Any], n: int, repeats: int) -> tuple[float, float]:
    """(CPU, wall) µs per sample, best of ``repeats`` runs of ``fn`` over ``n`` samples."""
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu) / n * 1e6, min(wall) / n * 1e6


def _numpy_twin(f: RincfFast, t: Any, gyro: Any, acc: Any, mag: Any) -> Any:
    """Quaternions (N, 4) of the numpy ``Rincf`` with the settings of ``f``."""
    twin = Rincf(
        f.noise,
        selective=f.selective,
        acc_heading_compensation=f.acc_heading_compensation,
        extensions=f.ext,
    )
    return run_filter(twin, t, gyro, acc, mag).q_wxyz


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="5000 samples, 3 repeats")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--broad", type=str, default="", help=f"BROAD folder (e.g. {DATA / 'broad'})")
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    n = 5000 if a.quick else a.samples
    repeats = 3 if a.quick else a.repeats
    sensors = RateCaseSensors()
    data = simulate_rate_case(1, duration=n / sensors.rate, sensors=sensors, seed=a.seed)
    t, gyro, acc, mag = data.t, data.gyro, data.acc, data.mag
    n = len(t)
    settings = node_settings(load_node_config())

    def node_filter(compiled: bool) -> RincfFast:
        f = filter_from_settings(settings)
        assert isinstance(f, RincfFast)
        if not compiled:
            f.kernel = None
        return f

    rows: dict[str, tuple[float, float]] = {}
    outputs: dict[str, np.ndarray] = {}
    for label, compiled in (("compiled", True), ("python", False)):
        if compiled and not COMPILED:
            continue

        def per_call(c: bool = compiled, lab: str = label) -> None:
            outputs[lab] = run_filter(node_filter(c), t, gyro, acc, mag).q_wxyz

        def batch(c: bool = compiled, lab: str = label) -> None:
            outputs[lab + "_batch"] = node_filter(c).run(t, gyro, acc, mag).q_wxyz

        rows[f"node_default per call ({label} step)"] = _best(per_call, n, repeats)
        rows[f"node_default batch ({label} step)"] = _best(batch, n, repeats)

    def service() -> None:
        s = AttitudeService(load_node_config())
        tl, gl, al, ml = t.tolist(), gyro.tolist(), acc.tolist(), mag.tolist()
        for k in range(n):
            if k % 10 == 0:
                s.on_mag(tl[k], ml[k])
            s.on_imu(tl[k], gl[k], al[k])

    rows["AttitudeService.on_imu (node core, mag at 1/10)"] = _best(service, n, repeats)
    n_ref = max(n // 10, 100)
    noise = sensors.noise()

    def reference() -> None:
        ref = Rincf(noise, extensions=ROBUST_EXTENSIONS, acc_heading_compensation=True)
        run_filter(ref, t[:n_ref], gyro[:n_ref], acc[:n_ref], mag[:n_ref])

    rows["Rincf numpy reference per call (robust preset)"] = _best(reference, n_ref, 1)
    try:
        from vqf import VQF

        dt = float(t[1] - t[0])

        def vqf_call() -> None:
            v = VQF(dt)
            g, ac, m = (np.ascontiguousarray(x) for x in (gyro, acc, mag))
            for k in range(n):
                v.update(g[k], ac[k], m[k])
                v.getQuat9D()

        def vqf_batch() -> None:
            VQF(dt).updateBatch(
                np.ascontiguousarray(gyro), np.ascontiguousarray(acc), np.ascontiguousarray(mag)
            )

        rows["VQF 2.1.2 per call (compiled, from Python)"] = _best(vqf_call, n, repeats)
        rows["VQF 2.1.2 updateBatch"] = _best(vqf_batch, n, repeats)
    except ImportError:
        pass

    # equality: compiled vs Python step vs the numpy reference, node-default settings
    # (the numpy Rincf has no adaptive MagDisturbance: with it, against the Python step,
    # and the numpy reference is checked on the same settings with the fixed gates)
    ref = filter_from_settings(settings)
    assert isinstance(ref, RincfFast)
    ref_name = "the numpy reference `Rincf` (same settings)"
    if ref.mag_dist is not None:
        q_ref = node_filter(False).run(t, gyro, acc, mag).q_wxyz
        ref_name = "the Python step (same settings; numpy `Rincf` has no adaptive detector)"
    else:
        q_ref = _numpy_twin(ref, t, gyro, acc, mag)
    equal = {k: _angle(v, q_ref) for k, v in outputs.items()}  # every path against the reference
    fixed = filter_from_settings({**settings, "mag_mode": "fixed"})
    assert isinstance(fixed, RincfFast)
    q_fixed_ref = _numpy_twin(fixed, t, gyro, acc, mag)
    equal["fixed_gates_vs_numpy_Rincf"] = _angle(fixed.run(t, gyro, acc, mag).q_wxyz, q_fixed_ref)
    broad: dict[str, Any] = {}
    if a.broad:
        worst, off, hc, n_s, cpu = 0.0, [], [], 0, 0.0
        for p in list_trials(a.broad):
            tr = try_load_trial(p)
            if tr is None:
                continue
            c0 = time.process_time()
            q_c = node_filter(COMPILED).run(tr.t, tr.gyro, tr.acc, tr.mag).q_wxyz
            cpu += time.process_time() - c0
            q_p = node_filter(False).run(tr.t, tr.gyro, tr.acc, tr.mag).q_wxyz
            worst = max(worst, _angle(q_c, q_p))
            n_s += len(tr.t)
            for out, aligned in ((off, False), (hc, True)):
                m = attitude_errors(q_c, tr.q_ref, tr.movement, compensate_heading=aligned)
                out.append(m["total_rmse_deg"])
        broad = {
            "trials": len(off),
            "samples": n_s,
            "max_angle_compiled_vs_python_rad": worst,
            "node_default_total_rmse_deg": float(np.mean(off)) if off else None,
            "node_default_total_hc_rmse_deg": float(np.mean(hc)) if hc else None,
            "compiled_batch_cpu_us_per_sample": cpu / max(n_s, 1) * 1e6,
        }
    res = {
        "broad": broad,
        "samples": n,
        "rate_hz": sensors.rate,
        "compiled_available": COMPILED,
        "us_per_sample": {k: {"cpu": v[0], "wall": v[1]} for k, v in rows.items()},
        "max_angle_vs_numpy_reference_rad": equal,
    }
    md = "\n".join(
        [
            "# Attitude filter cost per update (node default, one Python process)",
            "",
            f"§4.4.3 rate case 1, {n} samples at {sensors.rate:g} Hz, best of {repeats} runs;"
            " µs per sample of process CPU time and of wall time.",
            "",
            table(
                ["path", "CPU [µs]", "wall [µs]", "samples/s (CPU)"],
                [[k, fmt(c, 2), fmt(w, 2), f"{1e6 / c:,.0f}"] for k, (c, w) in rows.items()],
            ),
            "",
            f"Largest rotation angle against {ref_name} over"
            " the recording [rad]: "
            + ", ".join(f"{k} {v:.1e}" for k, v in equal.items())
            + " (required ≤ 1e-9).",
        ]
        + (
            [
                "",
                f"BROAD ({broad['trials']} trials, {broad['samples']} samples): compiled vs"
                f" Python step largest angle {broad['max_angle_compiled_vs_python_rad']:.1e}"
                " rad; node default (compiled) total RMSE official / heading-aligned"
                f" {fmt(broad['node_default_total_rmse_deg'])}° /"
                f" {fmt(broad['node_default_total_hc_rmse_deg'])}°; compiled batch"
                f" {fmt(broad['compiled_batch_cpu_us_per_sample'])} µs CPU per sample.",
            ]
            if broad
            else []
        )
    )
    write_result("attitude_cost", res, md, seed=a.seed, quick=a.quick, t_start=t_start)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
