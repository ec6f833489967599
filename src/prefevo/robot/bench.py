"""Throughput of :func:`~prefevo.robot.evaluate.evaluate` against plain Python loops.

A robot-step is one control step of one robot (``substeps`` physics steps). All
are measured in one run on the same model and genomes, best of ``repeats``:

1. ``engine``: :func:`evaluate` on a population (batched, threaded, vectorised);
2. ``bare loop``: a Python loop calling ``mujoco.mj_step`` per robot with no
   controller. So that it simulates the same motion as the engine (a walking robot
   costs the solver more than a standing one), it replays the motor commands the
   controllers gave, recorded beforehand; writing them is its only work besides
   ``mj_step``. ``bare_idle_loop_steps_per_s`` is the same loop with the motors
   left at 0 (robots standing still), for reference;
3. ``naive loop``: a Python loop per robot with the same sensors and controller;
4. ``ceiling``: ``mujoco.rollout`` replaying open-loop, in C on the engine's number
   of threads, the motor commands the engine gave the same genomes (recorded from
   the engine itself, so that it reproduces exactly the engine's motion: checked).
   It is what stepping the physics alone costs, and ``ratio_vs_ceiling`` (engine /
   ceiling throughput) is the share the engine keeps of it with sensors, controller
   and Python in the loop. Measured at ``small`` robots (one trial's generation), at
   a lockstep batch of ``lockstep`` robots (16 trials' generations in one call; the
   plain ``ceiling_steps_per_s`` and ``ratio_vs_ceiling``), both on every thread,
   and at ``single`` robots on one thread (one lockstep group per worker process).
5. ``rangefinders``: the engine at ``lockstep`` robots in world v2 (as ``prefevo bench``
   runs it: ``sensing_world``), with and without
   six rangefinders over +-90 degrees (RobotParameters.rangefinder_angles_deg; the
   same genomes, the rays' weights 0, so the same walk), side by side in the same rounds:
   ``rangefinder_cost_ratio`` is the time with rays over the time without.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import mujoco
import mujoco.rollout
import numpy as np

from prefevo.robot import sensors
from prefevo.robot.controller import N_MOTORS, random_genomes
from prefevo.robot.evaluate import _recorded_controls, default_threads, evaluate
from prefevo.robot.model import build_model
from prefevo.robot.parameters import DEFAULT_ROBOT, LEG_NAMES, PHOTO_BODIES, RobotParameters
from prefevo.task import Task, paper_task

RAYS_FOR_THE_COST = (18.0, -18.0, 54.0, -54.0, 90.0, -90.0)
"""The rangefinders the benchmark prices: the widest arm of the candidate worlds."""


def _bare_loop(model: mujoco.MjModel, controls: np.ndarray, substeps: int) -> None:
    """``controls``: ``(robots, steps, 4)`` motor targets to replay."""
    for robot_controls in controls:
        data = mujoco.MjData(model)
        for ctrl in robot_controls:
            data.ctrl[:] = ctrl
            for _ in range(substeps):
                mujoco.mj_step(model, data)


def _naive_loop(
    model: mujoco.MjModel,
    genomes: np.ndarray,
    steps: int,
    substeps: int,
    task_target: tuple,
    record: np.ndarray | None = None,
) -> None:
    task = paper_task()
    photo_ids = [model.body(name).id for name in PHOTO_BODIES]
    torso = model.body("torso").id
    touch_adr = [model.sensor(f"{name}_touch").adr[0] for name in LEG_NAMES]
    motor_range = np.radians(DEFAULT_ROBOT.motor_range_deg)
    for robot, genome in enumerate(genomes):
        weights = genome.reshape(N_MOTORS, sensors.N_INPUTS)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        for step in range(steps):
            touch = sensors.touch(data.sensordata[touch_adr])
            photo = sensors.photo(data.xpos[None, photo_ids, :2], task_target, task.light_falloff)
            heading = sensors.compass(data.xmat[torso, [1, 4]][None, :])
            inputs = np.concatenate([touch, photo[0], heading])
            data.ctrl[:] = np.tanh(weights @ inputs) * motor_range
            if record is not None:
                record[robot, step] = data.ctrl
            for _ in range(substeps):
                mujoco.mj_step(model, data)


class _Ceiling:
    """``mujoco.rollout`` replaying the engine's motor commands for ``genomes``.

    The thread pool, the per-thread ``MjData`` and the output arrays are made once,
    outside the timed calls, which then are the C library stepping the physics.
    """

    def __init__(self, task: Task, genomes: np.ndarray, threads: int) -> None:
        self.model = model = build_model(task)
        behaviors, controls = _recorded_controls(genomes, task)
        substeps = DEFAULT_ROBOT.substeps
        # a control step holds its command for `substeps` physics steps
        self.controls = np.ascontiguousarray(np.repeat(controls, substeps, axis=1))
        n, self.nstep = len(genomes), self.controls.shape[1]
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        start = mujoco.MjData(model)
        self.initial_state = np.empty((n, mujoco.mj_stateSize(model, spec)))
        for row in self.initial_state:
            mujoco.mj_getState(model, start, row, spec)
        self.warmstart = np.zeros((n, model.nv))  # as after a reset, for every robot
        self.state = np.zeros((n, self.nstep, self.initial_state.shape[1]))
        self.sensordata = np.zeros((n, self.nstep, model.nsensordata))
        self.pool = mujoco.rollout.Rollout(nthread=threads if threads > 1 else 0)
        self.data = [mujoco.MjData(model) for _ in range(threads)]
        self.models = [model] * n
        self()
        # The engine's torso position at T is the derived xpos of its last physics
        # substep, i.e. qpos after nstep - 1 steps (state: time, qpos, qvel).
        replayed = self.state[:, self.nstep - 2, 1:3] if self.nstep > 1 else None
        if replayed is not None and replayed.tobytes() != behaviors.position_end.tobytes():
            raise AssertionError("the ceiling's rollout does not reproduce the engine's motion")

    def __call__(self) -> None:
        self.pool.rollout(
            self.models,
            self.data,
            self.initial_state,
            self.controls,
            skip_checks=True,
            nstep=self.nstep,
            initial_warmstart=self.warmstart,
            state=self.state,
            sensordata=self.sensordata,
        )

    def close(self) -> None:
        self.pool.close()


def _engine(genomes: np.ndarray, task: Task, threads: int) -> Callable[[], object]:
    return lambda: evaluate(genomes, task, threads=threads)


def _best_times(runs: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Best wall time of each run. Rounds interleave the runs (each once per round),
    so that a slow spell of a shared machine hits all of them alike."""
    best = dict.fromkeys(runs, np.inf)
    for _ in range(repeats):
        for name, run in runs.items():
            start = time.perf_counter()
            run()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def run_benchmark(
    population: int = 30,
    steps: int = 1000,
    repeats: int = 5,
    small: int = 16,
    lockstep: int = 256,
    single: int = 128,
    sensing_world: tuple[Task, RobotParameters] | None = None,
) -> dict:
    """Robot-steps per second of the engine, the bare and naive loops and the ceiling.

    The loops run on ``population`` robots; engine and ceiling also on ``small`` and
    ``lockstep`` robots on every thread and on ``single`` robots on one thread.
    ``sensing_world``: the task and robot the rangefinders are priced in (``prefevo
    bench`` gives world v2's; default the paper's).
    """
    task = paper_task().model_copy(update={"steps": steps})
    model = build_model(task)
    genomes = random_genomes(np.random.default_rng(0), population)
    substeps = DEFAULT_ROBOT.substeps
    robot_steps = population * steps
    controls = np.zeros((population, steps, N_MOTORS))
    _naive_loop(model, genomes, steps, substeps, task.target, record=controls)
    idle_controls = np.zeros_like(controls)
    threads = default_threads()
    sizes = {f"_{small}": (small, threads), f"_{lockstep}": (lockstep, threads)}
    sizes[f"_{single}_1thread"] = (single, 1)
    runs: dict[str, Callable[[], object]] = {
        "engine": lambda: evaluate(genomes, task),
        "bare": lambda: _bare_loop(model, controls, substeps),
        "idle": lambda: _bare_loop(model, idle_controls, substeps),
        "naive": lambda: _naive_loop(model, genomes, steps, substeps, task.target),
    }
    world_task, world_robot = sensing_world or (task, DEFAULT_ROBOT)
    v2_task = world_task.model_copy(update={"steps": steps})
    with_rays = world_robot.model_copy(
        update={"rangefinder_angles_deg": RAYS_FOR_THE_COST, "rangefinder_range": 4.0}
    )
    plain = random_genomes(np.random.default_rng(2), lockstep)
    # the rays' weights 0: the same walk, so that the ratio is the sensing alone
    seeing = np.concatenate(
        [
            plain.reshape(lockstep, N_MOTORS, -1),
            np.zeros((lockstep, N_MOTORS, len(RAYS_FOR_THE_COST))),
        ],
        axis=2,
    ).reshape(lockstep, -1)
    runs["v2"] = lambda: evaluate(plain, v2_task, world_robot, threads=threads)
    runs["v2_rangefinders"] = lambda: evaluate(seeing, v2_task, with_rays, threads=threads)
    ceilings = []
    for suffix, (n, nthread) in sizes.items():
        these = random_genomes(np.random.default_rng(1), n)
        ceiling = _Ceiling(task, these, nthread)
        ceilings.append(ceiling)
        runs["engine" + suffix] = _engine(these, task, nthread)
        runs["ceiling" + suffix] = ceiling
    try:
        times = _best_times(runs, repeats)
    finally:
        for ceiling in ceilings:
            ceiling.close()
    engine, bare, idle, naive = (times[k] for k in ("engine", "bare", "idle", "naive"))
    result = {
        "population": population,
        "steps": steps,
        "substeps": substeps,
        "threads": threads,
        "engine_steps_per_s": robot_steps / engine,
        "bare_loop_steps_per_s": robot_steps / bare,
        "bare_idle_loop_steps_per_s": robot_steps / idle,
        "naive_loop_steps_per_s": robot_steps / naive,
        "ratio_vs_bare": bare / engine,
        "ratio_vs_naive": naive / engine,
    }
    for suffix, (n, _) in sizes.items():
        result["engine_steps_per_s" + suffix] = n * steps / times["engine" + suffix]
        result["ceiling_steps_per_s" + suffix] = n * steps / times["ceiling" + suffix]
        result["ratio_vs_ceiling" + suffix] = times["ceiling" + suffix] / times["engine" + suffix]
    result[f"v2_steps_per_s_{lockstep}"] = lockstep * steps / times["v2"]
    result[f"v2_rangefinders_steps_per_s_{lockstep}"] = lockstep * steps / times["v2_rangefinders"]
    result["rangefinder_cost_ratio"] = times["v2_rangefinders"] / times["v2"]
    result["ceiling_steps_per_s"] = result[f"ceiling_steps_per_s_{lockstep}"]
    result["ratio_vs_ceiling"] = result[f"ratio_vs_ceiling_{lockstep}"]
    return result
