"""Three fuser_node processes exchange tracks over DDS (issue: multi-process judging).

A feeder process publishes odometry and identified range/bearing for three
robots moving on circles; three installed ``fuser_node`` executables run in
/robot1../robot3. The test checks, from its own isolated rclpy context, that

1. every fuser converges: heading-initialized estimates of both others with
   position error < 0.15 m and heading error < 0.1 rad against the feeder's truth;
2. killing robot 3's fuser, robots 1 and 2 keep tracking each other;
3. restarting it, it re-joins (its estimates converge again, and robot 1
   accepts its lists again despite the sequence restart).
"""

from __future__ import annotations

import collections
import itertools
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry

from relloc_msgs.msg import RelativePoseArray
from relloc_msgs.msg import TrackList as TrackListMsg

procs = pytest.importorskip("relloc_sim.procs")

DOMAIN = 117
N = 3
FEEDER = Path(__file__).with_name("fuser_feeder.py")


def _stamp(m) -> float:
    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec


class Watcher:
    """Collects estimates, truth and the senders seen on /relloc/tracks.

    Errors compare an estimate with the truth at the estimate's stamp (interpolated in
    the feeder's 10 Hz truth), not with the truth that arrived last: on a loaded
    machine those are from different times, and the robots move.
    """

    def __init__(self, node) -> None:
        self.est: dict[int, RelativePoseArray] = {}
        self.truth: dict[int, collections.deque[tuple[float, np.ndarray]]] = {
            r: collections.deque(maxlen=300) for r in range(1, N + 1)
        }
        self.senders: dict[int, tuple[int, float]] = {}
        qos_tracks = 10
        for r in range(1, N + 1):
            node.create_subscription(
                RelativePoseArray,
                f"/robot{r}/relloc/estimates",
                lambda m, r=r: self.est.__setitem__(r, m),
                10,
            )
            node.create_subscription(
                Odometry, f"/robot{r}/truth", lambda m, r=r: self._on_truth(r, m), 10
            )
        node.create_subscription(TrackListMsg, "/relloc/tracks", self._on_tracks, qos_tracks)
        self.diag: dict[str, dict[str, str]] = {}
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_diag(self, m: DiagnosticArray) -> None:
        for st in m.status:
            if st.name.startswith("relloc_fuser"):
                self.diag[st.hardware_id] = {kv.key: kv.value for kv in st.values}

    def received(self, l: int, sender: int) -> int:
        return int(self.diag.get(f"robot{l}", {}).get(f"lists_received_robot{sender}", "0"))

    def _on_tracks(self, m: TrackListMsg) -> None:
        self.senders[m.sender_id] = (m.sequence, time.monotonic())

    def _on_truth(self, r: int, m: Odometry) -> None:
        q = m.pose.pose.orientation
        pose = np.array(
            [m.pose.pose.position.x, m.pose.pose.position.y, 2.0 * math.atan2(q.z, q.w)]
        )
        self.truth[r].append((_stamp(m), pose))

    def _world(self, r: int, t: float) -> np.ndarray | None:
        """Robot r's world pose (x, y, θ) at stamp t, interpolated between the truth
        samples around t (extrapolated up to 0.2 s past the last); None if not covered."""
        hist = self.truth.get(r)
        if not hist or len(hist) < 2 or t > hist[-1][0] + 0.2:
            return None
        pairs = list(itertools.pairwise(hist))
        if t > hist[-1][0]:
            pairs = pairs[-1:]  # extrapolated from the last two samples
        else:
            pairs = [q for q in pairs if q[0][0] <= t <= q[1][0]]
        for (t0, a), (t1, b) in pairs:
            if 0.0 < t1 - t0 < 0.5:
                f = (t - t0) / (t1 - t0)
                dth = math.remainder(b[2] - a[2], 2.0 * math.pi)
                return np.array([*(a[:2] + f * (b[:2] - a[:2])), a[2] + f * dth])
        return None

    def errors(self, l: int) -> dict[int, tuple[float, float, int]]:
        """Per target: (position error [m], heading error [rad], status) of fuser l."""
        out = {}
        arr = self.est.get(l)
        if arr is None:
            return out
        t = _stamp(arr)
        gl = self._world(l, t)
        if gl is None:
            return out
        for p in arr.poses:
            gi = self._world(p.target_id, t)
            if gi is None:
                continue
            d = gi[:2] - gl[:2]
            c, s = math.cos(gl[2]), math.sin(gl[2])
            rel = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
            q = p.pose.pose.orientation
            th = 2.0 * math.atan2(q.z, q.w)
            e_p = float(np.hypot(p.pose.pose.position.x - rel[0], p.pose.pose.position.y - rel[1]))
            e_th = abs(math.remainder(th - (gi[2] - gl[2]), 2 * math.pi))
            out[p.target_id] = (e_p, e_th, p.status)
        return out

    def converged(self, l: int, targets: list[int]) -> bool:
        e = self.errors(l)
        return all(t in e and e[t][0] < 0.15 and e[t][1] < 0.1 and e[t][2] == 1 for t in targets)


def _start_fuser(group, r: int, key_file: Path):
    return group.start(
        "relloc_fuser",
        "fuser_node",
        namespace=f"/robot{r}",
        params={"robot_id": r, "broadcast_rate": 2.0, "seed": r, "team_key_file": str(key_file)},
        name=f"fuser{r}",
    )


@pytest.mark.slow
def test_three_fusers_converge_survive_kill_and_rejoin(tmp_path: Path) -> None:
    """Signed exchange (team HMAC key, relloc_fuser.auth) end to end."""
    key_file = tmp_path / "team.key"
    key_file.write_text("00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff\n")
    key_file.chmod(0o600)  # a key file others can read is refused
    with procs.ProcessGroup(domain_id=DOMAIN) as group, procs.ros_context(DOMAIN) as ctx:
        import rclpy

        node = rclpy.create_node("fuser_mp_watcher", context=ctx)
        w = Watcher(node)
        group.start_command([sys.executable, str(FEEDER), str(N), "3"], name="feeder")
        fusers = {r: _start_fuser(group, r, key_file) for r in range(1, N + 1)}
        others = {r: [j for j in range(1, N + 1) if j != r] for r in range(1, N + 1)}
        ok = procs.spin_until(
            node, lambda: all(w.converged(r, others[r]) for r in range(1, N + 1)), 60.0
        )
        assert ok, {r: w.errors(r) for r in range(1, N + 1)} | {"logs": fusers[1].output()[-2000:]}
        # diagnostics come at 1 Hz: convergence may be seen before the first counts arrive
        assert procs.spin_until(
            node, lambda: all(w.received(l, s) > 0 for l in others for s in others[l]), 5.0
        ), w.diag
        assert not any(k.startswith("rejected_peer_forged") for d in w.diag.values() for k in d)
        # kill robot 3's fuser: 1 and 2 keep their estimates of each other
        fusers[3].stop()
        t_kill = time.monotonic()
        procs.spin_until(node, lambda: False, 6.0)
        assert w.converged(1, [2]) and w.converged(2, [1]), (w.errors(1), w.errors(2))
        assert w.senders[3][1] < t_kill + 0.5  # robot 3 really went silent
        # restart: it re-joins, converges again, and robot 1 fuses its lists again
        w.est.pop(3, None)
        fusers[3] = _start_fuser(group, 3, key_file)
        n13 = w.received(1, 3)
        ok = procs.spin_until(node, lambda: w.converged(3, [1, 2]), 45.0)
        assert ok, w.errors(3)
        # robot 1 accepts the restarted sender's lists (sequence restarted at 1)
        assert procs.spin_until(node, lambda: w.received(1, 3) > n13 + 2, 10.0), w.diag
        ok = procs.spin_until(node, lambda: w.converged(1, [2, 3]) and w.converged(2, [1, 3]), 30.0)
        assert ok, (w.errors(1), w.errors(2))
        node.destroy_node()
