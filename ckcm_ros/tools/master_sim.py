"""A simulated master arm: publishes ``master/pose`` along a smooth path.

The messages are geometry_msgs/PoseStamped.

The path is a Lissajous figure around ``center`` (default: the home pose of the machine, the
``ckcm.*`` parameters of config/ckcm_params.yaml), faded in from rest with the quintic time law so
that the first sample equals ``center`` and the stream starts without a jump::

    phi(t) = center + s(t / fade) * (A_x sin(w t), A_y sin(2 w t), A_z sin(w t / 2),
                                     A_rot sin(w t), A_rot sin(2 w t), A_rot sin(w t / 2))

with w = 2 pi ``frequency``. Samples are stamped with the node's clock (the arm's simulated
``/clock`` under ``use_sim_time``, so a run is repeatable), one every 1 / ``rate`` seconds of that
clock (:class:`MasterStream`). Run it in an arm's namespace like a node::

    python -m ckcm_ros.tools.master_sim --ros-args -r __ns:=/left -r /clock:=/left/clock \
        -p use_sim_time:=true -p frame_prefix:=left/ -p rate:=500.0
"""

from __future__ import annotations

import math
import sys

import numpy as np
from geometry_msgs.msg import PoseStamped

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.trajectory import quintic
from ckcm_ros.ros import qos
from ckcm_ros.ros.convert import pose_stamped_to_msg
from ckcm_ros.ros.node import CkcmNode, guarded, run
from ckcm_ros.tools.master_params import PARAMS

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


class MasterStream:
    """The master path sampled on a clock: one sample every ``1 / rate`` seconds of that clock.

    The samples are stamped on the cadence ``t0 + k / rate``, ``t0`` the clock's time at the
    first; :meth:`samples` gives those that fell due since the last call. The node below calls it
    on its timer, the demo on each arm's simulated clock, which it reads when it looks
    (`ckcm_ros.tools.client.LatestClock`): then a call may cover several periods.
    """

    #: the most samples one call gives: after a longer gap only the newest are sent
    MAX_BURST = 10

    def __init__(self, center: np.ndarray, cfg: dict) -> None:
        self.center = np.asarray(center, dtype=float)
        self.cfg = cfg
        self.period_ns = int(round(1e9 / cfg["rate"]))
        self.t0: int | None = None
        self.next: int | None = None  # stamp of the next sample [ns]
        self.sent = 0

    def samples(self, now: int) -> list[tuple[int, np.ndarray]]:
        """The samples ``(stamp [ns], phi (6,))`` due at clock time ``now`` [ns], oldest first.

        Empty before the clock runs (``now`` 0); no stamp comes twice.
        """
        if now <= 0:
            return []
        if self.t0 is None:
            self.t0 = self.next = now
        assert self.next is not None
        if now < self.next:
            return []
        k = (now - self.next) // self.period_ns  # periods past the next stamp
        skip = max(0, k + 1 - self.MAX_BURST)
        stamps = self.next + self.period_ns * np.arange(skip, k + 1, dtype=np.int64)
        self.next = int(stamps[-1]) + self.period_ns
        self.sent += len(stamps)
        c = self.cfg
        path = master_path(
            (stamps - self.t0) * 1e-9,
            self.center,
            c["frequency"],
            c["fade"],
            tuple(c["scale"] * a for a in AMPLITUDE_POSITION),
            c["scale"] * AMPLITUDE_ROTATION,
        )
        return list(zip(stamps.tolist(), path, strict=True))


class MasterSimNode(CkcmNode):
    """Publishes the master path on ``master/pose`` at ``rate``, stamped with the node clock."""

    def __init__(self, **kwargs) -> None:
        super().__init__("master_sim", PARAMS, **kwargs)
        c = self.cfg
        center = (
            np.array(c["center"], dtype=float)
            if c["center"]
            else CkcmModel(self.machine).home_pose()
        )
        self.stream = MasterStream(center, dict(c))
        self.pub = self.create_publisher(PoseStamped, "master/pose", qos.INPUT)
        self.create_timer(1.0 / c["rate"], self.tick)

    def summary(self) -> dict:
        """Samples published so far."""
        return {"sent": self.stream.sent}

    @guarded("timer")
    def tick(self) -> None:
        """Publish the samples due at the node clock's time (nothing before the clock runs)."""
        for stamp, phi in self.stream.samples(self.get_clock().now().nanoseconds):
            self.pub.publish(pose_stamped_to_msg(stamp, self.base_frame, phi))

    def destroy_node(self) -> None:
        """Say how many samples went out (the demo's log shows it)."""
        print(f"master_sim: published {self.stream.sent} master/pose samples", file=sys.stderr)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the simulated master arm (console script ``ckcm_master_sim``); exits with its status."""
    raise SystemExit(run(MasterSimNode, args))


if __name__ == "__main__":
    main()
