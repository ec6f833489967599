"""Novelty search's archive and score (Lehman and Stanley 2011), pure numpy.

A behaviour descriptor is a short vector of what a robot did (by default the torso's
(x, y) at T, Lehman and Stanley's maze descriptor). A policy's novelty is the mean
distance of its descriptor to its ``k`` nearest neighbours among the archive and the
current population (itself left out). The archive keeps every evaluated policy whose
novelty, when it was evaluated, exceeded a threshold; the threshold adapts (their
hard-maze rule): lowered by ``lower_by`` after ``stall_generations`` generations without
an addition, raised by ``raise_by`` when more than ``raise_above`` enter in one.

    archive = NoveltyArchive(NoveltyConfig())
    archive.admit(descriptors, new_slots)   # each generation: who enters
    novelty = archive.novelty(descriptors)                          # every member's

The paper's future work names this: "multiobjective systems that combine
diversity-generating methods such as novelty search, fitness functions, user modeling"
(section 4); prefevo.search.afpo takes novelty as one more Pareto objective beside age,
as Mouret and Doncieux (2012) did with behavioural diversity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NoveltyConfig:
    """The archive's settings (defaults: Lehman and Stanley's hard maze)."""

    k: int = 15
    """Nearest neighbours a novelty averages over."""
    threshold: float = 1.0
    """The archive's initial threshold, in the descriptor's units (metres)."""
    stall_generations: int = 10
    """Generations without an addition after which the threshold is lowered."""
    lower_by: float = 0.95
    """The factor that lowers the threshold."""
    raise_above: int = 4
    """More additions than this in one generation raise the threshold."""
    raise_by: float = 1.2
    """The factor that raises the threshold."""

    def __post_init__(self) -> None:
        if not isinstance(self.k, int) or self.k < 1:
            raise ValueError(f"k must be an integer >= 1, got {self.k!r}")
        if not (self.threshold > 0.0 and np.isfinite(self.threshold)):
            raise ValueError(f"threshold must be positive, got {self.threshold!r}")
        if not isinstance(self.stall_generations, int) or self.stall_generations < 1:
            raise ValueError(
                f"stall_generations must be an integer >= 1, got {self.stall_generations!r}"
            )
        if not 0.0 < self.lower_by <= 1.0:
            raise ValueError(f"lower_by must be in (0, 1], got {self.lower_by!r}")
        if not isinstance(self.raise_above, int) or self.raise_above < 0:
            raise ValueError(f"raise_above must be an integer >= 0, got {self.raise_above!r}")
        if not (self.raise_by >= 1.0 and np.isfinite(self.raise_by)):
            raise ValueError(f"raise_by must be >= 1, got {self.raise_by!r}")


def mean_distance_to_nearest(
    points: np.ndarray, others: np.ndarray, k: int, *, leave_out_self: bool
) -> np.ndarray:
    """For each of ``points`` ``(n, d)``, the mean distance to its ``k`` nearest of
    ``others`` ``(m, d)``; ``leave_out_self``: ``points`` are the first ``n`` rows of
    ``others`` and each row's own distance is left out (a duplicate still counts).
    Fewer than ``k`` neighbours: the mean over all there are; none: 0."""
    points = np.asarray(points, dtype=np.float64)
    others = np.asarray(others, dtype=np.float64)
    n = points.shape[0]
    distances = np.sqrt(((points[:, None, :] - others[None, :, :]) ** 2).sum(axis=2))
    if leave_out_self:
        distances[np.arange(n), np.arange(n)] = np.inf
    available = others.shape[0] - (1 if leave_out_self else 0)
    neighbours = min(k, available)
    if neighbours <= 0:
        return np.zeros(n)
    nearest = np.partition(distances, neighbours - 1, axis=1)[:, :neighbours]
    return np.sort(nearest, axis=1).mean(axis=1)  # sorted: the sum's order is fixed


class NoveltyArchive:
    """The archive of novel behaviours and its adaptive threshold (module docstring).

    Attributes: ``descriptors`` ``(m, d)`` of the archived policies, in the order they
    entered; ``threshold``; ``additions`` per generation admitted, in order.
    """

    def __init__(self, config: NoveltyConfig) -> None:
        self.config = config
        self.descriptors: np.ndarray | None = None
        self.threshold = config.threshold
        self.additions: list[int] = []
        self._stalled = 0

    def __len__(self) -> int:
        return 0 if self.descriptors is None else self.descriptors.shape[0]

    def _with(self, population: np.ndarray) -> np.ndarray:
        if self.descriptors is None:
            return population
        return np.vstack([population, self.descriptors])

    def novelty(self, population: np.ndarray) -> np.ndarray:
        """Every member's novelty, ``(n,)``: the mean distance to its ``k`` nearest
        among the other members ``population`` ``(n, d)`` and the archive."""
        population = self._checked(population)
        return mean_distance_to_nearest(
            population, self._with(population), self.config.k, leave_out_self=True
        )

    def admit(self, population: np.ndarray, newcomers: np.ndarray) -> np.ndarray:
        """One generation's additions: each newly evaluated member (``newcomers``, slots
        of ``population`` ``(n, d)``) whose novelty against the archive and the other
        members exceeds the threshold enters; then the threshold adapts. Returns the mask
        over ``newcomers`` of those that entered."""
        population = self._checked(population)
        slots = np.asarray(newcomers, dtype=np.int64)
        entered = self.novelty(population)[slots] > self.threshold
        added = int(entered.sum())
        if added:
            chosen = population[slots[entered]]
            self.descriptors = (
                chosen.copy() if self.descriptors is None else np.vstack([self.descriptors, chosen])
            )
            self._stalled = 0
        else:
            self._stalled += 1
        if self._stalled >= self.config.stall_generations:
            self.threshold *= self.config.lower_by
            self._stalled = 0
        if added > self.config.raise_above:
            self.threshold *= self.config.raise_by
        self.additions.append(added)
        return entered

    def _checked(self, descriptors: np.ndarray) -> np.ndarray:
        values = np.asarray(descriptors, dtype=np.float64)
        if values.ndim != 2 or not np.isfinite(values).all():
            raise ValueError(f"descriptors must be a finite (n, d) array, got shape {values.shape}")
        if self.descriptors is not None and values.shape[1] != self.descriptors.shape[1]:
            raise ValueError(
                f"descriptors have {values.shape[1]} dimensions, the archive's "
                f"{self.descriptors.shape[1]}"
            )
        return values
