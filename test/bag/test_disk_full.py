"""A disk that fills up under the recorder.

Two honest simulations (a real full file system needs root): ``os.write`` of the writer failing
with ENOSPC once a byte budget is used (after writing what still fits, as the kernel does), and the
recorder process under RLIMIT_FSIZE, where the kernel itself refuses the write with EFBIG.
"""

from __future__ import annotations

import errno
import os
import resource
import signal

import pytest
from rclpy.serialization import serialize_message

from ckcm_ros.bag import mcap_writer
from ckcm_ros.bag.mcap_writer import BagWriteError, BagWriter
from ckcm_ros.bag.metadata import BagMetadata
from ckcm_ros.bag.reader import BagReader, reindex
from ckcm_ros.tools.procs import wait_for_line

from .bag_helpers import QOS_RELIABLE, read_with_mcap, run_cli, start, stop

T0 = 1_700_000_000_000_000_000


def _state(i: int):
    from sensor_msgs.msg import JointState

    m = JointState(name=[f"act{k}" for k in range(1, 7)], position=[float(i)] * 6)
    m.header.frame_id = str(i)
    return m


def full_disk_after(monkeypatch, budget: int) -> None:
    """``os.write`` in the writer on a disk with room for ``budget`` bytes of the file.

    A write that does not fit writes what fits, the next one fails with ENOSPC (space freed by
    truncating the file is free again, as on a real file system).
    """
    real = os.write

    def write(fd, data):
        room = budget - os.fstat(fd).st_size
        if room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, bytes(data[:room]))

    monkeypatch.setattr(mcap_writer.os, "write", write)


@pytest.mark.parametrize("budget", [60_000, 200_000])
def test_writer_stops_loudly_and_keeps_a_readable_bag(tmp_path, monkeypatch, budget):
    bag = tmp_path / "bag"
    w = BagWriter(bag, chunk_size=8 * 1024)
    t = w.add_topic("/a", "sensor_msgs/msg/JointState", [QOS_RELIABLE])
    full_disk_after(monkeypatch, budget)
    written = 0
    with pytest.raises(BagWriteError, match="No space left on device") as err:
        for i in range(100_000):
            w.write(t, serialize_message(_state(i)), T0 + i)
            written += 1
    assert "bag_0.mcap" in str(err.value)
    with pytest.raises(BagWriteError):  # nothing more goes in after the failure
        w.write(t, serialize_message(_state(0)), T0)
    md = w.close()
    assert os.path.getsize(bag / "bag_0.mcap") <= budget
    # metadata.yaml tells what the file really holds, and names the error
    on_disk = BagMetadata.read(bag)
    assert on_disk.message_count == md.message_count > 0
    assert "No space left" in on_disk.custom_data["ckcm_ros.recorder.error"]
    ids = [int(m.header.frame_id) for m in read_with_mcap(bag)["/a"]]  # a reader from elsewhere
    assert ids == list(range(len(ids))) and len(ids) == md.message_count <= written
    assert sum(1 for _ in BagReader(bag).messages()) == len(ids)  # plays as it is
    monkeypatch.undo()  # room again
    assert reindex(bag).message_count == len(ids)  # and reindexes in place
    assert [int(m.header.frame_id) for m in read_with_mcap(bag)["/a"]] == ids


def test_writer_when_not_even_the_footer_fits(tmp_path, monkeypatch):
    """The failed write took the last byte.

    The file ends on its last whole record (no footer); the reader says so in one line and reindex
    recovers it.
    """
    bag = tmp_path / "bag"
    w = BagWriter(bag, chunk_size=8 * 1024)
    t = w.add_topic("/a", "sensor_msgs/msg/JointState", [QOS_RELIABLE])
    for i in range(100):
        w.write(t, serialize_message(_state(i)), T0 + i)
    w.flush()
    full_disk_after(monkeypatch, os.path.getsize(bag / "bag_0.mcap"))  # not one byte more
    with pytest.raises(BagWriteError):
        for i in range(100, 1000):
            w.write(t, serialize_message(_state(i)), T0 + i)
    assert w.close().message_count == 100
    monkeypatch.undo()
    with pytest.raises(Exception, match="truncated.*--reindex"):
        list(BagReader(bag).messages())
    assert reindex(bag).message_count == 100


def _limit_file_size(limit: int):
    def apply() -> None:  # pragma: no cover - runs in the child
        os.setsid()
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of being killed
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_recorder_process_over_its_file_size_limit(tmp_path, ros_env):
    """The recorder's writes fail (EFBIG) while a publisher goes on.

    It stops by itself with one error line and exit code 1, the bag is readable and has its
    metadata.yaml, and --reindex works.
    """
    import subprocess
    import sys

    bag = tmp_path / "big"
    limit = 1_500_000
    rec = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ckcm_ros.bag.recorder",
            "-o",
            str(bag),
            "/full/a",
            "--chunk-size",
            "65536",
        ],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_limit_file_size(limit),
    )
    pub = None
    try:
        wait_for_line(rec, "recording to")
        pub = start(
            [
                "-m",
                "ckcm_ros.bag.loadgen",
                "--topics",
                "/full/a",
                "--rate",
                "2000",
                "--duration",
                "60",
            ],
            ros_env,
        )
        rec.wait(timeout=60)  # it stops by itself, no signal needed
    finally:
        out, err = stop(rec, signal.SIGKILL)
        if pub is not None:
            stop(pub)
    assert rec.returncode == 1, err
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and "File too large" in errors[0] and "big_0.mcap" in errors[0], err
    md = BagMetadata.read(bag)
    ids = [int(m.header.frame_id) for m in read_with_mcap(bag)["/full/a"]]
    assert len(ids) == md.message_count > 1000 and ids == list(range(ids[0], ids[0] + len(ids)))
    r = run_cli(["-m", "ckcm_ros.bag.recorder", "--reindex", str(bag)], env=ros_env)
    assert r.returncode == 0, r.stderr
    assert BagMetadata.read(bag).message_count == len(ids)
