"""scripts/setup.sh on a full ROS install keeps the system's numpy (issue 17):
the requirements filter of scripts/lib/system_requirements.py."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts/lib/system_requirements.py"

_spec = importlib.util.spec_from_file_location("system_requirements", SCRIPT)
assert _spec is not None and _spec.loader is not None
sysreq = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sysreq)

REQUIREMENTS = """\
# comment line
ros-jazzy-rclpy[fastrtps]==7.1.6
ros-jazzy-common-interfaces==5.3.6
numpy==2.4.6
scipy==1.17.1   # trailing comment
PyYAML==6.0.4
rosbags==0.11.9

hypothesis==6.173.2
"""


def test_system_packages_and_ros_wheels_are_left_to_the_system() -> None:
    system = {"numpy": "1.26.4", "scipy": "1.11.4", "pyyaml": "6.0.1"}
    keep, constraints, dropped = sysreq.filter_requirements(REQUIREMENTS.splitlines(), system.get)
    assert keep == ["rosbags==0.11.9", "hypothesis==6.173.2"]
    assert constraints == ["numpy==1.26.4", "scipy==1.11.4", "pyyaml==6.0.1"]
    assert dropped == ["numpy", "scipy", "pyyaml"]


def test_numpy_is_never_pip_installed_in_system_mode() -> None:
    """Even a system whose numpy metadata cannot be found keeps pip away from numpy."""
    keep, constraints, dropped = sysreq.filter_requirements(
        REQUIREMENTS.splitlines(), lambda name: None
    )
    assert not any(line.lower().startswith("numpy") for line in keep)
    assert not any(line.startswith("ros-jazzy-") for line in keep)
    assert "scipy==1.17.1   # trailing comment" in keep
    assert constraints == [] and dropped == ["numpy"]


def test_names_are_normalized() -> None:
    assert sysreq.requirement_name("PyYAML==6.0.4") == "pyyaml"
    assert sysreq.requirement_name("ros-jazzy-rclpy[fastrtps]==7.1.6") == "ros-jazzy-rclpy"
    assert sysreq.requirement_name("types_PyYAML>=1") == "types-pyyaml"
    assert sysreq.requirement_name("  # only a comment") is None
    assert sysreq.requirement_name("-r other.txt") is None


def test_script_on_the_real_requirements(tmp_path: Path) -> None:
    """As setup.sh calls it: this interpreter has numpy, so numpy goes to the constraints."""
    reqs, cons = tmp_path / "reqs.txt", tmp_path / "cons.txt"
    out = subprocess.run(
        [sys.executable, str(SCRIPT), str(ROOT / "requirements.txt"), str(reqs), str(cons)],
        check=True,
        capture_output=True,
        text=True,
    )
    kept = reqs.read_text().splitlines()
    pinned = {sysreq.requirement_name(line) for line in kept} | {
        line.split("==")[0] for line in cons.read_text().splitlines()
    }
    wanted = {sysreq.requirement_name(line) for line in (ROOT / "requirements.txt").open()}
    assert pinned == {n for n in wanted if n and not n.startswith("ros-jazzy-")}
    assert not any(sysreq.requirement_name(line) == "numpy" for line in kept)
    assert not any(line.startswith("ros-jazzy-") for line in kept)
    import numpy

    assert f"numpy=={numpy.__version__}" in cons.read_text().splitlines()
    assert "numpy" in out.stdout
