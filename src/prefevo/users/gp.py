"""A Gaussian process user model: a learner made for the few policies a person is shown.

Beyond the paper, whose user model is a 6-3-1 network (:mod:`prefevo.users.model`).
From the ~30 policies a trial shows by generation 300 that network ranks the loop's
policies at a Spearman of 0.1 - 0.5 while the search needs about 0.9
(docs/measurements/learning-gap.md); a Gaussian process is the standard learner for
a smooth function seen at a few dozen points. It takes the same inputs (the six
sensor values at T/2 for FS-PPL, at T/2 and T for PPL, standardised as the
network's are), the same targets (eq. 4's scores) and the same interface, so the
trial, the query strategy, the checkpoints and ``prefevo explain`` use it unchanged.

The kernel is scikit-learn's ``ConstantKernel * RBF(length_scale per input) +
WhiteKernel``: an automatic-relevance length scale for each input, so that the
inputs that do not tell the score apart are ignored, and a noise term, since eq. 4's
scores of a tournament are noisy. The hyperparameters are fitted by maximising the
log marginal likelihood (L-BFGS-B from the kernel's defaults, then from
``restarts`` draws of the trial's seed): deterministic for a seed, as the trial
needs. It refits whenever the shown policies or their scores change; a burst of
"epochs" with the same data changes nothing. Besides the mean it predicts its
standard deviation (:meth:`GaussianProcessUserModel.predict_std`), the uncertainty a
query strategy can ask by.
"""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from prefevo.users.model import QUIET_FIT, StandardizedInputs, UserModelConfig

#: Length scales and the noise level are searched within these bounds (on inputs in
#: z-scores and scores in [0, 1], normalised by the regressor).
LENGTH_SCALE_BOUNDS = (1e-2, 1e3)
NOISE_BOUNDS = (1e-6, 1.0)
RESTARTS = 2
"""Restarts of the marginal-likelihood search from random hyperparameters."""


class GaussianProcessUserModel(StandardizedInputs):
    """The :class:`prefevo.users.model.UserModel` interface on a Gaussian process."""

    def __init__(self, config: UserModelConfig, seed: int) -> None:
        self.config = config
        self.seed = int(seed)
        self.iterations = 0
        self.trained = False
        self._gp: GaussianProcessRegressor | None = None
        self._fitted_on: tuple[bytes, bytes] | None = None
        self._mean = self._scale = None  # StandardizedInputs: set by fit_scaling

    def _kernel(self, n_inputs: int) -> object:
        return ConstantKernel(1.0, (1e-3, 1e3)) * RBF(
            np.ones(n_inputs), LENGTH_SCALE_BOUNDS
        ) + WhiteKernel(1e-2, NOISE_BOUNDS)

    def train(self, inputs: np.ndarray, scores: np.ndarray, iterations: int) -> None:
        """Fit the process to ``(inputs, scores)``, hyperparameters by marginal
        likelihood; with the same data as the last fit, only count the iterations."""
        if iterations < 1:
            return
        x = self._prepare(inputs)
        y = np.asarray(scores, dtype=np.float64)
        if x.ndim != 2 or y.shape != (x.shape[0],) or x.shape[0] == 0:
            raise ValueError(
                f"train() needs (n, d) inputs and (n,) scores, got {x.shape}, {y.shape}"
            )
        key = (x.tobytes(), y.tobytes())
        if key != self._fitted_on:
            gp = GaussianProcessRegressor(
                kernel=self._kernel(x.shape[1]),
                normalize_y=True,
                n_restarts_optimizer=RESTARTS,
                random_state=self.seed,
            )
            # a bound reached is an answer, not a fault; the lock as UserModel.train's
            with QUIET_FIT, warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                gp.fit(x, y)
            self._gp, self._fitted_on = gp, key
        self.iterations += iterations
        self.trained = True

    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """Predicted scores, ``(n,)``; 0.5 (no opinion) for every policy before training."""
        if self._gp is None:
            return np.full(np.asarray(inputs).shape[0], 0.5)
        return np.asarray(self._gp.predict(self._prepare(inputs)), dtype=np.float64).reshape(-1)

    def predict_std(self, inputs: np.ndarray) -> np.ndarray:
        """The process's standard deviation of each prediction, ``(n,)`` (in score
        units; 0.5 before training: knowing nothing)."""
        if self._gp is None:
            return np.full(np.asarray(inputs).shape[0], 0.5)
        _, std = self._gp.predict(self._prepare(inputs), return_std=True)
        return np.asarray(std, dtype=np.float64).reshape(-1)

    @property
    def network(self) -> GaussianProcessRegressor | None:
        """The fitted scikit-learn estimator (None before training)."""
        return self._gp
