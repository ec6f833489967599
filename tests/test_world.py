"""Named worlds: stored configs keep their world, and v1 results reproduce bit for bit."""

import json
from pathlib import Path

import pytest

from engine_fixtures import LEGACY_TRIALS_FILE, expected_digest, legacy_name
from prefevo import vocabulary
from prefevo.config import stored_trial_config, trial_config
from prefevo.engine import learns
from prefevo.errors import ConfigError
from prefevo.run.lockstep import run_trial
from prefevo.world import LEGACY_WORLD, WORLDS, world_named
from test_trial import digest  # the same digest as the golden trials

LEGACY = json.loads(LEGACY_TRIALS_FILE.read_text())
"""Two trials stored by prefevo before worlds had names (config JSON without a world or
a robot), with the digest of their results under each engine that decides them
(``digests``): the first as that version computed them on the machine that stored them
(numpy SIMD level X86_V4, OpenBLAS's SkylakeX kernel), the others as this code computes
them under the engines ``make record-engine`` added (tests/engine_fixtures.py). The FS
trial trains no user model, so the BLAS kernel is not part of its key."""


def _legacy_case(stored):
    learning = json.loads(stored["config_json"])["variant"] != "fs"
    return pytest.param(
        stored, marks=pytest.mark.engine_bound(learning=learning), id=legacy_name(stored)
    )


@pytest.mark.parametrize("stored", [_legacy_case(s) for s in LEGACY])
def test_a_trial_stored_before_worlds_reruns_bit_for_bit(stored):
    assert "world" not in json.loads(stored["config_json"])
    config = stored_trial_config(stored["config_json"])
    assert config.world == LEGACY_WORLD
    assert config.robot == world_named("v1").robot
    actual = digest(run_trial(config))
    learning = learns(config.variant, config.user_model)
    assert learning == (config.variant != "fs")
    assert actual == expected_digest(legacy_name(stored), stored["digests"], actual, learning)


def test_the_light_vocabulary_names_every_world():
    assert tuple(WORLDS) == vocabulary.WORLD_NAMES
    assert vocabulary.DEFAULT_WORLD in WORLDS


def test_a_config_carries_its_worlds_robot_and_task():
    config = trial_config({"variant": "fs", "world": "v1"})
    dumped = json.loads(config.model_dump_json())
    assert dumped["world"] == "v1"
    assert dumped["robot"] == world_named("v1").robot.model_dump(mode="json")
    assert dumped["task"] == world_named("v1").task.model_dump(mode="json")
    assert stored_trial_config(config.model_dump_json()) == config


def test_unknown_world_and_bad_robot_are_clear_errors():
    with pytest.raises(ConfigError) as error:
        trial_config({"variant": "fs", "world": "v99", "robot": {"timestep": -1, "legs": 5}})
    text = "\n".join(error.value.problems)
    assert "unknown world 'v99'" in text
    assert "robot.timestep" in text and "robot.legs" in text


def test_v2_is_the_calibrated_candidate_world():
    """v2 is exactly the candidate whose calibration docs/measurements/arena.md reports."""
    from prefevo.world import load_world

    root = Path(__file__).resolve().parents[1]
    candidate = load_world(root / "experiments/worlds/directional-falloff6-end-arena08.toml")
    v2 = world_named("v2")
    assert (candidate.robot, candidate.task) == (v2.robot, v2.task)
    # the paper's geometry in proportion: the edge is the barrier's end, the light behind it
    (barrier,) = v2.task.obstacles
    assert v2.task.edge_point == (barrier.x_range[1], barrier.center[1]) == (3.6, 2.4)
    assert v2.task.cleared_y == barrier.center[1] and v2.task.target[1] == 2 * barrier.center[1]


def test_a_v2_config_differs_from_v1_only_where_v2_does():
    v1, v2 = trial_config({"world": "v1"}), trial_config({"world": "v2"})
    assert v2.robot == v1.robot.model_copy(update={"photo_directional": True})
    changed = {k for k in type(v1.task).model_fields if getattr(v1.task, k) != getattr(v2.task, k)}
    assert changed == {
        "obstacles", "target", "edge_point", "cleared_y", "light_falloff", "fitness_steps"
    }  # fmt: skip
