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
from functools import partial
from typing import Any

import numpy as np

from prefevo.config import TrialConfig
from prefevo.robot.controller import random_genomes
from prefevo.robot.evaluate import Behaviors, evaluate
from prefevo.run import checkpoints
from prefevo.run.objectives import PAPER_OBJECTIVES, TrialObjectives, min_replaced
from prefevo.run.trial_result import TrialResult
from prefevo.run.trial_state import (
    FreshStarts,
    PopulationBehaviors,
    ShownPolicies,
    fs_ppl_quality,
)
from prefevo.search.afpo import AgeFitnessPareto, SearchConfig
from prefevo.search.arena import ArenaGrid, Coverage
from prefevo.search.cmaes import CMAConfig, CovarianceMatrixAdaptation
from prefevo.search.quality_diversity import QD_SEARCHES, QDConfig, QualityDiversity
from prefevo.store.records import GenerationRecord
from prefevo.users.base import User
from prefevo.users.ensemble import EnsembleUserModel
from prefevo.users.gp import GaussianProcessUserModel
from prefevo.users.model import ORACLE, UserModel, UserModelConfig, features
from prefevo.users.oracle import OracleModel
from prefevo.users.preferences import PreferenceMatrix, pairs_for_new_policy
from prefevo.users.query import (
    HighestPredictedScore,
    QueryByCommittee,
    RandomUnseen,
    UncertainAmongBest,
)
from prefevo.users.registry import LearnedModel, learned_model
from prefevo.users.surrogate import SurrogateConfig, SurrogateUser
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


class Trial:
    """A running trial; see the module docstring."""

    def __init__(self, config: TrialConfig, user: User | None = None, threads: int = 1) -> None:
        self.config = config
        self.variant: Variant = trial_variant(config.variant, config.fs_ppl_prefers)
        self.threads = threads
        seeds = trial_streams(config.seed)
        search_rng, user_rng, query_rng = (np.random.default_rng(s) for s in seeds[:3])
        model_seed = int(seeds[3].generate_state(1)[0])
        committee_seeds = seeds[4].generate_state(config.committee_size)
        self.search: AgeFitnessPareto | CovarianceMatrixAdaptation | QualityDiversity
        if config.search in QD_SEARCHES:
            first = random_genomes(search_rng, config.population, config.robot.n_weights)
            self.search = QualityDiversity(
                QDConfig(
                    config.search,
                    config.task.arena(),
                    config.population,
                    cells=(config.qd.cells[0], config.qd.cells[1]),
                    sigma=config.qd.sigma,
                    learning_rate=config.qd.learning_rate,
                    k=config.qd.k,
                    novelty_threshold=config.qd.novelty_threshold,
                ),
                search_rng,
                first,
            )
        elif config.search == "cma-es":
            self.search = CovarianceMatrixAdaptation(
                CMAConfig(config.population, config.cma_sigma),
                search_rng,
                config.robot.n_weights,
            )
        else:
            self.search = AgeFitnessPareto(
                SearchConfig(
                    config.population,
                    config.mutation_rate,
                    config.mutation_sigma,
                    objectives=len(config.objectives),
                    min_replaced=min_replaced(config),
                ),
                search_rng,
                partial(random_genomes, n_weights=config.robot.n_weights),
            )
        self._query_rng = query_rng
        self.objectives: TrialObjectives | None = (
            None if tuple(config.objectives) == PAPER_OBJECTIVES else TrialObjectives(config)
        )
        """Where AFPO's objectives are not the paper's: their matrix and novelty's archive."""
        self.coverage = Coverage(ArenaGrid(config.task.arena()))
        """The arena's cells any evaluation's final (x, y) reached."""
        self.population = PopulationBehaviors.empty(config.population)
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
            FreshStarts.start(config.seed, config.task, config.population)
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
        if config.user_model == ORACLE:
            assert self.variant.surrogate_rule is not None
            self.model = OracleModel(
                self.variant.surrogate_rule, config.oracle_noise, model_seed, config.oracle_reads
            )
        else:
            model_config = UserModelConfig(
                condition=config.user_model,
                hidden=config.hidden,
                learning_rate=config.learning_rate,
                standardize=config.standardize_inputs,
            )
            learner = learned_model(model_config, model_seed)
            self.model = learner
            if config.query_strategy == "committee":
                members = [learned_model(model_config, int(s)) for s in committee_seeds[1:]]
                self.committee = QueryByCommittee(learner, members)
        if user is None:
            assert self.variant.surrogate_rule is not None
            user = SurrogateUser(
                self.variant.surrogate_rule,
                SurrogateConfig(config.noise, config.latency, config.fatigue),
                user_rng,
                stop_above_y=config.task.cleared_y
                if self.variant.user_stops_past_barrier
                else None,
                passes_needed=config.stop_after_passes,
            )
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
            assert self.search.pending is not None
            slots = self.fresh.slots(self.generation, self.search.pending, self.config.population)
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
            if self.user_answering and generation % self.config.query_interval == 0:
                self._query_round(generation)
                retrained = True
        qualities, scores = self._qualities()
        if self.objectives is not None:
            # novelty moves with the population and the archive: every member anew
            told = self.objectives.matrix(self.population, pending, qualities, scores)
            assert isinstance(self.search, AgeFitnessPareto)  # the config's: objectives need it
            self.search.tell(told[pending])
            self.search.requalify(told)
        elif isinstance(self.search, QualityDiversity):
            self.search.tell(
                qualities[pending],
                self.population.position_end[pending],
                self.population.d_end[pending],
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
        genome's id: the population's, or a quality-diversity search's best elites."""
        if isinstance(self.search, QualityDiversity):
            pool = self.search.elites(self.config.population)
            best = int(np.argmin(pool["d_end"]))
            return float(pool["d_end"][best]), int(pool["ids"][best])
        best = int(np.argmin(self.population.d_end))
        return float(self.population.d_end[best]), int(self.search.ids[best])

    def final_population(self) -> dict[str, np.ndarray]:
        """The trial's final population: its search's members, or a quality-diversity
        search's ``population`` best elites by quality (from which the final robot is,
        as for every trial, the one nearest the light: TrialResult.final_best_genome)."""
        if isinstance(self.search, QualityDiversity):
            pool = self.search.elites(self.config.population)
            return {
                "genomes": pool["genomes"],
                "ages": np.ones(len(pool["ids"]), dtype=np.int64),
                "qualities": pool["qualities"],
                "ids": pool["ids"],
                "d_end": pool["d_end"],
            }
        return {
            "genomes": self.search.genomes.copy(),
            "ages": self.search.ages.copy(),
            "qualities": self.search.qualities.copy(),
            "ids": self.search.ids.copy(),
            "d_end": self.population.d_end.copy(),
        }

    def forget_ask(self) -> None:
        """Drop the genomes :meth:`ask` gave without telling their behaviours (their
        generation failed), so that the trial stands between generations again."""
        self._asked = None

    def step(self) -> GenerationRecord:
        """Run one generation alone (:meth:`ask`, simulate, :meth:`tell`)."""
        genomes = self.ask()
        cpu, wall = time.process_time(), time.perf_counter()
        behaviors = evaluate(
            genomes,
            self.config.task,
            self.config.robot,
            threads=self.threads,
            hip_angles=self.asked_starts,
        )
        spent = (time.process_time() - cpu, time.perf_counter() - wall)
        return self.tell(behaviors, spent)

    @property
    def user_answering(self) -> bool:
        """Whether the user still answers: stopped neither by its own rule nor by the
        trial's fixed budget (``stop_at_generation``)."""
        return bool(self.user is not None and self.user.active and self.user_stopped_at is None)

    def _stop_at_budget(self, generation: int) -> bool:
        """``stop_at_generation``: FS-PPL's user stops at that generation, whatever it
        saw. Whether it stopped now."""
        at = getattr(self.config, "stop_at_generation", None)  # configs pickled before it
        if at is None or not self.variant.user_stops_past_barrier or generation < at:
            return False
        if not self.user_answering:
            return False
        self.user_stopped_at = generation
        return True

    def _observe(self, max_y: np.ndarray, generation: int) -> None:
        assert self.user is not None
        if self.user_stopped_at is not None and self.user.active:
            return  # the budget stopped it: what it would have seen no longer counts
        was_active = self.user.active
        self.user.observe(max_y)
        if was_active and not self.user.active:
            self.user_stopped_at = generation

    def _features(self, behaviors: Behaviors) -> np.ndarray:
        assert self.variant.model_inputs is not None
        return features(behaviors, self.variant.model_inputs, self.config.user_model)

    @property
    def seen(self) -> PopulationBehaviors:
        """The population as the user sees it: what quality sees, or under fresh starts
        each member's latest evaluation's first run (a person watches one walk)."""
        return self.population if self.fresh is None else self.fresh.first_runs

    def _qualities(self) -> tuple[np.ndarray, np.ndarray | None]:
        fitness = self.population.fitness
        if self.model is None:
            return fitness.copy(), None
        # the model scores what the user would be shown, or (fresh_score = "estimate")
        # the member's estimate over its runs, as fitness does (tasks pickled before
        # fresh_score: the shown run)
        by_estimate = getattr(self.config.task, "fresh_score", "shown") == "estimate"
        scores = self._predict((self.population if by_estimate else self.seen).as_behaviors())
        if self.variant.uses_fitness:
            handover = self._handover_score() if self.config.combine == "handover" else None
            quality = fs_ppl_quality(
                fitness,
                scores,
                self.config.combine,
                handover,
                user_stopped=self.user_stopped_at is not None,
            )
            return quality, scores
        return scores, scores

    def _handover_score(self) -> float | None:
        """s* of ``combine = "handover"``: once the user has stopped, the model's highest
        score of the shown policies that got past the barrier (of every shown policy
        where none did, as the ``any`` stop rule allows); None while the user answers.
        The model no longer changes then, so s* does not either."""
        if self.user_stopped_at is None or not self.shown.policies:
            return None
        rows = self.shown.past(self.config.task.cleared_y) or list(range(len(self.shown.ids)))
        shown = self.shown.policies
        if isinstance(self.model, OracleModel):
            scores = self.model.predict(
                np.array([shown[i].d_edge for i in rows]), np.array([shown[i].d_end for i in rows])
            )
        else:
            scores = self._model().predict(np.array([self.shown.inputs[i] for i in rows]))
        best = float(np.clip(scores, 0.0, 1.0).max())
        return best if best > 0.0 else None  # a model scoring them all 0 hands nothing over

    def _predict(self, behaviors: Behaviors) -> np.ndarray:
        """The user model's score of each policy (the oracle reads what the robots did)."""
        if isinstance(self.model, OracleModel):
            return self.model.predict(behaviors.d_edge, behaviors.d_end)
        return self._model().predict(self._features(behaviors))

    # --- queries (section 2.2) --------------------------------------------------------

    def _show(self, slot: int) -> int:
        """Show the member in ``slot`` to the user: a new row of P."""
        key, genome = int(self.search.ids[slot]), self.search.genomes[slot]
        inputs = self._features(self.seen.as_behaviors().take([slot]))[0]
        start = None if self.fresh is None else self.fresh.shown_start(slot)
        self.shown.add(self.seen.policy(slot, key, genome, start), inputs)
        return self.preferences.add(key)

    def _after_answer(self, first_row: int, second_row: int, generation: int) -> None:
        if self.config.stop_rule == "shown":
            # the user has now watched both robots of the pair: one look at each robot
            # watched for the first time, in the order shown (a streak counts robots)
            earlier = self.preferences.history[:-1]  # the pair just answered is the last
            watched = {row for p in earlier for row in (p.first, p.second)}
            for row in sorted({first_row, second_row} - watched):
                self._observe(np.array([self.shown.policies[row].max_y]), generation)
                if self.user_stopped_at is not None:
                    return

    def _train(self, iterations: int, rows: int) -> None:
        """Backpropagation on the first ``rows`` shown policies and their scores c."""
        assert self.model is not None
        if rows < 2 or iterations < 1:
            return  # one policy has no rank yet
        # eq. 4 over the first rows alone: while the user considers a pair, the policy
        # just shown has no answer yet and no rank
        c = self.preferences.scores(rows)
        if isinstance(self.model, OracleModel):  # a perfect fit at once, however long
            shown = self.shown.policies[:rows]
            self.model.fit(
                np.array([p.d_edge for p in shown]), np.array([p.d_end for p in shown]), c
            )
            return
        x = np.array(self.shown.inputs[:rows])
        self.model.train(x, c, iterations)
        if self.committee is not None:
            self.committee.train(x, c, iterations)

    def _ask(self, first_row: int, second_row: int, generation: int, trained_rows: int) -> None:
        assert self.user is not None
        if not self.user_answering:
            return  # the user stopped answering during this round
        pending = self.user.request(self.shown.policies[first_row], self.shown.policies[second_row])
        trained = 0
        while (answer := pending.poll(trained)) is None:
            # the model trains while the user considers the pair (section 2.2.1)
            self._train(self.config.train_burst, trained_rows)
            trained = self.config.train_burst
        self.preferences.record(first_row, second_row, answer, generation)
        self._after_answer(first_row, second_row, generation)

    def _query_round(self, generation: int) -> None:
        if len(self.preferences) == 0:
            self._fit_scaling()
            # Section 2.2: two policies chosen at random are shown first.
            first, second = self._query_rng.choice(self.config.population, 2, replace=False)
            a, b = self._show(int(first)), self._show(int(second))
            self._ask(a, b, generation, trained_rows=0)
        else:
            shown = set(self.shown.ids)
            unseen = np.array([int(i) not in shown for i in self.search.ids])
            if not unseen.any():
                return  # every member was shown already: nothing new to ask
            if self.committee is not None:
                inputs = self._features(self.seen.as_behaviors())
                new_row = self._show(self.committee.choose(inputs, unseen))
            elif self.config.query_strategy == "random":
                new_row = self._show(RandomUnseen.pick(self._query_rng, unseen))
            elif self.config.query_strategy == "uncertain-best":
                # (the config's: a model that knows its uncertainty)
                assert isinstance(self.model, (GaussianProcessUserModel, EnsembleUserModel))
                inputs = self._features(self.seen.as_behaviors())
                predicted, std = self.model.predict(inputs), self.model.predict_std(inputs)
                new_row = self._show(UncertainAmongBest.pick(predicted, std, unseen))
            else:
                predicted = self._predict(self.seen.as_behaviors())
                new_row = self._show(HighestPredictedScore.pick(predicted, unseen))
            pairs = pairs_for_new_policy(
                new_row, self.config.comparisons_per_policy, self._query_rng
            )
            for earlier, new in pairs:
                self._ask(earlier, new, generation, trained_rows=new_row)
        # c is recomputed now that P is complete; train on it before evolving on.
        self._train(self.config.train_after_round, len(self.preferences))

    def _fit_scaling(self) -> None:
        if isinstance(self.model, OracleModel):
            return  # reads dEdge and dEnd, not the sensors
        inputs = self._features(self.seen.as_behaviors())
        for model in [self._model(), *(self.committee.members if self.committee else [])]:
            model.fit_scaling(inputs)

    def _model(self) -> LearnedModel:
        assert isinstance(self.model, (UserModel, GaussianProcessUserModel, EnsembleUserModel))
        return self.model

    # --- results and checkpoints ------------------------------------------------------

    def result(self) -> TrialResult:
        ids = self.shown.ids
        final = self.final_population()
        return TrialResult(
            config=self.config,
            records=list(self.records),
            preferences=[
                {
                    "first": ids[p.first],
                    "second": ids[p.second],
                    "answer": p.answer,
                    "generation": p.generation,
                }
                for p in self.preferences.history
            ],
            user_stopped_at=self.user_stopped_at,
            final_genomes=final["genomes"],
            final_ages=final["ages"],
            final_qualities=final["qualities"],
            final_ids=final["ids"],
            final_d_end=final["d_end"],
            user_model=None if self.model is None else pickle.dumps(self.model),
            cpu_seconds=self.cpu_seconds,
            wall_seconds=self.wall_seconds,
            simulation_seconds=self.simulation_seconds,
            coverage=self.coverage.cells,
            archive_size=None if self.objectives is None else self.objectives.archive_size,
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
            "trial": {k: v for k, v in self.__dict__.items() if k not in ("config", "variant")},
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
