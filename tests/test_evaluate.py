import math

import mujoco
import numpy as np
import pytest

from prefevo.robot import evaluate as evaluate_module
from prefevo.robot import sensors
from prefevo.robot.controller import (
    motor_outputs,
    motor_outputs_reference,
    random_genomes,
    validate_genomes,
)
from prefevo.robot.episodes import Episodes
from prefevo.robot.evaluate import evaluate
from prefevo.robot.measures import distance, end_state_photo, fitness_from_photo_error
from prefevo.robot.model import build_model
from prefevo.robot.parameters import (
    DEFAULT_ROBOT,
    LEG_NAMES,
    PHOTO_BODIES,
    PHOTO_LEG_FACINGS,
    RobotParameters,
)
from prefevo.robot.reference import reference_genome
from prefevo.robot.sensors import photo
from prefevo.task import Task, paper_task


def test_eq1_hand_computed():
    # every sensor exactly at s^(r): f = 1
    assert fitness_from_photo_error(np.array([0.0]), 1000)[0] == 1.0
    # each of the 5 sensors off by 0.2 at each of T steps: f = 1 / (1 + 0.2)
    steps = 10
    error = np.array([5 * steps * 0.2])
    assert fitness_from_photo_error(error, steps)[0] == pytest.approx(1.0 / 1.2)


def test_eq6_eq7_hand_computed():
    points = np.array([[7.5, 7.0], [4.5, 3.0]])
    np.testing.assert_allclose(distance(points, (4.5, 3.0)), [5.0, 0.0])  # eq. 6
    np.testing.assert_allclose(distance(np.array([[3.0, 2.0]]), (0.0, 6.0)), [5.0])  # eq. 7


def test_fitness_equals_eq1_over_recorded_poses(short_task):
    genomes = random_genomes(np.random.default_rng(3), 3)
    behaviors = evaluate(genomes, short_task, pose_every=1)
    assert behaviors.poses is not None
    bodies_xy = behaviors.poses[:, 1:, :, :2]  # steps 1..T, the five bodies
    values = photo(bodies_xy, short_task.target, short_task.light_falloff)
    error = np.abs(values - end_state_photo(short_task)).sum(axis=(1, 2))
    np.testing.assert_allclose(
        behaviors.fitness, fitness_from_photo_error(error, short_task.steps), rtol=1e-12
    )
    # positions at T/2 and T are the recorded torso positions
    half = short_task.half_step
    np.testing.assert_array_equal(behaviors.position_half, behaviors.poses[:, half, 0, :2])
    np.testing.assert_array_equal(behaviors.position_end, behaviors.poses[:, -1, 0, :2])
    np.testing.assert_array_equal(
        behaviors.max_y, np.maximum(behaviors.poses[:, :, 0, 1].max(axis=1), 0.0)
    )


def test_result_shapes(short_task):
    b = evaluate(random_genomes(np.random.default_rng(0), 4), short_task)
    assert b.fitness.shape == (4,) and b.d_edge.shape == (4,)
    assert b.sensors_half.shape == (4, 6) and b.sensors_end.shape == (4, 6)
    assert ((b.sensors_half[:, 5] >= 0) & (b.sensors_half[:, 5] < 1)).all()
    assert ((b.fitness > 0) & (b.fitness <= 1)).all()


@pytest.mark.bit_exact
def test_bit_identical_whatever_batch_and_threads(short_task):
    genomes = random_genomes(np.random.default_rng(7), 9)
    alone = evaluate(genomes[4:5], short_task, threads=1)
    in_batch = evaluate(genomes, short_task, threads=2)
    reordered = evaluate(genomes[::-1], short_task, threads=1)
    for field in ("fitness", "position_half", "position_end", "sensors_half", "sensors_end"):
        a = getattr(alone, field)[0]
        assert getattr(in_batch, field)[4].tobytes() == a.tobytes(), field
        assert getattr(reordered, field)[4].tobytes() == a.tobytes(), field


def test_controller_outputs_independent_of_batch():
    rng = np.random.default_rng(1)
    weights = rng.normal(size=(33, 4, 10))
    inputs = rng.uniform(size=(33, 10))
    together = motor_outputs(weights, inputs)
    for i in (0, 17, 32):
        assert motor_outputs(weights[i : i + 1], inputs[i : i + 1]).tobytes() == (
            together[i : i + 1].tobytes()
        )
    np.testing.assert_allclose(together[5], np.tanh(weights[5] @ inputs[5]))


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((3, 39)), "shape"),
        (np.zeros((2, 4, 10)), "shape"),
        (np.zeros((0, 40)), "at least one"),
        (np.full((2, 40), np.nan), "NaN"),
        (np.where(np.eye(2, 40) > 0, np.inf, 0.0), "infinite"),
    ],
)
def test_bad_genomes(short_task, bad, message):
    with pytest.raises(ValueError, match=message):
        evaluate(bad, short_task)


def test_bad_options(short_task):
    genome = np.zeros(40)
    with pytest.raises(ValueError, match="threads"):
        evaluate(genome, short_task, threads=0)
    with pytest.raises(ValueError, match="pose_every"):
        evaluate(genome, short_task, pose_every=0)


def test_single_genome_accepted():
    assert validate_genomes(np.zeros(40)).shape == (1, 40)


@pytest.mark.engine_bound
def test_reference_controller_walks_around_the_barrier(task):
    b = evaluate(reference_genome(), task)
    assert b.d_end[0] < 1.0, "ends within a body length of the target"
    assert b.max_y[0] > task.cleared_y, "gets past the barrier"
    assert b.position_half[0, 0] > 3.0, "passes the barrier's right edge"


@pytest.mark.engine_bound
def test_walking_into_the_barrier_is_worse_than_going_around(task):
    """Calibration (b): the fitness-only optimum found by CMA-ES is stuck at the
    barrier, and the reference controller that goes around scores higher (eq. 1),
    so the barrier is a local, not the global, optimum."""
    from importlib import resources

    with resources.files("prefevo.data").joinpath("barrier_controller.npy").open("rb") as f:
        barrier = np.load(f)
    b = evaluate(np.stack([reference_genome(), barrier]), task)
    assert b.max_y[1] < task.cleared_y and b.d_end[1] > 3.0  # stuck in front of the barrier
    assert b.fitness[0] > b.fitness[1]


@pytest.mark.bit_exact
def test_controller_sum_is_the_sequential_loop_bit_for_bit():
    from prefevo.robot.controller import motor_outputs_reference

    rng = np.random.default_rng(5)
    for n in (1, 7, 30, 64):
        weights = rng.normal(0, 3, size=(n, 4, 10))
        inputs = rng.uniform(size=(n, 10))
        assert motor_outputs(weights, inputs).tobytes() == (
            motor_outputs_reference(weights, inputs).tobytes()
        )


def _plain_direction_gain(body, facing, light) -> float:
    """The directional photosensor's (1 + cos a) / 2 in plain Python floats."""
    to_x, to_y = light[0] - body[0], light[1] - body[1]
    distance = math.sqrt(to_x * to_x + to_y * to_y)
    if distance == 0.0:
        return 1.0
    length = math.sqrt(facing[0] * facing[0] + facing[1] * facing[1]) * distance
    cos = (facing[0] * to_x + facing[1] * to_y) / length if length > 0.0 else 0.0
    return (1.0 + min(max(cos, -1.0), 1.0)) * 0.5


def _evaluate_plainly(genome: np.ndarray, task, robot=DEFAULT_ROBOT) -> dict[str, np.ndarray]:
    """One robot on its own MjData, every formula written out and recomputed each step:
    what the engine's buffers, views and windowed sums must reproduce bit for bit."""
    model = build_model(task, robot)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    bodies = [model.body(name).id for name in PHOTO_BODIES]
    torso = model.body("torso").id
    touch_adr = [model.sensor(f"{name}_touch").adr[0] for name in LEG_NAMES]
    weights = genome.reshape(1, 4, robot.n_inputs)
    target_photo = end_state_photo(task, robot)

    def read(step: int) -> np.ndarray:
        touch = sensors.touch(data.sensordata[touch_adr])
        light = sensors.photo(data.xpos[None, bodies, :2].copy(), task.target, task.light_falloff)
        if robot.photo_directional:
            r = data.xmat[torso]  # row-major: r[3 * row + column]
            facings = [(r[1], r[4])] + [
                (r[0] * cx + r[1] * cy, r[3] * cx + r[4] * cy) for cx, cy in PHOTO_LEG_FACINGS
            ]
            gains = [
                _plain_direction_gain(data.xpos[body, :2], facing, task.target)
                for body, facing in zip(bodies, facings, strict=True)
            ]
            light = light * np.array(gains)
        heading = sensors.compass(data.xmat[None, torso, [1, 4]].copy())
        clock = list(robot.clock(step)) if robot.has_clock else []
        return np.concatenate([touch, light[0], heading, clock])

    motor_range = np.radians(robot.motor_range_deg)
    inputs, error, max_y, half = read(0), np.zeros(1), data.xpos[torso, 1], {}
    for step in range(1, task.steps + 1):
        data.ctrl[:] = motor_outputs_reference(weights, inputs[None])[0] * motor_range
        mujoco.mj_step(model, data)
        inputs = read(step)
        if step > task.fitness_start:  # eq. 1's window (all T unless fitness_steps)
            error = error + np.abs(inputs[4:9] - target_photo).sum()
        max_y = max(max_y, data.xpos[torso, 1])
        if step == task.half_step:
            half = {"position_half": data.xpos[torso, :2].copy(), "sensors_half": inputs[4:10]}
    return {
        **half,
        "position_end": data.xpos[torso, :2].copy(),
        "sensors_end": inputs[4:10],
        "max_y": np.array(max_y),
        "fitness": fitness_from_photo_error(error, task.fitness_count)[0],
    }


@pytest.mark.bit_exact
def test_engine_equals_a_plain_per_robot_loop_bit_for_bit(short_task):
    # T = 250 spans several of the engine's summing windows and ends inside one.
    task = short_task.model_copy(update={"steps": 250})
    genomes = np.vstack([random_genomes(np.random.default_rng(11), 3) * 2, reference_genome()])
    behaviors = evaluate(genomes, task, threads=2)
    for i, genome in enumerate(genomes):
        expected = _evaluate_plainly(genome, task)
        for field, value in expected.items():
            assert getattr(behaviors, field)[i].tobytes() == value.tobytes(), (i, field)


@pytest.fixture(params=["compiled", "numpy"])
def engine_path(request, monkeypatch):
    """Run a test on the compiled control step and on the numpy formulas."""
    if request.param == "numpy":
        monkeypatch.setattr(evaluate_module, "_kernel", lambda: None)
    elif evaluate_module._kernel() is None:
        pytest.skip("the compiled step is not available here")
    return request.param


DIRECTIONAL = RobotParameters(photo_directional=True)


@pytest.mark.bit_exact
def test_directional_engine_equals_a_plain_per_robot_loop_bit_for_bit(short_task, engine_path):
    task = short_task.model_copy(update={"steps": 250})
    genomes = np.vstack([random_genomes(np.random.default_rng(12), 3) * 2, reference_genome()])
    behaviors = evaluate(genomes, task, DIRECTIONAL, threads=2)
    for i, genome in enumerate(genomes):
        expected = _evaluate_plainly(genome, task, DIRECTIONAL)
        for field, value in expected.items():
            assert getattr(behaviors, field)[i].tobytes() == value.tobytes(), (i, field)


CLOCKED = RobotParameters(photo_directional=True, clock_hz=1.0)


def test_a_clock_on_both_engine_paths_is_the_plain_loop_bit_for_bit(short_task, engine_path):
    """A robot with a clock: two more inputs after the compass, 48 weights; both step
    loops give the plain loop's bits."""
    task = short_task.model_copy(update={"steps": 250})
    genomes = random_genomes(np.random.default_rng(14), 3, CLOCKED.n_weights) * 2
    behaviors = evaluate(genomes, task, CLOCKED, threads=2)
    for i, genome in enumerate(genomes):
        for field, value in _evaluate_plainly(genome, task, CLOCKED).items():
            assert getattr(behaviors, field)[i].tobytes() == value.tobytes(), (i, field)
    plain = evaluate(genomes[:, :40], task, DIRECTIONAL, threads=2)
    assert not np.array_equal(plain.d_end, behaviors.d_end)  # the clock drives the legs
    with pytest.raises(ValueError, match=r"shape \(n, 48\)"):
        evaluate(genomes[:, :40], task, CLOCKED)


def test_a_robot_without_a_clock_keeps_its_stored_form():
    assert "clock_hz" not in RobotParameters().model_dump()
    assert RobotParameters().n_weights == 40 and CLOCKED.n_weights == 48
    assert RobotParameters.model_validate(CLOCKED.model_dump()) == CLOCKED
    assert CLOCKED.clock(0) == (0.0, 2.0)  # sin and cos at t = 0, times the amplitude


LAGGED = RobotParameters(photo_directional=True, motor_timeconst=0.1)


def test_a_motor_lag_on_both_engine_paths_is_the_plain_loop_bit_for_bit(short_task, engine_path):
    """The motors' lag lives in the model (MuJoCo's filter on ctrl): both step loops
    still give the plain loop's bits, and the lag changes the walk."""
    task = short_task.model_copy(update={"steps": 250})
    genomes = random_genomes(np.random.default_rng(16), 3) * 2
    behaviors = evaluate(genomes, task, LAGGED, threads=2)
    for i, genome in enumerate(genomes):
        for field, value in _evaluate_plainly(genome, task, LAGGED).items():
            assert getattr(behaviors, field)[i].tobytes() == value.tobytes(), (i, field)
    assert not np.array_equal(evaluate(genomes, task, DIRECTIONAL).d_end, behaviors.d_end)


def test_the_motor_lag_is_a_first_order_filter_with_its_time_constant(short_task):
    """A command held from rest: the servo's target after t seconds is the command
    times 1 - exp(-t / tau) (MuJoCo's exact filter), and a robot without a lag has no
    filter state and keeps its stored form."""
    model = build_model(short_task, LAGGED)
    data = mujoco.MjData(model)
    data.ctrl[:] = 0.5
    mujoco.mj_step(model, data, nstep=5)
    elapsed = 5 * LAGGED.timestep
    assert np.allclose(data.act, 0.5 * (1 - math.exp(-elapsed / 0.1)), rtol=1e-12)
    assert build_model(short_task, DIRECTIONAL).na == 0 and model.na == 4
    assert "motor_timeconst" not in RobotParameters().model_dump()
    assert RobotParameters.model_validate(LAGGED.model_dump()) == LAGGED


def test_isotropic_plain_loop_on_both_engine_paths(short_task, engine_path):
    task = short_task.model_copy(update={"steps": 100})
    genomes = random_genomes(np.random.default_rng(13), 3) * 2
    behaviors = evaluate(genomes, task, threads=2)
    for i, genome in enumerate(genomes):
        for field, value in _evaluate_plainly(genome, task).items():
            assert getattr(behaviors, field)[i].tobytes() == value.tobytes(), (i, field)


# T = 250 in summing windows of 100: eq. 1 over the last 150 steps starts a window, over
# the last 151 begins on a window's last step, over the last 1 reads the end alone.
@pytest.mark.parametrize("fitness_steps", [1, 7, 150, 151, 250])
def test_eq1_over_the_last_steps_equals_a_plain_loop_on_both_paths(
    short_task, engine_path, fitness_steps
):
    task = Task.model_validate(
        {**short_task.model_dump(), "steps": 250, "fitness_steps": fitness_steps}
    )
    genomes = np.vstack([random_genomes(np.random.default_rng(15), 2) * 2, reference_genome()])
    behaviors = evaluate(genomes, task, threads=2)
    whole = evaluate(genomes, task.model_copy(update={"fitness_steps": None}), threads=2)
    assert (behaviors.fitness == whole.fitness).all() == (fitness_steps == 250)
    assert behaviors.d_end.tobytes() == whole.d_end.tobytes()  # the walks are the same
    for i, genome in enumerate(genomes):
        for field, value in _evaluate_plainly(genome, task).items():
            assert getattr(behaviors, field)[i].tobytes() == value.tobytes(), (i, field)
    episodes = Episodes(task, n=len(genomes))
    weights, inputs = genomes.reshape(-1, 4, 10), episodes.reset()
    while not episodes.done:
        episodes.step(motor_outputs(weights, inputs))
        inputs = episodes.inputs
    assert episodes.fitness().tobytes() == behaviors.fitness.tobytes()


def test_fitness_steps_is_checked_and_left_out_of_the_paper_form():
    assert "fitness_steps" not in paper_task().model_dump()  # stored tasks keep their form
    assert Task(fitness_steps=1).model_dump()["fitness_steps"] == 1
    assert Task(fitness_steps=1).fitness_start == 999
    with pytest.raises(ValueError, match="fitness_steps must be at most steps"):
        Task(steps=100, fitness_steps=101)
    with pytest.raises(ValueError, match="greater than or equal to 1"):
        Task(fitness_steps=0)


@pytest.mark.parametrize("robot", [DEFAULT_ROBOT, DIRECTIONAL], ids=["isotropic", "directional"])
@pytest.mark.bit_exact
def test_compiled_and_numpy_paths_give_the_same_bits(short_task, robot, monkeypatch):
    if evaluate_module._kernel() is None:
        pytest.skip("the compiled step is not available here")
    genomes = np.vstack([random_genomes(np.random.default_rng(14), 7) * 3, reference_genome()])
    compiled = evaluate(genomes, short_task, robot, threads=2, pose_every=40)
    monkeypatch.setattr(evaluate_module, "_kernel", lambda: None)
    plain = evaluate(genomes, short_task, robot, threads=2, pose_every=40)
    for field in ("fitness", "position_half", "position_end", "d_edge", "d_end", "max_y",
                  "sensors_half", "sensors_end", "poses"):  # fmt: skip
        assert getattr(compiled, field).tobytes() == getattr(plain, field).tobytes(), field


def test_directional_sensors_change_only_the_directional_robot(short_task):
    genomes = random_genomes(np.random.default_rng(15), 2)
    isotropic = evaluate(genomes, short_task)
    directional = evaluate(genomes, short_task, DIRECTIONAL)
    assert not np.array_equal(isotropic.sensors_half[:, :5], directional.sensors_half[:, :5])
    assert ((directional.sensors_half[:, :5] >= 0) & (directional.sensors_half[:, :5] <= 1)).all()


def test_recorded_controls_replay_the_engine(short_task):
    genomes = random_genomes(np.random.default_rng(16), 3)
    behaviors, controls = evaluate_module._recorded_controls(genomes, short_task)
    assert controls.shape == (3, short_task.steps, 4)
    assert (np.abs(controls) <= np.radians(45.0)).all()
    assert behaviors.fitness.tobytes() == evaluate(genomes, short_task).fitness.tobytes()
    model = build_model(short_task)
    torso = model.body("torso").id
    for i in range(3):  # a plain MjData given the recorded commands moves the same
        data = mujoco.MjData(model)
        for ctrl in controls[i]:
            data.ctrl[:] = ctrl
            mujoco.mj_step(model, data)
        assert data.xpos[torso, :2].tobytes() == behaviors.position_end[i].tobytes()


def test_episodes_with_a_clock_are_evaluate_bit_for_bit(short_task):
    from prefevo.robot.controller import motor_outputs
    from prefevo.robot.episodes import Episodes

    genomes = random_genomes(np.random.default_rng(15), 2, CLOCKED.n_weights)
    behaviors = evaluate(genomes, short_task, CLOCKED)
    episodes = Episodes(short_task, CLOCKED, n=2)
    episodes.reset()
    assert episodes.inputs.shape == (2, 12)
    while not episodes.done:
        episodes.step(motor_outputs(genomes.reshape(2, 4, 12), episodes.inputs))
    assert episodes.d_end().tobytes() == behaviors.d_end.tobytes()


def test_a_trial_of_a_robot_with_a_clock_evolves_48_weights():
    from prefevo.config import trial_config
    from prefevo.run.lockstep import run_trial

    config = trial_config(
        {
            "variant": "fs",
            "seed": 2,
            "generations": 2,
            "population": 4,
            "robot": CLOCKED.model_dump(),
            "task": {"steps": 40},
        }  # fmt: skip
    )
    assert config.robot.clock_hz == 1.0
    result = run_trial(config)
    assert result.final_genomes.shape == (4, 48)
