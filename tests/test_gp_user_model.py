"""The Gaussian process user model (prefevo.users.gp): the user-model interface, its
learning from few policies, its uncertainty, and a trial that uses it."""

import numpy as np
import pytest
from scipy.stats import spearmanr

from prefevo.config import trial_config
from prefevo.run.lockstep import run_trial
from prefevo.users.gp import GaussianProcessUserModel
from prefevo.users.model import UserModelConfig
from prefevo.users.registry import learned_model
from prefevo.vocabulary import CONDITIONS, GP, LEARNED_CONDITIONS, ORACLE
from stored_trials import run_and_resume

GP_CONFIG = UserModelConfig(condition="gp")


def smooth_scores(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` policies of six inputs whose score is a smooth function of two of them
    (the other four are noise the model must learn to ignore)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 6))
    score = 1 / (1 + np.exp(-(1.5 * x[:, 0] - np.sin(x[:, 2]))))
    return x, score


def test_the_factory_gives_the_gp_and_the_grid_seeds_stay_theirs():
    assert isinstance(learned_model(GP_CONFIG, 1), GaussianProcessUserModel)
    assert GP in LEARNED_CONDITIONS and ORACLE not in LEARNED_CONDITIONS
    # a grid trial's seed depends on its condition's index: the new one goes last
    assert CONDITIONS[:5] == ("mlp", "linear", "no-compass", "oracle", GP)


def test_it_learns_a_smooth_score_from_thirty_two_policies():
    x, y = smooth_scores(232, seed=3)
    model = GaussianProcessUserModel(GP_CONFIG, seed=1)
    model.fit_scaling(x)
    assert (model.predict(x[:5]) == 0.5).all() and (model.predict_std(x[:5]) == 0.5).all()
    model.train(x[:32], y[:32], iterations=10)
    rho = spearmanr(model.predict(x[32:]), y[32:]).statistic
    assert rho > 0.85, rho
    # the relevant inputs get the short length scales (automatic relevance)
    scales = model.network.kernel_.k1.k2.length_scale
    assert max(scales[0], scales[2]) < min(scales[1], scales[3], scales[4], scales[5])


def test_it_is_deterministic_and_refits_only_on_new_data():
    x, y = smooth_scores(60, seed=4)
    first, second = (GaussianProcessUserModel(GP_CONFIG, seed=7) for _ in range(2))
    for model in (first, second):
        model.fit_scaling(x)
        model.train(x[:20], y[:20], iterations=5)
    assert first.predict(x).tobytes() == second.predict(x).tobytes()
    fitted = first.network
    first.train(x[:20], y[:20], iterations=5)  # the same answers: nothing to refit
    assert first.network is fitted and first.iterations == 10
    first.train(x[:21], y[:21], iterations=5)
    assert first.network is not fitted


def test_it_knows_where_it_has_not_seen_a_policy():
    x, y = smooth_scores(40, seed=5)
    model = GaussianProcessUserModel(GP_CONFIG, seed=1)
    model.fit_scaling(x)
    model.train(x, y, iterations=1)
    far = x[:5] + 25.0
    assert model.predict_std(far).min() > model.predict_std(x[:5]).max()


def test_bad_training_data_is_refused():
    model = GaussianProcessUserModel(GP_CONFIG, seed=1)
    model.fit_scaling(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="train"):
        model.train(np.zeros((3, 6)), np.zeros(2), iterations=1)


@pytest.mark.parametrize("variant", ["ppl", "fs-ppl"])
@pytest.mark.bit_exact
def test_a_trial_with_the_gp_user_model_runs_and_resumes_bit_for_bit(variant):
    config = trial_config(
        dict(
            variant=variant,
            user_model="gp",
            seed=5,
            generations=8,
            population=6,
            latency=5,
            train_after_round=5,
            query_interval=2,
            checkpoint_every=4,
            task={"steps": 60},
        )
    )
    whole, resumed = run_and_resume(config, at=4)
    assert whole.preferences, "the surrogate answered"
    assert resumed.final_genomes.tobytes() == whole.final_genomes.tobytes()
    assert [r.best_d_end for r in resumed.records] == [r.best_d_end for r in whole.records]


def test_the_uncertain_query_takes_the_least_sure_of_the_best_scored():
    from prefevo.users.query import UncertainAmongBest

    predicted = np.array([0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.95])
    std = np.array([0.1, 0.3, 0.2, 0.1, 0.1, 0.9, 0.05])
    unseen = np.array([True] * 6 + [False])
    # the best five unseen are 0..4; of them 1 is the least sure (5 is surer of
    # nothing but not among the best, and 6 was shown already)
    assert UncertainAmongBest.pick(predicted, std, unseen) == 1
    assert UncertainAmongBest.pick(predicted, std, unseen, pool=1) == 0
    with pytest.raises(ValueError, match="shown already"):
        UncertainAmongBest.pick(predicted, std, np.zeros(7, dtype=bool))


def test_a_trial_queries_by_the_gps_uncertainty_and_only_with_a_gp():
    from prefevo.errors import ConfigError

    base = dict(
        variant="fs-ppl", seed=6, generations=6, population=6, latency=5,
        train_after_round=5, query_interval=2, task={"steps": 60},
    )  # fmt: skip
    uncertain = run_trial(
        trial_config({**base, "user_model": "gp", "query_strategy": "uncertain-best"})
    )
    paper = run_trial(trial_config({**base, "user_model": "gp"}))
    assert uncertain.preferences and paper.preferences
    # the first two policies are drawn at random and the same; later ones differ
    assert uncertain.preferences[:3] == paper.preferences[:3]
    assert uncertain.preferences != paper.preferences
    with pytest.raises((ConfigError, ValueError), match="uncertain-best needs"):
        trial_config({**base, "user_model": "mlp", "query_strategy": "uncertain-best"})
