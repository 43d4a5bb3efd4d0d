"""The feed: a bag written by a writer process from what its feeding process hands it.

Read back with the third-party ``mcap`` reader. The writer survives a Ctrl-C and the death of the
feeding process; a feed whose writer is gone counts what it cannot deliver and never blocks.
"""

import signal
import subprocess
import sys
import textwrap
import time

import pytest
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from ckcm_ros.bag import feed as feed_module
from ckcm_ros.bag.feed import DROPS_KEY, Feed
from ckcm_ros.bag.metadata import BagError, BagMetadata

from .bag_helpers import QOS_RELIABLE, read_with_mcap

#: every test here starts the writer process
pytestmark = pytest.mark.process

T0 = 1_700_000_000_000_000_000


def _raw(bag):
    """(topic, log_time, publish_time) of every message, in file order."""
    out = []
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            for _, channel, message in make_reader(fh).iter_messages(log_time_order=False):
                out.append((channel.topic, message.log_time, message.publish_time))
    return out


def _strings(n, size=10):
    return [serialize_message(String(data=f"{k:06d}" + "x" * size)) for k in range(n)]


def test_messages_topics_and_times_reach_the_bag(tmp_path):
    bag = tmp_path / "bag"
    feed = Feed(bag)
    a = feed.add_topic("/a", "std_msgs/msg/String", QOS_RELIABLE)
    b = feed.add_topic("/b", "std_msgs/msg/String", QOS_RELIABLE)
    for k, data in enumerate(_strings(300)):
        feed.add(a if k % 3 else b, data, T0 + k * 1000)
        if k % 7 == 0:
            feed.flush()
    assert feed.close() == 0
    msgs = read_with_mcap(bag)
    assert [m.data[:6] for m in msgs["/a"]] == [f"{k:06d}" for k in range(300) if k % 3]
    assert [m.data[:6] for m in msgs["/b"]] == [f"{k:06d}" for k in range(0, 300, 3)]
    times = _raw(bag)
    assert sorted(t[1] for t in times) == [T0 + k * 1000 for k in range(300)]
    assert all(log == pub for _, log, pub in times)  # taken at the publish
    meta = BagMetadata.read(bag)
    assert meta.message_count == 300
    assert {t.name: t.offered_qos_profiles[0]["reliability"] for t in meta.topics} == {
        "/a": "reliable",
        "/b": "reliable",
    }
    assert meta.custom_data[DROPS_KEY] == "0"


def test_send_writes_in_batches_of_bytes_or_of_time(tmp_path, monkeypatch):
    bag = tmp_path / "bag"
    feed = Feed(bag)
    t = feed.add_topic("/a", "std_msgs/msg/String", QOS_RELIABLE)
    data = _strings(1, size=1000)[0]
    monkeypatch.setattr(feed_module, "BATCH_NS", 10**18)  # only the bytes count
    feed.add(t, data, T0)
    feed.send()
    assert feed.held > 0  # one message: held for the batch
    k = 1
    while feed.held + len(data) < feed_module.BATCH_BYTES:
        feed.add(t, data, T0 + k)
        feed.send()
        assert feed.held > 0
        k += 1
    feed.add(t, data, T0 + k)
    feed.send()
    assert feed.held == 0  # a full batch went to the pipe (1 MiB, the writer reading)
    monkeypatch.setattr(feed_module, "BATCH_NS", 0)  # only the time counts
    feed.add(t, data, T0 + k + 1)
    feed.send()
    assert feed.held == 0
    assert feed.close() == 0
    assert len(read_with_mcap(bag)["/a"]) == k + 2


def test_an_existing_directory_is_refused_and_nothing_starts(tmp_path):
    (tmp_path / "bag").mkdir()
    with pytest.raises(BagError, match="already exists"):
        Feed(tmp_path / "bag")


def test_the_writer_ignores_ctrl_c_and_writes_until_the_pipe_closes(tmp_path):
    bag = tmp_path / "bag"
    feed = Feed(bag)
    t = feed.add_topic("/a", "std_msgs/msg/String", QOS_RELIABLE)
    data = _strings(200)
    for k in range(100):
        feed.add(t, data[k], T0 + k)
    feed.flush()
    feed._proc.send_signal(signal.SIGINT)  # a Ctrl-C reaches the whole process group
    feed._proc.send_signal(signal.SIGTERM)
    for k in range(100, 200):
        feed.add(t, data[k], T0 + k)
    feed.flush()
    assert feed.close() == 0
    assert len(read_with_mcap(bag)["/a"]) == 200


def test_a_stalled_writer_never_blocks_the_feed_and_loses_nothing(tmp_path):
    bag = tmp_path / "bag"
    feed = Feed(bag)
    t = feed.add_topic("/a", "std_msgs/msg/String", QOS_RELIABLE)
    data = _strings(4000, size=1000)  # 4 MB: more than the pipe holds
    feed._proc.send_signal(signal.SIGSTOP)
    try:
        for k, d in enumerate(data):
            feed.add(t, d, T0 + k)
            feed.flush()  # would hang here if it waited for the writer
        assert feed.backlog_max > 1 << 20
    finally:
        feed._proc.send_signal(signal.SIGCONT)
    assert feed.close() == 0
    assert [m.data[:6] for m in read_with_mcap(bag)["/a"]] == [f"{k:06d}" for k in range(4000)]


def test_a_gone_writer_is_counted_and_said_not_raised(tmp_path):
    feed = Feed(tmp_path / "bag")
    t = feed.add_topic("/a", "std_msgs/msg/String", QOS_RELIABLE)
    feed._proc.kill()
    feed._proc.wait()
    for k, d in enumerate(_strings(50)):
        feed.add(t, d, T0 + k)
        feed.flush()
    assert feed.error is not None and "recording stopped" in feed.error
    assert feed.lost == 50
    assert feed.close() == -signal.SIGKILL


FEEDER = textwrap.dedent(
    """
    import os, sys
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    from ckcm_ros.bag.feed import Feed
    feed = Feed(sys.argv[1])
    t = feed.add_topic("/a", "std_msgs/msg/String", {})
    for k in range(int(sys.argv[2])):
        feed.add(t, serialize_message(String(data=str(k))), 1_000_000_000 + k)
    feed.flush()
    print(feed._proc.pid, flush=True)
    os.kill(os.getpid(), 9)
    """
)


def test_the_bag_is_closed_when_the_feeding_process_dies(tmp_path):
    bag = tmp_path / "bag"
    proc = subprocess.run(
        [sys.executable, "-c", FEEDER, str(bag), "500"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    writer = int(proc.stdout.split()[0])
    deadline = time.monotonic() + 60
    while _alive(writer) and time.monotonic() < deadline:
        time.sleep(0.05)
    meta = BagMetadata.read(bag)
    assert meta.message_count == 500
    assert DROPS_KEY not in meta.custom_data  # no clean close: the losses are not known
    assert [m.data for m in read_with_mcap(bag)["/a"]] == [str(k) for k in range(500)]


def _alive(pid: int) -> bool:
    """Running (not gone, not a zombie that nobody reaps)."""
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")
