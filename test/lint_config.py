"""The lint configuration as data: ruff's (pyproject.toml) and ament_flake8's (setup.cfg [flake8]).

The ament lint tests take their arguments from here, so that ament_flake8, ament_pep257 and ruff
check the same rules with the same exclusions (test/test_lint_config.py checks that the two files
agree).
"""

from __future__ import annotations

import configparser
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: What the linters check: the package, the tests, the benchmarks, the launch file and setup.py.
LINTED = ("ckcm_ros", "test", "bench", "launch", "setup.py")


def ruff_config() -> dict:
    """``[tool.ruff]`` of pyproject.toml."""
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["ruff"]


def flake8_config() -> dict[str, str]:
    """``[flake8]`` of setup.cfg."""
    cfg = configparser.ConfigParser()
    cfg.read(REPO / "setup.cfg")
    return dict(cfg["flake8"])


def codes(text: str) -> set[str]:
    """The codes of a flake8 list option (comma separated, comments on their own lines)."""
    lines = (ln.split("#", 1)[0] for ln in text.splitlines())
    return {c.strip() for ln in lines for c in ln.split(",") if c.strip()}


def docstring_ignores(path: str) -> list[str]:
    """The pydocstyle codes ruff ignores for files under ``path`` (global and per-file ignores)."""
    lint = ruff_config()["lint"]
    ignored = [c for c in lint.get("ignore", []) if c.startswith("D")]
    for pattern, extra in lint.get("per-file-ignores", {}).items():
        if pattern.split("/", 1)[0] == path.split("/", 1)[0]:
            ignored += [c for c in extra if c.startswith("D")]
    return sorted(set(ignored))
