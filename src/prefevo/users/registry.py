"""The one place that knows every learned user model.

The paper's networks (:class:`prefevo.users.model.UserModel`: 6-3-1, linear, no
compass), the Gaussian process (:mod:`prefevo.users.gp`) and the ensemble
(:mod:`prefevo.users.ensemble`) share one interface; this module imports them all, and
none of them imports it back, so that adding a model touches only its own module and
this one.
"""

from __future__ import annotations

from prefevo.users.ensemble import EnsembleUserModel
from prefevo.users.gp import GaussianProcessUserModel
from prefevo.users.model import UserModel, UserModelConfig
from prefevo.vocabulary import ENSEMBLE, GP

__all__ = ["LearnedModel", "learned_model"]

LearnedModel = UserModel | GaussianProcessUserModel | EnsembleUserModel
"""A user model that learns from the answers, of any kind."""


def learned_model(config: UserModelConfig, seed: int) -> LearnedModel:
    """The user model of ``config.condition``: the paper's networks (:class:`UserModel`),
    the Gaussian process (:class:`GaussianProcessUserModel`) or the ensemble
    (:class:`EnsembleUserModel`), all with the same interface."""
    if config.condition == GP:
        return GaussianProcessUserModel(config, seed)
    if config.condition == ENSEMBLE:
        return EnsembleUserModel(config, seed)
    return UserModel(config, seed)
