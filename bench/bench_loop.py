"""Loop benchmarks: ellipse tracking (lockstep and real time), the loop at 1 kHz, one rclpy hop.

    python bench/bench_loop.py          # full: tracking both modes, 60 s loop at 1 kHz,
                                        # 20 s hop baseline
    python bench/bench_loop.py --quick  # development: 5 s loop, 3 s hop
    python bench/bench_loop.py --seconds 30 --only loop hop --json out/loop.json

Every figure comes from real processes started as ``ros2 run`` starts them (ckcm_ros.tools.procs),
watched by one probe process (this one) on the environment's ROS_DOMAIN_ID (88 if unset), loopback
discovery only.

* **tracking**: namespace /bench_ls (lockstep) resp. /bench_rt (``lockstep:=false``, free-running
  at ``realtime_factor`` 1, and 0.2 to show what a machine that keeps up gives): mode
  ``autonomous``, ``~/run_ellipse`` at ``ellipse_v_max`` = 0.17 m/s (the paper's Vmax, eq 55); from
  the trigger to the ``reached`` event every ``setpoint`` and every ``platform/pose`` is recorded
  and the two are paired by equal header stamps (the setpoint for t_k against the pose measured at
  t_k). Figure: RMS and peak of the position distance |p_setpoint - p_measured| (and the rotation
  angle between the orientations).
* **loop**: namespace /bench_loop, free-running simulation (``lockstep:=false``,
  ``realtime_factor`` 1, dt 1 ms), mode ``teleop``, twice: kinematics_node ``tick_on_master:=true``
  (a master sample triggers the setpoint, the latency-critical set-up) and ``false`` (the setpoint
  is computed when platform/pose arrives, sampling the newest master pose). This process publishes
  ``master/pose`` at 1 kHz on a wall-clock schedule (a smooth path,
  ckcm_ros.tools.master_sim.master_path), each stamped with the newest simulated time seen on
  platform/pose, made unique (+1 ns if equal to the previous stamp). Matching a command to the
  master message that caused it:

  - the *cause* of the command stamped t_k is the master message the kinematics node used for the
    setpoint stamped t_k: that setpoint carries the age of the sample in
    ``points[0].time_from_start`` (t_k - master stamp), and master stamps are unique, so the cause
    is found by stamps alone (exact). (Fallback for a node without it: the newest master message
    published before the setpoint's DDS source timestamp, a lower bound.)
  - each master message is credited with the *first* command it caused; latency = that command's
    DDS reception time here minus the wall time just before the master message was published.
    Master messages superseded before any tick used them are counted as ``superseded``.

  Also reported: the pipeline latency platform/pose(t_k) written -> actuator/command(t_k) received
  (the loop's own processing and transport, without the sampling wait of a master sample), the
  achieved step rate, and missed cycles = simulation steps without a command for them (pose stamps
  with no command of the same stamp) plus the nodes' own ``missed_cycles`` / ``lockstep_timeout``
  counters from /diagnostics.
* **hop**: a second process publishes geometry_msgs/PoseStamped at 1 kHz with the wall time in
  header.stamp; latency = DDS reception time here minus that stamp (one rclpy hop between two
  processes, same QoS as the loop).
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model.geometry import rotation_zyx
from ckcm_ros.ros.vocabulary import Event, Mode
from ckcm_ros.tools.procs import ProcessGroup, config_dir, confine_to_loopback, ros_env

DOMAIN = int(os.environ.get("ROS_DOMAIN_ID", "88"))
MODEL = CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml"))


def _deep_qos():
    """Reliable keep-last 5000.

    The probe may lag a little behind a 1 kHz stream without losing samples.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=5000,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def _pct(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {"n": 0}
    return {
        "n": int(x.size),
        "p50": float(np.percentile(x, 50)),
        "p99": float(np.percentile(x, 99)),
        "max": float(x.max()),
        "mean": float(x.mean()),
    }


def _raw_stamp(raw: bytes) -> int:
    """header.stamp of a CDR-serialised message that starts with a std_msgs/Header."""
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    return sec * 1_000_000_000 + nsec


def _check_raw_setpoint(raw: bytes) -> None:
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    msg = deserialize_message(raw, MultiDOFJointTrajectory)
    tfs = msg.points[0].time_from_start
    sec, nsec = struct.unpack_from("<iI", raw, len(raw) - 8)
    if (
        raw[:2] != b"\x00\x01"
        or _raw_stamp(raw) != _stamp(msg)
        or (sec, nsec) != (tfs.sec, tfs.nanosec)
    ):
        raise RuntimeError("unexpected setpoint CDR layout: cannot read stamps from the raw bytes")


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cpu_snapshot(group: ProcessGroup) -> dict[str, float]:
    out = {"bench (this process)": cpu_seconds(os.getpid())}
    for c in group.children:
        try:
            out[c.name] = cpu_seconds(c.proc.pid)
        except OSError:
            pass
    return out


def _diag_counters(msg, ns: str, into: dict) -> None:
    for s in msg.status:
        if s.name.startswith(f"/{ns}/"):
            into[s.name] = {kv.key: kv.value for kv in s.values}


class Arm:
    """One arm's three node processes plus the probe subscriptions of a benchmark."""

    def __init__(
        self, ns: str, sim_params: dict, kin_params: dict | None = None, logs: Path | None = None
    ):
        from ckcm_ros.tools.client import Probe

        self.ns = ns
        self.group = ProcessGroup(ros_env(DOMAIN), logs)
        self.group.start_arm(
            ns, {"actuator_sim_node": sim_params, "kinematics_node": kin_params or {}}
        )
        self.probe = Probe(DOMAIN, f"bench_probe_{ns}")
        self.node = self.probe.node

    def wait_up(self) -> None:
        """Wait until the kinematics node reports ``initialised``, else raise RuntimeError."""
        from ckcm_ros.tools.client import StatusLog

        self.status = StatusLog(self.node, [f"/{self.ns}/kinematics_node"])
        if not self.probe.spin_until(
            lambda: self.status.find(f"/{self.ns}/kinematics_node", Event.INITIALISED), 90.0
        ):
            raise RuntimeError(
                f"/{self.ns} did not come up: "
                + " | ".join(c.log_tail(5) for c in self.group.children)
            )

    def close(self) -> dict:
        """Close the probe and stop the arm's processes; returns their exit codes by name."""
        self.probe.close()
        return self.group.stop()


# ---------------------------------------------------------------------------------------- tracking
def bench_tracking(lockstep: bool, logs: Path, realtime_factor: float = 1.0) -> dict:
    """The tracking figure: the ellipse at 0.17 m/s, setpoints against poses of equal stamps."""
    from geometry_msgs.msg import PoseStamped
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from ckcm_ros.ros.convert import pose_from_msg
    from ckcm_ros.tools.client import set_parameters, trigger

    ns = "bench_ls" if lockstep else "bench_rt"
    sim = (
        {"lockstep": True} if lockstep else {"lockstep": False, "realtime_factor": realtime_factor}
    )
    arm = Arm(ns, sim, {"ellipse_v_max": 0.17}, logs / ns)
    try:
        arm.wait_up()
        sp, pose = {}, {}
        record = {"on": False}

        def on_sp(m):
            if record["on"]:
                tr = m.points[0].transforms[0]
                sp[_stamp(m)] = np.array(
                    [
                        tr.translation.x,
                        tr.translation.y,
                        tr.translation.z,
                        tr.rotation.x,
                        tr.rotation.y,
                        tr.rotation.z,
                        tr.rotation.w,
                    ]
                )

        def on_pose(m):
            if record["on"]:
                pose[_stamp(m)] = pose_from_msg(m.pose)

        arm.node.create_subscription(
            MultiDOFJointTrajectory, f"/{ns}/setpoint", on_sp, _deep_qos()
        )
        arm.node.create_subscription(PoseStamped, f"/{ns}/platform/pose", on_pose, _deep_qos())
        assert set_parameters(arm.node, f"/{ns}/kinematics_node", {"mode": Mode.AUTONOMOUS})[0][0]
        since = time.time()
        record["on"] = True
        ok, message = trigger(arm.node, f"/{ns}/kinematics_node/run_ellipse")
        assert ok, message
        t0 = time.monotonic()
        if not arm.probe.spin_until(
            lambda: arm.status.find(
                f"/{ns}/kinematics_node", Event.REACHED, since, goal="ellipse"
            ),
            300.0,
        ):
            raise RuntimeError(f"/{ns}: ellipse not reached in 300 s")
        wall = time.monotonic() - t0
        arm.probe.spin_for(0.3)
        record["on"] = False
    finally:
        codes = arm.close()
    from ckcm_ros.model.geometry import euler_from_quaternion

    common = sorted(set(sp) & set(pose))
    a = np.stack([sp[t] for t in common])
    b = np.stack([pose[t] for t in common])
    pos = np.linalg.norm(a[:, :3] - b[:, :3], axis=1)
    ra, rb = rotation_zyx(euler_from_quaternion(a[:, 3:])), rotation_zyx(b[:, 3:])
    ang = np.arccos(np.clip((np.einsum("nij,nij->n", ra, rb) - 1.0) / 2.0, -1.0, 1.0))
    return {
        "mode": "lockstep" if lockstep else f"free-running at {realtime_factor:g} x real time",
        "message": message,
        "pairs": len(common),
        "setpoints": len(sp),
        "poses": len(pose),
        "wall_s": wall,
        "sim_s": (common[-1] - common[0]) * 1e-9 if common else 0.0,
        "position_rms_m": float(np.sqrt(np.mean(pos**2))),
        "position_peak_m": float(pos.max()),
        "orientation_rms_rad": float(np.sqrt(np.mean(ang**2))),
        "orientation_peak_rad": float(ang.max()),
        "exit_codes": codes,
    }


# -------------------------------------------------------------------------------------- 1 kHz loop
def bench_loop(
    seconds: float, logs: Path, rate: float = 1000.0, tick_on_master: bool = True
) -> dict:
    """The 1 kHz loop figure: master/pose -> actuator/command latency, steps, missed cycles."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from ckcm_ros.ros import qos
    from ckcm_ros.ros.convert import pose_stamped_to_msg
    from ckcm_ros.tools.client import set_parameters
    from ckcm_ros.tools.master_sim import master_path

    ns = "bench_loop"
    arm = Arm(
        ns,
        {"lockstep": False, "realtime_factor": 1.0},
        {"tick_on_master": tick_on_master},
        logs / ns,
    )
    diag: dict = {}
    try:
        arm.wait_up()
        node = arm.node
        sim_now = {"ns": 0}
        rec = {"on": False}
        poses, setpoints, commands = [], [], []

        # raw (CDR) subscriptions keep this probe light: header.stamp is bytes 4..12 of every
        # message (after the 4-byte encapsulation header), and the setpoint's time_from_start is
        # its last 8 bytes (the last field of its only point); checked against a full
        # deserialisation of the first setpoint.
        def on_pose(raw, info):
            t = _raw_stamp(raw)
            sim_now["ns"] = t
            if rec["on"]:
                poses.append((t, info["source_timestamp"]))

        def on_sp(raw, info):
            if not rec["on"]:
                return
            if not setpoints:
                _check_raw_setpoint(raw)
            sec, nsec = struct.unpack_from("<iI", raw, len(raw) - 8)
            setpoints.append(
                (_raw_stamp(raw), info["source_timestamp"], sec * 1_000_000_000 + nsec)
            )

        def on_cmd(raw, info):
            if rec["on"]:
                commands.append((_raw_stamp(raw), info["received_timestamp"]))

        node.create_subscription(
            PoseStamped, f"/{ns}/platform/pose", on_pose, _deep_qos(), raw=True
        )
        node.create_subscription(
            MultiDOFJointTrajectory, f"/{ns}/setpoint", on_sp, _deep_qos(), raw=True
        )
        node.create_subscription(
            JointState, f"/{ns}/actuator/command", on_cmd, _deep_qos(), raw=True
        )
        node.create_subscription(
            DiagnosticArray, "/diagnostics", lambda m: _diag_counters(m, ns, diag), 10
        )
        pub = node.create_publisher(PoseStamped, f"/{ns}/master/pose", qos.INPUT)
        assert arm.probe.spin_until(
            lambda: pub.get_subscription_count() > 0 and sim_now["ns"] > 0, 30.0
        )

        masters: list[tuple[int, int]] = []  # (stamp, wall ns just before publish)
        home = MODEL.home_pose()
        stop = threading.Event()
        frame = f"{ns}/ckcm_base"
        last_stamp = [0]

        # the whole master stream serialised in advance (the loop only patches header.stamp, bytes
        # 4..12), so that publishing at 1 kHz costs this process as little CPU as possible
        n_msgs = int((seconds + 10.0) * rate)
        path = master_path(np.arange(1, n_msgs + 1) / rate, home)
        stream = [bytearray(serialize_message(pose_stamped_to_msg(0, frame, phi))) for phi in path]

        def publisher() -> None:
            start = time.monotonic()
            for k, buf in enumerate(stream, start=1):
                if stop.is_set():
                    break
                delay = start + k / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                t = max(sim_now["ns"], last_stamp[0] + 1)  # unique stamps: exact matching
                last_stamp[0] = t
                struct.pack_into("<iI", buf, 4, t // 1_000_000_000, t % 1_000_000_000)
                wall = time.time_ns()
                pub.publish(bytes(buf))
                if rec["on"]:
                    masters.append((t, wall))

        thread = threading.Thread(target=publisher, daemon=True)
        thread.start()
        arm.probe.spin_for(0.3)  # a stream exists before teleop starts
        assert set_parameters(node, f"/{ns}/kinematics_node", {"mode": Mode.TELEOP})[0][0]
        arm.probe.spin_for(1.5)  # warm-up: fade-in of the master path, caches
        diag_before = {k: dict(v) for k, v in diag.items()}
        cpu0 = _cpu_snapshot(arm.group)
        rec["on"] = True
        t0 = time.monotonic()
        arm.probe.spin_for(seconds)
        rec["on"] = False
        wall = time.monotonic() - t0
        cpu1 = _cpu_snapshot(arm.group)
        stop.set()
        thread.join(2.0)
        arm.probe.spin_for(1.2)  # one more /diagnostics round
        dead = [c.name for c in arm.group.dead()]
    finally:
        codes = arm.close()

    m_stamp = np.array([s for s, _ in masters], dtype=np.int64)
    m_wall = np.array([w for _, w in masters], dtype=np.int64)
    cmd = dict(commands)  # stamp -> reception wall ns
    pose_src = dict(poses)
    sp = sorted(setpoints)

    def causes(exact: bool) -> dict[int, int]:
        """Master index -> stamp of the first command it caused."""
        first: dict[int, int] = {}
        for t, src, age in sp:
            if t not in cmd:
                continue
            if exact:  # the master message of the stamp the setpoint used (stamps are unique)
                j = int(np.searchsorted(m_stamp, t - age, side="left"))
                if j >= len(m_stamp) or m_stamp[j] != t - age:
                    continue
            else:  # the newest master message published before the setpoint was written
                j = int(np.searchsorted(m_wall, src, side="left")) - 1
                if j < 0:
                    continue
            first.setdefault(j, t)
        return first

    first_cmd_of = causes(True)
    exact = len(first_cmd_of) >= 0.1 * max(1, len(sp))
    if not exact:  # a kinematics node without time_from_start = input age
        first_cmd_of = causes(False)
    lat = np.array([(cmd[t] - m_wall[j]) * 1e-6 for j, t in first_cmd_of.items()])
    pipe = np.array([(cmd[t] - pose_src[t]) * 1e-6 for t in cmd if t in pose_src])
    stamps = np.array(sorted(pose_src), dtype=np.int64)
    dt = float(np.median(np.diff(stamps))) if stamps.size > 1 else 0.0
    without_cmd = int(sum(1 for t in stamps if t not in cmd))
    gaps = int(np.count_nonzero(np.diff(stamps) > 1.5 * dt)) if dt > 0 else 0

    def counter_delta(key: str) -> int:
        total = 0
        for name, vals in diag.items():
            try:
                total += int(vals.get(key, 0)) - int(diag_before.get(name, {}).get(key, 0))
            except ValueError:
                pass
        return total

    steps = max(1, len(pose_src))
    cpu = {
        k: {
            "cpu_share": (cpu1[k] - cpu0[k]) / wall,
            "cpu_ms_per_step": (cpu1[k] - cpu0[k]) * 1e3 / steps,
        }
        for k in cpu1
        if k in cpu0
    }
    return {
        "seconds": wall,
        "rate_hz": rate,
        "masters": len(masters),
        "cpu": cpu,
        "load_average": os.getloadavg(),
        "commands": len(cmd),
        "poses": len(pose_src),
        "sim_steps_per_s": len(pose_src) / wall if wall else 0.0,
        "sim_dt_ms": dt * 1e-6,
        "matching": "exact (setpoint time_from_start = age of the master sample)"
        if exact
        else "newest master published before the setpoint's source timestamp (lower bound)",
        "master_to_command_ms": _pct(lat),
        "superseded_masters": int(len(masters) - len(first_cmd_of)),
        "pipeline_pose_to_command_ms": _pct(pipe),
        "steps_without_command": without_cmd,
        "stamp_gaps": gaps,
        "node_missed_cycles": counter_delta("missed_cycles"),
        "node_lockstep_timeouts": counter_delta("event/lockstep_timeout"),
        "tick_on_master": tick_on_master,
        "dead": dead,
        "exit_codes": codes,
    }


# ----------------------------------------------------------------------------------------- one hop
def hop_publisher(seconds: float, rate: float) -> None:
    """Child process: PoseStamped at ``rate`` with the wall time in header.stamp."""
    import rclpy
    from geometry_msgs.msg import PoseStamped

    from ckcm_ros.ros import qos
    from ckcm_ros.ros.convert import ns_to_stamp

    rclpy.init(domain_id=DOMAIN)
    node = rclpy.create_node("bench_hop_publisher")
    pub = node.create_publisher(PoseStamped, "/bench_hop/pose", qos.CONTROL)
    deadline = time.monotonic() + 20.0
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.5)
    msg = PoseStamped()
    msg.header.frame_id = "bench_hop"
    start = time.monotonic()
    for k in range(int(seconds * rate)):
        delay = start + k / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        msg.header.stamp = ns_to_stamp(time.time_ns())
        pub.publish(msg)
    time.sleep(0.5)
    node.destroy_node()
    rclpy.shutdown()


def bench_hop(seconds: float, rate: float = 1000.0) -> dict:
    """The hop baseline: PoseStamped at ``rate`` from a second process, latency here."""
    from geometry_msgs.msg import PoseStamped

    from ckcm_ros.tools.client import Probe

    lat: list[float] = []
    with Probe(DOMAIN, "bench_hop_probe") as probe:
        probe.node.create_subscription(
            PoseStamped,
            "/bench_hop/pose",
            lambda m, info: lat.append((info["received_timestamp"] - _stamp(m)) * 1e-6),
            _deep_qos(),
        )
        child = subprocess.Popen(
            [sys.executable, __file__, "--hop-publisher", str(seconds), str(rate)],
            env=ros_env(DOMAIN),
        )
        while child.poll() is None:
            probe.spin_for(0.1)
        probe.spin_for(0.3)
    return {
        "seconds": seconds,
        "rate_hz": rate,
        "sent": int(seconds * rate),
        "received": len(lat),
        "latency_ms": _pct(np.array(lat)),
    }


# ------------------------------------------------------------------------------------------ report
def r_ns(name: str) -> str:
    """The arm prefix of a child name ('bench_loop_kinematics_node' -> 'bench_loop_')."""
    return "bench_loop_" if name.startswith("bench_loop_") else ""


def markdown(res: dict, argv: list[str]) -> str:
    """The figures of ``res`` as a markdown list."""
    lines = [
        f"Command: `python bench/bench_loop.py {' '.join(argv)}` (ROS_DOMAIN_ID {DOMAIN}, "
        f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end)",
        "",
    ]
    for key in ("tracking_lockstep", "tracking_realtime", "tracking_realtime_slow"):
        r = res.get(key)
        if r:
            lines += [
                f"- ellipse at Vmax 0.17 m/s, {r['mode']}: position RMS "
                f"{r['position_rms_m'] * 1e6:.4g} um, peak {r['position_peak_m'] * 1e6:.4g} um; "
                f"orientation RMS {r['orientation_rms_rad'] * 1e6:.4g} urad, peak "
                f"{r['orientation_peak_rad'] * 1e6:.4g} urad ({r['pairs']} stamp pairs over "
                f"{r['sim_s']:.2f} s simulated, {r['wall_s']:.1f} s wall)"
            ]
    for key in ("loop_master_trigger", "loop_pose_trigger"):
        r = res.get(key)
        if not r:
            continue
        m, p = r["master_to_command_ms"], r["pipeline_pose_to_command_ms"]
        trig = "tick_on_master:=true" if r["tick_on_master"] else "tick_on_master:=false"
        lines += [
            f"- loop ({trig}), {r['rate_hz']:.0f} Hz master for {r['seconds']:.1f} s: simulation "
            f"{r['sim_steps_per_s']:.0f} steps/s (dt {r['sim_dt_ms']:.3g} ms); master/pose -> "
            f"actuator/command p50 {m.get('p50', float('nan')):.3f} ms, p99 "
            f"{m.get('p99', float('nan')):.3f} ms, max {m.get('max', float('nan')):.3f} ms over "
            f"{m['n']} master messages ({r['superseded_masters']} superseded; matching: "
            f"{r['matching']}); pipeline platform/pose -> command p50 "
            f"{p.get('p50', float('nan')):.3f} ms, p99 {p.get('p99', float('nan')):.3f} ms; steps "
            f"without a command {r['steps_without_command']}, stamp gaps {r['stamp_gaps']}, node "
            f"counters: missed_cycles {r['node_missed_cycles']}, lockstep_timeout "
            f"{r['node_lockstep_timeouts']}; CPU per step "
            + ", ".join(
                f"{k.replace(r_ns(k), '')} {v['cpu_ms_per_step']:.2f} ms ({v['cpu_share']:.0%})"
                for k, v in r["cpu"].items()
            )
            + f"; load average {r['load_average'][0]:.1f}"
        ]
    r = res.get("hop")
    if r:
        h = r["latency_ms"]
        lines += [
            f"- one rclpy hop between two processes (PoseStamped, {r['rate_hz']:.0f} Hz, "
            f"{r['seconds']:.0f} s): p50 {h.get('p50', float('nan')):.3f} ms, p99 "
            f"{h.get('p99', float('nan')):.3f} ms, max {h.get('max', float('nan')):.3f} ms, "
            f"{r['received']}/{r['sent']} received"
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the chosen benchmarks (or ``--hop-publisher``); print the figures as markdown."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--hop-publisher"]:
        hop_publisher(float(argv[1]), float(argv[2]))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short loop and hop runs (development)")
    ap.add_argument(
        "--seconds", type=float, help="length of the 1 kHz loop run (default 60, --quick 5)"
    )
    ap.add_argument(
        "--only",
        nargs="+",
        choices=("tracking", "loop", "hop"),
        default=["tracking", "loop", "hop"],
    )
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument("--logs", type=Path, default=Path("out/bench_loop_logs"), help="node logs")
    args = ap.parse_args(argv)
    seconds = args.seconds or (5.0 if args.quick else 60.0)
    confine_to_loopback(os.environ)
    res: dict = {}
    if "hop" in args.only:
        res["hop"] = bench_hop(3.0 if args.quick else 20.0)
        print(markdown({"hop": res["hop"]}, argv), flush=True)
    if "tracking" in args.only:
        for key, lockstep, factor in (
            ("tracking_lockstep", True, 1.0),
            ("tracking_realtime", False, 1.0),
            ("tracking_realtime_slow", False, 0.2),
        ):
            res[key] = bench_tracking(lockstep, args.logs, factor)
            print(markdown({key: res[key]}, argv), flush=True)
    if "loop" in args.only:
        for key, on_master in (("loop_master_trigger", True), ("loop_pose_trigger", False)):
            res[key] = bench_loop(seconds, args.logs, tick_on_master=on_master)
            print(markdown({key: res[key]}, argv), flush=True)
    text = markdown(res, argv)
    print("\n" + text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
