"""bench/replay_setpoint_buffer.py's replay() on synthetic streams (no bag, no ROS)."""

from __future__ import annotations

import numpy as np

from ckcm_ros.model import CkcmModel
from ckcm_ros.model import controller as law

from ..bench_scripts import load

MS = 1_000_000
MODEL = CkcmModel()


def _setpoint(k: int) -> law.Setpoint:
    """A move along base y at 0.5 m/s^2 from rest, at step k (1 ms)."""
    x, a = k * 1e-3, 0.5
    phi = MODEL.home_pose() + np.array([0.0, 0.5 * a * x * x, 0.0, 0.0, 0.0, 0.0])
    return law.Setpoint(phi, np.array([0.0, a * x, 0, 0, 0, 0]), np.array([0.0, a, 0, 0, 0, 0]))


def _stream(first: int = 0, n: int = 0) -> list:
    """(publish time, kind, stamp, setpoint): each step's setpoint, then its state.

    The setpoints of the ``n`` steps from ``first`` on come late, after the state of the last.
    """
    stall = range(first, first + n)
    out, late = [], []
    for k in range(300):
        if k in stall:
            late.append(k)
        else:
            out.append((2 * k * MS, 0, k * MS, _setpoint(k)))
        out.append((2 * k * MS + 1, 1, k * MS, None))
        if late and k == stall[-1]:
            out += [(2 * k * MS + 2, 0, j * MS, _setpoint(j)) for j in late]
            late = []
    return out


def test_a_stream_on_time_is_answered_with_itself():
    result = load("replay_setpoint_buffer").replay(MODEL, _stream())
    assert result["answers"] == 300 and result["blends"] == 0
    assert result["off_stream_max_mm"] == 0.0 and result["commanded_jumps"] == 0
    assert result["accel_step_max"] == result["stream_accel_step_max"]


def test_a_stall_is_answered_by_extrapolation_and_counted():
    """60 steps whose setpoints come late: the answers extrapolate, then rejoin the stream."""
    result = load("replay_setpoint_buffer").replay(MODEL, _stream(100, 60))
    assert result["answers"] == 300 and result["commanded_jumps"] == 0
    assert result["blends"] == 1 and result["tau_max_ms"] > 0
    # they lag the stream: by 0.9 mm at the end of the stall (0.5 a T^2), and the blend's offset
    # carries the rate difference (a T, 0.03 m/s) on for a while
    assert 0.5 < result["off_stream_max_mm"] < 3.0
    assert result["accel_steps_over_0.1_a_max"] == 0  # and their acceleration never steps
