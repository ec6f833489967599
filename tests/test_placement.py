"""A world that places its obstacles anew at each start (Task.placement_x_m): a start is
a row of four hip angles and the run's obstacle shift; each run meets its own barrier,
in evaluation, in a trial's fresh starts and in the held-out starts; the same bits as
the placed world run alone; the page draws each replay beside its own barrier; refused
by the measures that step one fixed world."""

from pathlib import Path

import numpy as np
import pytest

from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.robot.evaluate import evaluate
from prefevo.robot.measures import distance
from prefevo.robot.model import build_model
from prefevo.robot.parameters import RobotParameters
from prefevo.run.lockstep import run_trial
from prefevo.run.robustness import closest_approach, held_out_starts, start_angles
from prefevo.task import PLACEMENT_COLUMN, Box, Task, load_task, task_from_dict, task_to_toml
from test_trial import digest

PLACEMENT = 1.5
ROBOT = RobotParameters(photo_directional=True, rangefinder_angles_deg=(20.0, -20.0))


def placing_task(**overrides) -> Task:
    fields = {
        "obstacles": [{"center": (0.0, 1.0), "half_size": (1.0, 0.1, 0.5)}],
        "edge_point": (1.0, 1.0),
        "target": (0.0, 2.0),
        "steps": 60,
        "evaluation_starts": 3,
        "start_noise_deg": 2.0,
        "placement_x_m": PLACEMENT,
    }
    return task_from_dict({**fields, **overrides})


def genomes(n: int, robot: RobotParameters = ROBOT, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, robot.n_weights))


def test_a_start_is_the_hips_and_a_shift_drawn_beside_them():
    task = placing_task()
    fixed = task.start_angles()
    assert fixed.shape == (3, 5)
    unplaced = task.model_copy(update={"placement_x_m": 0.0})
    # the hip angles are those of the same world without placements: a stream of their own
    assert np.array_equal(fixed[:, :PLACEMENT_COLUMN], unplaced.start_angles())
    assert np.all(np.abs(fixed[:, PLACEMENT_COLUMN]) <= PLACEMENT)
    assert len(set(fixed[:, PLACEMENT_COLUMN])) == 3
    fresh = task.fresh_start_angles(7, 2)
    assert fresh.shape == (3, 5) and np.array_equal(fresh, task.fresh_start_angles(7, 2))
    assert np.array_equal(fresh[:, :PLACEMENT_COLUMN], unplaced.fresh_start_angles(7, 2))
    assert not np.array_equal(fresh, task.fresh_start_angles(7, 3))
    held_out = held_out_starts(task, 20, 0.5)
    assert held_out.shape == (20, 5)
    assert np.array_equal(held_out[:, :PLACEMENT_COLUMN], start_angles(20, 0.5))
    # the same placements at every hip noise, another set under another seed
    assert np.array_equal(held_out[:, 4], held_out_starts(task, 20, 2.0)[:, 4])
    assert not np.array_equal(held_out[:, 4], held_out_starts(task, 20, 0.5, seed=24)[:, 4])
    assert np.array_equal(held_out_starts(unplaced, 20, 0.5), start_angles(20, 0.5))


def test_the_placed_world_moves_the_obstacles_and_the_edge_not_the_light():
    task = placing_task()
    placed = task.placed(0.75)
    assert placed.obstacles[0].center == (0.75, 1.0)
    assert placed.edge_point == (1.75, 1.0)
    assert (placed.target, placed.start, placed.cleared_y) == (task.target, task.start, 3.0)
    assert not placed.places_obstacles
    assert build_model(task.placed(np.float64(0.25)), ROBOT).ngeom  # a numpy shift builds too
    assert task.arena()[0][1] - task.model_copy(update={"placement_x_m": 0}).arena()[0][1] == (
        pytest.approx(PLACEMENT)
    )


@pytest.mark.bit_exact
def test_each_run_meets_its_own_barrier_bit_for_bit():
    task = placing_task()
    weights = genomes(6)
    starts = np.vstack([held_out_starts(task, 4, 0.5), np.zeros((2, 5))])
    starts[1, 4] = starts[3, 4]  # two runs of one placement, apart in the rows
    together = evaluate(weights, task, ROBOT, hip_angles=starts, threads=2)
    for row in range(6):
        shift = float(starts[row, 4])
        alone = evaluate(
            weights[row], task.placed(shift), ROBOT, hip_angles=starts[row : row + 1, :4]
        )
        for name in ("fitness", "position_half", "position_end", "d_edge", "d_end"):
            assert np.array_equal(getattr(alone, name)[0], getattr(together, name)[row]), name
        edge = np.asarray(task.edge_point) + [shift, 0.0]
        assert together.d_edge[row] == distance(together.position_half[row : row + 1], edge)[0]
    # a shift of 0 is the world as it is
    plain = task.model_copy(update={"placement_x_m": 0.0})
    at_rest = evaluate(weights[4:], plain, ROBOT, hip_angles=np.zeros((2, 4)))
    assert np.array_equal(at_rest.position_end, together.position_end[4:])


def test_the_rangefinders_read_the_placed_barrier():
    # a controller that moves only on what its rays read: still where they read nothing
    weights = np.zeros((2, 4, ROBOT.n_inputs))
    weights[:, 0, ROBOT.rangefinder_columns] = 1.0  # one leg: no symmetry keeps it still
    weights = weights.reshape(2, -1)
    task = placing_task()
    ahead, aside = 0.0, 3.0  # the barrier across the rays, or moved out of their reach
    hips = np.array([[0, 0, 0, 0, ahead], [0, 0, 0, 0, aside]], dtype=np.float64)
    runs = evaluate(weights, task, ROBOT, hip_angles=hips)
    blind = ROBOT.model_copy(update={"rangefinder_angles_deg": ()})
    rest = np.zeros((1, 4))
    standing = evaluate(np.zeros((1, blind.n_weights)), task.placed(aside), blind, hip_angles=rest)
    assert np.array_equal(runs.position_end[1], standing.position_end[0])
    assert np.linalg.norm(runs.position_end[0] - standing.position_end[0]) > 0.01


def test_the_clearance_is_to_the_runs_own_barrier():
    poses = np.zeros((2, 1, 5, 7))
    poses[:, 0, 0, :2] = [2.0, 1.0]  # the torso beside where the barrier's end is placed
    box = Box(center=(0.0, 1.0), half_size=(1.0, 0.1, 0.5))
    assert closest_approach(poses, [box]).tolist() == [1.0, 1.0]
    assert closest_approach(poses, [box], np.array([0.5, 1.0])).tolist() == [0.5, 0.0]


@pytest.mark.bit_exact
def test_a_trial_in_a_placing_world_resumes_bit_for_bit():
    config = trial_config(
        {
            "variant": "fs-ppl",
            "user_model": "oracle",
            "seed": 3,
            "generations": 6,
            "population": 6,
            "latency": 5,
            "query_interval": 2,
            "checkpoint_every": 3,
            "task": {**placing_task().model_dump(mode="json"), "fresh_starts": True},
        }
    )
    checkpoints: dict[int, bytes] = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert digest(run_trial(config, resume_from=checkpoints[3])) == digest(whole)
    unplaced = config.model_copy(
        update={"task": config.task.model_copy(update={"placement_x_m": 0.0})}
    )
    assert digest(run_trial(unplaced)) != digest(whole)


def test_a_placing_task_round_trips_and_others_keep_their_stored_form(tmp_path):
    task = placing_task()
    path = tmp_path / "task.toml"
    path.write_text(task_to_toml(task))
    assert load_task(path) == task
    assert "placement_x_m" not in Task().model_dump(mode="json")


@pytest.mark.parametrize(
    ("fields", "problem"),
    [
        ({"start_noise_deg": 0.0, "evaluation_starts": 1}, "placement_x_m needs start_noise_deg"),
        ({"placement_x_m": -1.0}, "placement_x_m"),
        ({"placement_x_m": float("nan")}, "placement_x_m"),
        ({"obstacles": []}, "placement_x_m needs an obstacle"),
    ],
)
def test_bad_placements_are_one_line_each(fields, problem):
    with pytest.raises(ConfigError, match=problem):
        placing_task(**fields)


def test_a_replay_carries_the_barrier_its_run_met():
    from prefevo.web.replay import frame_ranges, scene, simulate

    task = placing_task()
    starts = held_out_starts(task, 2, 0.5)
    replays = simulate(genomes(2), task, ROBOT, starts)
    for shown, start in zip(replays, starts, strict=True):
        placed = task.placed(float(start[4]))
        assert shown["obstacles"] == scene(placed, ROBOT)["obstacles"]
        assert shown["obstacles"][0]["center"] == [float(start[4]), 1.0]
        assert shown["edge_point"] == [1.0 + float(start[4]), 1.0]
        poses = np.asarray(shown["poses"]).reshape(shown["frames"], 5, 7)
        assert np.allclose(shown["ranges"], frame_ranges(poses, placed, ROBOT), atol=2e-3)
    (own,) = simulate(genomes(1), task, ROBOT)  # the task's own starts: the first one's
    assert own["obstacles"][0]["center"][0] == task.start_angles()[0, 4]
    (kept,) = simulate(genomes(1), task.model_copy(update={"placement_x_m": 0.0}), ROBOT)
    assert "obstacles" not in kept  # the scene's are the walk's


def test_a_measure_of_one_fixed_world_refuses_a_placing_world():
    import argparse

    from prefevo.cli.argtypes import chosen_world

    world_file = Path(__file__).resolve().parents[1] / "experiments/worlds/v2-half27-placed15.toml"
    args = argparse.Namespace(world=None, world_file=str(world_file))
    assert chosen_world(args).task.places_obstacles
    with pytest.raises(ConfigError) as refused:
        chosen_world(args, fixed_obstacles=True)
    assert refused.value.problems == [
        "world 'v2-half27-placed15' places its obstacles anew at each start "
        "(placement_x_m), and this measure steps one fixed world"
    ]


def test_the_instrument_tells_the_placements_part_of_the_spread_from_the_hips():
    """In a placing world every perturbed start moves the barrier too; ``measure`` runs
    the same starts' placements with the hips exact beside them ("0"), whose ends are
    those of the placed worlds run alone; in a fixed world there is no such column."""
    from prefevo.cli.robustness import format_table
    from prefevo.run.robustness import measure, start_degrees

    task = placing_task()
    weights = genomes(1)
    (result,) = measure(weights, ["w"], task, ROBOT, draws=1, starts=3)
    assert list(result.start_spread) == ["0", "0.1", "0.5", "2"] == list(result.light_share)
    shifts = held_out_starts(task, 3, 0.5)[:, 4]
    assert np.array_equal(shifts, held_out_starts(task, 3, 0.0)[:, 4])  # the same placements
    rest = evaluate(weights, task, ROBOT, hip_angles=np.zeros((1, 5)))
    ends = [
        evaluate(weights, task.placed(float(s)), ROBOT, hip_angles=np.zeros((1, 4))).position_end[0]
        for s in shifts
    ]
    spread = np.median(np.linalg.norm(np.array(ends) - rest.position_end[0], axis=1))
    assert result.start_spread["0"] == float(spread) and spread > 0
    assert "placed, hips exact" in format_table([result])
    fixed = task.model_copy(update={"placement_x_m": 0.0})
    assert start_degrees(fixed) == (0.1, 0.5, 2.0)
    (plain,) = measure(weights, ["w"], fixed, ROBOT, draws=1, starts=3)
    assert list(plain.start_spread) == ["0.1", "0.5", "2"]
    assert "placed, hips exact" not in format_table([plain])
