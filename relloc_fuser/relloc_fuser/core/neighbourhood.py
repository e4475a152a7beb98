"""Bounded work per robot: the neighbourhood a fuser tracks and fuses (issue 19; not in the thesis).

The thesis' fuser (§5.3) tracks every robot it hears of and fuses every list
it receives, so one fuser's work grows with the team: at 1 Hz exchange it
fuses N − 1 lists of N tracks a second (N^1.8 measured, 87 % of it fusing
peer lists). A robot needs precise tracks of the robots around it, not of a
robot 40 m away behind three others. :class:`Neighbourhood` keeps the set
𝒩^l of robots fuser F^l works on:

* the k nearest robots by current estimate (``neighbourhood_k``; 0 = no
  count bound), of those within ``neighbourhood_range`` metres (0 = any
  distance), plus the ids it is told to keep (``neighbourhood_keep``,
  outside the count);
* *entry*: a robot not yet in 𝒩^l enters when it is nearer than
  ``ENTRY_MARGIN`` (0.9) × the distance of the k-th nearest member (or fewer
  than k are members). Its distance comes,
  without any linear algebra, from the cheapest source at hand: the local
  estimate (heaviest component) when tracked, the norm of a measurement,
  the sender's track of the receiver in its list (‖x^{i,l}‖: how far the
  sender sees us), or the composition of the means x^{l,i} ⊕ x^{i,j}
  (a 2-D rotation) for a robot j in the list of a member i;
* *exit*: a member is dropped when it ranks beyond k +
  ``neighbourhood_slack`` (default 0: the entry margin is the hysteresis)
  or lies beyond 1.1 × the range; its mixture is deleted at once (pruning
  of tracks nobody needs), so a list the fuser broadcasts carries at most
  k + slack robots. Entry and exit margins together keep two robots at
  about the same distance from swapping places (and re-creating tracks)
  every second.

What the fuser does with it (:meth:`relloc_fuser.core.fuser.Fuser.fuse`,
``correct``): a list from a sender outside 𝒩^l is refused (``outside``),
before any check that costs more than a dictionary look-up; from an
admitted list, the tracks of robots outside 𝒩^l are removed before the
list is validated, predicted or registered (no Cholesky, no prediction,
no RANSAC point for them); measurements of robots outside 𝒩^l are skipped
before validation. Every skipped item is counted in :attr:`skipped`.
With k and the range both 0 (all-to-all) nothing is filtered.

Accuracy (bench/scale.py, accuracy section): for the robots inside the
neighbourhood the bounded fuser's errors stay within 10 % of all-to-all
(the lists of far robots carry little information about near ones: their
tracks of the near robots are at best as good as the near robots' own).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from .tracks import KIND_NAVIGATION, THETA, Track, TrackList

if TYPE_CHECKING:
    from .fuser import Measurement

#: exit margin of the range criterion (a member leaves beyond 1.1 × the range)
RANGE_HYSTERESIS = 1.1
#: [s] how long a member without local track keeps the distance it entered with
CANDIDATE_AGE = 3.0
#: a robot enters a full neighbourhood only when nearer than this fraction of the k-th
#: member's distance (entry hysteresis: two robots at about the same distance do not swap)
ENTRY_MARGIN = 0.9
#: [s] fuser time between two applications of the exit rule (:meth:`Neighbourhood.refresh`)
REFRESH_PERIOD = 0.25


def _norm3(x: Sequence[float] | Any) -> float:
    try:
        d = math.hypot(float(x[0]), float(x[1]), float(x[2]))
    except (TypeError, ValueError, OverflowError):
        return math.inf
    return d if math.isfinite(d) else math.inf


def composed_distance(x_li: Sequence[float] | Any, x_ij: Sequence[float] | Any) -> float:
    """‖p of x^{l,i} ⊕ x^{i,j}‖ [m] from the means only (2-D rotation by θ^{l,i}, z added)."""
    c, s = math.cos(float(x_li[THETA])), math.sin(float(x_li[THETA]))
    px = float(x_li[0]) + c * float(x_ij[0]) - s * float(x_ij[1])
    py = float(x_li[1]) + s * float(x_ij[0]) + c * float(x_ij[1])
    pz = float(x_li[2]) + float(x_ij[2])
    return _norm3((px, py, pz))


class Neighbourhood:
    """The set 𝒩^l of robots one fuser works on (see the module docstring).

    Args:
        own_id: l.
        k: count bound (0 = none).
        range_m: distance bound [m] (0 = none).
        keep: ids always members (not counted against k).
        slack: exit hysteresis in ranks (a member leaves beyond rank k + slack).
        heading_var_limit: [rad²] composed distances through x^{l,i} are used only while
            its heading variance is below this (the fuser's ``trust_heading_var``).
    """

    def __init__(
        self,
        own_id: int,
        k: int,
        range_m: float,
        keep: Iterable[int] = (),
        slack: int = 0,
        heading_var_limit: float = 0.05,
    ) -> None:
        if k < 0 or range_m < 0.0 or slack < 0:
            raise ValueError("neighbourhood k, range and slack must be >= 0")
        self.own_id = own_id
        self.k = int(k)
        self.range = float(range_m)
        self.keep = frozenset(int(r) for r in keep) - {own_id}
        self.slack = int(slack)
        #: [rad²] x^{l,i} ⊕ x^{i,j} gives a distance only while θ^{l,i} is this well known
        self.heading_var_limit = float(heading_var_limit)
        #: current members (without ``keep``)
        self.members: set[int] = set()
        #: distance [m] and time [s] a member without a local track entered with
        self._entry: dict[int, tuple[float, float]] = {}
        #: skipped work by kind: lists, tracks (in admitted lists), measurements
        self.skipped: Counter[str] = Counter()
        #: members dropped (their mixtures deleted)
        self.evicted = 0
        self._refreshed = -math.inf

    @property
    def bounded(self) -> bool:
        """False for all-to-all (k = 0 and range = 0): nothing is filtered."""
        return self.k > 0 or self.range > 0.0

    def contains(self, rid: int) -> bool:
        return not self.bounded or rid in self.keep or rid in self.members

    # -- distances ------------------------------------------------------------
    @staticmethod
    def _best(mix: list[Track]) -> Track:
        return max(mix, key=lambda tr: tr.w)

    def _distances(self, mixtures: dict[int, list[Track]], t: float) -> dict[int, float]:
        """Distance [m] of every member: local estimate if tracked, else its entry distance."""
        out: dict[int, float] = {}
        for r in self.members:
            mix = mixtures.get(r)
            if mix:
                out[r] = _norm3(self._best(mix).x)
            else:
                e = self._entry.get(r)
                if e is not None and t - e[1] <= CANDIDATE_AGE:
                    out[r] = e[0]
        return out

    def _kth(self, dist: dict[int, float]) -> float:
        """Distance of the k-th nearest member (inf while fewer than k)."""
        if self.k <= 0 or len(dist) < self.k:
            return math.inf
        return sorted(dist.values())[self.k - 1]

    # -- membership -----------------------------------------------------------
    def offer(self, rid: int, d: float, mixtures: dict[int, list[Track]], t: float) -> bool:
        """Is robot ``rid`` at distance d [m] (inf: unknown) a member after this offer?"""
        if self.contains(rid):
            return True
        if rid == self.own_id or not self.would_enter(d, mixtures, t):
            return False
        self.members.add(rid)
        if rid not in mixtures:
            self._entry[rid] = (d, t)
        return True

    def refresh(self, mixtures: dict[int, list[Track]], t: float) -> list[int]:
        """Exit rule (at most every ``REFRESH_PERIOD`` while at most k + slack members are
        in the set): the members to drop now (ranked beyond k + slack, beyond the range,
        or untracked for longer than ``CANDIDATE_AGE``). Removes them from the set; the
        caller deletes their mixtures. Tracked robots that are no members (tracks from
        before the bound, keep changes) are offered first."""
        if not self.bounded:
            return []
        if t - self._refreshed < REFRESH_PERIOD and len(self.members) <= self.k + self.slack:
            return []
        self._refreshed = t
        for r in list(mixtures):
            if r not in self.members and r not in self.keep and mixtures[r]:
                self.offer(r, _norm3(self._best(mixtures[r]).x), mixtures, t)
        dist = self._distances(mixtures, t)
        out = [r for r in self.members if r not in dist]
        ranked = sorted(dist, key=lambda r: dist[r])
        if self.k > 0:
            out += ranked[self.k + self.slack :]
        if self.range > 0.0:
            out += [r for r in ranked if dist[r] > RANGE_HYSTERESIS * self.range]
        out = sorted(set(out))
        for r in out:
            self.members.discard(r)
            self._entry.pop(r, None)
        for r in list(self._entry):
            if r in mixtures:
                del self._entry[r]
        drop = [r for r in out if r in mixtures]
        drop += [r for r in mixtures if r not in self.members and r not in self.keep]
        self.evicted += len(set(drop))
        return sorted(set(drop))

    # -- filters --------------------------------------------------------------
    def admit_sender(
        self,
        sender: int,
        tracks: Sequence[Any],
        mixtures: dict[int, list[Track]],
        t: float,
        commit: bool = True,
    ) -> bool:
        """Is a list of ``sender`` worth fusing? Members yes; others are offered at the
        distance of their track of us (‖x^{i,l}‖, means only), unknown if absent. Refusals
        are counted (``lists``). ``tracks``: anything with relloc_msgs/Track's robot_id,
        kind and state. ``commit`` False only asks (membership unchanged): the node asks
        before queueing a list for the budget, before the list is authenticated, so an
        unauthenticated list must not change the neighbourhood."""
        if self.contains(sender):
            return True
        d = math.inf
        for tr in tracks:
            if tr.robot_id == self.own_id and tr.kind != KIND_NAVIGATION:
                if len(tr.state) >= 3:
                    d = min(d, _norm3(tr.state))
        if self.would_enter(d, mixtures, t) and (not commit or self.offer(sender, d, mixtures, t)):
            return True
        self.skipped["lists"] += 1
        return False

    def would_enter(self, d: float, mixtures: dict[int, list[Track]], t: float) -> bool:
        """Would a robot at distance d [m] (inf: unknown) enter now? (No change.)"""
        if self.range > 0.0 and not d <= self.range:
            return False
        if self.k <= 0 or len(self.members) < self.k:
            return True
        dist = self._distances(mixtures, t)
        return len(dist) < self.k or d < ENTRY_MARGIN * self._kth(dist)

    def admit_list(
        self, lst: TrackList, mixtures: dict[int, list[Track]], t: float
    ) -> TrackList | None:
        """The part of a received list this fuser works on; None to refuse it (sender outside).

        Only means are read (no validation yet: a refused or dropped track is never
        used, so it need not be checked). The sender's distance: local estimate, else
        ‖x^{i,l}‖ of its track of us. Robots j of an admitted list that are not members
        are offered at ‖x^{l,i} ⊕ x^{i,j}‖ (means) when i is tracked with a known heading
        (P_θθ below ``heading_var_limit``), else at an unknown distance (admitted only
        while fewer than k robots are members).
        """
        if not self.bounded:
            return lst
        i = lst.sender_id
        if not self.admit_sender(i, lst.tracks, mixtures, t):
            return None
        mix_i = mixtures.get(i)
        best_i = self._best(mix_i) if mix_i else None
        # composing through an unknown heading would place j anywhere on a circle
        x_li = best_i.x if best_i and best_i.heading_var < self.heading_var_limit else None
        kept = []
        full = self.k > 0 and len(self.members) >= self.k
        kth = self._kth(self._distances(mixtures, t)) if full else math.inf
        for tr in lst.tracks:
            r = tr.robot_id
            if tr.kind == KIND_NAVIGATION or r == self.own_id or self.contains(r):
                kept.append(tr)
                continue
            d = math.inf  # unknown: a member only while fewer than k are
            if x_li is not None and len(tr.state) >= 4:
                d = composed_distance(x_li, tr.state)
            if full and not d < kth:  # quick refusal (offer would compute the same)
                self.skipped["tracks"] += 1
                continue
            if self.offer(r, d, mixtures, t):
                kept.append(tr)
                continue
            self.skipped["tracks"] += 1
        if len(kept) == len(lst.tracks):
            return lst
        return replace(lst, tracks=tuple(kept))

    def admit_measurements(
        self, measurements: list[Measurement], mixtures: dict[int, list[Track]], t: float
    ) -> list[Measurement]:
        """Measurements of members (and of robots whose ‖z‖ makes them one); anonymous ones pass."""
        if not self.bounded:
            return measurements
        out = []
        full = self.k > 0 and len(self.members) >= self.k
        kth = self._kth(self._distances(mixtures, t)) if full else math.inf
        for m in measurements:
            if m.target_id == 0 or self.contains(m.target_id):
                out.append(m)
                continue
            try:
                d = _norm3(m.z)
            except (TypeError, IndexError, ValueError):
                out.append(m)  # malformed: let the caller's validation reject and count it
                continue
            if full and not d < kth:  # quick refusal (offer would compute the same)
                self.skipped["measurements"] += 1
                continue
            if self.offer(m.target_id, d, mixtures, t):
                out.append(m)
            else:
                self.skipped["measurements"] += 1
        return out


__all__ = ["Neighbourhood", "composed_distance"]
