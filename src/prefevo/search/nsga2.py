"""NSGA-II behind the trial's ask/tell seam, beyond the paper (``search = "nsga2"``).

Deb, Pratap, Agarwal and Meyarivan (2002), "A fast and elitist multiobjective genetic
algorithm: NSGA-II", on the trial's quality objectives (``TrialConfig.objectives``, at
least two: ``["fitness", "novelty"]`` is Mouret and Doncieux's novelty with fitness,
Evolutionary Computation 2012) and no age. Each generation ``population`` parents make
``population`` offspring; parents and offspring together (R_t, ``2 * population``) are
sorted into non-dominated fronts (prefevo.search.pareto.pareto_ranks), and the next
parents are the first fronts that fit, the last one that does not fit cut by crowding
distance, the least crowded kept ((mu + lambda) elitist survival). Parents for the
offspring are drawn by binary tournament on the crowded comparison (the lower front
wins; in one front the larger crowding distance). Variation is AFPO's mutation
(prefevo.search.afpo.gaussian_mutation), no crossover: the paper's operator, so that
the two searches differ in selection only.

Slots: the search holds ``2 * population`` of them, aligned with what the trial keeps
of each member. Survival is deferred to the next :meth:`ask` (as CMA-ES defers its
tell), so that qualities told anew between generations (novelty moves with the
population and the archive; under fresh starts every member, parents too, is run again
from the generation's starts and told its new estimate) decide it: a parent keeps no
score from a lucky start (Mouret and Doncieux's noisy setting). Survival never moves a
member: the offspring of a generation take the slots of the members it dropped.

One departure from Deb et al.: the first generation is ``2 * population`` random
genomes (R_0 with Q_0 random too, where Deb et al. make Q_0 from P_0 by tournament and
variation), so that every slot has a member and a quality from the first tell on.

Ages are not an objective: a member's age counts the generations it has been in the
population (1 when it enters, one more at each survival), kept for the results only.

    search = NSGA2(NSGA2Config(population=30), rng, random_genomes)
    genomes = search.ask()              # all 60 at first, then the 30 offspring
    search.tell(objectives_of(genomes)) # (k, objectives), each maximised
    search.requalify(objectives_of(search.genomes))  # every slot, between generations
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prefevo.search.afpo import (
    AskTellError,
    GenomeFactory,
    check_mutation,
    gaussian_mutation,
    requalified,
)
from prefevo.search.pareto import front_crowding, pareto_ranks


@dataclass(frozen=True)
class NSGA2Config:
    """NSGA-II's settings."""

    population: int = 30
    """Parents kept each generation (N), and offspring made from them (N): the search's
    slots are twice this."""
    objectives: int = 2
    """Objectives, each maximised; NSGA-II needs at least two."""
    mutation_rate: float = 0.1
    """Probability that each weight of an offspring is perturbed (AFPO's)."""
    mutation_sigma: float = 0.5
    """Standard deviation of the Gaussian perturbation (AFPO's)."""

    def __post_init__(self) -> None:
        if not isinstance(self.population, int) or self.population < 2:
            raise ValueError(f"population must be an integer >= 2, got {self.population!r}")
        if not isinstance(self.objectives, int) or self.objectives < 2:
            raise ValueError(
                f"NSGA-II needs an integer of at least 2 objectives, got {self.objectives!r}"
            )
        check_mutation(self.mutation_rate, self.mutation_sigma)

    @property
    def slots(self) -> int:
        """Parents and offspring together (R_t)."""
        return 2 * self.population


def crowded_winners(
    first: np.ndarray, second: np.ndarray, ranks: np.ndarray, crowding: np.ndarray
) -> np.ndarray:
    """Binary tournaments on Deb et al.'s crowded comparison: of each pair of slots
    ``(first[i], second[i])``, the one in the lower front, or in one front the one of the
    larger crowding distance (a tie goes to ``first``, itself a random draw)."""
    a, b = np.asarray(first), np.asarray(second)
    a_wins = (ranks[a] < ranks[b]) | ((ranks[a] == ranks[b]) & (crowding[a] >= crowding[b]))
    return np.where(a_wins, a, b)


class NSGA2:
    """The NSGA-II population and its ask/tell loop, with AFPO's attributes (all aligned
    on the slots, ``2 * config.population``): ``genomes`` ``(2n, d)``, ``ages``,
    ``qualities`` ``(2n, objectives)`` (NaN until told), ``ids`` (a new one for every
    genome that enters)."""

    def __init__(
        self, config: NSGA2Config, rng: np.random.Generator, new_genomes: GenomeFactory
    ) -> None:
        self.config = config
        self._rng = rng
        slots = config.slots
        self.genomes = np.asarray(new_genomes(rng, slots), dtype=np.float64)
        if self.genomes.ndim != 2 or self.genomes.shape[0] != slots:
            raise ValueError("new_genomes(rng, n) must return an (n, d) array")
        self.ages = np.ones(slots, dtype=np.int64)
        self.qualities = np.full((slots, config.objectives), np.nan)
        self.ids = np.arange(slots, dtype=np.int64)
        self._next_id = slots
        self.generation = 0
        """Generations completed (each ask after the first starts a new one)."""
        self._pending: np.ndarray | None = None
        self._first = True

    @property
    def pending(self) -> np.ndarray | None:
        """Slots of the genomes returned by the last ask() and not yet told."""
        return self._pending

    def ask(self) -> np.ndarray:
        """Genomes whose objectives are needed, ``(k, d)``; their slots are :attr:`pending`.

        The first call returns every slot's random genome. Later calls run survival on
        the slots' qualities as they are now, then tournament and mutation, and return
        the offspring, in the slots of the members survival dropped.
        """
        if self._pending is not None:
            raise AskTellError("ask() was called twice without tell() in between")
        if self._first:
            self._first = False
            slots = np.arange(self.config.slots)
        else:
            slots = self._next_generation()
        self._pending = slots
        return self.genomes[slots].copy()

    def tell(self, qualities: np.ndarray) -> None:
        """Give the objectives of the genomes of the last ask(), ``(k, objectives)``, in
        the same order; every objective is maximised."""
        if self._pending is None:
            raise AskTellError("tell() was called without calling ask()")
        values = np.asarray(qualities, dtype=np.float64)
        shape = (len(self._pending), self.config.objectives)
        if values.shape != shape:
            raise ValueError(
                f"tell() expects objectives of shape {shape} (one row per asked genome), "
                f"got shape {values.shape}"
            )
        if not np.isfinite(values).all():
            raise ValueError("qualities must be finite")
        self.qualities[self._pending] = values
        self._pending = None

    def requalify(self, qualities: np.ndarray) -> None:
        """Replace every slot's objectives, ``(2n, objectives)`` (novelty moved with the
        population and the archive; under fresh starts, every member was run again)."""
        self.qualities = requalified(qualities, self.qualities.shape, self._pending)

    # --- ranking ----------------------------------------------------------------------

    def _told(self) -> np.ndarray:
        if np.isnan(self.qualities).any():
            raise AskTellError("every member needs its objectives before it is ranked")
        return self.qualities

    def ranks(self) -> np.ndarray:
        """Each slot's non-dominated front, ``(2n,)`` ints (0: the first)."""
        return pareto_ranks(self._told())

    def crowding(self) -> np.ndarray:
        """Each slot's crowding distance within its front, ``(2n,)``."""
        qualities = self._told()
        return front_crowding(qualities, pareto_ranks(qualities))

    def survivors(self) -> np.ndarray:
        """The slots the next :meth:`ask` keeps as parents, sorted, ``(n,)``: the first
        fronts whole, the front that does not fit by crowding distance (the largest
        first; ties by slot). The trial's final population after its last generation."""
        return self._survival(*self._ranked())

    def _ranked(self) -> tuple[np.ndarray, np.ndarray]:
        qualities = self._told()
        ranks = pareto_ranks(qualities)
        return ranks, front_crowding(qualities, ranks)

    def _survival(self, ranks: np.ndarray, crowding: np.ndarray) -> np.ndarray:
        order = np.lexsort((-crowding, ranks))  # by front, then the least crowded first
        return np.sort(order[: self.config.population])

    def _next_generation(self) -> np.ndarray:
        ranks, crowding = self._ranked()
        kept = self._survival(ranks, crowding)
        free = np.setdiff1d(np.arange(self.config.slots), kept)
        n = self.config.population
        drawn = kept[self._rng.integers(0, n, size=(n, 2))]
        parents = crowded_winners(drawn[:, 0], drawn[:, 1], ranks, crowding)
        self.genomes[free] = gaussian_mutation(
            self.genomes[parents], self._rng, self.config.mutation_rate, self.config.mutation_sigma
        )
        self.ages[kept] += 1
        self.ages[free] = 1
        self.ids[free] = np.arange(self._next_id, self._next_id + free.size)
        self._next_id += free.size
        self.qualities[free] = np.nan
        self.generation += 1
        return free

    # --- checkpointing -----------------------------------------------------------------

    def state(self) -> dict:
        """Everything needed to resume, as plain arrays (the rng is saved by the caller)."""
        return {
            "genomes": self.genomes.copy(),
            "ages": self.ages.copy(),
            "qualities": self.qualities.copy(),
            "ids": self.ids.copy(),
            "next_id": self._next_id,
            "generation": self.generation,
            "first": self._first,
        }

    def restore(self, state: dict) -> None:
        """Undo to a :meth:`state` snapshot (between generations only)."""
        genomes = np.array(state["genomes"], dtype=np.float64)
        qualities = np.array(state["qualities"], dtype=np.float64)
        slots, objectives = self.config.slots, self.config.objectives
        if genomes.shape[0] != slots or qualities.shape != (slots, objectives):
            raise ValueError(
                f"restore() needs a state of {slots} slots and {objectives} objectives, "
                f"got genomes {genomes.shape} and qualities {qualities.shape}"
            )
        self.genomes = genomes
        self.ages = np.array(state["ages"], dtype=np.int64)
        self.qualities = qualities
        self.ids = np.array(state["ids"], dtype=np.int64)
        self._next_id = int(state["next_id"])
        self.generation = int(state["generation"])
        self._first = bool(state["first"])
        self._pending = None
