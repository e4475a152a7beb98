"""Bandwidth of fusion="relay" per robot for N = 5…100, beside today's lists and the raw relay.

    python bench/relay_bandwidth.py [--sizes 5,10,20,50,100] [--rate 10]

One second of one robot's own increments (``relloc_fuser.core.relay``): 20 odometry
samples and 10 Hz sightings of all N − 1 neighbours (the scale benchmark's team:
everyone sees everyone), sent in ``--rate`` packets per second
(:class:`~relloc_fuser.core.relay.IncrementPacket`), plus the compact track list
(float32, 1 Hz) that the fuser still broadcasts — its size and the raw relay
(10 Hz RangeBearingArray of N − 1 + 20 Hz Odometry to a central node) are read
from ``bench/results/scale.json`` (``bench/scale.py``, serialized messages).
Packet sizes: ``rclpy.serialization.serialize_message`` of the relloc_msgs/RelayIncrements
that fuser_node publishes (``msg_conv.increments_to_msg``, unsigned like the lists'
figures; the team key adds 36 B a packet). In a fully connected team nothing is relayed; a robot
that relays k origins to a peer that does not hear them sends k times their own
increments more (reported as the cost of one relayed origin).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from common import RESULTS, table, write_result

from relloc_fuser.core.relay import IncrementPacket, RelayFilter

Q = np.array([1e-4] * 3 + [1e-6]) * 0.05


def increments_per_second(n: int, rate: float) -> tuple[float, int]:
    """Bytes/s and packets/s of one robot's own increments in a team of n."""
    from rclpy.serialization import serialize_message

    from relloc_fuser.msg_conv import increments_to_msg

    f = RelayFilter(1)
    total = 0
    packets = 0
    period = round(20 / rate)
    for k in range(20):
        t = 0.05 * k
        f.own_odometry(t, np.array([0.3, 0.0, 0.0, 0.1]), Q)
        if k % 2 == 0:
            for j in range(2, n + 1):
                f.own_sighting(t, j, np.array([3.0, 1.0, 0.1]), 1e-4 * np.eye(3))
        if (k + 1) % period == 0:
            pkt = IncrementPacket(1, t, f.take_outgoing(), tuple(range(2, min(n, 11) + 1)))
            msg = increments_to_msg(pkt, "robot1/base_stabilized")
            total += len(serialize_message(msg))
            packets += 1
    return float(total), packets


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="5,10,20,50,100")
    ap.add_argument("--rate", type=float, default=10.0)
    a = ap.parse_args(argv)
    t_start = time.monotonic()
    scale = {r["robots"]: r["bounded"]["bandwidth"] for r in json.loads(
        (RESULTS / "scale.json").read_text())["rows"]}  # fmt: skip
    rows, data = [], []
    for n in (int(s) for s in a.sizes.split(",")):
        inc, packets = increments_per_second(n, a.rate)
        bw = scale.get(n)
        compact = bw["compact_bytes_per_s"] if bw else float("nan")
        raw = bw["central_batched_bytes_per_s"] if bw else float("nan")
        relay = inc + compact
        data.append(
            {
                "robots": n,
                "increment_bytes_per_s": inc,
                "packets_per_s": packets,
                "compact_list_bytes_per_s": compact,
                "relay_total_bytes_per_s": relay,
                "raw_relay_bytes_per_s": raw,
            }
        )
        rows.append(
            [
                n,
                f"{compact:.0f}",
                f"{inc:.0f}",
                f"{relay:.0f}",
                f"{raw:.0f}",
                f"{raw / relay:.2f}",
            ]
        )
    md = "\n".join(
        [
            "# Bandwidth of fusion = relay per robot",
            "",
            __doc__.split("\n\n", 2)[2].strip(),
            "",
            table(
                [
                    "N",
                    "compact list (today) [B/s]",
                    f"increments at {a.rate:.0f} Hz [B/s]",
                    "relay total [B/s]",
                    "raw relay to a centre [B/s]",
                    "raw / relay",
                ],
                rows,
            ),
        ]
    )
    write_result(
        "relay_bandwidth", {"rows": data, "rate_hz": a.rate}, md, seed=0, quick=False,
        t_start=t_start,
    )  # fmt: skip
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
