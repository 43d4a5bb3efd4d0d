"""A simulated master arm: publishes ``master/pose`` along a smooth path.

The messages are geometry_msgs/PoseStamped.

The path is a Lissajous figure around ``center`` (default: the home pose of
config/ckcm_params.yaml), faded in from rest with the quintic time law so that the first sample
equals ``center`` and the stream starts without a jump::

    phi(t) = center + s(t / fade) * (A_x sin(w t), A_y sin(2 w t), A_z sin(w t / 2),
                                     A_rot sin(w t), A_rot sin(2 w t), A_rot sin(w t / 2))

with w = 2 pi ``frequency``. Samples are stamped with the node's clock (the arm's simulated
``/clock`` under ``use_sim_time``, so a run is repeatable) and published every 1 / ``rate`` seconds
of that clock. Run it in an arm's namespace like a node::

    python -m ckcm_ros.tools.master_sim --ros-args -r __ns:=/left -r /clock:=/left/clock \
        -p use_sim_time:=true -p frame_prefix:=left/ -p rate:=500.0
"""

from __future__ import annotations

import math
import sys

import numpy as np

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model.trajectory import quintic

#: Default path amplitudes: position [m], rotation [rad]; a few centimetres and degrees around
#: home.
AMPLITUDE_POSITION = (0.03, 0.02, 0.01)
AMPLITUDE_ROTATION = 0.05


def master_path(
    t: np.ndarray,
    center: np.ndarray,
    frequency: float = 0.2,
    fade: float = 1.0,
    amp_pos=AMPLITUDE_POSITION,
    amp_rot: float = AMPLITUDE_ROTATION,
) -> np.ndarray:
    """The master pose phi (..., 6) at times t [s] since the stream began (``center`` if t < 0)."""
    t = np.maximum(np.asarray(t, dtype=float), 0.0)
    w = 2.0 * math.pi * frequency
    s = np.asarray(quintic(t / fade)[0]) if fade > 0 else np.ones_like(t)
    waves = np.stack(
        [
            amp_pos[0] * np.sin(w * t),
            amp_pos[1] * np.sin(2 * w * t),
            amp_pos[2] * np.sin(0.5 * w * t),
            amp_rot * np.sin(w * t),
            amp_rot * np.sin(2 * w * t),
            amp_rot * np.sin(0.5 * w * t),
        ],
        axis=-1,
    )
    return np.asarray(center, dtype=float) + s[..., None] * waves


def default_center() -> np.ndarray:
    """Home pose of the machine in the package's ckcm_params.yaml."""
    from ckcm_ros.tools.procs import config_dir

    return CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml")).home_pose()


def main(args: list[str] | None = None) -> int:
    """Run the simulated master arm as a node until it is shut down; returns the exit code."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node

    from ckcm_ros.ros import qos
    from ckcm_ros.ros.convert import pose_stamped_to_msg

    class MasterSim(Node):
        def __init__(self) -> None:
            super().__init__("master_sim")
            self.rate = float(self.declare_parameter("rate", 500.0).value)
            self.frequency = float(self.declare_parameter("frequency", 0.2).value)
            self.fade = float(self.declare_parameter("fade", 1.0).value)
            self.scale = float(self.declare_parameter("scale", 1.0).value)
            center = list(self.declare_parameter("center", [float("nan")] * 6).value)
            self.center = (
                default_center() if not np.all(np.isfinite(center)) else np.asarray(center, float)
            )
            prefix = self.declare_parameter("frame_prefix", "").value
            self.frame = f"{prefix}ckcm_base"
            self.pub = self.create_publisher(PoseStamped, "master/pose", qos.INPUT)
            self.t0: int | None = None
            self.sent = 0
            self.timer = self.create_timer(1.0 / self.rate, self.tick)

        def tick(self) -> None:
            now = self.get_clock().now().nanoseconds
            if now == 0:  # simulated clock not running yet
                return
            if self.t0 is None:
                self.t0 = now
            t = (now - self.t0) * 1e-9
            amp = tuple(self.scale * a for a in AMPLITUDE_POSITION)
            phi = master_path(
                np.array(t),
                self.center,
                self.frequency,
                self.fade,
                amp,
                self.scale * AMPLITUDE_ROTATION,
            )
            self.pub.publish(pose_stamped_to_msg(now, self.frame, phi))
            self.sent += 1

    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        node = MasterSim()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            print(f"master_sim: published {node.sent} master/pose samples", file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
