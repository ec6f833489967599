"""The oracle user model: the surrogate's criterion on eq. 4's scale."""

import json

import numpy as np
import pytest

from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.run.trial import Trial
from prefevo.users.oracle import OracleModel


def test_untrained_oracle_has_no_opinion():
    assert OracleModel("edge").predict(np.array([1.0, 2.0]), np.zeros(2)).tolist() == [0.5, 0.5]


def test_oracle_interpolates_the_shown_scores_in_the_criterion():
    oracle = OracleModel("edge")  # eq. 8: dEdge alone
    oracle.fit(np.array([3.0, 1.0, 2.0]), np.zeros(3), np.array([0.0, 1.0, 0.5]))
    d_edge = np.array([1.0, 1.5, 2.0, 2.75, 0.2, 9.0])
    assert oracle.predict(d_edge, np.full(6, 99.0)).tolist() == [1.0, 0.75, 0.5, 0.125, 1.0, 0.0]


def test_ppl_oracle_reads_eq_5_and_equal_criteria_share_their_mean_score():
    oracle = OracleModel("edge_and_end")
    # criteria (dEdge + dEnd) / 2: 1, 1, 3
    oracle.fit(np.array([1.0, 0.0, 2.0]), np.array([1.0, 2.0, 4.0]), np.array([1.0, 0.5, 0.0]))
    assert oracle.predict(np.array([1.0, 2.0]), np.array([1.0, 2.0])).tolist() == [0.75, 0.375]


def small(variant, **overrides):
    raw = dict(
        variant=variant,
        user_model="oracle",
        seed=3,
        generations=10,
        population=8,
        latency=5,
        train_after_round=5,
        query_interval=2,
        task={"steps": 100},
    )
    raw.update(overrides)
    return trial_config(raw)


@pytest.mark.parametrize("variant", ["ppl", "fs-ppl"])
def test_oracle_trial_gives_each_shown_policy_its_eq_4_score(variant):
    trial = Trial(small(variant))
    while not trial.done:
        trial.step()
    shown = trial.shown.policies
    assert len(shown) >= 3
    c = trial.preferences.scores()
    predicted = trial.model.predict(
        np.array([p.d_edge for p in shown]), np.array([p.d_end for p in shown])
    )
    np.testing.assert_allclose(predicted, c, rtol=0, atol=1e-12)
    # the stored trial carries the oracle's qualities: fs-ppl multiplies them with eq. 1
    assert trial.result().records[-1].best_model_score <= 1.0


@pytest.mark.bit_exact
def test_oracle_trial_is_reproducible():
    a, b = Trial(small("fs-ppl")), Trial(small("fs-ppl"))
    for trial in (a, b):
        while not trial.done:
            trial.step()
    assert a.result().final_genomes.tobytes() == b.result().final_genomes.tobytes()


def test_oracle_has_no_committee():
    with pytest.raises(ConfigError, match="no committee"):
        small("fs-ppl", query_strategy="committee")


def test_explain_refuses_an_oracle_trial(tmp_path):
    from prefevo.analysis.explain.procedure import load_user_model
    from prefevo.run.driver import register_single_trial, run_stored_trial
    from prefevo.store import Store, StoreError

    config = small("fs-ppl", generations=3, task={"steps": 60})
    with Store(tmp_path / "r.db") as store:
        trial_id = register_single_trial(store, config)
        run_stored_trial(store, trial_id)
        with pytest.raises(StoreError, match="oracle user model: it learned nothing"):
            load_user_model(store, trial_id)


def test_policy_noise_is_a_standard_normal_fixed_per_policy():
    from prefevo.users.oracle import policy_noise

    d_edge, d_end = np.linspace(0.0, 5.0, 20_000), np.linspace(1.0, 2.0, 20_000)
    z = policy_noise(d_edge, d_end, key=7)
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1.0) < 0.03
    assert np.array_equal(policy_noise(d_edge[::-1], d_end[::-1], key=7), z[::-1])
    assert not np.array_equal(policy_noise(d_edge, d_end, key=8), z)
    assert not np.array_equal(policy_noise(d_edge, d_end[::-1], key=7), z)


def test_a_noisy_oracle_fits_the_shown_exactly_and_misranks_others():
    shown_edge = np.array([3.0, 1.0, 2.0, 4.0])
    c = np.array([1 / 3, 1.0, 2 / 3, 0.0])
    noisy = OracleModel("edge", noise=1.0, key=3)
    noisy.fit(shown_edge, np.zeros(4), c)
    # each shown policy keeps its own score c: its error is the same when predicted
    np.testing.assert_allclose(noisy.predict(shown_edge, np.zeros(4)), c, rtol=0, atol=1e-12)
    d_edge = np.linspace(0.5, 4.5, 200)
    exact = OracleModel("edge")
    exact.fit(shown_edge, np.zeros(4), c)
    assert np.all(np.diff(exact.predict(d_edge, np.zeros(200))) <= 0)  # monotone in dEdge
    assert np.any(np.diff(noisy.predict(d_edge, np.zeros(200))) > 0)  # no longer


def test_oracle_noise_is_left_out_of_the_stored_config_when_zero():
    with pytest.raises(ConfigError, match="oracle_noise"):
        small("fs-ppl", oracle_noise=-1.0)
    assert "oracle_noise" not in small("fs-ppl").model_dump_json()  # stored as before
    noisy = small("fs-ppl", oracle_noise=0.5)
    assert json.loads(noisy.model_dump_json())["oracle_noise"] == 0.5


def test_a_noisy_oracle_trial_reproduces_and_differs_from_the_exact_one():
    runs = [Trial(small("fs-ppl", oracle_noise=n)) for n in (2.0, 2.0, 0.0)]
    for trial in runs:
        while not trial.done:
            trial.step()
    noisy, again, exact = (t.result().final_genomes.tobytes() for t in runs)
    assert noisy == again and noisy != exact


def test_an_oracle_that_reads_the_criterion_scores_every_policy_by_it_from_the_start():
    oracle = OracleModel("edge", reads="criterion")
    d_edge = np.array([0.0, 1.0, 3.0])
    assert oracle.predict(d_edge, np.zeros(3)).tolist() == [1.0, 0.5, 0.25]  # untrained
    oracle.fit(np.array([3.0, 1.0]), np.zeros(2), np.array([0.0, 1.0]))  # answers: ignored
    assert oracle.predict(d_edge, np.zeros(3)).tolist() == [1.0, 0.5, 0.25]
    ppl = OracleModel("edge_and_end", reads="criterion")  # eq. 5's (dEdge + dEnd) / 2
    assert ppl.predict(np.array([1.0]), np.array([3.0])).tolist() == [1.0 / 3.0]


def test_a_criterion_oracle_trial_ranks_its_population_by_the_criterion():
    trial = Trial(small("ppl", oracle_reads="criterion"))
    while not trial.done:
        trial.step()
    seen = trial.population
    expected = 1.0 / (1.0 + (seen.d_edge + seen.d_end) / 2.0)
    np.testing.assert_array_equal(trial.search.qualities, expected)
    stored = small("ppl", oracle_reads="criterion").model_dump()
    assert stored["oracle_reads"] == "criterion"
    assert "oracle_reads" not in small("ppl").model_dump()  # the stored form of before


def test_an_oracle_pickled_before_reads_existed_fits_eq_4():
    old = OracleModel("edge")
    del old.__dict__["reads"]
    assert old.predict(np.array([1.0]), np.zeros(1)).tolist() == [0.5]
