"""bench/bench_realtime.py's analyze() on a small synthetic bag.

The bag is written with mcap_ros2's writer (no ROS, no ckcm_ros.bag).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from ..bench_scripts import load

pytest.importorskip("mcap_ros2")
pytest.importorskip("rosbags")


T0 = 1_700_000_000_000_000_000  # wall ns of the first state
MS = 1_000_000


_SEP = "=" * 80


def _msgdef(ts, name: str) -> str:
    """Rosbags' generated definition with ROS 2 builtin_interfaces types.

    Instead of its ROS 1 style time/duration.
    """
    text = ts.generate_msgdef(name)[0]
    text = re.sub(r"^time ", "builtin_interfaces/Time ", text, flags=re.M)
    text = re.sub(r"^duration ", "builtin_interfaces/Duration ", text, flags=re.M)
    for t in ("Time", "Duration"):
        if f"builtin_interfaces/{t} " in text:
            text += f"\n{_SEP}\nMSG: builtin_interfaces/{t}\nint32 sec\nuint32 nanosec\n"
    return text


def _write_bag(path: Path, split: bool = False) -> None:
    """Write the bag of arm /t: dt 1 ms, 100 steps, one every 2 ms of wall time (500 steps/s).

    ``split``: as two bags in ``path`` (``a``: state and pose, ``b``: setpoint and command), as
    ``bench_realtime.py --in-arm`` leaves an arm's bag beside the recorder's.

    It holds:

    * actuator/state for every step except k = 50 (a loss), published at T0 + 2 ms k;
    * actuator/command for even k, published 0.3 ms after its state (k = 10 twice, the repeat 1 ms
      later), every length 0.8 m but act1's for k = 30, 1 mm longer (so is that state's);
    * setpoint at x = 0.1 for every k, platform/pose at x = 0.1 + 1 um, for every k (even 50).
    """
    from mcap_ros2.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    dirs = [path / "a", path / "b"] if split else [path]
    files = []
    for d in dirs:
        d.mkdir(parents=True)
        files.append(open(d / "t.mcap", "wb"))  # noqa: SIM115 - closed below
    writers = [Writer(f) for f in files]
    wa, wb = writers[0], writers[-1]
    names = (
        "sensor_msgs/msg/JointState",
        "geometry_msgs/msg/PoseStamped",
        "trajectory_msgs/msg/MultiDOFJointTrajectory",
    )
    schemas = {id(x): {n: x.register_msgdef(n, _msgdef(ts, n)) for n in names} for x in writers}

    class _Routed:
        """Each topic to its bag's writer."""

        def write_message(self, topic, schema_name, msg, log, pub):
            x = wa if topic.endswith(("/actuator/state", "/platform/pose")) else wb
            x.write_message(topic, schemas[id(x)][schema_name], msg, log, pub)

    w = _Routed()
    sch = {n: n for n in names}

    def hdr(k):
        return {"stamp": {"sec": 0, "nanosec": k * MS}, "frame_id": "t/ckcm_base"}

    def js(k):
        return {
            "header": hdr(k),
            "name": [f"act{i}" for i in range(1, 7)],
            "position": [0.8 + (1e-3 if k == 30 else 0.0)] + [0.8] * 5,  # 30: a jump
            "velocity": [0.0] * 6,
            "effort": [0.0] * 6,
        }

    def pose(k, x):
        return {
            "header": hdr(k),
            "pose": {
                "position": {"x": x, "y": 0.0, "z": -0.6},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            },
        }

    def sp(k):
        tr = {
            "translation": {"x": 0.1, "y": 0.0, "z": -0.6},
            "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        }
        tw = {
            "linear": {"x": 0.0, "y": 0.0, "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": 0.0},
        }
        return {
            "header": hdr(k),
            "joint_names": ["t/ckcm_payload"],
            "points": [
                {
                    "transforms": [tr],
                    "velocities": [tw],
                    "accelerations": [tw],
                    "time_from_start": {"sec": 0, "nanosec": 0},
                }
            ],
        }

    for k in range(100):
        t = T0 + 2 * MS * k
        if k != 50:
            w.write_message(
                "/t/actuator/state", sch["sensor_msgs/msg/JointState"], js(k), t + 50_000, t
            )
        w.write_message(
            "/t/platform/pose",
            sch["geometry_msgs/msg/PoseStamped"],
            pose(k, 0.1 + 1e-6),
            t + 50_000,
            t,
        )
        w.write_message(
            "/t/setpoint",
            sch["trajectory_msgs/msg/MultiDOFJointTrajectory"],
            sp(k),
            t + 200_000,
            t + 150_000,
        )
        if k % 2 == 0:
            w.write_message(
                "/t/actuator/command",
                sch["sensor_msgs/msg/JointState"],
                js(k),
                t + 400_000,
                t + 300_000,
            )
            if k == 10:
                w.write_message(
                    "/t/actuator/command",
                    sch["sensor_msgs/msg/JointState"],
                    js(k),
                    t + MS,
                    t + 1_300_000,
                )
    for x, f in zip(writers, files, strict=True):
        x.finish()
        f.close()


@pytest.mark.parametrize("split", [False, True], ids=["one bag", "two bags"])
def test_analyze_synthetic_bag(tmp_path, split):
    bench = load("bench_realtime")
    bag = tmp_path / "bag"
    _write_bag(bag, split)
    windows = [{"arm": "/t", "task": "w", "t0_ns": T0, "t1_ns": T0 + 200 * MS - 1}]
    res = bench.analyze(bag, windows)
    arm = res["arms"]["/t"]
    assert arm["dt_ns"] == MS
    w = arm["windows"]["w"]
    assert w["steps"] == 99 and w["steps_per_s"] == pytest.approx(99 / 0.2, rel=1e-6)
    # a state every 2 ms of wall time for 1 ms of stamps: each one 1 ms further behind schedule
    behind = w["state_lag_ms"]
    assert behind["min"] == 0 and behind["max"] == pytest.approx(99.0)
    assert w["steps_with_own_command"] == 49  # even k without k = 50
    assert w["own_command_fraction"] == pytest.approx(49 / 99)
    assert w["commands_without_state"] == 1  # the command stamped 50
    assert w["command_repeats"] == 1
    lat = w["latency_ms"]  # the first of the two commands for k = 10 counts
    assert lat["n"] == 49 and lat["p50"] == pytest.approx(0.3) and lat["max"] == pytest.approx(0.3)
    assert w["negative_latencies"] == 0
    assert w["tracking_pairs"] == 99  # pose 50 has no state in the window
    assert w["tracking_rms_um"] == pytest.approx(1.0, rel=1e-6)
    assert w["tracking_peak_um"] == pytest.approx(1.0, rel=1e-6)
    # the command for k = 30 1 mm off: a jump there and one back, each 1 mm over the 2 ms between
    # the command stamps (v_max 0.17 m/s in config/ckcm_params.yaml)
    assert w["command_jumps"] == 2
    assert w["command_step_ratio"] == pytest.approx(1e-3 / (0.17 * 2e-3))
    assert w["skipped_steps"] == 1
    assert arm["losses"]["actuator/state"]["missing_stamps"] == 1
    assert arm["losses"]["platform/pose"]["missing_stamps"] == 0
    assert res["lost_total"] == 1
    assert res["topics"]["/t/actuator/command"]["count"] == 51


def test_analyze_whole_bag_default_window(tmp_path):
    bench = load("bench_realtime")
    bag = tmp_path / "bag"
    _write_bag(bag)
    w = bench.analyze(bag)["arms"]["/t"]["windows"]["all"]
    assert w["steps"] == 99
