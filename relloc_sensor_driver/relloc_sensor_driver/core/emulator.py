"""Byte-level emulator of the relloc sensor nodes (thesis §2.3.2-2.3.4).

The emulated nodes share one serial link with the host, as real nodes share
the coordinator's XBee radio in transparent mode: the host writes CYCLE_SYNC
frames, every node listed with role RECEIVE measures the slot's transmitter
and answers with a MEASUREMENT frame; each node also sends a HEARTBEAT about
once a second.

Raw values come from the *inverse* calibrated models
(:mod:`.calibration`): given the true relative position of the transmitter in
the receiver's array frame {S}, the emulator draws the measured quantities
with the thesis' noise figures and converts them to what a node reports:

* range r + ν_r, σ_r = 9.7 mm (§2.3.3.1)   → TOAs via the inverse of eq. (2.1)
* ultrasonic AOA + ν_AOA, σ = 5.8° (§2.3.3.2) → TOA differences, inverse of eq. (2.3)
* IR azimuth/elevation + noise, σ = 0.3° / 0.2° (Table 2.2) → pixels via eq. (2.4)
* pan angle: the IRST servo points the camera at the target with a tracking
  error (σ 2° by default) inside its travel limits.

Faults on demand (:class:`Faults`): report dropouts, IR misses, gross outliers
(multipath: a late reflection and a random direction), 40 kHz interference
bursts (early false pulses on some receivers, sometimes flagged by the node),
corrupted bytes and garbage between frames.

Geometry is a callback ``geometry(t) -> {robot_id: (position xyz [m], attitude)}``
in a common world frame (z up); the attitude is a yaw [rad] (array level) or the body's
unit quaternion (w, x, y, z) in the world frame, and a node's array frame {S} is its
robot's body frame: a tilted MAV's array tilts with it, as on the real robot, and
the driver's fixes (frame ``base_link``) are levelled downstream with the attitude
estimate. ``relloc_sim`` can pass its own callback.

Nothing here does I/O except :class:`PtyLink`, which owns a pseudo-terminal.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import select
import tty
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from relloc_filters.geometry import cartesian_to_polar, quat_wxyz_to_rotmat, rot_z

from .calibration import DEG, NodeCalibration
from .protocol import (
    CycleSync,
    FrameParser,
    Heartbeat,
    MeasurementReport,
    Role,
    Status,
    encode,
)
from .xbee import ApiDecoder, encode_api, parse_transmit_request, receive_packet

FloatArray = NDArray[np.float64]
XBEE_ADDRESS_BASE = 0x0013A20000000000  # Digi OUI; node id in the low bits
Pose = tuple[Sequence[float], float | Sequence[float]]
Geometry = Callable[[float], Mapping[int, Pose]]


# ------------------------------------------------------------------------ geometry


def relative_position(poses: Mapping[int, Pose], observer: int, target: int) -> FloatArray:
    """(3,) [m] target's array origin in the observer's array frame {S}:
    ``R_oᵀ (p_t − p_o)`` with R_o = R_z(yaw_o), or the rotation of the observer's
    quaternion (w, x, y, z) when its pose carries one (module docstring)."""
    p_o, att_o = poses[observer]
    p_t, _ = poses[target]
    if isinstance(att_o, int | float):
        R_o = rot_z(float(att_o))
    else:
        R_o = quat_wxyz_to_rotmat(np.asarray(att_o, dtype=float))
    return R_o.T @ (np.asarray(p_t, dtype=float) - np.asarray(p_o, dtype=float))


def relative_polar(poses: Mapping[int, Pose], observer: int, target: int) -> FloatArray:
    """(r [m], azimuth [rad], elevation [rad]) of target in observer's {S}."""
    return cartesian_to_polar(relative_position(poses, observer, target))


def geometry_from_dict(spec: Mapping[str, Any]) -> Geometry:
    """Geometry callback from a YAML-style spec::

        robots:
          1: {position: [0, 0, 0.3], yaw_deg: 0}
          2: {circle: {center: [0, 0, 0.4], radius: 2.0, period_s: 30, phase_deg: 90}}
          3: {line: {start: [1, -2, 0.3], velocity: [0.1, 0, 0]}, yaw_deg: 0}

    ``circle``: counter-clockwise, heading along the tangent; ``line``: constant
    velocity, fixed yaw. Time ``t`` [s] since the emulator started.
    """
    robots = spec.get("robots", spec)
    fns: dict[int, Callable[[float], Pose]] = {}
    for key, r in robots.items():
        rid = int(key)
        yaw0 = float(r.get("yaw_deg", 0.0)) * DEG
        if "circle" in r:
            c = r["circle"]
            center = np.asarray(c.get("center", [0, 0, 0]), dtype=float)
            radius = float(c["radius"])
            omega = 2 * math.pi / float(c.get("period_s", 30.0))
            phase = float(c.get("phase_deg", 0.0)) * DEG

            def circ(t: float, center=center, radius=radius, omega=omega, phase=phase) -> Pose:
                phi = phase + omega * t
                p = center + radius * np.array([math.cos(phi), math.sin(phi), 0.0])
                return (tuple(p), phi + math.pi / 2)

            fns[rid] = circ
        elif "line" in r:
            ln = r["line"]
            start = np.asarray(ln["start"], dtype=float)
            vel = np.asarray(ln.get("velocity", [0, 0, 0]), dtype=float)

            def line(t: float, start=start, vel=vel, yaw0=yaw0) -> Pose:
                return (tuple(start + vel * t), yaw0)

            fns[rid] = line
        else:
            pos = tuple(float(v) for v in r.get("position", [0.0, 0.0, 0.0]))

            def static(t: float, pos=pos, yaw0=yaw0) -> Pose:
                return (pos, yaw0)

            fns[rid] = static

    def geometry(t: float) -> dict[int, Pose]:
        return {rid: fn(t) for rid, fn in fns.items()}

    return geometry


def load_geometry(path: str | Path) -> Geometry:
    with open(path, encoding="utf-8") as fh:
        return geometry_from_dict(yaml.safe_load(fh) or {})


# --------------------------------------------------------------------------- nodes


@dataclass(frozen=True)
class Noise:
    """Injected measurement noise (std), thesis §2.3.3 / Table 2.2. SI units."""

    sigma_r: float = 0.0096978  # [m]
    sigma_az: float = 0.3 * DEG  # [rad] IR azimuth
    sigma_el: float = 0.2 * DEG  # [rad] IR elevation
    sigma_aoa: float = 5.8005 * DEG  # [rad] ultrasonic AOA
    sigma_pan: float = 2.0 * DEG  # [rad] IRST tracking error of the pan servo
    pan_limit: float = 175.0 * DEG  # [rad] servo travel ±

    @classmethod
    def zero(cls) -> Noise:
        return cls(0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Faults:
    """Fault injection probabilities (per report unless stated)."""

    p_dropout: float = 0.0  # report never sent
    p_ir_miss: float = 0.0  # marker not detected (occlusion)
    p_outlier: float = 0.0  # gross multipath: late reflection + random direction
    p_interference: float = 0.0  # 40 kHz burst: early false pulses on 1-3 receivers
    p_interference_flagged: float = 0.5  # ... of which the node flags US_SATURATED
    p_corrupt: float = 0.0  # per frame: one byte flipped on the wire
    p_garbage: float = 0.0  # per frame: 1-40 random bytes before it

    def any_byte_faults(self) -> bool:
        return self.p_corrupt > 0 or self.p_garbage > 0


@dataclass
class Truth:
    """Ground truth of one emitted report (for tests and accuracy benchmarks)."""

    observer_id: int
    target_id: int
    cycle: int
    slot: int
    t: float
    range: float
    azimuth: float
    elevation: float
    kind: str  # "ok", "outlier", "interference", "interference_flagged"


class EmulatedNode:
    """One sensor node: turns true relative geometry into a raw MeasurementReport.

    Args:
        node_id: robot id.
        calibration: the node's models; their *inverses* generate the raw data.
        noise, faults: see :class:`Noise`, :class:`Faults`.
        rng: numpy Generator (seeded by the caller).
    """

    def __init__(
        self,
        node_id: int,
        calibration: NodeCalibration | None = None,
        noise: Noise | None = None,
        faults: Faults | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.node_id = node_id
        self.cal = calibration or NodeCalibration()
        self.noise = noise or Noise()
        self.faults = faults or Faults()
        self.rng = rng if rng is not None else np.random.default_rng(node_id)

    def measure(
        self, rel_s: FloatArray, cycle: int, slot: int, transmitter_id: int, t: float = 0.0
    ) -> tuple[MeasurementReport | None, Truth]:
        """Report for a slot where ``transmitter_id`` sits at ``rel_s`` (3,) [m] in {S}."""
        rng, nz, f, cal = self.rng, self.noise, self.faults, self.cal
        r, az, el = (float(v) for v in cartesian_to_polar(rel_s))
        truth = Truth(self.node_id, transmitter_id, cycle, slot, t, r, az, el, "ok")
        if rng.random() < f.p_dropout:
            return None, truth
        status = int(Status.OK)
        pan = float(np.clip(az + rng.normal(0.0, nz.sigma_pan), -nz.pan_limit, nz.pan_limit))
        # range and ultrasonic AOA in the measurement domain, then the inverse models
        r_meas = r + rng.normal(0.0, nz.sigma_r)
        aoa_meas = az + rng.normal(0.0, nz.sigma_aoa)
        if rng.random() < f.p_outlier:
            truth.kind = "outlier"
            r_meas += rng.uniform(0.4, 2.5)  # reflection path
            aoa_meas = rng.uniform(-math.pi, math.pi)
        t_first = cal.range.toa(r_meas)  # inverse of eq. (2.1)
        toa = list(cal.aoa.toas(aoa_meas, t_first))  # inverse of eq. (2.3)
        if rng.random() < f.p_interference:
            truth.kind = "interference"
            k = int(rng.integers(1, 4))
            for i in rng.choice(4, size=k, replace=False):
                toa[int(i)] = rng.uniform(0.3e-3, max(0.31e-3, t_first - 0.5e-3))
            if rng.random() < f.p_interference_flagged:
                status |= int(Status.US_SATURATED)
                truth.kind = "interference_flagged"
        # IR bearing through the inverse of eq. (2.4)
        az_ir = az + rng.normal(0.0, nz.sigma_az)
        el_ir = el + rng.normal(0.0, nz.sigma_el)
        u, v, seen = cal.camera.pixel_for_bearing(az_ir, el_ir, r, pan)
        if seen and rng.random() < f.p_ir_miss:
            seen = False
        rep = MeasurementReport(
            node_id=self.node_id,
            cycle=cycle,
            slot=slot,
            transmitter_id=transmitter_id,
            role=Role.RECEIVE,
            status=status,
            toa=(toa[0], toa[1], toa[2], toa[3]),
            ir_seen=seen,
            ir_u=u if seen else math.nan,
            ir_v=v if seen else math.nan,
            pan_angle=pan,
        )
        return rep, truth


@dataclass
class EmulatorStats:
    bytes_in: int = 0
    syncs: int = 0
    reports: int = 0
    dropouts: int = 0
    heartbeats: int = 0
    corrupted_frames: int = 0
    garbage_bytes: int = 0
    unknown_nodes: int = 0
    by_kind: dict[str, int] = field(default_factory=dict)


class NetworkEmulator:
    """All emulated nodes behind one link (pure: bytes in, bytes out, time injected).

    Args:
        nodes: node_id → EmulatedNode.
        geometry: ``geometry(t) -> {robot_id: (xyz, yaw)}``; ``t`` is the time passed
            to :meth:`receive` minus ``t0``.
        reply_delay: [s] after the sync at which the first report goes out (the
            thesis' node measures US and IR, then communicates: Fig. 2.13).
        reply_spacing: [s] between the reports of the receivers of one slot (the
            k-th RECEIVE node of the role list answers k·spacing later, so the
            nodes do not talk over each other on the shared radio).
        heartbeat_period: [s] per node; 0 disables.
        seed: for byte faults.
        xbee_mode: "transparent", or "api" / "api_escaped": the host's radio is in
            XBee API mode 1 / 2; syncs arrive in Transmit Requests and every node
            frame leaves in a Receive Packet from the node's radio address
            (``XBEE_ADDRESS_BASE + node_id``).
    """

    def __init__(
        self,
        nodes: Mapping[int, EmulatedNode],
        geometry: Geometry,
        reply_delay: float = 0.03,
        reply_spacing: float = 0.006,
        heartbeat_period: float = 1.0,
        faults: Faults | None = None,
        seed: int = 0,
        t0: float = 0.0,
        xbee_mode: str = "transparent",
    ) -> None:
        self.nodes = dict(nodes)
        self.xbee_mode = xbee_mode
        self.api = (
            ApiDecoder(escaped=xbee_mode == "api_escaped") if xbee_mode != "transparent" else None
        )
        self.geometry = geometry
        self.reply_delay = reply_delay
        self.reply_spacing = reply_spacing
        self.heartbeat_period = heartbeat_period
        self.faults = faults or Faults()
        self.rng = np.random.default_rng(seed)
        self.t0 = t0
        self.parser = FrameParser()
        self.stats = EmulatorStats()
        self.truth: list[Truth] = []
        self.keep_truth = True
        self._queue: list[tuple[float, bytes]] = []
        self._next_heartbeat = {nid: t0 + 0.05 * k for k, nid in enumerate(sorted(self.nodes))}

    def receive(self, data: bytes, t: float) -> None:
        """Bytes from the host arrived at time ``t`` [s]."""
        self.stats.bytes_in += len(data)
        if self.api is not None:
            rf = b"".join(
                r for r in (parse_transmit_request(fd) for fd in self.api.feed(data)) if r
            )
            data = rf
        for frame in self.parser.feed(data, t):
            if isinstance(frame.msg, CycleSync):
                self._on_sync(frame.msg, t)

    def _on_sync(self, sync: CycleSync, t: float) -> None:
        self.stats.syncs += 1
        poses = self.geometry(t - self.t0)
        tx = sync.transmitter_id
        k = 0
        for nid, role in sync.roles:
            if role != Role.RECEIVE:
                continue
            node = self.nodes.get(nid)
            if node is None:
                continue
            t_reply = t + self.reply_delay + k * self.reply_spacing
            k += 1
            if tx not in poses or nid not in poses:
                self.stats.unknown_nodes += 1
                continue
            rel = relative_position(poses, nid, tx)
            rep, truth = node.measure(rel, sync.cycle, sync.slot, tx, t)
            if self.keep_truth:
                self.truth.append(truth)
            if rep is None:
                self.stats.dropouts += 1
                continue
            self.stats.by_kind[truth.kind] = self.stats.by_kind.get(truth.kind, 0) + 1
            self._queue.append((t_reply, self._radio(nid, encode(rep))))
            self.stats.reports += 1
        self._queue.sort(key=lambda e: e[0])

    def drop_pending(self) -> int:
        """Forget reports not yet sent (the link went away); returns how many."""
        n = len(self._queue)
        self._queue.clear()
        return n

    def next_due(self) -> float:
        """[s] time of the next outgoing frame (inf if none)."""
        t = min((e[0] for e in self._queue), default=math.inf)
        if self.heartbeat_period > 0 and self._next_heartbeat:
            t = min(t, min(self._next_heartbeat.values()))
        return t

    def due(self, t: float) -> bytes:
        """Bytes to write at time ``t`` (reports whose time came, heartbeats, faults)."""
        out = bytearray()
        while self._queue and self._queue[0][0] <= t:
            out += self._wire(self._queue.pop(0)[1])
        if self.heartbeat_period > 0:
            for nid, tn in self._next_heartbeat.items():
                if tn <= t:
                    hb = Heartbeat(nid, int((t - self.t0) * 1000), 0, 7400, 1)
                    out += self._wire(self._radio(nid, encode(hb)))
                    self.stats.heartbeats += 1
                    self._next_heartbeat[nid] = max(tn + self.heartbeat_period, t)
        return bytes(out)

    def _radio(self, node_id: int, frame: bytes) -> bytes:
        """What the host's radio outputs for a node's frame (API mode: a Receive Packet)."""
        if self.api is None:
            return frame
        return encode_api(
            receive_packet(XBEE_ADDRESS_BASE + node_id, frame), escaped=self.api.escaped
        )

    def _wire(self, frame: bytes) -> bytes:
        f = self.faults
        if not f.any_byte_faults():
            return frame
        out = bytearray()
        if self.rng.random() < f.p_garbage:
            n = int(self.rng.integers(1, 41))
            out += self.rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()
            self.stats.garbage_bytes += n
        fr = bytearray(frame)
        if self.rng.random() < f.p_corrupt:
            i = int(self.rng.integers(0, len(fr)))
            fr[i] ^= int(self.rng.integers(1, 256))
            self.stats.corrupted_frames += 1
        return bytes(out + fr)


def build_emulator(
    node_ids: Sequence[int],
    geometry: Geometry,
    calibrations: Mapping[int, NodeCalibration] | None = None,
    noise: Noise | None = None,
    faults: Faults | None = None,
    seed: int = 0,
    **kw: Any,
) -> NetworkEmulator:
    """Convenience: one EmulatedNode per id, each with its own seeded stream."""
    ss = np.random.SeedSequence(seed)
    children = ss.spawn(len(node_ids) + 1)
    nodes = {
        nid: EmulatedNode(
            nid,
            (calibrations or {}).get(nid),
            noise,
            faults,
            np.random.default_rng(children[k]),
        )
        for k, nid in enumerate(node_ids)
    }
    return NetworkEmulator(
        nodes, geometry, faults=faults, seed=int(children[-1].generate_state(1)[0]), **kw
    )


# ----------------------------------------------------------------------------- pty


def pump(emu: NetworkEmulator, link: PtyLink, timeout: float, clock: Callable[[], float]) -> bool:
    """One I/O iteration of an emulator on a pty: wait up to ``timeout`` [s] (less if a
    report is due) for host bytes, feed them, write what is due. False if unplugged."""
    fd = link.master
    if fd is None:
        return False
    wait = min(timeout, max(0.0, emu.next_due() - clock()))
    try:
        ready, _, _ = select.select([fd], [], [], wait)
    except (OSError, ValueError):  # closed under our feet
        return False
    if ready:
        data = link.read()
        if data:
            emu.receive(data, clock())
    out = emu.due(clock())
    if out:
        link.write(out)
    return True


class PtyLink:
    """A pseudo-terminal standing in for the coordinator's serial port.

    The emulator holds the master side; the host opens the slave, directly
    (:attr:`slave_name`) or through the stable symlink ``link_path``. The
    emulator keeps its own slave descriptor open so the pty survives the host
    closing and reopening it. :meth:`unplug` closes both ends and removes the
    symlink (the host sees EIO / hang-up, like a USB adapter pulled out);
    :meth:`plug` makes a *new* pty and points the symlink at it.
    """

    def __init__(self, link_path: str | os.PathLike[str] | None = None) -> None:
        self.link_path = Path(link_path) if link_path else None
        self.master: int | None = None
        self._slave: int | None = None
        self.slave_name = ""
        self.dropped_bytes = 0

    def plug(self) -> str:
        """Create the pty (and symlink); returns the path the host should open."""
        if self.master is not None:
            return self.path
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line discipline: bytes pass unchanged
        os.set_blocking(master, False)
        self.master, self._slave = master, slave
        self.slave_name = os.ttyname(slave)
        if self.link_path is not None:
            tmp = self.link_path.with_name(self.link_path.name + ".tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link_path)
        return self.path

    @property
    def path(self) -> str:
        return str(self.link_path) if self.link_path is not None else self.slave_name

    @property
    def plugged(self) -> bool:
        return self.master is not None

    def unplug(self) -> None:
        if self.link_path is not None:
            with contextlib.suppress(FileNotFoundError):
                self.link_path.unlink()
        for fd in (self.master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self._slave = None

    def read(self) -> bytes:
        """Whatever the host wrote (non-blocking; b"" if nothing or unplugged)."""
        if self.master is None:
            return b""
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""
        except OSError as e:
            if e.errno == errno.EIO:  # no slave open (cannot happen: we hold one)
                return b""
            raise

    def write(self, data: bytes) -> int:
        """Write to the host; bytes that do not fit the pty buffer are dropped."""
        if self.master is None or not data:
            if data:
                self.dropped_bytes += len(data)
            return 0
        try:
            n = os.write(self.master, data)
        except BlockingIOError:
            n = 0
        self.dropped_bytes += len(data) - n
        return n

    def close(self) -> None:
        self.unplug()
