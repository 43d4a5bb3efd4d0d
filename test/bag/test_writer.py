"""The bag writer and reader offline, checked with readers nobody here wrote (mcap, rosbags)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.serialization import deserialize_message, serialize_message

from ckcm_ros.bag import msgdefs
from ckcm_ros.bag.mcap_writer import BagWriter, available_compressions
from ckcm_ros.bag.metadata import BagError, BagMetadata
from ckcm_ros.bag.reader import BagReader, reindex

from .bag_helpers import QOS_RELIABLE, read_with_mcap, read_with_rosbags

T0 = 1_700_000_000_000_000_000


def _joint_state(i: int):
    from sensor_msgs.msg import JointState

    m = JointState(
        name=[f"act{k}" for k in range(1, 7)],
        position=[i * 1e-3 + k for k in range(6)],
        velocity=[0.5] * 6,
        effort=[-float(i)] * 6,
    )
    m.header.frame_id = str(i)
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(T0 + i * 1_000_000, 10**9)
    return m


def _status(i: int):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    return DiagnosticStatus(
        level=b"\x01",
        name="/left/kinematics_node",
        message=f"event {i}",
        values=[KeyValue(key="event", value="rejected"), KeyValue(key="n", value=str(i))],
    )


def _write(bag: Path, n: int = 500, **kw) -> None:
    with BagWriter(bag, **kw) as w:
        a = w.add_topic("/left/actuator/command", "sensor_msgs/msg/JointState", [QOS_RELIABLE])
        b = w.add_topic(
            "/left/kinematics_node/status",
            "diagnostic_msgs/msg/DiagnosticStatus",
            [dict(QOS_RELIABLE, durability="transient_local", depth=50)],
        )
        for i in range(n):
            w.write(
                a,
                serialize_message(_joint_state(i)),
                T0 + i * 1_000_000,
                T0 + i * 1_000_000 - 5000,
            )
            if i % 100 == 0:
                w.write(b, serialize_message(_status(i)), T0 + i * 1_000_000 + 10)


@pytest.mark.parametrize("compression", available_compressions())
def test_roundtrip_with_independent_readers(tmp_path, compression):
    _write(tmp_path / "bag", compression=compression, chunk_size=16 * 1024)
    by_mcap = read_with_mcap(tmp_path / "bag")
    by_rosbags, conns = read_with_rosbags(tmp_path / "bag")
    for decoded in (by_mcap, by_rosbags):
        cmds = decoded["/left/actuator/command"]
        assert [int(m.header.frame_id) for m in cmds] == list(range(500))
        assert [m.effort[3] for m in cmds] == [-float(i) for i in range(500)]
        assert list(cmds[7].position) == pytest.approx([7e-3 + k for k in range(6)])
        st = decoded["/left/kinematics_node/status"]
        assert [s.message for s in st] == [f"event {i}" for i in range(0, 500, 100)]
        assert st[0].values[1].value == "0"
    qos = conns["/left/kinematics_node/status"].ext.offered_qos_profiles[0]
    assert qos.durability.name == "TRANSIENT_LOCAL" and qos.depth == 50
    assert conns["/left/actuator/command"].msgcount == 500


def test_metadata_yaml_is_rosbag2_v9(tmp_path):
    _write(tmp_path / "bag")
    doc = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    assert doc["version"] == 9 and doc["storage_identifier"] == "mcap"
    assert doc["message_count"] == 505
    assert doc["starting_time"]["nanoseconds_since_epoch"] == T0
    assert doc["duration"]["nanoseconds"] == 499 * 1_000_000
    assert doc["relative_file_paths"] == ["bag_0.mcap"]
    assert doc["files"][0]["message_count"] == 505
    topic = doc["topics_with_message_count"][0]
    assert topic["message_count"] == 500
    meta = topic["topic_metadata"]
    assert meta["type"] == "sensor_msgs/msg/JointState" and meta["serialization_format"] == "cdr"
    assert meta["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert meta["type_description_hash"].startswith("RIHS01_")


def test_schema_is_full_ros2msg_definition(tmp_path):
    """The concatenated schema parses, with rosbags' msg parser, into the typestore's layout.

    That is the same field layout that rosbags' built-in Jazzy typestore has for every type it
    contains.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    for msgtype in (
        "trajectory_msgs/msg/MultiDOFJointTrajectory",
        "diagnostic_msgs/msg/DiagnosticArray",
        "visualization_msgs/msg/MarkerArray",
    ):
        text = msgdefs.full_definition(msgtype)
        parts = text.split("\n" + "=" * 80 + "\n")
        types = get_types_from_msg(parts[0], msgtype)
        for part in parts[1:]:
            head, body = part.split("\n", 1)
            assert head.startswith("MSG: ")
            pkg, name = msgdefs.split_type(head[5:])
            types.update(get_types_from_msg(body, f"{pkg}/msg/{name}"))
        for name, (_consts, fields) in types.items():
            assert store.fielddefs[name][1] == fields, name
        assert len(parts) > 3


def test_split_by_duration_and_size(tmp_path):
    _write(tmp_path / "d", n=1000, max_bag_duration=0.25, chunk_size=4096)
    md = BagMetadata.read(tmp_path / "d")
    assert [f.path for f in md.files] == [f"d_{i}.mcap" for i in range(4)]
    assert sum(f.message_count for f in md.files) == md.message_count == 1010
    assert all(f.duration < 250_000_000 for f in md.files)
    assert sum(len(v) for v in read_with_mcap(tmp_path / "d").values()) == 1010
    _write(tmp_path / "s", n=1000, max_bag_size=30_000, chunk_size=4096)
    md = BagMetadata.read(tmp_path / "s")
    assert len(md.files) >= 3
    by_rosbags, _ = read_with_rosbags(tmp_path / "s")
    assert [int(m.header.frame_id) for m in by_rosbags["/left/actuator/command"]] == list(
        range(1000)
    )


def test_refuses_existing_output(tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "keep.txt").write_text("x")
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "bag")
    assert (tmp_path / "bag" / "keep.txt").read_text() == "x"


def test_completed_chunks_survive_a_crash(tmp_path):
    """The file as a SIGKILL leaves it (no summary, open chunk never written).

    Every message of every completed chunk is recovered by reindex, and nothing else.
    """
    w = BagWriter(tmp_path / "bag", chunk_size=1 << 30)
    t = w.add_topic("/a", "sensor_msgs/msg/JointState", [QOS_RELIABLE])
    for i in range(300):
        w.write(t, serialize_message(_joint_state(i)), T0 + i)
        if i in (99, 199):
            w.flush()  # two completed chunks: 0..199
    snapshot = (tmp_path / "bag" / "bag_0.mcap").read_bytes()
    w.close()
    shutil.rmtree(tmp_path / "bag")
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "bag_0.mcap").write_bytes(snapshot)
    with pytest.raises(BagError, match="metadata.yaml"):
        BagReader(tmp_path / "bag")
    with pytest.raises(BagError, match="truncated"):
        list(BagReader(tmp_path / "bag" / "bag_0.mcap").messages())
    md = reindex(tmp_path / "bag")
    assert md.message_count == 200
    msgs = read_with_mcap(tmp_path / "bag")["/a"]
    assert [int(m.header.frame_id) for m in msgs] == list(range(200))
    assert (tmp_path / "bag" / "bag_0.mcap.truncated").read_bytes() == snapshot
    with pytest.raises(BagError, match="already exists"):
        reindex(tmp_path / "bag")


def test_reader_bad_files(tmp_path):
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "text.mcap").write_text("hello world, not mcap")
    for name, word in (
        ("empty.mcap", "empty"),
        ("text.mcap", "not an MCAP"),
        ("nope.mcap", "no such"),
    ):
        with pytest.raises(BagError, match=word) as err:
            list(BagReader(tmp_path / name).messages())
        assert name in str(err.value)
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir" / "metadata.yaml").write_text("just: [a, list")
    with pytest.raises(BagError, match="metadata.yaml"):
        BagReader(tmp_path / "dir")


def test_reader_orders_by_log_time_across_files(tmp_path):
    with BagWriter(tmp_path / "bag", max_bag_duration=0.001, chunk_size=256) as w:
        t = w.add_topic("/a", "sensor_msgs/msg/JointState")
        rng = np.random.default_rng(1)
        times = T0 + np.cumsum(rng.integers(1, 200_000, 400))
        jitter = times + rng.integers(-50, 50, 400)  # arrival order slightly off log order
        for i, lt in enumerate(jitter):
            w.write(t, serialize_message(_joint_state(i)), int(lt))
    got = [m.log_time for m in BagReader(tmp_path / "bag").messages()]
    assert got == sorted(int(x) for x in jitter)
    first = next(BagReader(tmp_path / "bag").messages())
    assert (
        int(deserialize_message(first.data, msgdefs.message_class(first.msgtype)).header.frame_id)
        >= 0
    )


def test_reads_zstd_chunks_written_by_rosbags(tmp_path):
    """rosbag2's MCAP storage can compress chunks with zstd; rosbags writes such a bag too."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    String = store.types["std_msgs/msg/String"]
    w = Writer(tmp_path / "z", version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with w:
        c = w.add_connection("/s", String.__msgtype__, typestore=store)
        for i in range(50):
            w.write(
                c, T0 + i, bytes(store.serialize_cdr(String(data=f"x{i}"), String.__msgtype__))
            )
    assert b"zstd" in next((tmp_path / "z").glob("*.mcap")).read_bytes()
    msgs = list(BagReader(tmp_path / "z").messages())
    from std_msgs.msg import String as RosString

    assert [deserialize_message(m.data, RosString).data for m in msgs] == [
        f"x{i}" for i in range(50)
    ]
    assert [m.log_time for m in msgs] == [T0 + i for i in range(50)]


def test_recorder_counts_sequence_gaps(tmp_path):
    """The recorder's writer loop reports messages a publisher sent but DDS never delivered.

    With a single publisher.
    """
    import queue

    from ckcm_ros.bag.recorder import TopicStats, _writer_loop

    w = BagWriter(tmp_path / "bag")
    q = queue.SimpleQueue()
    stats = [
        TopicStats("/a", "sensor_msgs/msg/JointState"),
        TopicStats("/b", "sensor_msgs/msg/JointState"),
    ]
    q.put((-1, "/a", "sensor_msgs/msg/JointState", []))
    q.put((-1, "/b", "sensor_msgs/msg/JointState", []))
    data = serialize_message(_joint_state(0))
    for seq in (1, 2, 3, 7, 8, 10):  # 4, 5, 6 and 9 lost: 4 gaps
        q.put((0, data, T0 + seq, T0 + seq, seq))
    for seq in (1, 1, 2, 2, 3):  # two publishers interleaved: not judged
        q.put((1, data, T0 + seq, T0 + seq, seq))
    q.put(None)
    _writer_loop(q, w, stats, {})
    w.close()
    assert (stats[0].received, stats[0].seq_gaps) == (6, 4)
    assert (stats[1].received, stats[1].seq_gaps, stats[1].seq_checked) == (5, 0, False)
    assert BagMetadata.read(tmp_path / "bag").message_count == 11
