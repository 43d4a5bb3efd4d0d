"""Bags cut short (a copy interrupted, a disk that filled up).

Every tool recovers what the file holds or stops with one line naming the file, and the player
always stops on a signal.
"""

from __future__ import annotations

import shutil
import signal
import struct
import time
from pathlib import Path

import pytest
from rclpy.serialization import serialize_message

from ckcm_ros.bag.mcap_writer import BagWriter
from ckcm_ros.bag.metadata import BagError
from ckcm_ros.bag.reader import BagReader, reindex
from ckcm_ros.tools.analysis.data import load_bag

from .bag_helpers import QOS_RELIABLE, read_with_mcap, run_cli, start, stop

T0 = 1_700_000_000_000_000_000
N = 600  # messages, 1 ms apart (~120 KB)
COMMAND = "/left/actuator/command"
STATUS = "/left/kinematics_node/status"
TAIL = 30_000  # the cut points lie in the last 30 KB
STEP = 97  # ~310 cut points


def _messages(i: int):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from sensor_msgs.msg import JointState

    m = JointState(
        name=[f"act{k}" for k in range(1, 7)],
        position=[0.5 + i * 1e-6] * 6,
        velocity=[0.0] * 6,
        effort=[float(i)] * 6,
    )
    m.header.frame_id = str(i)
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(T0 + i * 1_000_000, 10**9)
    status = DiagnosticStatus(
        level=b"\x00",
        name="/left/kinematics_node",
        message=f"event {i}",
        values=[KeyValue(key="event", value="test")],
    )
    return m, status


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """A bag as the recorder writes it (BagWriter), in 16 KiB chunks.

    The chunk size is such that the last 30 KB hold chunks, their message indexes, the DataEnd
    record, the summary and the footer.
    """
    path = tmp_path_factory.mktemp("damaged") / "run"
    with BagWriter(path, chunk_size=16 * 1024) as w:
        a = w.add_topic(COMMAND, "sensor_msgs/msg/JointState", [QOS_RELIABLE])
        b = w.add_topic(
            STATUS,
            "diagnostic_msgs/msg/DiagnosticStatus",
            [dict(QOS_RELIABLE, durability="transient_local")],
        )
        for i in range(N):
            cmd, status = _messages(i)
            w.write(a, serialize_message(cmd), T0 + i * 1_000_000)
            if i % 100 == 0:
                w.write(b, serialize_message(status), T0 + i * 1_000_000 + 1)
    return path


def summary_start(data: bytes) -> int:
    """Offset of the summary section, from the footer record.

    MCAP spec: opcode 0x02, length 20, summary_start u64, summary_offset_start u64, crc u32, then
    the 8-byte magic.
    """
    opcode, length, start_ = struct.unpack_from("<BQQ", data, len(data) - 8 - 29)
    assert (opcode, length) == (0x02, 20)
    return start_


def cut_copy(bag: Path, where: Path, cut: int, metadata: bool = True) -> Path:
    where.mkdir()
    if metadata:
        shutil.copy(bag / "metadata.yaml", where / "metadata.yaml")
    data = (bag / "run_0.mcap").read_bytes()
    (where / "run_0.mcap").write_bytes(data[:cut])
    return where


def frame_ids(msgs) -> list[int]:
    return [int(m.header.frame_id) for m in msgs]


def command_numbers(bag_dir: Path) -> list[int]:
    """Numbers of the command messages in a bag, from their log times, read by the mcap library."""
    from mcap.reader import make_reader

    out = []
    for f in sorted(bag_dir.glob("*.mcap")):
        with open(f, "rb") as fh:
            for _, _channel, message in make_reader(fh).iter_messages(topics=[COMMAND]):
                out.append((message.log_time - T0) // 1_000_000)
    return out


def test_every_cut_point_in_the_last_30kb(bag, tmp_path):
    data = (bag / "run_0.mcap").read_bytes()
    data_whole = summary_start(data)  # a cut at or after this loses no message
    assert len(data) - TAIL < data_whole < len(data)
    outcomes = {"read": 0, "refused": 0}
    for k, cut in enumerate(range(len(data) - TAIL, len(data), STEP)):
        d = cut_copy(bag, tmp_path / f"cut{k}", cut)
        # the reader and ckcm-analyze's loader: everything, or one BagError naming the file
        try:
            n = sum(1 for _ in BagReader(d).messages())
            arms, info = load_bag(d, progress=False)
            assert n == info["analysed_messages"] == N + N // 100
            assert cut >= data_whole, cut  # a cut inside the data section is never silent
            outcomes["read"] += 1
        except BagError as exc:
            assert "run_0.mcap" in str(exc) and "\n" not in str(exc)
            assert cut < data_whole, (cut, exc)
            outcomes["refused"] += 1
        # reindex in place (the bag has its metadata.yaml): an unbroken prefix, read back by the
        # mcap library; everything when the data section was whole
        md = reindex(d)
        ids = command_numbers(d)
        assert ids == list(range(len(ids))), cut
        assert len(ids) == N or cut < data_whole
        assert len(ids) > N - 200, (cut, len(ids))  # at most the last 16 KiB chunks are lost
        assert BagReader(d).message_count() == md.message_count >= len(ids)
        shutil.rmtree(d)
    assert outcomes["read"] > 0 and outcomes["refused"] > 0, outcomes


def _cuts(bag: Path) -> dict[str, int]:
    """One cut point in each region of the file's end."""
    data = (bag / "run_0.mcap").read_bytes()
    s = summary_start(data)
    return {
        "last chunk": s - 9000,
        "message index": s - 40,
        "summary": (s + len(data)) // 2,
        "footer": len(data) - 20,
    }


def test_clis_on_cut_bags_say_one_line(bag, tmp_path, ros_env):
    for region, cut in _cuts(bag).items():
        d = cut_copy(bag, tmp_path / region.replace(" ", "_"), cut)
        analyze = [
            "-m",
            "ckcm_ros.tools.analysis",
            str(d),
            "--no-plots",
            "--out",
            str(tmp_path / "a"),
        ]
        for args in (
            analyze,
            ["-m", "ckcm_ros.bag.player", str(d), "--rate", "20"],
            ["-m", "ckcm_ros.bag.recorder", "--reindex", str(d)],
        ):
            r = run_cli(args, env=ros_env, timeout=90)
            assert "Traceback" not in r.stderr, (region, args, r.stderr)
            errors = [line for line in r.stderr.splitlines() if "error" in line]
            assert r.returncode == 0 or (
                r.returncode == 2 and len(errors) == 1 and "run_0.mcap" in errors[0]
            ), (region, args, r.stderr)
        # after --reindex every tool reads the bag; the content is the original's, decoded
        # elsewhere
        r = run_cli(["-m", "ckcm_ros.bag.player", str(d), "--rate", "20"], env=ros_env)
        assert r.returncode == 0, r.stderr
        ids = frame_ids(read_with_mcap(d)[COMMAND])
        assert ids == list(range(len(ids))) and len(ids) > N - 200, region


def test_player_ends_on_a_bag_cut_inside_its_data(bag, tmp_path, ros_env):
    """The reader thread meets the cut at once.

    The player publishes what came before and then stops with one line (it used to wait forever for
    the next message).
    """
    d = cut_copy(bag, tmp_path / "cut", _cuts(bag)["message index"])
    p = start(["-m", "ckcm_ros.bag.player", str(d), "--rate", "4"], ros_env)
    try:
        p.wait(timeout=60)
    finally:
        out, err = stop(p, signal.SIGKILL)
    assert p.returncode == 2, err
    assert "truncated" in err and "Traceback" not in err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_player_stops_on_a_signal_while_playing_a_cut_bag(bag, tmp_path, ros_env, ros_domain, sig):
    from sensor_msgs.msg import JointState

    from .test_player import Listener

    d = cut_copy(bag, tmp_path / "cut", _cuts(bag)["message index"])
    from diagnostic_msgs.msg import DiagnosticStatus

    lst = Listener(ros_domain, {COMMAND: (JointState, False), STATUS: (DiagnosticStatus, True)})
    p = start(
        ["-m", "ckcm_ros.bag.player", str(d), "--rate", "0.02", "--wait-for-subscribers", "1"],
        ros_env,
    )
    try:
        lst.wait(COMMAND, 1, timeout=60)
        assert lst.got[COMMAND], "the player never published"
        t = time.monotonic()
        out, err = stop(p, sig, timeout=10)
        took = time.monotonic() - t
    finally:
        stop(p, signal.SIGKILL)
        lst.close()
    assert p.returncode == 0, err
    assert took < 2.0, took
