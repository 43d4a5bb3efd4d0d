"""ckcm_identify on runs written offline.

The applied forces are the model's plus a known part's, whose force is checked against
Euler-Lagrange in test/model/test_payload.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from ckcm_ros.bag.mcap_writer import BagWriter
from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model import payload as pl
from ckcm_ros.model.excitation import excitation
from ckcm_ros.ros import convert
from ckcm_ros.tools.identify import main

PART = pl.RigidPayload(10.0, (0.05, 0.02, -0.03), (0.09, 0.012, -0.008, 0.07, 0.01, 0.05))
DT = 1e-3


def write_run(bag: Path, moving: bool = True, noise: float = 0.0) -> None:
    model = CkcmModel(CkcmParams(), link_model="point_mass", platform_inertia="body")
    t = np.arange(0.0, 5.0, DT)
    if moving:
        phi, phid, phidd = excitation(model, period=5.0).sample(t)
    else:
        phi = np.broadcast_to(model.home_pose(), (len(t), 6))
        phid = phidd = np.zeros_like(phi)
    F = pl.generalized_force(phi, phid, phidd, np.asarray(model.params.g), PART.parameters())
    J = model.jacobian(phi)
    tau = (
        model.actuator_forces(phi, phid, phidd).total
        + np.linalg.solve(np.swapaxes(J, -1, -2), F[..., None])[..., 0]
    )
    tau = tau + np.random.default_rng(1).normal(scale=noise, size=tau.shape) if noise else tau
    lengths, rates = model.inverse_kinematics(phi), model.actuator_velocities(phi, phid)
    w = BagWriter(bag, chunk_size=256 * 1024)
    topic = w.add_topic("/left/actuator/state", "sensor_msgs/msg/JointState")
    t0 = 1_700_000_000_000_000_000
    for k in range(len(t)):
        stamp = int(round(t[k] * 1e9))
        w.write(
            topic,
            serialize_message(convert.joint_state_to_msg(stamp, lengths[k], rates[k], tau[k])),
            t0 + stamp,
        )
    w.close()


def _value(text: str, label: str) -> float:
    line = next(ln for ln in text.splitlines() if ln.strip().startswith(label))
    return float(line.split()[len(label.split())])


def test_identifies_the_part(tmp_path, capsys):
    """Exact forces, and load cells of 0.01 N: every parameter, the inertia within 10 %."""
    write_run(tmp_path / "run")
    assert (
        main([str(tmp_path / "run"), "--out", str(tmp_path / "out"), "--force-noise", "0.01"]) == 0
    )
    text = capsys.readouterr().out
    assert _value(text, "mass") == pytest.approx(PART.mass, rel=0.01)
    for k, axis in enumerate("xyz"):
        assert _value(text, f"com {axis}") == pytest.approx(PART.com[k], abs=0.002)
    got = pl.inertia_matrix([_value(text, name) for name in pl.INERTIA_ENTRIES])
    want = pl.inertia_matrix(PART.inertia)
    assert np.linalg.norm(got - want) <= 0.1 * np.linalg.norm(want)
    assert "every parameter excited" in text
    assert (tmp_path / "out" / "payload_left.png").stat().st_size > 10_000


def test_with_noisy_load_cells(tmp_path, capsys):
    """1 N of force noise: mass and centre of mass still identified.

    The small inertia is said to be unexcited.
    """
    write_run(tmp_path / "run", noise=1.0)
    assert main([str(tmp_path / "run"), "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert _value(text, "mass") == pytest.approx(PART.mass, rel=0.03)
    assert _value(text, "com x") == pytest.approx(PART.com[0], abs=0.002)
    missing = text.split("NOT excited")[1]
    assert "mass" not in missing.split(":")[1] and "ozz" in missing


def test_says_when_the_motion_excites_too_little(tmp_path, capsys):
    write_run(tmp_path / "still", moving=False, noise=1.0)
    assert main([str(tmp_path / "still"), "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert "NOT excited" in text and "oxx" in text.split("NOT excited")[1]
    # gravity alone still weighs the part
    assert _value(text, "mass") == pytest.approx(PART.mass, rel=0.01)


def test_unreadable_bag_is_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ckcm_identify: error:")
