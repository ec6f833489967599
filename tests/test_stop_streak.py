"""FS-PPL's stop after a streak of passes (TrialConfig.stop_after_passes)."""

import numpy as np
import pytest

from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.run.trial import Trial
from prefevo.users.surrogate import SurrogateConfig, SurrogateUser

PAST, SHORT = np.array([3.5]), np.array([1.0])


def small(**overrides):
    base = dict(
        variant="fs-ppl",
        user_model="oracle",
        seed=5,
        generations=12,
        population=8,
        latency=20,
        train_after_round=20,
        query_interval=2,
        task={"steps": 100},
    )
    base.update(overrides)
    return trial_config(base)


def user(passes_needed):
    rng = np.random.default_rng(0)
    return SurrogateUser(
        "edge", SurrogateConfig(), rng, stop_above_y=2.4, passes_needed=passes_needed
    )


def test_the_papers_user_stops_at_the_first_pass():
    paper = user(1)
    paper.observe(SHORT)
    assert paper.active
    paper.observe(PAST)
    assert not paper.active


def test_a_streak_user_stops_only_after_that_many_passes_in_a_row():
    streak = user(3)
    for look in (PAST, PAST, SHORT, PAST, PAST):  # a miss starts the count again
        streak.observe(look)
        assert streak.active
    streak.observe(PAST)
    assert not streak.active


def test_a_user_pickled_before_the_streak_stops_at_the_first_pass():
    old = user(1)
    del old.__dict__["passes_needed"]  # as a checkpoint from before it holds it
    old.observe(PAST)
    assert not old.active


def run_past_from(config, generation):
    """Run ``config`` with every robot past the barrier from ``generation`` on."""
    import prefevo.run.trial as trial_module

    trial = Trial(config)
    while not trial.done:
        behaviors = trial_module.evaluate(trial.ask(), trial.config.task, trial.config.robot)
        if trial.generation >= generation:
            behaviors.max_y[:] = 3.5
        trial.tell(behaviors)
    return trial


@pytest.mark.parametrize(("passes", "stopped_at"), [(1, 4), (2, 5), (3, 6)])
def test_the_any_rule_counts_generations(passes, stopped_at):
    config = small(stop_rule="any", stop_after_passes=passes, query_interval=1)
    assert run_past_from(config, 4).user_stopped_at == stopped_at


def streak_ends(trial, passes):
    """Where a user who needs ``passes`` robots past in a row stops, by hand: the
    generation of the answer in which the streak's last robot was first watched."""
    watched, streak = set(), 0
    for answer in trial.preferences.history:
        for row in sorted({answer.first, answer.second} - watched):
            watched.add(row)
            streak = streak + 1 if trial.shown.policies[row].max_y > 2.4 else 0
            if streak == passes:
                return answer.generation
    return None


@pytest.mark.parametrize("passes", [1, 2, 3])
def test_the_shown_rule_counts_robots_watched_for_the_first_time(passes):
    # one new robot a round (every 2 generations), each watched in several pairs:
    # a robot counts once, however many pairs it is in; survivors shown after
    # generation 4 can still be short of the barrier, and end a streak
    trial = run_past_from(small(stop_after_passes=passes, generations=30), 4)
    stopped_at = trial.user_stopped_at
    assert stopped_at is not None and stopped_at >= 4 + 2 * (passes - 1)
    assert stopped_at == streak_ends(trial, passes)
    assert trial.preferences.history[-1].generation == stopped_at


def test_a_streak_longer_than_the_trial_keeps_the_user_answering_to_the_end():
    trial = run_past_from(small(stop_after_passes=1000), 4)
    assert trial.user_stopped_at is None
    assert trial.preferences.history[-1].generation == 10


def test_the_papers_rule_keeps_its_stored_form_and_a_streak_is_named():
    assert "stop_after_passes" not in small().model_dump()
    assert small(stop_after_passes=3).model_dump()["stop_after_passes"] == 3


def test_a_streak_below_one_is_refused_in_one_line():
    with pytest.raises(ConfigError) as refused:
        small(stop_after_passes=0)
    assert "stop_after_passes" in str(refused.value)
    assert len(str(refused.value).splitlines()) <= 2


def test_the_trial_command_takes_the_streak_and_the_search(capsys):
    from prefevo.cli.main import build_parser, main
    from prefevo.cli.run import _trial_config_from_args

    assert main(["trial", "--variant", "fs-ppl", "--seed", "1", "--stop-after-passes", "0"]) == 2
    refusal = capsys.readouterr().err.strip()
    assert refusal.endswith("stop_after_passes: Input should be greater than or equal to 1 (got 0)")
    args = ["trial", "--variant", "fs-ppl", "--seed", "1", "--stop-after-passes", "2"]
    config = _trial_config_from_args(build_parser().parse_args([*args, "--search", "cma-es"]))
    assert (config.stop_after_passes, config.search) == (2, "cma-es")
