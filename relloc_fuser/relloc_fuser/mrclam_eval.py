"""``python -m relloc_fuser.mrclam_eval``: the MRCLAM evaluation's former name.

The evaluation (``relloc_sim.mrclam_eval``: MRCLAM import, the (a)/(b)/(b')/(c)
configurations, the honest calibration split, CoLo's figures) lives in the test
bench package since issue 17: an estimator package never depends on the
simulator, so that a robot installs relloc_fuser without it. Commands written for
the old name (issue 14's own) still work where the bench is installed, as in
the workspace ``scripts/setup.sh`` builds: this module runs
``relloc_sim.mrclam_eval`` with the same arguments. Without relloc_sim it says
where the evaluation went and exits with status 2. Nothing here is imported by
the fuser.
"""

from __future__ import annotations

import importlib.util
import runpy
import sys

TARGET = "relloc_sim.mrclam_eval"


def main() -> int:
    """Run :data:`TARGET` as ``__main__`` (its own exit status), or explain and return 2."""
    if importlib.util.find_spec("relloc_sim") is None:
        print(
            f"relloc_fuser.mrclam_eval moved to {TARGET} (package relloc_sim, the test "
            "bench); install it or build the workspace with scripts/setup.sh",
            file=sys.stderr,
        )
        return 2
    print(f"relloc_fuser.mrclam_eval: running {TARGET} (its new name)", file=sys.stderr)
    runpy.run_module(TARGET, run_name="__main__", alter_sys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
