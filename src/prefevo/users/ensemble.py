"""An ensemble user model: several small networks whose disagreement is their doubt.

Beyond the paper, whose user model is one 6-3-1 network (:mod:`prefevo.users.model`).
:data:`MEMBERS` networks of one hidden layer of :data:`HIDDEN` units, each the
paper's kind of network (scikit-learn's MLPRegressor, logistic units, Adam, trained
in the same bursts of epochs on the same standardised inputs and eq. 4 scores),
differ only in their initial weights, each drawn from its own seed spawned from the
trial's. The model predicts their mean, which averages away what one network's
initialisation makes up between the few policies shown, and their standard
deviation (:meth:`EnsembleUserModel.predict_std`), the uncertainty a query strategy
can ask by (a deep ensemble, Lakshminarayanan et al. 2017; query by committee uses
the same disagreement to choose, with the paper's single network to predict).

Wider hidden layers than the paper's three units, because an ensemble's members
must each be able to fit the scores; their spread, where no shown policy constrains
them, is what makes the mean cautious there.
"""

from __future__ import annotations

import numpy as np

from prefevo.users.model import UserModel, UserModelConfig

MEMBERS = 5
"""Networks in the ensemble."""
HIDDEN = 16
"""Hidden units of each member (the paper's network has 3)."""


class EnsembleUserModel:
    """The :class:`prefevo.users.model.UserModel` interface on :data:`MEMBERS` networks
    (each member standardises its inputs itself, as the paper's network does)."""

    def __init__(self, config: UserModelConfig, seed: int) -> None:
        self.config = config
        self.seed = int(seed)
        member_config = UserModelConfig(
            condition="mlp",
            hidden=HIDDEN,
            learning_rate=config.learning_rate,
            activation=config.activation,
            standardize=config.standardize,
        )
        # one seed per member, spawned from the trial's model seed (never seed + i,
        # which would make two trials' members share networks)
        seeds = np.random.SeedSequence(self.seed).generate_state(MEMBERS)
        self.members = [UserModel(member_config, int(s)) for s in seeds]
        self.iterations = 0
        self.trained = False

    def fit_scaling(self, reference_inputs: np.ndarray) -> None:
        """Fix every member's z-scores (the same for all) from the first generation."""
        for member in self.members:
            member.fit_scaling(reference_inputs)

    def train(self, inputs: np.ndarray, scores: np.ndarray, iterations: int) -> None:
        """Run ``iterations`` epochs of backpropagation on every member."""
        if iterations < 1:
            return
        for member in self.members:
            member.train(inputs, scores, iterations)
        self.iterations += iterations
        self.trained = True

    def _predictions(self, inputs: np.ndarray) -> np.ndarray:
        return np.stack([member.predict(inputs) for member in self.members])

    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """The members' mean predicted score, ``(n,)``; 0.5 for every policy before
        training."""
        if not self.trained:
            return np.full(np.asarray(inputs).shape[0], 0.5)
        return np.asarray(self._predictions(inputs).mean(axis=0))

    def predict_std(self, inputs: np.ndarray) -> np.ndarray:
        """The members' standard deviation of each prediction, ``(n,)`` (0.5 before
        training: knowing nothing, as the Gaussian process's)."""
        if not self.trained:
            return np.full(np.asarray(inputs).shape[0], 0.5)
        return np.asarray(self._predictions(inputs).std(axis=0))

    @property
    def network(self) -> list[object]:
        """The members' scikit-learn estimators."""
        return [member.network for member in self.members]
