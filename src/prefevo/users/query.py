"""Which policy to show the user next (section 2.2.2). Strategies are pluggable.

* :class:`HighestPredictedScore` (the paper's): the population member with the
  highest predicted score that has not been shown before.
* :class:`QueryByCommittee`: the member on which a committee of user models,
  trained on the same preferences from different initial weights, disagrees most
  (largest standard deviation of their predictions).
* :class:`RandomUnseen`: a member drawn at random among those not shown before. Not
  the paper's: the instrument that tells whether the paper's choice, which shows
  what the model already rates highest, starves the model of contrast.
* :class:`UncertainAmongBest`: among the :data:`UNCERTAIN_POOL` best-scored members
  not shown before, the one the model is least sure of (a Gaussian process's standard
  deviation). Not the paper's: a query meant to teach the model where the search is
  going, rather than to confirm what it already rates highest.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from prefevo.users.registry import LearnedModel


class QueryStrategy(Protocol):
    def choose(self, features: np.ndarray, unseen: np.ndarray) -> int:
        """Index (into ``features``) of the policy to show; ``unseen`` masks candidates."""
        ...


class HighestPredictedScore:
    """The paper's query: the best-scored policy not shown before."""

    def __init__(self, model: LearnedModel) -> None:
        self.model = model

    def choose(self, features: np.ndarray, unseen: np.ndarray) -> int:
        return self.pick(self.model.predict(features), unseen)

    @staticmethod
    def pick(predicted: np.ndarray, unseen: np.ndarray) -> int:
        """Index of the highest of ``predicted`` scores among the ``unseen`` policies."""
        if not unseen.any():
            raise ValueError("every policy of the population has been shown already")
        return int(np.argmax(np.where(unseen, predicted, -np.inf)))


class QueryByCommittee:
    """Disagreement of a committee: the main model plus ``members`` trained alongside."""

    def __init__(self, model: LearnedModel, members: list[LearnedModel]) -> None:
        self.model = model
        self.members = members

    def train(self, inputs: np.ndarray, scores: np.ndarray, iterations: int) -> None:
        for member in self.members:
            member.train(inputs, scores, iterations)

    def choose(self, features: np.ndarray, unseen: np.ndarray) -> int:
        if not unseen.any():
            raise ValueError("every policy of the population has been shown already")
        predictions = np.stack([m.predict(features) for m in [self.model, *self.members]])
        disagreement = np.where(unseen, predictions.std(axis=0), -np.inf)
        return int(np.argmax(disagreement))


class RandomUnseen:
    """A member drawn uniformly among those not shown before."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def choose(self, features: np.ndarray, unseen: np.ndarray) -> int:
        del features  # the draw ignores what the policies did
        return self.pick(self.rng, unseen)

    @staticmethod
    def pick(rng: np.random.Generator, unseen: np.ndarray) -> int:
        """Index of a member drawn from ``rng`` among the ``unseen`` policies."""
        candidates = np.flatnonzero(unseen)
        if candidates.size == 0:
            raise ValueError("every policy of the population has been shown already")
        return int(rng.choice(candidates))


UNCERTAIN_POOL = 5
"""How many of the best-scored unseen members :class:`UncertainAmongBest` weighs."""


class UncertainAmongBest:
    """The most uncertain of the best-scored unseen members (needs ``predict_std``)."""

    @staticmethod
    def pick(
        predicted: np.ndarray, std: np.ndarray, unseen: np.ndarray, pool: int = UNCERTAIN_POOL
    ) -> int:
        """Index of the largest ``std`` among the ``pool`` highest ``predicted``
        scores of the ``unseen`` policies (ties: the better-scored, then the lower
        index)."""
        candidates = np.flatnonzero(unseen)
        if candidates.size == 0:
            raise ValueError("every policy of the population has been shown already")
        best = candidates[np.argsort(-predicted[candidates], kind="stable")[:pool]]
        return int(best[int(np.argmax(std[best]))])
