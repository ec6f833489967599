"""Named worlds: stored configs keep their world, and v1 results reproduce bit for bit."""

import json
from pathlib import Path

import pytest

from prefevo import vocabulary
from prefevo.config import stored_trial_config, trial_config
from prefevo.errors import ConfigError
from prefevo.lockstep import run_trial
from prefevo.world import LEGACY_WORLD, WORLDS, world_named
from test_trial import digest  # the same digest as the golden trials

LEGACY = json.loads((Path(__file__).parent / "data" / "legacy_v1_trials.json").read_text())
"""Two trials stored by prefevo before worlds had names (config JSON without a world or
a robot), with the digest of their results as that version computed them."""


@pytest.mark.parametrize("stored", LEGACY, ids=lambda s: json.loads(s["config_json"])["variant"])
def test_a_trial_stored_before_worlds_reruns_bit_for_bit(stored):
    assert "world" not in json.loads(stored["config_json"])
    config = stored_trial_config(stored["config_json"])
    assert config.world == LEGACY_WORLD
    assert config.robot == world_named("v1").robot
    assert digest(run_trial(config)) == stored["sha256"]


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
