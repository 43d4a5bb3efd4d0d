"""ament_pep257, as ``ros2 pkg create`` generates it, in the google convention ruff uses too."""

import pytest
from ament_pep257.main import main

from .lint_config import LINTED, REPO, docstring_ignores, ruff_config


@pytest.mark.linter
@pytest.mark.pep257
@pytest.mark.parametrize("path", LINTED)
def test_pep257(path):
    convention = ruff_config()["lint"]["pydocstyle"]["convention"]
    argv = ["--convention", convention, str(REPO / path)]
    ignores = docstring_ignores(path)
    if ignores:
        argv += ["--add-ignore", *ignores]
    assert main(argv=argv) == 0, f"Found code style errors / warnings in {path}"
