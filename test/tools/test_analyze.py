"""ckcm_analyze on synthetic runs written offline with the bag writer.

The run is built from the model (ellipse of eq 55, IK, J, actuator force split) and the measured
pose is the setpoint displaced by a KNOWN error (a translation and a rotation about a known axis),
so the expected tracking error follows from geometry, not from the code under test. Events, limits
and loop timing are likewise injected with known values.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from ckcm_ros.bag.mcap_writer import BagWriter
from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model.trajectory import EllipseTrajectory
from ckcm_ros.ros import convert
from ckcm_ros.ros.vocabulary import Event, Mode
from ckcm_ros.tools.analysis.cli import analyze_bag, main

DT = 0.01  # control step [s]
POS_ERR = 0.002  # injected position error [m]
ANG_ERR = 0.004  # injected orientation error [rad], about the base z axis
LATENCY_NS = 3_000_000  # setpoint -> command receive latency [ns]


def _status(name, event, level=0, **values):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    return DiagnosticStatus(
        level=bytes([level]),
        name=name,
        message=f"{event} {values}",
        values=[KeyValue(key="event", value=event)]
        + [KeyValue(key=k, value=str(v)) for k, v in values.items()],
    )


def write_run(bag: Path, namespaces=("/left",), steps=300, overspeed=False, jump=False) -> dict:
    """A recorded run per arm namespace; returns what was injected.

    ``overspeed``: one commanded speed over v_max; ``jump``: one commanded length off the path by
    twice what v_max covers in a step (a jump there and one back).
    """
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    model = CkcmModel(CkcmParams.paper())
    traj = EllipseTrajectory(model, v_max=0.1)
    t = np.linspace(0.0, traj.duration, steps)
    phi, phid, phidd = traj.sample(t)
    lengths = model.inverse_kinematics(phi)
    speeds = model.actuator_velocities(phi, phid)
    if overspeed:
        speeds = speeds.copy()
        speeds[steps // 2, 2] = 0.5  # one command over v_max on act3
    if jump:
        lengths = lengths.copy()
        lengths[steps // 3, 4] += 2.0 * model.params.v_max * (t[1] - t[0])
    split = model.actuator_forces(phi, phid, phidd)
    # measured pose: setpoint shifted by POS_ERR along (1,1,1)/sqrt3, rotated by ANG_ERR about base
    # z
    meas = phi.copy()
    meas[:, :3] += POS_ERR / math.sqrt(3.0)
    meas[:, 3] += ANG_ERR  # alpha is the rotation about base z: R = Rz(a + e) Ry Rx = Rz(e) R
    t0 = 1_700_000_000_000_000_000
    w = BagWriter(bag, chunk_size=64 * 1024)
    for ns in namespaces:
        frame = f"{ns.strip('/')}/ckcm_base" if ns != "/" else "ckcm_base"
        joint = f"{ns.strip('/')}/ckcm_payload"
        pre = "" if ns == "/" else ns
        ids = {
            k: w.add_topic(f"{pre}/{k}", ty)
            for k, ty in (
                ("setpoint", "trajectory_msgs/msg/MultiDOFJointTrajectory"),
                ("platform/pose", "geometry_msgs/msg/PoseStamped"),
                ("actuator/command", "sensor_msgs/msg/JointState"),
                ("actuator/force_terms", "std_msgs/msg/Float64MultiArray"),
                ("kinematics_node/status", "diagnostic_msgs/msg/DiagnosticStatus"),
            )
        }
        for i in range(steps):
            stamp = int(round(t[i] * 1e9))
            rx = t0 + stamp
            w.write(
                ids["setpoint"],
                serialize_message(
                    convert.setpoint_to_msg(stamp, frame, joint, phi[i], phid[i], phidd[i])
                ),
                rx,
            )
            w.write(
                ids["actuator/command"],
                serialize_message(
                    convert.joint_state_to_msg(stamp, lengths[i], speeds[i], split.total[i])
                ),
                rx + LATENCY_NS,
            )
            terms = np.stack(
                [split.inertial[i], split.velocity[i], split.gravity[i], split.total[i]]
            )
            fm = Float64MultiArray(data=terms.ravel().tolist())
            fm.layout.dim = [
                MultiArrayDimension(label="term", size=4, stride=24),
                MultiArrayDimension(label="actuator", size=6, stride=6),
            ]
            w.write(ids["actuator/force_terms"], serialize_message(fm), rx + LATENCY_NS)
            w.write(
                ids["platform/pose"],
                serialize_message(convert.pose_stamped_to_msg(stamp, frame, meas[i])),
                rx + 2 * LATENCY_NS,
            )
        node = f"{pre}/kinematics_node"
        for i, (ev, lvl, vals) in enumerate(  # the wire strings of ckcm_ros.ros.vocabulary
            [
                ("mode", 0, {"mode": "autonomous"}),
                ("rejected", 1, {"input": "goal_pose", "reason": "outside workspace"}),
                ("rejected", 1, {"input": "goal_pose", "reason": "outside workspace"}),
                ("mode", 0, {"mode": "idle"}),
            ]
        ):
            w.write(
                ids["kinematics_node/status"],
                serialize_message(_status(node, ev, lvl, **vals)),
                t0 + int(i * 1e8),
            )
    w.close()
    return {"lengths": lengths, "speeds": speeds, "forces": split, "duration": float(t[-1])}


def test_tracking_limits_forces_events_timing(tmp_path):
    inj = write_run(tmp_path / "run")
    out = analyze_bag(tmp_path / "run", tmp_path / "out", plots=True)
    arm = out["arms"]["/left"]
    tr = arm["tracking"]
    assert tr["matched"] == 300 and tr["method"] == "equal stamps"
    assert tr["position_m"]["rms"] == pytest.approx(POS_ERR, rel=1e-6)
    assert tr["position_m"]["peak"] == pytest.approx(POS_ERR, rel=1e-6)
    assert tr["orientation_rad"]["rms"] == pytest.approx(ANG_ERR, rel=1e-5)
    cmd = arm["actuators"]["command"]
    assert cmd["length_max_m"] == pytest.approx(inj["lengths"].max())
    assert cmd["speed_peak_mps"] == pytest.approx(np.abs(inj["speeds"]).max())
    assert cmd["speed_violations"] == 0 and cmd["stroke_violations"] == 0
    assert cmd["length_jumps"] == 0 and 0.0 < cmd["length_step_ratio"] < 1.0
    fs = arm["forces"]
    assert len(fs["table"]) == 5
    first = fs["table"][0]
    np.testing.assert_allclose(first["total"], inj["forces"].total[0])
    np.testing.assert_allclose(
        np.add(np.add(first["inertial"], first["velocity"]), first["gravity"]),
        first["total"],
        atol=1e-9,
    )
    assert fs["table"][-1]["t_s"] == pytest.approx(
        inj["duration"], abs=1e-9
    )  # on the command stamps
    ev = arm["events"]
    assert [m["mode"] for m in ev["mode_changes"]] == ["autonomous", "idle"]
    # status events carry no stamp: their receive times (0 and 0.3 s after the first setpoint's)
    # map onto the stamp axis through the setpoint stream
    assert [m["t_s"] for m in ev["mode_changes"]] == pytest.approx([0.0, 0.3], abs=1e-6)
    assert ev["rejected"]["goal_pose"]["count"] == 2
    assert ev["rejected"]["goal_pose"]["reasons"] == ["outside workspace"]
    lat = arm["timing"]["setpoint_to_command"]
    assert lat["p50_ms"] == pytest.approx(LATENCY_NS / 1e6)
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Arm `/left`" in report and "outside workspace" in report
    pngs = sorted(p.name for p in (tmp_path / "out").glob("*.png"))
    assert pngs == [
        "left_actuators.png",
        "left_forces.png",
        "left_timing.png",
        "left_tracking.png",
    ]
    json.dumps(out)  # the summary is plain data


def test_two_arms_and_violation(tmp_path):
    write_run(
        tmp_path / "run", namespaces=("/left", "/right"), steps=120, overspeed=True, jump=True
    )
    out = analyze_bag(tmp_path / "run", tmp_path / "out", plots=False)
    assert sorted(out["arms"]) == ["/left", "/right"]
    for arm in out["arms"].values():
        assert arm["actuators"]["command"]["speed_violations"] == 1
        assert arm["actuators"]["command"]["length_jumps"] == 2  # there and back
        assert arm["actuators"]["command"]["speed_peak_mps"] == pytest.approx(0.5)
    assert not list((tmp_path / "out").glob("*.png"))


def test_cli_bad_input(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    write_run(tmp_path / "run", steps=50)
    mcap = next((tmp_path / "run").glob("*.mcap"))
    data = mcap.read_bytes()
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "metadata.yaml").write_text(
        (tmp_path / "run" / "metadata.yaml").read_text()
    )
    (tmp_path / "cut" / mcap.name).write_bytes(data[: len(data) // 2])
    for target, word in (
        (tmp_path / "missing", "missing"),
        (tmp_path / "empty", "metadata.yaml"),
        (tmp_path / "junk.mcap", "not an MCAP"),
        (tmp_path / "cut", "truncated"),
    ):
        assert main([str(target), "--out", str(tmp_path / "o")]) == 2, target
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and word in err and target.name in err, err
        assert not (tmp_path / "o").exists()
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "ckcm_ros.tools.analysis",
            str(tmp_path / "run"),
            "--json",
            "--out",
            str(tmp_path / "o"),
            "--no-plots",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["arms"]["/left"]["tracking"]["matched"] == 50
    assert (tmp_path / "o" / "report.md").is_file()


def test_status_history_is_labelled_and_never_counted_as_faults(tmp_path):
    """~/status is transient-local.

    The recorder is handed old events (published long before the recording began) first. They are
    history: summarised apart, never counted as events or faults of the run.
    """
    from diagnostic_msgs.msg import DiagnosticStatus  # noqa: F401 (the message type of _status)

    write_run(tmp_path / "run", steps=60)
    bag = tmp_path / "run"
    # a second bag: the same run plus 25 stale/resumed faults published an hour before the
    # recording began
    from ckcm_ros.bag.reader import BagReader

    reader = BagReader(bag)
    first = min(m.log_time for m in reader.messages())
    w = BagWriter(tmp_path / "late", chunk_size=64 * 1024)
    ids = {}
    for m in reader.messages():
        if m.topic not in ids:
            ids[m.topic] = w.add_topic(m.topic, m.msgtype)
        w.write(ids[m.topic], m.data, m.log_time, m.publish_time)
    old = first - 3600 * 1_000_000_000
    for k in range(25):
        ev, lvl = (Event.STALE, 1) if k % 2 == 0 else (Event.RESUMED, 0)
        w.write(
            ids["/left/kinematics_node/status"],
            serialize_message(_status("/left/kinematics_node", ev, lvl, input="master/pose")),
            first + k,
            old + k * 1_000_000,
        )
    w.write(
        ids["/left/kinematics_node/status"],
        serialize_message(_status("/left/kinematics_node", Event.MODE, 0, mode=Mode.TELEOP)),
        first + 30,
        old + 30_000_000,
    )
    w.close()
    live = analyze_bag(bag, tmp_path / "a", plots=False)["arms"]["/left"]["events"]
    late = analyze_bag(tmp_path / "late", tmp_path / "b", plots=False)["arms"]["/left"]["events"]
    for key in ("counts", "mode_changes", "rejected", "warnings", "faults"):
        assert late[key] == live[key], key
    assert late["faults"] == 2  # the two rejected goal poses of the run
    assert late["history"]["count"] == 26 and late["history"]["counts"] == {
        Event.STALE: 13,
        Event.RESUMED: 12,
        Event.MODE: 1,
    }
    assert (
        late["history"]["last_mode"] == Mode.TELEOP
        and Event.STALE in late["history"]["last_fault"]
    )
    report = (tmp_path / "b" / "report.md").read_text()
    assert "**Status history** (not events of this run): 26 events" in report


def test_latencies_use_publish_times_not_the_recorders_receive_times(tmp_path):
    """A recorder working off a backlog receives one topic later than another.

    Here every setpoint is received 120 ms late while the commands (published 3 ms after their
    setpoint) arrive at once. The setpoint -> command latency is still 3 ms, never negative.
    """
    from ckcm_ros.bag.reader import BagReader

    write_run(tmp_path / "run", steps=80)
    reader = BagReader(tmp_path / "run")
    w = BagWriter(tmp_path / "skewed", chunk_size=64 * 1024)
    ids = {}
    for m in reader.messages():
        if m.topic not in ids:
            ids[m.topic] = w.add_topic(m.topic, m.msgtype)
        late = 120_000_000 if m.topic.endswith("/setpoint") else 0
        w.write(
            ids[m.topic], m.data, m.log_time + late, m.log_time
        )  # publish time = the true send time
    w.close()
    timing = analyze_bag(tmp_path / "skewed", tmp_path / "o", plots=False)["arms"]["/left"][
        "timing"
    ]
    lat = timing["setpoint_to_command"]
    assert timing["time_base"] == "publish time"
    assert lat["min_ms"] == pytest.approx(LATENCY_NS / 1e6) and lat["max_ms"] == pytest.approx(
        LATENCY_NS / 1e6
    )
    assert lat["before_setpoint"] == 0
    period = timing["command_period"]  # published once per stamp step: the pace is the step
    assert period["receive_mean_s"] == pytest.approx(period["nominal_s"], rel=1e-3)


def test_console_summary(tmp_path, capsys):
    write_run(tmp_path / "run", steps=50)
    assert main([str(tmp_path / "run"), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "/left:" in out and "tracking  position RMS 2 mm" in out and "report:" in out, out
    assert "2 faults" in out, out


def test_mode_changes_at_the_same_time_keep_their_order():
    """A lockstep arm starts in hold and switches before its clock moves: both at one stamp.

    Sorted by (time, mode name), "hold" came after "autonomous" and the whole run counted as hold
    (a loaded run of the demo test failed on that).
    """
    from ckcm_ros.tools.analysis.metrics import tracking_by_mode

    t = np.arange(0.0, 1.0, 1e-3)
    track = {
        "matched": t.size,
        "t": t,
        "position_error": np.zeros(t.size),
        "orientation_error": np.zeros(t.size),
    }
    node = "/nominal/kinematics_node"
    modes = [
        {"t_s": 0.034, "node": node, "mode": Mode.HOLD},
        {"t_s": 0.034, "node": node, "mode": Mode.AUTONOMOUS},
    ]
    segments = tracking_by_mode(track, modes, None)
    assert [s["mode"] for s in segments] == ["unknown", Mode.AUTONOMOUS]
    assert segments[-1]["samples"] == np.count_nonzero(t >= 0.034)


def test_event_times_follow_publish_times_through_a_recorder_backlog():
    """A status event is placed on the stamp axis by its publish time, not by when it was received.

    The recorder took the setpoints 5 s late (a backlog) and the status message at once: on receive
    times the mode change would land at the stamp of a setpoint received then, 5 s early.
    """
    from ckcm_ros.tools.analysis.data import ArmData, Series
    from ckcm_ros.tools.analysis.metrics import stamp_time

    arm, setpoint = ArmData("/left"), Series()
    for k in range(11):  # one setpoint a second, published at stamp time, received 5 s later
        setpoint.append(log_time=(k + 5) * 10**9, stamp=k * 10**9, publish_time=k * 10**9)
    setpoint.finish()
    arm.series["setpoint"] = setpoint
    published = np.array([7 * 10**9])
    np.testing.assert_allclose(stamp_time(arm, published, 0), [7.0])
    np.testing.assert_allclose(stamp_time(arm, published, 0, "log_time"), [2.0])


def _split(run: Path, first: Path, second: Path, in_first) -> None:
    """Copy a bag's messages into two bags, each topic into one of them (``in_first(name)``)."""
    from ckcm_ros.bag.reader import BagReader

    reader = BagReader(run)
    writers = {True: BagWriter(first), False: BagWriter(second)}
    ids = {}
    for name, info in reader.topics.items():
        w = writers[bool(in_first(name))]
        ids[name] = (w, w.add_topic(name, info.type))
    for m in reader.messages():
        w, topic = ids[m.topic]
        w.write(topic, m.data, m.log_time, m.publish_time)
    for w in writers.values():
        w.close()


def _arms(result: dict) -> dict:
    """The per-arm summaries of an analysis, without the plot paths (they name the out dir)."""
    return json.loads(json.dumps(result["arms"], default=str))


def test_bags_read_together_give_the_analysis_of_one_bag(tmp_path):
    """An arm recorded in-process beside the recorder's bag: the same figures as one bag."""
    write_run(tmp_path / "run", namespaces=("/left", "/right"), steps=120)
    _split(tmp_path / "run", tmp_path / "arm", tmp_path / "rest", lambda t: "status" not in t)
    one = analyze_bag(tmp_path / "run", tmp_path / "one", plots=False, workers=1)
    two = analyze_bag([tmp_path / "rest", tmp_path / "arm"], tmp_path / "two", plots=False)
    assert _arms(two) == _arms(one)
    assert two["bag"]["analysed_messages"] == one["bag"]["analysed_messages"]
    assert two["bag"]["messages"] == one["bag"]["messages"]
    assert two["bag"]["first_log_ns"] == one["bag"]["first_log_ns"]
    # the split was real: the events came from one bag, everything else from the other
    assert all(a["events"]["faults"] == 2 and a["tracking"] for a in two["arms"].values())


def test_the_arms_analysed_side_by_side_match_one_process(tmp_path):
    write_run(tmp_path / "run", namespaces=("/left", "/right"), steps=120)
    one = analyze_bag(tmp_path / "run", tmp_path / "one", plots=True, workers=1)
    two = analyze_bag(tmp_path / "run", tmp_path / "two", plots=True, workers=2)
    assert _arms(two) == _arms(one)
    assert [Path(p).name for p in two["plots"]] == [Path(p).name for p in one["plots"]]
    assert all(Path(p).parent == tmp_path / "two" for p in two["plots"])
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == sorted(
        p.name for p in (tmp_path / "one").iterdir()
    )


def test_a_topic_in_two_bags_read_together_is_refused(tmp_path, capsys):
    write_run(tmp_path / "a", steps=20)
    write_run(tmp_path / "b", steps=20)
    assert main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "in two of the bags" in err and "/left/setpoint" in err
    assert not (tmp_path / "o").exists()


def test_the_workers_end_beside_a_sigterm_handler_that_only_asks_to_stop(tmp_path):
    """A node process's SIGTERM handler only asks its loop to stop; forked workers inherit it.

    The pool still ends: its workers leave once the tasks are done, and are terminated with the
    default action otherwise. (It waited for ever in a test run whose process had such a handler.)
    Run in a child process, so that a hang fails the test instead of stopping the suite.
    """
    write_run(tmp_path / "run", namespaces=("/left", "/right"), steps=60)
    code = (
        "import signal, sys; from pathlib import Path;"
        "from ckcm_ros.tools.analysis.cli import analyze_bag;"
        "signal.signal(signal.SIGTERM, lambda *_: None);"
        "out = analyze_bag(Path(sys.argv[1]), Path(sys.argv[2]), plots=False, workers=2);"
        "print(sorted(out['arms']))"
    )
    res = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "run"), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0 and res.stdout.strip() == "['/left', '/right']", res.stderr
