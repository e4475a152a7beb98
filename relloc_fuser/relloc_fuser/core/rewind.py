"""Stamp-ordered fuser: late inputs put in their place by rewind and replay (no rclpy).

A fuser node gets its own measurements and odometry within milliseconds, but
the team's track lists (``/relloc/tracks``) a variable time later: the sender
computed it, the network carried it, and a loaded receiver took it off its
queue when the scheduler let it. The :class:`~relloc_fuser.core.fuser.Fuser`
itself fuses a list predicted to its own current time (``age`` = receiver
time − list stamp), so the same inputs gave different estimates depending on
when each process ran (issue 15: the partition test's isolated robot, the
demo under load).

:class:`StampOrderedFuser` wraps a Fuser and applies every time-stamped input
(``correct``, ``correct_anonymous``, ``odometry``, ``self_pose``, ``fuse``) in
stamp order. It keeps a snapshot (deep copy) of the fuser every
``snapshot_period`` seconds of data time and the inputs applied since the
oldest snapshot it keeps (``horizon`` seconds). An input stamped before the
fuser's time but not before the oldest snapshot restores the newest snapshot
not after it, is applied at its own stamp and the later inputs are replayed:
the result is the one the inputs would have given in stamp order (tested).
Older inputs go to the fuser as before (which clamps or rejects them).

Track lists are sent on a grid of data time (``grid_period``: every
1/broadcast_rate seconds of stamps, not of a wall or ROS timer): before the
first input at or after a grid time g, the fuser is advanced to g, the state is
kept (a snapshot at g) and ``on_grid(g)`` is called once per g. Replays advance
to the same grid times again and rebuild those snapshots. :meth:`list_at` gives
the list of g from the state at g, so a node may send it a little later (once
the peers' lists of the previous grid time are in, see ``fuser_node``) and still
send what stamp-order processing gives. So what a robot sends, and what it makes
of what it receives, depends only on the stamps.

Every other attribute (``t``, ``mixtures``, ``estimates()``, counters, …) is the
wrapped fuser's. Cost: a late input replays the inputs of at most ``horizon``
seconds (a list 0.3 s late on 3 robots at 20 Hz odometry + 10 Hz fixes: ~10
calls of ~0.3 ms); a snapshot is one deep copy of the fuser per ``snapshot_period``.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from relloc_fuser.core.fuser import Fuser
from relloc_fuser.core.tracks import TrackList

#: the Fuser methods that take a stamp (first argument; ``fuse``: the list's stamp)
STAMPED = ("correct", "correct_anonymous", "odometry", "self_pose", "fuse")


@dataclass
class _Input:
    t: float
    seq: int
    method: str
    args: tuple[Any, ...]


@dataclass
class _Snapshot:
    t: float  # data time of the copied fuser (every input up to it applied)
    n_log: int  # inputs of the log applied before the copy
    fuser: Fuser


class StampOrderedFuser:
    """A :class:`Fuser` whose stamped inputs are applied in stamp order (module docstring).

    Args:
        fuser: the wrapped fuser (owned from now on; reached through attributes).
        horizon: [s] how late an input may be and still be put in its place.
        snapshot_period: [s] of data time between snapshots.
        grid_period: [s] of data time between ``on_grid`` calls (0 = none).
        on_grid: called with the grid time g after the fuser was advanced to g.
    """

    def __init__(
        self,
        fuser: Fuser,
        horizon: float = 2.0,
        snapshot_period: float = 0.25,
        grid_period: float = 0.0,
        on_grid: Callable[[float], None] | None = None,
    ) -> None:
        if not (horizon >= 0.0 and snapshot_period > 0.0 and grid_period >= 0.0):
            raise ValueError("horizon, grid_period >= 0 and snapshot_period > 0 required")
        self.fuser = fuser
        self.horizon = float(horizon)
        self.snapshot_period = float(snapshot_period)
        self.grid_period = float(grid_period)
        self.on_grid = on_grid
        self._seq = itertools.count()
        self._log: list[_Input] = []
        self._snaps: list[_Snapshot] = []
        self._next_snap = -math.inf
        self._next_grid: float | None = None
        self._grid_done = -math.inf  # newest grid time on_grid was called for
        self.replays = 0  # late inputs put in place
        self._sequence = 0  # sequence number of the last list handed out
        self.replayed = 0  # inputs applied again by those

    # ---------------------------------------------------------------- access
    def __getattr__(self, name: str) -> Any:
        if name in STAMPED:
            return lambda *args: self._input(name, args)
        return getattr(self.fuser, name)

    def list_at(self, g: float) -> TrackList | None:
        """The track list of grid time ``g`` from the state at g (None: no longer held)."""
        for s in reversed(self._snaps):
            if s.t == g:
                return self._numbered(copy.deepcopy(s.fuser).track_list())
        return None

    def track_list(self, t: float | None = None) -> TrackList:
        """:meth:`Fuser.track_list` of the current state, numbered by :meth:`_numbered`."""
        return self._numbered(self.fuser.track_list(t))

    def _numbered(self, lst: TrackList) -> TrackList:
        """``lst`` with the next list sequence number of this wrapper: a rewind restores an
        older fuser (with its older counter), and a list taken from a snapshot would
        repeat a number, which receivers refuse as a replay."""
        self._sequence = max(self._sequence + 1, lst.sequence)
        return dataclasses.replace(lst, sequence=self._sequence)

    def can_place(self, t: float) -> bool:
        """True if an input stamped ``t`` would be put in its place (not clamped)."""
        ft = self.fuser.t
        return ft is None or t >= ft or any(s.t <= t for s in self._snaps)

    def check_clock(self, t: float) -> bool:
        """:meth:`Fuser.check_clock`; a reset forgets the history too."""
        if self.fuser.check_clock(t):
            self.clear()
            return True
        return False

    def clear(self) -> None:
        """Forget snapshots, the input log and the grid (after a reset of the fuser)."""
        self._log.clear()
        self._snaps.clear()
        self._next_snap = -math.inf
        self._next_grid = None

    # ---------------------------------------------------------------- inputs
    def _input(self, method: str, args: tuple[Any, ...]) -> Any:
        t = float(args[0].stamp if method == "fuse" else args[0])
        ft = self.fuser.t
        ev = _Input(t, next(self._seq), method, args)
        if ft is None or t >= ft or not math.isfinite(t):
            return self._apply(ev, record=True)
        k = max((i for i, s in enumerate(self._snaps) if s.t <= t), default=None)
        if k is None:  # older than the history: the fuser clamps or rejects it
            return getattr(self.fuser, method)(*args)
        return self._rewind(k, ev)

    def _apply(self, ev: _Input, record: bool) -> Any:
        """Apply ``ev`` in order: grid times and snapshots it passes first."""
        self._pass_grid(ev.t)
        if self.fuser.t is not None and ev.t >= self._next_snap:
            self._snaps.append(_Snapshot(self.fuser.t, len(self._log), copy.deepcopy(self.fuser)))
            self._next_snap = self.fuser.t + self.snapshot_period
            self._prune()
        out = getattr(self.fuser, ev.method)(*ev.args)
        if record:
            self._log.append(ev)
        return out

    def _pass_grid(self, t: float) -> None:
        if self.grid_period <= 0.0 or not math.isfinite(t):
            return
        if self._next_grid is None:
            self._next_grid = math.floor(t / self.grid_period + 1.0) * self.grid_period
            return
        while t >= self._next_grid:
            g = self._next_grid
            self.fuser.advance(g)
            # the state at g (every input stamped before g, none at or after it): the
            # list of g is taken from it (list_at), rebuilt by every replay across g
            self._snaps.append(_Snapshot(g, len(self._log), copy.deepcopy(self.fuser)))
            self._next_snap = g + self.snapshot_period
            if g > self._grid_done:
                self._grid_done = g
                if self.on_grid is not None:
                    self.on_grid(g)
            self._next_grid = g + self.grid_period

    def _rewind(self, k: int, late: _Input) -> Any:
        snap = self._snaps[k]
        later = self._log[snap.n_log :]
        del self._log[snap.n_log :]
        del self._snaps[k:]
        self.fuser = copy.deepcopy(snap.fuser)
        self._next_snap = -math.inf
        g = self.grid_period
        self._next_grid = None if g <= 0 else math.floor(snap.t / g + 1.0) * g
        self.replays += 1
        self.replayed += len(later)
        out: Any = None
        placed = False
        for ev in later:
            if not placed and late.t < ev.t:
                out = self._apply(late, record=True)
                placed = True
            self._apply(ev, record=True)
        if not placed:
            out = self._apply(late, record=True)
        return out

    def _prune(self) -> None:
        """Keep the newest snapshot older than ``horizon`` and the ones after it."""
        t = self.fuser.t
        if t is None:
            return
        old = [i for i, s in enumerate(self._snaps) if s.t < t - self.horizon]
        if old and old[-1] > 0:
            drop = old[-1]
            n = self._snaps[drop].n_log
            del self._snaps[:drop]
            del self._log[:n]
            for s in self._snaps:
                s.n_log -= n
