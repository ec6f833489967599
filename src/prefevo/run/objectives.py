"""A trial's objectives beside age, where they are more than the paper's one quality.

``TrialConfig.objectives`` names AFPO's quality objectives (eq. 2's quality, eq. 1's
fitness, the user model's score, novelty): :class:`TrialObjectives` builds their
``(n, m)`` matrix each generation from what the population did, and keeps novelty's
archive (prefevo.search.novelty), which moves with the population, so that every
member's objectives are told anew each generation. The paper's own objectives, the
variant's quality alone, need none of this: the trial tells that quality as it always
has, and its bits stay those of every stored trial.

Every trial keeps its coverage of the arena too (prefevo.search.arena): the cells that
any evaluation's final (x, y) reached, so that a reader sees whether a search explored
round the barrier.
"""

from __future__ import annotations

import numpy as np

from prefevo.config import TrialConfig
from prefevo.run.trial_state import PopulationBehaviors
from prefevo.search.novelty import NoveltyArchive, NoveltyConfig

PAPER_OBJECTIVES = ("quality",)


def descriptors(population: PopulationBehaviors, descriptor: str) -> np.ndarray:
    """Each member's behaviour descriptor, ``(n, 2)`` (``end``: (x, y) at T) or ``(n, 4)``
    (``half_and_end``: at T/2, then at T)."""
    if descriptor == "half_and_end":
        return np.hstack([population.position_half, population.position_end])
    return population.position_end.copy()


def min_replaced(config: TrialConfig) -> int:
    """AFPO's members replaced a generation at least (TrialConfig.min_replaced)."""
    chosen = getattr(config, "min_replaced", None)  # configs pickled before it
    if chosen is not None:
        return int(chosen)
    if len(getattr(config, "objectives", PAPER_OBJECTIVES)) == 1:
        return 1  # age and one quality: the paper's front stays small
    # NSGA-II's turnover (Deb et al. 2002; Mouret and Doncieux's searches): half
    return max(1, config.population // 2)


class TrialObjectives:
    """The quality objectives of a trial whose ``objectives`` are not the paper's."""

    def __init__(self, config: TrialConfig) -> None:
        self.names = tuple(config.objectives)
        settings = config.novelty
        self.descriptor = settings.descriptor
        self.archive = (
            NoveltyArchive(
                NoveltyConfig(
                    k=settings.k,
                    threshold=settings.threshold,
                    stall_generations=settings.stall_generations,
                    lower_by=settings.lower_by,
                    raise_above=settings.raise_above,
                    raise_by=settings.raise_by,
                )
            )
            if "novelty" in self.names
            else None
        )

    @property
    def archive_size(self) -> int | None:
        """Behaviours novelty's archive holds (None without novelty)."""
        return None if self.archive is None else len(self.archive)

    def matrix(
        self,
        population: PopulationBehaviors,
        newcomers: np.ndarray,
        quality: np.ndarray,
        scores: np.ndarray | None,
    ) -> np.ndarray:
        """Every member's objectives, ``(n, m)`` in ``names``' order (``(n,)`` for one),
        after this generation's ``newcomers`` (slots) were offered to the archive."""
        columns = []
        novelty = None
        if self.archive is not None:
            points = descriptors(population, self.descriptor)
            self.archive.admit(points, newcomers)
            novelty = self.archive.novelty(points)
        for name in self.names:
            if name == "quality":
                columns.append(quality)
            elif name == "fitness":
                columns.append(population.fitness)
            elif name == "user":
                assert scores is not None, "config validation: 'user' needs a user"
                columns.append(np.clip(scores, 0.0, 1.0))  # c lies in [0, 1] (eq. 4)
            else:
                assert novelty is not None
                columns.append(novelty)
        matrix = np.column_stack(columns).astype(np.float64)
        return matrix[:, 0] if matrix.shape[1] == 1 else matrix
