"""ament_python build of ckcm_ros: CKCM (Stewart-platform) end-effector nodes and tools."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ckcm_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    package_data={PACKAGE: ["py.typed"]},  # PEP 561: the annotations are for type checkers
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/msg_examples", glob("msg_examples/*")),
    ],
    # The Python dependencies at run time; requirements.txt and package.xml name the same
    # (test/test_packaging.py). rclpy and the messages come from ROS (package.xml), not from here.
    install_requires=[
        "setuptools",
        "numpy",
        "numba",
        "ruckig",
        "PyYAML",
        "mcap",
        "zstandard",
        "matplotlib",
    ],
    zip_safe=True,
    maintainer="ckcm_ros developers",
    maintainer_email="ckcm_ros@example.com",
    description="6-DOF closed-kinematic-chain end-effector (Nguyen & Pooran 1989) for ROS 2 Jazzy",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "ckcm_kinematics = ckcm_ros.nodes:kinematics_main",
            "ckcm_inverse_dynamics = ckcm_ros.nodes:inverse_dynamics_main",
            "ckcm_actuator_sim = ckcm_ros.nodes:actuator_sim_main",
            "ckcm_arm = ckcm_ros.nodes:arm_main",
            "ckcm_recorder = ckcm_ros.bag:recorder_main",
            "ckcm_player = ckcm_ros.bag.player:main",
            "ckcm_demo = ckcm_ros.tools.demo:main",
            "ckcm_analyze = ckcm_ros.tools.analysis.cli:main",
            "ckcm_paper = ckcm_ros.tools.paper.cli:main",
            "ckcm_master_sim = ckcm_ros.tools.master_sim:main",
            "ckcm_identify = ckcm_ros.tools.identify:main",
        ],
    },
)
