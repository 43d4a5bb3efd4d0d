"""Shared test helpers of the model tests: the model options and random valid states."""

import itertools

import numpy as np

from ckcm_ros.model import CkcmModel

LINK_MODELS = ("paper", "point_mass")
PLATFORM_INERTIAS = ("paper", "body")
OPTIONS = list(itertools.product(LINK_MODELS, PLATFORM_INERTIAS))
#: gravity along -z_B, and a base tilted by the slave arm (not along any axis, |g| = 9.81)
GRAVITIES = {
    "down": (0.0, 0.0, -9.81),
    "tilted": tuple(9.81 * np.array([0.3, -0.2, -0.9327379053088815])),
}


def random_poses(
    model: CkcmModel, rng: np.random.Generator, n: int, pos: float = 0.08, ang: float = 0.15
) -> np.ndarray:
    """N poses around home, uniformly within +-pos [m] and +-ang [rad].

    All of them pass check_workspace.
    """
    home = model.home_pose()
    out = []
    while len(out) < n:
        cand = home + rng.uniform(-1.0, 1.0, (4 * n, 6)) * np.array([pos] * 3 + [ang] * 3)
        out.extend(cand[model.check_workspace(cand).ok])
    return np.array(out[:n])


def random_rates(rng: np.random.Generator, n: int, lin: float, rot: float) -> np.ndarray:
    """N rate vectors with Gaussian entries of scale lin (translation) and rot (Euler angles)."""
    return rng.normal(size=(n, 6)) * np.array([lin] * 3 + [rot] * 3)
