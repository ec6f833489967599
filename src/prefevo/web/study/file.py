"""A study file (TOML): the conditions a study's participants are assigned to, the
texts they read, and how they finish (``prefevo study STUDY.toml``).

Validated at the edge, as every config is: :func:`load_study` raises
:class:`~prefevo.errors.ConfigError` with one line per problem, the study's own fields
and each condition's trial together, before anything is written. A condition's trial
is a person's trial as ``prefevo serve`` runs it (:func:`condition_trial`): its
variant (ppl or fs-ppl), the network the search learns (``user_model``), its world
and budget, and the study's ``[trial]`` options for every condition.

The study's rules live here too. **Assignment** (:func:`assign`, ``assignment =
"balanced"``): an arrival goes to the condition with the fewest participants so far,
among those not full; ties are broken by a random order of the conditions drawn from
the study's seed and the arrival's number, so the same arrivals give the same
assignment. A participant's **seed** is the study's seed and their place in their
condition (:func:`participant_seed`): the k-th participant of every condition starts
from the same seed, so that conditions compare on the same first populations.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import urlsplit

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from prefevo.config import TrialConfig, trial_config
from prefevo.errors import ConfigError, format_validation_error, read_toml
from prefevo.vocabulary import LEARNED_CONDITIONS, WORLD_NAMES, Condition
from prefevo.world import world_named

Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$")]
"""A name that goes into the store and URLs: 1 to 64 ASCII letters, digits, ``.``,
``-`` or ``_``."""
Text = Annotated[str, Field(min_length=1, max_length=20_000)]

#: Trial options a condition sets itself, which the study's ``[trial]`` may not.
CONDITION_FIELDS = frozenset(
    {"variant", "user_model", "seed", "generations", "population", "query_interval", "world"}
)
#: Trial options a study may not set at all: the world gives the robot.
STUDY_FORBIDDEN = frozenset({"robot"})
#: Trial options of a crowd of surrogates, which a study's people replace.
SURROGATE_CROWD = frozenset({"crowd", "crowd_answers"})
DEFAULT_CROWD_TIMEOUT = 60.0
"""How long a crowd's open pair waits for more answers once it has its first."""


class ConditionConfig(BaseModel):
    """One condition of a study: the trial its participants steer."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Name
    variant: Literal["ppl", "fs-ppl"]
    user_model: Condition
    """The network the search learns the participant's preferences with."""
    world: str
    generations: Annotated[int, Field(ge=1, le=1_000_000)]
    population: Annotated[int, Field(ge=2, le=100_000)] | None = None
    """The search's population (default: the world's, or 30)."""
    query_interval: Annotated[int, Field(ge=1, le=1_000_000)] | None = None
    """Generations between two query rounds (default 10)."""
    participants: Annotated[int, Field(ge=1, le=10_000)]
    """The most participants this condition takes."""
    crowd: Annotated[int, Field(ge=1, le=10_000)] | None = None
    """Its participants share one trial, a crowd (prefevo.web.study.crowd): each pair is shown
    to every one of them present and closes after this many answers, or once
    ``crowd_timeout_seconds`` have passed since its first. None: a trial each."""
    crowd_timeout_seconds: Annotated[float, Field(gt=0, le=86_400, allow_inf_nan=False)] | None = (
        None
    )
    """How long a crowd's open pair waits for more answers once it has its first
    (default 60 s)."""

    @model_validator(mode="after")
    def _crowd_fits(self) -> ConditionConfig:
        if self.crowd is not None and self.crowd > self.participants:
            raise ValueError(
                f"crowd = {self.crowd} answers a pair needs more than its "
                f"{self.participants} participants can give"
            )
        if self.crowd_timeout_seconds is not None and self.crowd is None:
            raise ValueError("crowd_timeout_seconds needs crowd = k (the answers a pair needs)")
        return self

    @property
    def timeout_seconds(self) -> float:
        """A crowd's timeout (its default where it sets none)."""
        return (
            DEFAULT_CROWD_TIMEOUT
            if self.crowd_timeout_seconds is None
            else self.crowd_timeout_seconds
        )

    @field_validator("user_model")
    @classmethod
    def _learns(cls, value: str) -> str:
        if value not in LEARNED_CONDITIONS:
            raise ValueError(
                f"{value!r} learns nothing from a person: choose one of "
                + ", ".join(LEARNED_CONDITIONS)
            )
        return value

    @field_validator("world")
    @classmethod
    def _registered(cls, value: str) -> str:
        if value not in WORLD_NAMES:
            raise ValueError(f"unknown world {value!r}: choose one of {', '.join(WORLD_NAMES)}")
        return value


class StudyConfig(BaseModel):
    """A study: see the module docstring. Unknown fields are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Name
    """The study's experiment in the results store, and the prefix of its sessions."""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    """Draws the assignment's tie-breaking order and the participants' seeds."""
    conditions: Annotated[tuple[ConditionConfig, ...], Field(max_length=50)]
    assignment: Literal["balanced"] = "balanced"
    """An arrival goes to the open condition with the fewest participants so far."""
    consent: Text
    """What a participant agrees to before anything is stored about them."""
    instructions: Text
    participant_param: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")] = (
        "PROLIFIC_PID"
    )
    """The study link's URL parameter that carries a recruiting platform's id."""
    time_limit_minutes: Annotated[float, Field(gt=0, le=10_080, allow_inf_nan=False)] | None = None
    """Per participant, counted from their consent; None: no limit."""
    completion_code: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")] | None = None
    """Shown to a participant whose trial is done (the platform's code)."""
    completion_url: Annotated[str, Field(max_length=2000)] | None = None
    """Where a participant whose trial is done is sent instead (http or https)."""
    trial: dict[str, Any] = Field(default_factory=dict)
    """Further trial options for every condition (``train_burst``, ``latency``...);
    ``task`` is a table of the world's task fields to change (``steps = 200``)."""

    @field_validator("conditions")
    @classmethod
    def _some(cls, value: tuple[ConditionConfig, ...]) -> tuple[ConditionConfig, ...]:
        # not Field(min_length=1): that also fires when a condition is invalid
        if not value:
            raise ValueError("a study needs at least one condition")
        return value

    @field_validator("consent", "instructions")
    @classmethod
    def _says_something(cls, value: str) -> str:
        if not value.strip():
            raise ValueError("must say something (it is blank)")
        return value

    @field_validator("participant_param")
    @classmethod
    def _not_the_token(cls, value: str) -> str:
        if value.lower() == "token":
            raise ValueError("'token' is the parameter that carries a participant's token")
        return value

    @field_validator("completion_url")
    @classmethod
    def _web_address(cls, value: str | None) -> str | None:
        if value is not None:
            parts = urlsplit(value)
            if parts.scheme not in ("http", "https") or not parts.netloc:
                raise ValueError("must be an http:// or https:// address")
        return value

    @model_validator(mode="after")
    def _check(self) -> StudyConfig:
        if (self.completion_code is None) == (self.completion_url is None):
            raise ValueError("give completion_code or completion_url (one of them)")
        names = [c.name for c in self.conditions]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"conditions: names must not repeat: {', '.join(repeated)}")
        clash = sorted((CONDITION_FIELDS | STUDY_FORBIDDEN) & set(self.trial))
        if clash:
            raise ValueError(
                f"trial: {', '.join(clash)} set by each condition or its world, not [trial]"
            )
        surrogates = sorted(SURROGATE_CROWD & set(self.trial))
        if surrogates:
            raise ValueError(
                f"trial: {', '.join(surrogates)} make a crowd of surrogates; a condition's "
                "people share a trial with crowd = k in its [[conditions]]"
            )
        if "task" in self.trial and not isinstance(self.trial["task"], dict):
            raise ValueError("trial.task must be a table of the task fields to change")
        return self

    @property
    def capacity(self) -> int:
        """The most participants the study takes."""
        return sum(c.participants for c in self.conditions)

    def condition(self, name: str) -> ConditionConfig:
        for condition in self.conditions:
            if condition.name == name:
                return condition
        raise KeyError(name)

    def identity(self) -> dict[str, Any]:
        """What the store keeps of the study, to refuse another file on the same store."""
        return self.model_dump(mode="json")


def participant_seed(study_seed: int, place: int) -> int:
    """The trial seed of the participant at ``place`` (0, 1, ...) of their condition."""
    sequence = np.random.SeedSequence(study_seed, spawn_key=(1, place))
    return int(sequence.generate_state(1, np.uint64)[0] >> np.uint64(1))


def tie_order(study_seed: int, arrival: int, conditions: int) -> list[int]:
    """The order in which arrival number ``arrival`` (0, 1, ...) breaks ties among
    the conditions (their indices): a permutation drawn from the study's seed."""
    rng = np.random.default_rng(np.random.SeedSequence(study_seed, spawn_key=(0, arrival)))
    return [int(i) for i in rng.permutation(conditions)]


def assign(study: StudyConfig, counts: dict[str, int], arrival: int) -> ConditionConfig | None:
    """The condition of the next arrival, given each condition's participants so far
    (``arrival`` is how many arrived before); None once every condition is full."""
    open_conditions = [c for c in study.conditions if counts.get(c.name, 0) < c.participants]
    if not open_conditions:
        return None
    fewest = min(counts.get(c.name, 0) for c in open_conditions)
    for index in tie_order(study.seed, arrival, len(study.conditions)):
        condition = study.conditions[index]
        if condition in open_conditions and counts.get(condition.name, 0) == fewest:
            return condition
    raise AssertionError("a permutation holds every condition")


def condition_trial(
    study: StudyConfig, condition: ConditionConfig, seed: int, source: str | None = None
) -> TrialConfig:
    """The trial of a participant of ``condition`` (ConfigError if it is invalid; its
    lines start with ``source``, by default the condition's name)."""
    raw = {key: value for key, value in study.trial.items() if key != "task"}
    raw.update(
        variant=condition.variant,
        user_model=condition.user_model,
        world=condition.world,
        generations=condition.generations,
        seed=seed,
    )
    if condition.population is not None:
        raw["population"] = condition.population
    if condition.query_interval is not None:
        raw["query_interval"] = condition.query_interval
    if "task" in study.trial:
        world_task = world_named(condition.world).task.model_dump(mode="json")
        raw["task"] = {**world_task, **study.trial["task"]}
    if source is None:
        source = f"study {study.name!r}: condition {condition.name!r}"
    return trial_config(raw, source=source)


def study_from_dict(raw: Any, source: str = "study") -> StudyConfig:
    """Validate a mapping into a StudyConfig: every problem of the study and of each
    condition's trial, one line each, in one ConfigError (a problem of ``[trial]``
    that every condition has is one line, not one per condition)."""
    try:
        study = StudyConfig.model_validate(raw)
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, prefix=source)) from None
    found: dict[str, list[str]] = {}  # problem -> the conditions that have it
    for condition in study.conditions:
        try:
            condition_trial(study, condition, participant_seed(study.seed, 0), source="")
        except ConfigError as error:
            for problem in error.problems:
                found.setdefault(problem, []).append(condition.name)
    if found:
        everyone = len(study.conditions)
        raise ConfigError(
            f"{source}: every condition's trial: {problem}"
            if len(names) == everyone
            else f"{source}: condition {', '.join(map(repr, names))}: {problem}"
            for problem, names in found.items()
        )
    return study


def load_study(path: str | Path) -> StudyConfig:
    """The study file at ``path`` (ConfigError: one line per problem)."""
    return study_from_dict(read_toml(path, "study"), source=str(path))


__all__ = [
    "ConditionConfig",
    "assign",
    "StudyConfig",
    "condition_trial",
    "load_study",
    "participant_seed",
    "study_from_dict",
    "tie_order",
]
