"""Imports point down: model < ros < bag, nodes < tools; the model imports no ROS at all."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: The layer of each subpackage of ckcm_ros; a module imports only from its layer and those below.
LAYERS = {"model": 0, "ros": 1, "bag": 2, "nodes": 2, "tools": 3}
#: Top-level modules (``ckcm_ros/<name>.py``) sit above everything.
TOP = 4
ROS_PACKAGES = ("rclpy", "launch", "launch_ros", "ament_index_python", "rcl_interfaces")


def imports(path: Path) -> list[str]:
    """The absolute module names imported by ``path``; relative imports stay in its subpackage."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
    return names


def layer_of(path: Path) -> int:
    parts = path.relative_to(REPO / "ckcm_ros").parts
    return LAYERS[parts[0]] if len(parts) > 1 else TOP


@pytest.mark.parametrize(
    "path", sorted((REPO / "ckcm_ros").rglob("*.py")), ids=lambda p: p.relative_to(REPO).as_posix()
)
def test_imports_point_down(path):
    own = layer_of(path)
    up = [
        m
        for m in imports(path)
        if m.startswith("ckcm_ros.") and LAYERS.get(m.split(".")[1], TOP) > own
    ]
    assert not up, f"{path.name} imports from a layer above it: {up}"


def test_the_model_imports_no_ros():
    for path in (REPO / "ckcm_ros" / "model").rglob("*.py"):
        ros = [m for m in imports(path) if m.split(".")[0] in ROS_PACKAGES or m.endswith("_msgs")]
        assert not ros, f"{path.name} imports ROS: {ros}"


def test_the_launch_file_uses_no_tools():
    for path in (REPO / "launch").glob("*.py"):
        tools = [m for m in imports(path) if m.startswith(("ckcm_ros.tools", "ckcm_ros.nodes"))]
        assert not tools, (
            f"{path.name} imports {tools}: its start-up belongs in ckcm_ros.ros.startup"
        )


def test_the_demo_checks_its_command_line_before_loading_the_model():
    """``ckcm_demo`` validates its arguments, then starts its children; rclpy and numba after.

    Its argument check once imported the master node's module, and with it rclpy, numba and every
    compiled kernel (0.8 s of CPU), before any child started. In a fresh interpreter: the check
    runs (a bad rate is refused, a good one passes) with neither loaded.
    """
    code = (
        "import sys\n"
        "from ckcm_ros.tools.demo import parse_args\n"
        "parse_args(['--out', 'x', '--master-rate', '250'])\n"
        "try:\n"
        "    parse_args(['--out', 'x', '--master-rate', '0'])\n"
        "except SystemExit as e:\n"
        "    assert e.code == 2\n"
        "else:\n"
        "    raise AssertionError('a rate of 0 Hz passed')\n"
        "heavy = ('numba', 'rclpy', 'ckcm_ros.model.kernels')\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_the_model_package_exports_resolve_to_their_modules():
    """Every name of ``ckcm_ros.model.__all__`` comes from the module it is listed under."""
    import ckcm_ros.model as model

    for name in model.__all__:
        value = getattr(model, name)
        assert value.__module__ == f"ckcm_ros.model.{model._EXPORTS[name]}", name
    assert sorted(model._EXPORTS) == sorted(model.__all__)
    with pytest.raises(AttributeError):
        model.no_such_name  # noqa: B018
