"""CMA-ES behind the same ask/tell seam as AFPO, beyond the paper (``search = "cma-es"``).

The covariance matrix adaptation evolution strategy (Hansen; the ``cma`` package, extra
``search``) samples ``population - 1`` genomes a generation from a normal distribution
and moves the distribution towards the better ones. It averages noise well: its mean
moves by the ranking of many samples, not by one lucky member's survival, which is what
AFPO under fresh starts lacks (docs/measurements/search.md). Here it runs with the
paper's qualities (fitness, the user model's score, both, the handover), the same users,
query schedule and store as AFPO: the trial sees the same attributes and calls.

A generation's population is the distribution's mean (slot 0) and its samples (slots 1
on); all are evaluated, the user may be shown any of them, and only the samples' ranks
move the distribution (``tell`` is deferred to the next ``ask``, so that a user model
retrained in between ranks them: :meth:`requalify`). Every member is new each
generation (age 1, a new id), the mean too. Samples are drawn from the trial's own
generator (``randn``), never from numpy's global state, so trials in lockstep and
resumed trials give the same bits.

    search = CovarianceMatrixAdaptation(CMAConfig(population=25), rng, n_weights=40)
    genomes = search.ask()              # the mean and 24 samples
    search.tell(quality_of(genomes))    # one quality per genome, higher is better
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prefevo.extras import optional_import
from prefevo.search.afpo import AskTellError, requalified


@dataclass(frozen=True)
class CMAConfig:
    """CMA-ES's settings."""

    population: int = 25
    """Members a generation: the mean and ``population - 1`` samples (lambda)."""
    sigma: float = 1.0
    """The initial step size, around the zero genome (the calibration's CMA-ES probes)."""

    def __post_init__(self) -> None:
        if not isinstance(self.population, int) or self.population < 3:
            raise ValueError(f"population must be an integer >= 3, got {self.population!r}")
        if not (self.sigma > 0.0 and np.isfinite(self.sigma)):
            raise ValueError(f"sigma must be positive, got {self.sigma!r}")


class _Normal:
    """``randn(lam, n)`` for cma, from a generator of the trial's (picklable)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


def sampling_options(rng: np.random.Generator) -> dict[str, object]:
    """cma's options that draw its samples from ``rng`` (a trial's search stream), never
    from numpy's global generator: the trial's, and a probe's that repeats a trial
    (scripts/find_reference.py --draws-of-trial)."""
    return {
        "seed": np.nan,  # cma would seed numpy's global generator: draw from ours
        "randn": _Normal(rng),
    }


class CovarianceMatrixAdaptation:
    """The CMA-ES population and its ask/tell loop, with AFPO's attributes (all aligned
    on the population's slots): ``genomes``, ``ages``, ``qualities``, ``ids``."""

    def __init__(self, config: CMAConfig, rng: np.random.Generator, n_weights: int) -> None:
        cma = optional_import("cma", "search", "search = 'cma-es'")
        self.config = config
        options = {
            "popsize": config.population - 1,
            **sampling_options(rng),
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
        }
        self._es = cma.CMAEvolutionStrategy(np.zeros(n_weights), config.sigma, options)
        n = config.population
        self.genomes = np.zeros((n, n_weights))
        self.ages = np.ones(n, dtype=np.int64)
        self.qualities = np.full(n, np.nan)
        self.ids = np.full(n, -1, dtype=np.int64)
        self._next_id = 0
        self.generation = 0
        self._pending: np.ndarray | None = None
        self._told = False

    @property
    def pending(self) -> np.ndarray | None:
        """Slots of the genomes returned by the last ask() and not yet told."""
        return self._pending

    @property
    def mean(self) -> np.ndarray:
        """The distribution's mean: CMA-ES's answer, evaluated in slot 0."""
        return np.asarray(self._es.mean, dtype=np.float64).copy()

    def ask(self) -> np.ndarray:
        """The mean and the samples of a new generation, ``(population, d)``; the
        previous generation's samples are told to CMA-ES first (by their qualities now)."""
        if self._pending is not None:
            raise AskTellError("ask() was called twice without tell() in between")
        if self._told:
            if np.isnan(self.qualities).any():
                raise AskTellError("every member needs a quality before the next generation")
            # cma minimises; the samples alone rank (the mean was not sampled)
            self._es.tell(list(self.genomes[1:]), list(-self.qualities[1:]))
            self.generation += 1
        samples = np.asarray(self._es.ask(), dtype=np.float64)
        self.genomes = np.vstack([self.mean[None, :], samples])
        n = self.config.population
        self.ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        self.qualities = np.full(n, np.nan)
        self._pending = np.arange(n)
        return self.genomes.copy()

    def tell(self, qualities: np.ndarray) -> None:
        """Give the qualities of the genomes of the last ask(), in the same order."""
        if self._pending is None:
            raise AskTellError("tell() was called without calling ask()")
        values = np.asarray(qualities, dtype=np.float64)
        if values.shape != (len(self._pending),) or not np.isfinite(values).all():
            raise ValueError(
                f"tell() expects {len(self._pending)} finite qualities, got shape {values.shape}"
            )
        self.qualities[self._pending] = values
        self._pending = None
        self._told = True

    def requalify(self, qualities: np.ndarray) -> None:
        """Replace every member's quality (the user model was retrained)."""
        self.qualities = requalified(qualities, self.qualities.shape, self._pending)
