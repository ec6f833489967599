"""The control policy: a single-layer network, 10 sensors to 4 motors (section 2.1.2).

A genome is the 40 synaptic weights, laid out as a ``(4, 10)`` matrix flattened
row-major: row ``m`` holds the weights from the inputs (touch x4, photo x5,
compass) to motor ``m`` (legs in :data:`prefevo.robot.model.LEG_NAMES` order).

Activation: ``tanh``. Each motor's output ``a`` in (-1, 1) sets its servo's target
angle ``a * 45 deg`` (the paper's joint range). There is no bias and no hidden
layer, as in the paper: rhythm comes from the tactile sensors' feedback. A robot
with a clock (``RobotParameters.clock_hz``, a departure from the paper) has two more
inputs after the compass, and 48 weights in a ``(4, 12)`` matrix.
"""

from __future__ import annotations

import numpy as np

from prefevo.robot.sensors import N_INPUTS

N_MOTORS = 4
N_WEIGHTS = N_MOTORS * N_INPUTS  # 40
WEIGHT_SCALE = 1.0
"""Random genomes draw each weight uniformly from [-WEIGHT_SCALE, WEIGHT_SCALE]."""


def validate_genomes(genomes: object, n_weights: int = N_WEIGHTS) -> np.ndarray:
    """Return ``genomes`` as a float64 ``(n, n_weights)`` array (40 weights for the
    paper's network), or raise ValueError saying why."""
    array = np.asarray(genomes, dtype=np.float64)
    if array.ndim == 1 and array.shape[0] == n_weights:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != n_weights:
        raise ValueError(
            f"genomes must have shape (n, {n_weights}) (one row of {n_weights} weights per "
            f"controller), got shape {array.shape}"
        )
    if array.shape[0] == 0:
        raise ValueError("genomes must hold at least one controller, got 0 rows")
    bad = ~np.isfinite(array)
    if bad.any():
        rows = sorted({int(r) for r in np.nonzero(bad)[0]})
        kind = "NaN" if np.isnan(array[bad]).any() else "infinite"
        raise ValueError(f"genomes hold {kind} weights in rows {rows[:10]}")
    return np.ascontiguousarray(array)


def random_genomes(rng: np.random.Generator, n: int, n_weights: int = N_WEIGHTS) -> np.ndarray:
    """``n`` random genomes, ``(n, n_weights)``, uniform in [-WEIGHT_SCALE, WEIGHT_SCALE]."""
    return rng.uniform(-WEIGHT_SCALE, WEIGHT_SCALE, size=(n, n_weights))


def motor_outputs(
    weights: np.ndarray,
    inputs: np.ndarray,
    out: np.ndarray | None = None,
    scratch: np.ndarray | None = None,
) -> np.ndarray:
    """Network outputs in (-1, 1): ``tanh(W x)``; ``(n, 4, 10), (n, 10) -> (n, 4)``.

    The weighted sum is accumulated input by input, in a fixed order (a cumulative
    sum is strictly sequential), so each robot's result is bit-identical whatever
    the batch it is computed in; a BLAS matrix product or numpy's pairwise ``sum``
    may change the order of the additions with the array's size. ``out`` and
    ``scratch`` (``(n, 4)`` and ``(n, 4, 10)``) spare the simulation loop its
    allocations; the values are the same with or without them.
    """
    products = np.multiply(weights, inputs[:, None, :], out=scratch)
    np.add.accumulate(products, axis=2, out=products)  # a cumulative sum, in place
    return np.tanh(products[:, :, -1], out=out)


def motor_outputs_reference(weights: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    """:func:`motor_outputs` written as the explicit loop it must equal bit for bit."""
    total = weights[:, :, 0] * inputs[:, 0, None]
    for j in range(1, inputs.shape[1]):
        total = total + weights[:, :, j] * inputs[:, j, None]
    return np.tanh(total)
