"""Shared helpers of the bag tests: independent readers and child processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

PY = sys.executable
QOS_RELIABLE = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": {"sec": 0, "nsec": 0},
    "lifespan": {"sec": 0, "nsec": 0},
    "liveliness": "automatic",
    "liveliness_lease_duration": {"sec": 0, "nsec": 0},
    "avoid_ros_namespace_conventions": False,
}


def read_with_mcap(bag: Path) -> dict[str, list]:
    """Topic -> decoded messages.

    Read with the mcap library and mcap-ros2-support's decoder only.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    for f in sorted(Path(bag).glob("*.mcap")):
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == "ros2"
            for schema, channel, _message, decoded in reader.iter_decoded_messages(
                log_time_order=True
            ):
                assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
                out.setdefault(channel.topic, []).append(decoded)
    return out


def read_with_rosbags(bag: Path) -> tuple[dict[str, list], dict]:
    """Topic -> decoded messages and topic -> connection, read with rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list] = {}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out, conns


def start(args: list[str], env: dict, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [PY, *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        **kw,
    )


def stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout: float = 20.0) -> tuple[str, str]:
    """Signal a child (SIGINT by default), wait and return (stdout, stderr).

    SIGKILL if it hangs.
    """
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return proc.communicate()


def loadgen_result(stdout: str) -> dict:
    return json.loads(stdout.strip().splitlines()[-1])


def run_cli(
    args: list[str], env: dict | None = None, timeout: float = 60.0
) -> subprocess.CompletedProcess:
    return subprocess.run([PY, *args], env=env, capture_output=True, text=True, timeout=timeout)
