"""ckcm_demo end to end (one arm, short teleop segment), and its command-line checks.

The run is a real one: the composed arm's process, the recorder, the demo's master stream, the
parameter services, the bags and their analysis. What is checked comes from the physics or from
the run itself: in lockstep with the nominal model the platform follows the setpoint far below a
millimetre, at rest the gravity feedforward equals the static load the model gives for the home
pose, and the run log shows every mode of the traded control.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.ros.vocabulary import Event, Mode
from ckcm_ros.tools.demo import parse_args
from ckcm_ros.tools.procs import config_dir

DEMO = Path(sys.executable).parent / "ckcm_demo"


def test_a_timeout_names_each_nodes_last_events():
    """What a timed-out wait of the demo says: the last events of every node, newest last."""
    from types import SimpleNamespace

    from ckcm_ros.tools.client import Event as StatusEvent
    from ckcm_ros.tools.demo import Demo

    demo = Demo.__new__(Demo)  # no processes: only what the wait reports
    demo.clocks, demo.status = {}, None
    assert demo.recent_events() == "no status yet"
    kin = "/left/kinematics_node"
    events = [StatusEvent(kin, 0, f"event {k}", {"event": Event.MODE}) for k in range(4)] + [
        StatusEvent(kin, 1, "master pose is stale (0.2 s old)", {"event": Event.REJECTED})
    ]
    demo.status = SimpleNamespace(events=events)
    text = demo.recent_events(2)
    assert f"{kin}: {Event.MODE} 'event 3'; {Event.REJECTED} 'master pose is stale" in text
    assert "event 2" not in text


@pytest.mark.parametrize(
    "argv",
    [
        ["--out", "x", "--arms", "left", "left"],
        ["--out", "x", "--arms", "9x"],
        ["--out", "x", "--vmax", "0"],
        ["--out", "x", "--duration", "-1"],
        ["--out", "x", "--master-rate", "0"],
        ["--out", "x", "--task", "dance"],
        [],
    ],
)
def test_bad_command_lines_are_refused(argv):
    with pytest.raises(SystemExit) as exc:
        parse_args(argv)
    assert exc.value.code == 2


@pytest.mark.parametrize("nominal", [False, True])
def test_the_report_states_the_plant(tmp_path, nominal):
    """Even a run that recorded nothing reports the plants and the controller's gains.

    It says which plant each arm had and which gains the controller used.
    """
    from ckcm_ros.tools.demo import Log, write_report

    args = parse_args(["--out", str(tmp_path), "--no-record"] + (["--nominal"] if nominal else []))
    write_report(args, Log(), {}, None)
    report = (tmp_path / "report.md").read_text()
    assert "## The plant and the controller" in report and "Kp = 3600 1/s^2" in report
    if nominal:
        assert (
            report.count("**nominal plant (model check)**") == 2
            and "realistic plant" not in report
        )
    else:
        assert (
            report.count("**realistic plant**") == 2
            and "/nominal`: **nominal plant (model check)**" in report
        )
        assert (
            "`point_mass` links and `body` platform inertia" in report
            and "command latency 1 ms" in report
        )


def test_arm_config_reaches_its_own_node_only(tmp_path, ros_domain):
    """The per-arm params directory.

    The plant's overrides reach the simulation of the composed arm and not the controller, which
    declares the same names (link_model, platform_inertia) and keeps the paper's.
    """
    import rclpy

    from ckcm_ros.nodes.actuator_sim import ActuatorSimNode
    from ckcm_ros.nodes.inverse_dynamics import InverseDynamicsNode
    from ckcm_ros.tools.demo import REALISTIC_CONTROLLER, REALISTIC_PLANT, arm_config
    from ckcm_ros.tools.procs import composed_spec

    config = arm_config(
        tmp_path,
        "left",
        {"actuator_sim_node": REALISTIC_PLANT, "inverse_dynamics_node": REALISTIC_CONTROLLER},
    )
    context = rclpy.Context()
    rclpy.init(
        args=composed_spec("left", None, config).ros_args(), context=context, domain_id=ros_domain
    )
    try:
        sim, controller = ActuatorSimNode(context=context), InverseDynamicsNode(context=context)
        assert {k: sim.cfg[k] for k in REALISTIC_PLANT} == REALISTIC_PLANT
        assert sim.delay_steps == 1 and sim.model.link_model == "point_mass"
        assert (
            controller.cfg["link_model"] == "paper"
            and controller.cfg["platform_inertia"] == "paper"
        )
        sim.destroy_node()
        controller.destroy_node()
    finally:
        context.try_shutdown()


def test_demo_one_arm_end_to_end(ros_env, tmp_path):
    out = tmp_path / "demo"
    cmd = [str(DEMO), "--out", str(out), "--arms", "left", "--task", "both", "--duration", "1.5"]
    res = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=400)
    log = res.stdout + res.stderr
    assert res.returncode == 0, log
    report = (out / "report.md").read_text()
    assert "## Demo run log" in report and "ellipse reached" in report, report
    assert (
        "`/left`: **realistic plant**" in report
        and "`/nominal`: **nominal plant (model check)**" in report
    )
    assert "## Ellipse tracking: nominal and realistic plant side by side" in report
    assert "Tracking error" in report and "Loop timing" in report, report
    # each composed arm recorded its own topics; the recorder the rest (the master streams)
    for bag in ("bag", "bag_left", "bag_nominal"):
        assert (out / bag / "metadata.yaml").is_file(), bag
    assert not [p for p in (out / "logs").glob("*.log") if "Traceback" in p.read_text()]

    summary = json.loads((out / "summary.json").read_text())
    # the exact-model check: in lockstep with its own model the platform follows the setpoint to
    # round-off
    check = [
        s for s in summary["arms"]["/nominal"]["tracking_by_mode"] if s["mode"] == Mode.AUTONOMOUS
    ][0]
    assert check["position_m"]["peak"] < 1e-6 and check["orientation_rad"]["peak"] < 1e-6, check
    arm = summary["arms"]["/left"]
    tr = arm["tracking"]
    assert tr["matched"] > 500
    # master/pose from the recorder's bag met the commands of the arm's own bag
    assert arm["timing"]["master_to_command"]["matched"] > 100, arm["timing"]
    # the realistic plant: a heavier payload than the controller's model holds the platform below
    # the setpoint by about (extra weight) / (mass x Kp): far above round-off, far below a
    # millimetre
    ellipse = [s for s in arm["tracking_by_mode"] if s["mode"] == Mode.AUTONOMOUS][0]
    assert 1e-6 < ellipse["position_m"]["rms"] < 1e-3 and tr["position_m"]["peak"] < 2e-3, tr
    assert tr["orientation_rad"]["peak"] < 1e-2, tr

    # the first force sample is at rest at home: its gravity row is the static load of the home
    # pose
    model = CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml"))
    home = model.home_pose()
    static = model.actuator_forces(home, np.zeros(6), np.zeros(6)).gravity
    first = np.asarray(arm["forces"]["table"][0]["gravity"])
    assert np.allclose(first, static, rtol=1e-3, atol=0.5), (first, static)
    peak = arm["forces"]["peak_N"]
    assert max(peak["inertial"]) > 1.0, "the ellipse at 17 cm/s needs inertial force"
    assert max(peak["total"]) <= model.params.f_max

    modes = [
        m["mode"] for m in arm["events"]["mode_changes"] if m["node"].endswith("kinematics_node")
    ]
    for mode in (Mode.AUTONOMOUS, Mode.TELEOP, Mode.HOLD):
        assert mode in modes, modes
    assert any(
        w["event"] == Event.STALE and w["node"].endswith("kinematics_node")
        for w in arm["events"]["warnings"]
    ), "stopping the master must be reported as a stale stream"
    # Nothing is rejected but master poses that arrive stale: the demo stamps the master samples
    # with the arm's clock as it last read it, and they reach the kinematics node some wall
    # milliseconds later, which a lockstep simulation that runs faster than the wall clock can turn
    # into more than teleop_timeout of simulated time.
    rejected = {k: v for k, v in arm["events"]["rejected"].items() if k != "master/pose"}
    assert not rejected, rejected
    master = arm["events"]["rejected"].get("master/pose", {"reasons": []})
    assert all("stale" in r for r in master["reasons"]), master
