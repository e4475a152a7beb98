"""Headline numbers of the benchmark report, read from the result files of one run.

Each line says what was compared with what, and how; details are in each benchmark's
own section of the report. Missing results are said to be missing, never filled in.
"""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from typing import Any

from common import fmt


def _load(d: Path, name: str) -> dict[str, Any] | None:
    p = d / f"{name}.json"
    if not p.is_file():
        return None
    try:
        data = json.loads(p.read_text())
    except ValueError:
        return None
    return data if isinstance(data, dict) else None


def _ratio(a: Any, b: Any) -> float:
    try:
        return float(a) / float(b)
    except (TypeError, ValueError, ZeroDivisionError):
        return math.nan


def headline(d: Path) -> list[str]:
    """The headline bullet list; a result file in an unexpected format is reported as such."""
    out = ["## Headline numbers", ""]
    for name, section in SECTIONS:
        try:
            out += section(d)
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            out.append(f"* {name}: result file in an unexpected format ({exc!r}).")
    return out


def _relpose(d: Path) -> list[str]:
    out: list[str] = []

    rc = _load(d, "relpose_cost")
    if rc and isinstance(rc.get("results"), dict):
        res_c = {k: v for k, v in rc["results"].items() if isinstance(v, dict) and "median_us" in v}
        ref_c = next((v["median_us"] for k, v in res_c.items() if k.startswith("filterpy")), None)
        cells = [
            f"{k} {fmt(v['median_us'], 0)} µs ({fmt(_ratio(v['median_us'], ref_c))}× filterpy)"
            for k, v in res_c.items()
        ]
        out.append(
            "* **Relative pose filter cost** (relloc_filters.bench_relpose: one 0.05 s "
            f"prediction + position fix + v_iy = 0, median of batches): {', '.join(cells)}."
        )
    r = _load(d, "relpose_filterpy")
    if r:
        f = r["filters"]
        ref = f.get("filterpy_ekf", {}).get("us_per_cycle_median")
        parts = []
        for k, v in f.items():
            if k != "filterpy_ekf":
                us = v["us_per_cycle_median"]
                parts.append(f"{k} {fmt(us, 0)} µs ({fmt(_ratio(us, ref))}×)")
        diff = r.get("ekf_vs_filterpy_max_abs_state_difference")
        diff_s = "—" if diff is None else f"{diff:.1e}"
        out.append(
            "* **Relative pose filters vs filterpy** (one predict + position + non-holonomic "
            "update, "
            f"§4.4.1 case 2; ratio to filterpy's EKF on the identical model, {fmt(ref, 0)} µs, "
            f"same run): {', '.join(parts)}. relloc EKF = filterpy EKF to "
            f"{diff_s}"
            " (max state difference)."
            + (f" Not measured: {', '.join(r['missing'])}." if r.get("missing") else "")
        )
    else:
        out.append("* Relative pose filters vs filterpy: no result.")

    return out


def _attitude(d: Path) -> list[str]:
    out: list[str] = []
    a = _load(d, "attitude_peers")
    if a:
        av = a["average"]
        cells = [
            f"{k} {fmt(v['total_hc_rmse_deg'])}° / {fmt(v['us_per_update'], 0)} µs"
            for k, v in av.items()
        ]
        seg = a.get("segment_seconds")
        out.append(
            f"* **Attitude on BROAD** ({len(a['trials'])} trials"
            + (f", first {seg:g} s" if seg else "")
            + ", total RMSE after removing one heading offset per trial / µs per update, same "
            f"metric code and loop for all): {'; '.join(cells)}."
        )
        for ours, label in (("rincf", "RINCF (thesis form)"), ("rincf_robust", "RINCF robust")):
            for peer in ("vqf", "madgwick"):
                if peer in av and ours in av:
                    err = _ratio(av[ours]["total_hc_rmse_deg"], av[peer]["total_hc_rmse_deg"])
                    cost = _ratio(av[ours]["us_per_update"], av[peer]["us_per_update"])
                    out.append(f"  {label} / {peer}: error {fmt(err)}×, cost {fmt(cost, 1)}×.")
    else:
        out.append("* Attitude on BROAD: no result (data absent or the benchmark failed).")

    return out


def _scale(d: Path) -> list[str]:
    out: list[str] = []
    s = _load(d, "scale")
    if s and "bounded_fuser_cpu" in s.get("exponents", {}):
        e = s["exponents"]
        rows = s["rows"]
        at = next((r for r in rows if r["robots"] == 20), rows[-1])
        b, c, ce = at["bounded"], at["all-to-all"], at["central"]
        bw = b["bandwidth"]
        out.append(
            f"* **Scale** (N = {s['sizes']}, everyone sees everyone): one fuser with the default "
            f"bounded neighbourhood ∝ N^{e['bounded_fuser_cpu']:.2f} (all-to-all "
            f"N^{e['all_to_all_fuser_cpu']:.2f}, centralized EKF N^{e['central_cpu']:.2f}); at "
            f"N = {at['robots']}: bounded {fmt(b['cpu_s_per_cycle_median'] * 1e3, 0)} ms CPU per "
            f"second, all-to-all {fmt(c['cpu_s_per_cycle_median'] * 1e3, 0)}, centralized "
            f"{fmt(ce['cpu_s_per_second'] * 1e3, 0)} "
            f"({fmt(_ratio(b['cpu_s_per_cycle_median'], ce['cpu_s_per_second']), 3)}×)."
        )
        out.append(
            f"* **Bandwidth per robot** at N = {at['robots']} (payload B/s): compact bounded "
            f"TrackList {bw['compact_bytes_per_s']:.0f}, float64 all-to-all "
            f"{c['bandwidth']['distributed_bytes_per_s']:.0f}, raw measurement relay "
            f"{bw['central_batched_bytes_per_s']:.0f} "
            f"({fmt(_ratio(bw['central_batched_bytes_per_s'], bw['compact_bytes_per_s']), 1)}× "
            "the compact list)."
        )
        acc = [r for r in s.get("accuracy", []) if "all_to_all" in r]
        if acc:
            cells = []
            for r in acc:
                b, c = r["bounded"], r["all_to_all"]
                pos = _ratio(b["position_rmse_m"], c["position_rmse_m"])
                head = _ratio(b["heading_rmse_rad"], c["heading_rmse_rad"])
                cells.append(f"N={r['robots']}: {fmt(pos, 2)} / {fmt(head, 2)}")
            out.append(
                "* **Accuracy inside the neighbourhood**, bounded / all-to-all position / heading "
                f"RMSE: {', '.join(cells)}."
            )
    else:
        out.append("* Scale: no result.")
    t = _load(d, "team_dds")
    if t:
        out.append(
            f"* **Team over DDS**: {t['robots']} fuser_node processes, "
            f"{t['pairs_converged']} of {t['pairs']} pairs converged (position median "
            f"{fmt(t['position_error_median_m'] * 1e3, 0)} mm), CPU per node median "
            f"{fmt(t['cpu_per_node_median'], 3)} s/s (max {fmt(t['cpu_per_node_max'], 3)}), "
            f"longest list wait {fmt(t['list_wait_max_s'], 2)} s, nodes alive "
            f"{len(t['nodes_alive_at_end'])} of {t['robots']}."
        )
    return out


def _latency(d: Path) -> list[str]:
    out: list[str] = []
    lt = _load(d, "latency_dds")
    if lt:
        cells = []
        for c in lt["configs"]:
            e2e, tr = c["end_to_end"], c["transport"]
            cells.append(
                f"{c.get('node', 'fuser_node')} at {c['publish_rate_hz']:g} Hz: p50 "
                f"{fmt(e2e.get('p50_ms'), 1)} ms, p99 {fmt(e2e.get('p99_ms'), 1)} ms "
                f"(transport p50 {fmt(tr.get('p50_ms'), 1)} / p99 {fmt(tr.get('p99_ms'), 1)} ms)"
            )
        pr = lt["processing"]
        proc = (
            f"processing alone (Fuser.correct) p50 {fmt(pr.get('p50_ms'), 3)} / p99 "
            f"{fmt(pr.get('p99_ms'), 2)} ms"
        )
        rp = lt.get("processing_relpose", {}).get("on_range_bearing")
        if rp:
            proc += (
                f", (RelPoseTracker.on_range_bearing) p50 {fmt(rp.get('p50_ms'), 3)} / p99 "
                f"{fmt(rp.get('p99_ms'), 2)} ms"
            )
        out.append(
            "* **Latency over DDS** (5 processes per node kind, measurement publish → first "
            f"estimate including it, timer-triggered estimates; 10 Hz p50 depends on the "
            f"timer phase, compare p99): {'; '.join(cells)}; {proc}."
        )
    else:
        out.append("* Latency over DDS: no result.")

    return out


def _driver(d: Path) -> list[str]:
    out: list[str] = []
    dr = _load(d, "driver")
    if dr:
        par = dr.get("parser", {})
        lat = dr.get("latency", {}).get("arrival_to_publish", {})
        w2r = dr.get("latency", {}).get("write_to_receive", {})
        out.append(
            "* **Driver** (relloc_sensor_driver.bench_driver): parser "
            + ", ".join(f"{k} {v['frames_per_s']:.0f} frames/s" for k, v in par.items())
            + f"; byte arrival → publish p50 {fmt(lat.get('p50_ms'), 3)} ms, p95 "
            f"{fmt(lat.get('p95_ms'), 3)} ms; emulator write → DDS receive p50 "
            f"{fmt(w2r.get('p50_ms'), 2)} ms."
        )
    else:
        out.append("* Driver: no result.")

    return out


def _ratio_cell(st: dict[str, Any], key: str) -> str:
    """Median distributed/centralized RMSE ratios and mean ANEES of one accuracy study."""
    pairs = st.get(key, {}).values()
    rp = [v["ratio"]["position"] for v in pairs if v["ratio"]]
    rh = [v["ratio"]["heading"] for v in pairs if v["ratio"]]
    an = [v["distributed"]["mc_anees"] for v in pairs if v["distributed"].get("mc_anees")]
    cn = [v["centralized"]["mc_anees"] for v in pairs if v["centralized"].get("mc_anees")]
    if not rp:
        return "—"
    return (
        f"position {fmt(statistics.median(rp))}, heading {fmt(statistics.median(rh))}, ANEES "
        f"{fmt(sum(an) / len(an)) if an else '—'} vs {fmt(sum(cn) / len(cn)) if cn else '—'}"
    )


def _accuracy(d: Path) -> list[str]:
    out: list[str] = []
    ac = _load(d, "accuracy")
    if ac:
        cells = []
        for key, label in (
            ("thesis_5_4_3", "§5.4.3 MC"),
            ("thesis_5_4_2_multi_rate", "§5.4.2 multi-rate"),
        ):
            st = ac[key]
            cell = f"{label} ({st['runs']} runs) after {fmt(ac['t_from_s'], 0)} s: " + _ratio_cell(
                st, "pairs"
            )
            if "pairs_steady" in st:
                cell += f"; second half: {_ratio_cell(st, 'pairs_steady')}"
            cells.append(cell)
        mr = ac.get("mrclam_dataset6")
        if mr:
            cells.append(
                f"MRCLAM 6 robot-to-robot only ({fmt(mr.get('duration_s'), 0)} s): fuser "
                f"{fmt(mr['distributed_mean'].get('rmse_position'), 3)} m "
                f"(coverage {fmt(mr['distributed_mean'].get('coverage'))}) vs centralized "
                f"{fmt(mr['centralized_mean'].get('rmse_position'), 3)} m (coverage "
                f"{fmt(mr['centralized_mean'].get('coverage'))}), scored where each has an "
                "estimate"
            )
        mj = _load(d, "mrclam")
        b = (mj or {}).get("configs", {}).get("b_map", {}).get("absolute_mean")
        if b:
            cells.append(
                "MRCLAM 6 with the known map (fuser + landmark EKF): mean absolute error "
                f"{fmt(b.get('mean_position_error'), 3)} m vs LS-Cen 0.124 m (CoLo's published "
                "centralized figure)"
            )
        out.append(
            "* **Accuracy, distributed / centralized** (robot 1's estimates, RMSE ratio "
            "distributed / centralized, > 1 = fuser worse; ANEES fuser vs centralized, ideal 4; "
            f"the centralized EKF starts at the true poses, the fusers from nothing): "
            f"{'; '.join(cells)}."
        )
    else:
        out.append("* Accuracy: no result.")

    return out


def _soak(d: Path) -> list[str]:
    out: list[str] = []
    so = _load(d, "soak")
    if so:
        an = so["analysis"]
        m, tr = an["memory"], an["tracks"]
        last = an["windows"][-1] if an["windows"] else {}
        out.append(
            f"* **Soak** ({so['t_end'] / 60:.0f} simulated min, 5 robots, 1 Hz exchange, "
            f"{so['wall_s']:.0f} s wall): {so['verdict']} — RSS {m['rss_start_mib']:.1f} → "
            f"{m['rss_end_mib']:.1f} MiB (second-half growth "
            f"{m['rss_growth_second_half_mib']:+.2f} MiB), most components in a fuser "
            f"{tr['components_max_fuser_first_half']} / "
            f"{tr['components_max_fuser_second_half']} (1st/2nd half), last window worst pair "
            f"position RMSE {fmt(last.get('worst_pair_position_rmse_m'), 3)} m, heading "
            f"{fmt(last.get('worst_pair_heading_rmse_rad'), 3)} rad."
        )
    else:
        out.append("* Soak: no result.")
    return out


SECTIONS = [
    ("Relative pose filters", _relpose),
    ("Attitude on BROAD", _attitude),
    ("Scale", _scale),
    ("Latency over DDS", _latency),
    ("Driver", _driver),
    ("Accuracy", _accuracy),
    ("Soak", _soak),
]
