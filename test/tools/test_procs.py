"""ckcm_ros.tools.procs.

Command lines as `ros2 run` takes them, and stopping children (SIGINT, then escalate).
"""

from __future__ import annotations

import signal
import sys
import time

import pytest

from ckcm_ros.tools.procs import ProcessGroup, node_command, ros_env


def test_node_command_is_the_ros2_run_command_line(tmp_path):
    (tmp_path / "ckcm_params.yaml").write_text("/**: {ros__parameters: {}}\n")
    (tmp_path / "kinematics_node.yaml").write_text("/**: {ros__parameters: {}}\n")
    cmd = node_command(
        "left",
        "kinematics_node",
        {"mode": "teleop", "rate": 500.0, "gains": [1, 2.5]},
        bindir=tmp_path / "bin",
        config=tmp_path,
    )
    assert cmd == [
        str(tmp_path / "bin" / "ckcm_kinematics"),
        "--ros-args",
        "-r",
        "__ns:=/left",
        "-r",
        "/clock:=/left/clock",
        "--params-file",
        str(tmp_path / "ckcm_params.yaml"),
        "--params-file",
        str(tmp_path / "kinematics_node.yaml"),
        "-p",
        "use_sim_time:=true",
        "-p",
        "frame_prefix:=left/",
        "-p",
        "mode:=teleop",
        "-p",
        "rate:=500.0",
        "-p",
        "gains:=[1,2.5]",
    ]
    # the simulated master of the demo is started the same way
    master = node_command("left", "master_sim", bindir=tmp_path, config=tmp_path)
    assert master[0] == str(tmp_path / "ckcm_master_sim")
    # a node without its own params file, in the root namespace
    assert node_command("", "actuator_sim_node", bindir=tmp_path, config=tmp_path)[1:] == [
        "--ros-args",
        "--params-file",
        str(tmp_path / "ckcm_params.yaml"),
        "-p",
        "use_sim_time:=true",
    ]


def test_ros_env_keeps_traffic_on_loopback():
    env = ros_env(123, base={"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "PATH": "/bin"})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["ROS_DOMAIN_ID"] == "123"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"].endswith("fastdds_loopback.xml")
    assert ros_env(base={"ROS_DOMAIN_ID": "7"})["ROS_DOMAIN_ID"] == "7"
    assert ros_env(base={})["ROS_DOMAIN_ID"] == "57"


def test_stop_sends_sigint_first_and_escalates(tmp_path):
    group = ProcessGroup(ros_env(), tmp_path)
    polite = group.start(
        "polite",
        [
            sys.executable,
            "-c",
            # its own SIGINT handler: a child of a background job starts with SIGINT ignored,
            # and Python then installs none (a loaded run started with `&` failed on that)
            "import signal, time\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "try:\n print('up', flush=True)\n"
            " time.sleep(60)\nexcept KeyboardInterrupt:\n print('bye')",
        ],
    )
    stubborn = group.start(
        "stubborn",
        [
            sys.executable,
            "-c",
            "import signal, time\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\nprint('up', flush=True)\n"
            "time.sleep(60)",
        ],
    )
    deadline = time.monotonic() + 60
    while not all("up" in (tmp_path / f"{n}.log").read_text() for n in ("polite", "stubborn")):
        # both inside their handlers before the signal
        assert time.monotonic() < deadline, "the children did not start within 60 s"
        time.sleep(0.05)
    # The polite child ends on its SIGINT however slowly a loaded machine runs its handler: the
    # timeout bounds a hang, and stop() returns as soon as the child has exited.
    assert group.stop([polite], timeout=60.0) == {"polite": 0}
    assert "bye" in polite.log_tail()
    # The stubborn one ignores SIGINT, so it reaches SIGTERM after the timeout whatever the load.
    assert group.stop([stubborn], timeout=0.2) == {"stubborn": -signal.SIGTERM}
    assert not polite.alive and not stubborn.alive


def test_composed_overrides_reach_their_own_node_in_a_namespace(ros_domain):
    """A value for one node of a composed arm in a namespace reaches that node, and only it.

    rcl's ``-p <node>:<name>:=`` does not reach a node in a namespace: the benchmarks' composed
    arms used to run in lockstep although they asked for ``lockstep:=false``.
    """
    import rclpy

    from ckcm_ros.nodes.actuator_sim import ActuatorSimNode
    from ckcm_ros.nodes.inverse_dynamics import InverseDynamicsNode
    from ckcm_ros.tools.procs import composed_spec

    spec = composed_spec("left", {"actuator_sim_node": {"lockstep": False, "link_model": "paper"}})
    context = rclpy.Context()
    rclpy.init(args=spec.ros_args(), context=context, domain_id=ros_domain)
    try:
        sim, controller = ActuatorSimNode(context=context), InverseDynamicsNode(context=context)
        assert sim.get_namespace() == "/left"
        assert sim.cfg["lockstep"] is False and sim.cfg["link_model"] == "paper"
        assert controller.cfg["link_model"] == "point_mass"  # the controller keeps its own
        sim.destroy_node()
        controller.destroy_node()
    finally:
        context.try_shutdown()


def test_a_stop_that_hangs_leaves_the_native_stacks_in_the_log(tmp_path, monkeypatch):
    """A child still running near its stop deadline gets its native stacks (gdb) into its log.

    The stacks show where it waits (here in the C sleep under ``time.sleep``); a child that ends
    on its signal gets none. Without a gdb that may attach, there is nothing to take: skipped.
    """
    from ckcm_ros.tools import procs

    group = ProcessGroup(ros_env(), tmp_path)
    script = (
        "import signal, time\n"
        "signal.signal(signal.SIGINT, {})\nprint('up', flush=True)\n"
        "try:\n time.sleep(60)\nexcept KeyboardInterrupt:\n print('bye')"
    )
    # the stuck one writes again after the stacks were taken (at its SIGTERM): it must append
    stuck = group.start(
        "stuck",
        [
            sys.executable,
            "-c",
            "import os\nsignal = __import__('signal')\nsignal.signal(signal.SIGTERM, "
            "lambda *_: (print('term', flush=True), os._exit(3)))\n"
            + script.format("signal.SIG_IGN"),
        ],
    )
    polite = group.start(
        "polite", [sys.executable, "-c", script.format("signal.default_int_handler")]
    )
    deadline = time.monotonic() + 60
    while not all("up" in c.log.read_text() for c in (stuck, polite)):
        assert time.monotonic() < deadline, "the children did not start within 60 s"
        time.sleep(0.05)
    if procs.native_stacks(stuck.proc.pid) is None:
        group.stop(timeout=0.2)
        pytest.skip("no gdb here, or gdb may not attach to a child (ptrace)")
    # the polite one ends within the default 4 s however loaded the machine: no stacks
    assert group.stop([polite], timeout=60.0) == {"polite": 0}
    assert polite.native_stacks is None and "native" not in polite.log_tail()
    monkeypatch.setattr(procs, "NATIVE_STACKS_AFTER", 0.3)
    assert group.stop([stuck], timeout=0.5) == {"stuck": 3}
    main = procs.main_thread_stack(stuck.native_stacks, stuck.proc.pid)
    assert f"(LWP {stuck.proc.pid})" in main.splitlines()[0]
    assert "sleep" in main  # clock_nanosleep / select under time.sleep
    log = stuck.log.read_text()
    assert log.index("up") < log.index("[native stacks of stuck") < log.index(main.splitlines()[0])
    assert log.endswith("term\n") and log.index(main.splitlines()[-1]) < log.rindex("term")
    assert stuck.log_tail(1).startswith("term") and stuck.log_tail(1).endswith(main)
