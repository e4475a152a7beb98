"""A small static transform tree for looking up the sensor mounting (no rclpy).

tf2_ros is not part of the PyPI wheels, so the nodes keep the transforms they
receive on ``/tf_static`` here and look up ``sensor_frame → base_frame`` through
any chain of static transforms (e.g. ``relloc_sensor → mast → base_link``).

Convention (tf2's): a transform with parent P and child C is the pose of C in P,
p_P = R p_C + t. ``lookup(target, source)`` returns the transform mapping
coordinates in ``source`` to ``target`` (the pose of ``source`` in ``target``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from relloc_filters.geometry import (
    quat_wxyz_conjugate,
    quat_wxyz_multiply,
    quat_wxyz_normalize,
    quat_wxyz_rotate,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Transform:
    """Pose of a child frame in its parent: p_parent = R(q) p_child + t."""

    translation: FloatArray = field(default_factory=lambda: np.zeros(3))
    q_wxyz: FloatArray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))

    @classmethod
    def of(cls, translation: ArrayLike, q_wxyz: ArrayLike) -> Transform:
        """From a translation (3,) [m] and a quaternion (w, x, y, z) (normalised)."""
        return cls(np.asarray(translation, dtype=float).reshape(3), quat_wxyz_normalize(q_wxyz))

    def compose(self, other: Transform) -> Transform:
        """``self ∘ other``: with self = pose of B in A and other = pose of C in B, C in A."""
        return Transform(
            self.translation + quat_wxyz_rotate(self.q_wxyz, other.translation),
            quat_wxyz_normalize(quat_wxyz_multiply(self.q_wxyz, other.q_wxyz)),
        )

    def inverse(self) -> Transform:
        """Pose of the parent in the child."""
        qc = quat_wxyz_conjugate(self.q_wxyz)
        return Transform(-quat_wxyz_rotate(qc, self.translation), qc)


class StaticTfBuffer:
    """Static transforms by (parent, child); lookups through chains of them."""

    def __init__(self) -> None:
        #: child -> (parent, pose of child in parent); a frame has one parent (tf2's rule)
        self._parent: dict[str, tuple[str, Transform]] = {}

    def __len__(self) -> int:
        return len(self._parent)

    def set(self, parent: str, child: str, transform: Transform) -> None:
        """Store (or replace) the static transform ``parent → child``."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if not parent or not child or parent == child:
            raise ValueError(f"a transform needs two different frames, got {parent!r}, {child!r}")
        self._parent[child] = (parent, transform)

    def lookup(self, target: str, source: str) -> Transform | None:
        """Pose of ``source`` in ``target`` (maps ``source`` coordinates to ``target``), or
        None when the tree does not connect them."""
        target, source = target.lstrip("/"), source.lstrip("/")
        if target == source:
            return Transform()
        # breadth-first over the tree's edges in both directions; each edge step
        # gives the pose of the next frame in the previous one
        edges: dict[str, list[tuple[str, Transform]]] = {}
        for child, (parent, tf) in self._parent.items():
            edges.setdefault(parent, []).append((child, tf))
            edges.setdefault(child, []).append((parent, tf.inverse()))
        seen = {target: Transform()}  # frame -> pose of frame in target
        todo = deque([target])
        while todo:
            f = todo.popleft()
            for nxt, tf in edges.get(f, []):
                if nxt in seen:
                    continue
                seen[nxt] = seen[f].compose(tf)
                if nxt == source:
                    return seen[nxt]
                todo.append(nxt)
        return None
