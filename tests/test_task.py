import pytest

from prefevo.errors import ConfigError
from prefevo.task import load_task, paper_task, task_from_dict, task_to_toml


def test_paper_task_geometry():
    task = paper_task()
    (barrier,) = task.obstacles
    assert barrier.x_range == (-4.5, 4.5)
    assert barrier.center[1] == 3.0
    assert task.edge_point == (4.5, 3.0)
    assert task.target == (0.0, 6.0)
    assert task.start == (0.0, 0.0)
    assert task.steps == 1000 and task.half_step == 500


def test_toml_round_trip(tmp_path):
    task = paper_task().model_copy(update={"steps": 400, "target": (1.0, 7.5)})
    path = tmp_path / "task.toml"
    path.write_text(task_to_toml(task))
    assert load_task(path) == task


def test_stairs_like_task_needs_no_code(tmp_path):
    path = tmp_path / "stairs.toml"
    path.write_text(
        "target = [0.0, 5.0]\nedge_point = [0.0, 2.0]\ncleared_y = 2.0\n"
        "[[obstacles]]\ncenter = [0.0, 2.0]\nhalf_size = [3.0, 0.5, 0.05]\n"
        "[[obstacles]]\ncenter = [0.0, 3.0]\nhalf_size = [3.0, 0.5, 0.1]\n"
    )
    task = load_task(path)
    assert len(task.obstacles) == 2 and task.obstacles[1].half_size[2] == 0.1


@pytest.mark.parametrize(
    "raw, field",
    [
        ({"steps": 999}, "steps"),
        ({"steps": -4}, "steps"),
        ({"target": [0.0, float("nan")]}, "target"),
        ({"light_falloff": 0}, "light_falloff"),
        ({"targte": [0, 6]}, "targte"),
        ({"obstacles": [{"center": [0, 3], "half_size": [1, -1, 1]}]}, "obstacles.0.half_size"),
    ],
)
def test_bad_fields_are_named(raw, field):
    with pytest.raises(ConfigError) as info:
        task_from_dict(raw)
    assert any(field in problem for problem in info.value.problems)


def test_every_problem_listed_together():
    with pytest.raises(ConfigError) as info:
        task_from_dict({"steps": 3, "light_falloff": -1, "bogus": 1})
    assert len(info.value.problems) == 3


def test_unreadable_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_task(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("steps = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_task(bad)
