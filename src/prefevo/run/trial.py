"""One trial of a search variant: AFPO with fitness, a user model, or both (section 2).

:class:`Trial` is ask/tell at the generation level: :meth:`Trial.ask` gives the
genomes to simulate, :meth:`Trial.tell` takes their behaviours and finishes the
generation (:meth:`Trial.step` does both), so that :mod:`prefevo.run.lockstep` can step
many trials together and simulate all their robots in one batch. A trial can be
saved and restored at any generation boundary (:meth:`Trial.checkpoint`,
:meth:`Trial.restore`); :func:`prefevo.run.lockstep.run_trial` runs one to the end and
gives its :class:`~prefevo.run.trial_result.TrialResult`. The same config and seed give
the same result bit for bit, resumed or not.

Each generation: AFPO asks for genomes (the whole population at first, then the
offspring and the newcomer); they are simulated; the user sees how high they got
(FS-PPL's stop rule); on the schedule's generations the user is queried while the
user model trains; then every member's quality is (re)computed and told to AFPO.
"""

from __future__ import annotations

import copy
import pickle
import time
from typing import Any

import numpy as np

from prefevo.config import TrialConfig
from prefevo.robot.evaluate import Behaviors, evaluate  # noqa: F401 (read here by tests)
from prefevo.run import checkpoints
from prefevo.run.final_choice import validation_d_ends
from prefevo.run.objectives import PAPER_OBJECTIVES, TrialObjectives
from prefevo.run.offload import IN_PROCESS, Work, simulate_generation
from prefevo.run.trial_result import TrialResult
from prefevo.run.trial_setup import (
    Search,
    final_population,
    make_crowd,
    make_search,
    make_surrogate,
    make_user_model,
    member_slots,
)
from prefevo.run.trial_state import (
    FreshStarts,
    PopulationBehaviors,
    ShownPolicies,
)
from prefevo.run.trial_user import TrialUser
from prefevo.search.afpo import AgeFitnessPareto
from prefevo.search.arena import ArenaGrid, Coverage
from prefevo.search.nsga2 import NSGA2
from prefevo.search.quality_diversity import QualityDiversity
from prefevo.store.records import GenerationRecord
from prefevo.users.base import User
from prefevo.users.oracle import OracleModel
from prefevo.users.preferences import Preference, PreferenceMatrix
from prefevo.users.query import (
    QueryByCommittee,
)
from prefevo.users.registry import LearnedModel
from prefevo.variants import Variant, trial_variant

CHECKPOINT_FORMAT = 1


# Checkpoints written before these moved to prefevo.run.trial_state name them
# prefevo.run.trial._Population and prefevo.run.trial._Shown: pickle finds them by these names.
_Population = PopulationBehaviors
_Shown = ShownPolicies


def trial_streams(seed: int) -> list[np.random.SeedSequence]:
    """A trial's five random streams, spawned from its one seed: the search's, the
    user's, the queries', the user model's and the committee's (fresh starts draw from a
    sixth key of their own: Task.fresh_start_angles)."""
    return np.random.SeedSequence(seed).spawn(5)


def preference_row(ids: list[int], preference: Preference) -> dict[str, int]:
    """A preference as the store keeps it: the policies' ids, and a crowd's member
    (left out for the trial's one user, as every trial stored before crowds had it)."""
    row = {
        "first": ids[preference.first],
        "second": ids[preference.second],
        "answer": preference.answer,
        "generation": preference.generation,
    }
    member = getattr(preference, "member", None)  # preferences pickled before crowds
    if member is not None:
        row["member"] = member
    return row


class Trial(TrialUser):
    """A running trial; see the module docstring (its user's side: TrialUser)."""

    work: Work = IN_PROCESS
    """Where its simulations and its user model's fits run (prefevo.run.offload): in
    the caller's thread, unless it is given worker processes. Never checkpointed."""

    def __init__(self, config: TrialConfig, user: User | None = None, threads: int = 1) -> None:
        self.config = config
        self.variant: Variant = trial_variant(config.variant, config.fs_ppl_prefers)
        self.threads = threads
        seeds = trial_streams(config.seed)
        search_rng, user_rng, query_rng = (np.random.default_rng(s) for s in seeds[:3])
        model_seed = int(seeds[3].generate_state(1)[0])
        committee_seeds = seeds[4].generate_state(config.committee_size)
        self.search: Search = make_search(config, search_rng)
        self._query_rng = query_rng
        self.objectives: TrialObjectives | None = (
            None if tuple(config.objectives) == PAPER_OBJECTIVES else TrialObjectives(config)
        )
        """Where AFPO's objectives are not the paper's: their matrix and novelty's archive."""
        self.coverage = Coverage(ArenaGrid(config.task.arena()))
        """The arena's cells any evaluation's final (x, y) reached."""
        self.population = PopulationBehaviors.empty(member_slots(config))
        self.preferences = PreferenceMatrix()
        self.shown = ShownPolicies()
        self.records: list[GenerationRecord] = []
        self.user_stopped_at: int | None = None
        self.evaluations = 0
        self.cpu_seconds = 0.0
        self.simulation_seconds = 0.0
        """Wall time of this trial's share of the simulations."""
        self.wall_seconds = 0.0
        self.model: LearnedModel | OracleModel | None = None
        self.committee: QueryByCommittee | None = None
        self.user: User | None = None
        self._asked: int | None = None
        """Genomes handed out by ask() and not yet told (None between generations)."""
        self.fresh: FreshStarts | None = (
            FreshStarts.start(config.seed, config.task, member_slots(config))
            if config.task.fresh_starts
            else None
        )
        """Selection that sees new starts (Task.fresh_starts); None for the task's own."""
        self.asked_starts: np.ndarray | None = None
        """The hip start angles of the rows of the last ask, ``(rows, 4)``, where the trial
        chooses its starts (fresh starts); None: the task's own (evaluate's default)."""
        if not self.variant.uses_user:
            if user is not None:
                raise ValueError("the fs variant takes no user")
            return
        self.model, self.committee = make_user_model(
            config, self.variant, model_seed, committee_seeds
        )
        if user is None and config.crowd:
            user = make_crowd(config, self.variant, seeds[1])
        elif user is None:
            user = make_surrogate(config, self.variant, user_rng)
        self.user = user

    # --- the loop ---------------------------------------------------------------------

    @property
    def generation(self) -> int:
        """Generations completed."""
        return len(self.records)

    @property
    def done(self) -> bool:
        if self.generation >= self.config.generations:
            return True
        runs = getattr(self.config, "evaluations", None)  # configs pickled before it
        if runs is not None and self.evaluations >= runs:
            return True
        budget = self.config.cpu_seconds
        return budget is not None and self.cpu_seconds >= budget

    def ask(self) -> np.ndarray:
        """The genomes to simulate this generation, ``(n, 40)``: the whole population at
        first, then the offspring and the newcomer. Hand their behaviours to :meth:`tell`."""
        if self.done:
            raise RuntimeError("the trial's budget is spent")
        if self._asked is not None:
            raise RuntimeError("ask() was called twice without tell()")
        cpu, wall = time.process_time(), time.perf_counter()
        genomes = self.search.ask()
        if self.fresh is not None:
            # fresh starts: every member alive (at an epoch's first generation) or the
            # newcomers, each once per start: rows of the same member are consecutive
            # (NSGA-II: its parents too, each epoch; Mouret and Doncieux's noisy setting)
            assert self.search.pending is not None
            members = member_slots(self.config)
            slots = self.fresh.slots(self.generation, self.search.pending, members)
            self.fresh.asked = slots
            genomes = np.repeat(self.search.genomes[slots], self.fresh.runs, axis=0)
            self.asked_starts = self.fresh.angles(self.config.task, self.generation, len(slots))
        self._asked = genomes.shape[0]
        self.cpu_seconds += time.process_time() - cpu
        self.wall_seconds += time.perf_counter() - wall
        return genomes

    def tell(
        self, behaviors: Behaviors, simulation_seconds: tuple[float, float] = (0.0, 0.0)
    ) -> GenerationRecord:
        """Finish the generation with the behaviours of the genomes :meth:`ask` gave, in
        their order: the user, the user model, the qualities, AFPO. Returns its record.

        ``simulation_seconds``: the (CPU, wall) time their simulation took, counted into
        the trial's budget (a lockstep driver gives each trial its share).
        """
        if self._asked is None:
            raise RuntimeError("tell() was called without calling ask()")
        if len(behaviors) != self._asked:
            raise ValueError(
                f"tell() needs the behaviours of the {self._asked} genomes ask() gave, "
                f"got {len(behaviors)}"
            )
        cpu, wall = time.process_time(), time.perf_counter()
        self._asked = None
        self.asked_starts = None
        generation = self.generation
        pending = self.search.pending
        assert pending is not None
        self.evaluations += len(behaviors)
        self.coverage.add(behaviors.position_end)  # every run, fresh starts' each one
        slots, seen = pending, behaviors
        if self.fresh is not None:
            assert self.fresh.asked is not None
            slots, self.fresh.asked = self.fresh.asked, None
            behaviors, seen = self.fresh.told(slots, pending, behaviors)
        self.population.update(slots, behaviors)
        retrained = False
        if self.user is not None:
            retrained = self._stop_at_budget(generation)  # every quality changes with it
            if self.config.stop_rule == "any":
                answering = self.user_answering
                self._observe(seen.max_y, generation)
                # a stop outside a query round changes the handover's and the relay's
                # qualities of every member, not only of this generation's newcomers
                retrained = retrained or (answering and not self.user_answering)
            if self.user_answering and self._round_due(generation):
                self._query_round(generation)
                retrained = True
        qualities, scores = self._qualities()
        if self.objectives is not None:
            # novelty moves with the population and the archive: every member anew
            told = self.objectives.matrix(self.population, pending, qualities, scores)
            # the config's: objectives need AFPO or NSGA-II
            assert isinstance(self.search, AgeFitnessPareto | NSGA2)
            self.search.tell(told[pending])
            self.search.requalify(told)
        elif isinstance(self.search, QualityDiversity):
            self.search.tell(
                qualities[pending],
                self.population.position_end[pending],
                self.population.d_end[pending],
                # the user is shown elites, each as it was when it entered the archive
                kept=None if self.user is None else self._seen_members(pending),
            )
            if retrained:
                self.search.requalify(qualities)
        else:
            assert not isinstance(self.search, QualityDiversity)
            self.search.tell(qualities[pending])
            if retrained or len(slots) != len(pending):
                # retrained: no stale scores stay in the population; fresh starts: every
                # member re-run has a new estimate
                self.search.requalify(qualities)
        best_d_end, best_id = self._best_d_end()
        record = GenerationRecord(
            generation=generation,
            best_d_end=best_d_end,
            best_d_edge=float(self.population.d_edge.min()),
            highest_y=float(self.population.max_y.max()),
            best_fitness=float(self.population.fitness.max()),
            best_model_score=None if scores is None else float(scores.max()),
            best_quality=float(qualities.max()),
            preferences=len(self.preferences.history),
            user_active=self.user_answering,
            evaluations=self.evaluations,
            best_d_end_genome_id=best_id,
        )
        self.records.append(record)
        self.cpu_seconds += time.process_time() - cpu + simulation_seconds[0]
        self.wall_seconds += time.perf_counter() - wall + simulation_seconds[1]
        self.simulation_seconds += simulation_seconds[1]
        return record

    def _best_d_end(self) -> tuple[float, int]:
        """The smallest dEnd among the candidates for the trial's final robot, and its
        genome's id (prefevo.run.trial_setup.final_population)."""
        final = self.final_population()
        best = int(np.argmin(final["d_end"]))
        return float(final["d_end"][best]), int(final["ids"][best])

    def final_population(self) -> dict[str, np.ndarray]:
        """The trial's final population (prefevo.run.trial_setup.final_population)."""
        return final_population(self.search, self.population, self.config.population)

    def forget_ask(self) -> None:
        """Drop the genomes :meth:`ask` gave without telling their behaviours (their
        generation failed), so that the trial stands between generations again."""
        self._asked = None

    def step(self) -> GenerationRecord:
        """Run one generation alone (:meth:`ask`, simulate, :meth:`tell`)."""
        genomes = self.ask()
        behaviors, cpu, wall = self.work.run(
            simulate_generation,
            genomes,
            self.config.task,
            self.config.robot,
            self.threads,
            self.asked_starts,
        )
        return self.tell(behaviors, (cpu, wall))

    # --- results and checkpoints ------------------------------------------------------

    def result(self) -> TrialResult:
        ids = self.shown.ids
        final = self.final_population()
        choice: dict[str, Any] = {}
        cpu_choosing = 0.0
        if self.config.final_choice_starts:
            cpu = time.process_time()
            starts = self.config.final_choice_starts
            means = validation_d_ends(
                final["genomes"], self.config.task, self.config.robot, starts, threads=self.threads
            ).mean(axis=1)
            cpu_choosing = time.process_time() - cpu
            choice = {
                "final_choice": int(np.argmin(means)),
                "final_choice_d_end": [float(m) for m in means],
                "final_choice_runs": len(means) * starts,
            }
        return TrialResult(
            config=self.config,
            records=list(self.records),
            preferences=[preference_row(ids, p) for p in self.preferences.history],
            user_stopped_at=self.user_stopped_at,
            final_genomes=final["genomes"],
            final_ages=final["ages"],
            final_qualities=final["qualities"],
            final_ids=final["ids"],
            final_d_end=final["d_end"],
            user_model=None if self.model is None else pickle.dumps(self.model),
            cpu_seconds=self.cpu_seconds + cpu_choosing,
            wall_seconds=self.wall_seconds,
            simulation_seconds=self.simulation_seconds,
            coverage=self.coverage.cells,
            archive_size=None if self.objectives is None else self.objectives.archive_size,
            **choice,
        )

    def model_state(self) -> Any:
        """A copy of the user model (and its committee) as it is now; give it back
        with :meth:`restore_model_state`. The web page's look-ahead lines train on
        copies and take the live line's model when it was the one the person saw."""
        return copy.deepcopy((self.model, self.committee))

    def restore_model_state(self, state: Any) -> None:
        """Take a copy of the user model made by :meth:`model_state`."""
        self.model, self.committee = copy.deepcopy(state)

    def checkpoint(self) -> bytes:
        """Everything needed to continue this trial exactly, as bytes."""
        if self._asked is not None:
            raise RuntimeError("a trial is checkpointed between generations, not after ask()")
        state = {
            "format": CHECKPOINT_FORMAT,
            "config": self.config.model_dump(mode="json"),
            "trial": {
                k: v for k, v in self.__dict__.items() if k not in ("config", "variant", "work")
            },
        }
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @classmethod
    def restore(cls, blob: bytes, config: TrialConfig) -> Trial:
        """A trial continued from :meth:`checkpoint` (``config`` must be the same)."""
        state = checkpoints.loads(blob)  # whatever module paths it names
        if state.get("format") != CHECKPOINT_FORMAT:
            raise ValueError("checkpoint written by an incompatible version of prefevo")
        if state["config"] != config.model_dump(mode="json"):
            raise ValueError("checkpoint belongs to a different trial configuration")
        trial = cls.__new__(cls)
        trial.config = config
        trial.variant = trial_variant(config.variant, config.fs_ppl_prefers)
        trial._asked = None  # checkpoints of earlier versions lack these
        trial.simulation_seconds = 0.0
        trial.fresh = None
        trial.asked_starts = None
        trial.objectives = None
        trial.coverage = Coverage(ArenaGrid(config.task.arena()))  # from here on, where
        trial.__dict__.update(state["trial"])  # a checkpoint predates coverage
        return trial
