"""Run every relloc benchmark and write one report (``scripts/bench.sh`` calls this).

Each benchmark is an ordinary command that writes ``bench/results/<name>.json`` and
``<name>.md``; this driver runs them with a time limit each, in two lanes (two
sequences running side by side, one per core of a 2-core machine: the soak and the
BROAD attitude benchmark in one, everything else in the other, in order, since
``accuracy`` reads what ``mrclam`` wrote), records how long each
took and whether it succeeded, and compiles ``bench/results/report.md`` with the
machine, versions, commit and seed, a headline table, and every benchmark's own
markdown. Absolute times depend on the machine and on what runs beside them; the
report's figures are meant to be read as ratios between implementations measured in
the same run.

    python bench/run_all.py            # full (about 12 minutes on 2 idle cores)
    python bench/run_all.py --quick    # a few minutes
    python bench/run_all.py --only relpose_cost,attitude_peers
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, RESULTS, ROOT, machine
from headline import headline


@dataclass
class Bench:
    """One benchmark: ``argv`` (full run), ``quick`` (extra arguments), its lane."""

    name: str
    what: str
    argv: list[str]
    quick: list[str] = field(default_factory=list)
    needs_data: str = ""
    timeout_s: float = 1500.0
    lane: int = 1
    #: the markdown it writes, relative to bench/results (default <name>.md)
    md: str = ""


def registry(seed: int) -> list[Bench]:
    py = sys.executable
    b = str(ROOT / "bench")
    s = ["--seed", str(seed)]
    mrclam = DATA / "mrclam" / "MRCLAM_Dataset6"
    broad = DATA / "broad"
    return [
        Bench(
            "soak",
            "step 7 item 6: 1 simulated hour (quick: 3 min), 5 robots, 1 Hz exchange, offline",
            [py, f"{b}/soak.py", *s],
            ["--quick"],
            timeout_s=3300.0,
            lane=0,
        ),
        Bench(
            "attitude_peers",
            "RINCF/NCF/EKF AHRS vs vqf, ahrs Madgwick/Mahony, imufusion on BROAD (metrics, cost)",
            [py, f"{b}/attitude_peers.py", "--broad", str(broad), "--jobs", "1", *s],
            ["--quick"],
            needs_data=str(broad),
            lane=0,
        ),
        Bench(
            "relpose_cost",
            "per-update cost of IEKF, EKF, ssIEKF, SE(3) IEKF, filterpy EKF "
            "(relloc_filters.bench_relpose --only cost)",
            [
                py,
                "-m",
                "relloc_filters.bench_relpose",
                "--out",
                str(RESULTS),
                "--only",
                "cost",
                "--seed",
                str(seed),
            ],
            ["--quick"],
        ),
        Bench(
            "relpose_filterpy",
            "IEKF, EKF, ssIEKF, SE(3) IEKF beside filterpy's EKF on the same model and inputs "
            "over a §4.4.1 run: cost ratio and accuracy equality",
            [py, f"{b}/relpose_filterpy.py", *s],
            ["--quick"],
        ),
        Bench(
            "scale",
            "bounded fuser vs all-to-all vs centralized EKF CPU/memory for 5-100 robots; "
            "bytes/s on /relloc/tracks (float64, compact); accuracy inside the neighbourhood",
            [py, f"{b}/scale.py", *s],
            ["--quick"],
        ),
        Bench(
            "relay_bandwidth",
            "fusion=relay bytes/s per robot for 5-100 robots (increment packets + compact "
            "list) beside the raw relay of all measurements (reads scale.json: after scale)",
            [py, f"{b}/relay_bandwidth.py"],
        ),
        Bench(
            "team_dds",
            "12 fuser_node processes over DDS: convergence, list backlog, CPU per node",
            [py, f"{b}/team_dds.py", "--domain-id", "193", *s],
            ["--quick"],
            lane=0,
        ),
        Bench(
            "latency_dds",
            "measurement publish -> estimate publish over DDS, 5 fuser_node processes",
            [py, f"{b}/latency_dds.py", "--domain-id", "191", *s],
            ["--quick"],
        ),
        Bench(
            "attitude_node_load",
            "attitude_node (node defaults) at a 1 kHz IMU: CPU share of one process",
            [py, f"{b}/attitude_node_load.py", "--domain-id", "193", *s],
            ["--quick"],
        ),
        Bench(
            "driver",
            "sensor driver parser throughput and byte-to-publish latency (bench_driver)",
            [
                py,
                "-m",
                "relloc_sensor_driver.bench_driver",
                "--out",
                str(RESULTS / "driver.json"),
                "--domain-id",
                "192",
            ],
            ["--frames", "5000", "--seconds", "3"],
        ),
        Bench(
            "attitude_rate_cases",
            "thesis §4.4.3 rate cases and per-update cost of the attitude filters "
            "(relloc_filters.bench_attitude; its BROAD part is replaced by attitude_peers)",
            [
                py,
                "-m",
                "relloc_filters.bench_attitude",
                "--broad",
                str(ROOT / "bench" / "no-broad-here"),
                "--out",
                str(RESULTS / "attitude_rate_cases"),
                "--seed",
                str(seed),
            ],
            ["--quick"],
            md="attitude_rate_cases/attitude_broad.md",
        ),
        Bench(
            "mrclam",
            "MRCLAM dataset 6: fuser (+ known map, SLAM) vs centralized EKF (mrclam_eval)",
            [
                py,
                "-m",
                "relloc_sim.mrclam_eval",
                str(mrclam),
                "--out",
                str(RESULTS / "mrclam"),
                "--seed",
                str(seed),
            ],
            ["--duration", "40"],
            needs_data=str(mrclam),
        ),
        Bench(
            "mrclam_honest",
            "MRCLAM dataset 6, honest protocol: noise figures calibrated on the second half, "
            "first half scored (known map + fuser, b', centralized EKF; the other direction: "
            "--split first; issue 14)",
            [
                py,
                "-m",
                "relloc_sim.mrclam_eval",
                str(mrclam),
                "--configs",
                "b_map",
                "--split",
                "second",
                "--duration",
                "450",
                "--relpose-target-velocities",
                "off",
                "--colo-rate",
                "0",
                "--out",
                str(RESULTS / "mrclam_dataset6_calib_second"),
                "--seed",
                str(seed),
            ],
            ["--duration", "40"],
            needs_data=str(mrclam),
            md="mrclam_dataset6_calib_second.md",
        ),
        Bench(
            "fusion_mrclam",
            "issue 16 item 3: MRCLAM dataset 6 robot-to-robot (configuration a) per fusion mode "
            "(ci, sd, relay) beside the centralized EKF",
            [py, f"{b}/fusion_mrclam.py"],
            ["--quick"],
            needs_data=str(mrclam),
            timeout_s=3600.0,
        ),
        Bench(
            "accuracy",
            "distributed fuser (fusion ci, sd, relay) vs centralized EKF (same initialisation "
            "and truth-started): thesis §5.4.3 MC, §5.4.2, §6.3.2, MRCLAM 6",
            [py, f"{b}/accuracy.py", "--workers", "1", *s],
            ["--quick"],
            timeout_s=5400.0,
        ),
        Bench(
            "fusion_modes",
            "issue 16: CI, SD, ICI and the measurement relay vs the centralized EKF "
            "(§5.4.3 MC, §5.4.2 multi-rate): RMSE ratios, ANEES in band",
            [py, f"{b}/fusion_modes.py", "--workers", "1", "--modes", "ci,sd,ici,relay", *s],
            ["--quick"],
            timeout_s=3300.0,
        ),
    ]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="short versions (under 3 minutes)")
    p.add_argument("--only", default="", help="comma list of benchmark names")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    benches = registry(args.seed)
    if args.only:
        wanted = set(args.only.split(","))
        unknown = wanted - {b.name for b in benches}
        if unknown:
            p.error(f"unknown benchmark(s) {sorted(unknown)}; known: {[b.name for b in benches]}")
        benches = [b for b in benches if b.name in wanted]
    info = machine()
    t_all = time.monotonic()
    results: dict[str, dict[str, Any]] = {}

    def lane(items: list[Bench]) -> None:
        for b in items:
            results[b.name] = run_one(b, args.quick)

    lanes = sorted({b.lane for b in benches})
    threads = [
        threading.Thread(target=lane, args=([b for b in benches if b.lane == k],)) for k in lanes
    ]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    runs = [results[b.name] for b in benches]
    summary = {
        "machine": info,
        "quick": args.quick,
        "seed": args.seed,
        "runs": runs,
        "total_seconds": round(time.monotonic() - t_all, 1),
    }
    (RESULTS / "run_all.json").write_text(json.dumps(summary, indent=2))
    write_report(summary)
    print(f"[bench] report: {RESULTS / 'report.md'}", flush=True)
    return 0 if all(r["status"] == "ok" or r["status"].startswith("skipped") for r in runs) else 1


def run_one(b: Bench, quick: bool) -> dict[str, Any]:
    if b.needs_data and not Path(b.needs_data).is_dir():
        print(f"[bench] {b.name}: skipped ({b.needs_data} not present)", flush=True)
        return {
            "name": b.name,
            "what": b.what,
            "status": f"skipped: {b.needs_data} not present",
            "seconds": 0.0,
            "lane": b.lane,
        }
    cmd = b.argv + (b.quick if quick else [])
    print(f"[bench] {b.name}: {b.what}", flush=True)
    t0 = time.monotonic()
    (RESULTS / (b.md or f"{b.name}.md")).unlink(missing_ok=True)
    try:
        proc = subprocess.run(
            cmd,
            cwd=ROOT,
            timeout=b.timeout_s / (6 if quick else 1),
            capture_output=True,
            text=True,
        )
        status = "ok" if proc.returncode == 0 else f"failed (exit {proc.returncode})"
        log = proc.stdout + proc.stderr
    except subprocess.TimeoutExpired as exc:
        status = "timed out"
        log = str(exc.stdout or "") + str(exc.stderr or "")
    dt = time.monotonic() - t0
    (RESULTS / f"{b.name}.log").write_text(log)
    print(f"[bench] {b.name}: {status} in {dt:.0f} s", flush=True)
    return {
        "name": b.name,
        "what": b.what,
        "status": status,
        "seconds": round(dt, 1),
        "lane": b.lane,
        "command": " ".join(cmd),
        "md": b.md or f"{b.name}.md",
    }


def write_report(summary: dict[str, Any]) -> None:
    info = summary["machine"]
    lines = [
        "# relloc benchmark report",
        "",
        f"Machine: {info['cpu']} ({info['cores']} cores), {info['platform']}, "
        f"Python {info['python']}; commit {info['commit']}; seed {summary['seed']}; "
        f"{'quick' if summary['quick'] else 'full'} run, {summary['total_seconds']:.0f} s in all.",
        "",
        "Versions: "
        + ", ".join(f"{k[8:]} {v}" for k, v in info.items() if k.startswith("version_")),
        "",
        f"Load average at the start: {info['load_average_at_start']} (the machine is shared; "
        "two benchmark lanes run side by side). Absolute times are this machine's; compare "
        "implementations by the ratios measured in the same run.",
        "",
        *headline(RESULTS),
        "",
        "## Benchmarks run",
        "",
        "| benchmark | what | lane | status | seconds |",
        "|---|---|---|---|---|",
    ]
    for r in summary["runs"]:
        lines.append(
            f"| {r['name']} | {r.get('what', '')} | {r.get('lane', '')} | {r['status']} | "
            f"{r['seconds']} |"
        )
    for r in summary["runs"]:
        md = RESULTS / r.get("md", f"{r['name']}.md")
        lines += ["", f"## {r['name']}", ""]
        if md.exists():
            body = md.read_text().strip().splitlines()
            # demote the benchmark's own headings below the report's
            lines += [("##" + ln) if ln.startswith("#") else ln for ln in body]
        else:
            lines.append(f"(no {md.name}: {r['status']}; see {r['name']}.log)")
    (RESULTS / "report.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
