"""fuser_node's estimator settings from its parameters, without rclpy (issue 14).

The product path is the evaluated path: ``fuser_node`` builds its
:class:`~relloc_fuser.core.params.FuserParams` and
:class:`~relloc_fuser.core.shared_frame.SharedFrameParams` with the functions
here, and offline evaluations (``relloc_sim.mrclam_eval``) call the same
functions on the node's shipped ``config/fuser_node.yaml`` (:func:`load_node_params`),
so that what they evaluate is what the node runs by default — the fusion mode
included — rather than settings of their own.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .core.params import FuserParams
from .core.shared_frame import SharedFrameParams

#: node parameters that are FuserParams fields of the same name, with their type
FUSER_FIELDS: dict[str, type] = {
    "p_d": float,
    "p_g": float,
    "p_b": float,
    "p_k": float,
    "clutter_density": float,
    "fusion": str,
    "relay_window": float,
    "relay_max_delay": float,
    "local_update": str,
    "heading_init_var": float,
    "consider_heading": bool,
    "ci_partial": bool,
    "nonholonomic_var": float,
    "accel_psd": float,
    "turn_accel_psd": float,
    "max_list_age": float,
    "consistency_check": bool,
    "consistency_p": float,
    "quarantine_after": int,
    "quarantine_time": float,
    "release_after": int,
    "blame_window": float,
    "consistency_warmup": float,
    "neighbourhood_k": int,
    "neighbourhood_range": float,
    "neighbourhood_slack": int,
    "list_budget": float,
}

#: node parameter -> SharedFrameParams field (the rest keep the library defaults)
SHARED_FIELDS: dict[str, tuple[str, type]] = {
    "selfloc_correlation_time": ("correlation_time", float),
    "shared_inflate_after": ("inflate_after", int),
}


def fuser_params(values: Mapping[str, Any]) -> FuserParams:
    """FuserParams from fuser_node parameter values (names of config/fuser_node.yaml).

    Parameters not given keep the library defaults; ``neighbourhood_keep``
    lists robot ids, [0] meaning none.
    """
    kw: dict[str, Any] = {k: t(values[k]) for k, t in FUSER_FIELDS.items() if k in values}
    if "neighbourhood_keep" in values:
        kw["neighbourhood_keep"] = tuple(int(r) for r in values["neighbourhood_keep"] if r > 0)
    return FuserParams(**kw)


def shared_params(values: Mapping[str, Any]) -> SharedFrameParams:
    """SharedFrameParams from fuser_node parameter values."""
    kw = {f: t(values[k]) for k, (f, t) in SHARED_FIELDS.items() if k in values}
    return SharedFrameParams(**kw)


def node_yaml_path(name: str = "fuser_node") -> Path:
    """config/<name>.yaml of relloc_fuser: the installed share copy, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("relloc_fuser")) / "config" / f"{name}.yaml"
        if p.is_file():
            return p
    except Exception:  # not installed / no ament index: the source tree
        pass
    return Path(__file__).resolve().parents[1] / "config" / f"{name}.yaml"


def load_node_params(path: str | Path | None = None, name: str = "fuser_node") -> dict[str, Any]:
    """The ``ros__parameters`` of a parameter file (default: the node's shipped YAML)."""
    import yaml

    doc = yaml.safe_load(Path(path or node_yaml_path(name)).read_text())
    return dict(next(iter(doc.values()))["ros__parameters"])


__all__ = [
    "FUSER_FIELDS",
    "SHARED_FIELDS",
    "fuser_params",
    "load_node_params",
    "node_yaml_path",
    "shared_params",
]
