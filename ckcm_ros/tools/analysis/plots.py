"""PNG plots of ckcm_analyze (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ckcm_ros.model import CkcmParams  # noqa: E402
from ckcm_ros.model.names import FORCE_TERMS  # noqa: E402
from ckcm_ros.ros.vocabulary import Mode  # noqa: E402

from .data import ArmData  # noqa: E402
from .metrics import UNITS  # noqa: E402

_MODE_COLORS = {Mode.HOLD: "tab:gray", Mode.AUTONOMOUS: "tab:green", Mode.TELEOP: "tab:purple"}


def _mode_lines(axes, modes: list) -> None:
    """The kinematics node's mode changes as vertical lines, one legend entry per mode."""
    seen = set()
    for m in modes:
        if not m["node"].endswith("kinematics_node"):
            continue
        color = _MODE_COLORS.get(m["mode"], "black")
        for k, ax in enumerate(axes):
            label = f"mode -> {m['mode']}" if k == 0 and m["mode"] not in seen else None
            ax.axvline(m["t_s"], color=color, lw=0.8, ls="--", label=label)
        seen.add(m["mode"])


def _plain_axis(ax) -> None:
    """No offset or power-of-ten factor on the y axis: the tick labels are values in its unit."""
    ax.ticklabel_format(axis="y", style="plain", useOffset=False)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_tracking(track: dict, modes: list, title: str, path: Path) -> Path:
    """Position and orientation error over time, in the report's units; mode changes as lines."""
    (pu, ps), (ou, os_) = UNITS["position"], UNITS["orientation"]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    a1.plot(track["t"], track["position_error"] * ps, lw=0.8, label="position error")
    a1.set_ylabel(f"position error [{pu}]")
    a2.plot(
        track["t"],
        track["orientation_error"] * os_,
        lw=0.8,
        color="tab:orange",
        label="orientation error",
    )
    a2.set_ylabel(f"orientation error [{ou}]")
    a2.set_xlabel("setpoint stamp [s]")
    _mode_lines((a1, a2), modes)
    a1.set_title(f"{title}: tracking error (setpoint vs platform/pose, {track['method']})")
    for ax in (a1, a2):
        _plain_axis(ax)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


def plot_actuators(arm: ArmData, params: CkcmParams, t0: int, title: str, path: Path) -> Path:
    """Actuator lengths and speeds (command solid, measured state dashed) against their limits."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for key, style in (("command", "-"), ("state", "--")):
        s = arm.get(key)
        if s is None:
            continue
        t = (s.stamp - t0) / 1e9
        for i in range(6):
            label = f"act{i + 1}" if key == "command" or arm.get("command") is None else None
            a1.plot(t, s.values["position"][:, i], style, lw=0.8, color=colors[i], label=label)
            a2.plot(t, s.values["velocity"][:, i], style, lw=0.8, color=colors[i])
    for k, v in enumerate((params.l_min, params.l_max)):
        a1.axhline(v, color="red", lw=1, label="stroke limits" if k == 0 else None)
    for k, v in enumerate((-params.v_max, params.v_max)):
        a2.axhline(v, color="red", lw=1, label="speed limit" if k == 0 else None)
    a1.plot([], [], "k-", lw=0.8, label="command")
    if arm.get("state") is not None:
        a1.plot([], [], "k--", lw=0.8, label="measured state")
    a1.set_ylabel("length [m]")
    a2.set_ylabel("speed [m/s]")
    a2.set_xlabel("stamp [s]")
    a1.set_title(f"{title}: actuator lengths and speeds (command -, state --; limits red)")
    a1.legend(ncol=5, fontsize=7, loc="upper center", framealpha=0.8)
    a2.legend(fontsize=7, loc="upper right", framealpha=0.8)
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_forces(forces: dict, params: CkcmParams, title: str, path: Path) -> Path:
    """Force split (inertial, velocity, gravity, total) per actuator over time."""
    fig, axes = plt.subplots(2, 3, figsize=(11, 6), sharex=True)
    t, terms = forces["t"], forces["terms"]
    for i, ax in enumerate(axes.flat):
        for k, name in enumerate(FORCE_TERMS):
            ax.plot(t, terms[:, k, i], lw=1.2 if name == "total" else 0.8, label=name)
        if np.abs(terms[:, 3, i]).max() > 0.5 * params.f_max:
            for k, v in enumerate((-params.f_max, params.f_max)):
                ax.axhline(v, color="red", lw=1, label="force limit" if k == 0 else None)
        ax.set_title(f"act{i + 1}", fontsize=9)
        ax.grid(alpha=0.3)
        if i == 0 or len(ax.get_legend_handles_labels()[1]) > len(
            FORCE_TERMS
        ):  # the terms, + limits
            ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("force [N]")
    fig.suptitle(f"{title}: actuator force split (feedforward)")
    return _save(fig, path)


def plot_timing(tim: dict, title: str, path: Path) -> Path:
    """Histograms of the command period and of the latencies (publish times, see `timing`).

    Each histogram is one filled outline (``stairs``) rather than a bar per bin: 0.39 s against
    0.6 s for the figure, the analysis's most expensive plot.
    """
    lu, ls = UNITS["latency"]
    panels = [
        (k, v)
        for k, v in (
            ("command period", tim.get("command_period", {}).get("periods")),
            ("setpoint -> command", tim.get("setpoint_to_command", {}).get("samples")),
            ("master/pose -> command", tim.get("master_to_command", {}).get("samples")),
        )
        if v is not None and len(v)
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2), squeeze=False)
    for ax, (name, values) in zip(axes[0], panels, strict=True):
        counts, edges = np.histogram(np.asarray(values) * ls, bins=60)
        # the log axis shows no bar from 0: the outline stands on half a count
        ax.stairs(counts, edges, fill=True, baseline=0.5, label=f"{name} ({len(values)})")
        ax.set_xlabel(f"{name} [{lu}]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("count")
    fig.suptitle(f"{title}: loop timing ({tim.get('time_base', 'publish time')}s, wall clock)")
    return _save(fig, path)
