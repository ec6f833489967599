"""What a trial keeps beside AFPO between generations, and FS-PPL's quality.

:class:`PopulationBehaviors` holds what the current population's robots did, slot
by slot as AFPO keeps them; :class:`ShownPolicies` the policies shown to the user,
in the preference matrix's row order; :class:`QueryPool` the members a query round
chooses from (a quality-diversity archive's elites, each with its :class:`SeenMember`);
:func:`fs_ppl_quality` folds fitness and the user model's score into FS-PPL's one
objective (``TrialConfig.combine``). The behaviours and the shown policies are pickled
in every checkpoint (prefevo.run.trial keeps their former names).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prefevo.robot.evaluate import Behaviors
from prefevo.users.base import ShownPolicy


@dataclass
class PopulationBehaviors:
    """Behaviours of the current population, aligned with AFPO's slots."""

    fitness: np.ndarray
    d_edge: np.ndarray
    d_end: np.ndarray
    max_y: np.ndarray
    sensors_half: np.ndarray
    sensors_end: np.ndarray
    position_half: np.ndarray
    position_end: np.ndarray

    @classmethod
    def empty(cls, n: int) -> PopulationBehaviors:
        return cls(
            *(np.full(shape, np.nan) for shape in [n, n, n, n, (n, 6), (n, 6), (n, 2), (n, 2)])
        )

    def update(self, slots: np.ndarray, behaviors: Behaviors) -> None:
        for name in self.__dataclass_fields__:
            getattr(self, name)[slots] = getattr(behaviors, name)

    def as_behaviors(self) -> Behaviors:
        return Behaviors(**{name: getattr(self, name) for name in self.__dataclass_fields__})

    def take(self, slots: np.ndarray | list[int]) -> PopulationBehaviors:
        """A copy of the rows ``slots``."""
        return PopulationBehaviors(
            *(getattr(self, name)[slots].copy() for name in self.__dataclass_fields__)
        )

    @classmethod
    def stack(cls, parts: list[PopulationBehaviors]) -> PopulationBehaviors:
        """The rows of ``parts``, in order (none: no row)."""
        if not parts:
            return cls.empty(0)
        return cls(
            *(
                np.concatenate([getattr(part, name) for part in parts])
                for name in cls.__dataclass_fields__
            )
        )

    def policy(
        self,
        slot: int,
        key: int,
        genome: np.ndarray,
        start_hips: tuple[float, ...] | None = None,
    ) -> ShownPolicy:
        """The member in ``slot`` as the user sees it (``key``: its genome id;
        ``start_hips``: the start of the run it did, where not the task's own)."""
        return ShownPolicy(
            key=key,
            d_edge=float(self.d_edge[slot]),
            d_end=float(self.d_end[slot]),
            max_y=float(self.max_y[slot]),
            position_half=(float(self.position_half[slot, 0]), float(self.position_half[slot, 1])),
            position_end=(float(self.position_end[slot, 0]), float(self.position_end[slot, 1])),
            genome=genome.copy(),
            start_hips=start_hips,
        )


@dataclass
class ShownPolicies:
    """The policies shown to the user, in P's row order."""

    ids: list[int] = field(default_factory=list)
    policies: list[ShownPolicy] = field(default_factory=list)
    inputs: list[np.ndarray] = field(default_factory=list)

    def add(self, policy: ShownPolicy, inputs: np.ndarray) -> None:
        """A policy shown next, with the user model's inputs for it."""
        self.ids.append(policy.key)
        self.policies.append(policy)
        self.inputs.append(inputs)

    def past(self, cleared_y: float) -> list[int]:
        """The rows of the policies that got past the barrier (max y above ``cleared_y``)."""
        return [row for row, policy in enumerate(self.policies) if policy.max_y > cleared_y]


@dataclass(frozen=True)
class SeenMember:
    """What the user would be shown of one member, kept while it stays a candidate
    (a quality-diversity archive's elite outlives the batch slot it was evaluated in)."""

    seen: PopulationBehaviors
    """Its row of what the user sees (TrialUser.seen), one row."""
    start: tuple[float, ...] | None
    """Under fresh starts, the start of the run the user is shown; else None."""


@dataclass(frozen=True)
class QueryPool:
    """The members a query round chooses from (section 2.2), row by row: the
    population's slots (AFPO, CMA-ES), or a quality-diversity archive's elites."""

    ids: np.ndarray
    genomes: np.ndarray
    seen: PopulationBehaviors
    """What the user sees of each row (TrialUser.seen)."""
    starts: np.ndarray | None = None
    """Under fresh starts, per row the hips of the run the user is shown, ``(n, 4)``."""

    def __len__(self) -> int:
        return int(len(self.ids))

    @classmethod
    def of_members(
        cls, ids: np.ndarray, genomes: np.ndarray, members: list[SeenMember]
    ) -> QueryPool:
        """The pool of members kept apart from the population's slots (``members``
        aligned with ``ids`` and ``genomes``)."""
        starts = [member.start for member in members]
        return cls(
            ids,
            genomes,
            PopulationBehaviors.stack([member.seen for member in members]),
            None if not starts or starts[0] is None else np.array(starts, dtype=np.float64),
        )

    def policy(self, row: int) -> ShownPolicy:
        """The member in ``row`` as the user sees it."""
        start = None if self.starts is None else tuple(float(v) for v in self.starts[row])
        return self.seen.policy(row, int(self.ids[row]), self.genomes[row], start)


def fs_ppl_quality(
    fitness: np.ndarray,
    score: np.ndarray,
    combine: str,
    handed_over_at: float | None = None,
    *,
    user_stopped: bool = False,
) -> np.ndarray:
    """FS-PPL's quality (TrialConfig.combine). ``handed_over_at``: s* of ``handover``
    once the user has stopped (None before); ``user_stopped``: whether ``relay`` has
    handed the search to fitness."""
    score = np.clip(score, 0.0, 1.0)  # c lies in [0, 1] (eq. 4)
    if combine == "relay":
        return np.array(fitness, dtype=np.float64) if user_stopped else score
    if combine == "mean":
        return (fitness + score) / 2.0
    if combine == "handover" and handed_over_at is not None:
        return fitness * np.minimum(1.0, score / handed_over_at)
    return fitness * score


@dataclass
class FreshStarts:
    """A trial's selection under fresh starts (``Task.fresh_starts``): which members run
    in a generation, from which starts, and what their runs add up to.

    Every ``every``-th generation (an epoch's first) every member alive runs from the
    epoch's ``runs`` new starts; in the generations between, only the newcomers run, from
    the epoch's starts. A member's behaviour as quality sees it is its latest
    evaluation's mean (``estimate = "generation"``) or the mean of all its runs since it
    entered (``"lifetime"``); what the user is shown of it is its latest evaluation's
    first run (``first_runs``).
    """

    seed: int
    runs: int
    every: int
    estimate: str
    first_runs: PopulationBehaviors
    sums: PopulationBehaviors
    """Per slot, the sum of the member's runs' behaviours since it entered."""
    counts: np.ndarray
    """Per slot, the member's runs since it entered."""
    asked: np.ndarray | None = None
    """The slots of the last ask, one per ``runs`` rows (None between generations)."""
    first_hips: np.ndarray | None = None
    """Per slot, the start of its latest evaluation's first run (what a person's
    replay starts from): its hip angles, and its obstacles' shift in a world that
    places them (Task.placement_x_m)."""
    current: np.ndarray | None = None
    """The starts of the last ask's epoch, ``(runs, 4)`` (``(runs, 5)`` in a world that
    places its obstacles)."""

    def shown_start(self, slot: int) -> tuple[float, ...]:
        """The start of the run the user is shown of the member in ``slot``: four hip
        angles, and the obstacles' shift where the world places them."""
        assert self.first_hips is not None
        return tuple(float(v) for v in self.first_hips[slot])

    @classmethod
    def start(cls, seed: int, task: Any, population: int) -> FreshStarts:
        return cls(
            seed,
            task.evaluation_starts,
            task.fresh_every,
            task.fresh_estimate,
            PopulationBehaviors.empty(population),
            PopulationBehaviors.empty(population),
            np.zeros(population, dtype=np.int64),
        )

    def slots(self, generation: int, pending: np.ndarray, population: int) -> np.ndarray:
        """The members that run this generation: all of them at an epoch's first, else
        the newcomers (``pending``: AFPO's offspring and its injected genome)."""
        if generation % self.every == 0:
            return np.arange(population)
        return np.asarray(pending)

    def angles(self, task: Any, generation: int, members: int) -> np.ndarray:
        """``(members * runs, 4)`` (or 5 columns): the epoch's starts, for each member in
        turn."""
        self.current = task.fresh_start_angles(self.seed, generation // self.every)
        return np.tile(self.current, (members, 1))

    def told(
        self, slots: np.ndarray, newcomers: np.ndarray, runs: Behaviors
    ) -> tuple[Behaviors, Behaviors]:
        """Take the runs of the members in ``slots`` (``runs`` rows each, in order;
        ``newcomers`` entered this generation): their behaviour as quality sees it, and
        their first runs."""
        for name in PopulationBehaviors.__dataclass_fields__:
            getattr(self.sums, name)[newcomers] = 0.0
        self.counts[newcomers] = 0
        first = runs.take(slice(0, None, self.runs))
        mean = runs.mean_over(self.runs)
        self.first_runs.update(slots, first)
        assert self.current is not None
        if self.first_hips is None:
            self.first_hips = np.zeros((len(self.counts), self.current.shape[1]))
        self.first_hips[slots] = self.current[0]
        for name in PopulationBehaviors.__dataclass_fields__:
            getattr(self.sums, name)[slots] += getattr(mean, name) * self.runs
        self.counts[slots] += self.runs
        if self.estimate == "generation":
            return mean, first
        counts = self.counts[slots]
        lifetime = {
            name: getattr(self.sums, name)[slots]
            / counts.reshape(-1, *([1] * (getattr(self.sums, name).ndim - 1)))
            for name in PopulationBehaviors.__dataclass_fields__
        }
        return Behaviors(**lifetime), first
