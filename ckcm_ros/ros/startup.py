"""What is started for one arm: executables, ``--ros-args``, params files (no process, no rclpy).

One description of a node's start-up serves the launch file (``launch/ckcm.launch.py``) and the
process manager :mod:`ckcm_ros.tools.procs` (``ckcm_demo``, the node tests, the benchmarks)::

    <bin>/ckcm_kinematics --ros-args -r __ns:=/left -r /clock:=/left/clock \
        -p use_sim_time:=true -p frame_prefix:=left/ --params-file <config>/ckcm_params.yaml \
        --params-file <config>/kinematics_node.yaml

A node is named by its ROS node name (``kinematics_node``: the name in the graph and of its params
file ``config/kinematics_node.yaml``); :data:`EXECUTABLES` gives the console script that runs it.
``<config>`` is the package's share directory ``share/ckcm_ros/config`` when the package is in the
ament index, otherwise the repository's ``config/``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

#: The three nodes of one arm by node name, in start order (the simulation owns the clock: first).
NODES: tuple[str, ...] = ("actuator_sim_node", "inverse_dynamics_node", "kinematics_node")
#: The console script (``ros2 run ckcm_ros <executable>``) of each node and the simulated master.
EXECUTABLES: dict[str, str] = {
    "actuator_sim_node": "ckcm_actuator_sim",
    "inverse_dynamics_node": "ckcm_inverse_dynamics",
    "kinematics_node": "ckcm_kinematics",
    "master_sim": "ckcm_master_sim",
}
#: The composed executable of one arm: the three nodes in one process (ckcm_ros.nodes.arm).
ARM_EXECUTABLE = "ckcm_arm"


def config_dir() -> Path:
    """``share/ckcm_ros/config`` if ckcm_ros is in the ament index, else the repository's one."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            share = Path(get_package_share_directory("ckcm_ros")) / "config"
            if (share / "ckcm_params.yaml").is_file():
                return share
        except (PackageNotFoundError, OSError):  # not indexed, or no AMENT_PREFIX_PATH at all
            pass
    except ImportError:
        pass
    repo = Path(__file__).resolve().parents[2] / "config"
    if (repo / "ckcm_params.yaml").is_file():
        return repo
    raise FileNotFoundError(
        "cannot find ckcm_params.yaml: ckcm_ros is neither in the ament index nor in a source tree"
    )


def _ros_value(value) -> str:
    """A parameter value in the YAML syntax ``-p name:=value`` takes."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_ros_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


@dataclass(frozen=True)
class NodeSpec:
    """How one node of one arm is started: one description for command line and launch file."""

    executable: str
    namespace: str  #: "/left", or "" for the root namespace
    remappings: tuple[tuple[str, str], ...]  #: (from, to), e.g. ("/clock", "/left/clock")
    params_files: tuple[Path, ...]  #: ckcm_params.yaml, then <node>.yaml if it exists
    parameters: dict  #: -p overrides, applied after the files

    def ros_args(self) -> list[str]:
        """``--ros-args`` exactly as ``ros2 run ckcm_ros <exe> --ros-args ...`` takes them."""
        args = ["--ros-args"]
        if self.namespace:
            args += ["-r", f"__ns:={self.namespace}"]
        for src, dst in self.remappings:
            args += ["-r", f"{src}:={dst}"]
        for f in self.params_files:
            args += ["--params-file", str(f)]
        for name, value in self.parameters.items():
            args += ["-p", f"{name}:={_ros_value(value)}"]
        return args


def node_spec(
    arm: str,
    node: str,
    params: Mapping[str, object] | None = None,
    config: Path | None = None,
    sim_time: bool = True,
) -> NodeSpec:
    """The start-up of ``node`` in ``/<arm>``, with clock ``/<arm>/clock`` and frames ``<arm>/``.

    An empty ``arm`` means no namespace and no frame prefix.
    """
    config = config_dir() if config is None else Path(config)
    files = [config / "ckcm_params.yaml"]
    if (config / f"{node}.yaml").is_file():
        files.append(config / f"{node}.yaml")
    parameters: dict = {"use_sim_time": sim_time}
    if arm:
        parameters["frame_prefix"] = f"{arm}/"
    parameters.update(params or {})
    return NodeSpec(
        EXECUTABLES[node],
        f"/{arm}" if arm else "",
        (("/clock", f"/{arm}/clock"),) if arm else (),
        tuple(files),
        parameters,
    )


def shared_node_parameters(files: Iterable[Path]) -> dict[str, dict[str, object]]:
    """{node: {name: value}} for every parameter that more than one node params file sets.

    The node files are ``/**`` files (they apply to any node that declares a name), so in one
    process a name two nodes declare (``link_model``: the controller's and the plant's) would reach
    both from the last file; :func:`composed_spec` gives those to their own node.
    """
    import yaml

    values: dict[str, dict] = {}
    for f in files:
        node = Path(f).stem
        doc = yaml.safe_load(Path(f).read_text()) or {}
        values[node] = {}
        for key, section in doc.items():  # ``/**`` and the sections of this node, in file order
            if key == "/**" or str(key).rstrip("/").rsplit("/", 1)[-1] == node:
                values[node].update((section or {}).get("ros__parameters", {}))
    counts: dict[str, int] = {}
    for params in values.values():
        for name in params:
            counts[name] = counts.get(name, 0) + 1
    return {
        node: {k: v for k, v in params.items() if counts[k] > 1} for node, params in values.items()
    }


def composed_spec(
    arm: str,
    params: Mapping[str, Mapping[str, object]] | None = None,
    config: Path | None = None,
    sim_time: bool = True,
) -> NodeSpec:
    """The start-up of ``ckcm_arm``: the machine's and the three nodes' params files.

    The names several nodes share, and every ``params[node]`` override, must reach their own node
    only. Without a namespace they become ``-p <node>:<name>:=value`` (rcl's node-specific form);
    rcl does not apply that form to a node in a namespace, so there they go into one more params
    file, loaded last, with a section per node under its full name (``/<arm>/<node>:``), written
    once into the temporary directory (`overrides_file`).
    """
    specs = [node_spec(arm, n, None, config, sim_time) for n in NODES]
    files = tuple(dict.fromkeys(f for spec in specs for f in spec.params_files))
    parameters = dict(specs[0].parameters)
    node_files = [f for f in files if f.stem in NODES]
    per_node: dict[str, dict[str, object]] = {}
    for source in (shared_node_parameters(node_files), params or {}):
        for node, overrides in source.items():
            per_node.setdefault(node, {}).update(overrides)
    per_node = {node: values for node, values in per_node.items() if values}
    if arm and per_node:
        files = (*files, overrides_file(arm, per_node))
    else:
        for node, overrides in per_node.items():
            parameters.update({f"{node}:{name}": value for name, value in overrides.items()})
    return NodeSpec(ARM_EXECUTABLE, specs[0].namespace, specs[0].remappings, files, parameters)


def overrides_file(arm: str, per_node: Mapping[str, Mapping[str, object]]) -> Path:
    """A params file with a ``/<arm>/<node>:`` section per node.

    It is named by its content, so that the same start-up writes it once.
    """
    import hashlib
    import tempfile

    import yaml

    text = yaml.safe_dump(
        {f"/{arm}/{node}": {"ros__parameters": dict(values)} for node, values in per_node.items()},
        sort_keys=True,
    )
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f"ckcm_ros-{os.getuid()}" / f"{arm}-{digest}.yaml"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return path


def arm_ros_args(
    arm: str,
    node: str,
    params: Mapping[str, object] | None = None,
    config: Path | None = None,
    sim_time: bool = True,
) -> list[str]:
    """The ``--ros-args`` of ``node`` in namespace ``/<arm>`` (see :func:`node_spec`)."""
    return node_spec(arm, node, params, config, sim_time).ros_args()
