"""Soak: an hour of accelerated simulation, 5 robots, fusers exchanging at 1 Hz (step 7, item 6).

    python bench/soak.py [--quick] [--seed K] [--t-end S]

Offline, no DDS: ``relloc_sim.bag.offline.run_sim`` yields the events of
``bench/scenarios/soak_5robots.yaml`` (five UGVs on circles, all-pairs identified
range/bearing at 2 Hz with P_D 0.9, odometry at 10 Hz, thesis §5.4 noise figures) in time
order, as fast as the fusers take them. Every robot runs its own
``relloc_fuser.core.fuser.Fuser`` (default ``FuserParams``, navigation frame register on);
every second all five build their ``TrackList`` and each is delivered to the four others
(simultaneous broadcast, as ``relloc_sim.studies.simrun`` does).

Sampled over time (every ``--every`` simulated seconds): process RSS (psutil),
Python heap (pymalloc's allocated blocks, ``sys.getallocatedblocks``; tracemalloc's current
size only with ``--tracemalloc``, as tracing makes the run 3-5 times slower), tracks and
mixture components of every fuser, register entries, and the error of every fuser's most
likely track of every other robot against the simulator's relative truth (position [m],
heading [rad], pose NEES).

Verdicts (each stated with its numbers in the report):

* **memory bounded**: the growth of RSS over the second half of the run (its linear trend
  times the half's length) is below 1 MiB + 5 MiB/h, that of the traced heap (when
  traced) below 0.25 MiB + 1 MiB/h, and the second half's RSS peak exceeds the first
  half's by less than 5 MiB;
* **tracks bounded**: the largest number of components any fuser holds in the second half
  is no larger than in the first half, and no mixture holds more than
  ``FuserParams.max_components``;
* **no divergence**: in every 10-minute window (quick: 1-minute) after the first, the
  position RMSE of every ordered pair stays below 0.5 m and its heading RMSE below
  0.2 rad, and no pair loses its track (estimate present in ≥ 95 % of the samples).
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import psutil
from common import fmt, table, write_result

from relloc_filters.geometry import polar_to_cartesian_cov, wrap_angle
from relloc_fuser.core.fuser import Fuser, Measurement
from relloc_fuser.core.params import FuserParams
from relloc_sim.bag.offline import run_sim
from relloc_sim.core.events import OdomEvent, RangeBearingEvent, RelativeTruthEvent

SCENARIO = Path(__file__).resolve().parent / "scenarios" / "soak_5robots.yaml"
RSS_LIMIT_MIB_H, HEAP_LIMIT_MIB_H, PEAK_LIMIT_MIB = 5.0, 1.0, 5.0
POS_LIMIT, HEAD_LIMIT, PRESENT_MIN = 0.5, 0.2, 0.95


def run(t_end: float, seed: int, every: float, window: float, trace: bool) -> dict[str, Any]:
    proc = psutil.Process()
    params = FuserParams()
    ids = [1, 2, 3, 4, 5]
    fusers = {r: Fuser(r, params, seed=seed * 1000 + r, team=tuple(ids)) for r in ids}
    gc.collect()
    if trace:
        tracemalloc.start()
    samples: list[dict[str, Any]] = []
    # error statistics accumulated online per (window, observer, target), so the record
    # itself does not grow with the run: [n, n_present, Σ|Δp|², Σ Δθ², Σ NEES, n_NEES]
    acc: dict[tuple[int, int, int], list[float]] = {}
    next_tx, next_sample = 1.0, 0.0
    lists_sent = bytes_sent = 0
    cpu0 = time.process_time()
    wall0 = time.monotonic()
    t_now = 0.0
    n_events = 0

    def broadcast(t: float) -> None:
        nonlocal lists_sent, bytes_sent
        due = [(s, fusers[s].track_list(t)) for s in ids]
        for s, lst in due:
            lists_sent += 1
            bytes_sent += lst.wire_bytes()
            for r in ids:
                if r != s:
                    fusers[r].fuse(lst)

    for item in run_sim(str(SCENARIO), seed, t_end, pair_truth=True):
        ev = item.payload
        n_events += 1
        if ev.t >= next_tx - 1e-9:
            broadcast(next_tx)
            next_tx += 1.0
        t_now = ev.t
        if isinstance(ev, OdomEvent):
            fusers[ev.robot_id].odometry(
                ev.t, np.asarray(ev.v_body), float(ev.omega_body[2]), ev.v_var, ev.omega_var
            )
        elif isinstance(ev, RangeBearingEvent):
            if ev.target_id == 0:
                continue
            z, R = polar_to_cartesian_cov(
                ev.range,
                ev.azimuth,
                ev.elevation,
                ev.range_var or 1e-4,
                ev.azimuth_var or 4e-6,
                ev.elevation_var or 4e-6,
            )
            fusers[ev.observer_id].correct(ev.t, [Measurement(ev.target_id, z, R)])
        elif isinstance(ev, RelativeTruthEvent):
            l = ev.observer_id
            f = fusers[l]
            if f.t is not None and ev.t >= f.t:
                f.advance(ev.t)
            est = f.estimates()
            w = int(ev.t // window)
            for k, i in enumerate(ev.target_ids):
                a = acc.setdefault((w, l, int(i)), [0.0] * 6)
                a[0] += 1
                e = est.get(i)
                if e is None:
                    continue
                d = e.x[:4] - ev.x[k, :4]
                d[3] = wrap_angle(d[3])
                a[1] += 1
                a[2] += float(d[:3] @ d[:3])
                a[3] += float(d[3]) ** 2
                try:
                    nees = float(d @ np.linalg.solve(e.P[:4, :4], d))
                except np.linalg.LinAlgError:
                    nees = math.nan
                if math.isfinite(nees):
                    a[4] += nees
                    a[5] += 1
            if l == ids[-1] and ev.t >= next_sample - 1e-9:
                next_sample += every
                comps = {r: sum(len(m) for m in f_.mixtures.values()) for r, f_ in fusers.items()}
                max_mix = max(
                    (len(m) for f_ in fusers.values() for m in f_.mixtures.values()), default=0
                )
                samples.append(
                    {
                        "t": ev.t,
                        "rss_mib": proc.memory_info().rss / 2**20,
                        "heap_mib": tracemalloc.get_traced_memory()[0] / 2**20 if trace else None,
                        "allocated_blocks": sys.getallocatedblocks(),
                        "components_total": int(sum(comps.values())),
                        "components_max_fuser": int(max(comps.values())),
                        "components_max_mixture": int(max_mix),
                        "register_entries": int(sum(len(f_.register) for f_ in fusers.values())),
                        "tracks_n_tracks": int(sum(f_.n_tracks() for f_ in fusers.values())),
                        "cpu_s": time.process_time() - cpu0,
                        "wall_s": time.monotonic() - wall0,
                    }
                )
    if trace:
        tracemalloc.stop()
    return {
        "t_end": t_now,
        "events": n_events,
        "samples": samples,
        "window_s": window,
        "acc": acc,
        "tracemalloc": trace,
        "lists_sent": lists_sent,
        "list_bytes_sent": bytes_sent,
        "cpu_s": time.process_time() - cpu0,
        "wall_s": time.monotonic() - wall0,
        "max_components": params.max_components,
        "rejected": {str(r): dict(f.rejected) for r, f in fusers.items()},
    }


def _trend_per_hour(t: np.ndarray, y: np.ndarray) -> float:
    if len(t) < 3 or np.ptp(t) <= 0:
        return math.nan
    return float(np.polyfit(t, y, 1)[0] * 3600.0)


def analyse(res: dict[str, Any]) -> dict[str, Any]:
    S = res["samples"]
    t = np.array([s["t"] for s in S])
    half = res["t_end"] / 2.0
    h1, h2 = t < half, t >= half
    rss = np.array([s["rss_mib"] for s in S])
    blocks = np.array([s["allocated_blocks"] for s in S], dtype=float)
    comp = np.array([s["components_max_fuser"] for s in S])
    mem: dict[str, Any] = {
        "rss_start_mib": float(rss[0]),
        "rss_end_mib": float(rss[-1]),
        "rss_trend_second_half_mib_per_h": _trend_per_hour(t[h2], rss[h2]),
        "rss_peak_first_half_mib": float(rss[h1].max()) if h1.any() else math.nan,
        "rss_peak_second_half_mib": float(rss[h2].max()) if h2.any() else math.nan,
        "allocated_blocks_start": int(blocks[0]),
        "allocated_blocks_end": int(blocks[-1]),
        "allocated_blocks_trend_second_half_per_h": _trend_per_hour(t[h2], blocks[h2]),
    }
    hours = res["t_end"] / 2.0 / 3600.0
    mem["rss_growth_second_half_mib"] = mem["rss_trend_second_half_mib_per_h"] * hours
    mem["rss_growth_limit_mib"] = 1.0 + RSS_LIMIT_MIB_H * hours
    ok = (
        mem["rss_growth_second_half_mib"] < mem["rss_growth_limit_mib"]
        and mem["rss_peak_second_half_mib"] - mem["rss_peak_first_half_mib"] < PEAK_LIMIT_MIB
    )
    if res["tracemalloc"]:
        heap = np.array([s["heap_mib"] for s in S])
        mem["heap_start_mib"] = float(heap[0])
        mem["heap_end_mib"] = float(heap[-1])
        mem["heap_trend_second_half_mib_per_h"] = _trend_per_hour(t[h2], heap[h2])
        mem["heap_growth_second_half_mib"] = mem["heap_trend_second_half_mib_per_h"] * hours
        mem["heap_growth_limit_mib"] = 0.25 + HEAP_LIMIT_MIB_H * hours
        ok = ok and mem["heap_growth_second_half_mib"] < mem["heap_growth_limit_mib"]
    mem["ok"] = bool(ok)
    max_mix = max(s["components_max_mixture"] for s in S)
    tracks = {
        "components_max_fuser_first_half": int(comp[h1].max()) if h1.any() else 0,
        "components_max_fuser_second_half": int(comp[h2].max()) if h2.any() else 0,
        "components_max_mixture": int(max_mix),
        "components_total_end": int(S[-1]["components_total"]),
        "register_entries_end": int(S[-1]["register_entries"]),
        "max_components_param": res["max_components"],
    }
    tracks["ok"] = bool(
        tracks["components_max_fuser_second_half"] <= tracks["components_max_fuser_first_half"]
        and max_mix <= res["max_components"]
    )
    window = res["window_s"]
    by_w: dict[int, dict[tuple[int, int], list[float]]] = {}
    for (w, l, i), a in res["acc"].items():
        by_w.setdefault(w, {})[(l, i)] = a
    win = []
    div_ok = True
    for w in sorted(by_w):
        pairs = by_w[w]
        pos = [math.sqrt(a[2] / a[1]) for a in pairs.values() if a[1] > 0]
        head = [math.sqrt(a[3] / a[1]) for a in pairs.values() if a[1] > 0]
        pres = [a[1] / a[0] for a in pairs.values() if a[0] > 0]
        n_nees = sum(a[5] for a in pairs.values())
        row = {
            "from_s": w * window,
            "to_s": (w + 1) * window,
            "pairs": len(pairs),
            "worst_pair_position_rmse_m": max(pos) if pos else math.nan,
            "median_pair_position_rmse_m": float(np.median(pos)) if pos else math.nan,
            "worst_pair_heading_rmse_rad": max(head) if head else math.nan,
            "worst_pair_presence": min(pres) if pres else 0.0,
            "mean_pose_nees": sum(a[4] for a in pairs.values()) / n_nees if n_nees else math.nan,
        }
        if w > 0:
            div_ok = div_ok and bool(
                pos
                and row["worst_pair_position_rmse_m"] < POS_LIMIT
                and row["worst_pair_heading_rmse_rad"] < HEAD_LIMIT
                and row["worst_pair_presence"] >= PRESENT_MIN
            )
        win.append(row)
    return {"memory": mem, "tracks": tracks, "windows": win, "divergence_ok": bool(div_ok)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 simulated minutes instead of 1 h")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--t-end", type=float, default=0.0, help="simulated seconds (override)")
    ap.add_argument("--every", type=float, default=0.0, help="sampling period [s]")
    ap.add_argument(
        "--tracemalloc",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="also trace the Python heap with tracemalloc (off by default: it makes the run "
        "3-5 times slower; pymalloc's allocated-block count is recorded always)",
    )
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    t_end = a.t_end or (180.0 if a.quick else 3600.0)
    every = a.every or (10.0 if t_end <= 600 else 60.0)
    window = 60.0 if t_end <= 600 else 600.0
    trace = bool(a.tracemalloc)
    res = run(t_end, a.seed, every, window, trace)
    an = analyse(res)
    m, tr = an["memory"], an["tracks"]
    S = res["samples"]
    speed = res["t_end"] / max(res["wall_s"], 1e-9)
    win_rows = [
        [
            f"{w['from_s'] / 60:.0f}-{w['to_s'] / 60:.0f} min",
            fmt(w["median_pair_position_rmse_m"], 3),
            fmt(w["worst_pair_position_rmse_m"], 3),
            fmt(w["worst_pair_heading_rmse_rad"], 3),
            fmt(w["worst_pair_presence"], 2),
            fmt(w["mean_pose_nees"], 2),
        ]
        for w in an["windows"]
    ]
    step = max(1, len(S) // 8)
    mem_rows = [
        [
            f"{s['t'] / 60:.1f}",
            fmt(s["rss_mib"], 1),
            fmt(s["heap_mib"], 2),
            s["allocated_blocks"],
            s["components_total"],
            s["components_max_fuser"],
            s["components_max_mixture"],
            s["register_entries"],
        ]
        for s in S[::step] + ([S[-1]] if (len(S) - 1) % step else [])
    ]
    heap = (
        f"traced heap {m['heap_start_mib']:.2f} → {m['heap_end_mib']:.2f} MiB, growth over the "
        f"second half {m['heap_growth_second_half_mib']:+.3f} MiB "
        f"(limit {m['heap_growth_limit_mib']:.2f}); "
        if res["tracemalloc"]
        else "(tracemalloc off, see --tracemalloc; pymalloc blocks instead) "
    )
    verdict = "PASS" if (m["ok"] and tr["ok"] and an["divergence_ok"]) else "FAIL"
    md = "\n".join(
        [
            f"# Soak: {res['t_end'] / 60:.0f} simulated minutes, 5 robots, 1 Hz exchange: "
            + verdict,
            "",
            f"Offline runner (`relloc_sim.bag.offline.run_sim`) over `bench/scenarios/"
            f"soak_5robots.yaml`; {res['events']} events, {res['lists_sent']} track lists "
            f"exchanged; {res['wall_s']:.0f} s wall ({speed:.0f}× real time), "
            f"{res['cpu_s']:.0f} s CPU.",
            "",
            f"* memory bounded: **{'yes' if m['ok'] else 'no'}** — RSS {m['rss_start_mib']:.1f} → "
            f"{m['rss_end_mib']:.1f} MiB, growth over the second half "
            f"{m['rss_growth_second_half_mib']:+.2f} MiB (limit {m['rss_growth_limit_mib']:.2f}); "
            + heap
            + f"Python allocated blocks {m['allocated_blocks_start']} → "
            f"{m['allocated_blocks_end']} (second-half trend "
            f"{m['allocated_blocks_trend_second_half_per_h']:+.0f}/h); RSS peak 1st/2nd half "
            f"{m['rss_peak_first_half_mib']:.1f} / "
            f"{m['rss_peak_second_half_mib']:.1f} MiB",
            f"* tracks bounded: **{'yes' if tr['ok'] else 'no'}** — most components in one "
            f"fuser 1st/2nd half {tr['components_max_fuser_first_half']} / "
            f"{tr['components_max_fuser_second_half']}, largest mixture "
            f"{tr['components_max_mixture']} (max_components {tr['max_components_param']}), "
            f"{tr['register_entries_end']} register entries at the end",
            f"* no divergence: **{'yes' if an['divergence_ok'] else 'no'}** — every window "
            f"after the first: worst pair position RMSE < {POS_LIMIT} m, heading RMSE < "
            f"{HEAD_LIMIT} rad, track present ≥ {PRESENT_MIN:.0%} of samples",
            "",
            table(
                [
                    "window",
                    "median pair position RMSE [m]",
                    "worst pair position RMSE [m]",
                    "worst pair heading RMSE [rad]",
                    "worst pair presence",
                    "mean pose NEES (4-D)",
                ],
                win_rows,
            ),
            "",
            table(
                [
                    "t [min]",
                    "RSS [MiB]",
                    "traced heap [MiB]",
                    "allocated blocks",
                    "components (all fusers)",
                    "max per fuser",
                    "largest mixture",
                    "register entries",
                ],
                mem_rows,
            ),
        ]
    )
    out = {
        "what": __doc__,
        "scenario": str(SCENARIO.relative_to(SCENARIO.parents[2])),
        "verdict": verdict,
        "analysis": an,
        **{k: v for k, v in res.items() if k != "acc"},
    }
    write_result("soak", out, md, seed=a.seed, quick=a.quick, t_start=t_start)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
