"""Real-time loop judged from outside the nodes: a recorded bag, read by a third-party MCAP reader.

    # one arm, four topics, ellipse + 5 s teleop
    python bench/bench_realtime.py --quick
    # one arm, full (60 s teleop)
    python bench/bench_realtime.py --arms left --json out/rt.json
    # both arms, every topic recorded, losses
    python bench/bench_realtime.py --arms left right --record all
    # the transport floor of the three processes (no model), in teleop and in hold
    python bench/bench_realtime.py --arm-cmd floor --task teleop --seconds 10
    python bench/bench_realtime.py --arm-cmd floor --task hold --seconds 10
    # only the analysis of an existing bag
    python bench/bench_realtime.py --analyze BAG_DIR [--windows FILE]

What runs: per arm the three nodes as separate processes, started as ``ros2 run`` starts them
(:mod:`ckcm_ros.tools.procs`; ``--arm-cmd composed``: one ``ckcm_arm`` process per arm with the
same ``--ros-args``; ``--arm-cmd floor``: the three processes' stand-ins of bench/floor_nodes.py,
their topics, QoS, take loop and CDR wires without any computing, the deployment's floor),
free-running (``actuator_sim_node`` ``lockstep:=false``, everything else from
config/*.yaml), plus one ``ckcm_recorder`` process recording the four loop topics of every arm
(``--record four``: ``actuator/state``, ``actuator/command``, ``setpoint``, ``platform/pose``) or
every topic (``--record all``: ``ckcm_recorder -a``). With ``--in-arm`` (composed arms only) each
arm records its own topics in-process instead (``ckcm_arm -o <bag>/<arm>``, with ``--record four``
only the loop topics) and ``ckcm_recorder`` records, with ``--record all``, the topics of the other
processes (``<bag>/others``: every topic except those the arms publish); the analysis reads the
bags together. This process only drives the tasks through
the nodes' standard interfaces (parameter services, ``~/run_ellipse``, ``~/status`` events) and, in
teleop, publishes ``master/pose`` at 1 kHz on a wall-clock schedule (stamped with the newest
simulated time of the arm's ``/clock``, made unique, as bench_loop.py does; the clock is taken by
:class:`~ckcm_ros.tools.client.LatestClock` in the publishing thread, as ``ckcm_demo`` takes it,
so that this stand-in for the master arm, which shares the two cores, costs no executor turn per
step).
Every child runs with the loopback Fast DDS profile (docs/networking.md) on its own domain
(``BENCH_RT_DOMAIN``, default 91).
Everything is stopped with SIGINT (the nodes first, then the recorder, which drains what DDS
holds).

What is judged, from the bag alone (``publish_time`` of each MCAP message = the DDS source
timestamp written by the publishing process; ``header.stamp`` = simulated time of the step), per
arm and per task window (wall-clock interval recorded by this process: ellipse = trigger .. the
last ``reached`` event; teleop = the ``--seconds`` after a 1.5 s warm-up):

* steps per wall second: distinct ``actuator/state`` stamps whose first publication falls in the
  window, divided by its length (also the slowest full second);
* state behind its wall schedule: each state's first publication minus its stamp (simulated time
  runs at 1 x), less the smallest such offset of the window, p50 / p99 / max: the stalls that
  delayed steps, added up (a step skipped after a stall moves all later ones); reported;
* own-command fraction: share of those steps for which some ``actuator/command`` carries the same
  stamp;
* latency state -> command: publish_time of the first command stamped t_k minus publish_time of the
  first state stamped t_k (both written on the same machine clock), p50 / p99 / max over the steps
  that got a command;
* tracking: |p_setpoint - p_pose| at equal header stamps (setpoint for t_k against the pose
  measured at t_k), RMS and peak, for the steps of the window;
* commanded jumps: the commanded lengths' steps from one command stamp to the next against
  ``ckcm.v_max`` over the stamps' interval (``analysis.metrics.length_steps``: a step beyond
  1.05 x v_max is a jump), peak ratio and count;
* losses: topics that are published once per step (``actuator/state``, ``platform/pose``,
  ``clock``) must show consecutive stamps (multiples of dt) from their first to their last recorded
  message: every missing multiple is a message published and not recorded; plus the recorder's own
  report (``metadata.yaml`` custom_data ``ckcm_ros.recorder.drops``) and the per-topic count of the
  MCAP files against ``metadata.yaml``.
* CPU per step: utime + stime of every child (``/proc/<pid>/stat``) at the start and end of each
  task window, divided by that arm's steps in the window (the recorder and this process: by all
  arms' steps).

The reader is the ``mcap`` package with ``mcap_ros2`` decoding; ckcm_ros.bag is not used to read.
Run against another checkout (e.g. a ``git worktree`` of HEAD) with ``cd <tree> &&
PYTHONPATH=<tree> <venv>/bin/python bench/bench_realtime.py --python-m``: the nodes then start as
``python -m ckcm_ros.nodes.<node>`` instead of the console scripts (which import the editable
install). Run it from the tree's directory: an interpreter puts the current directory first on
sys.path, so started from another checkout it imports that checkout's ckcm_ros.
``BENCH_RT_PYTHON_M=1`` is the same as ``--python-m``; the report says where ckcm_ros came from.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ckcm_ros.ros.vocabulary import Event, Mode
from ckcm_ros.tools.analysis.metrics import length_steps

DOMAIN = int(os.environ.get("BENCH_RT_DOMAIN", "91"))

#: The loop topics of one arm (relative to its namespace).
LOOP_TOPICS = ("actuator/state", "actuator/command", "setpoint", "platform/pose")
#: Topics published exactly once per simulation step (gaps in their stamps are losses).
EVERY_STEP = ("actuator/state", "platform/pose", "clock")
#: The stand-ins of ``--arm-cmd floor``.
FLOOR = Path(__file__).resolve().parent / "floor_nodes.py"
#: Module of each console script, for --python-m.
NODE_MODULES = {
    "actuator_sim_node": "ckcm_ros.nodes.actuator_sim",
    "inverse_dynamics_node": "ckcm_ros.nodes.inverse_dynamics",
    "kinematics_node": "ckcm_ros.nodes.kinematics",
    "recorder": "ckcm_ros.bag.recorder",
    "ckcm_arm": os.environ.get("BENCH_RT_ARM_MODULE", "ckcm_ros.nodes.arm"),
}

TARGETS = {
    "steps_per_s": 990.0,
    "own_command_fraction": 0.995,
    "latency_p99_ms": 1.0,
    "tracking_rms_um": 10.0,
    "lost": 0,
}


# ================================================================================= analysis (pure)
def _pct(x) -> dict:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {"n": 0}
    return {
        "n": int(x.size),
        "min": float(x.min()),
        "p50": float(np.percentile(x, 50)),
        "p99": float(np.percentile(x, 99)),
        "max": float(x.max()),
        "mean": float(x.mean()),
    }


def _stamp_ns(msg) -> int:
    st = msg.header.stamp if hasattr(msg, "header") else msg.clock
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


class _Series:
    """One topic in file order.

    Header stamps, publish times, for poses positions and quaternions, for commands the lengths.
    """

    def __init__(self) -> None:
        self.stamp: list[int] = []
        self.pub: list[int] = []
        self.log: list[int] = []
        self.xyz: list[tuple] = []
        self.quat: list[tuple] = []
        self.lengths: list[tuple] = []

    def arrays(self) -> dict:
        return {
            "stamp": np.asarray(self.stamp, dtype=np.int64),
            "pub": np.asarray(self.pub, dtype=np.int64),
            "log": np.asarray(self.log, dtype=np.int64),
            "xyz": np.asarray(self.xyz, dtype=float).reshape(-1, 3),
            "quat": np.asarray(self.quat, dtype=float).reshape(-1, 4),
            "lengths": np.asarray(self.lengths, dtype=float) if self.lengths else np.zeros((0, 6)),
        }


def _first_by_stamp(s: dict) -> dict:
    """Per distinct stamp, the first publication (smallest publish_time) and its payload."""
    if s["stamp"].size == 0:
        return {
            "stamp": s["stamp"],
            "pub": s["pub"],
            "xyz": s["xyz"],
            "quat": s["quat"],
            "lengths": s["lengths"],
            "repeats": 0,
        }
    order = np.lexsort((s["pub"], s["stamp"]))
    st = s["stamp"][order]
    keep = np.ones(st.size, dtype=bool)
    keep[1:] = st[1:] != st[:-1]
    idx = order[keep]
    out = {"stamp": s["stamp"][idx], "pub": s["pub"][idx], "repeats": int(st.size - idx.size)}
    out["xyz"] = s["xyz"][idx] if len(s["xyz"]) == len(s["stamp"]) else np.zeros((0, 3))
    out["quat"] = s["quat"][idx] if len(s["quat"]) == len(s["stamp"]) else np.zeros((0, 4))
    out["lengths"] = (
        s["lengths"][idx] if len(s["lengths"]) == len(s["stamp"]) else np.zeros((0, 6))
    )
    return out


def read_bag(
    bag_dirs: Sequence[Path], decode_topics: Iterable[str] | None = None
) -> tuple[dict, dict, dict]:
    """Read every .mcap file of the bags ``bag_dirs`` with the ``mcap`` reader (``mcap_ros2``).

    Returns (series per decoded topic as arrays, message count per topic, publish times per topic).
    Decoded: ``decode_topics`` if given, else every topic ending in one of LOOP_TOPICS or
    ``/clock``.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    files = [f for b in bag_dirs for f in _bag_files(Path(b))]
    wanted = set(decode_topics) if decode_topics is not None else None

    def decode_it(topic: str) -> bool:
        if wanted is not None:
            return topic in wanted
        return (
            topic.endswith("/clock")
            or topic == "/clock"
            or any(topic.endswith("/" + t) for t in LOOP_TOPICS)
        )

    factory = DecoderFactory()
    series: dict[str, _Series] = {}
    counts: dict[str, int] = {}
    pubs: dict[str, list[int]] = {}
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            decoders: dict[int, object] = {}
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                topic = channel.topic
                counts[topic] = counts.get(topic, 0) + 1
                pubs.setdefault(topic, []).append(message.publish_time)
                if not decode_it(topic):
                    continue
                dec = decoders.get(channel.id)
                if dec is None:
                    dec = decoders[channel.id] = factory.decoder_for(
                        channel.message_encoding, schema
                    )
                msg = dec(message.data)
                s = series.setdefault(topic, _Series())
                s.stamp.append(_stamp_ns(msg))
                s.pub.append(message.publish_time)
                s.log.append(message.log_time)
                if topic.endswith("/setpoint"):
                    tr = msg.points[0].transforms[0]
                    s.xyz.append((tr.translation.x, tr.translation.y, tr.translation.z))
                    s.quat.append((tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w))
                elif topic.endswith("/platform/pose"):
                    p, q = msg.pose.position, msg.pose.orientation
                    s.xyz.append((p.x, p.y, p.z))
                    s.quat.append((q.x, q.y, q.z, q.w))
                elif topic.endswith("/actuator/command"):
                    s.lengths.append(tuple(msg.position))
    return (
        {k: v.arrays() for k, v in series.items()},
        counts,
        {k: np.asarray(v, dtype=np.int64) for k, v in pubs.items()},
    )


def _bag_files(bag_dir: Path) -> list[Path]:
    md = _metadata(bag_dir)
    names = (md or {}).get("relative_file_paths") or []
    files = [bag_dir / n for n in names if (bag_dir / n).is_file()]
    return files or sorted(bag_dir.glob("*.mcap"))


def _metadata(bag_dir: Path) -> dict | None:
    import yaml

    path = Path(bag_dir) / "metadata.yaml"
    if not path.is_file():
        return None
    return (yaml.safe_load(path.read_text()) or {}).get("rosbag2_bagfile_information")


def _gaps(stamps: np.ndarray, dt: int) -> int:
    """Missing multiples of dt between consecutive distinct stamps."""
    if stamps.size < 2 or dt <= 0:
        return 0
    d = np.diff(np.unique(stamps))
    return int(np.sum(np.maximum(np.rint(d / dt).astype(np.int64) - 1, 0)))


def _quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    an = a / np.linalg.norm(a, axis=1, keepdims=True)
    bn = b / np.linalg.norm(b, axis=1, keepdims=True)
    return 2.0 * np.arccos(np.clip(np.abs(np.einsum("ni,ni->n", an, bn)), 0.0, 1.0))


def _window_figures(ns: str, ser: dict, t0: int, t1: int, dt: int, v_max: float) -> dict:
    """The loop figures of arm ``ns`` for the steps first published in [t0, t1] (wall ns)."""
    empty = {
        "stamp": np.zeros(0, np.int64),
        "pub": np.zeros(0, np.int64),
        "xyz": np.zeros((0, 3)),
        "quat": np.zeros((0, 4)),
        "lengths": np.zeros((0, 6)),
        "log": np.zeros(0, np.int64),
    }
    state = _first_by_stamp(ser.get(f"{ns}/actuator/state", empty))
    cmd = _first_by_stamp(ser.get(f"{ns}/actuator/command", empty))
    sp = _first_by_stamp(ser.get(f"{ns}/setpoint", empty))
    pose = _first_by_stamp(ser.get(f"{ns}/platform/pose", empty))
    sel = (state["pub"] >= t0) & (state["pub"] <= t1)
    st, st_pub = state["stamp"][sel], state["pub"][sel]
    seconds = max(1e-9, (t1 - t0) * 1e-9)
    out: dict = {"wall_s": seconds, "steps": int(st.size), "steps_per_s": st.size / seconds}
    # slowest full wall second of the window
    nfull = int(seconds)
    if nfull >= 1:
        bins = np.bincount(((st_pub - t0) // 1_000_000_000).astype(np.int64), minlength=nfull)[
            :nfull
        ]
        out["steps_per_s_min_1s"] = int(bins.min())
        out["steps_per_s_max_1s"] = int(bins.max())
    # each state's publication against the wall schedule of its stamp (at 1 x, the window's
    # earliest as the reference): every period the simulation skips adds to all later steps
    if st.size:
        off = st_pub - st
        out["state_lag_ms"] = _pct((off - off.min()) * 1e-6)
    out["sim_s"] = float((st.max() - st.min()) * 1e-9) if st.size else 0.0
    out["realtime_factor"] = out["sim_s"] / seconds
    # state stamps missing between recorded ones: published and not recorded (the simulation steps
    # by dt), so with losses the recorded figures of the window come from an incomplete bag
    out["skipped_steps"] = _gaps(st, dt)
    out["steps_per_s_incl_missing"] = (st.size + out["skipped_steps"]) / seconds
    out["state_repeats"] = state["repeats"]
    # own command
    has = np.isin(st, cmd["stamp"])
    out["steps_with_own_command"] = int(has.sum())
    out["own_command_fraction"] = float(has.mean()) if st.size else 0.0
    csel = (cmd["pub"] >= t0) & (cmd["pub"] <= t1)
    out["commands"] = int(csel.sum())
    out["commands_without_state"] = int(
        np.count_nonzero(~np.isin(cmd["stamp"][csel], state["stamp"]))
    )
    out["command_repeats"] = cmd["repeats"]
    # commanded jumps: length steps from one command stamp to the next beyond v_max
    if cmd["lengths"].size:
        out["command_step_ratio"], out["command_jumps"] = length_steps(
            cmd["stamp"][csel], cmd["lengths"][csel], v_max
        )
    # latency state(t_k) -> command(t_k), publish_time to publish_time
    ci = np.searchsorted(cmd["stamp"], st[has])
    lat = (cmd["pub"][ci] - st_pub[has]) * 1e-6
    out["latency_ms"] = _pct(lat)
    out["negative_latencies"] = int(np.count_nonzero(lat < 0))
    # command lag in steps: how old the newest command was when each state was published is not in
    # the bag; what is: the share of steps whose command was published after the next state (a step
    # run on a stale one)
    if st.size > 1 and has.any():
        nxt = np.searchsorted(state["stamp"], st[has]) + 1
        ok = nxt < state["stamp"].size
        late = cmd["pub"][ci][ok] > state["pub"][nxt[ok]]
        out["commands_after_next_state"] = int(late.sum())
    # tracking at equal stamps
    common, ia, ib = np.intersect1d(sp["stamp"], pose["stamp"], return_indices=True)
    insel = np.isin(common, st)
    ia, ib = ia[insel], ib[insel]
    out["tracking_pairs"] = int(ia.size)
    if ia.size and sp["xyz"].shape[0] and pose["xyz"].shape[0]:
        pos = np.linalg.norm(sp["xyz"][ia] - pose["xyz"][ib], axis=1)
        ang = _quat_angle(sp["quat"][ia], pose["quat"][ib])
        out["tracking_rms_um"] = float(np.sqrt(np.mean(pos**2)) * 1e6)
        out["tracking_peak_um"] = float(pos.max() * 1e6)
        out["orientation_rms_urad"] = float(np.sqrt(np.mean(ang**2)) * 1e6)
        out["orientation_peak_urad"] = float(ang.max() * 1e6)
    return out


def bags_of(bag_dir: Path) -> list[Path]:
    """The bags of a run: ``bag_dir`` itself, or (``--in-arm``) the bags in it."""
    bag_dir = Path(bag_dir)
    if (bag_dir / "metadata.yaml").is_file() or any(bag_dir.glob("*.mcap")):
        return [bag_dir]
    return sorted(d for d in bag_dir.iterdir() if d.is_dir())


def analyze(bag_dir, windows: Sequence[dict] | None = None) -> dict:
    """The figures of a recorded bag (or of the bags in ``bag_dir``), per arm and task window.

    ``windows``: [{"arm": "/left", "task": "ellipse", "t0_ns": wall, "t1_ns": wall}, ...]
    (publish-time intervals); default: one window "all" per arm over the whole recording. Returns::

        {"bag": ..., "arms": {"/left": {"dt_ns": .., "windows": {"ellipse": {figures}, ...},
                                        "losses": {topic: {...}}}, ...},
         "topics": {topic: {"count": n, "metadata_count": m}},
         "recorder_drops": "0", "lost_total": n}
    """
    from ckcm_ros.model import CkcmParams
    from ckcm_ros.tools.procs import config_dir

    v_max = CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml").v_max
    bags = bags_of(bag_dir)
    ser, counts, pubs = read_bag(bags)
    mds = [_metadata(b) or {} for b in bags]
    md_counts: dict[str, int] = {}
    for md in mds:
        for t in md.get("topics_with_message_count", []):
            name = t["topic_metadata"]["name"]
            md_counts[name] = md_counts.get(name, 0) + int(t["message_count"])
    arms = sorted({t[: -len("/actuator/state")] for t in ser if t.endswith("/actuator/state")})
    res: dict = {"bag": [str(b) for b in bags], "arms": {}, "topics": {}}
    lost_total = 0  # independent of the recorder: stamp gaps + MCAP count vs metadata.yaml
    for ns in arms:
        state = ser[f"{ns}/actuator/state"]
        u = np.unique(state["stamp"])
        dt = int(np.median(np.diff(u))) if u.size > 1 else 0
        arm: dict = {"dt_ns": dt, "windows": {}, "losses": {}}
        wins = [w for w in (windows or []) if w["arm"] in (ns, ns.lstrip("/"))]
        if not wins:
            wins = [
                {
                    "arm": ns,
                    "task": "all",
                    "t0_ns": int(state["pub"].min()),
                    "t1_ns": int(state["pub"].max()),
                }
            ]
        for w in wins:
            arm["windows"][w["task"]] = _window_figures(
                ns, ser, int(w["t0_ns"]), int(w["t1_ns"]), dt, v_max
            )
        for rel in EVERY_STEP:
            topic = f"{ns}/{rel}"
            if topic not in ser:
                continue
            s = ser[topic]["stamp"]
            su = np.unique(s)
            lost = _gaps(su, dt)
            lost_total += lost
            arm["losses"][rel] = {
                "recorded": int(s.size),
                "distinct_stamps": int(su.size),
                "first_stamp_ns": int(su[0]) if su.size else None,
                "last_stamp_ns": int(su[-1]) if su.size else None,
                "missing_stamps": lost,
            }
        # command and force_terms are published together (one pair per computed command); compare
        # counts over the windows, where both subscriptions certainly exist
        ft = pubs.get(f"{ns}/actuator/force_terms")
        if ft is not None and f"{ns}/actuator/command" in pubs:
            cp = pubs[f"{ns}/actuator/command"]
            arm["command_vs_force_terms"] = {
                w["task"]: [
                    int(np.count_nonzero((cp >= w["t0_ns"]) & (cp <= w["t1_ns"]))),
                    int(np.count_nonzero((ft >= w["t0_ns"]) & (ft <= w["t1_ns"]))),
                ]
                for w in wins
            }
        res["arms"][ns] = arm
    for topic, n in sorted(counts.items()):
        res["topics"][topic] = {"count": n, "metadata_count": md_counts.get(topic)}
        if topic in md_counts and md_counts[topic] != n:
            lost_total += abs(md_counts[topic] - n)
    zero_pub = [t for t, p in pubs.items() if p.size and int(p.min()) <= 0]
    res["topics_without_publish_time"] = zero_pub
    # the recorder's own count (sequence gaps / DDS lost events over every topic): reported beside
    # the independent figure, not added to it (both see the same losses)
    drops = [(md.get("custom_data") or {}).get("ckcm_ros.recorder.drops") for md in mds]
    res["recorder_drops"] = None if None in drops else str(sum(int(d) for d in drops))
    res["lost_total"] = lost_total
    return res


# ======================================================================================= processes
def cpu_seconds(pid: int) -> float:
    """Utime + stime of a process so far [s] (Linux /proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def child_pids(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux /proc/<pid>/task/*/children)."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(x) for x in (task / "children").read_text().split()]
    return out


def _exe_path(name: str) -> Path:
    """The console script of node or tool ``name`` (a key of NODE_MODULES)."""
    from ckcm_ros.tools.procs import EXECUTABLES, bin_dir

    return bin_dir() / {**EXECUTABLES, "recorder": "ckcm_recorder"}.get(name, name)


def _exe(name: str, python_m: bool) -> list[str]:
    if python_m:
        return [sys.executable, "-m", NODE_MODULES[name]]
    return [str(_exe_path(name))]


def arm_available(arm_cmd: str, python_m: bool) -> str | None:
    """None if the arm's executable(s) exist, else why not."""
    import importlib.util

    from ckcm_ros.tools.procs import NODES

    if arm_cmd == "floor":
        return None
    names = ["ckcm_arm"] if arm_cmd == "composed" else list(NODES)
    for n in names:
        if python_m:
            try:
                found = importlib.util.find_spec(NODE_MODULES[n]) is not None
            except ModuleNotFoundError:
                found = False
            if not found:
                return f"module {NODE_MODULES[n]} (for {n}) is not importable"
        elif not _exe_path(n).is_file():
            return f"executable {_exe_path(n)} does not exist"
    return None


def start_arm(
    group,
    arm: str,
    params: dict,
    arm_cmd: str = "separate",
    python_m: bool = False,
    options: Sequence[str] = (),
) -> list:
    """Start one arm as ``ros2 run`` would.

    ``separate``: three node processes; ``floor``: their stand-ins (`FLOOR`) with the same
    ``--ros-args``; ``composed``: one ``ckcm_arm`` process
    (``ckcm_ros.tools.procs.composed_spec``: every node's params file, each ``-p`` override given
    to its node only), with ``options`` before its ``--ros-args``.
    """
    from ckcm_ros.tools.procs import ARM_EXECUTABLE, NODES, composed_spec, node_spec

    if arm_cmd in ("separate", "floor"):
        return [
            group.start(
                f"{arm}_{n}",
                (_exe(n, python_m) if arm_cmd == "separate" else [sys.executable, str(FLOOR), n])
                + node_spec(arm, n, params.get(n)).ros_args(),
            )
            for n in NODES
        ]
    spec = composed_spec(arm, params)
    return [
        group.start(
            f"{arm}_{ARM_EXECUTABLE}",
            _exe(ARM_EXECUTABLE, python_m) + list(options) + spec.ros_args(),
        )
    ]


def recorder_command(
    bag: Path, arms: Sequence[str], record: str, python_m: bool, in_arm: bool = False
) -> list[str]:
    """The recorder's command line: every topic, or the loop topics of ``arms``.

    ``in_arm``: every topic except those the arms publish and record themselves (everything in
    their namespaces but ``master/pose``, and ``/diagnostics``).
    """
    from ckcm_ros.tools.procs import rest_of_graph

    cmd = _exe("recorder", python_m) + ["-o", str(bag)]
    if in_arm:
        return cmd + rest_of_graph(arms)
    if record == "all":
        return cmd + ["-a"]
    return cmd + [f"/{a}/{t}" for a in arms for t in LOOP_TOPICS]


def arm_record_options(bag: Path, arm: str, record: str) -> list[str]:
    """``ckcm_arm``'s options to record its own topics (``--in-arm``) into ``<bag>/<arm>``."""
    topics = ["--topics", *LOOP_TOPICS] if record == "four" else []
    return ["-o", str(bag / arm), *topics]


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "load average: {:.2f}, {:.2f}, {:.2f}".format(*os.getloadavg())


class Bench:
    """The run: recorder + arms, the driver probe, task windows with CPU snapshots."""

    def __init__(self, args, bag: Path, logs: Path) -> None:
        from ckcm_ros.tools.procs import ProcessGroup, ros_env

        self.args = args
        self.arms = list(args.arms)
        self.bag = bag
        self.group = ProcessGroup(ros_env(DOMAIN), logs)
        self.windows: list[dict] = []
        self.cpu: list[dict] = []
        self.events: list[str] = []
        self.recorder = None
        self.arm_children: dict[str, list] = {}
        self.probe = None
        #: the per-node parameters of every arm (the configuration a user runs, free-running)
        self.arm_params: dict = {"actuator_sim_node": {"lockstep": False}}

    # -- start / stop ---------------------------------------------------------------------------
    def start(self) -> None:
        """Start the recorder, then the arms; wait until every arm is up and recorded."""
        from ckcm_ros.tools.client import Probe, StatusLog

        in_arm = self.args.in_arm
        if in_arm:
            self.bag.mkdir(parents=True)
        if not in_arm or self.args.record == "all":
            self.recorder = self.group.start(
                "recorder",
                recorder_command(
                    self.bag / "others" if in_arm else self.bag,
                    self.arms,
                    self.args.record,
                    self.args.python_m,
                    in_arm,
                ),
            )
            self._wait_log(self.recorder, "recorder: recording to", 60.0)
        for a in self.arms:
            self.arm_children[a] = start_arm(
                self.group,
                a,
                self.arm_params,
                self.args.arm_cmd,
                self.args.python_m,
                arm_record_options(self.bag, a, self.args.record) if in_arm else (),
            )
        self.probe = Probe(DOMAIN, "bench_realtime")
        self.node = self.probe.node
        self.status = StatusLog(self.node, [f"/{a}/kinematics_node" for a in self.arms])
        for a in self.arms:
            if not self.probe.spin_until(
                lambda a=a: self.status.find(f"/{a}/kinematics_node", Event.INITIALISED), 120.0
            ):
                raise RuntimeError(f"/{a} did not come up: " + self._tails())
        # the loop topics over DDS (a recorder of its own records them with --in-arm)
        topics = [] if in_arm else [f"/{a}/{t}" for a in self.arms for t in LOOP_TOPICS]

        def recorded() -> bool:
            return all(
                any(
                    i.node_name == "recorder" for i in self.node.get_subscriptions_info_by_topic(t)
                )
                for t in topics
            )

        if not self.probe.spin_until(recorded, 60.0):
            raise RuntimeError(
                "the recorder did not subscribe to " + ", ".join(topics) + ": " + self._tails()
            )
        self.probe.spin_for(0.5)

    def _wait_log(self, child, word: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if word in child.log_tail(50):
                return
            if not child.alive:
                break
            time.sleep(0.1)
        raise RuntimeError(f"{child.name}: no {word!r}: {child.log_tail(20)}")

    def _tails(self) -> str:
        return " | ".join(f"{c.name}: {c.log_tail(5)}" for c in self.group.children)

    def stop(self) -> dict:
        """Stop the arms, then the recorder (which drains what DDS holds); returns exit codes."""
        if self.probe is not None:
            self.probe.close()
            self.probe = None
        codes = self.group.stop(
            [c for cs in self.arm_children.values() for c in reversed(cs)], timeout=10.0
        )
        if self.recorder is not None:
            codes.update(self.group.stop([self.recorder], timeout=60.0))
        return codes

    # -- windows --------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """CPU seconds (utime + stime) of this process and of every live child, by name."""
        out = {"bench": cpu_seconds(os.getpid())}
        for c in self.group.children:
            try:
                out[c.name] = cpu_seconds(c.proc.pid)
                for k, pid in enumerate(child_pids(c.proc.pid)):  # ckcm_arm -o: its bag writer
                    out[f"{c.name}_child{k or ''}"] = cpu_seconds(pid)
            except OSError:
                pass
        return out

    def window(self, task: str, t0: int, t1: int, cpu0: dict, cpu1: dict) -> None:
        """Record a task's wall-clock window [ns] for every arm, and its CPU snapshots."""
        for a in self.arms:
            self.windows.append({"arm": f"/{a}", "task": task, "t0_ns": t0, "t1_ns": t1})
        self.cpu.append({"task": task, "t0_ns": t0, "t1_ns": t1, "cpu0": cpu0, "cpu1": cpu1})

    # -- tasks ----------------------------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        """Set every arm's kinematics ``mode``; each must accept it."""
        from ckcm_ros.tools.client import set_parameters

        for a in self.arms:
            ok = set_parameters(self.node, f"/{a}/kinematics_node", {"mode": mode})[0]
            assert ok[0], ok

    def hold(self, seconds: float) -> None:
        """A window of ``seconds`` in mode hold, after a second of braking to rest."""
        self.set_mode(Mode.HOLD)
        self.probe.spin_for(1.0)
        cpu0, t0 = self.snapshot(), time.time_ns()
        self.probe.spin_for(seconds)
        t1, cpu1 = time.time_ns(), self.snapshot()
        self.window("hold", t0, t1, cpu0, cpu1)
        self.events.append(f"hold: {(t1 - t0) * 1e-9:.1f} s wall")

    def ellipse(self, goal: str = "ellipse") -> None:
        """A goal's window: ``~/run_<goal>`` on every arm until each reports it reached.

        ``goal``: ``ellipse`` (the paper's, at ``ellipse_v_max``) or ``excitation``.
        """
        from ckcm_ros.tools.client import trigger

        self.set_mode(Mode.AUTONOMOUS)
        self.probe.spin_for(1.0)  # braking to rest from whatever came before
        since = time.time()
        cpu0, t0 = self.snapshot(), time.time_ns()
        for a in self.arms:
            ok, message = trigger(self.node, f"/{a}/kinematics_node/run_{goal}")
            assert ok, message

        def done():
            return all(
                self.status.find(f"/{a}/kinematics_node", Event.REACHED, since, goal=goal)
                for a in self.arms
            )

        if not self.probe.spin_until(done, 600.0):
            raise RuntimeError(f"{goal} not reached within 600 s: " + self._tails())
        t1, cpu1 = time.time_ns(), self.snapshot()
        self.window(goal, t0, t1, cpu0, cpu1)
        self.events.append(f"{goal}: {(t1 - t0) * 1e-9:.1f} s wall")

    def teleop(self, seconds: float, rate: float = 1000.0) -> None:
        """The teleop window: ``master/pose`` streamed to every arm at ``rate`` for ``seconds``."""
        from geometry_msgs.msg import PoseStamped
        from rclpy.serialization import serialize_message

        from ckcm_ros.model import CkcmModel, CkcmParams
        from ckcm_ros.ros import qos
        from ckcm_ros.ros.convert import pose_stamped_to_msg
        from ckcm_ros.tools.client import LatestClock, set_parameters
        from ckcm_ros.tools.master_sim import master_path
        from ckcm_ros.tools.procs import config_dir

        home = CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml")).home_pose()
        clocks = {a: LatestClock(self.node, f"/{a}/clock") for a in self.arms}
        pubs = {
            a: self.node.create_publisher(PoseStamped, f"/{a}/master/pose", qos.INPUT)
            for a in self.arms
        }
        assert self.probe.spin_until(
            lambda: (
                all(p.get_subscription_count() > 0 for p in pubs.values())
                and all(c.ns() for c in clocks.values())
            ),
            30.0,
        ), "no clock or no master/pose reader"
        n_msgs = int((seconds + 10.0) * rate)
        path = master_path(np.arange(1, n_msgs + 1) / rate, home)
        streams = {
            a: [
                bytearray(serialize_message(pose_stamped_to_msg(0, f"{a}/ckcm_base", phi)))
                for phi in path
            ]
            for a in self.arms
        }
        stop = threading.Event()
        last = {a: 0 for a in self.arms}
        sent = {"n": 0, "late": 0}

        def publisher() -> None:
            start = time.monotonic()
            for k in range(n_msgs):
                if stop.is_set():
                    break
                delay = start + (k + 1) / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -0.005:
                    sent["late"] += 1
                for a in self.arms:
                    t = max(clocks[a].ns() or 0, last[a] + 1)  # unique stamps
                    last[a] = t
                    buf = streams[a][k]
                    struct.pack_into("<iI", buf, 4, t // 1_000_000_000, t % 1_000_000_000)
                    pubs[a].publish(bytes(buf))
                sent["n"] += 1

        # teleop first, then the stream (an operator switches over, then moves the master arm): the
        # mode change must not wait behind a 1 kHz stream in a saturated arm process
        self.set_mode(Mode.TELEOP)
        thread = threading.Thread(target=publisher, daemon=True)
        thread.start()
        self.probe.spin_for(0.3)
        self.probe.spin_for(1.5)  # warm-up: the master path fades in from rest
        n0 = sent["n"]
        cpu0, t0 = self.snapshot(), time.time_ns()
        self.probe.spin_for(seconds)
        t1, cpu1 = time.time_ns(), self.snapshot()
        n1 = sent["n"]
        stop.set()
        thread.join(2.0)
        for a in self.arms:
            try:
                set_parameters(self.node, f"/{a}/kinematics_node", {"mode": Mode.HOLD})
            except TimeoutError as err:  # a saturated arm process: say so, keep the figures
                self.events.append(f"{a}: mode := hold not answered ({err})")
                print(f"bench_realtime: {self.events[-1]}", flush=True)
        self.window("teleop", t0, t1, cpu0, cpu1)
        self.master_stream = {
            "rate_hz": rate,
            "sent_per_arm_in_window": n1 - n0,
            "achieved_hz": (n1 - n0) / ((t1 - t0) * 1e-9),
            "late_ticks_over_5ms": sent["late"],
        }
        self.events.append(
            f"teleop: {(t1 - t0) * 1e-9:.1f} s wall, master "
            f"{self.master_stream['achieved_hz']:.0f} Hz"
        )


def cpu_per_step(cpu: list[dict], res: dict, arms: Sequence[str]) -> dict:
    """CPU us per simulation step per process and task.

    The arm's processes by that arm's steps, the recorder and this process by all arms' steps.
    """
    out: dict = {}
    for c in cpu:
        task = c["task"]
        steps = {
            f"/{a}": res["arms"].get(f"/{a}", {}).get("windows", {}).get(task, {}).get("steps", 0)
            for a in arms
        }
        total = sum(steps.values())
        wall = (c["t1_ns"] - c["t0_ns"]) * 1e-9
        row = {}
        for name in c["cpu1"]:
            if name not in c["cpu0"]:
                continue
            used = c["cpu1"][name] - c["cpu0"][name]
            arm = next((a for a in arms if name.startswith(f"{a}_")), None)
            n = steps.get(f"/{arm}", 0) if arm else total
            row[name] = {
                "cpu_s": used,
                "cpu_share": used / wall if wall else 0.0,
                "us_per_step": used * 1e6 / n if n else None,
            }
        out[task] = row
    return out


# ========================================================================================== report
def _verdict(ok: bool | None) -> str:
    return "-" if ok is None else ("met" if ok else "**missed**")


def _f(x, fmt="{:.3g}") -> str:
    return "n/a" if x is None else fmt.format(x)


def markdown(res: dict, cpu: dict, meta: dict) -> str:
    """The figures of the analysis as the markdown report."""
    lines = [
        f"Command: `{meta['command']}`",
        "",
        f"Configuration: arms {', '.join('/' + a for a in meta['arms'])}; {meta['arm_cmd']} "
        f"processes; recording {meta['record']}; domain {DOMAIN}; {os.cpu_count()} cores; git "
        f"{meta.get('git', '?')}; ckcm_ros from {meta.get('ckcm_ros', '?')}",
        f"Load at start: `{meta['uptime_start']}`",
        f"Load at end: `{meta['uptime_end']}`",
        "",
        "| arm | task | figure | target | measured | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for ns, arm in res["arms"].items():
        for task, w in arm["windows"].items():
            lat, behind = w["latency_ms"], w.get("state_lag_ms", {})
            gap = (
                (
                    f"; **{w['skipped_steps']} state stamps missing in the bag in this window**: "
                    f"{w['steps_per_s_incl_missing']:.0f} steps/s counting them, the figures "
                    "below are from an incomplete bag"
                )
                if w["skipped_steps"]
                else ""
            )
            rows = [
                (
                    "steps per wall second",
                    f">= {TARGETS['steps_per_s']:.0f}",
                    f"{w['steps_per_s']:.0f} (slowest second "
                    f"{w.get('steps_per_s_min_1s', 'n/a')}; {w['steps']} steps in "
                    f"{w['wall_s']:.1f} s, sim/wall {w['realtime_factor']:.3f}{gap})",
                    w["steps_per_s"] >= TARGETS["steps_per_s"],
                ),
                (
                    "steps with a command of their own stamp",
                    f">= {TARGETS['own_command_fraction']:.1%}",
                    f"{w['own_command_fraction']:.2%} ({w['steps_with_own_command']} of "
                    f"{w['steps']})",
                    w["own_command_fraction"] >= TARGETS["own_command_fraction"],
                ),
                (
                    "state published behind its wall schedule p50 / p99 / max [ms]",
                    "",
                    f"{_f(behind.get('p50'))} / {_f(behind.get('p99'))} / {_f(behind.get('max'))}",
                    None,
                ),
                (
                    "state -> command latency p50 / p99 / max [ms]",
                    f"p99 <= {TARGETS['latency_p99_ms']:g}",
                    f"{_f(lat.get('p50'))} / {_f(lat.get('p99'))} / {_f(lat.get('max'))} (n "
                    f"{lat['n']}"
                    + (f", {w['negative_latencies']} negative" if w["negative_latencies"] else "")
                    + ")",
                    None if lat["n"] == 0 else lat["p99"] <= TARGETS["latency_p99_ms"],
                ),
                (
                    "tracking RMS / peak [um] (setpoint vs pose at equal stamps)",
                    f"RMS <= {TARGETS['tracking_rms_um']:g}",
                    f"{_f(w.get('tracking_rms_um'))} / {_f(w.get('tracking_peak_um'))} "
                    f"({w['tracking_pairs']} pairs)",
                    None
                    if "tracking_rms_um" not in w
                    else w["tracking_rms_um"] <= TARGETS["tracking_rms_um"],
                ),
                (
                    "commanded jumps (length step beyond 1.05 x v_max over its interval); peak "
                    "step / (v_max x interval)",
                    "0",
                    f"{w.get('command_jumps', 'n/a')}; {_f(w.get('command_step_ratio'))}",
                    None if "command_jumps" not in w else w["command_jumps"] == 0,
                ),
            ]
            row_cpu = cpu.get(task, {})
            parts = [
                f"{k.replace(ns.lstrip('/') + '_', '')} {_f(v['us_per_step'], '{:.0f}')}"
                for k, v in row_cpu.items()
                if k.startswith(ns.lstrip("/") + "_")
            ]
            shared = [
                f"{k} {_f(v['us_per_step'], '{:.0f}')}"
                for k, v in row_cpu.items()
                if not any(k.startswith(a + "_") for a in meta["arms"])
            ]
            if parts:
                rows.append(
                    (
                        "CPU per step [us] (arm processes; recorder and bench per step of all "
                        "arms)",
                        "",
                        ", ".join(parts + shared),
                        None,
                    )
                )
            for name, target, measured, ok in rows:
                lines.append(
                    f"| {ns} | {task} | {name} | {target} | {measured} | {_verdict(ok)} |"
                )
        losses = arm["losses"]
        desc = ", ".join(
            f"{t} {v['missing_stamps']} of {v['distinct_stamps'] + v['missing_stamps']}"
            for t, v in losses.items()
        )
        nlost = sum(v["missing_stamps"] for v in losses.values())
        lines.append(
            f"| {ns} | whole bag | every-step topics: stamps missing in the bag | 0 | {desc} | "
            f"{_verdict(nlost == 0)} |"
        )
    mism = {
        t: v
        for t, v in res["topics"].items()
        if v["metadata_count"] is not None and v["count"] != v["metadata_count"]
    }
    lines.append(
        f"| all | whole bag | recorder drop report / MCAP count vs metadata.yaml | 0 / equal | "
        f"{res['recorder_drops']} / {'equal' if not mism else mism} | "
        f"{_verdict(str(res['recorder_drops']) == '0' and not mism)} |"
    )
    lines.append(
        "| all | whole bag | messages lost (independent: stamp gaps of every-step topics + count "
        f"mismatches) | 0 | {res['lost_total']} | {_verdict(res['lost_total'] == 0)} |"
    )
    lines.append("")
    lines.append(
        f"Recorded: {sum(v['count'] for v in res['topics'].values())} messages on "
        f"{len(res['topics'])} topics"
        + (
            "; topics without publish_time: " + ", ".join(res["topics_without_publish_time"])
            if res["topics_without_publish_time"]
            else ""
        )
    )
    if meta.get("master_stream"):
        m = meta["master_stream"]
        lines.append(
            f"Master stream (per arm): {m['achieved_hz']:.0f} Hz achieved in the window, "
            f"{m['late_ticks_over_5ms']} ticks more than 5 ms late"
        )
    for task, row in cpu.items():
        lines.append(
            f"CPU share in {task}: "
            + ", ".join(f"{k} {v['cpu_share']:.0%}" for k, v in row.items())
        )
    return "\n".join(lines) + "\n"


# ============================================================================================ main
def _git_rev() -> str:
    try:
        here = Path(__file__).resolve().parent
        rev = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--", "../ckcm_ros"],
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return rev + (" + uncommitted ckcm_ros edits" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "?"


def _ckcm_ros_path() -> str:
    """Where ckcm_ros is imported from.

    With --python-m the children resolve it the same way: same cwd and env.
    """
    import ckcm_ros

    return str(Path(ckcm_ros.__file__).resolve().parent)


def main(argv: list[str] | None = None) -> int:
    """Run the tasks and analyse the bag (``--analyze``: only analyse one); print the report."""
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arms", nargs="+", default=["left"], help="arm namespaces (default: left)")
    ap.add_argument(
        "--record",
        choices=("four", "all"),
        default="four",
        help="four: the loop topics of each arm; all: every topic (ckcm_recorder -a)",
    )
    ap.add_argument(
        "--task",
        choices=("ellipse", "teleop", "both", "hold"),
        default="both",
        help="both: ellipse, then teleop; hold: a window of --seconds in mode hold",
    )
    ap.add_argument(
        "--seconds", type=float, help="teleop or hold window length (default 60, --quick 5)"
    )
    ap.add_argument("--quick", action="store_true", help="short teleop window (development)")
    ap.add_argument("--json", type=Path, help="write every figure to this JSON file")
    ap.add_argument("--markdown", type=Path, help="write the table to this file")
    ap.add_argument(
        "--keep-bag", type=Path, metavar="DIR", help="record to DIR (must not exist) and keep it"
    )
    ap.add_argument(
        "--logs", type=Path, default=Path("out/bench_realtime_logs"), help="process logs"
    )
    ap.add_argument(
        "--arm-cmd",
        choices=("separate", "composed", "floor"),
        default="separate",
        help="separate: three node processes per arm; composed: one ckcm_arm process per arm; "
        "floor: the three processes' transport alone (bench/floor_nodes.py; --task hold|teleop)",
    )
    ap.add_argument(
        "--in-arm",
        action="store_true",
        help="with --arm-cmd composed: each arm records its own topics in-process (ckcm_arm -o); "
        "with --record all, ckcm_recorder records those of the other processes",
    )
    ap.add_argument(
        "--python-m",
        action="store_true",
        default=os.environ.get("BENCH_RT_PYTHON_M") == "1",
        help="start the processes as `python -m <module>` (for a PYTHONPATH checkout)",
    )
    ap.add_argument("--analyze", type=Path, metavar="BAG", help="only analyse this bag")
    ap.add_argument("--windows", type=Path, help="with --analyze: the windows JSON a run wrote")
    args = ap.parse_args(argv)

    if args.analyze:
        wins = json.loads(args.windows.read_text())["windows"] if args.windows else None
        res = analyze(args.analyze, wins)
        print(json.dumps(res, indent=1, default=str) if args.json is None else "")
        if args.json:
            args.json.write_text(json.dumps(res, indent=1, default=str))
        meta = {
            "command": "bench_realtime.py " + " ".join(argv),
            "arms": [a.lstrip("/") for a in res["arms"]],
            "arm_cmd": "?",
            "record": "?",
            "uptime_start": "-",
            "uptime_end": "-",
        }
        print(markdown(res, {}, meta))
        return 0

    if args.arm_cmd == "floor" and args.task not in ("hold", "teleop"):
        print("bench_realtime: --arm-cmd floor has no goals: --task hold|teleop", file=sys.stderr)
        return 2
    if args.in_arm and args.arm_cmd != "composed":
        print("bench_realtime: --in-arm needs --arm-cmd composed", file=sys.stderr)
        return 2
    why = arm_available(args.arm_cmd, args.python_m)
    if why:
        print(f"bench_realtime: --arm-cmd {args.arm_cmd}: {why}", file=sys.stderr)
        return 2
    seconds = args.seconds or (5.0 if args.quick else 60.0)
    from ckcm_ros.tools.procs import confine_to_loopback

    confine_to_loopback(os.environ)
    os.environ["ROS_DOMAIN_ID"] = str(DOMAIN)
    tmp = None
    if args.keep_bag:
        if args.keep_bag.exists():
            print(f"bench_realtime: {args.keep_bag} exists", file=sys.stderr)
            return 2
        bag = args.keep_bag
        bag.parent.mkdir(parents=True, exist_ok=True)
    else:
        tmp = Path(tempfile.mkdtemp(prefix="bench_rt_"))
        bag = tmp / "bag"
    meta = {
        "command": "python bench/bench_realtime.py " + " ".join(argv),
        "arms": args.arms,
        "arm_cmd": args.arm_cmd,
        "record": args.record + (" in-arm" if args.in_arm else ""),
        "task": args.task,
        "teleop_seconds": seconds,
        "domain": DOMAIN,
        "python_m": args.python_m,
        "git": _git_rev(),
        "ckcm_ros": _ckcm_ros_path(),
        "uptime_start": _uptime(),
        "loadavg_start": os.getloadavg(),
    }
    print(
        f"bench_realtime: {meta['uptime_start']}; ckcm_ros from {meta['ckcm_ros']}; recording to "
        f"{bag}",
        flush=True,
    )
    bench = Bench(args, bag, args.logs)
    try:
        bench.start()
        if args.task in ("ellipse", "both"):
            bench.ellipse()
            print("bench_realtime: " + bench.events[-1], flush=True)
        if args.task in ("teleop", "both"):
            bench.teleop(seconds)
            print("bench_realtime: " + bench.events[-1], flush=True)
        if args.task == "hold":
            bench.hold(seconds)
            print("bench_realtime: " + bench.events[-1], flush=True)
        dead = [c.name for c in bench.group.dead()]
    finally:
        codes = bench.stop()
    meta.update(
        {
            "uptime_end": _uptime(),
            "loadavg_end": os.getloadavg(),
            "exit_codes": codes,
            "died_early": dead,
            "master_stream": getattr(bench, "master_stream", None),
            "recorder_log_tail": bench.recorder.log_tail(8) if bench.recorder else "",
        }
    )
    (bag.parent / f"{bag.name}.windows.json").write_text(
        json.dumps({"windows": bench.windows}, indent=1)
    )
    t = time.monotonic()
    res = analyze(bag, bench.windows)
    meta["analysis_s"] = time.monotonic() - t
    cpu = cpu_per_step(bench.cpu, res, args.arms)
    text = markdown(res, cpu, meta)
    print(
        "\n" + text + f"\nexit codes {codes}" + (f"; died early: {dead}" if dead else ""),
        flush=True,
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {
                    "meta": meta,
                    "analysis": res,
                    "cpu_per_step": cpu,
                    "windows": bench.windows,
                    "targets": TARGETS,
                },
                indent=1,
                default=str,
            )
        )
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text)
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
