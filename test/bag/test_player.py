"""The player as a real process, playing bags written by rosbags.

rosbags is a writer nobody here wrote; the bags are played into a subscriber running in a real
rclpy executor in the test process.
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from .bag_helpers import run_cli, start, stop

T0 = 1_700_000_000_000_000_000
N_POSE, POSE_DT = 100, 20_000_000  # 100 poses at 50 Hz


def write_rosbags_bag(path: Path, extra_type: bool = False) -> dict:
    """A rosbag2 MCAP bag written by rosbags: poses (reliable, volatile) and latched strings."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    inf = QosTime(sec=9223372036, nsec=854775807)

    def qos(durability):
        return Qos(
            history=QosHistory.UNKNOWN,
            depth=0,
            reliability=QosReliability.RELIABLE,
            durability=durability,
            deadline=inf,
            lifespan=inf,
            liveliness=QosLiveliness.AUTOMATIC,
            liveliness_lease_duration=inf,
            avoid_ros_namespace_conventions=False,
        )

    if extra_type:
        store.register(get_types_from_msg("float64 value", "ckcm_unknown_msgs/msg/Foo"))
    Pose = store.types["geometry_msgs/msg/PoseStamped"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    P, Point, Quat = (
        store.types[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion")
    )
    String = store.types["std_msgs/msg/String"]
    sent = {"/a/pose": [], "/a/status": []}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cp = w.add_connection(
            "/a/pose",
            Pose.__msgtype__,
            typestore=store,
            offered_qos_profiles=[qos(QosDurability.VOLATILE)],
        )
        cs = w.add_connection(
            "/a/status",
            String.__msgtype__,
            typestore=store,
            offered_qos_profiles=[qos(QosDurability.TRANSIENT_LOCAL)],
        )
        if extra_type:
            cu = w.add_connection("/a/unknown", "ckcm_unknown_msgs/msg/Foo", typestore=store)
            w.write(
                cu,
                T0,
                store.serialize_cdr(
                    store.types["ckcm_unknown_msgs/msg/Foo"](value=1.0),
                    "ckcm_unknown_msgs/msg/Foo",
                ),
            )
        for i in range(3):
            data = bytes(store.serialize_cdr(String(data=f"status {i}"), String.__msgtype__))
            w.write(cs, T0 + i, data)
            sent["/a/status"].append(data)
        for i in range(N_POSE):
            t = T0 + i * POSE_DT
            msg = Pose(
                header=Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="base"),
                pose=P(
                    position=Point(x=float(i), y=0.0, z=-0.6),
                    orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            )
            data = bytes(store.serialize_cdr(msg, Pose.__msgtype__))
            w.write(cp, t, data)
            sent["/a/pose"].append(data)
    return sent


class Listener:
    """Raw subscriptions in a real executor on the test's own domain.

    Records (bytes, receive time).
    """

    def __init__(self, domain: int, topics: dict) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("listener", context=self.ctx)
        self.got: dict[str, list] = {t: [] for t in topics}
        for topic, (cls, latched) in topics.items():
            q = QoSProfile(
                depth=1000,
                durability=DurabilityPolicy.TRANSIENT_LOCAL
                if latched
                else DurabilityPolicy.VOLATILE,
            )
            self.node.create_subscription(
                cls,
                topic,
                lambda d, t=topic: self.got[t].append((d, time.monotonic_ns())),
                q,
                raw=True,
            )
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def wait(self, topic: str, n: int, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while len(self.got[topic]) < n and time.monotonic() < deadline:
            time.sleep(0.02)

    def close(self) -> None:
        self.ex.shutdown(1.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()
        self.thread.join(5)


@pytest.fixture
def listener_factory(ros_domain):
    made = []

    def make(topics):
        made.append(Listener(ros_domain, topics))
        return made[-1]

    yield make
    for lst in made:
        lst.close()


def _same_cdr(got: list, sent: list) -> bool:
    """Received == sent CDR bytes.

    Up to the alignment padding (< 4 zero bytes) DDS adds on the wire.
    """
    return len(got) == len(sent) and all(
        g[: len(s)] == s and len(g) - len(s) < 4 and not any(g[len(s) :])
        for (g, _), s in zip(got, sent, strict=True)
    )


def _types():
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    return PoseStamped, String, Clock


@pytest.mark.timing
def test_plays_a_rosbags_bag_with_timing_qos_remap_and_clock(tmp_path, ros_env, listener_factory):
    sent = write_rosbags_bag(tmp_path / "bag")
    PoseStamped, String, Clock = _types()
    lst = listener_factory(
        {"/b/pose": (PoseStamped, False), "/a/status": (String, True), "/clock": (Clock, False)}
    )
    r = run_cli(
        [
            "-m",
            "ckcm_ros.bag.player",
            str(tmp_path / "bag"),
            "--remap",
            "/a/pose:=/b/pose",
            "--clock",
            "50",
            "--wait-for-subscribers",
            "1",
        ],
        env=ros_env,
    )
    assert r.returncode == 0, r.stderr
    lst.wait("/b/pose", N_POSE)
    assert _same_cdr(lst.got["/b/pose"], sent["/a/pose"])  # byte-identical, in order
    # the latched topic is only received because the player offers transient-local, as recorded
    assert _same_cdr(lst.got["/a/status"], sent["/a/status"])
    rx = np.array([t for _, t in lst.got["/b/pose"]], dtype=np.int64)
    err = (rx - rx[0]) - np.arange(N_POSE) * POSE_DT
    err -= int(np.median(err))
    # a wrong rate or offset would be off by 10s to 100s of ms; 10 ms (median) and 20 ms (90 %)
    # leave room for a loaded 2-core machine (a loaded run measured a median of 2.4 ms); the
    # player's timing figure itself is measured by bench/bench_bag.py
    assert np.median(np.abs(err)) < 10e6 and np.percentile(np.abs(err), 90) < 20e6, err
    from rclpy.serialization import deserialize_message

    clocks = [deserialize_message(d, Clock).clock for d, _ in lst.got["/clock"]]
    ns = np.array([c.sec * 10**9 + c.nanosec for c in clocks])
    assert len(ns) >= 50 and np.all(np.diff(ns) >= 0)
    assert T0 <= ns[0] and ns[-1] <= T0 + N_POSE * POSE_DT + 100_000_000


def test_rate_offset_filter_and_loop(tmp_path, ros_env, listener_factory):
    write_rosbags_bag(tmp_path / "bag")
    PoseStamped, String, _ = _types()
    lst = listener_factory({"/a/pose": (PoseStamped, False), "/a/status": (String, True)})
    r = run_cli(
        [
            "-m",
            "ckcm_ros.bag.player",
            str(tmp_path / "bag"),
            "--rate",
            "2",
            "--start-offset",
            "1.0",
            "--topics",
            "/a/pose",
            "--wait-for-subscribers",
            "1",
        ],
        env=ros_env,
    )
    assert r.returncode == 0, r.stderr
    lst.wait("/a/pose", 50)
    from rclpy.serialization import deserialize_message

    xs = [deserialize_message(d, PoseStamped).pose.position.x for d, _ in lst.got["/a/pose"]]
    assert xs == [float(i) for i in range(50, 100)]
    assert lst.got["/a/status"] == []
    rx = [t for _, t in lst.got["/a/pose"]]
    assert (rx[-1] - rx[0]) / 1e9 == pytest.approx(
        49 * POSE_DT / 2e9, abs=0.15
    )  # 0.49 s, not 0.98 s
    # loop a 0.4 s slice until interrupted: the slice comes again and again
    lst.got["/a/pose"].clear()
    p = start(
        [
            "-m",
            "ckcm_ros.bag.player",
            str(tmp_path / "bag"),
            "--loop",
            "--playback-duration",
            "0.4",
            "--topics",
            "/a/pose",
            "--wait-for-subscribers",
            "1",
        ],
        ros_env,
    )
    lst.wait("/a/pose", 60, timeout=20)
    out, err = stop(p, signal.SIGINT)
    assert p.returncode == 0, err
    xs = [deserialize_message(d, PoseStamped).pose.position.x for d, _ in lst.got["/a/pose"]]
    assert xs[:60] == [float(i % 20) for i in range(60)]


def test_bad_input(tmp_path, ros_env):
    write_rosbags_bag(tmp_path / "unknown", extra_type=True)
    (tmp_path / "nometa").mkdir()
    (tmp_path / "junk.mcap").write_bytes(b"\x00" * 100)
    (tmp_path / "empty.mcap").write_bytes(b"")
    good = tmp_path / "good"
    write_rosbags_bag(good)
    mcap = next(good.glob("*.mcap"))
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "metadata.yaml").write_text((good / "metadata.yaml").read_text())
    data = mcap.read_bytes()
    (cut / mcap.name).write_bytes(data[: len(data) // 2])
    cases = [
        (tmp_path / "missing", "missing"),
        (tmp_path / "nometa", "metadata.yaml"),
        (tmp_path / "junk.mcap", "not an MCAP"),
        (tmp_path / "empty.mcap", "empty"),
        (cut, "truncated"),
        (tmp_path / "unknown", "ckcm_unknown_msgs/msg/Foo"),
    ]
    for path, word in cases:
        r = run_cli(["-m", "ckcm_ros.bag.player", str(path)], env=ros_env)
        assert r.returncode != 0, path
        assert word in r.stderr and path.name in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = run_cli(
        ["-m", "ckcm_ros.bag.player", str(tmp_path / "unknown"), "--topics", "/a/status"],
        env=ros_env,
    )
    assert r.returncode == 0, r.stderr
