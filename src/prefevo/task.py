"""The robot's world: obstacles, the light to reach, the start pose, scoring points.

A :class:`Task` is plain, validated data. The paper's task (section 2, Fig. 1) is
:func:`paper_task`; any other layout (stairs, a maze of boxes) is a TOML file
loaded with :func:`load_task`, so a new environment needs no code.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)

from prefevo.errors import ConfigError, format_validation_error, read_toml

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Point2 = tuple[FiniteFloat, FiniteFloat]

FRESH_STARTS_KEY = 5
"""The spawn key of a trial's fresh starts under its seed (prefevo.run.trial spawns
keys 0 - 4 for its search, user, queries, model and committee)."""

HIP_COLUMNS = 4
"""A start's hip angles: the first four columns of a start row."""
PLACEMENT_COLUMN = 4
"""In a start row of five columns, the run's obstacle shift along x (Task.placement_x_m)."""
PLACEMENT_STREAM = 1
"""The last spawn key of the stream a start's placements are drawn from, beside the
stream of its hip angles (so that a world that places its obstacles draws the same
hip angles as the same world without)."""


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Box(_Frozen):
    """An axis-aligned static box resting on the floor (a barrier, a step, a wall)."""

    center: Point2
    """(x, y) of the box's centre on the floor."""
    half_size: tuple[PositiveFloat, PositiveFloat, PositiveFloat]
    """Half extents (x, y, z); the box spans z in [0, 2 * half_size[2]]."""

    @property
    def x_range(self) -> tuple[float, float]:
        return (self.center[0] - self.half_size[0], self.center[0] + self.half_size[0])

    @property
    def y_range(self) -> tuple[float, float]:
        return (self.center[1] - self.half_size[1], self.center[1] + self.half_size[1])


ARENA_MARGIN = 3.0
"""Metres the arena reaches beyond the start, the light and the obstacles (Task.arena)."""


class Task(_Frozen):
    """Geometry and scoring of one evaluation. Lengths are in robot units (metres)."""

    obstacles: tuple[Box, ...] = (Box(center=(0.0, 3.0), half_size=(4.5, 0.1, 0.5)),)
    """Static boxes. The paper's barrier spans x in [-4.5, 4.5] across y = 3."""
    target: Point2 = (0.0, 6.0)
    """The light source and the end position of eq. 7 (paper: (0, 6))."""
    start: Point2 = (0.0, 0.0)
    """Where the robot's torso starts (paper: the origin)."""
    start_heading_deg: FiniteFloat = 0.0
    """Start heading, counter-clockwise from +y (0 faces +y, as in the paper)."""
    edge_point: Point2 = (4.5, 3.0)
    """The waypoint of eq. 6 the surrogate users reward at T/2 (the barrier's right edge)."""
    cleared_y: FiniteFloat = 3.0
    """FS-PPL's surrogate user stops answering once any robot's y exceeds this (section 2.3)."""
    steps: Annotated[int, Field(ge=2, le=1_000_000)] = 1000
    """T, the number of control steps of an evaluation (paper: 1000). Must be even."""
    light_falloff: PositiveFloat = 2.0
    """Distance at which a photosensor reads 0.5 (see ``prefevo.robot.sensors.photo``)."""
    fitness_steps: Annotated[int, Field(ge=1)] | None = None
    """Eq. 1 over the last K control steps only, t = T-K+1..T, divided by 5K; None sums
    all T, as eq. 1 is written. K = 1 is eq. 1's form on the readings at T: how much the
    robot's end state looks like the end-state robot's (a departure from the paper,
    for worlds where eq. 1 over the whole walk prefers being near the light early to
    ending at it; docs/measurements/quality.md)."""

    evaluation_starts: Annotated[int, Field(ge=1, le=64)] = 1
    """Noise in evaluation: each evaluation is the mean of this many runs, each from the
    rest pose with the hips turned by the angles :func:`start_angles` gives (fixed for
    the task, the same for every genome: every re-simulation of a stored robot gives
    its stored behaviour). 1 with ``start_noise_deg = 0`` is the paper's single run
    from the rest pose. A departure from the paper, after Jakobi's envelope of noise,
    so that what evolves does not depend on the last bits of one start."""
    start_noise_deg: Annotated[float, Field(ge=0, le=45, allow_inf_nan=False)] = 0.0
    """The hips' start angles of those runs, uniform in +/- this many degrees."""
    start_noise_seed: Annotated[int, Field(ge=0)] = 0
    """The seed of those angles (a property of the world, not of a trial)."""
    fresh_starts: bool = False
    """Selection that sees new starts: instead of the task's fixed starts, each trial
    draws ``evaluation_starts`` new start angles (uniform in +/- ``start_noise_deg``)
    from its own seed at every ``fresh_every``-th generation, and every member alive
    then runs from them; newcomers between run from the current ones. A member's
    quality is an estimate over its runs (``fresh_estimate``); the user is shown its
    latest evaluation's first run (prefevo.run.trial). After Milano, Carvalho and Nolfi
    (2018), "Moderate environmental variation across generations"."""
    fresh_every: Annotated[int, Field(ge=1)] = 1
    """Generations between two draws of fresh starts (1: every generation)."""
    fresh_estimate: Literal["generation", "lifetime"] = "generation"
    """A member's behaviour as quality sees it: the mean of its latest evaluation's runs
    (``generation``), or of every run it has had since it entered (``lifetime``)."""
    fresh_score: Literal["shown", "estimate"] = "shown"
    """What the user model scores a member by, for its quality: the run the user is
    shown (``shown``, its latest evaluation's first run), or the estimate quality sees
    of its behaviour (``estimate``, the mean of its runs, as fitness is), so that the
    model's score averages the starts as fitness does. The user is shown the first run
    either way, and the model learns from it."""

    placement_x_m: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] = 0.0
    """Each run places the obstacles anew: every obstacle, and eq. 6's edge point with
    them, moved along x by a shift uniform in +/- this many metres, drawn with the run's
    start (the task's starts, a trial's fresh starts, the held-out starts), so that a
    walk must find the barrier where it is, not where it was (0: the obstacles where the
    task puts them, as the paper). A start is then a row of five: the four hip angles
    and the shift (:data:`PLACEMENT_COLUMN`). Beyond the paper: a world in which a detour
    timed from the start cannot serve every start (docs/measurements/sensing.md,
    "A barrier placed anew at each start")."""

    @field_validator("steps")
    @classmethod
    def _even_steps(cls, value: int) -> int:
        if value % 2:
            raise ValueError(f"must be even so that T/2 is a control step, got {value}")
        return value

    @model_validator(mode="after")
    def _fitness_within_the_walk(self) -> Task:
        if self.fitness_steps is not None and self.fitness_steps > self.steps:
            raise ValueError(
                f"fitness_steps must be at most steps ({self.steps}), got {self.fitness_steps}"
            )
        return self

    @model_validator(mode="after")
    def _noise_for_several_starts(self) -> Task:
        if self.evaluation_starts > 1 and self.start_noise_deg == 0:
            raise ValueError(
                f"evaluation_starts = {self.evaluation_starts} needs start_noise_deg > 0 "
                "(runs from the same start are the same run)"
            )
        return self

    @model_validator(mode="after")
    def _noise_for_fresh_starts(self) -> Task:
        if self.fresh_starts and self.start_noise_deg == 0:
            raise ValueError("fresh_starts needs start_noise_deg > 0 (new starts must differ)")
        return self

    @model_validator(mode="after")
    def _noise_for_placements(self) -> Task:
        if self.placement_x_m > 0 and self.start_noise_deg == 0:
            raise ValueError(
                "placement_x_m needs start_noise_deg > 0 (placements are drawn with the starts)"
            )
        if self.placement_x_m > 0 and not self.obstacles:
            raise ValueError("placement_x_m needs an obstacle to place")
        return self

    @model_serializer(mode="wrap")
    def _leave_out_the_paper_default(self, handler: SerializerFunctionWrapHandler) -> Any:
        # Every task stored before fitness_steps (and the evaluation noise) existed
        # summed all T from one start: leaving the defaults out keeps their stored form
        # (and experiments' identities) as it was.
        data = handler(self)
        if isinstance(data, dict):
            if data.get("fitness_steps", 0) is None:
                del data["fitness_steps"]
            if not self.noisy:
                for key in ("evaluation_starts", "start_noise_deg", "start_noise_seed"):
                    data.pop(key, None)
            if not self.fresh_starts:
                for key in ("fresh_starts", "fresh_every", "fresh_estimate", "fresh_score"):
                    data.pop(key, None)
            if data.get("fresh_score") == "shown":
                del data["fresh_score"]  # the stored form of fresh-start tasks before it
            if data.get("placement_x_m") == 0.0:
                del data["placement_x_m"]  # the stored form of every task before it
        return data

    @property
    def noisy(self) -> bool:
        """Whether an evaluation runs from perturbed starts (noise in evaluation)."""
        return self.start_noise_deg > 0

    def fresh_start_angles(self, trial_seed: int, epoch: int) -> np.ndarray:
        """A trial's fresh starts of one epoch (generations ``epoch * fresh_every`` on),
        ``(evaluation_starts, 4)`` hip angles in radians, uniform in +/-
        ``start_noise_deg``: drawn from the trial's seed (a stream of its own, spawn key
        5, beside the five the trial's parts use) and the epoch, so that a resumed trial
        draws the same ones."""
        bound = math.radians(self.start_noise_deg)
        key = (FRESH_STARTS_KEY, epoch)
        sequence = np.random.SeedSequence(trial_seed, spawn_key=key)
        hips = np.random.default_rng(sequence).uniform(
            -bound, bound, size=(self.evaluation_starts, HIP_COLUMNS)
        )
        placements = np.random.SeedSequence(trial_seed, spawn_key=(*key, PLACEMENT_STREAM))
        return self.with_placements(hips, placements)

    def start_angles(self) -> np.ndarray:
        """The hips' start angles of each evaluation's runs, ``(evaluation_starts, 4)``
        radians, uniform in +/- ``start_noise_deg`` (all zero for a noiseless task);
        five columns in a task that places its obstacles (:meth:`with_placements`)."""
        if not self.noisy:
            return np.zeros((1, HIP_COLUMNS))
        bound = math.radians(self.start_noise_deg)
        rng = np.random.default_rng(np.random.SeedSequence(self.start_noise_seed))
        hips = rng.uniform(-bound, bound, size=(self.evaluation_starts, HIP_COLUMNS))
        placements = np.random.SeedSequence(self.start_noise_seed, spawn_key=(PLACEMENT_STREAM,))
        return self.with_placements(hips, placements)

    @property
    def places_obstacles(self) -> bool:
        """Whether each run places the obstacles anew (``placement_x_m``)."""
        return self.placement_x_m > 0

    def with_placements(self, hips: np.ndarray, sequence: np.random.SeedSequence) -> np.ndarray:
        """``hips`` ``(k, 4)`` as start rows: unchanged where the task keeps its
        obstacles in place, else ``(k, 5)`` with each run's shift along x, uniform in
        +/- ``placement_x_m``, drawn from ``sequence`` (a stream of its own)."""
        if not self.places_obstacles:
            return hips
        shifts = np.random.default_rng(sequence).uniform(
            -self.placement_x_m, self.placement_x_m, size=hips.shape[0]
        )
        return np.column_stack([hips, shifts])

    def placed(self, shift_x: float, shift_y: float = 0.0) -> Task:
        """The world of one run: every obstacle, eq. 6's edge point with them, moved by
        ``(shift_x, shift_y)`` (a placement is along x; scripts/barrier_shift.py moves
        the barrier towards the light too, and the line a walk clears, ``cleared_y``,
        with it); its obstacles then stay where they are (``placement_x_m`` 0). The
        light and the start do not move."""
        dx, dy = float(shift_x), float(shift_y)  # a numpy scalar would print as one in XML
        return self.model_copy(
            update={
                "obstacles": tuple(
                    box.model_copy(update={"center": (box.center[0] + dx, box.center[1] + dy)})
                    for box in self.obstacles
                ),
                "edge_point": (self.edge_point[0] + dx, self.edge_point[1] + dy),
                "cleared_y": self.cleared_y + dy,
                "placement_x_m": 0.0,
            }
        )

    @property
    def fitness_start(self) -> int:
        """Control steps before eq. 1's sum begins (0: from t = 1, as the paper)."""
        return 0 if self.fitness_steps is None else self.steps - self.fitness_steps

    @property
    def fitness_count(self) -> int:
        """The number of steps eq. 1 averages over (T, or ``fitness_steps``)."""
        return self.steps - self.fitness_start

    def arena(
        self, margin: float = ARENA_MARGIN
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """The arena's bounds ((x_low, x_high), (y_low, y_high)): the box that holds the
        start, the light, the edge point and every obstacle, ``margin`` metres wider on
        every side (where a robot can end in T; MAP-Elites' map, coverage's grid)."""
        xs = [self.start[0], self.target[0], self.edge_point[0]]
        ys = [self.start[1], self.target[1], self.edge_point[1]]
        for box in self.obstacles:
            xs.extend(box.x_range)
            ys.extend(box.y_range)
        if self.places_obstacles:  # the obstacles anywhere they can be placed
            xs.extend([min(xs) - self.placement_x_m, max(xs) + self.placement_x_m])
        return (
            (float(min(xs) - margin), float(max(xs) + margin)),
            (float(min(ys) - margin), float(max(ys) + margin)),
        )

    @property
    def half_step(self) -> int:
        """T/2, the control step at which eq. 6 and the user models read the robot."""
        return self.steps // 2

    @property
    def start_heading_rad(self) -> float:
        return math.radians(self.start_heading_deg)


def paper_task() -> Task:
    """The task of the paper's section 2: barrier across y = 3, light at (0, 6)."""
    return Task()


def load_task(path: str | Path) -> Task:
    """Read a Task from a TOML file; every problem is listed in one ConfigError."""
    path = Path(path)
    raw = read_toml(path, "task")
    return task_from_dict(raw, source=str(path))


def task_from_dict(raw: object, source: str = "task") -> Task:
    """Validate a mapping (from TOML or JSON) into a Task."""
    try:
        return Task.model_validate(raw)
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, prefix=source)) from None


def task_to_toml(task: Task) -> str:
    """The TOML text that :func:`load_task` reads back into ``task``."""
    lines = [
        f"target = [{task.target[0]!r}, {task.target[1]!r}]",
        f"start = [{task.start[0]!r}, {task.start[1]!r}]",
        f"start_heading_deg = {task.start_heading_deg!r}",
        f"edge_point = [{task.edge_point[0]!r}, {task.edge_point[1]!r}]",
        f"cleared_y = {task.cleared_y!r}",
        f"steps = {task.steps}",
        f"light_falloff = {task.light_falloff!r}",
    ]
    if task.fitness_steps is not None:
        lines.append(f"fitness_steps = {task.fitness_steps}")
    if task.noisy:
        lines.append(f"evaluation_starts = {task.evaluation_starts}")
        lines.append(f"start_noise_deg = {task.start_noise_deg!r}")
        lines.append(f"start_noise_seed = {task.start_noise_seed}")
    if task.places_obstacles:
        lines.append(f"placement_x_m = {task.placement_x_m!r}")
    if task.fresh_starts:
        lines.append("fresh_starts = true")
        lines.append(f"fresh_every = {task.fresh_every}")
        lines.append(f'fresh_estimate = "{task.fresh_estimate}"')
        lines.append(f'fresh_score = "{task.fresh_score}"')
    for box in task.obstacles:
        lines += [
            "",
            "[[obstacles]]",
            f"center = [{box.center[0]!r}, {box.center[1]!r}]",
            "half_size = [" + ", ".join(repr(v) for v in box.half_size) + "]",
        ]
    return "\n".join(lines) + "\n"
