"""relloc_fuser.latency: odometry released at stamp + latency, never ahead of the data time."""

from __future__ import annotations

import pytest

from relloc_fuser.latency import LatencyQueue


def test_samples_wait_for_the_data_time():
    q: LatencyQueue[str] = LatencyQueue(0.2)
    q.push(1.0, "a")
    q.push(1.1, "b")
    assert q.release(1.1) == []  # a sighting at 1.1 s must not find the filter at 1.2 s
    assert q.release(1.25) == [(1.2, "a")]
    assert [i for _, i in q.release(5.0)] == ["b"] and len(q) == 0
    with pytest.raises(ValueError):
        LatencyQueue(-1.0)
