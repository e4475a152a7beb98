#!/usr/bin/env python3
"""Requirements for a full ROS install (scripts/setup.sh, MODE=system).

On a system with ROS 2 Jazzy under /opt/ros/jazzy the message extensions were
compiled against the system's numpy; a pip-installed numpy in the venv (which
sees the system site-packages) would shadow it and break them. So in system
mode pip installs only what the system does not provide:

* ``ros-jazzy-*`` wheels are dropped (the system has ROS);
* numpy is always dropped (the system's numpy is the one ROS was built with);
* any other requirement whose distribution the system Python already has is
  dropped, and its system version is written to a constraints file so that a
  dependency of what pip does install cannot upgrade it either.

Run with the *system* interpreter (after sourcing /opt/ros/jazzy/setup.bash):

    python3 scripts/lib/system_requirements.py requirements.txt OUT_REQS OUT_CONSTRAINTS

Only the standard library is used.
"""

from __future__ import annotations

import importlib.metadata
import re
import sys
from collections.abc import Callable, Iterable

#: Always taken from the system, never from pip.
ALWAYS_SYSTEM = ("numpy",)


def canonical(name: str) -> str:
    """PEP 503 normalized distribution name."""
    return re.sub(r"[-_.]+", "-", name).lower()


def requirement_name(line: str) -> str | None:
    """Distribution name of a requirements.txt line (None for comments/blank)."""
    line = line.split("#", 1)[0].strip()
    if not line or line.startswith("-"):
        return None
    m = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", line)
    return canonical(m.group(0)) if m else None


def system_version(name: str) -> str | None:
    """Version of distribution ``name`` installed for this interpreter, or None."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def filter_requirements(
    lines: Iterable[str], system: Callable[[str], str | None] = system_version
) -> tuple[list[str], list[str], list[str]]:
    """Split requirements for system mode.

    Returns (lines pip installs, constraint lines ``name==system_version``,
    names taken from the system). ``system(name)`` gives the version the
    system provides or None.
    """
    keep: list[str] = []
    constraints: list[str] = []
    dropped: list[str] = []
    for raw in lines:
        line = raw.rstrip("\n")
        name = requirement_name(line)
        if name is None:
            continue
        if name.startswith("ros-jazzy-"):
            continue
        version = system(name)
        if version is not None:
            constraints.append(f"{name}=={version}")
            dropped.append(name)
        elif name in ALWAYS_SYSTEM:
            dropped.append(name)
        else:
            keep.append(line)
    return keep, constraints, dropped


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print(__doc__.strip().splitlines()[0], file=sys.stderr)
        print(
            "usage: system_requirements.py REQUIREMENTS OUT_REQS OUT_CONSTRAINTS", file=sys.stderr
        )
        return 2
    with open(argv[0]) as f:
        keep, constraints, dropped = filter_requirements(f)
    with open(argv[1], "w") as f:
        f.writelines(line + "\n" for line in keep)
    with open(argv[2], "w") as f:
        f.writelines(line + "\n" for line in constraints)
    print("from the system: " + (", ".join(dropped) or "nothing"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
