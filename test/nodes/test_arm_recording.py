"""``ckcm_arm -o BAG``: the composed arm records its own topics in-process.

The bag is read with the third-party ``mcap`` reader and compared with what an independent DDS
subscriber saw: every message it received is in the bag, every step is there, and each command
follows the state of its stamp.
"""

import subprocess
import tempfile
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosgraph_msgs.msg import Clock

from ckcm_ros.bag.feed import DROPS_KEY
from ckcm_ros.bag.metadata import BagMetadata

from .harness import CONFIG, Arm, Probe, exe

LOOP = ("/actuator/state", "/actuator/command", "/setpoint", "/platform/pose")


def _read(bag: Path) -> dict[str, list[tuple[int, int, int]]]:
    """Topic -> [(header stamp or clock [ns], publish_time, log_time)] in file order."""
    out: dict[str, list] = {}
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
                t = msg.clock if channel.topic == "/clock" else getattr(msg, "header", None)
                t = getattr(t, "stamp", t)
                ns = t.sec * 1_000_000_000 + t.nanosec if t is not None else -1
                out.setdefault(channel.topic, []).append(
                    (ns, message.publish_time, message.log_time)
                )
    return out


def _run(ros_domain, ros_env, options, tmp: Path):
    """Run the arm with ``options`` until a probe saw 1000 steps; stop it; the probe's clocks."""
    probe = Probe(ros_domain)
    clocks = probe.watch("/clock", Clock)
    arm = Arm(ros_env, tmp / "logs", composed=True, options=options)
    try:
        probe.wait_for(lambda: len(clocks) > 1000, 120, "1000 steps of the arm seen by the probe")
    finally:
        arm.assert_clean_exit()
        probe.close()
    return [c.clock.sec * 1_000_000_000 + c.clock.nanosec for _, c in clocks]


def test_every_topic_of_the_arm_and_every_step_is_in_its_bag(ros_domain, ros_env):
    tmp = Path(tempfile.mkdtemp(prefix="ckcm-arm-bag-"))
    (tmp / "logs").mkdir()
    bag = tmp / "bag"
    seen = _run(ros_domain, ros_env, ["-o", str(bag)], tmp)
    got = _read(bag)
    meta = BagMetadata.read(bag)
    names = [t.name for t in meta.topics]
    assert len(names) == len(set(names)), names  # /diagnostics once, though three nodes publish
    assert {*LOOP, "/clock", "/diagnostics", "/actuator/force_terms", "/platform/markers"} <= set(
        names
    )
    assert {"/kinematics_node/status", "/inverse_dynamics_node/status"} <= set(names)
    assert meta.custom_data[DROPS_KEY] == "0"
    assert {t: len(v) for t, v in got.items()} == {
        t.name: t.message_count for t in meta.topics if t.message_count
    }
    # what the probe received over DDS is all in the bag
    clock = [c for c, _, _ in got["/clock"]]
    assert set(seen) <= set(clock) and len(seen) > 500
    # every step, in order: consecutive clock and state stamps
    dt = clock[1] - clock[0]
    assert dt > 0 and all(b - a == dt for a, b in zip(clock[:-1], clock[1:], strict=True))
    states = {s: pub for s, pub, _ in got["/actuator/state"]}
    assert sorted(states) == [s for s in clock if s in states]
    assert len(states) >= len(clock) - 2
    # each command after its state; publish time = log time = the time of the publish
    for s, pub, log in got["/actuator/command"]:
        assert pub == log and s in states and pub >= states[s]


def test_only_the_named_topics_are_recorded(ros_domain, ros_env):
    tmp = Path(tempfile.mkdtemp(prefix="ckcm-arm-bag-"))
    (tmp / "logs").mkdir()
    bag = tmp / "bag"
    _run(ros_domain, ros_env, ["-o", str(bag), "--topics", "actuator/state", "/diagnostics"], tmp)
    assert [t.name for t in BagMetadata.read(bag).topics] == ["/diagnostics", "/actuator/state"]


def test_an_existing_bag_is_refused_in_one_line(ros_env, tmp_path):
    (tmp_path / "bag").mkdir()
    proc = subprocess.run(
        [
            exe("ckcm_arm"),
            "-o",
            str(tmp_path / "bag"),
            "--ros-args",
            "--params-file",
            str(CONFIG / "ckcm_params.yaml"),
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: {tmp_path / 'bag'}: output directory already exists (refusing to overwrite)"
    ]
    assert not any((tmp_path / "bag").iterdir())


def test_topics_without_output_is_a_usage_error(ros_env):
    proc = subprocess.run(
        [exe("ckcm_arm"), "--topics", "setpoint"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "--topics needs -o" in proc.stderr
