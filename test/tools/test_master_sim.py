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


def test_the_stream_keeps_its_cadence_on_a_clock_read_now_and_then():
    """Samples every 1 / rate of the clock, at t0 + k / rate, however the clock is looked at."""
    from ckcm_ros.tools.master_params import stream_config
    from ckcm_ros.tools.master_sim import MasterStream

    home = MODEL.home_pose()
    stream = MasterStream(home, stream_config(rate=250.0))  # every 4 ms
    assert stream.samples(0) == []  # the clock does not run yet
    t0 = 5_000_000_123
    looks = [t0, t0 + 1_000_000, t0 + 4_000_000, t0 + 13_500_000, t0 + 13_600_000, t0 + 16_000_000]
    stamps = [s for now in looks for s, _ in stream.samples(now)]
    assert stamps == [t0 + k * 4_000_000 for k in range(5)]
    assert stream.sent == 5
    got = np.array([phi for now in (t0 + 21_000_000,) for _, phi in stream.samples(now)])
    assert np.array_equal(got, master_path(np.array([0.020]), home))  # t0 + 20 ms, once


def test_after_a_long_gap_only_the_newest_samples_go_out():
    from ckcm_ros.tools.master_params import stream_config
    from ckcm_ros.tools.master_sim import MasterStream

    stream = MasterStream(MODEL.home_pose(), stream_config(rate=1000.0))
    stream.samples(1_000_000_000)
    late = [s for s, _ in stream.samples(1_500_000_000)]  # 500 periods later
    assert late == [
        1_000_000_000 + k * 1_000_000 for k in range(500 - MasterStream.MAX_BURST + 1, 501)
    ]
    assert [s for s, _ in stream.samples(1_500_500_000)] == []  # nothing due yet, none twice
