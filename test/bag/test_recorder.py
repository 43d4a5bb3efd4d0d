"""The recorder as a real process, with publishers in other processes."""

from __future__ import annotations

import signal
import subprocess
import textwrap
import time

import yaml

from ckcm_ros.bag.metadata import BagMetadata
from ckcm_ros.tools.procs import wait_for_line

from .bag_helpers import loadgen_result, read_with_mcap, read_with_rosbags, run_cli, start, stop


def test_no_loss_two_publisher_processes(tmp_path, ros_env):
    bag = tmp_path / "run"
    rec = start(["-m", "ckcm_ros.bag.recorder", "-o", str(bag), "-e", "^/load/"], ros_env)
    wait_for_line(rec, "recording to")
    pubs = [
        start(
            [
                "-m",
                "ckcm_ros.bag.loadgen",
                "--topics",
                f"/load/p{k}a",
                f"/load/p{k}b",
                "--rate",
                "1000",
                "--duration",
                "2",
            ],
            ros_env,
        )
        for k in range(2)
    ]
    published = {}
    for p in pubs:
        out, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
        published.update(loadgen_result(out)["published"])
    time.sleep(0.5)
    out, err = stop(rec)
    assert rec.returncode == 0, err
    assert "possible drops" not in err
    md = BagMetadata.read(bag)
    counts = {t.name: t.message_count for t in md.topics}
    assert counts == published == {t: 2000 for t in published}
    assert md.custom_data["ckcm_ros.recorder.drops"] == "0"
    by_mcap = read_with_mcap(bag)
    by_rosbags, conns = read_with_rosbags(bag)
    for topic, n in published.items():
        for decoded in (by_mcap, by_rosbags):
            msgs = decoded[topic]
            assert [int(m.header.frame_id) for m in msgs] == list(range(n))
            assert [m.position[0] for m in msgs] == [float(i) for i in range(n)]
        assert conns[topic].ext.offered_qos_profiles[0].reliability.name == "RELIABLE"


def test_sigkill_then_reindex(tmp_path, ros_env):
    bag = tmp_path / "killed"
    rec = start(
        [
            "-m",
            "ckcm_ros.bag.recorder",
            "-o",
            str(bag),
            "-e",
            "^/k/",
            "--flush-interval",
            "0.2",
            "--compression-format",
            "lz4",
        ],
        ros_env,
    )
    wait_for_line(rec, "recording to")
    pub = start(
        ["-m", "ckcm_ros.bag.loadgen", "--topics", "/k/a", "--rate", "500", "--duration", "20"],
        ros_env,
    )
    wait_for_line(rec, "recording /k/a", stream="stderr")
    time.sleep(2.0)
    stop(rec, signal.SIGKILL)
    stop(pub, signal.SIGINT)
    assert not (bag / "metadata.yaml").exists()
    r = run_cli(["-m", "ckcm_ros.bag.player", str(bag)], env=ros_env)
    assert r.returncode != 0 and "metadata.yaml" in r.stderr and "Traceback" not in r.stderr
    r = run_cli(["-m", "ckcm_ros.bag.recorder", "--reindex", str(bag)], env=ros_env)
    assert r.returncode == 0, r.stderr
    msgs = read_with_mcap(bag)["/k/a"]
    by_rosbags, _ = read_with_rosbags(bag)
    # every completed chunk is there: an unbroken prefix of what was published, at most
    # ~flush-interval short of the kill time
    assert [int(m.header.frame_id) for m in msgs] == list(range(len(msgs)))
    assert len(by_rosbags["/k/a"]) == len(msgs) > 200


def test_namespace_late_topics_and_latched(tmp_path, ros_env):
    """``-a`` in namespace /left records /left/* only.

    It also records topics that appear later, and the history of a transient-local publisher that
    existed before the recorder (with its offered QoS).
    """
    script = textwrap.dedent("""
        import sys, time, rclpy
        from rclpy.qos import QoSProfile, DurabilityPolicy
        from std_msgs.msg import String
        rclpy.init(); n = rclpy.create_node('pub')
        latched = n.create_publisher(
            String, '/left/status',
            QoSProfile(depth=5, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        for i in range(3): latched.publish(String(data=f'early {i}'))
        other = n.create_publisher(String, '/right/x', 10)
        print('ready', flush=True)
        sys.stdin.readline()
        late = n.create_publisher(String, '/left/late', 10)
        t = time.monotonic()
        while late.get_subscription_count() == 0 and time.monotonic() - t < 15: time.sleep(0.02)
        for i in range(5): late.publish(String(data=f'late {i}')); other.publish(String(data='no'))
        late.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
        print('done', flush=True)
        sys.stdin.readline()
    """)
    pub = start(["-c", script], ros_env, stdin=subprocess.PIPE)
    wait_for_line(pub, "ready")
    bag = tmp_path / "ns"
    rec = start(
        ["-m", "ckcm_ros.bag.recorder", "-o", str(bag), "-a", "--ros-args", "-r", "__ns:=/left"],
        ros_env,
    )
    wait_for_line(rec, "recording to")
    time.sleep(1.0)
    pub.stdin.write("\n")
    pub.stdin.flush()
    wait_for_line(pub, "done")
    time.sleep(0.3)
    out, err = stop(rec, signal.SIGTERM)  # SIGTERM closes the bag as cleanly as SIGINT
    stop(pub)
    assert rec.returncode == 0, err
    decoded, conns = read_with_rosbags(bag)
    assert [m.data for m in decoded["/left/status"]] == ["early 0", "early 1", "early 2"]
    assert [m.data for m in decoded["/left/late"]] == [f"late {i}" for i in range(5)]
    assert "/right/x" not in decoded
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
        for t in doc["topics_with_message_count"]
    }
    assert qos["/left/status"]["durability"] == "transient_local"
    assert qos["/left/late"]["durability"] == "volatile"


def test_cli_errors_change_nothing(tmp_path, ros_env):
    existing = tmp_path / "exists"
    existing.mkdir()
    (existing / "a.mcap").write_bytes(b"keep")
    cases = [
        (["-o", str(existing), "-a"], "already exists"),
        (["-o", str(tmp_path / "new")], "nothing to record"),
        (["-o", str(tmp_path / "new"), "-e", "(["], "regular expression"),
        (["--reindex", str(tmp_path / "missing")], "missing"),
        (["--reindex", str(existing)], "a.mcap"),
    ]
    for args, word in cases:
        r = run_cli(["-m", "ckcm_ros.bag.recorder", *args], env=ros_env)
        assert r.returncode != 0, args
        assert word in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
    assert (existing / "a.mcap").read_bytes() == b"keep"
    assert not (tmp_path / "new").exists()


def test_stop_writes_what_dds_already_received(tmp_path, ros_env):
    """A burst acknowledged right before SIGINT is still recorded completely.

    Acknowledged, it sits in the recorder's DDS history: the recorder drains DDS before closing
    the bag.
    """
    bag = tmp_path / "burst"
    rec = start(
        ["-m", "ckcm_ros.bag.recorder", "-o", str(bag), "/burst", "--qos-depth", "10000"], ros_env
    )
    wait_for_line(rec, "recording to")
    pub = start(
        [
            "-m",
            "ckcm_ros.bag.loadgen",
            "--topics",
            "/burst",
            "--rate",
            "1000000",
            "--duration",
            "0.006",
            "--depth",
            "10000",
        ],
        ros_env,
    )
    line = ""
    while not line.startswith("{"):
        line = pub.stdout.readline()
        assert line or pub.poll() is None, pub.stderr.read()
    out_rec, err_rec = stop(rec)  # at once: the recorder is still working through the burst
    stop(pub)
    assert rec.returncode == 0, err_rec
    n = loadgen_result(line)["published"]["/burst"]
    assert n == 6000
    msgs = read_with_mcap(bag)["/burst"]
    assert [int(m.header.frame_id) for m in msgs] == list(range(n))


def test_losses_are_reported_not_hidden(tmp_path, ros_env):
    """A recording history far too shallow for a burst (--qos-depth 5): losses are counted.

    DDS drops messages before the recorder takes them; the recorder counts every one of them
    (sequence gaps) and says so.
    """
    bag = tmp_path / "lossy"
    rec = start(
        ["-m", "ckcm_ros.bag.recorder", "-o", str(bag), "/burst", "--qos-depth", "5"], ros_env
    )
    wait_for_line(rec, "recording to")
    pub = start(
        [
            "-m",
            "ckcm_ros.bag.loadgen",
            "--topics",
            "/burst",
            "--rate",
            "1000000",
            "--duration",
            "0.006",
            "--depth",
            "10000",
        ],
        ros_env,
    )
    out, _ = pub.communicate(timeout=60)
    time.sleep(0.5)
    _, err = stop(rec)
    assert rec.returncode == 0, err
    published = loadgen_result(out)["published"]["/burst"]
    messages = read_with_mcap(bag)["/burst"]
    recorded = len(messages)
    drops = int(BagMetadata.read(bag).custom_data["ckcm_ros.recorder.drops"])
    # Messages lost before the first one the recorder takes from a publisher look exactly like
    # messages published before the recording began, so only the losses after it are countable
    # (docs/bag.md).
    head = int(messages[0].header.frame_id)
    assert recorded + drops + head == published  # every countable missing message is counted
    assert ("possible drops" in err) == (drops > 0)  # and announced (the usual case: ~90 % lost)


def test_stops_within_2_s_while_publishers_are_alive(tmp_path, ros_env):
    """SIGINT/SIGTERM with a busy topic and a quiet one: exit 0 within 2 s.

    The quiet topic is alive, publishing every 10 s, like a ``~/status``. The recorder writes what
    it has and exits 0 within 2 s, not after its 10 s drain timeout; what it wrote is an unbroken
    prefix of the busy topic.
    """
    for k, sig in enumerate((signal.SIGINT, signal.SIGTERM)):
        bag = tmp_path / f"live{k}"
        rec = start(["-m", "ckcm_ros.bag.recorder", "-o", str(bag), "-e", "^/live/"], ros_env)
        wait_for_line(rec, "recording to")
        pubs = [
            start(
                [
                    "-m",
                    "ckcm_ros.bag.loadgen",
                    "--topics",
                    "/live/busy",
                    "--rate",
                    "200",
                    "--duration",
                    "120",
                ],
                ros_env,
            ),
            start(
                [
                    "-m",
                    "ckcm_ros.bag.loadgen",
                    "--topics",
                    "/live/quiet",
                    "--rate",
                    "0.1",
                    "--duration",
                    "120",
                ],
                ros_env,
            ),
        ]
        try:
            wanted = {"recording /live/busy", "recording /live/quiet"}
            while wanted:  # in either order
                line = rec.stderr.readline()
                assert line or rec.poll() is None, rec.stderr.read()
                wanted = {w for w in wanted if w not in line}
            time.sleep(1.0)  # let the busy topic run for a while
            t = time.monotonic()
            out, err = stop(rec, sig)
            took = time.monotonic() - t
        finally:
            for p in pubs:
                stop(p)
        assert rec.returncode == 0, err
        assert took < 2.0, (sig, took)
        busy = [int(m.header.frame_id) for m in read_with_mcap(bag)["/live/busy"]]
        assert len(busy) > 50 and busy == list(range(busy[0], busy[0] + len(busy)))
