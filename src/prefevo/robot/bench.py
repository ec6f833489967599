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
3. ``naive loop``: a Python loop per robot with the same sensors and controller.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import mujoco
import numpy as np

from prefevo.robot import sensors
from prefevo.robot.controller import N_MOTORS, random_genomes
from prefevo.robot.evaluate import default_threads, evaluate
from prefevo.robot.model import DEFAULT_ROBOT, LEG_NAMES, PHOTO_BODIES, build_model
from prefevo.task import paper_task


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


def run_benchmark(population: int = 30, steps: int = 1000, repeats: int = 5) -> dict:
    """Robot-steps per second of the engine, the bare loop and the naive loop."""
    task = paper_task().model_copy(update={"steps": steps})
    model = build_model(task)
    genomes = random_genomes(np.random.default_rng(0), population)
    substeps = DEFAULT_ROBOT.substeps
    robot_steps = population * steps
    controls = np.zeros((population, steps, N_MOTORS))
    _naive_loop(model, genomes, steps, substeps, task.target, record=controls)
    idle_controls = np.zeros_like(controls)
    times = _best_times(
        {
            "engine": lambda: evaluate(genomes, task),
            "bare": lambda: _bare_loop(model, controls, substeps),
            "idle": lambda: _bare_loop(model, idle_controls, substeps),
            "naive": lambda: _naive_loop(model, genomes, steps, substeps, task.target),
        },
        repeats,
    )
    engine, bare, idle, naive = (times[k] for k in ("engine", "bare", "idle", "naive"))
    return {
        "population": population,
        "steps": steps,
        "substeps": substeps,
        "threads": default_threads(),
        "engine_steps_per_s": robot_steps / engine,
        "bare_loop_steps_per_s": robot_steps / bare,
        "bare_idle_loop_steps_per_s": robot_steps / idle,
        "naive_loop_steps_per_s": robot_steps / naive,
        "ratio_vs_bare": bare / engine,
        "ratio_vs_naive": naive / engine,
    }
