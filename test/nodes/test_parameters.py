"""Parameter tables.

Validation with reasons, declaration on real rclpy nodes, params files, markdown.
"""

import math
from pathlib import Path

import pytest
import yaml
from rclpy.parameter import Parameter

from ckcm_ros.nodes import actuator_sim, inverse_dynamics, kinematics
from ckcm_ros.ros import parameters
from ckcm_ros.ros.node import COMMON_PARAMS
from ckcm_ros.tools import param_docs

CONFIG = Path(__file__).resolve().parents[2] / "config"
NODES = {
    "kinematics_node": kinematics,
    "inverse_dynamics_node": inverse_dynamics,
    "actuator_sim_node": actuator_sim,
}


def test_param_validation_reasons():
    p = parameters.Param("rate", float, 1000.0, "rate", "Hz", 1.0, 10000.0)
    assert p.validate(500.0) is None and p.validate(500) is None
    assert "below the minimum" in p.validate(0.5)
    assert "above the maximum" in p.validate(1e5)
    assert "not finite" in p.validate(math.nan)
    assert "expected a number" in p.validate("fast")
    m = parameters.Param("mode", str, "hold", "mode", choices=("hold", "teleop"))
    assert "not one of" in m.validate("fly")
    g = parameters.Param("ckcm.g", list, [0.0, 0.0, -9.81], "g", "m/s^2", -100, 100, length=3)
    assert "expected 3 values" in g.validate([0.0, 1.0])
    assert g.validate([0.0, 0.0, -9.81]) is None


def test_ckcm_table_follows_field_info_and_cross_checks():
    rows = {r.name: r for r in parameters.ckcm_table()}
    from ckcm_ros.model import CkcmParams

    assert set(rows) == {"ckcm." + k for k in CkcmParams.field_info()}
    assert rows["ckcm.g"].type is list and rows["ckcm.m"].type is float
    values = {r.name: r.default for r in rows.values()}
    assert parameters.ckcm_params_from(values) == CkcmParams.paper()
    with pytest.raises(ValueError, match="l_min"):
        parameters.ckcm_params_from({**values, "ckcm.l_min": 2.0})


@pytest.mark.parametrize("node", sorted(NODES))
def test_params_file_matches_table(node):
    doc = yaml.safe_load((CONFIG / f"{node}.yaml").read_text())
    values = doc["/**"]["ros__parameters"]
    table = {p.name: p for p in NODES[node].PARAMS}
    for name, value in values.items():
        assert name in table, f"{node}.yaml sets undeclared parameter {name}"
        assert table[name].validate(value) is None
        assert value == table[name].default, (
            f"{node}.yaml default of {name} differs from the table"
        )


def test_markdown_has_every_parameter():
    text = parameters.markdown_table(kinematics.PARAMS)
    for p in kinematics.PARAMS:
        assert f"`{p.name}`" in text
    assert text.count("\n") == len(kinematics.PARAMS) + 1


def test_declared_on_a_real_node_with_overrides_and_rejections(context):
    node = kinematics.KinematicsNode(
        context=context,
        cli_args=[
            "--ros-args",
            "-p",
            "ckcm.m:=25",
            "-p",
            "mode:=teleop",
            "-p",
            "frame_prefix:=left/",
        ],
    )
    try:
        assert node.get_parameter("ckcm.m").value == 25.0  # integer override accepted as double
        assert node.machine.m == 25.0 and node.mode == "teleop"  # the wire strings of Mode
        assert node.base_frame == "left/ckcm_base"
        desc = node.describe_parameter("rate")
        assert desc.floating_point_range[0].from_value == 1.0 and "Hz" in desc.description
        for name, value, why in [
            ("mode", "fly", "not one of"),
            ("rate", -5.0, "rate"),
            ("ckcm.l_min", 5.0, "read-only"),
            ("ckcm.g", [0.0, 1.0], "read-only"),
            ("frame_prefix", "right/", "read-only"),
        ]:
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful, name
            assert why in result.reason, result.reason
        assert node.mode == "teleop" and node.machine.l_min == 0.35  # nothing changed
        assert node.set_parameters([Parameter("mode", value="hold")])[0].successful
        assert node.mode == "hold"
        assert node.report.counters["rejected/parameters"] == 5  # each one reported
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    "cls", [inverse_dynamics.InverseDynamicsNode, actuator_sim.ActuatorSimNode]
)
def test_other_nodes_declare_every_row(context, cls):
    node = cls(context=context)
    try:
        for p in COMMON_PARAMS + parameters.ckcm_table():
            assert node.has_parameter(p.name)
        for p in __import__(cls.__module__, fromlist=["PARAMS"]).PARAMS:
            assert node.has_parameter(p.name)
        assert not node.set_parameters([Parameter("ckcm.m", value=-1.0)])[0].successful
    finally:
        node.destroy_node()


def test_invalid_start_up_value_is_a_clear_error(context):
    with pytest.raises(parameters.ConfigError, match="kp_linear"):
        inverse_dynamics.InverseDynamicsNode(
            context=context, cli_args=["--ros-args", "-p", "kp_linear:=-3.0"]
        )


def test_docs_tables_are_generated_from_the_tables(tmp_path):
    """docs/nodes.md carries exactly what the tables render (regenerate with --update)."""
    doc = CONFIG.parent / "docs" / "nodes.md"
    copy = tmp_path / "nodes.md"
    copy.write_text(doc.read_text())
    assert not param_docs.update_file(str(copy)), (
        "docs/nodes.md is stale: python -m ckcm_ros.tools.param_docs --update docs/nodes.md"
    )
    text = doc.read_text()
    for table in param_docs.all_tables().values():
        for p in table:
            assert f"`{p.name}`" in text
