"""Rangefinders (RobotParameters.rangefinder_angles_deg): the readings against geometry,
both step loops against a plain per-robot loop, and the robot's stored form."""

import math

import mujoco
import numpy as np
import pytest
from pydantic import ValidationError

from prefevo.robot import evaluate as evaluate_module
from prefevo.robot import sensors
from prefevo.robot.controller import motor_outputs, motor_outputs_reference, random_genomes
from prefevo.robot.episodes import Episodes
from prefevo.robot.evaluate import evaluate
from prefevo.robot.measures import end_state_photo, fitness_from_photo_error
from prefevo.robot.model import build_model
from prefevo.robot.parameters import LEG_NAMES, PHOTO_BODIES, RobotParameters
from prefevo.robot.readout import sense_at
from prefevo.task import Box, Task, paper_task

RAYS = RobotParameters(rangefinder_angles_deg=(25.0, -25.0, 90.0), rangefinder_range=4.0)
"""Three rays; at 4 m the paper's barrier (front face 2.9 m ahead) is in range at the start."""
HALF = 0.35  # the torso's half width and length (RobotParameters.torso_half)


def _one_barrier(y: float = 3.0, top: float = 1.0) -> Task:
    return paper_task().model_copy(
        update={"obstacles": (Box(center=(0.0, y), half_size=(4.5, 0.1, top / 2)),)}
    )


def test_a_ray_straight_ahead_reads_the_gap_to_the_barrier(task):
    robot = RobotParameters(rangefinder_angles_deg=(0.0,), rangefinder_range=2.5)
    # torso centre at y; the barrier's near face at 2.9; the torso's front at y + 0.35
    readings = sense_at(task, [[0.0, y, 0.0, 0.0] for y in (0.0, 1.0, 2.0, 2.55)], robot)
    gaps = 2.9 - (np.array([0.0, 1.0, 2.0, 2.55]) + HALF)
    expected = np.clip(1.0 - gaps / 2.5, 0.0, 1.0)
    np.testing.assert_allclose(readings.ranges[:, 0], expected, atol=1e-9)
    assert readings.ranges[0, 0] == 0.0 and readings.ranges[3, 0] == 1.0  # out of range; contact


def test_a_ray_at_an_angle_reads_along_its_slant(task):
    robot = RobotParameters(rangefinder_angles_deg=(25.0, -25.0), rangefinder_range=2.5)
    readings = sense_at(task, [[1.0, 1.2, 0.0, 0.0]], robot)
    slant = (2.9 - 1.2) / math.cos(math.radians(25.0))  # to the barrier's face
    to_side = HALF / math.cos(math.radians(25.0))  # the ray leaves the torso's front
    np.testing.assert_allclose(readings.ranges[0], 1.0 - (slant - to_side) / 2.5, atol=1e-9)


def test_a_turned_robot_sees_the_barrier_with_its_side_ray(task):
    robot = RobotParameters(rangefinder_angles_deg=(0.0, 90.0, -90.0), rangefinder_range=2.5)
    # heading 90 (counter-clockwise from +y): forward is -x; the ray at -90 deg points +y
    readings = sense_at(task, [[0.0, 1.5, 0.0, 90.0]], robot)
    ahead, left, right = readings.ranges[0]
    assert ahead == 0.0 and left == 0.0  # along the barrier, and away from it
    np.testing.assert_allclose(right, 1.0 - (2.9 - 1.5 - HALF) / 2.5, atol=1e-9)


def test_no_reading_where_there_is_nothing_to_see(task):
    # beside the barrier's end, facing past it; behind it; over it; and with no obstacle
    readings = sense_at(
        task, [[6.0, 2.0, 0.0, 0.0], [0.0, 3.8, 0.0, 0.0], [0.0, 1.5, 1.0, 0.0]], RAYS
    )
    assert (readings.ranges[:2] == 0.0).all()
    assert (readings.ranges[2] == 0.0).all()  # lifted 1 m: the rays pass above the top
    empty = paper_task().model_copy(update={"obstacles": ()})
    assert (sense_at(empty, [[0.0, 2.5, 0.0, 0.0]], RAYS).ranges == 0.0).all()


def test_the_floor_the_legs_and_the_light_are_not_seen():
    # a settled robot just short of the light, in a world without obstacles
    empty = paper_task().model_copy(update={"obstacles": (), "target": (0.0, 0.8)})
    readings = sense_at(empty, [[0.0, 0.0, 0.0, 0.0]], RAYS, settle_steps=100)
    assert readings.ranges.shape == (1, 3) and (readings.ranges == 0.0).all()


def test_a_pitched_torso_reads_in_the_horizontal_plane():
    directions, to_side = sensors.rangefinder_geometry((0.0, 30.0), (HALF, HALF))
    slabs = sensors.obstacle_slabs([(-4.5, 4.5, 2.9, 3.1, 1.0)])
    torso = np.array([[0.0, 1.0, 0.655]] * 2)
    pitch = math.radians(35.0)  # nose down: the forward axis keeps cos(pitch) of its length
    rotation = np.array([[[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, math.cos(pitch)]]])
    level, pitched = sensors.rangefinders(torso, rotation, directions, to_side, slabs, 2.5, 0.0)
    # the forward ray stays on its line; an oblique one turns with the torso, as a
    # sensor fixed to it would (its horizontal part is the projection)
    assert pitched[0] == level[0] == pytest.approx(1.0 - (1.9 - HALF) / 2.5, abs=1e-12)
    world_x, world_y = -math.sin(math.radians(30.0)), math.cos(math.radians(30.0)) * math.cos(pitch)
    slant = 1.9 / (world_y / math.hypot(world_x, world_y))
    assert pitched[1] == pytest.approx(1.0 - (slant - to_side[1]) / 2.5, abs=1e-12)
    assert pitched[1] < level[1]


def test_a_low_obstacle_below_the_rays_is_not_seen():
    low = _one_barrier(y=2.0, top=0.3)  # the rays run at the torso's centre, about 0.66 m
    high = _one_barrier(y=2.0, top=1.0)
    placement = [[0.0, 0.5, 0.0, 0.0]]
    assert (sense_at(low, placement, RAYS).ranges[0, :2] == 0.0).all()
    assert (sense_at(high, placement, RAYS).ranges[0, :2] > 0.0).all()


def _plain_ranges(data, torso: int, robot: RobotParameters, task: Task) -> list[float]:
    """Each ray against each box in Python floats: the slab method written out."""
    r = data.xmat[torso]  # row-major
    x, y, z = data.xpos[torso]
    ray_z = z + robot.rangefinder_height
    values = []
    for angle in robot.rangefinder_angles_deg:
        local_x, local_y = -math.sin(math.radians(angle)), math.cos(math.radians(angle))
        across = HALF / abs(local_x) if local_x != 0.0 else math.inf
        along = HALF / abs(local_y) if local_y != 0.0 else math.inf
        to_side = min(across, along)
        world_x, world_y = r[0] * local_x + r[1] * local_y, r[3] * local_x + r[4] * local_y
        length = math.sqrt(world_x * world_x + world_y * world_y)
        dx, dy = world_x / length, world_y / length
        nearest = math.inf
        for box in task.obstacles:
            spans = []
            for origin, d, (low, high) in ((x, dx, box.x_range), (y, dy, box.y_range)):
                if d == 0.0:
                    inside = low <= origin <= high
                    spans.append((-math.inf, math.inf) if inside else (math.inf, -math.inf))
                else:
                    a, b = (low - origin) / d, (high - origin) / d
                    spans.append((a, b) if a < b else (b, a))
            enter, leave = max(spans[0][0], spans[1][0]), min(spans[0][1], spans[1][1])
            if leave >= enter and leave >= 0.0 and 0.0 <= ray_z < 2.0 * box.half_size[2]:
                nearest = min(nearest, max(enter, 0.0))
        values.append(max(1.0 - max(nearest - to_side, 0.0) / robot.rangefinder_range, 0.0))
    return values


def _evaluate_plainly(genome, task: Task, robot: RobotParameters) -> dict[str, np.ndarray]:
    """One robot of the paper's isotropic kind with rays, on its own MjData."""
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
        heading = sensors.compass(data.xmat[None, torso, [1, 4]].copy())
        clock = list(robot.clock(step)) if robot.has_clock else []
        rays = _plain_ranges(data, torso, robot, task)
        rhythm = (
            [ray * c for ray in rays for c in clock] if robot.rangefinder_clock_products else []
        )
        return np.concatenate([touch, light[0], heading, clock, rays, rhythm])

    motor_range = np.radians(robot.motor_range_deg)
    inputs, error = read(0), np.zeros(1)
    ranges = [inputs[robot.rangefinder_columns]]
    for step in range(1, task.steps + 1):
        data.ctrl[:] = motor_outputs_reference(weights, inputs[None])[0] * motor_range
        mujoco.mj_step(model, data)
        inputs = read(step)
        ranges.append(inputs[robot.rangefinder_columns])
        error = error + np.abs(inputs[4:9] - target_photo).sum()
    return {
        "position_end": data.xpos[torso, :2].copy(),
        "sensors_end": inputs[4:10],
        "fitness": fitness_from_photo_error(error, task.fitness_count)[0],
        "ranges": np.array(ranges),
    }


@pytest.fixture(params=["compiled", "numpy"])
def engine_path(request, monkeypatch):
    if request.param == "numpy":
        monkeypatch.setattr(evaluate_module, "_kernel", lambda: None)
    elif evaluate_module._kernel() is None:
        pytest.skip("the compiled step is not available here")
    return request.param


CLOCKED_RAYS = RAYS.model_copy(update={"clock_hz": 1.0})
RHYTHM = RobotParameters(**{**CLOCKED_RAYS.model_dump(), "rangefinder_clock_products": True})
"""The rhythm the rays modulate: 10 + 2 + 3 + 6 inputs."""


@pytest.mark.bit_exact
@pytest.mark.parametrize(
    "robot", [RAYS, CLOCKED_RAYS, RHYTHM], ids=["rays", "clock-and-rays", "rhythm"]
)
def test_both_engine_paths_are_the_plain_loop_bit_for_bit(short_task, engine_path, robot):
    task = short_task.model_copy(update={"steps": 150, "start": (1.0, 1.2)})
    genomes = random_genomes(np.random.default_rng(21), 3, robot.n_weights) * 2
    behaviors = evaluate(genomes, task, robot, threads=2)
    for i, genome in enumerate(genomes):
        expected = _evaluate_plainly(genome, task, robot)
        assert (expected["ranges"] > 0.0).any()  # the barrier is seen on the way
        for field in ("position_end", "sensors_end", "fitness"):
            assert getattr(behaviors, field)[i].tobytes() == expected[field].tobytes(), (i, field)


def test_the_readings_steer_the_robot(short_task):
    task = short_task.model_copy(update={"steps": 150, "start": (1.0, 1.2)})
    genomes = random_genomes(np.random.default_rng(22), 2, RAYS.n_weights) * 2
    blind = genomes.reshape(2, 4, RAYS.n_inputs).copy()
    blind[:, :, RAYS.rangefinder_columns] = 0.0
    seeing, unseeing = evaluate(genomes, task, RAYS), evaluate(blind.reshape(2, -1), task, RAYS)
    assert not np.array_equal(seeing.d_end, unseeing.d_end)
    paper = evaluate(blind[:, :, :10].reshape(2, -1), task)  # zero ray weights: the paper's
    assert paper.d_end.tobytes() == unseeing.d_end.tobytes()


def test_episodes_with_rays_are_evaluate_bit_for_bit(short_task):
    task = short_task.model_copy(update={"start": (1.0, 1.2)})
    genomes = random_genomes(np.random.default_rng(23), 2, RAYS.n_weights)
    behaviors = evaluate(genomes, task, RAYS)
    episodes = Episodes(task, RAYS, n=2)
    episodes.reset()
    assert episodes.inputs.shape == (2, 13)
    while not episodes.done:
        episodes.step(motor_outputs(genomes.reshape(2, 4, 13), episodes.inputs))
    assert episodes.d_end().tobytes() == behaviors.d_end.tobytes()


def test_the_gym_observation_holds_the_rays():
    pytest.importorskip("gymnasium")
    from prefevo.envs.quadruped import observation_space

    space = observation_space(CLOCKED_RAYS)
    assert space.shape == (15,)
    assert (space.low[12:] == 0.0).all() and (space.high[12:] == 1.0).all()
    assert space.low[10] == -CLOCKED_RAYS.clock_amplitude


def test_a_trial_of_a_robot_with_rays_evolves_four_weights_a_ray():
    from prefevo.config import trial_config
    from prefevo.run.lockstep import run_trial

    config = trial_config(
        {
            "variant": "fs",
            "seed": 3,
            "generations": 2,
            "population": 4,
            "robot": RAYS.model_dump(),
            "task": {"steps": 40},
        }  # fmt: skip
    )
    assert config.robot == RAYS
    assert run_trial(config).final_genomes.shape == (4, 4 * 13)


def test_the_rhythm_the_rays_modulate_has_two_inputs_a_ray_after_them(short_task):
    assert RHYTHM.n_inputs == 21 and RHYTHM.product_columns == slice(15, 21)
    assert "rangefinder_clock_products" not in CLOCKED_RAYS.model_dump()
    episodes = Episodes(short_task.model_copy(update={"start": (1.0, 2.0)}), RHYTHM, n=1)
    inputs = episodes.reset()
    clock, ranges = inputs[0, RHYTHM.clock_columns], inputs[0, RHYTHM.rangefinder_columns]
    assert (ranges[:2] > 0.0).all()  # 0.55 m from the barrier: the rays at +-25 see it
    np.testing.assert_array_equal(inputs[0, 15:], np.outer(ranges, clock).ravel())
    with pytest.raises(ValidationError, match="needs a clock"):
        RobotParameters(rangefinder_angles_deg=(0.0,), rangefinder_clock_products=True)


def test_the_paper_robot_keeps_its_stored_form():
    assert "rangefinder_angles_deg" not in RobotParameters().model_dump()
    assert "rangefinder_range" not in RobotParameters(rangefinder_range=3.0).model_dump()
    assert RobotParameters.model_validate(RAYS.model_dump()) == RAYS
    assert RAYS.n_inputs == 13 and RAYS.n_weights == 52
    assert CLOCKED_RAYS.rangefinder_columns == slice(12, 15)


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"rangefinder_angles_deg": (200.0,)}, "within -180 .. 180"),
        ({"rangefinder_angles_deg": (10.0, 10.0)}, "two rays at one angle"),
        ({"rangefinder_angles_deg": (-180.0, 180.0)}, "two rays at one angle"),
        ({"rangefinder_angles_deg": tuple(range(17))}, "at most 16"),
        ({"rangefinder_angles_deg": (0.0,), "rangefinder_range": 0.0}, "greater than 0"),
        ({"rangefinder_angles_deg": (0.0,), "rangefinder_range": -1.0}, "greater than 0"),
        ({"rangefinder_angles_deg": (0.0,), "rangefinder_height": 0.2}, "within the torso"),
        ({"rangefinder_angles_deg": (float("nan"),)}, "finite"),
    ],
)
def test_bad_rangefinders_are_refused(fields, message):
    with pytest.raises(ValidationError, match=message):
        RobotParameters(**fields)


def _exits(capsys, *argv: str) -> tuple[int, list[str]]:
    from prefevo.cli import main

    try:
        code = main(list(argv))
    except SystemExit as stop:
        code = int(stop.code or 0)
    return code, capsys.readouterr().err.strip().splitlines()


BAD_RAYS = {
    "an angle outside +-180": ("rangefinder_angles_deg = [200.0]", "within -180 .. 180"),
    "two rays at one angle": ("rangefinder_angles_deg = [10.0, 10.0]", "two rays at one angle"),
    "a range of 0": ("rangefinder_angles_deg = [0.0]\nrangefinder_range = 0", "greater than 0"),
    "a ray above the torso": (
        "rangefinder_angles_deg = [0.0]\nrangefinder_height = 0.5",
        "within the torso",
    ),
}


@pytest.mark.parametrize("what", sorted(BAD_RAYS))
def test_a_bad_rangefinder_in_a_world_file_is_one_line_and_exit_2(what, tmp_path, capsys):
    robot, says = BAD_RAYS[what]
    world = tmp_path / "world.toml"
    world.write_text(f'name = "rays"\ndescription = "bad"\nbase = "v2"\n\n[robot]\n{robot}\n')
    out = tmp_path / "t.db"
    code, lines = _exits(
        capsys, "trial", "--variant", "fs", "--world-file", str(world), "--seed", "1",
        "--generations", "2", "--out", str(out),
    )  # fmt: skip
    assert code == 2 and len(lines) == 1 and says in lines[0], lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["world.toml"]  # nothing written


def test_a_rangefinder_experiment_is_not_resumed_under_a_robot_without(tmp_path, capsys):
    rays = tmp_path / "rays.toml"
    rays.write_text(
        'name = "probe"\nseed = 1\nworld = "v2"\nvariants = ["fs"]\ngenerations = 2\n'
        "chunk = 1\n\n[robot]\nphoto_directional = true\n"
        "rangefinder_angles_deg = [25.0, -25.0]\n\n[trial]\npopulation = 4\n\n[task]\nsteps = 40\n"
    )
    without = tmp_path / "without.toml"
    without.write_text(rays.read_text().replace("rangefinder_angles_deg = [25.0, -25.0]\n", ""))
    out = tmp_path / "r.db"
    common = ["--trials", "1", "--workers", "1", "--quiet", "--out", str(out)]
    assert _exits(capsys, "experiment", str(rays), *common)[0] == 0
    before = out.read_bytes()
    code, lines = _exits(capsys, "experiment", str(without), *common)
    assert code == 2 and len(lines) == 1, lines
    assert "robot.rangefinder_angles_deg" in lines[0] and "another configuration" in lines[0]
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.db", "rays.toml", "without.toml"]


@pytest.mark.bit_exact
def test_a_trial_with_rays_resumes_from_its_checkpoint_bit_for_bit():
    import json

    from prefevo.config import trial_config
    from prefevo.run.lockstep import run_trial
    from test_trial import digest

    config = trial_config(
        {
            "variant": "fs-ppl",
            "user_model": "oracle",
            "seed": 4,
            "generations": 6,
            "population": 6,
            "search": "cma-es",
            "checkpoint_every": 3,
            "latency": 5,
            "train_after_round": 5,
            "query_interval": 2,
            "robot": json.loads(json.dumps(CLOCKED_RAYS.model_dump(mode="json"))),
            "task": {"steps": 60, "start": [1.0, 1.2]},
        }  # fmt: skip
    )
    assert config.robot == CLOCKED_RAYS  # through JSON, as a store keeps it
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert whole.final_genomes.shape == (6, 4 * 15)
    resumed = run_trial(config, resume_from=checkpoints[min(checkpoints)])
    assert digest(resumed) == digest(whole)


# MuJoCo's own rangefinder, for the viewer and the instrument that measures it
# (scripts/native_rangefinders.py): never in the model prefevo simulates.

SIX = RAYS.model_copy(update={"rangefinder_angles_deg": (18.0, -18.0, 54.0, -54.0, 90.0, -90.0)})
SIMULATED_MJCF = {
    "v1": "2eb4e9c79d47f6d06f7f00264993e89f88b809d33b22ec4379e9c46d5473a328",
    "v2": "43023a8498375064ce29ebe6c9c9dc8d7c5c0f04338cd12ce33c66a55ccef329",
}
"""The simulated MJCF's digests before MuJoCo's rangefinders could be added: the
compiled-model cache and every stored result's model keep them."""


@pytest.mark.parametrize("name", sorted(SIMULATED_MJCF))
def test_the_simulated_mjcf_is_unchanged_with_rays_or_without(name):
    import hashlib

    from prefevo.robot.model import build_mjcf
    from prefevo.world import world_named

    world = world_named(name)
    with_rays = world.robot.model_copy(
        update={"rangefinder_angles_deg": SIX.rangefinder_angles_deg, "rangefinder_range": 4.0}
    )
    for robot in (world.robot, with_rays):
        xml = build_mjcf(world.task, robot)
        assert hashlib.sha256(xml.encode()).hexdigest() == SIMULATED_MJCF[name]
        assert build_mjcf(world.task, robot, native_rangefinders=False) == xml
        assert build_model(world.task, robot).nsensor == 4
    # a robot without rays has no rangefinder to add
    assert build_mjcf(world.task, world.robot, native_rangefinders=True) == build_mjcf(
        world.task, world.robot
    )


def _native_model(task: Task, robot: RobotParameters) -> mujoco.MjModel:
    from prefevo.robot.model import build_mjcf

    return mujoco.MjModel.from_xml_string(build_mjcf(task, robot, native_rangefinders=True))


def test_native_rangefinders_come_after_the_touch_sensors_and_leave_the_physics(task):
    native, simulated = _native_model(task, SIX), build_model(task, SIX)
    assert native.nsensor == 4 + 6 and list(native.sensor_adr) == list(range(10))
    assert [native.sensor(i).name for i in range(4)] == [f"{n}_touch" for n in LEG_NAMES]
    assert [native.sensor(4 + k).name for k in range(6)] == [f"ray_{k}" for k in range(6)]
    assert (native.sensor_cutoff[4:] == SIX.rangefinder_range).all()
    controls = np.random.default_rng(5).uniform(-0.8, 0.8, size=(300, 4))
    datas = [mujoco.MjData(native), mujoco.MjData(simulated)]
    for model, data in zip((native, simulated), datas, strict=True):
        mujoco.mj_forward(model, data)
    for ctrl in controls:
        for model, data in zip((native, simulated), datas, strict=True):
            data.ctrl[:] = ctrl
            mujoco.mj_step(model, data)
        assert datas[0].qpos.tobytes() == datas[1].qpos.tobytes()
        assert datas[0].sensordata[:4].tobytes() == datas[1].sensordata[:4].tobytes()


def _placed(model: mujoco.MjModel, x: float, y: float, heading_deg: float, pitch_deg=0.0):
    """A robot's data placed by hand: torso at (x, y) at its standing height, turned by
    ``heading_deg`` about +z, then pitched nose down by ``pitch_deg``."""
    data = mujoco.MjData(model)
    yaw, pitch = math.radians(heading_deg) / 2.0, math.radians(pitch_deg) / 2.0
    turn = np.array([math.cos(yaw), 0.0, 0.0, math.sin(yaw)])
    nose_down = np.array([math.cos(pitch), -math.sin(pitch), 0.0, 0.0])  # about torso x
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, turn, nose_down)
    data.qpos[:7] = [x, y, model.body("torso").pos[2], *quat]
    mujoco.mj_forward(model, data)
    return data


def test_a_native_rangefinder_on_a_level_torso_reads_the_analytic_gap(task):
    robot = RobotParameters(rangefinder_angles_deg=(0.0, 25.0, 90.0), rangefinder_range=2.5)
    model = _native_model(task, robot)
    for y in (0.0, 1.0, 2.0):
        data = _placed(model, 1.0, y, 0.0)
        analytic = sense_at(task, [[1.0, y, 0.0, 0.0]], robot).ranges[0]
        distance = data.sensordata[4:]
        native = np.where(distance < 0.0, 0.0, np.clip(1.0 - distance / 2.5, 0.0, 1.0))
        np.testing.assert_allclose(native, analytic, atol=1e-9)
    # the barrier's face 2.9 m ahead, beyond range: the cutoff clips the distance
    assert data.sensordata[4] == pytest.approx(2.9 - 2.0 - HALF)
    assert _placed(model, 1.0, 0.0, 0.0).sensordata[4] == 2.5  # 2.55 m away: clipped
    assert _placed(model, 1.0, 0.0, 0.0).sensordata[6] == -1.0  # the left ray: nothing


def test_a_pitched_native_rangefinder_reads_the_floor_where_the_rays_do_not():
    empty = paper_task().model_copy(update={"obstacles": ()})
    robot = RobotParameters(rangefinder_angles_deg=(0.0,), rangefinder_range=4.0)
    model = _native_model(empty, robot)
    data = _placed(model, 0.0, 0.0, 0.0, pitch_deg=15.0)
    site = model.site("ray_0").id
    floor_at = data.site_xpos[site][2] / math.sin(math.radians(15.0))  # down the slope
    assert data.sensordata[4] == pytest.approx(floor_at, rel=1e-9) and floor_at < 4.0
    torso = model.body("torso").id
    from prefevo.robot.readout import rotation_xy

    rays = sensors.rangefinders(
        data.xpos[None, torso].copy(),
        rotation_xy(data.xmat[torso][None]),
        *sensors.rangefinder_geometry((0.0,), (HALF, HALF)),
        sensors.obstacle_slabs([]),
        4.0,
        0.0,
    )
    assert rays[0, 0] == 0.0  # the rays read the obstacles only


def test_the_3d_page_gets_the_rays_and_their_readings_frame_by_frame(short_task):
    from prefevo.web.replay import frame_ranges, pose_every, scene, simulate

    task = short_task.model_copy(update={"start": (1.0, 1.2)})
    rays = scene(task, RAYS)["robot"]["rangefinders"]
    assert len(rays) == 3 and rays[0]["direction"] == pytest.approx([-0.4226, 0.9063], abs=1e-4)
    assert rays[0]["from"][1] == pytest.approx(HALF)  # leaves the torso's front
    genome = random_genomes(np.random.default_rng(24), 1, RAYS.n_weights)
    (shown,) = simulate(genome, task, RAYS)
    assert len(shown["ranges"]) == shown["frames"] and len(shown["ranges"][0]) == 3
    # the drawn readings are the controller's, from the poses instead of the bits
    every = pose_every(task)
    behaviors = evaluate(genome, task, RAYS, pose_every=every)
    episodes = Episodes(task, RAYS, n=1)
    read = [episodes.reset()[0, RAYS.rangefinder_columns].copy()]
    while not episodes.done:
        episodes.step(motor_outputs(genome.reshape(1, 4, -1), episodes.inputs))
        if episodes.steps_done % every == 0:
            read.append(episodes.inputs[0, RAYS.rangefinder_columns].copy())
    drawn = frame_ranges(behaviors.poses[0], task, RAYS)
    np.testing.assert_allclose(drawn, np.array(read), atol=1e-9)
    assert (drawn > 0.0).any()
    assert "ranges" not in simulate(genome[:, :40], task, RobotParameters())[0]
