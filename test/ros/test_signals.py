"""The stop deadline of a spinning process (ckcm_ros/ros/signals.py), in real child processes.

A child installs the quiet stop, says it spins, and then hangs in its clean-up (a loop that never
ends, standing for a shutdown of rclpy or DDS that never returns): a stop signal must still end it,
with status 1 and the stacks of its threads on stderr. A child that releases ROS in time is not
cut short.
"""

import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.process

CHILD = """
import sys, time
from ckcm_ros.ros import signals
signals.STOP_DEADLINE = 0.5
signals.install()
signals.StopState.spinning = True
print("spinning", flush=True)
while not signals.StopState.requested:
    time.sleep(0.01)
if sys.argv[1] == "released":
    signals.ros_released()
    time.sleep(2.0)  # a bag closing, longer than the deadline
    signals.exit_now(0)
while True:  # the clean-up hangs
    time.sleep(0.01)
"""


def _stopped(mode: str, sig: int) -> tuple[int, str, float]:
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, mode],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout.readline().strip() == "spinning"
        sent = time.monotonic()
        child.send_signal(sig)
        _, err = child.communicate(timeout=30)
        return child.returncode, err, time.monotonic() - sent
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_that_hangs_ends_with_status_1_and_the_stacks(sig):
    code, err, took = _stopped("hangs", sig)
    assert code == 1, err
    assert "Timeout (0:00:00.500000)!" in err and 'File "<string>"' in err, err
    assert took >= 0.5


def test_the_deadline_is_lifted_once_ros_is_released():
    code, err, took = _stopped("released", signal.SIGINT)
    assert code == 0, err
    assert "Timeout" not in err and took >= 2.0
