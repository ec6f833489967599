"""Trials in lockstep: ask/tell, and bit-identical results alone or beside others."""

import numpy as np
import pytest

from prefevo.config import trial_config
from prefevo.robot.evaluate import evaluate
from prefevo.run.lockstep import run_in_lockstep, run_trial, step_in_lockstep
from prefevo.run.trial import Trial
from prefevo.run.workers import run_group


def config(variant, seed, user_model="mlp", steps=100, **overrides):
    raw = dict(
        variant=variant,
        user_model=user_model,
        seed=seed,
        generations=8,
        population=6,
        latency=5,
        train_after_round=5,
        query_interval=2,
        task={"steps": steps},
    )
    raw.update(overrides)
    return trial_config(raw)


CONFIGS = [
    config("fs", 1),
    config("ppl", 2),
    config("fs-ppl", 3),
    config("fs-ppl", 4, user_model="oracle"),
    config("fs", 5, steps=80),  # another world: simulated in a batch of its own
]


def fingerprint(result):
    return (
        [r.as_dict() for r in result.records],
        result.preferences,
        result.user_stopped_at,
        result.final_genomes.tobytes(),
        result.final_qualities.tobytes(),
        result.final_d_end.tobytes(),
    )


@pytest.fixture(scope="module")
def alone():
    return [fingerprint(run_trial(c)) for c in CONFIGS]


def test_lockstep_gives_each_trial_its_result_alone(alone):
    trials = [Trial(c) for c in CONFIGS]
    run_in_lockstep(trials, threads=2)
    assert [fingerprint(t.result()) for t in trials] == alone


def test_lockstep_groups_and_checkpoints_can_change_between_chunks(alone):
    items = [(c.model_dump_json(), None) for c in CONFIGS]
    first = run_group(items, 3)
    # resume in other groups, in another order: nothing may change
    checkpoints = [part["checkpoint"][1] for part in first]
    rest = run_group([(items[i][0], checkpoints[i]) for i in (4, 2)], 100)
    rest += run_group([(items[i][0], checkpoints[i]) for i in (0, 3, 1)], 100)
    by_index = dict(zip((4, 2, 0, 3, 1), rest, strict=True))
    for i in range(len(CONFIGS)):
        assert first[i]["records"] + by_index[i]["records"] == alone[i][0]
        assert fingerprint(by_index[i]["result"]) == alone[i]


def test_one_batch_per_world(monkeypatch):
    import prefevo.run.lockstep as lockstep_module

    calls = []

    def counting(genomes, task, robot, threads=1, **options):
        calls.append((len(genomes), task.steps))
        return evaluate(genomes, task, robot, threads=threads, **options)

    monkeypatch.setattr(lockstep_module, "evaluate", counting)
    trials = [Trial(c) for c in CONFIGS]
    step_in_lockstep(trials)
    assert sorted(calls) == [(6, 80), (24, 100)]  # the whole first populations


def test_ask_and_tell_misuse_is_a_clear_error():
    trial = Trial(CONFIGS[1])
    with pytest.raises(RuntimeError, match="without calling ask"):
        trial.tell(evaluate(np.zeros((6, 40)), trial.config.task))
    genomes = trial.ask()
    with pytest.raises(RuntimeError, match="twice"):
        trial.ask()
    with pytest.raises(RuntimeError, match="checkpointed between generations"):
        trial.checkpoint()
    with pytest.raises(ValueError, match="the 6 genomes"):
        trial.tell(evaluate(genomes[:2], trial.config.task))
    trial.tell(evaluate(genomes, trial.config.task))
    assert trial.generation == 1


def test_a_trial_that_raises_leaves_the_others_unchanged(alone, monkeypatch):
    real_tell = Trial.tell

    def flaky(self, behaviors, simulation_seconds=(0.0, 0.0)):
        if self.config.seed == 2 and self.generation == 4:
            raise RuntimeError("boom")
        return real_tell(self, behaviors, simulation_seconds)

    monkeypatch.setattr(Trial, "tell", flaky)
    chunks = run_group([(c.model_dump_json(), None) for c in CONFIGS], 100)
    assert chunks[1] == {"error": "RuntimeError: boom"}
    for i in (0, 2, 3, 4):
        assert fingerprint(chunks[i]["result"]) == alone[i]
