"""What an evaluation measures: eq. 1's fitness, and the distances of eqs. 6 and 7.

Eq. 1 compares every photosensor reading of the walk with s^(r), the readings of the
robot standing over the target (:func:`end_state_photo`). Its sums run in a fixed
order (sensor 1 to 5, then step by step), so a robot's fitness does not depend on
the batch it is computed in or on how the step loop groups its steps.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from prefevo.robot import sensors
from prefevo.robot.model import build_model
from prefevo.robot.parameters import DEFAULT_ROBOT, PHOTO_BODIES, RobotParameters
from prefevo.robot.readout import photo_readings, rotation_xy
from prefevo.task import Task


def distance(points: np.ndarray, to: tuple[float, float]) -> np.ndarray:
    """Euclidean distance of ``(n, 2)`` points to one point, as eq. 6 and 7."""
    dx = points[:, 0] - to[0]
    dy = points[:, 1] - to[1]
    return np.sqrt(dx * dx + dy * dy)


def fitness_from_photo_error(photo_error: np.ndarray, steps: int) -> np.ndarray:
    """Eq. 1: ``f = 1 / (1 + sum_i sum_t |s_i^(t) - s_i^(r)| / 5T)``.

    ``photo_error`` is the double sum over the five photosensors and t = 1..T, and
    ``steps`` is T; a task whose eq. 1 runs over its last ``K`` steps only
    (``Task.fitness_steps``) gives the sum over those and ``K``
    (``Task.fitness_count``).
    """
    return 1.0 / (1.0 + photo_error / (sensors.N_PHOTO * steps))


def photo_deviation(photo: np.ndarray, target_photo: np.ndarray) -> np.ndarray:
    """Eq. 1's inner sum ``sum_i |s_i^(t) - s_i^(r)|``, ``(..., 5) -> (...)``: one step's
    term of the double sum. It runs strictly from sensor 1 to 5 (a cumulative sum),
    so its value does not depend on the array's shape."""
    return np.cumsum(np.abs(photo - target_photo), axis=-1)[..., -1]


def add_photo_error(total: np.ndarray, photo: np.ndarray, target_photo: np.ndarray) -> np.ndarray:
    """Eq. 1's double sum: ``total`` plus ``sum_t sum_i |s_i^(t) - s_i^(r)|`` over a
    window of steps, ``photo`` ``(steps, n, 5)``. Both sums run strictly in order
    (sensor 1 to 5, then step by step), so the total does not depend on the window
    or the batch: it is what adding one step at a time would give."""
    per_step = photo_deviation(photo, target_photo)
    running = np.cumsum(np.concatenate([total[None, :], per_step]), axis=0)
    return running[-1]


def end_state_photo(task: Task, robot: RobotParameters = DEFAULT_ROBOT) -> np.ndarray:
    """s^(r) of eq. 1: the photosensors of the robot standing over the target, ``(5,)``.

    The robot is placed in its rest pose with its torso on the target, facing the
    start heading (the light green robot of the paper's Fig. 1).
    """
    return _end_state_photo(task, robot).copy()


@lru_cache(maxsize=16)
def _end_state_photo(task: Task, robot: RobotParameters) -> np.ndarray:
    # cached: every evaluate call needs it, and an MjData costs a millisecond
    model = build_model(task, robot)
    data = mujoco.MjData(model)
    data.qpos[0] = task.target[0]
    data.qpos[1] = task.target[1]
    mujoco.mj_forward(model, data)
    ids = [model.body(name).id for name in PHOTO_BODIES]
    rotation = rotation_xy(data.xmat[None, model.body("torso").id])
    value = photo_readings(
        data.xpos[None, ids, :2], rotation, task.target, task.light_falloff,
        robot.photo_directional,
    )[0]  # fmt: skip
    value.flags.writeable = False
    return value
