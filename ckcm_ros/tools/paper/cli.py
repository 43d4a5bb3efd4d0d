"""``ckcm_paper``: redo section 4 of Nguyen & Pooran (1989) with `ckcm_ros.model`, write a report.

    ckcm_paper --out DIR [--quick] [--samples N]
    python -m ckcm_ros.tools.paper --out DIR

Writes DIR/paper_reproduction.md and the figures DIR/paper/*.png (the committed copy lives in
docs/paper_reproduction.md and docs/paper/).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPORT_NAME = "paper_reproduction.md"
FIGURE_DIR = "paper"


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``ckcm_paper``."""
    parser = argparse.ArgumentParser(prog="ckcm_paper", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out", type=Path, required=True, help="output directory (created if missing)"
    )
    parser.add_argument(
        "--quick", action="store_true", help="reduced sweeps and sampling (for tests)"
    )
    parser.add_argument(
        "--samples",
        type=int,
        default=None,
        help="samples per path for the shares (default 2001, 401 with --quick)",
    )
    parser.add_argument("--no-plots", action="store_true", help="write the markdown only")
    return parser


def generate(
    out: Path, quick: bool = False, samples: int | None = None, plots: bool = True
) -> Path:
    """Run the study and write the report (and figures) into ``out``; returns the report path."""
    from .report import render
    from .study import run_study

    study = run_study(quick=quick, samples=samples)
    out.mkdir(parents=True, exist_ok=True)
    if plots:
        from .plots import write_figures

        write_figures(study, out / FIGURE_DIR)
    report = out / REPORT_NAME
    report.write_text(render(study), encoding="utf-8")
    return report


def main(argv: list[str] | None = None) -> int:
    """The ``ckcm_paper`` command: write the report; returns the exit code."""
    args = build_parser().parse_args(argv)
    if args.samples is not None and args.samples < 11:
        print("ckcm_paper: --samples must be at least 11", file=sys.stderr)
        return 2
    start = time.monotonic()
    report = generate(args.out, quick=args.quick, samples=args.samples, plots=not args.no_plots)
    print(f"ckcm_paper: wrote {report} in {time.monotonic() - start:.1f} s")
    return 0
