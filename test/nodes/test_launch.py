"""launch/ckcm.launch.py: starts both arms like ckcm_demo does (one node_spec for both).

The launch file needs ``launch`` / ``launch_ros`` (a real Jazzy install); that part is skipped
cleanly where they are not importable. The node start-up it relies on (namespaces, clock remapping,
frames, params files) is checked everywhere.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest

from ckcm_ros.tools.procs import NODES, node_spec

REPO = Path(__file__).resolve().parents[2]
LAUNCH = REPO / "launch" / "ckcm.launch.py"


def test_launch_file_is_valid_python_with_the_entry_point():
    tree = ast.parse(LAUNCH.read_text())
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in names


@pytest.mark.parametrize("arm", ["left", "right"])
def test_node_spec_follows_the_topic_contract(arm):
    config = REPO / "config"
    for exe in NODES:
        spec = node_spec(arm, exe, config=config)
        assert spec.namespace == f"/{arm}"
        assert dict(spec.remappings) == {"/clock": f"/{arm}/clock"}
        assert (
            spec.parameters["frame_prefix"] == f"{arm}/"
            and spec.parameters["use_sim_time"] is True
        )
        assert spec.params_files[0] == config / "ckcm_params.yaml"
        assert all(f.is_file() for f in spec.params_files)
        args = spec.ros_args()
        assert args[:3] == ["--ros-args", "-r", f"__ns:=/{arm}"]
        assert args.index("-p") > max(i for i, a in enumerate(args) if a == "--params-file"), (
            "-p overrides must come after the params files"
        )


def _load_launch_module():
    spec = importlib.util.spec_from_file_location("ckcm_launch", LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_launch_description_starts_three_nodes_per_arm(monkeypatch):
    pytest.importorskip("launch")
    pytest.importorskip("launch_ros")
    from launch.actions import DeclareLaunchArgument
    from launch_ros.actions import Node

    from launch import LaunchContext

    module = _load_launch_module()
    ld = module.generate_launch_description()
    declared = {a.name for a in ld.entities if isinstance(a, DeclareLaunchArgument)}
    assert declared == {"arms", "record"}

    monkeypatch.setattr(module, "get_package_share_directory", lambda pkg: str(REPO))
    context = LaunchContext()
    context.launch_configurations.update({"arms": "left right", "record": ""})
    actions = module._setup(context)
    assert len(actions) == 6 and all(isinstance(a, Node) for a in actions)
    context.launch_configurations.update({"arms": "left", "record": "/tmp/bag"})
    assert len(module._setup(context)) == 4  # three nodes + the recorder
