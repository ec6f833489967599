"""Age-Fitness Pareto Optimization (AFPO), section 2.1.3 of the paper.

Two objectives: a quality to maximise (eq. 2: fitness, a user model's score, or
both) and age to minimise (eq. 3). Each generation the non-dominated front's
members produce mutated offspring that replace the dominated individuals, and one
new random genome of age 1 is injected. The core is ask/tell and does no I/O:

    search = AgeFitnessPareto(SearchConfig(), rng, random_genomes)
    genomes = search.ask()              # all 30 at first, then the newcomers
    search.tell(quality_of(genomes))    # one quality per asked genome
    ...
    search.requalify(quality_of(search.genomes))  # after the user model changed

Ages (paper): every genome of the first generation has age 1. Each generation,
every survivor ages by one; an offspring takes its parent's new age (the age of
its oldest ancestor); the injected newcomer has age 1.

Mutation (:func:`gaussian_mutation`, NSGA-II's too): each weight of an offspring is
perturbed, with probability ``mutation_rate``, by Gaussian noise of standard deviation
``mutation_sigma``; at least one weight always changes, so an offspring is never a copy
of its parent.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from prefevo.search.pareto import afpo_objectives, crowding_distance, non_dominated

GenomeFactory = Callable[[np.random.Generator, int], np.ndarray]


class AskTellError(RuntimeError):
    """ask() and tell() were called out of order."""


def requalified(
    qualities: np.ndarray, shape: tuple[int, ...], pending: np.ndarray | None
) -> np.ndarray:
    """``requalify()``'s new qualities, checked: finite, of the population's ``shape``
    (one quality per member, or one row of objectives), between generations only
    (shared by every search behind this seam)."""
    if pending is not None:
        raise AskTellError("requalify() was called between ask() and tell()")
    values = np.array(qualities, dtype=np.float64)
    if values.shape != shape or not np.isfinite(values).all():
        raise ValueError(
            f"requalify() expects finite qualities of shape {shape}, got {values.shape}"
        )
    return values


def check_mutation(rate: float, sigma: float) -> None:
    """Refuse a mutation setting that cannot perturb (shared by every search that mutates
    by :func:`gaussian_mutation`)."""
    if not 0.0 < rate <= 1.0:
        raise ValueError(f"mutation_rate must be in (0, 1], got {rate!r}")
    if not (sigma > 0.0 and np.isfinite(sigma)):
        raise ValueError(f"mutation_sigma must be positive, got {sigma!r}")


def gaussian_mutation(
    parents: np.ndarray, rng: np.random.Generator, rate: float, sigma: float
) -> np.ndarray:
    """Offspring ``(k, d)`` of ``parents`` ``(k, d)``: each weight perturbed, with
    probability ``rate``, by Gaussian noise of standard deviation ``sigma``, and at least
    one weight of each always (an offspring is never a copy of its parent). AFPO's
    operator, and NSGA-II's (prefevo.search.nsga2)."""
    k, d = parents.shape
    mask = rng.random((k, d)) < rate
    forced = rng.integers(0, d, size=k)
    mask[np.arange(k), forced] = True  # at least one weight changes
    noise = rng.normal(0.0, sigma, size=(k, d))
    return parents + np.where(mask, noise, 0.0)


@dataclass(frozen=True)
class SearchConfig:
    """AFPO's settings."""

    population: int = 30
    """Population size (paper: 30)."""
    mutation_rate: float = 0.1
    """Probability that each weight of an offspring is perturbed."""
    mutation_sigma: float = 0.5
    """Standard deviation of the Gaussian perturbation."""
    objectives: int = 1
    """Quality objectives beside age: 1 is the paper's (eq. 2), more are a tell of
    ``(k, objectives)`` values (fitness, novelty, the user model's score: the paper's
    future work, prefevo.run.objectives)."""
    min_replaced: int = 1
    """Members replaced each generation at least. Dominated members are replaced (the
    paper's rule); where fewer are dominated, as with more objectives most of a
    population of 30 is on the front, the front's most crowded members are replaced
    too (NSGA-II's crowding distance), so that the search still makes offspring.
    1: the paper's rule alone (one member other than the best makes way for the
    newcomer when every member is on the front)."""

    def __post_init__(self) -> None:
        if not isinstance(self.population, int) or self.population < 2:
            raise ValueError(f"population must be an integer >= 2, got {self.population!r}")
        check_mutation(self.mutation_rate, self.mutation_sigma)
        if not isinstance(self.objectives, int) or self.objectives < 1:
            raise ValueError(f"objectives must be an integer >= 1, got {self.objectives!r}")
        if not isinstance(self.min_replaced, int) or not 1 <= self.min_replaced < self.population:
            raise ValueError(
                f"min_replaced must be an integer in [1, population), got {self.min_replaced!r}"
            )


class AgeFitnessPareto:
    """The AFPO population and its ask/tell loop.

    Attributes (all aligned on the population's slots, ``n = config.population``):
        genomes: ``(n, d)``; ages: ``(n,)`` ints; qualities: ``(n,)``, or
        ``(n, objectives)`` with more than one quality objective, NaN until told;
        ids: ``(n,)`` unique ints, a new one for every genome that enters.
    """

    def __init__(
        self,
        config: SearchConfig,
        rng: np.random.Generator,
        new_genomes: GenomeFactory,
    ) -> None:
        self.config = config
        self._rng = rng
        self._new_genomes = new_genomes
        self.genomes = np.asarray(new_genomes(rng, config.population), dtype=np.float64)
        if self.genomes.ndim != 2 or self.genomes.shape[0] != config.population:
            raise ValueError("new_genomes(rng, n) must return an (n, d) array")
        self.ages = np.ones(config.population, dtype=np.int64)
        self.qualities = np.full(self._shape(config.population), np.nan)
        self.ids = np.arange(config.population, dtype=np.int64)
        self._next_id = config.population
        self.generation = 0
        """Generations completed (each ask after the first starts a new one)."""
        self._pending: np.ndarray | None = None
        self._first = True

    def _shape(self, members: int) -> tuple[int, ...]:
        objectives = getattr(self.config, "objectives", 1)  # configs pickled before it
        return (members,) if objectives == 1 else (members, objectives)

    @property
    def pending(self) -> np.ndarray | None:
        """Slots of the genomes returned by the last ask() and not yet told."""
        return self._pending

    def ask(self) -> np.ndarray:
        """Genomes whose quality is needed, ``(k, d)``; their slots are :attr:`pending`.

        The first call returns the whole initial population. Later calls run one
        generation of selection and variation and return the offspring and the
        newcomer.
        """
        if self._pending is not None:
            raise AskTellError("ask() was called twice without tell() in between")
        if self._first:
            self._first = False
            slots = np.arange(self.config.population)
        else:
            slots = self._next_generation()
        self._pending = slots
        return self.genomes[slots].copy()

    def tell(self, qualities: np.ndarray) -> None:
        """Give the qualities of the genomes of the last ask(), in the same order."""
        if self._pending is None:
            raise AskTellError("tell() was called without calling ask()")
        values = np.asarray(qualities, dtype=np.float64)
        if values.shape != self._shape(len(self._pending)):
            raise ValueError(
                f"tell() expects qualities of shape {self._shape(len(self._pending))} "
                f"(one per asked genome), got shape {values.shape}"
            )
        if not np.isfinite(values).all():
            raise ValueError("qualities must be finite")
        self.qualities[self._pending] = values
        self._pending = None

    def requalify(self, qualities: np.ndarray) -> None:
        """Replace every member's quality, ``(n,)`` or ``(n, objectives)`` (the user model
        was retrained; novelty moved with the population and the archive)."""
        self.qualities = requalified(qualities, self.qualities.shape, self._pending)

    def front(self) -> np.ndarray:
        """Mask of the non-dominated members (max quality, min age)."""
        return non_dominated(afpo_objectives(self.qualities, self.ages))

    def _next_generation(self) -> np.ndarray:
        if np.isnan(self.qualities).any():
            raise AskTellError("every member needs a quality before the next generation")
        n = self.config.population
        on_front = self.front()
        self.ages += 1  # survivors age; offspring below copy their parent's new age
        dominated = np.flatnonzero(~on_front)
        parents = np.flatnonzero(on_front)
        wanted = getattr(self.config, "min_replaced", 1)  # configs pickled before it
        if wanted > 1 and dominated.size < wanted:
            dominated = self._with_most_crowded(on_front, wanted)
        elif dominated.size == 0:
            # Every member is on the front: the newcomer takes the place of a member
            # other than the best, so that the population stays at n.
            first = self.qualities if self.qualities.ndim == 1 else self.qualities[:, 0]
            best = int(np.argmax(first))
            others = np.array([i for i in range(n) if i != best])
            dominated = np.array([self._rng.choice(others)])
        newcomer_slot = int(self._rng.choice(dominated))
        offspring_slots = dominated[dominated != newcomer_slot]
        chosen = self._rng.choice(parents, size=offspring_slots.size)
        self.genomes[offspring_slots] = self._mutate(self.genomes[chosen])
        self.ages[offspring_slots] = self.ages[chosen]
        self.genomes[newcomer_slot] = self._new_genomes(self._rng, 1)[0]
        self.ages[newcomer_slot] = 1
        slots = np.sort(np.append(offspring_slots, newcomer_slot))
        self.ids[slots] = np.arange(self._next_id, self._next_id + slots.size)
        self._next_id += slots.size
        self.qualities[slots] = np.nan
        self.generation += 1
        return slots

    def _with_most_crowded(self, on_front: np.ndarray, wanted: int) -> np.ndarray:
        """The dominated members and the front's most crowded ones, ``wanted`` in all;
        the front keeps at least one member (its extremes have infinite distance)."""
        front = np.flatnonzero(on_front)
        crowding = crowding_distance(afpo_objectives(self.qualities[front], self.ages[front]))
        extra = min(wanted - int((~on_front).sum()), front.size - 1)
        crowded = front[np.argsort(crowding, kind="stable")[:extra]]
        return np.sort(np.concatenate([np.flatnonzero(~on_front), crowded]))

    def _mutate(self, parents: np.ndarray) -> np.ndarray:
        return gaussian_mutation(
            parents, self._rng, self.config.mutation_rate, self.config.mutation_sigma
        )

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
        self.genomes = np.array(state["genomes"], dtype=np.float64)
        self.ages = np.array(state["ages"], dtype=np.int64)
        self.qualities = np.array(state["qualities"], dtype=np.float64)
        self.ids = np.array(state["ids"], dtype=np.int64)
        self._next_id = int(state["next_id"])
        self.generation = int(state["generation"])
        self._first = bool(state["first"])
        self._pending = None
