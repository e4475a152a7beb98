"""Every package declares what it imports (issue 17, item 3).

For each ``relloc_*`` package the imports of its modules and of its tests are
read with :mod:`ast` (the top-level name of every ``import``/``from ... import``
outside the standard library, the package itself and the test folder's own
helper modules) and compared with its ``package.xml``:

* package modules need an ``exec_depend`` or ``depend``;
* tests need a ``test_depend`` (or an exec dependency, present at test time too).

Python distributions are mapped to their rosdep keys (:data:`ROSDEP_KEYS`); a
ROS package is its own key (found in the ament index). The few imports that
have no rosdep key are listed in :data:`EXEMPT` with the reason. The test bench
(relloc_sim) may depend on the estimators, never the reverse.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python import get_packages_with_prefixes

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = sorted(p.name for p in ROOT.glob("relloc_*") if (p / "package.xml").is_file())

#: Python import name -> rosdep key (rosdistro rosdep/python.yaml).
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "serial": "python3-serial",
    "matplotlib": "python3-matplotlib",
    "hypothesis": "python3-hypothesis",
    "psutil": "python3-psutil",
    "pytest": "python3-pytest",
    "pytest_timeout": "python3-pytest-timeout",
}

#: Imports without a rosdep key, and why that is acceptable.
EXEMPT = {
    "rosbags": "pip only (requirements.txt pins it; rosdistro has no rosdep key for it); "
    "relloc_sim/package.xml says so in a comment",
    "filterpy": "benchmark-only peer, imported inside a function behind ImportError "
    "(bench/requirements.txt)",
    "vqf": "benchmark-only peer, imported inside a function behind ImportError "
    "(bench/requirements.txt)",
    "h5py": "optional, imported inside the BROAD loader only for MAT v7.3 (HDF5) files, "
    "behind ImportError with a one-line message",
}

#: Packages that run on a robot: they must never need the simulator.
ESTIMATORS = ("relloc_sensor_driver", "relloc_filters", "relloc_fuser")


def imported_names(files: list[Path]) -> set[str]:
    """Top-level module names imported (absolutely) anywhere in ``files``."""
    names: set[str] = set()
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def third_party(names: set[str], local: set[str]) -> set[str]:
    """``names`` without the standard library and the ``local`` modules."""
    return {n for n in names if n not in sys.stdlib_module_names and n not in local}


def declared(package_xml: Path) -> tuple[set[str], set[str]]:
    """(run-time keys, test keys) of a package.xml (format 3)."""
    root = ET.parse(package_xml).getroot()

    def keys(*tags: str) -> set[str]:
        return {(e.text or "").strip() for t in tags for e in root.findall(t)}

    return keys("depend", "exec_depend"), keys("test_depend")


def uses_pytest_timeout(test_dir: Path) -> bool:
    """The workspace pytest configuration or a ``timeout`` mark needs pytest-timeout."""
    config = (ROOT / "pyproject.toml").read_text()
    if re.search(r"^\s*timeout\s*=", config, re.MULTILINE):
        return True
    return any("mark.timeout" in f.read_text() for f in test_dir.glob("*.py"))


def to_key(name: str, ros_packages: set[str]) -> str | None:
    """The rosdep key of an imported module, or None when it is exempt."""
    if name in EXEMPT:
        return None
    if name in ROSDEP_KEYS:
        return ROSDEP_KEYS[name]
    if name in ros_packages or name.startswith("relloc_"):
        return name
    raise AssertionError(
        f"no rosdep key known for the import {name!r}: add it to ROSDEP_KEYS "
        "(or, with a reason, to EXEMPT) in relloc_sim/test/test_package_deps.py"
    )


def missing_dependencies(pkg_dir: Path, ros_packages: set[str]) -> list[str]:
    """One line per import of ``pkg_dir`` that its package.xml does not declare."""
    run_keys, test_keys = declared(pkg_dir / "package.xml")
    own = {pkg_dir.name}
    code = sorted((pkg_dir / pkg_dir.name).rglob("*.py"))
    test_dir = pkg_dir / "test"
    tests = sorted(test_dir.glob("*.py"))
    helpers = {f.stem for f in tests}
    problems = []
    for name in sorted(third_party(imported_names(code), own)):
        key = to_key(name, ros_packages)
        if key is not None and key not in run_keys:
            problems.append(f"{pkg_dir.name}: code imports {name}: add <exec_depend>{key}")
    needed = third_party(imported_names(tests), own | helpers)
    if tests and uses_pytest_timeout(test_dir):
        needed.add("pytest_timeout")
    for name in sorted(needed):
        key = to_key(name, ros_packages)
        if key is not None and key not in run_keys | test_keys:
            problems.append(f"{pkg_dir.name}: tests import {name}: add <test_depend>{key}")
    return problems


@pytest.fixture(scope="module")
def ros_packages() -> set[str]:
    return set(get_packages_with_prefixes())


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_declares_every_import(package: str, ros_packages: set[str]) -> None:
    problems = missing_dependencies(ROOT / package, ros_packages)
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("package", ESTIMATORS)
def test_estimators_never_depend_on_the_simulator(package: str) -> None:
    root = ET.parse(ROOT / package / "package.xml").getroot()
    deps = {(e.text or "").strip() for e in root if e.tag.endswith("depend")}
    assert "relloc_sim" not in deps, f"{package}/package.xml depends on relloc_sim"
    imports = imported_names(sorted((ROOT / package).rglob("*.py")))
    assert "relloc_sim" not in imports, f"{package} imports relloc_sim"


def test_checker_names_what_is_missing(tmp_path: Path, ros_packages: set[str]) -> None:
    """The check itself fails on a package that forgets a dependency."""
    pkg = tmp_path / "relloc_demo"
    (pkg / "relloc_demo").mkdir(parents=True)
    (pkg / "test").mkdir()
    (pkg / "relloc_demo" / "node.py").write_text(
        "import os\nimport numpy as np\nfrom sensor_msgs.msg import Imu\n"
        "from relloc_demo import other\n"
        "def f():\n    import yaml\n"
    )
    (pkg / "test" / "helper.py").write_text("X = 1\n")
    (pkg / "test" / "test_x.py").write_text("import helper\nimport hypothesis\nimport numpy\n")
    (pkg / "package.xml").write_text(
        '<?xml version="1.0"?>\n<package format="3"><name>relloc_demo</name>'
        "<exec_depend>python3-numpy</exec_depend><test_depend>python3-pytest-timeout</test_depend>"
        "</package>"
    )
    assert missing_dependencies(pkg, ros_packages) == [
        "relloc_demo: code imports sensor_msgs: add <exec_depend>sensor_msgs",
        "relloc_demo: code imports yaml: add <exec_depend>python3-yaml",
        "relloc_demo: tests import hypothesis: add <test_depend>python3-hypothesis",
    ]
    with pytest.raises(AssertionError, match="no rosdep key known for the import 'notapkg'"):
        to_key("notapkg", ros_packages)
