"""sim_node: run a scenario and publish it like the real robots would.

Publishes, per robot namespace ``/robotN``, the same topics and types as the
real nodes (``relloc/range_bearing``, ``relloc/detections``, ``imu/data_raw``,
``imu/mag``, ``odom``), ground truth on ``/truth/robotN`` (and the 8-D
relative truth on ``/truth/robotN/relative_poses``), the simulation time on
``/clock`` (consumers run with ``use_sim_time:=true``) and its status on
``/diagnostics``. Topics, frames and stamps: :mod:`relloc_sim.convert`.

Pacing: ``rate_factor`` 1 is real time, 10 ten times faster, 0 as fast as
possible. The node itself always runs on the steady wall clock (it is the
clock source). Output is deterministic given ``scenario`` and ``seed``.
When the machine cannot keep up (the node is descheduled, or publishing takes
longer than the sim time it covers), the simulator slows its ``/clock``
instead of catching up in a burst that would overflow its subscribers'
queues: it never runs more than 0.25 s (wall) behind its schedule, the
schedule moves back instead. Every sample is published, at the same sim
time; the achieved real-time factor (sim time / wall time since the start) is
``achieved_rate_factor`` in ``/diagnostics`` and ``slowed_s`` the wall
seconds the clock was held back. With ``start_wall_time`` (a time base shared
with other instances) the schedule cannot move: the node catches up instead.

Split simulation (one robot's sensors per host, e.g. the network-namespace
partition test): ``robots`` ([] = all) limits the published topics to those
robots' (their sensors, their ``/truth/robotN``); ``start_wall_time`` (epoch
seconds, 0 = off) makes several instances share one time base without
``/clock``: sim time 0 is that system-clock instant, every stamp is
``start_wall_time + t`` and the run is paced at real time against the system
clock (``rate_factor`` must be 1, ``stamp_offset`` 0), so consumers run on
wall time (``use_sim_time`` false). Same ``scenario`` and ``seed`` give every
instance the identical world.

All the simulation is :class:`relloc_sim.core.world.Simulator`; this file only
paces it and turns events into messages.
"""

from __future__ import annotations

import collections
import math
import sys
import time
from collections.abc import Iterator
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg

from relloc_filters.rosutil import publish_diagnostics, spin
from relloc_sim import convert
from relloc_sim.core.events import (
    Event,
    ImuEvent,
    MagEvent,
    OdomEvent,
    RangeBearingEvent,
    RelativeTruthEvent,
    ScanEvent,
    TruthEvent,
)
from relloc_sim.core.scenario import ImuConfig, MagConfig, ScenarioError, load_scenario
from relloc_sim.core.world import Simulator

_BATCH_WALL_S = 0.02  # longest time one timer callback may publish for
#: [s of sim time × rate_factor⁻¹, i.e. wall] the schedule may run ahead of what has been
#: published before the simulator slows its clock instead of catching up in a burst
_MAX_BEHIND_WALL_S = 0.25
_PROGRESS_STEP_S = 5.0  # sim seconds between progress lines in the log ...
_PROGRESS_WALL_S = 10.0  # ... or wall seconds, whichever is shorter


def _events_of(sim: Simulator, t_end: float) -> Iterator[Event]:
    yield from sim.run(t_end)


def _robot_of(ev: Event) -> int:
    """The robot whose topic an event goes to (the observer for measurements)."""
    if isinstance(ev, RangeBearingEvent | ScanEvent | RelativeTruthEvent):
        return int(ev.observer_id)
    if isinstance(ev, ImuEvent | MagEvent | OdomEvent | TruthEvent):
        return int(ev.robot_id)
    raise TypeError(f"not an event: {type(ev).__name__}")


class SimNode(Node):
    """Paces a :class:`Simulator` against the wall clock and publishes its events."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("sim_node", **kwargs)
        ro = {"read_only": True}
        self.declare_parameter(
            "scenario",
            "demo_3robots",
            ParameterDescriptor(
                description="Ready-made scenario name (config/scenarios) or a YAML path.",
                **ro,
            ),
        )
        self.declare_parameter(
            "seed",
            0,
            ParameterDescriptor(
                description="Seed of every random stream; same seed, same output.",
                integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1, step=1)],
                **ro,
            ),
        )
        self._declare_seconds(
            "rate_factor",
            1.0,
            1000.0,
            "Sim s per wall s: 1 real time, >1 faster, 0 as fast as possible.",
        )
        self._declare_seconds(
            "duration", 0.0, 1.0e6, "Sim time [s] to run; 0 uses the scenario's duration."
        )
        self._declare_seconds(
            "stamp_offset", 0.0, 4.0e9, "Added to sim time in every stamp and on /clock [s]."
        )
        self.declare_parameter(
            "publish_clock",
            True,
            ParameterDescriptor(description="Publish the sim time on /clock.", **ro),
        )
        self.declare_parameter(
            "publish_relative_truth",
            True,
            ParameterDescriptor(
                description="Publish /truth/robotN/relative_poses (8-D relative truth).", **ro
            ),
        )
        self.declare_parameter(
            "exit_when_done",
            True,
            ParameterDescriptor(
                description="Shut the node down after the last event (after linger_s).", **ro
            ),
        )
        self._declare_seconds(
            "linger_s", 1.0, 3600.0, "Wall seconds to keep running after the last event [s]."
        )
        self._declare_seconds(
            "start_delay_s",
            0.0,
            3600.0,
            "Wall s to wait before sim time starts (subscribers connect).",
        )
        self.declare_parameter(
            "publish_range_bearing",
            True,
            ParameterDescriptor(
                description="Publish relloc/range_bearing; false when real sensor_nodes, fed by "
                "the byte-level node emulator, produce the measurements instead.",
                **ro,
            ),
        )
        self.declare_parameter(
            "robots",
            Parameter.Type.INTEGER_ARRAY,
            ParameterDescriptor(
                description="Publish only these robots' topics (sensors and /truth/robotN); "
                "unset or [] = every robot of the scenario.",
                **ro,
            ),
        )
        self._declare_seconds(
            "start_wall_time",
            0.0,
            4.0e9,
            "System-clock epoch time [s] of sim time 0 shared by several instances; stamps are "
            "start_wall_time + t, paced at real time; 0 = off.",
        )
        p = self.get_parameter
        self.publish_range_bearing = bool(p("publish_range_bearing").value)
        self.scenario = load_scenario(str(p("scenario").value))
        self.seed = int(p("seed").value)
        self.rate_factor = float(p("rate_factor").value)
        duration = float(p("duration").value)
        self.t_end = duration if duration > 0.0 else self.scenario.duration
        self.stamp_offset = float(p("stamp_offset").value)
        self.publish_clock = bool(p("publish_clock").value)
        self.exit_when_done = bool(p("exit_when_done").value)
        self.linger_s = float(p("linger_s").value)
        self.start_delay_s = float(p("start_delay_s").value)
        self.start_wall_time = float(p("start_wall_time").value)
        if self.start_wall_time > 0.0 and (self.rate_factor != 1.0 or self.stamp_offset != 0.0):
            raise ScenarioError(
                "start_wall_time needs rate_factor 1 and stamp_offset 0 (stamps are "
                "start_wall_time + t)"
            )
        try:
            chosen = [int(r) for r in (p("robots").value or [])]
        except ParameterUninitializedException:
            chosen = []
        known = {r.id for r in self.scenario.robots}
        unknown = sorted(set(chosen) - known)
        if unknown:
            raise ScenarioError(f"parameter robots: {unknown} not in the scenario {sorted(known)}")
        self.robots: set[int] = set(chosen) if chosen else known
        sim = Simulator(
            self.scenario, self.seed, pair_truth=bool(p("publish_relative_truth").value)
        )
        self.events = _events_of(sim, self.t_end)
        self.pending: Event | None = None

        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        if self.start_wall_time > 0.0:
            self.stamp_offset = self.start_wall_time
        self.pubs: dict[str, Any] = {}
        self._create_publishers(sim)
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", QoSProfile(depth=10))
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", QoSProfile(depth=10))
        self.counts: collections.Counter[str] = collections.Counter()
        self.sim_now = 0.0
        self.finished_at: float | None = None
        self.done = False
        self.max_lag = 0.0
        self.slowed_s = 0.0  # wall seconds the schedule was moved back (clock slowed)
        self.next_progress = _PROGRESS_STEP_S  # sim time [s] of the next progress line
        self.progress_wall = self._wall()  # wall time of the last progress line
        self.wall_start = self._wall() + self.start_delay_s
        if self.start_wall_time > 0.0:
            # sim time 0 is a system-clock instant shared by every instance
            self.wall_start += self.start_wall_time - time.time()
        self.timer = self.create_timer(0.005, self._step, clock=self.wall)
        self.diag_timer = self.create_timer(1.0, self._diagnostics, clock=self.wall)
        self.get_logger().info(
            f"scenario {self.scenario.name!r}: {len(self.scenario.robots)} robots, "
            f"{self.t_end:.1f} s, seed {self.seed}, rate_factor {self.rate_factor:g}"
        )

    # ------------------------------------------------------------ helpers

    def _declare_seconds(self, name: str, default: float, upper: float, description: str) -> None:
        """A read-only float parameter in [0, upper]; integers (``rate_factor:=2``) are accepted."""
        self.declare_parameter(
            name,
            default,
            ParameterDescriptor(
                description=f"{description} Range [0, {upper:g}].",
                read_only=True,
                dynamic_typing=True,
            ),
        )
        value = self.get_parameter(name).value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"parameter {name}: expected a number, got {value!r}")
        if not 0.0 <= float(value) <= upper:
            raise ScenarioError(f"parameter {name}: {value} is outside [0, {upper:g}]")

    def _wall(self) -> float:
        return self.wall.now().nanoseconds * 1e-9

    def _create_publishers(self, sim: Simulator) -> None:
        """One publisher per topic, created up front so the graph shows them at once."""
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu, MagneticField

        from relloc_msgs.msg import RangeBearing, RangeBearingArray, RelativePoseArray

        qos = QoSProfile(depth=100)  # drivers publish with system defaults (REP 2003)
        for r in self.scenario.robots:
            n = r.id
            if n not in self.robots:
                continue
            topics: dict[str, Any] = {f"/truth/robot{n}": Odometry}
            if sim.pair_truth and len(self.scenario.robots) > 1:
                topics[f"/truth/robot{n}/relative_poses"] = RelativePoseArray
            if "range_bearing" in r.sensors and self.publish_range_bearing:
                topics[f"/robot{n}/relloc/range_bearing"] = RangeBearing
            if "laser" in r.sensors:
                topics[f"/robot{n}/relloc/detections"] = RangeBearingArray
            if "imu" in r.sensors:
                topics[f"/robot{n}/imu/data_raw"] = Imu
            if "mag" in r.sensors:
                topics[f"/robot{n}/imu/mag"] = MagneticField
            if "odom" in r.sensors:
                topics[f"/robot{n}/odom"] = Odometry
            for name, typ in topics.items():
                self.pubs[name] = self.create_publisher(typ, name, qos)
        self._imu_var: dict[int, tuple[float, float]] = {}
        self._mag_var: dict[int, float] = {}
        for r in self.scenario.robots:
            imu = r.sensors.get("imu")
            if isinstance(imu, ImuConfig):
                self._imu_var[r.id] = (imu.sigma_gyro**2, imu.sigma_accel**2)
            mag = r.sensors.get("mag")
            if isinstance(mag, MagConfig):
                self._mag_var[r.id] = mag.sigma**2

    def _publish(self, ev: Event) -> None:
        kw: dict[str, float] = {}
        if isinstance(ev, ImuEvent):
            g, a = self._imu_var.get(ev.robot_id, (0.0, 0.0))
            kw = {"gyro_var": g, "accel_var": a}
        elif isinstance(ev, MagEvent):
            kw = {"mag_var": self._mag_var.get(ev.robot_id, 0.0)}
        if isinstance(ev, RangeBearingEvent) and not self.publish_range_bearing:
            return
        if _robot_of(ev) not in self.robots:
            return
        topic = convert.topic_of(ev)
        self.pubs[topic].publish(convert.to_msg(ev, self.stamp_offset, **kw))
        self.counts[type(ev).__name__] += 1

    def _publish_clock(self, t: float) -> None:
        if not self.publish_clock:
            return
        msg = ClockMsg()
        msg.clock.sec, msg.clock.nanosec = convert.split_stamp(t + self.stamp_offset)
        self.clock_pub.publish(msg)

    # --------------------------------------------------------------- loop

    def _step(self) -> None:
        now = self._wall()
        if self.done:
            if self.exit_when_done and now - (self.finished_at or now) >= self.linger_s:
                self.timer.cancel()
                raise SystemExit(0)
            return
        if now < self.wall_start:
            return
        if self.pending is None:
            self.pending = next(self.events, None)
        horizon = self._horizon(now, self.pending)
        deadline = now + _BATCH_WALL_S
        while self.context.ok():  # a signal may shut the context down mid-batch
            if self.pending is None:
                self.pending = next(self.events, None)
                if self.pending is None:
                    self._finish(now)
                    return
            ev = self.pending
            if horizon is not None and ev.t > horizon:
                return
            if ev.t > self.sim_now:
                self.sim_now = ev.t
                self._publish_clock(ev.t)
                if ev.t >= self.next_progress or now - self.progress_wall >= _PROGRESS_WALL_S:
                    self._log_progress(now)
            self._publish(ev)
            self.pending = None
            if self._wall() > deadline:
                if horizon is not None:
                    self.max_lag = max(self.max_lag, horizon - self.sim_now)
                return

    def _horizon(self, now: float, pending: Event | None) -> float | None:
        """Sim time due at wall time ``now`` (None: as fast as possible); the schedule is
        moved back when the next unpublished event ``pending`` was due more than
        ``_MAX_BEHIND_WALL_S`` ago (module docstring)."""
        if self.rate_factor <= 0:
            return None
        behind = 0.0
        if pending is not None:
            behind = (now - self.wall_start) - pending.t / self.rate_factor
        if self.start_wall_time <= 0.0 and behind > _MAX_BEHIND_WALL_S:
            self.wall_start += behind - _MAX_BEHIND_WALL_S
            self.slowed_s += behind - _MAX_BEHIND_WALL_S
        return (now - self.wall_start) * self.rate_factor

    def achieved_rate(self, now: float | None = None) -> float:
        """Sim time published / wall time since sim time 0 (nan before the start)."""
        now = self._wall() if now is None else now
        if self.finished_at is not None:
            now = self.finished_at
        elapsed = now - (self.wall_start - self.slowed_s)
        return self.sim_now / elapsed if elapsed > 0.0 else float("nan")

    def _log_progress(self, now: float) -> None:
        """A ``progress:`` line every ``_PROGRESS_STEP_S`` of sim time or ``_PROGRESS_WALL_S``
        of wall time, whichever comes first (the demo reads them to tell slow from stalled)."""
        self.progress_wall = now
        self.next_progress = (math.floor(self.sim_now / _PROGRESS_STEP_S) + 1) * _PROGRESS_STEP_S
        self.get_logger().info(
            f"progress: sim time {self.sim_now:.1f}/{self.t_end:.1f} s, achieved rate factor "
            f"{self.achieved_rate(now):.2f}"
        )

    def _finish(self, now: float) -> None:
        self.done = True
        self.finished_at = now
        self._publish_clock(self.t_end)
        self._diagnostics()
        total = sum(self.counts.values())
        self.get_logger().info(
            f"scenario {self.scenario.name!r} done: {total} messages, sim time {self.t_end:.2f} s, "
            f"wall {now - self.wall_start + self.slowed_s:.2f} s, achieved rate factor "
            f"{self.achieved_rate(now):.2f} (asked {self.rate_factor:g}; clock slowed "
            f"{self.slowed_s:.2f} s)"
        )

    def _diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = "relloc_sim: sim_node"
        st.hardware_id = f"scenario {self.scenario.name}"
        st.level = DiagnosticStatus.OK
        st.message = "finished" if self.done else "running"
        if self.rate_factor > 0 and self.max_lag > 0.5 * self.rate_factor:
            st.level = DiagnosticStatus.WARN
            st.message += f"; behind schedule by up to {self.max_lag:.2f} s sim time"
        values = {
            "scenario": self.scenario.name,
            "seed": str(self.seed),
            "sim_time_s": f"{self.sim_now:.3f}",
            "t_end_s": f"{self.t_end:.3f}",
            "rate_factor": f"{self.rate_factor:g}",
            "achieved_rate_factor": f"{self.achieved_rate():.3f}",
            "slowed_s": f"{self.slowed_s:.3f}",
            "samples_dropped": "0",  # never: behind schedule, the clock slows
            "robots": ",".join(str(r) for r in sorted(self.robots)),
            **{f"published/{k}": str(v) for k, v in sorted(self.counts.items())},
        }
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        publish_diagnostics(self, self.diag_pub, st)


def _on_error(exc: BaseException) -> int:
    """Exit code for an exception that ended :func:`main`'s spin; re-raises real failures."""
    if isinstance(exc, ScenarioError):
        print(f"sim_node: invalid configuration: {exc}", file=sys.stderr)
        return 2
    if isinstance(exc, SystemExit):
        return 0
    # SIGINT/SIGTERM shut the context down; a publish racing with it fails
    # with "context is invalid". That is a clean stop, anything else is not.
    if isinstance(exc, Exception) and not rclpy.ok():
        return 0
    raise exc


def main(args: list[str] | None = None) -> None:
    code = spin(SimNode, args, on_error=_on_error)
    if code:
        sys.exit(code)


if __name__ == "__main__":
    main()
