"""Launch both CKCM slave-arm end-effectors on a real ROS 2 Jazzy install.

Not needed in the venv set-up.

    ros2 launch ckcm_ros ckcm.launch.py                       # arms left and right
    ros2 launch ckcm_ros ckcm.launch.py arms:=left            # one arm
    ros2 launch ckcm_ros ckcm.launch.py record:=/tmp/run1     # also record everything
                                                              # (ckcm_recorder -o /tmp/run1 -a)

Per arm, the three nodes run in namespace ``/<arm>`` with their own simulated clock
``/<arm>/clock``, frames ``<arm>/ckcm_base`` / ``<arm>/ckcm_payload`` and the params files from the
package's share directory (``share/ckcm_ros/config/ckcm_params.yaml`` + ``<node>.yaml``): exactly
what ``ckcm_demo`` starts, because both take the start-up of a node from
:func:`ckcm_ros.ros.startup.node_spec`.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ckcm_ros.ros.startup import NODES, node_spec
from launch import LaunchDescription


def arm_nodes(arm: str, config: Path) -> list:
    """The three Node actions of one arm."""
    nodes = []
    for name in NODES:
        spec = node_spec(arm, name, config=config)
        nodes.append(
            Node(
                package="ckcm_ros",
                executable=spec.executable,
                namespace=spec.namespace,
                remappings=list(spec.remappings),
                parameters=[str(f) for f in spec.params_files] + [spec.parameters],
                output="screen",
                emulate_tty=True,
            )
        )
    return nodes


def _setup(context, *args, **kwargs) -> list:
    config = Path(get_package_share_directory("ckcm_ros")) / "config"
    arms = LaunchConfiguration("arms").perform(context).replace(",", " ").split()
    actions = [a for arm in arms for a in arm_nodes(arm, config)]
    bag = LaunchConfiguration("record").perform(context)
    if bag:
        actions.append(
            Node(
                package="ckcm_ros",
                executable="ckcm_recorder",
                arguments=["-o", bag, "-a"],
                output="screen",
            )
        )
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "arms",
                default_value="left right",
                description="arm namespaces, separated by spaces or commas",
            ),
            DeclareLaunchArgument(
                "record",
                default_value="",
                description="bag directory to record every topic into (empty: no recording)",
            ),
            OpaqueFunction(function=_setup),
        ]
    )
