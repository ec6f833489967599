"""Selection that sees new starts (Task.fresh_starts): each epoch's starts drawn from the
trial's seed, every member alive re-run from them, its quality an estimate over its runs,
the user shown its first run; resumed and stepped in lockstep bit for bit."""

import numpy as np
import pytest

from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.robot.evaluate import evaluate
from prefevo.run.lockstep import run_in_lockstep, run_trial
from prefevo.run.trial import Trial
from test_trial import digest

K = 2


def fresh(variant="fs", every=1, estimate="generation", **overrides):
    task = {
        "steps": 100,
        "evaluation_starts": K,
        "start_noise_deg": 2.0,
        "fresh_starts": True,
        "fresh_every": every,
        "fresh_estimate": estimate,
    }
    base = dict(
        variant=variant,
        seed=5,
        generations=8,
        population=6,
        latency=5,
        train_after_round=5,
        query_interval=2,
        checkpoint_every=3,
        task=task,
    )
    base.update(overrides)
    return trial_config(base)


def test_fresh_starts_need_start_noise():
    with pytest.raises(ConfigError, match="fresh_starts needs start_noise_deg > 0"):
        trial_config({"task": {"fresh_starts": True}})


def test_a_task_without_fresh_starts_keeps_its_stored_form():
    plain = trial_config({"task": {"steps": 100}}).task.model_dump(mode="json")
    assert not {"fresh_starts", "fresh_every", "fresh_estimate"} & set(plain)


def test_each_epoch_draws_new_starts_from_the_trial_seed():
    task = fresh().task
    first, again, later = (task.fresh_start_angles(5, e) for e in (0, 0, 1))
    assert first.shape == (K, 4) and np.array_equal(first, again)
    assert not np.array_equal(first, later)
    assert not np.array_equal(first, task.fresh_start_angles(6, 0))  # another trial
    assert np.all(np.abs(first) <= np.radians(2.0))


def test_every_member_runs_from_the_epochs_starts_and_its_quality_is_their_mean():
    config = fresh()
    trial = Trial(config)
    trial.step()  # generation 0: every member from epoch 0's starts
    genomes = trial.ask()  # generation 1: a new epoch: every member again
    assert genomes.shape[0] == config.population * K
    assert np.array_equal(genomes[::K], trial.search.genomes)
    starts = config.task.fresh_start_angles(config.seed, 1)
    assert np.array_equal(trial.asked_starts, np.tile(starts, (config.population, 1)))
    runs = evaluate(genomes, config.task, config.robot, hip_angles=trial.asked_starts)
    trial.tell(runs)
    assert np.array_equal(trial.population.d_end, runs.d_end.reshape(-1, K).mean(axis=1))
    assert np.array_equal(trial.population.fitness, runs.fitness.reshape(-1, K).mean(axis=1))
    # FS's quality is the estimate's fitness; the user would see the first run
    assert np.array_equal(trial.search.qualities, trial.population.fitness)
    assert np.array_equal(trial.seen.d_end, runs.d_end[::K])


def test_between_epochs_only_the_newcomers_run():
    config = fresh(every=3)
    trial = Trial(config)
    trial.step()
    counts = [trial.evaluations]
    for _ in range(3):
        trial.step()
        counts.append(trial.evaluations)
    per_generation = np.diff([0, *counts])
    assert per_generation[0] == config.population * K  # generation 0
    assert per_generation[3] == config.population * K  # generation 3: a new epoch
    assert all(0 < n < config.population * K for n in per_generation[1:3])


def test_the_lifetime_estimate_averages_every_run_of_a_survivor():
    config = fresh(estimate="lifetime")
    trial = Trial(config)
    trial.step()
    before = trial.population.d_end.copy()
    ids = trial.search.ids.copy()
    genomes = trial.ask()
    runs = evaluate(genomes, config.task, config.robot, hip_angles=trial.asked_starts)
    trial.tell(runs)
    now = runs.d_end.reshape(-1, K).mean(axis=1)
    kept = trial.search.ids == ids
    assert kept.any() and not kept.all()
    assert np.allclose(
        trial.population.d_end[kept], (before[kept] + now[kept]) / 2, rtol=0, atol=1e-12
    )
    assert np.array_equal(trial.population.d_end[~kept], now[~kept])  # newcomers: this run only


@pytest.mark.parametrize("variant", ["ppl", "fs-ppl"])
def test_the_user_is_shown_the_first_run(variant):
    config = fresh(variant, user_model="oracle")
    trial = Trial(config)
    trial.step()
    assert trial.shown.policies  # generation 0 queries the user
    for policy in trial.shown.policies[:2]:
        slot = int(np.flatnonzero(trial.search.ids == policy.key)[0])
        first = evaluate(
            trial.search.genomes[slot],
            config.task,
            config.robot,
            hip_angles=config.task.fresh_start_angles(config.seed, 0)[:1],
        )
        assert policy.d_end == float(first.d_end[0]) != float(trial.population.d_end[slot])


@pytest.mark.bit_exact
@pytest.mark.parametrize(
    ("variant", "every", "estimate"), [("fs", 1, "generation"), ("fs-ppl", 3, "lifetime")]
)
def test_a_resumed_fresh_trial_is_bit_identical(variant, every, estimate):
    config = fresh(variant, every, estimate, generations=9)
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert sorted(checkpoints) == [3, 6, 9]
    for generation in (3, 6):
        assert digest(run_trial(config, resume_from=checkpoints[generation])) == digest(whole)
    assert digest(whole) != digest(
        run_trial(fresh(variant, every, estimate, generations=9, seed=6))
    )


@pytest.mark.bit_exact
def test_fresh_trials_in_lockstep_are_the_trials_alone():
    configs = [fresh("fs", seed=s) for s in (1, 2)] + [fresh("fs-ppl", seed=3)]
    trials = [Trial(c) for c in configs]
    run_in_lockstep(trials)
    for config, trial in zip(configs, trials, strict=True):
        assert digest(trial.result()) == digest(run_trial(config))


def test_a_task_with_fresh_starts_round_trips_through_toml(tmp_path):
    from prefevo.task import load_task, task_to_toml

    task = fresh(every=3, estimate="lifetime").task.model_copy(update={"fresh_score": "estimate"})
    path = tmp_path / "task.toml"
    path.write_text(task_to_toml(task))
    assert load_task(path) == task


def test_a_person_replays_the_run_the_surrogate_judged():
    """The web page's replay of a policy shown under fresh starts starts where its shown
    run started: the torso ends where the shown policy says it ended."""
    from prefevo.web.replay import ReplayCache

    config = fresh("fs-ppl", user_model="oracle")
    trial = Trial(config)
    trial.step()
    (policy, *_) = trial.shown.policies
    assert policy.start_hips == tuple(config.task.fresh_start_angles(config.seed, 0)[0])
    cache = ReplayCache(config.task)
    (with_start, plain) = (
        cache.ensure([policy.key], [policy.genome], [policy.start_hips])[0],
        ReplayCache(config.task).ensure([policy.key], [policy.genome])[0],
    )
    end = np.array(with_start["poses"][-1][:2])
    assert np.allclose(end, policy.position_end, atol=1e-3)
    assert with_start["poses"] != plain["poses"]


@pytest.mark.parametrize("score", ["shown", "estimate"])
def test_the_model_scores_the_shown_run_or_the_estimate(score):
    config = fresh("ppl", user_model="oracle", oracle_reads="criterion")
    task = config.task.model_copy(update={"fresh_score": score})
    trial = Trial(config.model_copy(update={"task": task}))
    for _ in range(3):
        trial.step()
    scored = trial.seen if score == "shown" else trial.population
    expected = 1.0 / (1.0 + (scored.d_edge + scored.d_end) / 2.0)  # eq. 5, read exactly
    np.testing.assert_array_equal(trial.search.qualities, expected)
    other = trial.population if score == "shown" else trial.seen
    assert not np.array_equal(other.d_end, scored.d_end)  # the two differ under K = 2


def test_the_shown_score_keeps_the_stored_form_of_fresh_tasks():
    assert "fresh_score" not in fresh().task.model_dump()
    task = fresh().task.model_copy(update={"fresh_score": "estimate"})
    assert task.model_dump()["fresh_score"] == "estimate"
