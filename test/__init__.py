"""Tests of ckcm_ros; a package, so that helpers import as modules (``from .harness import X``)."""
