"""`colcon build` of the package produces a usable install space, and an executable runs from it.

What a ROS 2 user does on a real Jazzy machine::

    colcon build --base-paths <repo>
    . install/setup.sh            # setup.bash on a full ROS install; same hooks
    ros2 run ckcm_ros ckcm_kinematics --ros-args ...
    # = install/ckcm_ros/lib/ckcm_ros/ckcm_kinematics

The test builds into a temporary directory, checks every console script of setup.py is installed
into lib/ckcm_ros (setup.cfg's [install] install_scripts) and that the ament index knows the
package, then starts one executable in the environment of the sourced install space and checks that
it comes up in the ROS graph, reports on /diagnostics, and exits with status 0 on SIGINT.
"""

from __future__ import annotations

import ast
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
COLCON = Path(sys.executable).parent / "colcon"

pytestmark = pytest.mark.skipif(
    not COLCON.is_file(), reason="colcon is not installed next to the interpreter"
)


def console_scripts() -> list[str]:
    """Executable names declared in setup.py's entry_points.

    Read from the source (not from any build).
    """
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values, strict=True):
                if isinstance(k, ast.Constant) and k.value == "console_scripts":
                    return [ast.literal_eval(e).split("=")[0].strip() for e in v.elts]
    raise AssertionError("setup.py declares no console_scripts")


@pytest.fixture(scope="module")
def install(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("colcon")
    before = set(p.name for p in REPO.iterdir())
    cmd = [
        str(COLCON),
        "--log-base",
        str(tmp / "log"),
        "build",
        "--base-paths",
        str(REPO),
        "--build-base",
        str(tmp / "build"),
        "--install-base",
        str(tmp / "install"),
    ]
    res = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, f"colcon build failed:\n{res.stdout}\n{res.stderr}"
    assert "Finished <<< ckcm_ros" in res.stdout, res.stdout
    new = set(p.name for p in REPO.iterdir()) - before
    assert not new & {"build", "install", "log"}, f"colcon wrote into the source tree: {new}"
    return tmp / "install"


def sourced_env(install: Path, base: dict) -> dict:
    """The environment after `. install/setup.sh` (what `ros2 run` sees).

    Computed by the real script.
    """
    env = {k: v for k, v in base.items() if k not in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH")}
    out = subprocess.run(
        ["sh", "-c", f". {shlex.quote(str(install / 'setup.sh'))} && env -0"],
        env=env,
        capture_output=True,
        timeout=60,
        check=True,
    ).stdout
    return dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)


def test_install_layout(install):
    lib = install / "ckcm_ros" / "lib" / "ckcm_ros"
    scripts = console_scripts()
    assert {"ckcm_kinematics", "ckcm_inverse_dynamics", "ckcm_actuator_sim"} <= set(scripts)
    for exe in scripts:
        path = lib / exe
        assert path.is_file(), f"{path} missing (setup.cfg [install] install_scripts)"
        assert os.access(path, os.X_OK), f"{path} is not executable"
    share = install / "ckcm_ros" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "ckcm_ros").is_file()
    assert (share / "ckcm_ros" / "package.xml").is_file()
    for f in (REPO / "config").glob("*.yaml"):
        assert (share / "ckcm_ros" / "config" / f.name).is_file(), f"config/{f.name} not installed"
    for f in (REPO / "launch").glob("*.py"):
        assert (share / "ckcm_ros" / "launch" / f.name).is_file(), f"launch/{f.name} not installed"


def test_sourced_environment_uses_the_install_space(install, ros_env):
    env = sourced_env(install, ros_env)
    prefix = str(install / "ckcm_ros")
    assert prefix in env["AMENT_PREFIX_PATH"].split(os.pathsep)
    code = (
        "import ckcm_ros, ament_index_python.packages as p; print(ckcm_ros.__file__); "
        "print(p.get_package_share_directory('ckcm_ros'))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=install.parent,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    module, share = out.stdout.split()
    assert module.startswith(prefix), (
        f"ckcm_ros imported from {module}, not from the install space"
    )
    assert share == str(install / "ckcm_ros" / "share" / "ckcm_ros")


def test_executable_from_install_comes_up_and_stops_on_sigint(install, ros_env):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    env = sourced_env(install, ros_env)
    # compile the install's numba kernels into its cache first, as the README says to after a build
    # (a cold compile takes 20-30 s and is measured by bench/bench_model.py, not here)
    subprocess.run(
        [
            sys.executable,
            "-c",
            "import ckcm_ros.model.kernels, ckcm_ros.model.wire, "
            "ckcm_ros.model.payload_estimator; "
            "assert 'install' in ckcm_ros.model.__file__, ckcm_ros.model.__file__",
        ],
        env=env,
        cwd=install.parent,
        check=True,
        timeout=300,
    )
    share = install / "ckcm_ros" / "share" / "ckcm_ros"
    exe = install / "ckcm_ros" / "lib" / "ckcm_ros" / "ckcm_kinematics"
    cmd = [
        str(exe),
        "--ros-args",
        "-r",
        "__ns:=/colcon",
        "-p",
        "use_sim_time:=true",
        "--params-file",
        str(share / "config" / "ckcm_params.yaml"),
    ]
    if (share / "config" / "kinematics_node.yaml").is_file():
        cmd += ["--params-file", str(share / "config" / "kinematics_node.yaml")]
    proc = subprocess.Popen(
        cmd,
        env=env,
        cwd=install.parent,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("colcon_probe", context=ctx)
        executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        seen = []
        node.create_subscription(
            DiagnosticArray, "/diagnostics", lambda m: seen.extend(s.name for s in m.status), 10
        )
        deadline = time.monotonic() + 30.0
        in_graph = False
        while time.monotonic() < deadline and not (
            in_graph and any("kinematics_node" in n for n in seen)
        ):
            executor.spin_once(timeout_sec=0.1)
            in_graph = ("kinematics_node", "/colcon") in node.get_node_names_and_namespaces()
            assert proc.poll() is None, f"exited with {proc.returncode}:\n{proc.stdout.read()}"
        assert in_graph, "/colcon/kinematics_node never appeared in the graph"
        assert any("kinematics_node" in n for n in seen), (
            f"no /diagnostics from kinematics_node (saw {seen})"
        )
    finally:
        rclpy.shutdown(context=ctx)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    assert proc.returncode == 0, f"exit status {proc.returncode} after SIGINT:\n{out}"
    assert "Traceback" not in out, out
