"""Named worlds: the robot's physical parameters and the task, versioned together.

A world is data, as Gymnasium versions its environments (v4, v5) instead of
changing them in place: a stored trial names its world and carries its parameters,
so that every result keeps reproducing bit for bit after a later world changes
the defaults. ``v1`` is the first calibration (docs/calibration.md).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from prefevo.robot.model import RobotParameters
from prefevo.task import Task
from prefevo.vocabulary import DEFAULT_WORLD, WORLD_NAMES

__all__ = ["DEFAULT_WORLD", "LEGACY_WORLD", "WORLDS", "WORLD_NAMES", "World", "world_named"]


class World(BaseModel):
    """A named robot and task."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str
    robot: RobotParameters
    task: Task


WORLDS: dict[str, World] = {
    world.name: world
    for world in (
        World(
            name="v1",
            description="the first calibration: isotropic photosensors, light falloff 2 m",
            robot=RobotParameters(),
            task=Task(),
        ),
    )
}
"""Every world, by name. A world, once results are stored on it, never changes."""

LEGACY_WORLD = "v1"
"""The world of every configuration stored before worlds had names."""


def world_named(name: str) -> World:
    """The world called ``name``; ValueError naming the choices otherwise."""
    try:
        return WORLDS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown world {name!r}; choose one of {', '.join(WORLD_NAMES)}"
        ) from None
