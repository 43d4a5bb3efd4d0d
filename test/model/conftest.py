"""Fixtures of the model tests: the paper's parameters, every model option, a seeded generator."""

import os

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel, CkcmParams

from .model_states import OPTIONS


@pytest.fixture
def params() -> CkcmParams:
    return CkcmParams.paper()


@pytest.fixture
def rng() -> np.random.Generator:
    """Seeded random generator.

    CKCM_TEST_SEED=<int> draws other random states (the tests must pass for any seed).
    """
    return np.random.default_rng(int(os.environ.get("CKCM_TEST_SEED", "20261214")))


@pytest.fixture(params=OPTIONS, ids=["-".join(o) for o in OPTIONS])
def option(request):
    """(link_model, platform_inertia) for every combination."""
    return request.param


@pytest.fixture
def model(params, option) -> CkcmModel:
    return CkcmModel(params, link_model=option[0], platform_inertia=option[1])
