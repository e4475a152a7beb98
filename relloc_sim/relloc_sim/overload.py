"""Overload report of a run: inputs lost or too late per node and stream, achieved real-time factor.

Every relloc node publishes an ``<node>: inputs`` entry in ``/diagnostics``
(:mod:`relloc_filters.rosinputs`: received, lost, lag p50/p99 per topic) and its
own rejection counters; ``sim_node`` publishes its achieved real-time factor
(``achieved_rate_factor``, it slows its ``/clock`` rather than drop samples
when it falls behind). :func:`summarize` takes the last status of each
node and says whether the run was overloaded:

* **lost** — an input stream with publication sequence gaps or reported losses;
* **too late** — inputs a node received but could not place any more
  (rejected as too old / stale / behind the newest stamp, or applied at a later
  time than their stamp: ``late_clamped``).

Only those two make a warning (:attr:`OverloadReport.overloaded`): queueing
delay and a slowed simulator change no estimate, they are reported beside it.
The demo prints :func:`warning_text` under its result table (scripts/demo.sh
records ``/diagnostics`` in its bag, :func:`from_bag`); ``scripts/team.sh`` runs
``python -m relloc_sim.overload --listen`` beside the team, which prints the
same at the end.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: rejection counters that mean "received, but too late to be placed"; not
#: fuser_node's ``measurement_late``: such a fix was applied at its own stamp (the
#: fuser's out-of-sequence update, counted among its rejections for the record); and
#: the relay filter's ``increment_too_late`` (dropped; its ``increment_late`` were replayed)
LATE_KEY = re.compile(
    r"^(rejected_(?!measurement_late$).*(too_old|stale|time_backwards|late_clamped|late)"
    r"|relay_increment_too_late)\b"
)
#: an achieved real-time factor below this fraction of the requested one is reported
RATE_NOTE = 0.9


@dataclass
class StreamFigures:
    """One input stream of one node, from its last ``inputs`` status."""

    node: str
    topic: str
    received: int
    lost: int
    lag_p50: float
    lag_p99: float
    delay_p99: float


@dataclass
class OverloadReport:
    """What :func:`summarize` found (module docstring)."""

    streams: list[StreamFigures] = field(default_factory=list)
    late: dict[str, int] = field(default_factory=dict)  # "<node> <counter>": count
    rate_requested: float = math.nan
    rate_achieved: float = math.nan

    @property
    def lost(self) -> int:
        return sum(s.lost for s in self.streams)

    @property
    def overloaded(self) -> bool:
        """Inputs were actually lost or too late to be used."""
        return self.lost > 0 or sum(self.late.values()) > 0

    @property
    def slowed(self) -> bool:
        """The simulator ran slower than asked (it slowed its clock: nothing was dropped)."""
        return (
            math.isfinite(self.rate_achieved)
            and self.rate_requested > 0
            and self.rate_achieved < RATE_NOTE * self.rate_requested
        )


def _float(v: str) -> float:
    try:
        return float(v)
    except ValueError:
        return math.nan


def summarize(statuses: Iterable[Any]) -> OverloadReport:
    """Report from ``diagnostic_msgs/DiagnosticStatus``-like objects (``name``, ``values``
    with ``key``/``value``), in time order: the last status of each name counts."""
    last: dict[str, dict[str, str]] = {}
    for st in statuses:
        last[str(st.name)] = {str(kv.key): str(kv.value) for kv in st.values}
    rep = OverloadReport()
    for name, kv in sorted(last.items()):
        if name.endswith(": inputs"):
            node = name[: -len(": inputs")]
            topics = sorted({k.rsplit("/", 1)[0] for k in kv if k.endswith("/received")})
            for t in topics:
                rep.streams.append(
                    StreamFigures(
                        node=node,
                        topic=t,
                        received=int(_float(kv.get(f"{t}/received", "0")) or 0),
                        lost=max(
                            int(_float(kv.get(f"{t}/lost", "0")) or 0),
                            int(_float(kv.get(f"{t}/lost_reported", "0")) or 0),
                        ),
                        lag_p50=_float(kv.get(f"{t}/lag_p50_s", "nan")),
                        lag_p99=_float(kv.get(f"{t}/lag_p99_s", "nan")),
                        delay_p99=_float(kv.get(f"{t}/delay_p99_s", "nan")),
                    )
                )
            continue
        if "achieved_rate_factor" in kv:
            rep.rate_achieved = _float(kv["achieved_rate_factor"])
            rep.rate_requested = _float(kv.get("rate_factor", "nan"))
        for k, v in kv.items():
            n = _float(v)
            if LATE_KEY.match(k) and n > 0:
                rep.late[f"{name} {k}"] = int(n)
    return rep


def _ms(x: float) -> str:
    return f"{1e3 * x:.0f}" if math.isfinite(x) else "—"


def warning_text(rep: OverloadReport) -> str:
    """Lines to print beside the result table ('' when there is nothing to say)."""
    lines: list[str] = []
    rate = (
        f"simulator at {rep.rate_achieved:.2f}x real time (asked {rep.rate_requested:g}x)"
        if math.isfinite(rep.rate_achieved)
        else "simulator rate unknown"
    )
    if rep.overloaded:
        lines.append(
            f"WARNING: overload: {rep.lost} inputs lost, {sum(rep.late.values())} too late to "
            f"be used; {rate}. The table above is not what this configuration gives on an "
            "idle machine."
        )
        for s in rep.streams:
            if s.lost:
                lines.append(
                    f"  {s.node} {s.topic}: {s.lost} lost of {s.received + s.lost}, lag p50 "
                    f"{_ms(s.lag_p50)} ms p99 {_ms(s.lag_p99)} ms, queueing p99 "
                    f"{_ms(s.delay_p99)} ms"
                )
        for k, n in sorted(rep.late.items()):
            lines.append(f"  {k}: {n}")
        worst = sorted(
            (s for s in rep.streams if math.isfinite(s.delay_p99)), key=lambda s: -s.delay_p99
        )[:3]
        for s in worst:
            lines.append(
                f"  slowest: {s.node} {s.topic}: queueing p99 {_ms(s.delay_p99)} ms, "
                f"stamp lag p99 {_ms(s.lag_p99)} ms"
            )
    elif rep.slowed:
        lines.append(
            f"note: {rate}: the machine was too slow for the requested rate; the simulator "
            "slowed its clock, no input was lost or late."
        )
    return "\n".join(lines)


def from_bag(bag_dir: Path) -> OverloadReport | None:
    """Report from the ``/diagnostics`` recorded in a bag (None: not recorded)."""
    from relloc_sim.bag.reader import BagReader

    with BagReader(bag_dir) as reader:
        if "/diagnostics" not in reader.topics:
            return None
        statuses = []
        for m in reader.messages(["/diagnostics"]):
            statuses.extend(reader.deserialize(m).status)
    return summarize(statuses)


def listen(until_finished: bool, timeout: float) -> OverloadReport:
    """Collect ``/diagnostics`` until SIGINT/SIGTERM, ``timeout`` [s] or (with
    ``until_finished``) a few seconds after sim_node reports ``finished``."""
    import signal
    import time

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    statuses: list[Any] = []
    stop = {"at": math.inf}

    def on_diag(msg: DiagnosticArray) -> None:
        statuses.extend(msg.status)
        for st in msg.status:
            if until_finished and "sim_node" in st.name and st.message.startswith("finished"):
                stop["at"] = min(stop["at"], time.monotonic() + 3.0)

    rclpy.init()
    node = rclpy.create_node("relloc_overload_listener")
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    signal.signal(signal.SIGTERM, lambda *_: stop.update(at=0.0))
    end = time.monotonic() + timeout
    try:
        while rclpy.ok() and time.monotonic() < min(end, stop["at"]):
            rclpy.spin_once(node, timeout_sec=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return summarize(statuses)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m relloc_sim.overload", description=__doc__)
    p.add_argument("bag", nargs="?", help="bag directory with /diagnostics recorded")
    p.add_argument("--listen", action="store_true", help="listen on /diagnostics instead")
    p.add_argument(
        "--until-finished", action="store_true", help="with --listen: stop after sim_node ends"
    )
    p.add_argument("--timeout", type=float, default=3600.0, help="[s] with --listen")
    a = p.parse_args(argv)
    if a.listen:
        rep: OverloadReport | None = listen(a.until_finished, a.timeout)
    elif a.bag:
        rep = from_bag(Path(a.bag))
    else:
        p.error("give a bag or --listen")
    if rep is None:
        print("no /diagnostics in the bag", file=sys.stderr)
        return 2
    text = warning_text(rep)
    n = len({s.node for s in rep.streams})
    print(text or f"no input lost or late ({n} nodes, {len(rep.streams)} input streams)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
