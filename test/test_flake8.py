"""ament_flake8 as ``ros2 pkg create`` generates it, configured to agree with ruff."""

import pytest
from ament_flake8.main import main_with_errors

from .lint_config import LINTED, REPO


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    argv = ["--config", str(REPO / "setup.cfg"), *(str(REPO / p) for p in LINTED)]
    rc, errors = main_with_errors(argv=argv)
    assert rc == 0, f"Found {len(errors)} code style errors / warnings:\n" + "\n".join(errors)
