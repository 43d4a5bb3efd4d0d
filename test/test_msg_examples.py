"""msg_examples/*.yaml.

Each fills its message type the way `ros2 topic pub` does, names the right topic in its "Send:"
line, and every pose in it is inside the workspace of the machine in config/ckcm_params.yaml.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model.geometry import euler_from_quaternion

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "msg_examples"

#: file -> (message type as `ros2 topic pub` names it, topic of the left arm)
CASES = {
    "goal_pose.yaml": ("geometry_msgs/msg/PoseStamped", "/left/goal_pose"),
    "goal_path.yaml": ("geometry_msgs/msg/PoseArray", "/left/goal_path"),
    "master_pose.yaml": ("geometry_msgs/msg/PoseStamped", "/left/master/pose"),
}


def message_class(type_name: str):
    """'geometry_msgs/msg/Pose' or 'geometry_msgs/Pose' -> the Python message class."""
    parts = type_name.split("/")
    pkg, name = parts[0], parts[-1]
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def fill(msg, values: dict):
    """Set the fields of ``msg`` from a YAML mapping, as rosidl_runtime_py.set_message_fields does.

    Unknown field names raise (ros2 topic pub refuses them too); nested messages and sequences of
    messages are filled recursively.
    """
    types = msg.get_fields_and_field_types()
    for key, value in values.items():
        if key not in types:
            raise AttributeError(f"{type(msg).__name__} has no field {key!r}")
        ftype = types[key]
        seq = re.fullmatch(r"sequence<([\w/]+)(?:, \d+)?>", ftype)
        if isinstance(value, dict):
            setattr(msg, key, fill(message_class(ftype)(), value))
        elif seq and "/" in seq.group(1):
            cls = message_class(seq.group(1))
            setattr(msg, key, [fill(cls(), v) for v in value])
        else:
            setattr(
                msg, key, type(getattr(msg, key))(value) if not isinstance(value, list) else value
            )
    return msg


def load(path: Path, type_name: str):
    values = yaml.safe_load(path.read_text())
    msg = message_class(type_name)()
    try:
        from rosidl_runtime_py import set_message_fields  # present on a real ROS install
    except ImportError:
        return fill(msg, values)
    set_message_fields(msg, values)
    return msg


def poses_of(msg) -> list:
    return list(msg.poses) if hasattr(msg, "poses") else [msg.pose]


def phi_of(pose) -> np.ndarray:
    q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w])
    assert abs(np.linalg.norm(q) - 1.0) < 1e-9, f"non-unit quaternion {q}"
    p = pose.position
    return np.concatenate([[p.x, p.y, p.z], euler_from_quaternion(q)])


def test_every_example_is_covered():
    assert sorted(p.name for p in EXAMPLES.glob("*.yaml")) == sorted(CASES)


def test_filler_rejects_unknown_fields():
    """The filler is strict, so a typo in an example cannot pass silently."""
    with pytest.raises(AttributeError):
        fill(message_class("geometry_msgs/msg/PoseStamped")(), {"pose": {"positon": {"x": 1.0}}})


@pytest.mark.parametrize("name", sorted(CASES))
def test_example_fills_and_is_in_workspace(name):
    type_name, topic = CASES[name]
    path = EXAMPLES / name
    text = path.read_text()
    send = [line for line in text.splitlines() if line.startswith("# Send")]
    assert len(send) == 1, "one '# Send ...' line saying how to send the example"
    assert (
        "ros2 topic pub" in send[0]
        and f" {topic} {type_name} " in send[0]
        and f"msg_examples/{name}" in send[0]
    )

    msg = load(path, type_name)
    assert msg.header.frame_id == "left/ckcm_base"
    model = CkcmModel(CkcmParams.from_yaml(ROOT / "config" / "ckcm_params.yaml"))
    phis = np.stack([phi_of(p) for p in poses_of(msg)])
    assert phis.shape[0] >= 1
    report = model.check_workspace(phis)
    assert np.all(report.ok), [model.check_workspace(phi).reasons() for phi in phis]
    # a useful example moves the platform: at least one pose differs from home by more than a
    # millimetre
    assert np.max(np.abs(phis - model.home_pose())) > 1e-3


def test_path_example_is_a_real_path():
    msg = load(EXAMPLES / "goal_path.yaml", CASES["goal_path.yaml"][0])
    assert len(msg.poses) >= 3
