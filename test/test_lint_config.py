"""ruff (pyproject.toml) and ament_flake8 (setup.cfg [flake8]) check the same rules."""

import pytest

from .lint_config import codes, flake8_config, ruff_config

pytestmark = pytest.mark.unit


def test_same_line_length_and_docstring_convention():
    ruff, flake8 = ruff_config(), flake8_config()
    assert int(flake8["max-line-length"]) == ruff["line-length"] == 99  # ament_flake8's default
    assert flake8["docstring-convention"] == ruff["lint"]["pydocstyle"]["convention"]


def test_flake8_ignores_what_ruff_ignores():
    missing = set(ruff_config()["lint"]["ignore"]) - codes(flake8_config()["extend-ignore"])
    assert not missing, f"ruff ignores {sorted(missing)} but ament_flake8 checks them"


def test_same_per_file_ignores():
    ruff = {
        pattern.split("/")[0]: set(c)
        for pattern, c in ruff_config()["lint"]["per-file-ignores"].items()
    }
    flake8 = {}
    for line in flake8_config()["per-file-ignores"].strip().splitlines():
        pattern, listed = line.split(":", 1)
        flake8[pattern.strip().split("/")[0]] = codes(listed)
    assert flake8 == ruff


def test_plugins_outside_ruffs_rule_set_are_off():
    """ament_flake8 depends on plugins of code families ruff does not select: they must be off."""
    selected = set(ruff_config()["lint"]["select"])
    ignored = codes(flake8_config()["extend-ignore"])
    for family, plugin_codes in {
        "A": {"A"},
        "C4": {"C4"},
        "Q": {"Q000", "Q001", "Q002", "Q003"},
        "I1": {"I100", "I101"},
        "I2": {"I201", "I202"},
    }.items():
        assert family in selected or plugin_codes <= ignored, (
            f"flake8 plugin codes {family} are on"
        )
