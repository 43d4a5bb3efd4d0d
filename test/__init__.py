"""Tests of ckcm_ros; a package so that the helpers import as modules (``from .harness import Arm``)."""
