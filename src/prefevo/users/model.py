"""Small neural user models (sections 2.2.1, 2.3 and 3), on scikit-learn's MLPRegressor.

A user model maps a policy's sensor read-outs to a predicted score c (eq. 4):

* inputs ``"half_and_end"`` (PPL): s1..s5 and the compass s6 at T/2 and at T, 12 inputs;
* inputs ``"half"`` (FS-PPL): the six values at T/2 only.

The conditions of Fig. 3: ``mlp`` (one hidden layer of three logistic units),
``linear`` (no hidden layer) and ``no-compass`` (the mlp with every compass input
replaced by the constant 1). Training is backpropagation (Adam, full batch) over
every policy shown so far, in bursts of epochs while the user considers a pair.
"""

from __future__ import annotations

import threading
import warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPRegressor

from prefevo.robot.evaluate import N_FEATURES, Behaviors
from prefevo.vocabulary import (
    CONDITIONS,
    LEARNED_CONDITIONS,
    ORACLE,
    PAPER_CONDITIONS,
    Condition,
    Inputs,
)

__all__ = [
    "CONDITIONS",
    "ORACLE",
    "PAPER_CONDITIONS",
    "Condition",
    "UserModel",
    "features",
]

QUIET_FIT = threading.Lock()
"""Held while a model trains with its ConvergenceWarning silenced (see train)."""

COMPASS_COLUMN = N_FEATURES - 1


@dataclass(frozen=True)
class UserModelConfig:
    """The user model's architecture and training."""

    condition: Condition = "mlp"
    hidden: int = 3
    """Hidden units of the mlp and no-compass conditions (paper: 3)."""
    learning_rate: float = 0.01
    """Adam's step size."""
    activation: Literal["logistic", "tanh", "relu"] = "logistic"
    standardize: bool = True
    """Feed each input as a z-score against the first generation's sensor values
    (fixed for the whole trial). Raw photosensor values differ between the legs by a
    few hundredths, which a small network only picks up after its weights have grown
    large; standardised, the differences that encode the robot's bearing are of
    order one. False feeds the raw values, as the paper's text does."""

    def __post_init__(self) -> None:
        if self.condition not in LEARNED_CONDITIONS:
            raise ValueError(
                f"condition must be one of {LEARNED_CONDITIONS}, got {self.condition!r}"
            )
        if not isinstance(self.hidden, int) or self.hidden < 1:
            raise ValueError(f"hidden must be a positive integer, got {self.hidden!r}")
        if not (self.learning_rate > 0 and np.isfinite(self.learning_rate)):
            raise ValueError(f"learning_rate must be positive, got {self.learning_rate!r}")


def features(behaviors: Behaviors, inputs: Inputs, condition: Condition) -> np.ndarray:
    """The model's input rows: ``(n, 6)`` for ``"half"``, ``(n, 12)`` for ``"half_and_end"``."""
    if inputs == "half":
        x = behaviors.sensors_half.copy()
    elif inputs == "half_and_end":
        x = np.hstack([behaviors.sensors_half, behaviors.sensors_end])
    else:
        raise ValueError(f"inputs must be 'half' or 'half_and_end', got {inputs!r}")
    if condition == "no-compass":
        x[:, COMPASS_COLUMN::N_FEATURES] = 1.0  # section 3: a constant 1 instead
    return x


class StandardizedInputs:
    """The input standardisation every learned user model shares (``config.standardize``):
    z-scores against the first generation's sensor values, fixed for the trial."""

    config: UserModelConfig
    _mean: np.ndarray | None
    _scale: np.ndarray | None

    def fit_scaling(self, reference_inputs: np.ndarray) -> None:
        """Fix the z-score of each input from ``reference_inputs`` (first generation)."""
        x = np.asarray(reference_inputs, dtype=np.float64)
        self._mean = x.mean(axis=0)
        spread = x.std(axis=0)
        # constant inputs (no-compass's 1s) keep unit scale: nothing to standardise
        self._scale = np.where(spread > 1e-9, spread, 1.0)

    def _prepare(self, inputs: np.ndarray) -> np.ndarray:
        x = np.asarray(inputs, dtype=np.float64)
        if not self.config.standardize:
            return x
        if self._mean is None or self._scale is None:
            raise RuntimeError("fit_scaling() must be called before a standardising model is used")
        return (x - self._mean) / self._scale


class UserModel(StandardizedInputs):
    """A trained-as-you-go regressor from sensor features to the user's score."""

    def __init__(self, config: UserModelConfig, seed: int) -> None:
        self.config = config
        hidden = () if config.condition == "linear" else (config.hidden,)
        self._net = MLPRegressor(
            hidden_layer_sizes=hidden,
            activation=config.activation,
            solver="adam",
            learning_rate_init=config.learning_rate,
            alpha=0.0,
            warm_start=True,
            shuffle=False,
            tol=0.0,
            n_iter_no_change=2**31 - 1,
            random_state=seed,
        )
        self.iterations = 0
        self.trained = False
        self._mean = self._scale = None  # StandardizedInputs: set by fit_scaling

    def train(self, inputs: np.ndarray, scores: np.ndarray, iterations: int) -> None:
        """Run ``iterations`` epochs of backpropagation on ``(inputs, scores)``."""
        if iterations < 1:
            return
        x = self._prepare(inputs)
        y = np.asarray(scores, dtype=np.float64)
        if x.ndim != 2 or y.shape != (x.shape[0],) or x.shape[0] == 0:
            raise ValueError(
                f"train() needs (n, d) inputs and (n,) scores, got {x.shape}, {y.shape}"
            )
        self._net.set_params(max_iter=iterations, batch_size=x.shape[0])
        # Training in bursts always ends at max_iter, which scikit-learn reports as a
        # ConvergenceWarning. warnings.catch_warnings swaps a process-wide filter
        # list, so two threads training at once (the web session's look-ahead runs)
        # could restore each other's filters and let the warning out: the lock keeps
        # one swap at a time.
        with QUIET_FIT, warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            self._net.fit(x, y)
        # scikit-learn appends every epoch's loss to loss_curve_ and, training in
        # bursts, the list would grow without end (megabytes in every checkpoint);
        # only its last value is used by later fits.
        self._net.loss_curve_ = self._net.loss_curve_[-1:]
        self.iterations += iterations
        self.trained = True

    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """Predicted scores, ``(n,)``; 0.5 (no opinion) for every policy before training."""
        if not self.trained:
            return np.full(np.asarray(inputs).shape[0], 0.5)
        x = self._prepare(inputs)
        return np.asarray(self._net.predict(x), dtype=np.float64).reshape(-1)

    @property
    def network(self) -> MLPRegressor:
        """The underlying scikit-learn estimator (for saving and explaining)."""
        return self._net
