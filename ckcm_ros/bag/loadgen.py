"""Load generator for recorder tests and benchmarks: publish numbered messages at a fixed rate.

    python -m ckcm_ros.bag.loadgen --topics /bench/t0 /bench/t1 --rate 1000 --duration 5

Each message is a ``sensor_msgs/JointState`` (six actuators, the size of ``actuator/command``)
whose ``header.frame_id`` is its sequence number on that topic and whose ``position[0]`` repeats
it, so a reader can check both the count and the content. The publishers are reliable, keep-last
``--depth``.
Publishing starts once every topic has ``--wait-subscribers`` matched subscriptions and ends with
waiting until every message is acknowledged; the last stdout line is a JSON summary
``{"published": {topic: n}, "first_ns": ..., "last_ns": ..., "late_ms_p99": ...}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv: list[str] | None = None) -> int:
    """Publish the load the command line asks for; return the exit status (1: no subscriber)."""
    ap = argparse.ArgumentParser(prog="loadgen", description=__doc__.split("\n\n")[0])
    ap.add_argument("--topics", nargs="+", required=True)
    ap.add_argument("--rate", type=float, default=1000.0, help="messages per second per topic")
    ap.add_argument("--duration", type=float, default=5.0, help="seconds of publishing")
    ap.add_argument(
        "--depth",
        type=int,
        default=1000,
        help=(
            "publisher history: a reliable keep-last publisher can resend only this many messages"
        ),
    )
    ap.add_argument("--wait-subscribers", type=int, default=1)
    ap.add_argument("--wait-timeout", type=float, default=30.0)
    args = ap.parse_args(argv)

    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from ckcm_ros.model.names import ACTUATOR_NAMES

    rclpy.init()
    node = rclpy.create_node("loadgen", start_parameter_services=False)
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=args.depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    pubs = [node.create_publisher(JointState, t, qos) for t in args.topics]
    deadline = time.monotonic() + args.wait_timeout
    while any(p.get_subscription_count() < args.wait_subscribers for p in pubs):
        if time.monotonic() > deadline:
            print(json.dumps({"error": "no subscriber matched"}), flush=True)
            return 1
        time.sleep(0.02)
    time.sleep(0.2)  # let the match settle on both sides
    names = list(ACTUATOR_NAMES)
    msg = JointState(name=names, position=[0.0] * 6, velocity=[0.0] * 6, effort=[0.0] * 6)
    period = 1.0 / args.rate
    n = int(round(args.duration * args.rate))
    counts = [0] * len(pubs)
    late = []
    first_ns = time.time_ns()
    start = time.monotonic()
    try:
        for i in range(n):
            target = start + i * period
            now = time.monotonic()
            if target > now:
                time.sleep(target - now)
            else:
                late.append(now - target)
            stamp = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            msg.header.frame_id = str(i)
            msg.position[0] = float(i)
            for k, p in enumerate(pubs):
                p.publish(msg)
                counts[k] += 1
        for p in pubs:
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=10.0))
    except (KeyboardInterrupt, RuntimeError):
        pass  # stopped by a signal: report what was published so far
    last_ns = time.time_ns()
    late.sort()
    out = {
        "published": dict(zip(args.topics, counts, strict=True)),
        "first_ns": first_ns,
        "last_ns": last_ns,
        "late_ms_p99": (late[int(0.99 * (len(late) - 1))] * 1e3) if late else 0.0,
        "late_fraction": len(late) / max(n, 1),
    }
    print(json.dumps(out), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
