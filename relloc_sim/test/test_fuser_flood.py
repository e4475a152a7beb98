"""Three signed fuser_node processes under a 100 Hz flood of forged 512-track lists (issue 20).

The feeder of test_fuser_multiprocess drives three fusers sharing a team key;
once they have converged, track_flooder.py publishes forged lists of 512
tracks at 100 Hz (fresh stamps, the team's key id, random tags, claiming the
team's ids and unused ones) for FLOOD_S seconds. Before issue 20 each such
list cost a receiver 12-55 ms before any check, and 49-70 of 248 genuine
lists were fused. Asserted over the flood window: each receiver fused
>= 90 % of the lists its peers sent, published >= 90 % of the estimates it
published in the same window just before the flood (10 Hz nominal; a loaded
machine delivers fewer either way), stayed converged, and counted the forged lists (refused from
their leading bytes as ``too_many``, or on their budget / tag).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
from test_fuser_multiprocess import Watcher, _start_fuser

from relloc_msgs.msg import RelativePoseArray

procs = pytest.importorskip("relloc_sim.procs")

DOMAIN = 127
N = 3
HERE = Path(__file__).parent
FLOOD_HZ = 100.0
FLOOD_S = 20.0
PUBLISH_HZ = 10.0  # fuser_node's default publish_rate


class CountingWatcher(Watcher):
    """Also counts every estimate message per robot."""

    def __init__(self, node) -> None:
        super().__init__(node)
        # the flood is not this process's to deserialize (it would take the CPU the fusers need)
        for sub in list(node.subscriptions):
            if sub.topic_name == "/relloc/tracks":
                node.destroy_subscription(sub)
        self.n_est = dict.fromkeys(range(1, N + 1), 0)
        for r in range(1, N + 1):
            node.create_subscription(
                RelativePoseArray, f"/robot{r}/relloc/estimates", lambda m, r=r: self._count(r), 50
            )

    def _count(self, r: int) -> None:
        self.n_est[r] += 1

    def value(self, l: int, key: str) -> int:
        return int(self.diag.get(f"robot{l}", {}).get(key, "0"))


@pytest.mark.slow
def test_genuine_lists_fused_during_a_100hz_forged_flood(tmp_path: Path) -> None:
    key_file = tmp_path / "team.key"
    key_file.write_text("0f1e2d3c4b5a69788796a5b4c3d2e1f00f1e2d3c4b5a69788796a5b4c3d2e1f0\n")
    key_file.chmod(0o600)
    with procs.ProcessGroup(domain_id=DOMAIN) as group, procs.ros_context(DOMAIN) as ctx:
        import rclpy

        node = rclpy.create_node("fuser_flood_watcher", context=ctx)
        w = CountingWatcher(node)
        group.start_command(
            [sys.executable, str(HERE / "fuser_feeder.py"), str(N), "5"], name="feeder"
        )
        fusers = {r: _start_fuser(group, r, key_file) for r in range(1, N + 1)}
        others = {r: [j for j in range(1, N + 1) if j != r] for r in range(1, N + 1)}
        ok = procs.spin_until(
            node, lambda: all(w.converged(r, others[r]) for r in range(1, N + 1)), 60.0
        )
        assert ok, {r: w.errors(r) for r in range(1, N + 1)}
        # baseline: estimates published without the flood, same window
        e_base = dict(w.n_est)
        t_base = time.monotonic()
        procs.spin_until(node, lambda: False, FLOOD_S)
        base_rate = {r: (w.n_est[r] - e_base[r]) / (time.monotonic() - t_base) for r in w.n_est}
        flooder = group.start_command(
            [sys.executable, str(HERE / "track_flooder.py"), str(FLOOD_HZ), str(N)], name="flood"
        )
        procs.spin_until(node, lambda: False, 3.0)  # the flood is under way
        sent0 = {s: w.value(s, "lists_sent") for s in range(1, N + 1)}
        recv0 = {(l, s): w.received(l, s) for l in range(1, N + 1) for s in others[l]}
        est0 = dict(w.n_est)
        t0 = time.monotonic()
        procs.spin_until(node, lambda: False, FLOOD_S)
        span = time.monotonic() - t0
        sent = {s: w.value(s, "lists_sent") - sent0[s] for s in range(1, N + 1)}
        recv = {k: w.received(*k) - v for k, v in recv0.items()}
        est = {r: w.n_est[r] - est0[r] for r in range(1, N + 1)}
        report = {"sent": sent, "received": recv, "estimates": est, "span": span, "base": base_rate}
        print(report)
        for (_l, s), n in recv.items():
            # diagnostics come at 1 Hz: allow the 2 lists a snapshot can be off by
            assert n >= 0.9 * sent[s] - 2, report
        for r in range(1, N + 1):
            # >= 90 % of what the same node published just before, without the flood
            assert est[r] >= 0.9 * base_rate[r] * span, report
            assert w.value(r, "rejected_peer_too_many") > 0, w.diag[f"robot{r}"]
            assert w.converged(r, others[r]), w.errors(r)
        assert flooder.alive and all(f.alive for f in fusers.values())
