"""The final robot chosen from validation starts (``final_choice_starts``,
prefevo.run.final_choice): beside the paper's choice by the stored dEnd."""

from __future__ import annotations

import numpy as np
import pytest

from prefevo.analysis.report.held_out import trial_outcomes
from prefevo.errors import ConfigError
from prefevo.run.driver import register_single_trial
from prefevo.run.final_choice import VALIDATION_SEED, final_robot_index, validation_d_ends
from prefevo.run.lockstep import run_trial
from prefevo.run.robustness import ROBUST_DEGREES, ROBUST_STARTS, start_angles
from prefevo.store import Store
from test_trial import digest, small


def test_the_validation_starts_are_not_the_held_out_ones():
    held_out = start_angles(ROBUST_STARTS, ROBUST_DEGREES)
    validation = start_angles(ROBUST_STARTS, ROBUST_DEGREES, seed=VALIDATION_SEED)
    assert not np.isin(validation, held_out).any()
    assert np.abs(validation).max() <= np.radians(ROBUST_DEGREES)


@pytest.mark.bit_exact
def test_a_validated_choice_takes_the_least_mean_from_its_starts_and_repeats():
    config = small("fs", final_choice_starts=3, generations=6)
    result = run_trial(config)
    means = validation_d_ends(result.final_genomes, config.task, config.robot, 3).mean(axis=1)
    assert result.final_choice == int(np.argmin(means))
    assert result.final_choice_d_end == [float(m) for m in means]
    assert result.final_choice_runs == 3 * len(result.final_genomes)
    np.testing.assert_array_equal(
        result.final_best_genome, result.final_genomes[result.final_choice]
    )
    assert result.best_d_end == result.final_d_end[result.final_choice]
    summary = result.summary()
    assert summary["final_choice"] == result.final_choice
    # the search itself is the paper's: only the choice at the end differs
    plain = run_trial(small("fs", generations=6))
    assert digest(plain) == digest(result)
    again = run_trial(config)
    assert again.final_choice == result.final_choice
    assert again.final_choice_d_end == result.final_choice_d_end


def test_the_held_out_outcome_judges_the_validated_robot(tmp_path):
    config = small("fs", final_choice_starts=2, generations=4)
    result = run_trial(config)
    with Store(tmp_path / "s.db") as store:
        trial_id = register_single_trial(store, config)
        store.mark_running(trial_id)
        store.finish(trial_id, result)
        stored = store.result(trial_id)
        index = final_robot_index(stored["summary"], stored["final_d_end"])
        assert index == result.final_choice
        assert index != int(np.argmin(result.final_d_end))  # not the paper's choice here
        row = next(r for name in store.experiments() for r in store.trials(name))
        outcome = trial_outcomes(store, [row])[row.id].final
    from prefevo.run.robustness import held_out_d_ends

    expected = held_out_d_ends(result.final_genomes[index], config.task, config.robot).mean()
    assert outcome.mean_d_end == pytest.approx(float(expected))


def test_the_papers_choice_keeps_its_stored_form():
    config = small("fs")
    assert "final_choice_starts" not in config.model_dump(mode="json")
    assert small("fs", final_choice_starts=4).model_dump(mode="json")["final_choice_starts"] == 4
    assert final_robot_index({}, np.array([3.0, 1.0, 2.0])) == 1


@pytest.mark.parametrize("bad", [-1, 1001, 2.5, "ten"])
def test_a_bad_number_of_starts_is_refused(bad):
    with pytest.raises(ConfigError, match="final_choice_starts"):
        small("fs", final_choice_starts=bad)


def test_the_trial_command_takes_a_validated_choice(capsys):
    import json

    from prefevo.cli import main

    argv = ["trial", "--variant", "fs", "--seed", "5", "--generations", "3"]
    argv += ["--population", "6", "--json"]
    assert main([*argv, "--final-choice-starts", "2"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["final_choice_runs"] == 2 * 6 and len(summary["final_choice_d_end"]) == 6
    assert main([*argv, "--final-choice-starts", "-1"]) == 2
    err = capsys.readouterr().err
    assert "final_choice_starts" in err and "Traceback" not in err
