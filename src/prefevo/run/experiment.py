"""An experiment: a grid of trials with a budget, read from TOML or a preset.

A grid is variants x user-model conditions x replicates, with a budget, a world
(or a task and robot of its own) and per-trial options, read from TOML
(:func:`load_experiment`) or a preset (``paper``, ``demo``). FS does not use a user
model, so it runs once per replicate and its curves serve every condition's
figure, as in the paper's Fig. 3. Each trial's seed derives from the experiment's
seed and the trial's place in the grid (:func:`trial_seed`), so a trial is the same
whatever else the grid holds. :mod:`prefevo.run.driver` runs a grid into a results
store; :mod:`prefevo.run.workers` is what runs on its workers.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from prefevo.config import TrialConfig, trial_config
from prefevo.errors import ConfigError, format_validation_error, read_toml
from prefevo.robot.parameters import RobotParameters
from prefevo.task import Task, load_task
from prefevo.vocabulary import CONDITIONS, PAPER_CONDITIONS, VARIANTS, Condition, VariantName
from prefevo.world import DEFAULT_WORLD, LEGACY_WORLD, world_named

PRESETS = ("paper", "demo")
_PER_TRIAL_FORBIDDEN = {
    "variant",
    "user_model",
    "seed",
    "generations",
    "cpu_seconds",
    "world",
    "robot",
    "task",
}


class ExperimentConfig(BaseModel):
    """A grid of trials. Unknown fields are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[\w.-]+$")]
    """The experiment's name in the results database."""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    """Every trial's seed derives from this and the trial's place in the grid."""
    variants: tuple[VariantName, ...] = VARIANTS
    user_models: tuple[Condition, ...] = PAPER_CONDITIONS
    """User-model conditions of ppl and fs-ppl; add "oracle" for the upper bound."""
    trials: Annotated[int, Field(ge=1, le=100_000)] = 20
    """Replicates per variant and condition (paper: 100)."""
    generations: Annotated[int, Field(ge=1, le=1_000_000)] = 300
    cpu_seconds: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None
    """Optional per-trial CPU budget (the paper's: 9 hours)."""
    chunk: Annotated[int, Field(ge=1, le=100_000)] = 25
    """Generations a worker runs before the driver checkpoints the trial."""
    world: str = DEFAULT_WORLD
    """The named world (prefevo.world) of every trial."""
    robot: RobotParameters | None = None
    """The robot's parameters, if not the world's."""
    task: Task | None = None
    """The task, if not the world's."""
    trial: dict[str, Any] = Field(default_factory=dict)
    """Further TrialConfig options for every trial (population, latency, combine, ...)."""

    @model_validator(mode="after")
    def _check(self) -> ExperimentConfig:
        if not self.variants:
            raise ValueError("variants must not be empty")
        if len(set(self.variants)) != len(self.variants):
            raise ValueError("variants must not repeat")
        if not self.user_models and set(self.variants) != {"fs"}:
            raise ValueError("user_models must not be empty when ppl or fs-ppl runs")
        if len(set(self.user_models)) != len(self.user_models):
            raise ValueError("user_models must not repeat")
        clash = _PER_TRIAL_FORBIDDEN & set(self.trial)
        if clash:
            raise ValueError(f"trial options {sorted(clash)} are set by the grid, not [trial]")
        world_named(self.world)
        return self

    @property
    def world_robot(self) -> RobotParameters:
        """The robot every trial simulates."""
        return self.robot or world_named(self.world).robot

    @property
    def world_task(self) -> Task:
        """The task every trial is scored on."""
        return self.task or world_named(self.world).task

    def identity(self) -> dict[str, Any]:
        """What makes the experiment's results: every field but the replicate count (a
        trial's seed depends only on its place, so a later run may add replicates)."""
        raw = self.model_dump(mode="json", exclude={"trials"})
        raw["robot"] = self.world_robot.model_dump(mode="json")
        raw["task"] = self.world_task.model_dump(mode="json")
        return raw

    def legacy_identity(self) -> dict[str, Any] | None:
        """The identity an experiment stored before worlds existed would have, if this
        is one (world v1, its robot): then its task was the only world it named."""
        if self.world != LEGACY_WORLD or self.world_robot != world_named(LEGACY_WORLD).robot:
            return None
        raw = self.identity()
        del raw["world"], raw["robot"]
        return raw


@dataclass(frozen=True)
class GridTrial:
    grid_index: int
    variant: str
    user_model: str | None
    replicate: int
    config: TrialConfig


def trial_seed(experiment_seed: int, variant: str, user_model: str | None, replicate: int) -> int:
    """The seed of the trial at this place in the grid (independent of the grid's size)."""
    place = (
        VARIANTS.index(variant),
        0 if user_model is None else 1 + CONDITIONS.index(user_model),
        replicate,
    )
    sequence = np.random.SeedSequence(experiment_seed, spawn_key=place)
    return int(sequence.generate_state(1, np.uint64)[0] >> np.uint64(1))


def grid_cells(config: ExperimentConfig) -> list[tuple[str, str | None]]:
    """The experiment's cells, (variant, user model), in grid order; FS has one cell,
    with no user model."""
    cells: list[tuple[str, str | None]] = []
    for name in config.variants:
        if name == "fs":
            cells.append((name, None))
        else:
            cells.extend((name, condition) for condition in config.user_models)
    return cells


def grid(config: ExperimentConfig) -> list[GridTrial]:
    """Every trial of the experiment, in a fixed order."""
    cells = grid_cells(config)
    out: list[GridTrial] = []
    for replicate in range(config.trials):  # replicates outermost: partial grids are balanced
        for name, condition in cells:
            raw = dict(config.trial)
            raw.update(
                variant=name,
                user_model=condition or "mlp",
                seed=trial_seed(config.seed, name, condition, replicate),
                generations=config.generations,
                cpu_seconds=config.cpu_seconds,
                checkpoint_every=config.chunk,
                world=config.world,
                robot=config.world_robot.model_dump(),
                task=config.world_task.model_dump(),
            )
            out.append(
                GridTrial(len(out), name, condition, replicate, trial_config(raw, f"{name} trial"))
            )
    return out


def experiment_from_dict(raw: Any, source: str = "experiment") -> ExperimentConfig:
    try:
        config = ExperimentConfig.model_validate(raw)
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, prefix=source)) from None
    # the per-trial options must be valid TrialConfig fields, for every cell's variant
    # and user model (an option may hold for some models only: uncertain-best)
    for variant, condition in sorted(set(grid_cells(config)), key=str):
        cell = variant if condition is None else f"{variant}, {condition}"
        try:
            trial_config(
                {
                    **config.trial,
                    "variant": variant,
                    "user_model": condition or "mlp",
                    # in the experiment's world: a setting may have to fit its task
                    "world": config.world,
                    "robot": config.world_robot.model_dump(),
                    "task": config.world_task.model_dump(),
                },
                source=f"{source}: [trial] ({cell})",
            )
        except ConfigError as error:
            raise ConfigError(error.problems) from None
    return config


def load_experiment(path: str | Path) -> ExperimentConfig:
    path = Path(path)
    raw = read_toml(path, "experiment")
    if isinstance(raw.get("task"), str):  # task = "stairs.toml", relative to the file
        raw["task"] = load_task(path.parent / raw["task"]).model_dump()
    return experiment_from_dict(raw, source=str(path))


def preset(name: str) -> ExperimentConfig:
    if name not in PRESETS:
        raise ConfigError([f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}"])
    text = resources.files("prefevo.presets").joinpath(f"{name}.toml").read_text()
    return experiment_from_dict(tomllib.loads(text), source=f"preset {name}")


def override(config: ExperimentConfig, **changes: Any) -> ExperimentConfig:
    """The config with some fields replaced (None leaves a field), validated again."""
    raw = config.model_dump()
    raw.update({k: v for k, v in changes.items() if v is not None})
    return experiment_from_dict(raw, source="experiment options")
