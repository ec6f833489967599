"""The ensemble user model (prefevo.users.ensemble): the user-model interface, its
members' mean and spread, and trials that predict and query by it."""

import numpy as np
import pytest
from scipy.stats import spearmanr

from prefevo.config import trial_config
from prefevo.users.ensemble import HIDDEN, MEMBERS, EnsembleUserModel
from prefevo.users.model import UserModelConfig
from prefevo.users.registry import learned_model
from prefevo.vocabulary import CONDITIONS, ENSEMBLE, LEARNED_CONDITIONS, UNCERTAIN_CONDITIONS
from stored_trials import run_and_resume

CONFIG = UserModelConfig(condition="ensemble")


def smooth_scores(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 6))
    return x, 1 / (1 + np.exp(-(1.5 * x[:, 0] - np.sin(x[:, 2]))))


def trained(x: np.ndarray, y: np.ndarray, seed: int = 1, epochs: int = 600) -> EnsembleUserModel:
    model = EnsembleUserModel(CONFIG, seed=seed)
    model.fit_scaling(x)
    model.train(x, y, iterations=epochs)
    return model


def test_the_factory_gives_the_ensemble_and_the_grid_seeds_stay_theirs():
    model = learned_model(CONFIG, 1)
    assert isinstance(model, EnsembleUserModel)
    assert len(model.members) == MEMBERS
    assert all(m.network.hidden_layer_sizes == (HIDDEN,) for m in model.members)
    assert ENSEMBLE in LEARNED_CONDITIONS and ENSEMBLE in UNCERTAIN_CONDITIONS
    # a grid trial's seed depends on its condition's index: the new one goes last
    assert CONDITIONS[:5] == ("mlp", "linear", "no-compass", "oracle", "gp")
    assert CONDITIONS[-1] == ENSEMBLE


def test_it_predicts_its_members_mean_and_spread():
    x, y = smooth_scores(64, seed=3)
    model = EnsembleUserModel(CONFIG, seed=2)
    model.fit_scaling(x)
    assert (model.predict(x[:4]) == 0.5).all() and (model.predict_std(x[:4]) == 0.5).all()
    model.train(x[:32], y[:32], iterations=200)
    each = np.stack([m.predict(x) for m in model.members])
    np.testing.assert_allclose(model.predict(x), each.mean(axis=0))
    np.testing.assert_allclose(model.predict_std(x), each.std(axis=0))
    # the members start from different weights, so they differ
    assert model.predict_std(x).min() > 0
    assert model.iterations == 200 and all(m.iterations == 200 for m in model.members)


def test_it_learns_a_smooth_score_and_doubts_what_it_has_not_seen():
    x, y = smooth_scores(232, seed=4)
    model = trained(x[:32], y[:32])
    rho = spearmanr(model.predict(x[32:]), y[32:]).statistic
    assert rho > 0.6, rho
    far = x[:8] + 20.0
    assert np.median(model.predict_std(far)) > 3 * np.median(model.predict_std(x[:8]))


def test_it_is_deterministic_and_its_seed_matters():
    x, y = smooth_scores(40, seed=5)
    first, again, other = trained(x, y, 7, 50), trained(x, y, 7, 50), trained(x, y, 8, 50)
    assert first.predict(x).tobytes() == again.predict(x).tobytes()
    assert first.predict(x).tobytes() != other.predict(x).tobytes()


@pytest.mark.parametrize("strategy", ["highest-score", "uncertain-best"])
@pytest.mark.bit_exact
def test_a_trial_with_the_ensemble_runs_and_resumes_bit_for_bit(strategy):
    config = trial_config(
        dict(
            variant="fs-ppl",
            user_model="ensemble",
            query_strategy=strategy,
            seed=5,
            generations=8,
            population=6,
            latency=5,
            train_after_round=5,
            query_interval=2,
            checkpoint_every=4,
            task={"steps": 60},
        )  # fmt: skip
    )
    whole, resumed = run_and_resume(config, at=4)
    assert whole.preferences, "the surrogate answered"
    assert resumed.final_genomes.tobytes() == whole.final_genomes.tobytes()
    assert [r.best_d_end for r in resumed.records] == [r.best_d_end for r in whole.records]
