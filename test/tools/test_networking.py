"""Transport confinement, measured from outside with `ss`.

A node started with the project's environment (config/fastdds_loopback.xml, discovery range
LOCALHOST) binds its discovery and user sockets on 127.0.0.1 and is still discovered;
rmw_fastrtps's LOCALHOST range adds two sockets of its own (one on 0.0.0.0, one on the network
interface), where without the profile every socket is wide.
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import subprocess
import time

import pytest

from ckcm_ros.tools.procs import PROFILE_ENV, ProcessGroup, node_command

from ..nodes.harness import wait_until

pytestmark = pytest.mark.skipif(shutil.which("ss") is None, reason="needs `ss` (iproute2)")


def udp_addresses(pid: int) -> list[str]:
    """Local addresses (no port) of every UDP socket of process ``pid``, as `ss` reports them."""
    out = subprocess.run(
        ["ss", "-H", "-u", "-a", "-n", "-p"], capture_output=True, text=True, check=True
    ).stdout
    return [
        line.split()[3].rsplit(":", 1)[0].strip("[]")
        for line in out.splitlines()
        if f"pid={pid}," in line
    ]


def non_loopback(addresses: list[str]) -> list[str]:
    return [a for a in addresses if not ipaddress.ip_address(a.split("%")[0]).is_loopback]


def wait_for(condition, timeout: float = 30.0, what: str = ""):
    return wait_until(condition, timeout, what, poll=0.05)


def seen_by(ctx_node, name: str) -> bool:
    return name in ctx_node.get_node_names()


@pytest.fixture
def probe(ros_domain):
    """A participant of the test process itself on the test's domain (loopback profile)."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = rclpy.create_node("network_probe", context=ctx, start_parameter_services=False)
    yield node
    node.destroy_node()
    ctx.try_shutdown()


def test_node_binds_udp_on_loopback_only_and_is_discovered(tmp_path, ros_env, probe):
    assert ros_env[PROFILE_ENV].endswith("fastdds_loopback.xml")
    with ProcessGroup(ros_env, tmp_path) as group:
        child = group.start("sim", node_command("", "actuator_sim_node"))
        # discovery across processes still works with unicast-to-loopback discovery
        wait_for(lambda: seen_by(probe, "actuator_sim_node"), what="discovery of the node")
        addresses = udp_addresses(child.proc.pid)
        loopback = [a for a in addresses if a not in non_loopback(addresses)]
        assert len(loopback) >= 3, addresses  # metatraffic + user unicast + output
        assert len(non_loopback(addresses)) <= 2, addresses  # what rmw adds for LOCALHOST


def test_without_the_profile_the_same_node_listens_beyond_loopback(tmp_path, ros_env):
    """The measurement above can fail.

    Fast DDS's default transports (what a node gets without the profile, with rmw's LOCALHOST
    discovery range) bind to 0.0.0.0 and to the network interface.
    """
    env = dict(ros_env, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop(PROFILE_ENV)
    with ProcessGroup(env, tmp_path) as group:
        child = group.start("sim", node_command("", "actuator_sim_node"))
        wide = wait_for(
            lambda: non_loopback(udp_addresses(child.proc.pid)),
            what="a UDP socket beyond loopback",
        )
        assert "0.0.0.0" in wide, wide
        assert child.alive, child.log_tail()
    assert os.environ[PROFILE_ENV] == ros_env[PROFILE_ENV]  # the tests' own participants too


def udp_datagrams_sent() -> int:
    """UDP datagrams sent by this network namespace so far (``/proc/net/snmp``, OutDatagrams)."""
    lines = [line.split() for line in open("/proc/net/snmp") if line.startswith("Udp:")]
    return int(lines[1][lines[0].index("OutDatagrams")])


def test_user_data_between_processes_takes_shared_memory(tmp_path, ros_env, probe):
    """A free-running arm's 1 kHz state reaches another process without a UDP datagram each.

    With a user-data locator list of UDP 127.0.0.1 only (the profile before 2026-12-24) every
    message was at least one datagram; through shared memory only discovery and heartbeats are.
    """
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from ckcm_ros.ros import qos

    received = []
    probe.create_subscription(
        JointState, "/actuator/state", lambda m: received.append(1), qos.CONTROL, raw=True
    )
    executor = SingleThreadedExecutor(context=probe.context)
    executor.add_node(probe)

    def spin_until(n: int) -> bool:
        deadline = time.monotonic() + 0.2  # one spin_once takes one message
        while time.monotonic() < deadline and len(received) < n:
            executor.spin_once(timeout_sec=0.01)
        return len(received) >= n

    with ProcessGroup(ros_env, tmp_path) as group:
        # the composed arm, free-running in hold: its nodes hand the loop over in-process and
        # publish it over DDS, here to the probe
        group.start_arm("", {"actuator_sim_node": {"lockstep": False}}, composed=True)
        wait_for(lambda: spin_until(1), timeout=60.0, what="the first actuator/state")
        first, sent = len(received), udp_datagrams_sent()
        wait_for(lambda: spin_until(first + 2000), timeout=120.0, what="2000 more states")
        datagrams, messages = udp_datagrams_sent() - sent, len(received) - first
    executor.shutdown()
    assert datagrams < messages / 2, (datagrams, messages)  # over UDP: 2 a message
