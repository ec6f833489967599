"""A world is robot + task + the search setting it was calibrated with (World.trial)."""

import pytest

import prefevo.world as world_module
from prefevo.cli.main import build_parser
from prefevo.cli.run import _trial_config_from_args
from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.world import World, load_world

CANDIDATE = """
name = "cand"
base = "v2"

[task]
light_falloff = 5.0

[trial]
search = "cma-es"
population = 9
stop_after_passes = 3
"""


@pytest.fixture
def calibrated_world(monkeypatch):
    """A registered world whose search setting is CMA-ES with a population of 9."""
    v2 = world_module.WORLDS["v2"]
    named = World(
        name="v2", description=v2.description, robot=v2.robot, task=v2.task,
        trial={"search": "cma-es", "population": 9},
    )  # fmt: skip
    monkeypatch.setitem(world_module.WORLDS, "v2", named)
    return named


def test_the_registered_worlds_take_the_papers_search():
    for world in world_module.WORLDS.values():
        assert world.trial == {}
    assert trial_config({"world": "v2"}).search == "afpo"


def test_a_trial_in_a_world_takes_its_search_setting_unless_it_sets_its_own(calibrated_world):
    config = trial_config({"world": "v2"})
    assert (config.search, config.population) == ("cma-es", 9)
    assert trial_config({"world": "v2", "population": 12}).population == 12
    # a stored trial names the setting it ran with, so a later world keeps it
    assert config.model_dump()["search"] == "cma-es"


def test_a_candidate_world_carries_its_search_setting(tmp_path):
    path = tmp_path / "cand.toml"
    path.write_text(CANDIDATE)
    assert load_world(path).trial == {"search": "cma-es", "population": 9, "stop_after_passes": 3}
    args = ["trial", "--variant", "fs-ppl", "--seed", "1", "--world-file", str(path)]
    config = _trial_config_from_args(build_parser().parse_args(args))
    assert (config.world, config.task.light_falloff) == ("v2", 5.0)
    assert (config.search, config.population, config.stop_after_passes) == ("cma-es", 9, 3)
    given = _trial_config_from_args(build_parser().parse_args([*args, "--population", "7"]))
    assert given.population == 7  # the command's own option wins


def test_a_bad_search_setting_is_refused_with_one_line_per_problem(tmp_path, capsys):
    from prefevo.cli.main import main

    path = tmp_path / "bad.toml"
    path.write_text(CANDIDATE.replace("population = 9", "population = 1\nseed = 4"))
    with pytest.raises(ConfigError) as refused:
        load_world(path)
    assert str(refused.value).count("seed is not a search setting") == 1
    path.write_text(CANDIDATE.replace("population = 9", "population = 1\nmutation_rate = 7.0"))
    args = ["trial", "--variant", "fs-ppl", "--seed", "1", "--world-file", str(path)]
    assert main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2
    assert any("population" in line for line in lines)
    assert any("mutation_rate" in line for line in lines)
    assert all(f"{path}: trial" in line for line in lines)


def test_an_experiments_trials_take_the_worlds_search_setting(calibrated_world):
    from prefevo.run.experiment import experiment_from_dict, grid

    raw = {"name": "e", "world": "v2", "variants": ["fs"], "trials": 1, "generations": 2}
    (only,) = grid(experiment_from_dict(raw))
    assert (only.config.search, only.config.population) == ("cma-es", 9)
    raw["trial"] = {"population": 5}
    (given,) = grid(experiment_from_dict(raw))
    assert (given.config.search, given.config.population) == ("cma-es", 5)
