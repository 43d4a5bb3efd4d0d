"""PNG figures of the paper reproduction (matplotlib, Agg backend).

The actuator-1 force terms along the ellipse beside the published Tables 1-2, and the parameter
studies of Figs 8-11 (one panel per link pair).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # noqa: E402

from ckcm_ros.model.names import FORCE_TERMS  # noqa: E402

from .data import TABLES  # noqa: E402
from .study import LINK_MODELS, SINGULAR_SPAN, Study, SweepResult  # noqa: E402

#: PNG metadata without the matplotlib version, so that the files depend on the data only
_META = {"Software": None}
_STYLE = {"paper": "-", "point_mass": "--"}


def tables_figure(study: Study, path: Path) -> Path:
    """Actuator 1 along the path (speed reading, both link models) beside the published rows.

    One row per table: ours on the left (gravity dashed and thick under the total, so that it shows
    where the two coincide), the paper's rows on the right on their own scale, the dynamic terms
    (inertial, velocity products) in the middle on theirs; time normalised by each path's duration;
    the legend below the panels.
    """
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.2))
    width = {"gravity": 3.0, "total": 1.2, "inertial": 1.2, "velocity": 1.2}
    for row, table in zip(axes, TABLES, strict=True):
        static, dynamic, paper = row
        for lm in LINK_MODELS:
            run = study.dense[(table.speed, "speed", lm)]
            s = run.times / run.duration
            for k, term in enumerate(FORCE_TERMS):
                ax = dynamic if term in ("inertial", "velocity") else static
                style = (0, (4, 2)) if term == "gravity" and lm == "paper" else _STYLE[lm]
                ax.plot(
                    s,
                    getattr(run.forces, term)[:, 0],
                    ls=style,
                    color=f"C{k}",
                    lw=width[term],
                    alpha=0.6 if term == "gravity" else 1.0,
                    label=f"{term}, ours ({lm} links)",
                )
        pub = table.array
        for k, term in enumerate(FORCE_TERMS):
            paper.plot(
                pub[:, 0] / table.duration,
                pub[:, k + 1],
                "o-",
                color=f"C{k}",
                mfc="none",
                lw=0.6,
                label=f"{term}, paper (as printed)",
            )
        for ax, what in (
            (static, "ours: gravity and total"),
            (dynamic, "ours: inertial and velocity products"),
            (paper, f"paper: {table.name} as printed"),
        ):
            ax.set_title(
                f"{table.name} (Vmax = {100 * table.speed:g} cm/s), actuator 1 - {what}",
                fontsize=8,
            )
            ax.set_xlabel("t / T  (ours: T from Vmax; paper: T as printed)", fontsize=8)
            ax.set_ylabel("force [N]", fontsize=8)
            ax.grid(True, alpha=0.3)
    handles, labels = [], []
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7.5, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.savefig(path, dpi=110, metadata=_META)
    plt.close(fig)
    return path


def sweep_figure(result: SweepResult, base_value: float, path: Path) -> Path:
    """Fig 8-11 style: peak abs(tau) of links (1, 2), (3, 4), (5, 6) against the parameter.

    Fixed time (thick) and re-timed (thin), both link models, on one logarithmic y scale for the
    three panels; the values outside the workspace shaded grey, the span around an architecture
    singularity red, eq (58) dotted.
    """
    spec = result.spec
    x = result.values * spec.scale
    ok = result.valid
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.4), sharey=True)
    step = float(np.min(np.diff(np.sort(x)))) if x.size > 1 else 1.0
    for pair, ax in enumerate(axes):
        for offset in (0, 1):
            i = 2 * pair + offset
            for lm in LINK_MODELS:
                ax.plot(
                    x[ok],
                    result.peaks_fixed[lm][ok, i],
                    _STYLE[lm],
                    marker=".",
                    lw=2.0,
                    color=f"C{offset}",
                    label=f"link {i + 1}, fixed time ({lm})",
                )
                ax.plot(
                    x[ok],
                    result.peaks[lm][ok, i],
                    _STYLE[lm],
                    lw=0.8,
                    alpha=0.7,
                    color=f"C{offset + 2}",
                    label=f"link {i + 1}, re-timed ({lm})",
                )
        for k, xv in enumerate(x[~ok]):
            ax.axvspan(
                xv - step / 2,
                xv + step / 2,
                color="0.6",
                alpha=0.35,
                label="outside the workspace" if k == 0 else None,
            )
        if np.isfinite(result.singular):
            sx, span = result.singular * spec.scale, SINGULAR_SPAN * spec.scale
            ax.axvspan(
                sx - span,
                sx + span,
                color="red",
                alpha=0.12,
                label=f"singular: {spec.field} = {spec.singular_with} +-{span:g} {spec.unit}",
            )
        ax.axvline(base_value * spec.scale, color="k", ls=":", lw=1, label="eq (58)")
        ax.set_title(
            f"Fig {spec.figure}{'abc'[pair]}: links {2 * pair + 1} and {2 * pair + 2}", fontsize=9
        )
        ax.set_xlabel(spec.label, fontsize=8)
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 3.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        lo, hi = x[0] - step / 2, x[-1] + step / 2
        if np.isfinite(result.singular):  # show the whole marked span
            lo, hi = min(lo, sx - span), max(hi, sx + span)
        ax.set_xlim(lo, hi)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, loc="best")
    axes[0].set_ylabel("peak |actuating force| [N]")
    fig.suptitle(
        f"Fig {spec.figure}: {spec.claim} (ellipse eq 55; fixed time: the design point's duration "
        "at 17 cm/s; re-timed: peak actuator speed 17 cm/s)",
        fontsize=9,
    )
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
        paths.append(
            sweep_figure(result, base, out / f"fig{result.spec.figure}_{result.spec.field}.png")
        )
    return paths
