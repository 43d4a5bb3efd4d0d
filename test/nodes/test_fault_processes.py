"""Faults of issue 9 reproduced from outside, on the real executables.

* every node exits 0, within 2 s and without a traceback, on SIGINT or SIGTERM during its imports
and
  while it runs;
* the setpoint stream stops (kinematics_node killed) while free-running: inverse_dynamics_node
brakes
  to rest (no commanded-length step, no command at f_max) and blames the setpoint stream; in
  lockstep it reports setpoint staleness, never actuator/state;
* the simulation restarts mid-move (its clock starts again): the plan ends, ``time_jump`` is
reported,
  the old motion never replays.
"""

import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros import qos
from ckcm_ros.ros.vocabulary import Event, Mode

from .harness import (
    CONFIG,
    NODE_YAMLS,
    Arm,
    Probe,
    Proc,
    events,
    exe,
    node_args,
    stamp,
    wait_until,
)

MODEL = CkcmModel(CkcmParams.from_yaml(CONFIG / "ckcm_params.yaml"))
KIN, IDN, SIM = "/kinematics_node", "/inverse_dynamics_node", "/actuator_sim_node"
#: the longest a node may take to exit after a stop signal [s]
STOP_WITHIN = 2.0


def _caught(pid: int, sig: int) -> bool:
    """True once the process catches ``sig`` (its SigCgt mask in /proc)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    except FileNotFoundError:
        pass
    return False


def _wait(predicate, timeout: float, what: str):
    return wait_until(predicate, timeout, what, poll=0.005)


def _stop_and_check(popen: subprocess.Popen, log: Path, sig: int, moment: str) -> None:
    sent = time.monotonic()
    popen.send_signal(sig)
    try:
        rc = popen.wait(10.0)
    except subprocess.TimeoutExpired as err:
        popen.kill()
        popen.wait()
        raise AssertionError(
            f"no exit within 10 s of {signal.Signals(sig).name} {moment}"
        ) from err
    took = time.monotonic() - sent
    text = log.read_text()
    assert rc == 0, f"rc {rc} after {signal.Signals(sig).name} {moment}:\n{text[-2000:]}"
    assert "Traceback" not in text, (
        f"traceback after {signal.Signals(sig).name} {moment}:\n{text[-2000:]}"
    )
    assert took < STOP_WITHIN, f"{took:.2f} s to exit after {signal.Signals(sig).name} {moment}"


@pytest.mark.parametrize("name", [n for n, _ in NODE_YAMLS] + ["ckcm_arm"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_stop_signal_at_any_moment(name, sig, ros_env, ros_domain, tmp_path):
    """A stop signal during the imports and once the node is on the graph.

    During the imports: 0.2 s and 0.6 s after the interpreter is up (the heavy imports take about a
    second).
    """
    yaml = dict(NODE_YAMLS).get(name)
    args = ["--ros-args", *node_args(node_yaml=yaml)]
    expected = {n.strip("/") for n in (KIN, IDN, SIM)} if name == "ckcm_arm" else {name}
    probe = Probe(ros_domain)
    try:
        for moment in ("0.2 s into start-up", "0.6 s into start-up", "running"):
            log = tmp_path / f"{name}-{sig}-{moment[:3]}.log"
            with open(log, "w") as out:
                popen = subprocess.Popen(
                    [exe(name), *args], env=ros_env, stdout=out, stderr=subprocess.STDOUT
                )
                _wait(
                    lambda popen=popen: _caught(popen.pid, signal.SIGINT),
                    10,
                    "the interpreter to start",
                )
                if moment == "running":
                    _wait(
                        lambda: expected <= set(probe.node.get_node_names()), 60, "the node to run"
                    )
                else:
                    time.sleep(
                        float(moment.split()[0])
                    )  # the moment itself is the input of this test
                    assert popen.poll() is None
                _stop_and_check(popen, log, sig, moment)
    finally:
        probe.close()


@pytest.fixture
def rig(ros_domain, ros_env, request):
    probe = Probe(ros_domain)
    box = {
        name: probe.watch(f"{name}/status", DiagnosticStatus, qos.STATUS)
        for name in (KIN, IDN, SIM)
    }
    for topic, mtype in (
        ("setpoint", MultiDOFJointTrajectory),
        ("actuator/command", JointState),
        ("actuator/state", JointState),
        ("platform/pose", PoseStamped),
        ("/clock", Clock),
    ):
        box[topic] = probe.watch(topic, mtype)
    probe.box = box
    logdir = Path(tempfile.mkdtemp(prefix=f"ckcm-{request.node.name[:40]}-"))
    arms = []

    def start(**kw) -> Arm:
        arm = Arm(ros_env, logdir, **kw)
        arms.append(arm)
        probe.wait_for(
            lambda: all(len(box[t]) > 5 for t in ("actuator/command", "setpoint")),
            60,
            "the loop to run",
        )
        return arm

    yield probe, start, ros_env, logdir
    try:
        for arm in arms:
            arm.stop()
    finally:
        probe.close()


def _start_move(probe, goal_offset):
    assert probe.set_parameters(KIN, {"mode": Mode.AUTONOMOUS})[0].successful
    goal = MODEL.home_pose() + np.array(goal_offset)
    probe.publish("goal_pose", cv.pose_stamped_to_msg(0, "ckcm_base", goal))

    def moving():
        sp = probe.box["setpoint"]
        if not sp:
            return False
        _, _, phid, _ = cv.setpoint_from_msg(sp[-1][1], "ckcm_base", "ckcm_payload")
        return float(np.max(np.abs(phid[:3]))) > 0.05

    probe.wait_for(moving, 60, "the platform to move fast")


def _commands_after(probe, wall: float):
    return [
        (stamp(m), np.array(m.position), np.array(m.effort))
        for w, m in list(probe.box["actuator/command"])
        if w > wall
    ]


def test_setpoint_stream_stops_while_free_running(rig):
    probe, start, _, _ = rig
    arm = start(sim=["-p", "lockstep:=false", "-p", "realtime_factor:=0.2"])
    _start_move(probe, [0.06, 0.0, 0.0, 0.0, 0.0, 0.0])
    killed = time.monotonic()
    arm["kinematics_node"].popen.kill()
    probe.wait_for(
        lambda: [e for e in events(probe.box[IDN], Event.STALE) if e.get("input") == "setpoint"],
        30,
        "setpoint staleness reported",
    )
    n = len(_commands_after(probe, killed))
    probe.wait_for(lambda: len(_commands_after(probe, killed)) > n + 300, 60, "300 more commands")
    cmds = _commands_after(probe, killed)
    lengths = np.array([c[1] for c in cmds])
    dt = np.diff([c[0] for c in cmds]) * 1e-9
    steps = np.abs(np.diff(lengths, axis=0)).max(axis=1)
    v_max = MODEL.params.v_max
    worst = int(np.argmax(steps - v_max * dt))
    assert np.all(steps <= 1.05 * v_max * dt + 1e-9), (
        f"commanded-length step {steps[worst] * 1e3:.3f} mm in {dt[worst] * 1e3:.1f} ms at "
        f"t = {cmds[worst][0] * 1e-9:.3f} s; events {events(probe.box[IDN])}"
    )
    assert np.max(np.abs([c[2] for c in cmds])) < MODEL.params.f_max  # never at f_max
    assert np.max(np.abs(np.diff(lengths[-50:], axis=0))) < 1e-9  # at rest
    assert not [
        e for e in events(probe.box[IDN], Event.STALE) if e.get("input") == "actuator/state"
    ]


def test_setpoint_stream_stops_in_lockstep(rig):
    probe, start, _, _ = rig
    arm = start(sim=["-p", "lockstep_timeout:=3.0"])
    _start_move(probe, [0.06, 0.0, 0.0, 0.0, 0.0, 0.0])
    killed = time.monotonic()
    arm["kinematics_node"].popen.kill()
    probe.wait_for(
        lambda: [e for e in events(probe.box[IDN], Event.STALE) if e.get("input") == "setpoint"],
        30,
        "setpoint staleness reported",
    )
    n = len(_commands_after(probe, killed))
    probe.wait_for(lambda: len(_commands_after(probe, killed)) > n + 300, 60, "300 more commands")
    stale = [e for e in events(probe.box[IDN], Event.STALE)]
    assert all(e.get("input") == "setpoint" for e in stale), stale
    cmds = _commands_after(probe, killed)
    steps = np.abs(np.diff([c[1] for c in cmds], axis=0)).max(axis=1)
    assert steps.max() <= 1.05 * MODEL.params.v_max * 1e-3 + 1e-9
    assert not events(probe.box[SIM], Event.LOCKSTEP_TIMEOUT)  # the loop never stalled


def test_simulation_restart_mid_move_ends_the_plan(rig):
    probe, start, env, logdir = rig
    arm = start()
    _start_move(probe, [0.06, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert arm["actuator_sim_node"].stop() == 0
    restarted = time.monotonic()
    name, yaml = NODE_YAMLS[0]
    (logdir / "restart").mkdir()
    arm.procs[name] = Proc(name, node_args(node_yaml=yaml), env, logdir / "restart")
    probe.wait_for(lambda: events(probe.box[KIN], Event.TIME_JUMP), 60, "time_jump reported")
    probe.wait_for(
        lambda: len(_commands_after(probe, restarted)) > 2000, 120, "2 s after the restart"
    )
    cmds = _commands_after(probe, restarted)
    first = min(i for i, c in enumerate(cmds) if c[0] == 0)  # the new simulation's time
    cmds = cmds[first:]
    steps = np.abs(np.diff([c[1] for c in cmds], axis=0)).max(axis=1)
    worst = int(np.argmax(steps))
    print("worst step", worst, [(c[0], c[1][0]) for c in cmds[max(0, worst - 3) : worst + 3]])
    assert steps.max() <= 1.05 * MODEL.params.v_max * 1e-3 + 1e-9, (
        f"{steps.max() * 1e3:.3f} mm step"
    )
    assert np.max(np.abs([c[2] for c in cmds])) < MODEL.params.f_max
    home = MODEL.inverse_kinematics(MODEL.home_pose())
    assert np.max(np.abs(cmds[-1][1] - home)) < 1e-3  # no replay of the move
    assert not [e for e in events(probe.box[KIN], Event.REACHED)]
