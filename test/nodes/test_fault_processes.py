"""Faults of issue 9 reproduced from outside, on the real executables.

* every node exits 0, within 2 s and without a traceback, on SIGINT or SIGTERM at random moments
  while messages flow through it and at random moments of its start-up (its imports); so does
  ``ckcm_arm``, and the recorder, which leaves no bag or a complete one;
* the setpoint stream stalls (kinematics_node stopped, SIGSTOP) while free-running and comes back:
  no commanded jump (the blend);
* the setpoint stream stops (kinematics_node killed) while free-running: inverse_dynamics_node
  brakes to rest (no commanded-length step, no command at f_max) and blames the setpoint stream;
  in lockstep it reports setpoint staleness, never actuator/state;
* the simulation restarts mid-move (its clock starts again): the plan ends, ``time_jump`` is
  reported, the old motion never replays.
"""

import os
import random
import re
import shutil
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
from ckcm_ros.tools.procs import kill_hung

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


def _check_stop(popen: subprocess.Popen, log: Path, sig: int, sent: float, moment: str) -> None:
    """The process signalled ``sig`` at ``sent`` exits 0 within STOP_WITHIN, with no traceback."""
    name = signal.Signals(sig).name
    try:
        rc = popen.wait(max(0.0, sent + 10.0 - time.monotonic()))
    except subprocess.TimeoutExpired as err:
        kill_hung([popen])
        raise AssertionError(
            f"no exit within 10 s of {name} {moment}; its stacks:\n{log.read_text()[-4000:]}"
        ) from err
    took = time.monotonic() - sent
    text = log.read_text()
    assert rc == 0, f"rc {rc} after {name} {moment}:\n{text[-2000:]}"
    assert "Traceback" not in text, f"traceback after {name} {moment}:\n{text[-2000:]}"
    assert took < STOP_WITHIN, f"{took:.2f} s to exit after {name} {moment}"


def _seeded(name: str) -> random.Random:
    """The test's random moments: ``CKCM_TEST_SEED`` draws others (it must pass for any)."""
    return random.Random(f"{os.environ.get('CKCM_TEST_SEED', '20261214')}-{name}")


#: output topic of each node executable: its messages show that the loop runs through it
OUTPUT = {
    "kinematics_node": ("setpoint", MultiDOFJointTrajectory),
    "inverse_dynamics_node": ("actuator/command", JointState),
    "actuator_sim_node": ("actuator/state", JointState),
}
#: arms started; each of its three nodes is stopped once
FLOW_STOPS = 30
#: the arms are started until this much wall time has passed [s] (fewer on a slow machine)
FLOW_BUDGET = 120.0


def test_stop_signal_at_random_moments_while_messages_flow(ros_env, ros_domain, tmp_path):
    """SIGINT or SIGTERM at a random moment of a running loop: status 0 within 2 s, no traceback.

    Each arm's three executables are stopped, each at its own moment drawn within 0.3 s after the
    output of every node shows that messages flow through it (a callback, a publish or a take is
    then under way at almost any moment). The simulation runs free, so that messages keep flowing
    through the nodes still running.
    """
    draw = _seeded("flow")
    probe = Probe(ros_domain)
    flowed = dict.fromkeys(OUTPUT, 0)

    def counter(name):
        return lambda _msg: flowed.__setitem__(name, flowed[name] + 1)

    for name, (topic, mtype) in OUTPUT.items():
        probe.node.create_subscription(mtype, topic, counter(name), qos.CONTROL)
    end = time.monotonic() + FLOW_BUDGET
    stops = 0
    try:
        while stops < FLOW_STOPS and (stops == 0 or time.monotonic() < end):
            (tmp_path / str(stops)).mkdir()
            arm = Arm(ros_env, tmp_path / str(stops), sim=["-p", "lockstep:=false"])
            try:
                seen = dict(flowed)
                _wait(
                    lambda seen=seen: all(flowed[n] > seen[n] + 2 for n in OUTPUT),
                    60,
                    f"messages through every node (arm {stops})",
                )
                flowing = time.monotonic()
                sent = []
                for moment, name in sorted((draw.uniform(0.0, 0.3), n) for n in OUTPUT):
                    time.sleep(max(0.0, flowing + moment - time.monotonic()))  # the input
                    proc, sig = arm[name], draw.choice((signal.SIGINT, signal.SIGTERM))
                    assert proc.popen.poll() is None, proc.text()[-2000:]
                    proc.popen.send_signal(sig)
                    sent.append((proc, sig, time.monotonic(), f"{moment:.3f} s into the flow"))
                for proc, sig, at, moment in sent:
                    _check_stop(proc.popen, proc.log_path, sig, at, f"{moment} (arm {stops})")
            finally:
                arm.stop()
            stops += 1
    finally:
        probe.close()
    print(f"{stops} stops of each node while messages flowed")


#: start-up moments are drawn within this of the exec [s] (the heavy imports take about a second)
START_UP = 1.5
#: stop signals sent to each executable during its start-up
START_UP_STOPS = 8


@pytest.mark.parametrize("name", [n for n, _ in NODE_YAMLS] + ["ckcm_arm", "ckcm_recorder"])
def test_stop_signal_at_random_moments_of_start_up(name, ros_env, tmp_path):
    """SIGINT or SIGTERM at a random moment of start-up: status 0 within 2 s, no traceback.

    The moment is drawn from the interpreter's first START_UP seconds, from the instant the quiet
    stop is installed (both signals caught: Python itself catches only SIGINT); before it, in the
    interpreter's own start, Python's default actions apply (ckcm_ros/ros/signals.py). A recorder
    stopped that early leaves no bag or a complete one.
    """
    draw = _seeded(name)
    bag = tmp_path / "bag"
    if name == "ckcm_recorder":
        args = ["-o", str(bag), "-a"]
    else:
        args = ["--ros-args", *node_args(node_yaml=dict(NODE_YAMLS).get(name))]
    for k in range(START_UP_STOPS):
        log = tmp_path / f"{name}-{k}.log"
        with open(log, "w") as out:
            started = time.monotonic()
            popen = subprocess.Popen(
                [exe(name), *args], env=ros_env, stdout=out, stderr=subprocess.STDOUT
            )
            _wait(
                lambda popen=popen: _caught(popen.pid, signal.SIGTERM),
                10,
                "the quiet stop to be installed",
            )
            quiet = time.monotonic() - started
            moment = started + draw.uniform(quiet, START_UP)
            time.sleep(max(0.0, moment - time.monotonic()))  # the moment is the test's input
            sig = draw.choice((signal.SIGINT, signal.SIGTERM))
            popen.send_signal(sig)
            sent = time.monotonic()
            _check_stop(popen, log, sig, sent, f"{sent - started:.3f} s into start-up")
        if bag.exists():
            assert (bag / "metadata.yaml").exists(), f"a bag without metadata after stop {k}"
            shutil.rmtree(bag)


#: faulthandler's line for the frame of the take loop's thread function
_TAKE_LOOP_FRAME = re.compile(r'take_loop\.py", line \d+ in _guarded$', re.M)


def test_the_stacks_signal_writes_every_threads_stack_and_the_node_goes_on(
    ros_env, ros_domain, tmp_path
):
    """SIGUSR1 (what a stop that hangs gets before SIGKILL): the stacks in the log, no exit.

    Sent once the node answers a service (its executor spins, and the take loop's thread, started
    before the spin, runs), until the stacks show that thread (its ``_guarded`` frame). Sent while
    the thread was being started, faulthandler's walk of the threads crashed the node once on a
    loaded machine (SIGSEGV; ``ckcm_ros.ros.signals``). Which thread's header says "Current thread"
    depends on the thread the kernel hands the signal to (none, if it is a DDS thread), so only the
    headers of two threads or more are required.
    """
    from ckcm_ros.ros.signals import STACKS_SIGNAL
    from ckcm_ros.tools.client import Probe as ServiceProbe
    from ckcm_ros.tools.client import set_parameters

    name, yaml = "kinematics_node", dict(NODE_YAMLS)["kinematics_node"]
    log = tmp_path / f"{name}.log"
    with open(log, "w") as out:
        popen = subprocess.Popen(
            [exe(name), "--ros-args", *node_args(node_yaml=yaml)],
            env=ros_env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
        try:
            _wait(lambda: "started in mode" in log.read_text(), 30, "the node to start")
            with ServiceProbe(ros_domain, "stacks_probe") as probe:
                done = set_parameters(probe.node, f"/{name}", {"mode": Mode.HOLD}, timeout=60.0)
            assert done[0][0], done

            def dumped() -> bool:
                assert popen.poll() is None, log.read_text()[-2000:]
                popen.send_signal(STACKS_SIGNAL)
                return _TAKE_LOOP_FRAME.search(log.read_text()) is not None

            wait_until(dumped, 30, "the take loop's stack in the log", poll=0.2)
            text = log.read_text()
            assert len(re.findall(r"^(?:Current thread|Thread) 0x", text, re.M)) >= 2, text[-2000:]
            assert popen.poll() is None, text[-2000:]
            popen.send_signal(signal.SIGINT)
            assert popen.wait(10) == 0, log.read_text()[-2000:]
        finally:
            kill_hung([popen])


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


def test_a_stalled_setpoint_stream_comes_back_without_a_commanded_jump(rig):
    """The kinematics node stops (SIGSTOP) for 100 steps mid-move, free-running at 0.2 x.

    The inverse-dynamics node answers those states without their setpoints, extrapolating; when
    the node goes on, the stream comes back where the move got to and is blended in (counter
    ``setpoint_blends``): no commanded length steps by more than 1.05 x v_max over its interval
    (0.42 x; without the blend: one or two steps of 15-16 x), and no command is at f_max. The
    stall is long enough that the move's acceleration changes within it: over a shorter one the
    extrapolation, which ends the acceleration at j_max, can agree with the stream, and nothing
    need be blended. On a loaded machine the stall can outlast what the kinematics node's reader
    holds, and the node restarts from the measured pose (``time_jump``): then no blend need be
    counted, and still no jump commanded.
    """
    from diagnostic_msgs.msg import DiagnosticArray

    from ckcm_ros.tools.analysis.metrics import length_steps

    probe, start, _, _ = rig
    diagnostics = probe.watch("/diagnostics", DiagnosticArray, qos.DIAGNOSTICS)
    arm = start(sim=["-p", "lockstep:=false", "-p", "realtime_factor:=0.2"])
    _start_move(probe, [0.06, 0.0, 0.0, 0.0, 0.0, 0.0])
    paused = time.monotonic()
    kin = arm["kinematics_node"]
    kin.pause()
    try:
        n = len(_commands_after(probe, paused))
        probe.wait_for(lambda: len(_commands_after(probe, paused)) > n + 100, 30, "100 commands")
    finally:
        kin.resume()
    probe.wait_for(lambda: len(_commands_after(probe, paused)) > n + 600, 60, "600 more commands")

    def blends() -> int:
        counts = [
            int(kv.value)
            for _, a in list(diagnostics)
            for st in a.status
            if st.name.endswith("inverse_dynamics_node")
            for kv in st.values
            if kv.key == "setpoint_blends"
        ]
        return max(counts, default=0)

    cmds = sorted(_commands_after(probe, paused), key=lambda c: c[0])
    ratio, jumps = length_steps(
        np.array([c[0] for c in cmds]), np.array([c[1] for c in cmds]), MODEL.params.v_max
    )
    assert jumps == 0, f"{jumps} commanded jumps, the largest {ratio:.2f} x v_max x dt"
    assert np.max(np.abs([c[2] for c in cmds])) < MODEL.params.f_max
    if not events(probe.box[KIN], Event.TIME_JUMP):  # else it restarted from the measured pose
        probe.wait_for(lambda: blends() > 0, 30, "a blend counted in /diagnostics")
    print(f"largest commanded step {ratio:.3g} x v_max x dt, {blends()} blends")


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
