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
