"""Benchmarks of the bag tools: recording loss, offline write throughput, player timing.

    python bench/bench_bag.py          # full: 6 topics x 1 kHz for 60 s, 1e6 writes, 20 s playback
    python bench/bench_bag.py --quick  # a few seconds each, for development

* loss: a recorder process records six topics published at 1 kHz each by ``--procs`` loadgen
  processes (:mod:`ckcm_ros.bag.loadgen`); recorded == published per topic, and every sequence
  number is present once, checked by reading the bag back.
* write: ``BagWriter.write`` of small messages (a 64-byte CDR payload) offline, messages per
  second.
* timing: a bag of six topics at 1 kHz (random phase per topic) is played by the player (with and
  without ``--realtime``) while the recorder records what arrives; the timing error of message i is
  its publish time (the DDS source timestamp the recorder stores) minus its scheduled time,
  relative to the median offset: p50/p99/max over all messages; the same for the recorder's receive
  time.

Runs on the ROS_DOMAIN_ID of the environment with loopback discovery; prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ckcm_ros.bag.mcap_writer import BagWriter
from ckcm_ros.bag.metadata import BagMetadata
from ckcm_ros.bag.reader import BagReader
from ckcm_ros.tools.procs import confine_to_loopback, wait_for_line

PY = sys.executable
T0 = 1_700_000_000_000_000_000


def _env() -> dict:
    env = confine_to_loopback(dict(os.environ))
    env.setdefault("ROS_DOMAIN_ID", "66")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _start(args: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [PY, *args],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        **kw,
    )


def _stop(proc: subprocess.Popen, timeout: float = 60.0) -> tuple[str, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return proc.communicate()


def _sequences(bag: Path) -> dict[str, list[int]]:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    seqs: dict[str, list[int]] = {}
    for m in BagReader(bag).messages():
        seqs.setdefault(m.topic, []).append(
            int(deserialize_message(m.data, JointState).header.frame_id)
        )
    return seqs


def bench_loss(
    work: Path,
    seconds: float,
    procs: int,
    topics: int = 6,
    rate: float = 1000.0,
    depth: int = 1000,
) -> dict:
    """The loss figure: loadgen processes publish, a recorder records, the bag is read back."""
    bag = work / "loss"
    rec = _start(["-m", "ckcm_ros.bag.recorder", "-o", str(bag), "-e", "^/bench/"])
    wait_for_line(rec, "recording to")
    names = [f"/bench/t{i}" for i in range(topics)]
    groups = [names[k::procs] for k in range(procs)]
    pubs = [
        _start(
            [
                "-m",
                "ckcm_ros.bag.loadgen",
                "--topics",
                *g,
                "--rate",
                str(rate),
                "--duration",
                str(seconds),
                "--wait-timeout",
                "60",
                "--depth",
                str(depth),
            ]
        )
        for g in groups
    ]
    published, late = {}, []
    for p in pubs:
        out, err = p.communicate(timeout=seconds + 120)
        res = json.loads(out.strip().splitlines()[-1])
        if "error" in res:
            raise RuntimeError(res["error"])
        published.update(res["published"])
        late.append(res["late_fraction"])
    time.sleep(1.0)
    out, err = _stop(rec)
    md = BagMetadata.read(bag)
    recorded = {t.name: t.message_count for t in md.topics}
    seqs = _sequences(bag)
    complete = all(sorted(seqs.get(t, [])) == list(range(n)) for t, n in published.items())
    return {
        "topics": topics,
        "rate_hz": rate,
        "seconds": seconds,
        "publisher_processes": procs,
        "published": published,
        "recorded": recorded,
        "equal": recorded == published and complete,
        "drops_reported": md.custom_data.get("ckcm_ros.recorder.drops"),
        "publisher_depth": depth,
        "publisher_late_fraction": float(np.mean(late)),
    }


def bench_write(work: Path, n: int, compression: str = "none", repeats: int = 5) -> dict:
    """Median and best of ``repeats`` runs.

    The machine is shared: the median is the honest figure.
    """
    payload = bytes(64)
    rates, size = [], 0
    for r in range(repeats):
        bag = work / f"write_{compression}_{r}"
        w = BagWriter(bag, compression=compression)
        ids = [w.add_topic(f"/w/t{i}", "std_msgs/msg/Float64MultiArray") for i in range(6)]
        t = time.perf_counter()
        for i in range(n):
            w.write(ids[i % 6], payload, T0 + i * 1000, T0 + i * 1000)
        w.close()
        rates.append(n / (time.perf_counter() - t))
        size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
        shutil.rmtree(bag)
    return {
        "messages": n,
        "repeats": repeats,
        "msg_per_s": float(np.median(rates)),
        "best_msg_per_s": max(rates),
        "compression": compression,
        "bytes": size,
    }


def _timing_bag(path: Path, seconds: float, topics: int = 6, rate: float = 1000.0) -> None:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    rng = np.random.default_rng(0)
    msg = JointState(
        name=[f"act{i}" for i in range(1, 7)],
        position=[0.0] * 6,
        velocity=[0.0] * 6,
        effort=[0.0] * 6,
    )
    period = int(1e9 / rate)
    phases = rng.integers(0, period, topics)
    events = sorted(
        (int(T0 + i * period + phases[k]), k, i)
        for k in range(topics)
        for i in range(int(seconds * rate))
    )
    with BagWriter(path) as w:
        ids = [w.add_topic(f"/play/t{k}", "sensor_msgs/msg/JointState") for k in range(topics)]
        for t, k, i in events:
            msg.header.frame_id = str(i)
            w.write(ids[k], serialize_message(msg), t)


def bench_timing(work: Path, seconds: float, realtime: bool) -> dict:
    """The timing figure: the player replays 1 kHz topics to a recorder; errors in ms."""
    src = work / "timing_src"
    if not src.exists():
        _timing_bag(src, seconds)
    dst = work / f"timing_rx_{int(realtime)}"
    # the measuring recorder gets the player's scheduling too, or a SCHED_FIFO player starves it
    rec = _start(
        [
            "-m",
            "ckcm_ros.bag.recorder",
            "-o",
            str(dst),
            "-e",
            "^/play/",
            *(["--realtime"] if realtime else []),
        ]
    )
    wait_for_line(rec, "recording to")
    play = subprocess.run(
        [
            PY,
            "-m",
            "ckcm_ros.bag.player",
            str(src),
            "--wait-for-subscribers",
            "1",
            *(["--realtime"] if realtime else []),
        ],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=seconds + 120,
    )
    time.sleep(1.0)
    _stop(rec)
    sched: dict[tuple[str, int], int] = {}
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    for m in BagReader(src).messages():
        sched[(m.topic, int(deserialize_message(m.data, JointState).header.frame_id))] = m.log_time
    pairs = []
    for m in BagReader(dst).messages():
        key = (m.topic, int(deserialize_message(m.data, JointState).header.frame_id))
        pairs.append((sched[key], m.publish_time, m.log_time))
    s, pub, rx = np.array(pairs, dtype=np.int64).T
    md = BagMetadata.read(dst)
    out = {
        "realtime": realtime,
        "messages_scheduled": len(sched),
        "messages_received": len(pairs),
        "recorder_drops_reported": md.custom_data.get("ckcm_ros.recorder.drops"),
        "player_report": play.stdout.strip().splitlines()[-1:],
    }
    for name, t in (("publish", pub), ("receive", rx)):
        err = (t - s).astype(float)
        a = np.abs(err - np.median(err)) / 1e6
        out[name] = {
            "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()),
        }
    return out


def main() -> int:
    """Run the chosen benchmarks and print the markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a few seconds per figure")
    ap.add_argument(
        "--only",
        choices=["loss", "write", "timing"],
        nargs="+",
        default=["loss", "write", "timing"],
    )
    ap.add_argument(
        "--procs", type=int, default=2, help="publisher processes of the loss benchmark"
    )
    ap.add_argument(
        "--depth", type=int, default=1000, help="publisher history depth of the loss benchmark"
    )
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = ap.parse_args()
    loss_s, writes, play_s = (5.0, 100_000, 3.0) if args.quick else (60.0, 300_000, 20.0)
    work = Path(tempfile.mkdtemp(prefix="bench_bag_"))
    res: dict = {}
    try:
        if "write" in args.only:
            res["write"] = [bench_write(work, writes, c) for c in ("none", "lz4")]
        if "loss" in args.only:
            res["loss"] = bench_loss(work, loss_s, args.procs, depth=args.depth)
        if "timing" in args.only:
            res["timing"] = [bench_timing(work, play_s, rt) for rt in (True, False)]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("| figure | value | target |\n|---|---|---|")
    for w in res.get("write", []):
        print(
            f"| offline write, 64-byte messages, compression {w['compression']} | median "
            f"{w['msg_per_s']:,.0f} msg/s, best {w['best_msg_per_s']:,.0f} "
            f"({w['repeats']} x {w['messages']:,} messages) | >= 100,000 msg/s |"
        )
    if "loss" in res:
        L = res["loss"]
        tot_p, tot_r = sum(L["published"].values()), sum(L["recorded"].values())
        print(
            f"| loss: {L['topics']} topics x {L['rate_hz']:.0f} Hz x {L['seconds']:.0f} s, "
            f"{L['publisher_processes']} publisher processes "
            f"(reliable, keep-last {L['publisher_depth']}, "
            f"{L['publisher_late_fraction']:.0%} of their ticks late) "
            f"| recorded {tot_r:,} of {tot_p:,} published, "
            f"per topic equal and complete: {L['equal']} "
            f"(drops reported: {L['drops_reported']}) | no loss |"
        )
    for T in res.get("timing", []):
        mode = "player --realtime (SCHED_FIFO)" if T["realtime"] else "player, normal scheduling"
        for name, what in (
            ("publish", "publish time (DDS source timestamp)"),
            ("receive", "receive time at the recorder"),
        ):
            e = T[name]
            print(
                f"| timing error, {mode}, {what}; 6 topics x 1 kHz, {T['messages_received']:,} of "
                f"{T['messages_scheduled']:,} received "
                f"| p50 {e['p50_ms']:.3f} ms, p99 {e['p99_ms']:.3f} ms, "
                f"max {e['max_ms']:.3f} ms | p99 <= 1 ms |"
            )
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
