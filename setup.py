"""ament_python build of ckcm_ros: CKCM (Stewart-platform) end-effector nodes and tools."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ckcm_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/msg_examples", glob("msg_examples/*")),
    ],
    install_requires=["setuptools", "numpy", "numba", "PyYAML", "mcap", "matplotlib"],
    zip_safe=True,
    maintainer="ckcm_ros developers",
    maintainer_email="ckcm_ros@example.com",
    description="6-DOF closed-kinematic-chain end-effector (Nguyen & Pooran 1989) for ROS 2 Jazzy",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "kinematics_node = ckcm_ros.nodes.kinematics:main",
            "inverse_dynamics_node = ckcm_ros.nodes.inverse_dynamics:main",
            "actuator_sim_node = ckcm_ros.nodes.actuator_sim:main",
            "ckcm_arm = ckcm_ros.nodes.arm:main",
            "recorder = ckcm_ros.bag.recorder:main",
            "player = ckcm_ros.bag.player:main",
            "ckcm-demo = ckcm_ros.tools.demo:main",
            "ckcm-analyze = ckcm_ros.tools.analyze:main",
            "ckcm-paper = ckcm_ros.tools.paper:main",
            "ckcm-master-sim = ckcm_ros.tools.master_sim:main",
        ],
    },
)
