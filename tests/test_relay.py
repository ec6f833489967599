"""FS-PPL as a relay (TrialConfig.combine = "relay") and a surrogate that prefers by
eq. 5 (TrialConfig.fs_ppl_prefers): instruments beyond the paper."""

import json

import numpy as np
import pytest

import prefevo.run.trial as trial_module
from prefevo.cli.main import main
from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.run.lockstep import run_trial
from prefevo.run.trial import Trial
from prefevo.run.trial_state import fs_ppl_quality
from prefevo.variants import FS, FS_PPL, PPL, trial_variant
from test_stop_streak import small as streak_trial
from test_trial import digest


def small(**overrides):
    """test_stop_streak's small FS-PPL oracle trial, as a relay, resumable twice."""
    return streak_trial(
        **{"generations": 10, "checkpoint_every": 4, "combine": "relay", **overrides}
    )


def test_the_relay_is_the_score_alone_before_the_stop_and_fitness_alone_after():
    fitness, score = np.array([0.2, 0.6, 0.4]), np.array([1.4, 0.3, -0.2])
    before = fs_ppl_quality(fitness, score, "relay")
    after = fs_ppl_quality(fitness, score, "relay", user_stopped=True)
    assert before.tolist() == [1.0, 0.3, 0.0]  # c lies in [0, 1] (eq. 4)
    assert after.tolist() == fitness.tolist()
    assert fs_ppl_quality(fitness, score, "product", user_stopped=True).tolist() == [0.2, 0.18, 0]


def run_with_passes(config, from_generation):
    """Run ``config``; every robot gets past the barrier from ``from_generation`` on
    (never: None), so that the surrogate stops when the test says."""
    trial = Trial(config)
    qualities = []
    while not trial.done:
        behaviors = trial_module.evaluate(trial.ask(), trial.config.task, trial.config.robot)
        behaviors.max_y[:] = 0.0
        if from_generation is not None and trial.generation >= from_generation:
            behaviors.max_y[:] = 3.5
        trial.tell(behaviors)
        fitness = trial.population.fitness.copy()  # the population changes in place
        scores = trial._predict(trial.seen.as_behaviors())
        qualities.append((trial.user_stopped_at, trial.search.qualities.copy(), fitness, scores))
    return trial, qualities


@pytest.mark.parametrize("search", ["afpo", "cma-es"])
def test_a_relay_trial_selects_by_the_score_then_by_fitness(search):
    trial, generations = run_with_passes(small(search=search), from_generation=5)
    assert trial.user_stopped_at is not None
    assert any(stopped is None for stopped, *_ in generations)
    for stopped, quality, fitness, scores in generations:
        expected = fitness if stopped is not None else np.clip(scores, 0.0, 1.0)
        np.testing.assert_array_equal(quality, expected)


def test_a_relay_whose_user_never_stops_is_ppl_with_fs_ppls_user():
    trial, generations = run_with_passes(small(), from_generation=None)
    assert trial.user_stopped_at is None
    for _, quality, fitness, scores in generations:
        np.testing.assert_array_equal(quality, np.clip(scores, 0.0, 1.0))
        assert not np.array_equal(quality, fitness)


def test_only_fs_ppl_takes_the_eq_5_surrogate():
    assert trial_variant("fs-ppl") is FS_PPL  # the paper's eq. 8
    assert trial_variant("fs", "edge_and_end") is FS
    assert trial_variant("ppl", "edge_and_end") is PPL
    eq5 = trial_variant("fs-ppl", "edge_and_end")
    assert (eq5.surrogate_rule, eq5.model_inputs) == ("edge_and_end", "half_and_end")
    assert (eq5.uses_fitness, eq5.uses_user, eq5.user_stops_past_barrier) == (True, True, True)


def test_fs_ppls_eq_5_surrogate_answers_by_eq_5_and_its_model_reads_t_too():
    config = small(fs_ppl_prefers="edge_and_end", user_model="mlp", combine="product")
    trial = Trial(config)
    assert trial.user.rule == "edge_and_end"
    trial.step()
    behaviors = trial.population.as_behaviors()
    assert trial._features(behaviors).shape[1] == 12  # T/2 and T, as PPL's model
    assert Trial(small(user_model="mlp")).user.rule == "edge"


def test_the_papers_surrogate_keeps_the_stored_form_and_the_other_is_stored():
    assert "fs_ppl_prefers" not in small().model_dump()
    stored = small(fs_ppl_prefers="edge_and_end").model_dump(mode="json")
    assert stored["fs_ppl_prefers"] == "edge_and_end"
    assert trial_config(stored).fs_ppl_prefers == "edge_and_end"
    with pytest.raises(ConfigError, match="fs_ppl_prefers"):
        small(fs_ppl_prefers="end")


@pytest.mark.bit_exact
def test_a_resumed_relay_trial_with_the_eq_5_surrogate_is_bit_identical():
    # every robot moves past y = 0: the user stops after six generations, between the
    # two checkpoints, so that one resume starts with the user answering, one after
    config = small(
        fs_ppl_prefers="edge_and_end",
        user_model="mlp",
        stop_rule="any",
        stop_after_passes=6,
        task={"steps": 100, "cleared_y": 0.0},
    )
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert sorted(checkpoints) == [4, 8]
    assert whole.user_stopped_at == 5
    for generation in (4, 8):
        assert digest(run_trial(config, resume_from=checkpoints[generation])) == digest(whole)
    restored = Trial.restore(checkpoints[4], config)
    assert restored.variant.model_inputs == "half_and_end"


def test_the_trial_command_takes_the_relay_and_the_eq_5_surrogate(capsys):
    argv = ["trial", "--variant", "fs-ppl", "--user-model", "oracle", "--seed", "3"]
    argv += ["--generations", "3", "--population", "6", "--json", "--combine", "relay"]
    assert main([*argv, "--fs-ppl-prefers", "edge_and_end"]) == 0
    assert json.loads(capsys.readouterr().out)["generations"] == 3
    with pytest.raises(SystemExit) as refused:
        main([*argv, "--fs-ppl-prefers", "end"])
    assert refused.value.code == 2
    assert "invalid choice: 'end'" in capsys.readouterr().err


# --- a handover at a fixed budget (TrialConfig.stop_at_generation) --------------------


def test_a_fixed_budget_stops_the_user_at_its_generation_whatever_it_saw():
    """No robot gets past the barrier, so the stop rule never stops the user; the budget
    does, at generation 5: no answer after it, the relay's quality fitness alone from it."""
    trial, generations = run_with_passes(small(stop_at_generation=5), from_generation=None)
    assert trial.user_stopped_at == 5
    assert trial.user.active  # the surrogate itself never stopped
    assert max(p.generation for p in trial.preferences.history) < 5
    assert [r.user_active for r in trial.records] == [True] * 5 + [False] * 5
    for generation, (stopped, quality, fitness, scores) in enumerate(generations):
        expected = fitness if generation >= 5 else np.clip(scores, 0.0, 1.0)
        assert stopped == (5 if generation >= 5 else None)
        np.testing.assert_array_equal(quality, expected)


def test_the_stop_rule_still_stops_the_user_before_the_budget():
    earlier = run_with_passes(small(stop_at_generation=8), from_generation=2)[0]
    assert earlier.user_stopped_at is not None and earlier.user_stopped_at < 8
    assert not earlier.user.active
    same = run_with_passes(small(), from_generation=2)[0]
    assert earlier.user_stopped_at == same.user_stopped_at


def test_a_fixed_budget_leaves_ppl_and_the_stored_form_alone():
    ppl = run_with_passes(small(variant="ppl", stop_at_generation=3), from_generation=None)[0]
    assert ppl.user_stopped_at is None
    assert max(p.generation for p in ppl.preferences.history) >= 3
    assert "stop_at_generation" not in small().model_dump()
    stored = small(stop_at_generation=150).model_dump(mode="json")
    assert trial_config(stored).stop_at_generation == 150
    with pytest.raises(ConfigError, match="stop_at_generation"):
        small(stop_at_generation=-1)


@pytest.mark.bit_exact
def test_a_relay_resumed_across_its_fixed_budget_is_bit_identical():
    config = small(stop_at_generation=6)
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert whole.user_stopped_at == 6
    for generation in (4, 8):
        assert digest(run_trial(config, resume_from=checkpoints[generation])) == digest(whole)


def test_the_trial_command_takes_a_fixed_budget(capsys):
    argv = ["trial", "--variant", "fs-ppl", "--user-model", "oracle", "--seed", "3"]
    argv += ["--generations", "4", "--population", "6", "--json", "--combine", "relay"]
    assert main([*argv, "--stop-at-generation", "2"]) == 0
    assert json.loads(capsys.readouterr().out)["user_stopped_at"] == 2
    assert main([*argv, "--stop-at-generation", "-1"]) == 2
    err = capsys.readouterr().err
    assert "stop_at_generation" in err and "Traceback" not in err


def test_a_stop_outside_a_query_round_requalifies_every_member():
    """stop_rule = "any" stops the user between query rounds: AFPO's members older
    than this generation then need fitness as their quality too, not their old score."""
    config = small(
        stop_rule="any", stop_after_passes=5, query_interval=3,
        task={"steps": 100, "cleared_y": 0.0},
    )  # fmt: skip
    trial = Trial(config)
    while trial.user_stopped_at is None:
        trial.step()
    assert trial.user_stopped_at % 3 != 0  # between two rounds
    np.testing.assert_array_equal(trial.search.qualities, trial.population.fitness)
