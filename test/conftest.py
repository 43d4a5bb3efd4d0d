"""Test-wide settings: ROS traffic stays on loopback, and every test that starts ROS gets its own domain."""
import itertools
import os

import pytest

from ckcm_ros.tools.procs import confine_to_loopback

# Every participant of the tests (this process and its children) binds to 127.0.0.1 only.
confine_to_loopback(os.environ, force=True)
os.environ.setdefault("ROS_DOMAIN_ID", "57")

# Tests that start ROS processes take a fresh domain each, so a straggler from one test
# can never talk to the next. CKCM_TEST_DOMAIN_BASE lets parallel runs stay apart.
_BASE = int(os.environ.get("CKCM_TEST_DOMAIN_BASE", "100"))
_domains = itertools.cycle(range(_BASE, min(_BASE + 30, 233)))  # ids above 232 do not work


@pytest.fixture
def ros_domain() -> int:
    """A ROS domain id of this test's own."""
    return next(_domains)


@pytest.fixture
def ros_env(ros_domain) -> dict:
    """Environment for child processes: the loopback profile on this test's domain."""
    env = confine_to_loopback(dict(os.environ), force=True)
    env["ROS_DOMAIN_ID"] = str(ros_domain)
    env["PYTHONUNBUFFERED"] = "1"
    return env
