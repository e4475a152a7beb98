"""Read the leading fields of a serialized relloc_msgs/TrackList without deserializing it.

Why (issue 20, budgets): rclpy turns a received TrackList into Python objects
before any callback can look at it, ~60 µs per track on this machine (a
512-track list: 32 ms). During a flood of large forged lists that alone
exceeds the CPU, whatever the callback then rejects. ``fuser_node``
therefore subscribes to ``/relloc/tracks`` in raw (serialized) form, reads
the fields below with :func:`peek_track_list` in microseconds, runs the cheap
checks of :class:`relloc_fuser.core.intake.TrackListIntake` on them (size,
sender, stamp, replay, budget), and deserializes only the lists that pass.

Layout (OMG CDR, XCDR1, as rmw_fastrtps writes it): a 4-byte encapsulation
header (0x00 0x01 = little-endian CDR, 0x00 0x00 = big-endian), then the
fields in declaration order, each aligned to its size relative to the byte
after the encapsulation header::

    int32  header.stamp.sec
    uint32 header.stamp.nanosec
    uint32 len(header.frame_id) + 1, the bytes, a NUL
    uint16 sender_id          (aligned to 2)
    uint32 sequence           (aligned to 4)
    uint32 len(tracks)        (aligned to 4)
    ...    tracks and every later field (not read here)

Only leading fields are read, so fields appended to TrackList or Track later
(messages only ever gain fields at the end) do not change it; the test
``test_fuser_peek`` checks it against rclpy's own serialization.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

#: longest frame_id accepted in a peeked list (a list with a longer one is malformed)
MAX_FRAME_ID = 256


@dataclass(frozen=True)
class ListHead:
    """The leading fields of a serialized TrackList."""

    stamp_sec: int
    stamp_nanosec: int
    frame_id: str
    sender_id: int
    sequence: int
    n_tracks: int


def peek_track_list(raw: bytes) -> ListHead | None:
    """The :class:`ListHead` of a serialized TrackList, or None if ``raw`` is not one."""
    if len(raw) < 4 + 16 or raw[0] != 0 or raw[1] not in (0, 1):
        return None
    e = "<" if raw[1] == 1 else ">"
    body = memoryview(raw)[4:]
    try:
        sec, nsec, n_frame = struct.unpack_from(e + "iII", body, 0)
        if n_frame == 0 or n_frame > MAX_FRAME_ID + 1:
            return None
        off = 12 + n_frame
        frame = bytes(body[12 : off - 1]).decode("utf-8", errors="replace")
        off += off % 2
        (sender,) = struct.unpack_from(e + "H", body, off)
        off += 2
        off += (-off) % 4
        seq, n_tracks = struct.unpack_from(e + "II", body, off)
    except struct.error:
        return None
    return ListHead(int(sec), int(nsec), frame, int(sender), int(seq), int(n_tracks))


__all__ = ["MAX_FRAME_ID", "ListHead", "peek_track_list"]
