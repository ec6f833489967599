"""What the browser draws: the scene of a task and a policy's whole evaluation as body poses.

A person judges behaviour, not numbers (section 2.2: the user "indicates which
behaviors they like more"), so a replay carries the poses of the torso and the four
legs through the evaluation and nothing of the scores the search sees.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from typing import Any

import numpy as np

from prefevo.robot import sensors
from prefevo.robot.evaluate import evaluate
from prefevo.robot.model import DEFAULT_ROBOT, LEG_CORNERS, LEG_NAMES, RobotParameters, leg_axis
from prefevo.run.offload import IN_PROCESS, Work
from prefevo.task import PLACEMENT_COLUMN, Task

#: Bodies of a pose row, in ``Behaviors.poses`` order.
BODY_NAMES = ("torso", *LEG_NAMES)


def pose_every(task: Task, at_most: int = 5) -> int:
    """Control steps between two frames: at most ``at_most``, dividing T/2 so that the
    T/2 instant (eq. 6) is a frame. T = 1000 gives 200 frames of 0.1 s."""
    return math.gcd(task.half_step, at_most)


def scene(task: Task, robot: RobotParameters = DEFAULT_ROBOT) -> dict[str, Any]:
    """The static world and the robot's shape, for the 3D view and the map."""
    return {
        **_placed_scene(task),
        "target": list(task.target),
        "start": list(task.start),
        "cleared_y": task.cleared_y,
        "steps": task.steps,
        "half_step": task.half_step,
        "robot": {
            "torso_half": list(robot.torso_half),
            "leg_length": robot.leg_length,
            "leg_radius": robot.leg_radius,
            "foot_radius": robot.foot_radius,
            "legs": [
                {"name": name, "corner": list(corner), "axis": list(leg_axis(corner))}
                for name, corner in zip(LEG_NAMES, LEG_CORNERS, strict=True)
            ],
            "rangefinders": _rays(robot),
            "rangefinder_range": robot.rangefinder_range,
        },
        "bodies": list(BODY_NAMES),
    }


def _rays(robot: RobotParameters) -> list[dict[str, list[float]]]:
    """Each rangefinder in the torso frame: where it leaves the torso's side and its
    unit direction (x right, y forward), for the 3D view to draw."""
    directions, to_side = sensors.rangefinder_geometry(
        robot.rangefinder_angles_deg, (robot.torso_half[0], robot.torso_half[1])
    )
    return [
        {
            "from": [float(d[0] * side), float(d[1] * side), robot.rangefinder_height],
            "direction": [float(d[0]), float(d[1])],
        }
        for d, side in zip(directions, to_side, strict=True)
    ]


def frame_ranges(poses: np.ndarray, task: Task, robot: RobotParameters) -> np.ndarray:
    """The rangefinders' readings at each frame, ``(frames, 5, 7) -> (frames, r)``, from
    the torso's pose (its rotation from the quaternion: what is drawn, not the bits
    the controller read)."""
    torso = poses[:, 0, :]
    w, x, y, z = (torso[:, k] for k in range(3, 7))
    rotation = np.empty((len(torso), 2, 2))  # the upper-left block of the rotation matrix
    rotation[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    rotation[:, 0, 1] = 2.0 * (x * y - w * z)
    rotation[:, 1, 0] = 2.0 * (x * y + w * z)
    rotation[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    directions, to_side = sensors.rangefinder_geometry(
        robot.rangefinder_angles_deg, (robot.torso_half[0], robot.torso_half[1])
    )
    slabs = sensors.obstacle_slabs(
        [(*box.x_range, *box.y_range, 2.0 * box.half_size[2]) for box in task.obstacles]
    )
    return sensors.rangefinders(
        torso[:, :3], rotation, directions, to_side, slabs,
        robot.rangefinder_range, robot.rangefinder_height,
    )  # fmt: skip


def replay(poses: np.ndarray, every: int, task: Task, robot: RobotParameters) -> dict[str, Any]:
    """One policy's replay from its ``(frames, 5, 7)`` poses (x, y, z, qw, qx, qy, qz),
    with the rangefinders' readings at each frame where the robot has them."""
    frames = int(poses.shape[0])
    result: dict[str, Any] = {
        "frames": frames,
        "pose_every": every,
        "frame_seconds": robot.timestep * robot.substeps * every,
        "half_frame": task.half_step // every,
        # 4 decimals: 0.1 mm and 1e-4 of a unit quaternion, far below what is seen
        "poses": np.round(poses.reshape(frames, -1).astype(np.float64), 4).tolist(),
    }
    if robot.n_rangefinders:
        ranges = frame_ranges(poses.astype(np.float64), task, robot)
        result["ranges"] = np.round(ranges, 3).tolist()
    return result


def simulate(
    genomes: np.ndarray,
    task: Task,
    robot: RobotParameters = DEFAULT_ROBOT,
    starts: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """Replays of ``(n, 40)`` genomes (one simulation batch, one thread); ``starts``:
    ``(n, 4)`` hip start angles, one run each from them (a policy shown under fresh
    starts: the run it was judged by), else the task's own start. In a world that
    places its obstacles at each start (``(n, 5)`` starts, or the task's own first
    start's placement), each replay carries the obstacles and the edge point of the
    world its run met, which the page draws in place of the scene's."""
    every = pose_every(task)
    behaviors = evaluate(
        np.atleast_2d(genomes), task, robot, threads=1, pose_every=every, hip_angles=starts
    )
    assert behaviors.poses is not None
    if not task.places_obstacles and (starts is None or starts.shape[1] <= PLACEMENT_COLUMN):
        return [replay(p, every, task, robot) for p in behaviors.poses]
    # the poses of a noisy task's mean are its first start's (Behaviors.mean_over);
    # hip angles alone keep the obstacles where the task puts them
    count = len(behaviors.poses)
    if starts is None:
        shifts = np.full(count, task.start_angles()[0, PLACEMENT_COLUMN])
    elif starts.shape[1] > PLACEMENT_COLUMN:
        shifts = starts[:, PLACEMENT_COLUMN]
    else:
        shifts = np.zeros(count)
    out = []
    for poses, shift in zip(behaviors.poses, shifts, strict=True):
        world = task.placed(float(shift))
        out.append({**replay(poses, every, world, robot), **_placed_scene(world)})
    return out


def _placed_scene(task: Task) -> dict[str, Any]:
    """The parts of :func:`scene` that a placement moves."""
    return {
        "obstacles": [
            {"center": list(box.center), "half_size": list(box.half_size)} for box in task.obstacles
        ],
        "edge_point": list(task.edge_point),
    }


class ReplayCache:
    """Replays by policy key, computed once (a policy is shown in many pairs).

    Simulations are deterministic, so a key's replay never goes stale. ``robot``: the
    trial's (its world's), so that a replay is the walk the search evaluated. The oldest
    entries are dropped beyond ``capacity``. ``work``: where the simulations run
    (:mod:`prefevo.run.offload`).
    """

    def __init__(
        self,
        task: Task,
        robot: RobotParameters = DEFAULT_ROBOT,
        capacity: int = 512,
        work: Work = IN_PROCESS,
    ) -> None:
        self.task = task
        self.robot = robot
        self.capacity = capacity
        self.work = work
        self._items: OrderedDict[int, dict[str, Any]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: int) -> dict[str, Any] | None:
        with self._lock:
            return self._items.get(key)

    def ensure(
        self,
        keys: list[int],
        genomes: list[np.ndarray],
        starts: list[tuple[float, ...] | None] | None = None,
    ) -> list[dict[str, Any]]:
        """The replays of ``keys``, simulating (together) those not cached yet; a policy
        with a start of its own (``starts``, ShownPolicy.start_hips) runs from it."""
        own: list[tuple[float, ...] | None] = (
            list(starts) if starts is not None else [None] * len(keys)
        )
        with self._lock:
            missing = [i for i, k in enumerate(keys) if k not in self._items]
        if missing:
            computed = self._replays([genomes[i] for i in missing], [own[i] for i in missing])
            with self._lock:
                for i, item in zip(missing, computed, strict=True):
                    self._items[keys[i]] = item
                while len(self._items) > self.capacity:
                    self._items.popitem(last=False)
        with self._lock:
            found = [self._items.get(k) for k in keys]
        if any(item is None for item in found):  # evicted meanwhile: a tiny cache
            return self._replays(genomes, own)
        return [item for item in found if item is not None]

    def _replays(
        self, genomes: list[np.ndarray], starts: list[tuple[float, ...] | None]
    ) -> list[dict[str, Any]]:
        """Replays of ``genomes`` in order: those with a start of their own in one batch
        from it, the others in one from the task's (evaluate takes starts for all or none)."""
        out: dict[int, dict[str, Any]] = {}
        for own_start in (False, True):
            rows = [j for j, start in enumerate(starts) if (start is not None) == own_start]
            if rows:
                hips = np.array([starts[j] for j in rows]) if own_start else None
                batch = self.work.run(
                    simulate, np.stack([genomes[j] for j in rows]), self.task, self.robot, hips
                )
                out.update(zip(rows, batch, strict=True))
        return [out[j] for j in range(len(genomes))]
