"""Named worlds: stored configs keep their world, and v1 results reproduce bit for bit."""

import json
from pathlib import Path

import pytest

from engine_fixtures import FIXTURE_ENGINE
from prefevo import vocabulary
from prefevo.config import stored_trial_config, trial_config
from prefevo.engine import current_engine
from prefevo.errors import ConfigError
from prefevo.lockstep import run_trial
from prefevo.world import LEGACY_WORLD, WORLDS, world_named
from test_trial import digest  # the same digest as the golden trials

LEGACY = json.loads((Path(__file__).parent / "data" / "legacy_v1_trials.json").read_text())
"""Two trials stored by prefevo before worlds had names (config JSON without a world or
a robot), with the digest of their results as that version computed them on the
fixtures' processor (``sha256``: numpy SIMD level X86_V4, tests/data/fixture_engine.json)
and, under ``sha256_by_simd``, as this code computes them under MuJoCo 4.0.1 on a
processor of another level (numpy's tanh differs in the last bit by level:
prefevo.engine)."""


def expected_digest(stored):
    simd = current_engine()["simd"]
    if simd == FIXTURE_ENGINE["simd"]:
        return stored["sha256"]
    return stored.get("sha256_by_simd", {}).get(simd, f"no digest stored for {simd}")


@pytest.mark.engine_bound
@pytest.mark.parametrize("stored", LEGACY, ids=lambda s: json.loads(s["config_json"])["variant"])
def test_a_trial_stored_before_worlds_reruns_bit_for_bit(stored):
    assert "world" not in json.loads(stored["config_json"])
    config = stored_trial_config(stored["config_json"])
    assert config.world == LEGACY_WORLD
    assert config.robot == world_named("v1").robot
    assert digest(run_trial(config)) == expected_digest(stored)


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
