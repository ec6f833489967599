"""search = "cma-es": CMA-ES behind AFPO's ask/tell seam, with the paper's qualities,
users and query schedule; reproducible, resumable and lockstep bit for bit."""

import numpy as np
import pytest

from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.run.lockstep import run_in_lockstep, run_trial
from prefevo.run.trial import Trial
from prefevo.search.afpo import AskTellError
from prefevo.search.cmaes import CMAConfig, CovarianceMatrixAdaptation
from test_trial import digest


def cma(variant="fs", **overrides):
    base = dict(
        variant=variant,
        search="cma-es",
        seed=5,
        generations=8,
        population=9,
        latency=5,
        train_after_round=5,
        query_interval=2,
        checkpoint_every=3,
        task={"steps": 100},
    )
    base.update(overrides)
    return trial_config(base)


def sphere(genomes):
    return -np.sum((genomes - 1.0) ** 2, axis=1)


def test_the_search_moves_its_mean_towards_the_better_samples():
    search = CovarianceMatrixAdaptation(CMAConfig(population=9), np.random.default_rng(1), 5)
    first = search.ask()
    assert first.shape == (9, 5) and np.array_equal(first[0], np.zeros(5))  # the mean first
    search.tell(sphere(first))
    for _ in range(60):
        search.tell(sphere(search.ask()))
    assert np.linalg.norm(search.mean - 1.0) < 0.05
    ids = search.ids.copy()
    search.ask()
    assert set(search.ids).isdisjoint(ids)  # every member is new each generation


def test_ask_and_tell_out_of_order_are_refused():
    search = CovarianceMatrixAdaptation(CMAConfig(population=5), np.random.default_rng(1), 3)
    with pytest.raises(AskTellError, match="without calling ask"):
        search.tell(np.zeros(5))
    search.ask()
    with pytest.raises(AskTellError, match="twice"):
        search.ask()
    with pytest.raises(ValueError, match="finite qualities"):
        search.tell(np.zeros(4))


def test_its_samples_come_from_the_trials_generator_not_numpys_global_one():
    """cma draws from numpy's global generator unless told otherwise: trials in lockstep
    would then share one stream. Here they draw from their own, and leave it alone."""
    before = np.random.get_state()[1].copy()  # noqa: NPY002 (the global state is the point)
    a = CovarianceMatrixAdaptation(CMAConfig(population=5), np.random.default_rng(3), 4).ask()
    assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002
    b = CovarianceMatrixAdaptation(CMAConfig(population=5), np.random.default_rng(3), 4).ask()
    assert np.array_equal(a, b)


def test_a_config_with_cma_es_names_it_and_one_without_keeps_its_stored_form():
    assert "search" not in trial_config({}).model_dump(mode="json")
    assert cma().model_dump(mode="json")["search"] == "cma-es"
    with pytest.raises(ConfigError, match="population of at least 3"):
        cma(population=2)


@pytest.mark.parametrize("variant", ["fs", "ppl", "fs-ppl"])
def test_a_cma_es_trial_runs_with_every_variant(variant):
    result = run_trial(cma(variant, user_model="oracle" if variant == "ppl" else "mlp"))
    assert len(result.records) == 8 and result.final_genomes.shape == (9, 40)
    if variant != "fs":
        assert result.preferences  # the user was shown its sampled members
        shown = {p["first"] for p in result.preferences} | {p["second"] for p in result.preferences}
        assert len(shown) >= 2


@pytest.mark.bit_exact
@pytest.mark.parametrize("variant", ["fs", "fs-ppl"])
def test_a_resumed_cma_es_trial_is_bit_identical(variant):
    config = cma(variant, generations=9)
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    for generation in (3, 6):
        assert digest(run_trial(config, resume_from=checkpoints[generation])) == digest(whole)
    assert digest(run_trial(config)) == digest(whole)
    assert digest(run_trial(cma(variant, generations=9, seed=6))) != digest(whole)


@pytest.mark.bit_exact
def test_cma_es_trials_in_lockstep_are_the_trials_alone():
    configs = [
        cma("fs", seed=1),
        cma("fs-ppl", seed=2),
        trial_config({"seed": 3, "generations": 8, "population": 9, "task": {"steps": 100}}),
    ]
    trials = [Trial(c) for c in configs]
    run_in_lockstep(trials)
    for config, trial in zip(configs, trials, strict=True):
        assert digest(trial.result()) == digest(run_trial(config))


def test_cma_es_with_fresh_starts():
    task = {"steps": 100, "evaluation_starts": 2, "start_noise_deg": 0.5, "fresh_starts": True}
    result = run_trial(cma("fs", task=task, generations=4))
    assert result.records[-1].evaluations == 4 * 9 * 2  # every member, every start
