import hashlib
import pickle

import numpy as np
import pytest
from pydantic import ValidationError

from prefevo.config import TrialConfig, trial_config
from prefevo.errors import ConfigError
from prefevo.run.lockstep import run_trial
from prefevo.run.trial import Trial
from prefevo.users.base import ShownPolicy


def small(variant="fs-ppl", **overrides):
    task = {"steps": 100}
    base = dict(
        variant=variant,
        seed=5,
        generations=12,
        population=8,
        latency=20,
        train_after_round=20,
        query_interval=3,
        task=task,
    )
    base.update(overrides)
    return trial_config(base)


def digest(result):
    h = hashlib.sha256()
    for r in result.records:
        h.update(repr(r.as_dict()).encode())
    h.update(result.final_genomes.tobytes())
    h.update(repr(result.preferences).encode())
    return h.hexdigest()


@pytest.mark.parametrize("variant", ["fs", "ppl", "fs-ppl"])
@pytest.mark.bit_exact
def test_same_seed_same_trial(variant):
    assert digest(run_trial(small(variant))) == digest(run_trial(small(variant)))


def test_different_seed_different_trial():
    assert digest(run_trial(small(seed=1))) != digest(run_trial(small(seed=2)))


@pytest.mark.bit_exact
def test_resume_from_checkpoint_is_bit_identical():
    config = small("ppl", generations=9, checkpoint_every=3)
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert sorted(checkpoints) == [3, 6, 9]
    resumed = run_trial(config, resume_from=checkpoints[3])
    assert digest(resumed) == digest(whole)


@pytest.mark.bit_exact
def test_checkpoints_that_name_the_former_classes_still_resume(monkeypatch):
    """Checkpoints written before the population and shown-policy classes moved to
    prefevo.trial_state (now prefevo.run.trial_state) reference prefevo.trial._Population
    and _Shown (prefevo.trial is now prefevo.run.trial): they resume bit for bit. Such a
    checkpoint is written here by giving the classes their former module and names while
    pickling, which is what pickle wrote for them then (the module is lent its former
    name for the pickling only: the unpickler must find it by prefevo.run.checkpoints)."""
    import sys

    from prefevo.run import trial as trial_module
    from prefevo.run import trial_state

    config = small("fs-ppl", generations=9)
    whole = run_trial(config)
    trial = Trial(config)
    for _ in range(4):
        trial.step()
    classes = {trial_state.PopulationBehaviors: "_Population", trial_state.ShownPolicies: "_Shown"}
    try:
        monkeypatch.setitem(sys.modules, "prefevo.trial", trial_module)
        for cls, former in classes.items():
            cls.__module__, cls.__qualname__ = "prefevo.trial", former
        blob = trial.checkpoint()
    finally:
        for cls in classes:
            cls.__module__, cls.__qualname__ = "prefevo.run.trial_state", cls.__name__
        monkeypatch.delitem(sys.modules, "prefevo.trial")
    assert (
        b"prefevo.trial\x94" in blob or b"prefevo.trial\n" in blob or b"\x8c\rprefevo.trial" in blob
    )
    assert b"_Population" in blob and b"_Shown" in blob and b"trial_state" not in blob
    resumed = run_trial(config, resume_from=blob)
    assert type(Trial.restore(blob, config).population) is trial_state.PopulationBehaviors
    assert digest(resumed) == digest(whole)


def test_checkpoint_refuses_other_config():
    trial = Trial(small())
    trial.step()
    with pytest.raises(ValueError, match="different"):
        Trial.restore(trial.checkpoint(), small(seed=99))


def test_query_schedule_in_a_trial():
    result = run_trial(small("ppl", generations=10, query_interval=3))
    by_generation = {}
    for p in result.preferences:
        by_generation.setdefault(p["generation"], []).append(p)
    # gen 0: the two random policies; gens 3, 6, 9: the m-th new policy meets all m before
    assert sorted(by_generation) == [0, 3, 6, 9]
    assert [len(by_generation[g]) for g in (0, 3, 6, 9)] == [1, 2, 3, 4]
    shown_order = [by_generation[0][0]["first"], by_generation[0][0]["second"]]
    for g in (3, 6, 9):
        new = {p["second"] for p in by_generation[g]}
        assert len(new) == 1
        assert [p["first"] for p in by_generation[g]] == shown_order
        shown_order.append(new.pop())
    assert len(set(shown_order)) == len(shown_order)  # nobody shown twice


def test_fs_asks_nobody():
    result = run_trial(small("fs"))
    assert result.preferences == [] and result.user_model is None
    assert all(r.best_model_score is None for r in result.records)


class _Recorder:
    """A user who answers at once, stops on request and counts the requests."""

    def __init__(self):
        self.requests = 0
        self._active = True

    @property
    def active(self):
        return self._active

    def observe(self, max_y):
        if np.any(max_y > 3.0):
            self._active = False

    def request(self, first: ShownPolicy, second: ShownPolicy):
        assert self._active, "a stopped user was asked"
        self.requests += 1

        class Now:
            def poll(self, trained):
                return 1

        return Now()


def test_fs_ppl_user_never_asked_after_stopping():
    config = small("fs-ppl", generations=15, stop_rule="any")
    trial = Trial(config, user=_Recorder())
    # the population is made to reach past the barrier right away
    trial.step()
    trial.population.max_y[:] = 0.0
    trial.user.observe(np.array([3.5]))
    before = trial.user.requests
    for _ in range(10):
        trial.step()
    assert trial.user.requests == before


def test_surrogate_stops_when_a_robot_gets_past(monkeypatch):
    import prefevo.run.trial as trial_module

    real = trial_module.evaluate

    trial = Trial(small("fs-ppl", generations=12, stop_rule="any", query_interval=2))
    while not trial.done:
        behaviors = real(trial.ask(), trial.config.task, trial.config.robot)
        if trial.generation >= 4:
            behaviors.max_y[:] = 3.5  # every robot gets past the barrier from generation 4
        trial.tell(behaviors)
    result = trial.result()
    assert result.user_stopped_at == 4
    assert max(p["generation"] for p in result.preferences) < 4
    assert not result.records[-1].user_active


def test_retrained_model_rescores_the_population():
    trial = Trial(small("ppl", generations=8, query_interval=4))
    for _ in range(4):
        trial.step()
    stale = trial.search.qualities.copy()
    trial.step()  # generation 4: a query round retrains the model
    fresh_scores = trial.model.predict(trial._features(trial.population.as_behaviors()))
    np.testing.assert_array_equal(trial.search.qualities, fresh_scores)
    assert not np.array_equal(stale, trial.search.qualities)


def test_fs_ppl_combination(monkeypatch):
    from prefevo.run.trial_state import fs_ppl_quality

    f, s = np.array([0.6, 0.5]), np.array([1.4, 0.5])
    np.testing.assert_allclose(fs_ppl_quality(f, s, "product"), [0.6, 0.25])
    np.testing.assert_allclose(fs_ppl_quality(f, s, "mean"), [0.8, 0.5])
    # handover: the product until the user stops, then scores at s* or above count fully
    np.testing.assert_allclose(fs_ppl_quality(f, s, "handover"), [0.6, 0.25])
    np.testing.assert_allclose(fs_ppl_quality(f, s, "handover", 0.5), [0.6, 0.5])
    np.testing.assert_allclose(fs_ppl_quality(f, np.array([0.2, 0.5]), "handover", 0.8),
                               [0.15, 0.3125])  # fmt: skip


@pytest.mark.parametrize("user_model", ["oracle", "mlp"])
def test_handover_ranks_by_fitness_what_the_model_rates_as_a_clearing_policy(user_model):
    import prefevo.run.trial as trial_module

    config = small("fs-ppl", generations=12, combine="handover", query_interval=2,
                   user_model=user_model)  # fmt: skip
    product = Trial(config.model_copy(update={"combine": "product"}))
    trial = Trial(config)
    for current in (trial, product):
        while not current.done:
            behaviors = trial_module.evaluate(current.ask(), config.task, config.robot)
            if current.generation >= 6:
                behaviors.max_y[:] = 3.5  # every robot is past the barrier from generation 6
            current.tell(behaviors)
    assert trial.user_stopped_at == product.user_stopped_at == 6
    # the same course before the stop (in generation 6's round), the product's quality
    assert [r.as_dict() for r in trial.result().records[:6]] == [
        r.as_dict() for r in product.result().records[:6]
    ]
    # then f * min(1, s / s*), s* the model's highest score of the shown policies past the
    # barrier (the frozen model's, so computed here from what was shown)
    cleared = [i for i, p in enumerate(trial.shown.policies) if p.max_y > 3.0]
    assert cleared
    shown = [trial.shown.policies[i] for i in cleared]
    if user_model == "oracle":
        s_star = trial.model.predict(np.array([p.d_edge for p in shown]),
                                     np.array([p.d_end for p in shown])).max()  # fmt: skip
    else:
        s_star = trial.model.predict(np.array([trial.shown.inputs[i] for i in cleared])).max()
    scores = trial._predict(trial.population.as_behaviors())
    expected = trial.population.fitness * np.minimum(1.0, np.clip(scores, 0, 1) / min(1.0, s_star))
    np.testing.assert_array_equal(trial.search.qualities, expected)
    assert (trial.search.qualities >= trial.population.fitness * np.clip(scores, 0, 1)).all()


def test_cpu_budget_stops_early():
    result = run_trial(small("fs", generations=1000, cpu_seconds=0.5))
    assert 1 <= result.generations < 1000


def test_result_carries_everything():
    result = run_trial(small("fs-ppl"))
    summary = result.summary()
    for key in (
        "variant",
        "seed",
        "generations",
        "best_d_end",
        "preferences",
        "user_stopped_at",
        "final_best_genome",
    ):
        assert key in summary
    assert len(summary["final_best_genome"]) == 40
    assert result.final_genomes.shape == (8, 40)
    model = pickle.loads(result.user_model)
    assert model.trained


def test_config_lists_every_problem():
    with pytest.raises(ConfigError) as info:
        trial_config({"variant": "gp", "population": -3, "noise": float("nan"), "seeed": 1})
    problems = info.value.problems
    assert len(problems) == 4
    assert any("variant" in p for p in problems) and any("seeed" in p for p in problems)


def test_config_is_frozen():
    config = TrialConfig()
    with pytest.raises(ValidationError):
        config.seed = 3  # type: ignore[misc]


@pytest.mark.bit_exact
def test_k_comparisons_per_policy_ask_fewer_answers_and_resume_bit_for_bit():
    """comparisons_per_policy = 2: each new policy meets two of those shown before
    (the first pair still meets once); the trial resumes from a checkpoint to the
    same bits, and a config without the option keeps its stored form."""
    from prefevo.config import trial_config
    from prefevo.run.lockstep import run_trial

    base = dict(
        variant="fs-ppl", seed=8, generations=12, population=8, latency=5,
        train_after_round=5, query_interval=2, checkpoint_every=6, task={"steps": 60},
    )  # fmt: skip
    config = trial_config({**base, "comparisons_per_policy": 2})
    checkpoints = []
    few = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.append((g, blob)))
    full = run_trial(trial_config(base))
    per_generation: dict[int, int] = {}
    for p in few.preferences:
        per_generation[p["generation"]] = per_generation.get(p["generation"], 0) + 1
    assert per_generation[0] == 1 and all(n <= 2 for n in per_generation.values())
    assert len(few.preferences) < len(full.preferences)
    resumed = run_trial(config, resume_from=dict(checkpoints)[6])
    assert resumed.final_genomes.tobytes() == few.final_genomes.tobytes()
    assert resumed.preferences == few.preferences
    assert "comparisons_per_policy" not in trial_config(base).model_dump()
    assert config.model_dump()["comparisons_per_policy"] == 2
