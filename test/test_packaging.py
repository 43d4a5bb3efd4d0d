"""The install path: one executable naming scheme, and dependencies declared three ways that agree.

setup.py ``install_requires`` is the source of the Python run-time dependencies; requirements.txt
(what the venv installs) must name the same, and package.xml must name each by its rosdep key, or
say in a comment that it has none. Test-only packages are in requirements-dev.txt and package.xml's
``<test_depend>``, never in the run-time lists. Every third-party import of the package is
declared.
"""

import ast
import re
import sys
from xml.etree import ElementTree

import pytest

from .lint_config import REPO

pytestmark = pytest.mark.unit

#: PyPI name -> rosdep key. The keys were checked against ros/rosdistro rosdep/python.yaml; None:
#: the package has no key there (rosdep cannot install it; README.md says how to install it).
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "numba": "python3-numba",
    "pyyaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "mcap": None,
    "zstandard": None,
    "ruckig": None,
    "pytest": "python3-pytest",
    "pytest-xdist": "python3-pytest-xdist",
    "rosbags": "python3-rosbags-pip",
    "mcap-ros2-support": "mcap-ros2-support",
}
#: Import name -> PyPI name, for the imports whose names differ.
IMPORT_NAMES = {"yaml": "pyyaml"}
#: Imported only if installed (the recorder's lz4 chunks come with mcap; Python 3.14's zstd).
OPTIONAL_IMPORTS = {"lz4", "backports", "compression"}


def _name(requirement: str) -> str:
    return re.split(r"[\[<>=!~; ]", requirement.strip(), maxsplit=1)[0].lower()


def requirements(file: str) -> set[str]:
    lines = (REPO / file).read_text().splitlines()
    return {_name(ln) for ln in lines if ln.strip() and not ln.lstrip().startswith("#")}


def setup_keyword(keyword: str):
    for node in ast.walk(ast.parse((REPO / "setup.py").read_text())):
        if isinstance(node, ast.keyword) and node.arg == keyword:
            return node.value
    raise AssertionError(f"setup.py has no {keyword}=")


def install_requires() -> set[str]:
    return {_name(r) for r in ast.literal_eval(setup_keyword("install_requires"))} - {"setuptools"}


def package_xml(tag: str) -> set[str]:
    root = ElementTree.parse(REPO / "package.xml").getroot()
    return {e.text.strip() for e in root.iter(tag)}


def test_console_scripts_follow_one_scheme():
    """Every executable is ``ckcm_<what>`` in snake case, as ROS executables are named."""
    scripts = [
        s.split("=")[0].strip()
        for s in ast.literal_eval(setup_keyword("entry_points"))["console_scripts"]
    ]
    bad = [s for s in scripts if not re.fullmatch(r"ckcm_[a-z0-9_]+", s)]
    assert not bad, f"executables outside the ckcm_<name> scheme: {bad}"
    from ckcm_ros.ros.startup import ARM_EXECUTABLE, EXECUTABLES

    assert set(EXECUTABLES.values()) | {ARM_EXECUTABLE} <= set(scripts)


def test_requirements_txt_is_install_requires_plus_ros():
    ros_wheels = {r for r in requirements("requirements.txt") if r.startswith("ros-")}
    assert requirements("requirements.txt") - ros_wheels == install_requires()


def test_every_run_time_dependency_is_in_package_xml_or_documented_as_pip_only():
    exec_depends = package_xml("exec_depend")
    comments = (REPO / "package.xml").read_text()
    for dist in install_requires():
        assert dist in ROSDEP_KEYS, (
            f"{dist}: add its rosdep key (or None) to ROSDEP_KEYS after checking rosdistro"
        )
        key = ROSDEP_KEYS[dist]
        if key is None:
            assert re.search(rf"<!--[^>]*\b{dist}\b[^>]*-->", comments), (
                f"package.xml does not say how to get {dist}"
            )
        else:
            assert key in exec_depends, (
                f"package.xml lacks <exec_depend>{key}</exec_depend> ({dist})"
            )
    assert not {k for k in exec_depends if k.startswith("python3-")} - {
        ROSDEP_KEYS[d] for d in install_requires()
    }


def test_test_dependencies_are_test_only():
    dev, runtime = (
        requirements("requirements-dev.txt"),
        install_requires() | requirements("requirements.txt"),
    )
    test_only = {"pytest", "pytest-xdist", "rosbags", "mcap-ros2-support"}
    assert test_only <= dev and not test_only & runtime
    test_depends = package_xml("test_depend")
    assert {ROSDEP_KEYS[d] for d in test_only} <= test_depends
    assert {"ament_flake8", "ament_pep257", "ament_xmllint"} <= test_depends


def test_every_third_party_import_is_declared():
    declared = install_requires() | package_xml("exec_depend")
    stdlib = set(sys.stdlib_module_names)
    missing = {}
    for path in (REPO / "ckcm_ros").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top in stdlib or top in OPTIONAL_IMPORTS or top == "ckcm_ros":
                    continue
                if IMPORT_NAMES.get(top, top) not in declared:
                    missing.setdefault(top, path.relative_to(REPO).as_posix())
    assert not missing, f"imported but declared nowhere (setup.py / package.xml): {missing}"


#: Written in pieces so that this file does not match itself.
OUTSIDE_REFS = re.compile(
    "|".join(
        ["/" + "work/", "/" + "root/", "/" + r"home/\w", r"\.\./" + "shared", "NOTES" + r"\.md"]
    )
)
SKIP_DIRS = {
    ".git",
    ".venv",
    "build",
    "install",
    "log",
    "out",
    "__pycache__",
    ".pytest_cache",
    ".mypy_cache",
    ".ruff_cache",
}


def test_no_machine_paths_and_no_files_outside_the_repo():
    """Code and docs name no absolute path of a machine and cite no file outside the repository."""
    hits = []
    for path in REPO.rglob("*"):
        rel = path.relative_to(REPO)
        if (
            SKIP_DIRS & set(rel.parts)
            or not path.is_file()
            or path.suffix in {".png", ".mcap", ".pyc"}
        ):
            continue
        if rel.parts[0].endswith(".egg-info"):
            continue
        for n, line in enumerate(
            path.read_text(encoding="utf-8", errors="replace").splitlines(), 1
        ):
            if OUTSIDE_REFS.search(line):
                hits.append(f"{rel}:{n}: {line.strip()[:80]}")
    assert not hits, "\n".join(hits)


def test_license_file_matches_the_declared_license():
    root = ElementTree.parse(REPO / "package.xml").getroot()
    assert root.findtext("license") == ast.literal_eval(setup_keyword("license")) == "Apache-2.0"
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text


def test_changelog_is_a_ros_changelog_of_this_version():
    from catkin_pkg.changelog import get_changelog_from_path

    changelog = get_changelog_from_path(str(REPO / "CHANGELOG.rst"), "ckcm_ros")
    version = ElementTree.parse(REPO / "package.xml").getroot().findtext("version")
    assert version in [str(v) for v, _date, _content in changelog.foreach_version()]
