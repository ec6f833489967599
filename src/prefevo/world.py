"""Named worlds: the robot's physical parameters and the task, versioned together.

A world is data, as Gymnasium versions its environments (v4, v5) instead of
changing them in place: a stored trial names its world and carries its parameters,
so that every result keeps reproducing bit for bit after a later world changes
the defaults. ``v1`` is the first calibration; ``v2`` the first world found where
the paper's premise holds at 300 generations (docs/measurements/arena.md:
experiments/worlds/directional-falloff6-end-arena08.toml), on the AVX-512 machine
that registered it; not robustly (docs/robustness.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from prefevo.errors import ConfigError, format_validation_error, read_toml
from prefevo.robot.parameters import RobotParameters
from prefevo.task import Box, Task
from prefevo.vocabulary import DEFAULT_WORLD, WORLD_NAMES

__all__ = [
    "DEFAULT_WORLD",
    "LEGACY_WORLD",
    "WORLDS",
    "WORLD_NAMES",
    "World",
    "load_world",
    "world_from_dict",
    "world_named",
]


class World(BaseModel):
    """A named robot and task."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str
    robot: RobotParameters
    task: Task
    base: str | None = None
    """For a candidate world (not registered): the named world it changes."""
    trial: dict[str, Any] = Field(default_factory=dict)
    """The search setting the world was calibrated with: TrialConfig fields (``search``,
    ``population``, ``combine``, ``stop_after_passes``, ...) that a trial in this world
    takes unless it sets them. Empty: TrialConfig's own defaults, the paper's search."""


WORLDS: dict[str, World] = {
    world.name: world
    for world in (
        World(
            name="v1",
            description="the first calibration: isotropic photosensors, light falloff 2 m",
            robot=RobotParameters(),
            task=Task(),
        ),
        World(
            name="v2",
            description=(
                "v1's robot with directional photosensors, in an arena scaled by 0.8 "
                "(barrier across y = 2.4, light at (0, 4.8)), light falloff 4.8 m, "
                "eq. 1 on the readings at T"
            ),
            robot=RobotParameters(photo_directional=True),
            task=Task(
                obstacles=(Box(center=(0.0, 2.4), half_size=(3.6, 0.1, 0.5)),),
                target=(0.0, 4.8),
                edge_point=(3.6, 2.4),
                cleared_y=2.4,
                light_falloff=4.8,
                fitness_steps=1,
            ),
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


class WorldFile(BaseModel):
    """A candidate world in TOML: a named base world and the parameters it changes."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[\w.-]+$")]
    """The candidate's label (in experiment names and tables)."""
    description: str = ""
    base: str = DEFAULT_WORLD
    robot: dict[str, Any] = Field(default_factory=dict)
    """RobotParameters fields that differ from the base's."""
    task: dict[str, Any] = Field(default_factory=dict)
    """Task fields that differ from the base's."""
    trial: dict[str, Any] = Field(default_factory=dict)
    """TrialConfig fields of the search setting that differ from the base's."""


#: TrialConfig fields a world's search setting cannot hold: a trial's identity and the
#: world itself.
NOT_A_SEARCH_SETTING = ("variant", "user_model", "seed", "world", "robot", "task")


def world_from_dict(raw: object, source: str = "world") -> World:
    """A World from a WorldFile mapping; ConfigError listing every problem."""
    try:
        spec = WorldFile.model_validate(raw)
        base = world_named(spec.base)
        robot = RobotParameters.model_validate({**base.robot.model_dump(), **spec.robot})
        task = Task.model_validate({**base.task.model_dump(), **spec.task})
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, prefix=source)) from None
    except ValueError as error:
        raise ConfigError([f"{source}: {error}"]) from None
    trial = {**base.trial, **spec.trial}
    _check_search_setting(trial, spec.base, f"{source}: trial")
    return World(
        name=spec.name,
        description=spec.description or f"{spec.base} changed",
        robot=robot,
        task=task,
        base=spec.base,
        trial=trial,
    )


def _check_search_setting(trial: dict[str, Any], base: str, source: str) -> None:
    """ConfigError for the keys a world's search setting cannot hold. Its values are
    TrialConfig's to check (prefevo.config builds on the worlds, not they on it): a
    command that loads a candidate for a trial checks them (``cli.argtypes``)."""
    misplaced = sorted(set(trial) & set(NOT_A_SEARCH_SETTING))
    if misplaced:
        raise ConfigError(
            [f"{source}: {key} is not a search setting (a trial sets it)" for key in misplaced]
        )


def load_world(path: str | Path) -> World:
    """A candidate world from a TOML file (see :class:`WorldFile`)."""
    path = Path(path)
    raw = read_toml(path, "world")
    return world_from_dict(raw, source=str(path))
