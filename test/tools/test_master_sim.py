"""The simulated master arm's path.

Starts at rest at its centre, stays in the workspace, stays smooth.
"""

from __future__ import annotations

import numpy as np

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.tools.master_sim import master_path
from ckcm_ros.tools.procs import config_dir

MODEL = CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml"))


def test_starts_at_the_centre_at_rest():
    home = MODEL.home_pose()
    dt = 1e-4
    p0, p1 = master_path(np.array([0.0, dt]), home)
    assert np.array_equal(master_path(np.array(-1.0), home), home)
    assert np.allclose(p0, home, atol=1e-15)
    assert np.max(np.abs(p1 - p0)) / dt < 1e-6  # the fade-in starts at zero velocity


def test_stays_in_the_workspace_and_within_the_actuator_speed_limit():
    t = np.arange(0.0, 60.0, 1e-3)
    phi = master_path(t, MODEL.home_pose())
    ws = MODEL.check_workspace(phi)
    assert np.all(ws.ok)
    lengths = MODEL.inverse_kinematics(phi)
    speed = np.abs(np.diff(lengths, axis=0)) / 1e-3
    assert (
        speed.max() < 0.9 * MODEL.params.v_max
    )  # teleop follows it without hitting the speed limit
    assert np.max(np.abs(phi[:, :3] - MODEL.home_pose()[:3])) > 0.01  # and it really moves
