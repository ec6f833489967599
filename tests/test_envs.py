"""The Gymnasium environments: API, bit-identity with prefevo's evaluation, seeding."""

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.wrappers.vector import RecordEpisodeStatistics  # noqa: E402

from prefevo.cli import main  # noqa: E402
from prefevo.envs import ENV_ID, BarrierQuadrupedEnv, BarrierQuadrupedVectorEnv  # noqa: E402
from prefevo.robot.controller import motor_outputs  # noqa: E402
from prefevo.robot.evaluate import evaluate  # noqa: E402
from prefevo.robot.reference import barrier_genome, reference_genome  # noqa: E402
from prefevo.task import paper_task  # noqa: E402
from prefevo.world import world_from_dict  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"


def controller(genome):
    """The evolved controllers' policy: tanh(W x) of the 10 inputs."""
    weights = np.asarray(genome).reshape(1, 4, 10)
    return lambda observation: motor_outputs(weights, observation[None, :])[0]


def run_episode(env, policy, seed=None):
    """Observations (T+1, 10), rewards (T,), torso positions (T+1, 3), last info."""
    observation, info = env.reset(seed=seed)
    observations, positions, rewards = [observation], [info["torso_position"]], []
    truncated = False
    while not truncated:
        observation, reward, terminated, truncated, info = env.step(policy(observation))
        assert not terminated
        observations.append(observation)
        positions.append(info["torso_position"])
        rewards.append(reward)
    return np.array(observations), np.array(rewards), np.array(positions), info


def test_check_env_passes():
    env = gymnasium.make(ENV_ID)
    assert isinstance(env.unwrapped, BarrierQuadrupedEnv)
    check_env(env.unwrapped, skip_render_check=True)  # rendering: test_render_rgb_array
    noisy = gymnasium.make(ENV_ID, reset_noise_deg=5.0)
    check_env(noisy.unwrapped, skip_render_check=True)
    vector = gymnasium.make_vec(ENV_ID, num_envs=3)
    assert isinstance(vector.unwrapped, BarrierQuadrupedVectorEnv)  # mujoco.batch, not Sync
    assert vector.observation_space.shape == (3, 10) and vector.action_space.shape == (3, 4)


def test_reference_controller_reproduces_simulate_reference(capsys):
    assert main(["simulate", "--reference", "--json"]) == 0
    simulated = json.loads(capsys.readouterr().out)
    task = paper_task()
    behavior = evaluate(reference_genome(), task, pose_every=1)
    env = gymnasium.make(ENV_ID, world="v1")
    observations, rewards, positions, info = run_episode(env, controller(reference_genome()))

    assert len(rewards) == task.steps == simulated["steps"]
    # the trajectory, bit for bit: the torso at every control step, t = 0 to T
    assert np.array_equal(positions, behavior.poses[0, :, 0, :3])
    assert info["fitness"] == simulated["fitness"] == behavior.fitness[0]
    assert info["d_edge"] == simulated["d_edge"] and info["d_end"] == simulated["d_end"]
    assert (positions[task.half_step, 0], positions[task.half_step, 1]) == (
        simulated["x_half"],
        simulated["y_half"],
    )
    assert (positions[-1, 0], positions[-1, 1]) == (simulated["x_end"], simulated["y_end"])
    # the observations are the controller's inputs: photosensors and compass at T/2, T
    assert np.array_equal(observations[task.half_step, 4:], behavior.sensors_half[0])
    assert np.array_equal(observations[-1, 4:], behavior.sensors_end[0])


def test_return_is_eq_1_affine_and_ranks_like_fitness():
    env = gymnasium.make(ENV_ID)
    returns, fitness = [], []
    for genome in (reference_genome(), barrier_genome()):
        _, rewards, _, info = run_episode(env, controller(genome))
        assert (rewards < 0).all()  # a photosensor error is never zero while walking
        returns.append(float(np.sum(rewards)))
        fitness.append(info["fitness"])
    expected = evaluate(np.stack([reference_genome(), barrier_genome()]), paper_task()).fitness
    assert fitness == list(expected)
    # f = 1 / (1 + E / 5T) and R = -E / 5T: f = 1 / (1 - R), up to the sums' rounding
    np.testing.assert_allclose(1.0 / (1.0 - np.array(returns)), fitness, rtol=1e-12)
    assert np.argsort(returns).tolist() == np.argsort(fitness).tolist()
    assert fitness[0] != fitness[1]


@pytest.mark.bit_exact
def test_vector_env_is_bit_identical_per_environment():
    n, seed, noise = 3, 7, 4.0
    task = paper_task().model_copy(update={"steps": 60})
    world = world_from_dict({"name": "short", "task": {"steps": task.steps}})
    actions = np.random.default_rng(0).uniform(-1.2, 1.2, size=(task.steps + 1, n, 4))
    vector = BarrierQuadrupedVectorEnv(n, world=world, reset_noise_deg=noise, threads=2)
    observations, infos = vector.reset(seed=seed)
    start = vector.episodes.qpos.copy()  # the hips, turned by the reset noise
    steps = [(observations, None, None, infos)]
    for k in range(task.steps + 1):  # T steps, then the autoreset step
        observations, rewards, terminated, truncated, infos = vector.step(actions[k])
        assert not terminated.any()
        steps.append((observations, rewards, truncated, infos))
    assert steps[task.steps][2].all() and not steps[task.steps - 1][2].any()
    assert (steps[-1][1] == 0).all() and not steps[-1][2].any()  # the autoreset step

    for i in range(n):  # each sub-environment is the single one seeded with seed + i
        single = BarrierQuadrupedEnv(world=world, reset_noise_deg=noise)
        observation, info = single.reset(seed=seed + i)
        assert np.array_equal(single.episodes.qpos[0], start[i])
        assert np.array_equal(observation, steps[0][0][i])
        for k in range(task.steps):
            observation, reward, _, truncated, info = single.step(actions[k, i])
            vector_obs, vector_rewards, vector_truncated, vector_infos = steps[k + 1]
            assert np.array_equal(observation, vector_obs[i])
            assert reward == vector_rewards[i] and truncated == vector_truncated[i]
            for key, value in info.items():
                assert vector_infos[f"_{key}"][i]
                assert np.array_equal(value, vector_infos[key][i]), key
        assert info["fitness"] == steps[task.steps][3]["fitness"][i]
        observation, _ = single.reset()  # the second episode: the autoreset's
        assert np.array_equal(observation, steps[-1][0][i])
    # the seeds differ per sub-environment, and so do the hips they turn
    assert len({tuple(row) for row in start[:, 7:]}) == n
    assert np.abs(start[:, 7:]).max() <= np.radians(noise)


def test_vector_env_matches_evaluate_and_gymnasium_wrappers():
    task = paper_task()
    genomes = np.stack([reference_genome(), barrier_genome()])
    behavior = evaluate(genomes, task)
    weights = genomes.reshape(2, 4, 10)
    vector = RecordEpisodeStatistics(gymnasium.make_vec(ENV_ID, num_envs=2))
    observations, _ = vector.reset(seed=0)
    total = np.zeros(2)
    for _ in range(task.steps):
        observations, rewards, _, truncated, infos = vector.step(
            motor_outputs(weights, observations)
        )
        total += rewards
    assert truncated.all()
    assert np.array_equal(infos["fitness"], behavior.fitness)
    assert np.array_equal(infos["d_edge"], behavior.d_edge)
    assert np.array_equal(infos["d_end"], behavior.d_end)
    assert np.array_equal(infos["episode"]["r"], total)  # Gymnasium's own bookkeeping
    assert (infos["episode"]["l"] == task.steps).all()


def test_seeding_follows_gymnasium():
    env = BarrierQuadrupedEnv(reset_noise_deg=6.0)

    def hips(seed=None):  # the hip angles a reset starts from (the observation cannot
        env.reset(seed=seed)  # tell: the photosensors sit at the hips, touch reads 0)
        return env.episodes.qpos[0, 7:].copy()

    first, again, other, unseeded = hips(3), hips(3), hips(4), hips()
    assert np.array_equal(first, again)
    assert not np.array_equal(first, other) and not np.array_equal(other, unseeded)
    assert np.abs(np.concatenate([first, other, unseeded])).max() <= np.radians(6.0)
    assert np.array_equal(hips(4), other) and np.array_equal(hips(), unseeded)  # goes on
    policy = controller(reference_genome())
    a = run_episode(env, policy, seed=11)
    b = run_episode(env, policy, seed=11)
    c = run_episode(env, policy, seed=12)
    assert all(np.array_equal(x, y) for x, y in zip(a[:3], b[:3], strict=True))
    assert a[3]["fitness"] == b[3]["fitness"] != c[3]["fitness"]

    paper = BarrierQuadrupedEnv()  # no noise: the paper's fixed start whatever the seed
    for seed in (1, 2, None):
        paper.reset(seed=seed)
        assert (paper.episodes.qpos[0, 7:] == 0).all()


def test_world_keyword_sets_the_episode():
    world = world_from_dict({"name": "short", "task": {"steps": 40, "light_falloff": 3.0}})
    env = gymnasium.make(ENV_ID, world=world)
    _, rewards, positions, info = run_episode(env, controller(reference_genome()))
    behavior = evaluate(reference_genome(), world.task, world.robot, pose_every=1)
    assert len(rewards) == 40 and info["step"] == 40
    assert info["fitness"] == behavior.fitness[0] and info["d_end"] == behavior.d_end[0]
    assert np.array_equal(positions, behavior.poses[0, :, 0, :3])
    with pytest.raises(ValueError, match="unknown world 'v0'"):
        BarrierQuadrupedEnv(world="v0")


def test_each_episode_meets_its_own_barrier_in_a_placing_world():
    world = world_from_dict(
        {
            "name": "placing",
            "task": {
                "steps": 40,
                "evaluation_starts": 2,
                "start_noise_deg": 2.0,
                "placement_x_m": 1.5,
            },
        }
    )
    env = BarrierQuadrupedEnv(world=world, reset_noise_deg=0.5)
    policy = controller(reference_genome())
    a = run_episode(env, policy, seed=5)
    shift = a[3]["obstacle_shift"]
    assert 0 < abs(shift) <= 1.5 and env.episodes.task.obstacles[0].center[0] == shift
    b = run_episode(env, policy, seed=5)
    assert b[3]["obstacle_shift"] == shift and np.array_equal(a[2], b[2])
    assert run_episode(env, policy, seed=6)[3]["obstacle_shift"] != shift
    env.reset(seed=5)  # the episode's start: its hip angles as reset set them, its shift
    start = np.append(env.episodes.qpos[0, 7:], shift)[None, :]
    behavior = evaluate(reference_genome(), world.task, world.robot, hip_angles=start)
    assert a[3]["d_end"] == behavior.d_end[0] and a[3]["fitness"] == behavior.fitness[0]
    assert a[3]["d_edge"] == behavior.d_edge[0]  # to the placed edge
    with pytest.raises(ValueError, match="places its obstacles anew at each start"):
        BarrierQuadrupedVectorEnv(num_envs=2, world=world)


def test_bad_calls_are_clear_errors():
    env = BarrierQuadrupedEnv(world=world_from_dict({"name": "w", "task": {"steps": 2}}))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step([0.0, np.nan, 0.0, 0.0])
    _, _, _, truncated, info = env.step(np.ones(4))
    assert not truncated and "d_edge" in info and "fitness" not in info  # T/2 = 1
    _, _, _, truncated, info = env.step(np.full(4, 5.0))  # clipped to 1, like the motors
    assert truncated and "fitness" in info and "d_end" in info
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(4))
    with pytest.raises(ValueError, match="render_mode"):
        BarrierQuadrupedEnv(render_mode="human")
    with pytest.raises(ValueError, match="reset_noise_deg"):
        BarrierQuadrupedEnv(reset_noise_deg=-1)
    with pytest.raises(ValueError, match="num_envs"):
        BarrierQuadrupedVectorEnv(0)
    vector = BarrierQuadrupedVectorEnv(2)
    with pytest.raises(ValueError, match="seed"):
        vector.reset(seed=[1, 2, 3])
    vector.reset(seed=[5, 6])
    with pytest.raises(ValueError, match=r"shape \(2, 4\)"):
        vector.step(np.zeros(4))


def _python(code, **env):
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        check=False,
        timeout=120,
    )


def test_gymnasium_is_optional_and_registration_works_by_module_name():
    done = _python(
        """
        import sys
        import prefevo, prefevo.cli, prefevo.robot.evaluate, prefevo.robot.episodes
        prefevo.cli.build_parser()
        assert "gymnasium" not in sys.modules, "importing prefevo imported gymnasium"
        import gymnasium
        env = gymnasium.make("prefevo.envs:prefevo/BarrierQuadruped-v0")  # Gymnasium imports
        print(type(env.unwrapped).__name__)
        """
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "BarrierQuadrupedEnv"
    missing = _python(
        """
        import sys
        sys.modules["gymnasium"] = None  # as if not installed
        import prefevo.cli
        prefevo.cli.build_parser()
        import prefevo.envs
        """
    )
    assert missing.returncode == 1
    last = missing.stderr.strip().splitlines()[-1]
    assert "pip install 'prefevo[gym]'" in last and "ModuleNotFoundError" in last


def test_render_rgb_array():
    from prefevo.analysis.explain.show import available_gl_backend

    backend = available_gl_backend()
    if backend is None:
        pytest.skip("no OpenGL backend for MuJoCo's offscreen renderer (libegl1 or libosmesa6)")
    done = _python(
        """
        import gymnasium, numpy as np
        import prefevo.envs
        from gymnasium.utils.env_checker import check_env
        env = gymnasium.make(prefevo.envs.ENV_ID, render_mode="rgb_array", width=64, height=48)
        check_env(env.unwrapped)  # with its render checks
        env.reset()
        start = env.render()
        for _ in range(100):
            env.step(np.array([1.0, -1.0, 1.0, -1.0]))
        moved = env.render()
        assert start.shape == (48, 64, 3) and start.dtype == np.uint8, start.shape
        assert start.std() > 5 and np.abs(moved.astype(int) - start).sum() > 0
        vector = gymnasium.make_vec(prefevo.envs.ENV_ID, num_envs=2, render_mode="rgb_array",
                                    width=32, height=32)
        vector.reset(seed=0)
        frames = vector.render()
        assert len(frames) == 2 and np.array_equal(frames[0], frames[1])
        env.close(); vector.close()
        print("ok")
        """,
        MUJOCO_GL=backend,
        PYOPENGL_PLATFORM=backend,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


@pytest.mark.engine_bound
def test_docs_example_runs_as_written():
    text = (DOCS / "gym.md").read_text()
    example = re.search(r"<!-- example -->\s*```python\n(.*?)```", text, re.S)
    assert example is not None, "docs/gym.md lost its runnable example"
    done = _python(example.group(1))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("reference") and "fitness 0.5872" in lines[0]
    assert "prefers reference" in done.stdout
    # from the held-out starts the walk is chaos: its digits are the engine's (4.78 m, 2 of
    # 20 on the fixtures' own; 4.75 m, 2 of 20 at numpy SIMD X86_V3), the finding is not
    held_out = re.search(
        r"reference from 20 held-out starts: mean dEnd (\d+\.\d\d), at the light from (\d+) of 20",
        done.stdout,
    )
    assert held_out is not None, done.stdout
    assert float(held_out.group(1)) > 3.0 and int(held_out.group(2)) <= 5  # not robust
    assert re.search(r"8 robots, one mujoco.batch call a step", done.stdout)
