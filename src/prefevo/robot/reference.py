"""The shipped reference controller: one that walks around the barrier to the light.

Found by ``scripts/find_reference.py`` (CMA-ES on dEdge + dEnd); it shows that the
calibrated robot can solve the paper's task within T = 1000 control steps.
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from prefevo.robot.controller import validate_genomes


def reference_genome() -> np.ndarray:
    """The reference controller's 40 weights, ``(40,)``."""
    return _shipped("reference_controller.npy")


def barrier_genome() -> np.ndarray:
    """The barrier controller's 40 weights, ``(40,)``: the best fitness-only CMA-ES
    found, which walks into the barrier (eq. 1's local optimum)."""
    return _shipped("barrier_controller.npy")


def _shipped(name: str) -> np.ndarray:
    with resources.files("prefevo.data").joinpath(name).open("rb") as f:
        return validate_genomes(np.load(f, allow_pickle=False))[0]
