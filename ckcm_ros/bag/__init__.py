"""Recording, replay and reading of rosbag2 MCAP bags (ckcm_recorder, ckcm_player)."""

from ckcm_ros.ros import signals


def recorder_main() -> None:
    """``ckcm_recorder``: the quiet stop from the first import on (`signals.start`)."""
    signals.start("ckcm_ros.bag.recorder")
