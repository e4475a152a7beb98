"""Three signed fuser_node processes under attack on /relloc/tracks (issue 8 item 3, over DDS).

The feeder of test_fuser_multiprocess drives three fusers sharing a team key
(file in tmp); an attacker process (track_attacker.py) without the key
publishes, as robots 2 and 3, lists signed with its own key, lists with the
team's key id and a made-up tag, unsigned lists — all claiming an unknown
robot 9 and the victims at a false position — and replays of genuine lists.
Asserted: the fusers converge as without the attacker, no estimate ever
names robot 9 or lies near the false position, and every victim's
diagnostics count the attacks by reason.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
from test_fuser_multiprocess import Watcher, _start_fuser

from relloc_msgs.msg import RelativePoseArray

procs = pytest.importorskip("relloc_sim.procs")

DOMAIN = 121
N = 3
HERE = Path(__file__).parent
FALSE_POS = np.array([7.5, -6.0])


class AttackWatcher(Watcher):
    """Also records every estimate ever published and the full diagnostics."""

    def __init__(self, node) -> None:
        super().__init__(node)
        self.all_targets: set[int] = set()
        self.min_false_dist = np.inf
        for r in range(1, N + 1):
            node.create_subscription(
                RelativePoseArray, f"/robot{r}/relloc/estimates", self._on_est, 10
            )

    def _on_est(self, m: RelativePoseArray) -> None:
        for p in m.poses:
            self.all_targets.add(p.target_id)
            d = np.hypot(
                p.pose.pose.position.x - FALSE_POS[0], p.pose.pose.position.y - FALSE_POS[1]
            )
            self.min_false_dist = min(self.min_false_dist, float(d))

    def count(self, l: int, key: str) -> int:
        return int(self.diag.get(f"robot{l}", {}).get(key, "0"))


@pytest.mark.slow
def test_forged_and_replayed_lists_never_reach_the_estimates(tmp_path: Path) -> None:
    key_file = tmp_path / "team.key"
    key_file.write_text("8899aabbccddeeff00112233445566778899aabbccddeeff0011223344556677\n")
    key_file.chmod(0o600)  # a key file others can read is refused
    with procs.ProcessGroup(domain_id=DOMAIN) as group, procs.ros_context(DOMAIN) as ctx:
        import rclpy

        node = rclpy.create_node("fuser_attack_watcher", context=ctx)
        w = AttackWatcher(node)
        group.start_command(
            [sys.executable, str(HERE / "fuser_feeder.py"), str(N), "5"], name="feeder"
        )
        group.start_command([sys.executable, str(HERE / "track_attacker.py")], name="attacker")
        fusers = {r: _start_fuser(group, r, key_file) for r in range(1, N + 1)}
        others = {r: [j for j in range(1, N + 1) if j != r] for r in range(1, N + 1)}
        ok = procs.spin_until(
            node, lambda: all(w.converged(r, others[r]) for r in range(1, N + 1)), 60.0
        )
        assert ok, {r: w.errors(r) for r in range(1, N + 1)} | {"log": fusers[1].output()[-2000:]}
        # attacks go on; the estimates stay converged and the victims count them by reason
        reasons = ("wrong_key", "forged", "unsigned", "replayed")

        def counted() -> bool:
            return all(w.count(l, f"rejected_peer_{k}") >= 5 for l in (1, 2, 3) for k in reasons)

        assert procs.spin_until(node, counted, 20.0), w.diag

        def off() -> bool:  # position error above 0.3 m or heading error above 0.15 rad
            es = [w.errors(r) for r in range(1, N + 1)]
            return any(e[0] > 0.3 or e[1] > 0.15 for d in es for e in d.values())

        assert not procs.spin_until(node, off, 5.0), {r: w.errors(r) for r in range(1, N + 1)}
        assert w.all_targets == {1, 2, 3}, w.all_targets
        assert w.min_false_dist > 2.0, w.min_false_dist
        # the genuine exchange went on beside the attacks
        assert all(w.received(l, s) > 5 for l in others for s in others[l]), w.diag
        node.destroy_node()
