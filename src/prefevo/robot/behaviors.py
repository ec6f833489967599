"""What evaluated controllers did: :class:`Behaviors`, one row a run or a robot.

:func:`prefevo.robot.evaluate.evaluate` makes them; the trial, the users and every
report read them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Behaviors:
    """What ``n`` evaluated controllers did. Every array has ``n`` rows."""

    fitness: np.ndarray
    """Eq. 1, ``(n,)``, in (0, 1]; higher is better."""
    position_half: np.ndarray
    """Torso (x, y) at T/2, ``(n, 2)``."""
    position_end: np.ndarray
    """Torso (x, y) at T, ``(n, 2)``."""
    d_edge: np.ndarray
    """Eq. 6: distance at T/2 to the task's edge point, ``(n,)``."""
    d_end: np.ndarray
    """Eq. 7: distance at T to the target, ``(n,)``."""
    max_y: np.ndarray
    """Highest torso y at any control step, ``(n,)``."""
    sensors_half: np.ndarray
    """Photosensors s1..s5 and compass s6 at T/2, ``(n, 6)``."""
    sensors_end: np.ndarray
    """Photosensors s1..s5 and compass s6 at T, ``(n, 6)``."""
    poses: np.ndarray | None = None
    """Optional replay: ``(n, frames, 5, 7)`` position and quaternion of the torso and
    the four legs, every ``pose_every`` control steps starting at step 0."""
    pose_every: int | None = None

    def __len__(self) -> int:
        return int(self.fitness.shape[0])

    def mean_over(self, runs: int) -> Behaviors:
        """The behaviours of ``len(self) / runs`` robots, each the mean of its ``runs``
        consecutive rows (noise in evaluation: each robot run from several starts).
        Fitness, distances, positions and sensor readings are means over the runs (a
        distance is the mean of the runs' distances, not the distance of their mean
        position); the replay poses are the first run's."""
        n = len(self) // runs

        def mean(values: np.ndarray) -> np.ndarray:
            return np.asarray(values.reshape(n, runs, *values.shape[1:]).mean(axis=1))

        return Behaviors(
            fitness=mean(self.fitness),
            position_half=mean(self.position_half),
            position_end=mean(self.position_end),
            d_edge=mean(self.d_edge),
            d_end=mean(self.d_end),
            max_y=mean(self.max_y),
            sensors_half=mean(self.sensors_half),
            sensors_end=mean(self.sensors_end),
            poses=None if self.poses is None else self.poses[::runs].copy(),
            pose_every=self.pose_every,
        )

    def take(self, index: np.ndarray | list[int] | slice) -> Behaviors:
        """The behaviours of a subset of the robots (rows ``index``)."""
        return Behaviors(
            fitness=self.fitness[index],
            position_half=self.position_half[index],
            position_end=self.position_end[index],
            d_edge=self.d_edge[index],
            d_end=self.d_end[index],
            max_y=self.max_y[index],
            sensors_half=self.sensors_half[index],
            sensors_end=self.sensors_end[index],
            poses=None if self.poses is None else self.poses[index],
            pose_every=self.pose_every,
        )


def concatenate(parts: list[Behaviors]) -> Behaviors:
    """The rows of ``parts`` one after another."""

    def join(name: str) -> np.ndarray:
        return np.concatenate([getattr(part, name) for part in parts])

    return Behaviors(
        fitness=join("fitness"),
        position_half=join("position_half"),
        position_end=join("position_end"),
        d_edge=join("d_edge"),
        d_end=join("d_end"),
        max_y=join("max_y"),
        sensors_half=join("sensors_half"),
        sensors_end=join("sensors_end"),
        poses=None if parts[0].poses is None else join("poses"),
        pose_every=parts[0].pose_every,
    )
