"""PNG plots of ckcm_analyze (matplotlib, Agg backend: no display needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ckcm_ros.model import CkcmParams  # noqa: E402

from .analysis_data import ArmData  # noqa: E402
from .analysis_metrics import FORCE_TERMS  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_tracking(track: dict, modes: list, title: str, path: Path) -> Path:
    """Position error [mm] and orientation error [mrad] over time; mode changes as vertical lines."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    a1.plot(track["t"], track["position_error"] * 1e3, lw=0.8)
    a1.set_ylabel("position error [mm]")
    a2.plot(track["t"], track["orientation_error"] * 1e3, lw=0.8, color="tab:orange")
    a2.set_ylabel("orientation error [mrad]")
    a2.set_xlabel("setpoint stamp [s]")
    for m in modes:
        for ax in (a1, a2):
            ax.axvline(m["t_s"], color="grey", lw=0.6, ls="--")
    a1.set_title(f"{title}: tracking error (setpoint vs platform/pose, {track['method']})")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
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
    for v in (params.l_min, params.l_max):
        a1.axhline(v, color="red", lw=1)
    for v in (-params.v_max, params.v_max):
        a2.axhline(v, color="red", lw=1)
    a1.set_ylabel("length [m]")
    a2.set_ylabel("speed [m/s]")
    a2.set_xlabel("stamp [s]")
    a1.set_title(f"{title}: actuator lengths and speeds (command -, state --; limits red)")
    a1.legend(ncol=6, fontsize=8, loc="best")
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
            for v in (-params.f_max, params.f_max):
                ax.axhline(v, color="red", lw=1)
        ax.set_title(f"act{i + 1}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("force [N]")
    fig.suptitle(f"{title}: actuator force split (feedforward)")
    return _save(fig, path)


def plot_timing(tim: dict, title: str, path: Path) -> Path:
    """Histograms of the command receive period and of the latencies."""
    panels = [(k, v) for k, v in (("command period", tim.get("command_period", {}).get("periods")),
                                  ("setpoint -> command", tim.get("setpoint_to_command", {}).get("samples")),
                                  ("master/pose -> command", tim.get("master_to_command", {}).get("samples")))
              if v is not None and len(v)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2), squeeze=False)
    for ax, (name, values) in zip(axes[0], panels):
        ax.hist(np.asarray(values) * 1e3, bins=60)
        ax.set_xlabel(f"{name} [ms]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("count")
    fig.suptitle(f"{title}: loop timing")
    return _save(fig, path)
