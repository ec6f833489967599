"""Quality-diversity searches on pyribs, behind the same ask/tell seam as AFPO and CMA-ES.

Beyond the paper, the field's answers to deception that keep many solutions at once
(extra ``qd``: pyribs, ``ribs``): each generation a batch of ``population`` new genomes
is asked, simulated, and told with its quality (the variant's: fitness, the user
model's score, or both) and its measures (the torso's (x, y) at T); an archive keeps
the elites.

* ``map-elites`` (Mouret and Clune 2015): a grid over the arena (prefevo.search.arena),
  one elite a cell, Gaussian mutation of elites drawn at random.
* ``cma-mae`` (Fontaine and Nikolaidis 2023): CMA-ES emitters ranked by improvement over
  a threshold that each cell learns with ``learning_rate``; the elites are kept in a
  second grid, the result archive.
* ``local-competition`` (Lehman and Stanley 2011b, novelty search with local
  competition): pyribs' ProximityArchive, which admits a solution novel enough against
  its ``k`` nearest neighbours and lets one replace its nearest neighbour by a higher
  quality; Gaussian mutation of its members; a grid result archive.

The first batch is the trial's own random genomes (the population AFPO starts from).
Each elite keeps the genome id and the dEnd it had when it entered (pyribs' extra
fields), so that the trial's final population is the result archive's ``population``
best elites by quality and its final robot, as every trial's, the one of them nearest
the light (TrialResult.final_best_genome). Where the trial has a user, the user is shown
archive members: a query round (section 2.2) chooses from those same elites,
not from the batch, each shown as it was when it entered (what the trial hands
:meth:`QualityDiversity.tell` to keep beside it, ``kept``, while it stays in the result
archive); generation 0's round finds the archive empty (the batch enters it after the
round), so the first pair waits for two elites (prefevo.run.trial_user). A retrained
user model rescales the batch (:meth:`QualityDiversity.requalify`); the elites keep the
quality they entered with, as pyribs' archives do. Every random draw comes from seeds
spawned from the trial's search stream, so that the same seed gives the same bits,
resumed or not (the scheduler, and what is kept beside the elites, are pickled with the
trial's checkpoint).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from prefevo.extras import optional_import
from prefevo.search.afpo import AskTellError, requalified
from prefevo.search.arena import Bounds
from prefevo.vocabulary import QD_SEARCHES

"""The quality-diversity searches (TrialConfig.search)."""


@dataclass(frozen=True)
class QDConfig:
    """A quality-diversity search's settings."""

    algorithm: str
    """One of :data:`QD_SEARCHES`."""
    bounds: Bounds
    """The grid's (and the result archive's) ((x_low, x_high), (y_low, y_high))."""
    population: int = 23
    """Genomes asked a generation (the batch)."""
    cells: tuple[int, int] = (20, 20)
    sigma: float = 0.2
    """Gaussian mutation's standard deviation (map-elites, local-competition), or the
    emitter's initial step size (cma-mae)."""
    learning_rate: float = 0.01
    """CMA-MAE's archive learning rate (alpha); ignored by the others."""
    k: int = 15
    """Local competition's nearest neighbours."""
    novelty_threshold: float = 1.0
    """Local competition's archive threshold, in metres."""
    reevaluated: int = 0
    """map-elites only: elites run again each generation, in the batch's last slots
    (0: the naive archive). Under noisy evaluation (fresh starts) an elite's quality is
    one draw, and the archive keeps the luckiest (Flageat and Cully 2023); re-run on
    the generation's starts, an elite is kept at its latest value, and may lose its
    cell or move to another. The elites run longest ago go first, in turn."""

    def __post_init__(self) -> None:
        if self.algorithm not in QD_SEARCHES:
            raise ValueError(
                f"unknown quality-diversity search {self.algorithm!r}; "
                f"choose one of {', '.join(QD_SEARCHES)}"
            )
        if not isinstance(self.population, int) or self.population < 2:
            raise ValueError(f"population must be an integer >= 2, got {self.population!r}")
        if not (self.sigma > 0.0 and np.isfinite(self.sigma)):
            raise ValueError(f"sigma must be positive, got {self.sigma!r}")
        if not 0.0 < self.learning_rate <= 1.0:
            raise ValueError(f"learning_rate must be in (0, 1], got {self.learning_rate!r}")
        if not isinstance(self.k, int) or self.k < 1:
            raise ValueError(f"k must be an integer >= 1, got {self.k!r}")
        if not (self.novelty_threshold > 0.0 and np.isfinite(self.novelty_threshold)):
            raise ValueError(f"novelty_threshold must be positive, got {self.novelty_threshold!r}")
        if not isinstance(self.reevaluated, int) or not 0 <= self.reevaluated < self.population:
            raise ValueError(
                f"reevaluated must be an integer in [0, {self.population}), "
                f"got {self.reevaluated!r}"
            )
        if self.reevaluated and self.algorithm != "map-elites":
            raise ValueError("reevaluated elites need algorithm = 'map-elites'")


_EXTRA_FIELDS = {"d_end": ((), np.float64), "genome_id": ((), np.int64)}
"""What each elite keeps beside its genome, quality and measures."""
_EVALUATED_AT = {"evaluated_at": ((), np.int64)}
"""And, where elites are re-run, the generation of its latest run."""


class QualityDiversity:
    """A pyribs scheduler with AFPO's attributes (aligned on the batch's slots):
    ``genomes``, ``ages`` (all 1: every member is new), ``qualities``, ``ids``."""

    def __init__(
        self, config: QDConfig, rng: np.random.Generator, initial_genomes: np.ndarray
    ) -> None:
        ribs_archives = optional_import("ribs.archives", "qd", f"search = {config.algorithm!r}")
        ribs_emitters = optional_import("ribs.emitters", "qd", f"search = {config.algorithm!r}")
        ribs_schedulers = optional_import("ribs.schedulers", "qd", f"search = {config.algorithm!r}")
        self.config = config
        initial = np.asarray(initial_genomes, dtype=np.float64)
        n_weights = initial.shape[1]
        seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=3)]
        fields = {**_EXTRA_FIELDS, **(_EVALUATED_AT if config.reevaluated else {})}
        new_per_batch = config.population - config.reevaluated

        def grid(seed: int, **options: Any) -> Any:
            return ribs_archives.GridArchive(
                solution_dim=n_weights,
                dims=list(config.cells),
                ranges=[tuple(b) for b in config.bounds],
                seed=seed,
                extra_fields=fields,
                **options,
            )

        result_archive = None
        if config.algorithm == "map-elites":
            archive = grid(seeds[0])
        elif config.algorithm == "cma-mae":
            # qualities lie in [0, 1]: a cell's threshold starts at the lowest
            archive = grid(seeds[0], learning_rate=config.learning_rate, threshold_min=0.0)
            result_archive = grid(seeds[1])
        else:
            archive = ribs_archives.ProximityArchive(
                solution_dim=n_weights,
                measure_dim=2,
                k_neighbors=config.k,
                novelty_threshold=config.novelty_threshold,
                local_competition=True,
                seed=seeds[0],
                extra_fields=_EXTRA_FIELDS,
            )
            result_archive = grid(seeds[1])
        if config.algorithm == "cma-mae":
            emitter = ribs_emitters.EvolutionStrategyEmitter(
                archive,
                x0=np.zeros(n_weights),
                sigma0=config.sigma,
                ranker="imp",
                selection_rule="mu",
                restart_rule="basic",
                batch_size=config.population,
                seed=seeds[2],
            )
        else:
            emitter = ribs_emitters.GaussianEmitter(
                archive,
                sigma=config.sigma,
                initial_solutions=initial[:new_per_batch],
                batch_size=new_per_batch,
                seed=seeds[2],
            )
        first_apart = config.algorithm == "cma-mae" or config.reevaluated > 0
        self._first_batch: np.ndarray | None = (
            initial[: config.population].copy() if first_apart else None
        )
        """CMA-MAE's emitter samples around x0: its first batch is the trial's own
        genomes instead, told to the archive (their elites seed the grid) but not to the
        emitter, whose distribution they were not drawn from. So too where elites are
        re-run: the first batch is the whole population, with no elite yet to re-run."""
        self._reevaluating: np.ndarray | None = None
        """The genome id of the elite each re-run slot runs, while the batch is pending."""
        self.scheduler = ribs_schedulers.Scheduler(archive, [emitter], result_archive)
        n = config.population
        self.genomes = np.zeros((n, n_weights))
        self.ages = np.ones(n, dtype=np.int64)
        self.qualities = np.full(n, np.nan)
        self.ids = np.full(n, -1, dtype=np.int64)
        self._next_id = 0
        self.generation = 0
        self._pending: np.ndarray | None = None
        self.kept: dict[int, Any] = {}
        """What the trial keeps beside each elite of the result archive, by genome id
        (what its user would be shown of it: given to :meth:`tell` with the batch);
        empty where the trial keeps nothing (no user)."""

    def __setstate__(self, state: dict[str, Any]) -> None:
        # searches pickled before ``kept`` kept nothing beside their elites
        self.__dict__.update({"kept": {}, **state})

    @property
    def pending(self) -> np.ndarray | None:
        """Slots of the genomes returned by the last ask() and not yet told."""
        return self._pending

    @property
    def result_archive(self) -> Any:
        """The archive of the elites (CMA-MAE's and local competition's second grid)."""
        return self.scheduler.result_archive

    def ask(self) -> np.ndarray:
        """A new batch, ``(population, d)``."""
        if self._pending is not None:
            raise AskTellError("ask() was called twice without tell() in between")
        if self._first_batch is not None:
            batch = self._first_batch
        else:
            batch = np.asarray(self.scheduler.ask(), dtype=np.float64)
            if self.config.reevaluated:
                batch = np.concatenate([batch, self._elites_to_rerun()])
        self.genomes = batch.copy()
        n = batch.shape[0]
        self.ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        self.ages = np.ones(n, dtype=np.int64)
        self.qualities = np.full(n, np.nan)
        self._pending = np.arange(n)
        return batch.copy()

    def tell(
        self,
        qualities: np.ndarray,
        measures: np.ndarray,
        d_end: np.ndarray,
        kept: Sequence[Any] | None = None,
    ) -> None:
        """The batch's qualities ``(n,)`` (higher is better), measures ``(n, 2)`` (the
        torso's final (x, y)) and dEnds ``(n,)``, in the order ask() gave them; ``kept``:
        what to keep beside each of them while it is an elite of the result archive
        (:attr:`kept`; None: nothing)."""
        if self._pending is None:
            raise AskTellError("tell() was called without calling ask()")
        n = len(self._pending)
        values = np.asarray(qualities, dtype=np.float64)
        points = np.asarray(measures, dtype=np.float64)
        ends = np.asarray(d_end, dtype=np.float64)
        if values.shape != (n,) or not np.isfinite(values).all():
            raise ValueError(f"tell() expects {n} finite qualities, got shape {values.shape}")
        if points.shape != (n, 2) or not np.isfinite(points).all():
            raise ValueError(
                f"tell() expects finite measures of shape ({n}, 2), got {points.shape}"
            )
        if kept is not None and len(kept) != n:
            raise ValueError(f"tell() expects {n} kept values, got {len(kept)}")
        fields = {"d_end": ends, "genome_id": self.ids.copy()}
        if self.config.reevaluated:
            fields["evaluated_at"] = np.full(n, self.generation, dtype=np.int64)
        if self._first_batch is not None:
            # the trial's own genomes, into the archives only (the emitter did not draw them)
            self.scheduler.archive.add(self.genomes, values, points, **fields)
            if self.scheduler.result_archive is not self.scheduler.archive:
                self.scheduler.result_archive.add(self.genomes, values, points, **fields)
            self._first_batch = None
        elif self._reevaluating is not None:
            new = n - len(self._reevaluating)
            self.scheduler.tell(
                values[:new], points[:new], **{key: v[:new] for key, v in fields.items()}
            )
            self._rebuild(values[new:], points[new:], {key: v[new:] for key, v in fields.items()})
        else:
            self.scheduler.tell(values, points, **fields)
        if kept is not None:
            self._keep(kept)
        self.qualities = values.copy()
        self._pending = None
        self.generation += 1

    def _keep(self, kept: Sequence[Any]) -> None:
        """Keep ``kept`` beside the batch's genomes, and forget what was kept beside
        genomes no longer in the result archive: the elites are the only members ever
        shown, and one that left the result archive never enters it again (a re-run
        elite re-enters under its re-run's id, the batch's)."""
        self.kept.update(zip((int(i) for i in self.ids), kept, strict=True))
        present = {int(i) for i in np.asarray(self.result_archive.data()["genome_id"])}
        self.kept = {key: value for key, value in self.kept.items() if key in present}

    def _elites_to_rerun(self) -> np.ndarray:
        """The genomes of the ``reevaluated`` elites run longest ago (ties: the lower
        genome id), in turn; an archive of fewer elites runs some of them twice."""
        data = self.scheduler.archive.data()
        order = np.lexsort((np.asarray(data["genome_id"]), np.asarray(data["evaluated_at"])))
        chosen = np.resize(order, self.config.reevaluated)
        self._reevaluating = np.asarray(data["genome_id"])[chosen]
        return np.asarray(data["solution"], dtype=np.float64)[chosen]

    def _rebuild(
        self, values: np.ndarray, points: np.ndarray, fields: dict[str, np.ndarray]
    ) -> None:
        """The archive with the re-run elites at their new values: every other elite as
        it was, then each re-run one at the mean of this generation's runs of it (under
        its first run's id), competing for the cell its new measures fall in. An elite
        that a newcomer displaced meanwhile competes the same way."""
        assert self._reevaluating is not None
        rerun_of = self._reevaluating  # the elite each re-run slot ran, by genome id
        archive = self.scheduler.archive
        data = {key: np.asarray(value) for key, value in archive.data().items()}
        elites, first = np.unique(rerun_of, return_index=True)
        kept = ~np.isin(data["genome_id"], elites)
        archive.clear()
        if kept.any():
            archive.add(
                data["solution"][kept],
                data["objective"][kept],
                data["measures"][kept],
                **{key: data[key][kept] for key in fields},
            )
        runs = [rerun_of == elite for elite in elites]
        archive.add(
            self.genomes[len(self.genomes) - len(rerun_of) :][first],
            np.asarray([values[r].mean() for r in runs]),
            np.asarray([points[r].mean(axis=0) for r in runs]),
            d_end=np.asarray([fields["d_end"][r].mean() for r in runs]),
            genome_id=fields["genome_id"][first],
            evaluated_at=fields["evaluated_at"][first],
        )
        self._reevaluating = None

    def requalify(self, qualities: np.ndarray) -> None:
        """Replace the batch's qualities (the user model was retrained); the elites keep
        the quality they entered the archive with."""
        self.qualities = requalified(qualities, self.qualities.shape, self._pending)

    def elites(self, n: int) -> dict[str, np.ndarray]:
        """The result archive's ``n`` best elites by quality (fewer if it holds fewer):
        ``genomes`` ``(m, d)``, ``qualities``, ``d_end``, ``ids``, ``measures``."""
        data = self.result_archive.data()
        order = np.argsort(-np.asarray(data["objective"]), kind="stable")[:n]
        return {
            "genomes": np.asarray(data["solution"])[order],
            "qualities": np.asarray(data["objective"])[order],
            "d_end": np.asarray(data["d_end"])[order],
            "ids": np.asarray(data["genome_id"])[order],
            "measures": np.asarray(data["measures"])[order],
        }

    @property
    def filled_cells(self) -> int:
        """Cells of the result archive's grid that hold an elite."""
        return int(len(self.result_archive))
