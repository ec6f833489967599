"""What a trial keeps beside AFPO between generations, and FS-PPL's quality.

:class:`PopulationBehaviors` holds what the current population's robots did, slot
by slot as AFPO keeps them; :class:`ShownPolicies` the policies shown to the user,
in the preference matrix's row order; :func:`fs_ppl_quality` folds fitness and the
user model's score into FS-PPL's one objective (``TrialConfig.combine``). Both
classes are pickled in every checkpoint (prefevo.run.trial keeps their former names).
"""

from __future__ import annotations

from dataclasses import dataclass, field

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

    def policy(self, slot: int, key: int, genome: np.ndarray) -> ShownPolicy:
        """The member in ``slot`` as the user sees it (``key``: its genome id)."""
        return ShownPolicy(
            key=key,
            d_edge=float(self.d_edge[slot]),
            d_end=float(self.d_end[slot]),
            max_y=float(self.max_y[slot]),
            position_half=(float(self.position_half[slot, 0]), float(self.position_half[slot, 1])),
            position_end=(float(self.position_end[slot, 0]), float(self.position_end[slot, 1])),
            genome=genome.copy(),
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


def fs_ppl_quality(
    fitness: np.ndarray, score: np.ndarray, combine: str, handed_over_at: float | None = None
) -> np.ndarray:
    """FS-PPL's quality (TrialConfig.combine). ``handed_over_at``: s* of ``handover``
    once the user has stopped (None before)."""
    score = np.clip(score, 0.0, 1.0)  # c lies in [0, 1] (eq. 4)
    if combine == "mean":
        return (fitness + score) / 2.0
    if combine == "handover" and handed_over_at is not None:
        return fitness * np.minimum(1.0, score / handed_over_at)
    return fitness * score
