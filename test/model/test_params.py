"""Parameters.

Eq (58), validation naming the field, dict and yaml round trips with config/ckcm_params.yaml.
"""

import dataclasses
import math
from pathlib import Path

import pytest
import yaml

from ckcm_ros.model import CkcmModel, CkcmParams

CONFIG = Path(__file__).resolve().parents[2] / "config" / "ckcm_params.yaml"

#: eq (58) of the paper
EQ58 = {
    "m": 20.0,
    "m1": 4.4,
    "M": 30.0,
    "r_A": 0.7,
    "r_B": 0.8,
    "theta_A": math.radians(30.0),
    "theta_B": math.radians(94.0),
}


def test_paper_is_eq58():
    p = CkcmParams.paper()
    for name, value in EQ58.items():
        assert getattr(p, name) == pytest.approx(value, rel=1e-15), name
    assert p.g == (0.0, 0.0, -9.81)
    assert p.d0 == pytest.approx(p.l_s / 2)  # eq 41
    assert p.d1 == pytest.approx(4.4 / (2 * 20.0))  # eq 42
    # the documented defaults the paper leaves out are physical
    assert p.l_s > 0 and all(v > 0 for v in p.I) and len(p.I) == 3
    assert p.l_min < p.l_max and p.v_max > 0 and p.a_max > 0 and p.f_max > 0
    # principal inertias obey the triangle inequality of a rigid body
    I1, I2, I3 = p.I
    assert I1 + I2 >= I3 and I2 + I3 >= I1 and I1 + I3 >= I2


def test_paper_overrides_and_frozen():
    p = CkcmParams.paper(m=10.0)
    assert p.m == 10.0 and p.M == 30.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.m = 5.0  # type: ignore[misc]
    q = p.replace(M=12.0)
    assert q.M == 12.0 and p.M == 30.0


def test_home_pose_is_inside_workspace():
    model = CkcmModel(CkcmParams.paper())
    home = model.home_pose()
    assert home.shape == (6,)
    assert home[2] == CkcmParams.paper().z_home and list(home[[0, 1, 3, 4, 5]]) == [0.0] * 5
    assert model.check_workspace(home).ok


INVALID = [
    ("m", -1.0),
    ("m", 0.0),
    ("m1", -0.1),
    ("M", -30.0),
    ("M", 0.0),
    ("r_A", 0.0),
    ("r_B", 0.0),
    ("r_A", -0.7),
    ("theta_A", 0.0),
    ("theta_B", -0.1),
    ("l_s", -0.5),
    ("v_max", 0.0),
    ("v_max", -1.0),
    ("a_max", 0.0),
    ("f_max", -1.0),
    ("joint_angle_max", 0.0),
    ("m", math.nan),
    ("M", math.nan),
    ("r_A", math.nan),
    ("z_home", math.nan),
    ("l_max", math.inf),
    ("cond_max", math.nan),
    ("v_max", math.nan),
    ("I", (1.0, 2.0)),
    ("I", (1.0, 2.0, 3.0, 4.0)),
    ("I", (1.0, -2.0, 3.0)),
    ("I", (1.0, math.nan, 3.0)),
    ("g", (0.0, -9.81)),
    ("g", (0.0, 0.0, math.nan)),
    ("g", (0.0, 0.0, 0.0, -9.81)),
    ("g", "down"),
    ("m", "heavy"),
]


@pytest.mark.parametrize("field,value", INVALID, ids=[f"{f}={v!r}" for f, v in INVALID])
def test_invalid_value_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        CkcmParams.paper(**{field: value})
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        CkcmParams.paper().replace(**{field: value})
    d = CkcmParams.paper().to_dict()
    d[field] = value
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        CkcmParams.from_dict(d)


@pytest.mark.parametrize("l_min,l_max", [(1.0, 1.0), (1.2, 1.0)])
def test_stroke_must_be_ordered(l_min, l_max):
    with pytest.raises(ValueError, match=r"l_min|l_max"):
        CkcmParams.paper(l_min=l_min, l_max=l_max)


def test_moving_part_cannot_outweigh_link():
    with pytest.raises(ValueError, match=r"\bm1\b"):
        CkcmParams.paper(m=4.0, m1=4.4)


def test_unknown_field_is_rejected():
    with pytest.raises(ValueError, match="mass"):
        CkcmParams.from_dict({**CkcmParams.paper().to_dict(), "mass": 3.0})


def test_dict_round_trip():
    p = CkcmParams.paper(m=12.5, I=(1.0, 2.0, 2.5), g=(1.0, -2.0, -9.5))
    d = p.to_dict()
    assert set(d) == {f.name for f in dataclasses.fields(CkcmParams)}
    assert CkcmParams.from_dict(d) == p
    # plain YAML types only (a params file must be able to hold them)
    assert yaml.safe_load(yaml.safe_dump(d)) == d


def test_config_file_is_the_paper_machine():
    """config/ckcm_params.yaml (the file the nodes read) holds eq (58)."""
    p = CkcmParams.from_yaml(CONFIG)
    for name, value in EQ58.items():
        assert getattr(p, name) == pytest.approx(value, rel=1e-12), name
    assert p == CkcmParams.paper()
    doc = yaml.safe_load(CONFIG.read_text())
    (section,) = [s for s in doc.values() if isinstance(s, dict) and "ros__parameters" in s]
    assert section["ros__parameters"]  # ROS params-file layout {node: {ros__parameters: {...}}}


def test_yaml_round_trip(tmp_path):
    """to_dict written in the layout of config/ckcm_params.yaml loads back equal."""
    doc = yaml.safe_load(CONFIG.read_text())
    (node,) = [k for k, s in doc.items() if isinstance(s, dict) and "ros__parameters" in s]
    ros = doc[node]["ros__parameters"]
    (table_key,) = [k for k, v in ros.items() if isinstance(v, dict)]
    p = CkcmParams.paper(m=7.0, r_B=0.9, z_home=-0.7, g=(0.5, 0.0, -9.8))
    out = tmp_path / "params.yaml"
    out.write_text(yaml.safe_dump({node: {"ros__parameters": {table_key: p.to_dict()}}}))
    assert CkcmParams.from_yaml(out) == p


def test_yaml_with_bad_value_names_the_field(tmp_path):
    doc = yaml.safe_load(CONFIG.read_text())
    for section in doc.values():
        for table in section["ros__parameters"].values():
            table["r_A"] = -0.7
    out = tmp_path / "bad.yaml"
    out.write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match=r"\br_A\b"):
        CkcmParams.from_yaml(out)
