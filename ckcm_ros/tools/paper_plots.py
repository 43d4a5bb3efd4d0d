"""PNG figures of the paper reproduction (matplotlib, Agg backend): the actuator-1 force terms along the
ellipse beside the published Tables 1-2, and the parameter studies of Figs 8-11 (one panel per link pair)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from .paper_data import TABLES  # noqa: E402
from .paper_study import LINK_MODELS, Study, SweepResult  # noqa: E402

#: PNG metadata without the matplotlib version, so that the files depend on the data only
_META = {"Software": None}
_TERMS = ("inertial", "velocity", "gravity", "total")
_STYLE = {"paper": "-", "point_mass": "--"}


def tables_figure(study: Study, path: Path) -> Path:
    """Actuator 1 along the path (speed reading, both link models) with the published rows as markers,
    time normalised by each path's duration."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, table in zip(axes, TABLES):
        for lm in LINK_MODELS:
            run = study.dense[(table.speed, "speed", lm)]
            s = run.times / run.duration
            for k, term in enumerate(_TERMS):
                ax.plot(s, getattr(run.forces, term)[:, 0], _STYLE[lm], color=f"C{k}", lw=1.2,
                        label=f"{term} ({lm})")
        pub = table.array
        for k, term in enumerate(_TERMS):
            ax.plot(pub[:, 0] / table.duration, pub[:, k + 1], "o", color=f"C{k}", mfc="none",
                    label=f"{term} (paper)")
        ax.set_title(f"{table.name}: Vmax = {100 * table.speed:g} cm/s, actuator 1")
        ax.set_xlabel("t / T  (ours: T from Vmax; paper: T as printed)")
        ax.set_ylabel("force [N]")
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=6.5, ncol=3, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata=_META)
    plt.close(fig)
    return path


def sweep_figure(result: SweepResult, base_value: float, path: Path) -> Path:
    """Fig 8-11 style: peak abs(tau) of links (1, 2), (3, 4), (5, 6) against the parameter."""
    spec = result.spec
    x = result.values * spec.scale
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharey=False)
    for pair, ax in enumerate(axes):
        for offset in (0, 1):
            i = 2 * pair + offset
            for lm in LINK_MODELS:
                ax.plot(x[result.valid], result.peaks[lm][result.valid, i], _STYLE[lm], marker=".",
                        color=f"C{offset}", label=f"link {i + 1} ({lm})")
        for xv in x[~result.valid]:
            ax.axvline(xv, color="0.6", lw=4, alpha=0.3)
        ax.axvline(base_value * spec.scale, color="k", ls=":", lw=1)
        ax.set_title(f"Fig {spec.figure}{'abc'[pair]}: links {2 * pair + 1} and {2 * pair + 2}")
        ax.set_xlabel(spec.label, fontsize=8)
        ax.set_ylabel("peak |actuating force| [N]")
        finite = np.concatenate([result.peaks[lm][result.valid].ravel() for lm in LINK_MODELS])
        if finite.size and np.max(finite) > 10.0 * np.min(finite):
            ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{spec.claim} (ellipse eq 55 at 17 cm/s; dotted: eq 58; grey: outside the workspace)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata=_META)
    plt.close(fig)
    return path


def write_figures(study: Study, out: Path) -> list[Path]:
    """All figures into ``out``; returns their paths in report order."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [tables_figure(study, out / "tables_actuator1.png")]
    for result in study.sweeps:
        base = getattr(study.params, result.spec.field)
        paths.append(sweep_figure(result, base, out / f"fig{result.spec.figure}_{result.spec.field}.png"))
    return paths
