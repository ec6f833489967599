"""The user's side of a trial: whether the user still answers, what it is shown, the
user model's scores and the quality they make, and the query rounds (section 2.2).

A query round chooses from a pool (:class:`prefevo.run.trial_state.QueryPool`): the
population's slots under AFPO and CMA-ES, the result archive's elites under a
quality-diversity search (its batch is new every generation; the elites are what the
search keeps, and what the trial's final robot is chosen from).

:class:`TrialUser` is the part of :class:`prefevo.run.trial.Trial` that talks to the
user and its model; the trial's module keeps the loop (ask, tell, checkpoints). It
holds no state of its own: every attribute it reads is the trial's, set up in
``Trial.__init__`` (declared below for the type checker).
"""

from __future__ import annotations

import numpy as np

from prefevo.config import TrialConfig
from prefevo.robot.evaluate import Behaviors
from prefevo.run.offload import Work, adopt, train_models
from prefevo.run.trial_setup import Search
from prefevo.run.trial_state import (
    FreshStarts,
    PopulationBehaviors,
    QueryPool,
    SeenMember,
    ShownPolicies,
    fs_ppl_quality,
)
from prefevo.search.quality_diversity import QualityDiversity
from prefevo.users.base import User
from prefevo.users.ensemble import EnsembleUserModel
from prefevo.users.gp import GaussianProcessUserModel
from prefevo.users.model import UserModel, features
from prefevo.users.oracle import OracleModel
from prefevo.users.preferences import PreferenceMatrix, pairs_for_new_policy
from prefevo.users.query import (
    HighestPredictedScore,
    QueryByCommittee,
    RandomUnseen,
    UncertainAmongBest,
)
from prefevo.users.registry import LearnedModel
from prefevo.variants import Variant


class TrialUser:
    """The user's side of :class:`prefevo.run.trial.Trial` (the module docstring)."""

    config: TrialConfig
    variant: Variant
    search: Search
    population: PopulationBehaviors
    fresh: FreshStarts | None
    preferences: PreferenceMatrix
    shown: ShownPolicies
    user: User | None
    user_stopped_at: int | None
    model: LearnedModel | OracleModel | None
    committee: QueryByCommittee | None
    work: Work
    _query_rng: np.random.Generator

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

    def _query_pool(self) -> QueryPool:
        """The members a query round chooses from: the population's slots, as the user
        sees them; under a quality-diversity search the result archive's elites, the
        pool the trial's final robot comes from (trial_setup.final_population), each as
        it was seen when it entered."""
        if not isinstance(self.search, QualityDiversity):
            starts = None
            if self.fresh is not None:
                assert self.fresh.first_hips is not None  # set by every told generation
                starts = self.fresh.first_hips
            return QueryPool(self.search.ids, self.search.genomes, self.seen, starts)
        elites = self.search.elites(self.config.population)
        kept = self.search.kept
        rows = [row for row, key in enumerate(elites["ids"]) if int(key) in kept]
        return QueryPool.of_members(
            elites["ids"][rows],
            elites["genomes"][rows],
            [kept[int(key)] for key in elites["ids"][rows]],
        )

    def _seen_members(self, slots: np.ndarray) -> list[SeenMember]:
        """What the user would be shown of the members in ``slots``, to keep beside them
        where they outlive their slots (a quality-diversity archive's elites)."""
        return [
            SeenMember(
                self.seen.take([int(slot)]),
                None if self.fresh is None else self.fresh.shown_start(int(slot)),
            )
            for slot in slots
        ]

    def _round_due(self, generation: int) -> bool:
        """Whether this generation has a query round: every ``query_interval``-th
        (section 2.2). A quality-diversity archive is empty at generation 0 (the batch
        enters it after the round), so its first pair waits for two elites: until the
        user has been shown one, every generation has a round."""
        if generation % self.config.query_interval == 0:
            return True
        return isinstance(self.search, QualityDiversity) and len(self.preferences) == 0

    def _show(self, pool: QueryPool, row: int) -> int:
        """Show the member in ``row`` of ``pool`` to the user: a new row of P."""
        inputs = self._features(pool.seen.as_behaviors().take([row]))[0]
        policy = pool.policy(row)
        self.shown.add(policy, inputs)
        return self.preferences.add(policy.key)

    unanswered_pairs: tuple[tuple[int, int], ...] = ()
    """Pairs a crowd was shown and none of its members answered (a class default: a
    trial of one user never has one, and pickles as it always did)."""

    def _after_answer(
        self, first_row: int, second_row: int, generation: int, answers: int = 1
    ) -> None:
        """The pair was answered (``answers``: the entries it added to P's history)."""
        if self.config.stop_rule == "shown":
            # the user has now watched both robots of the pair: one look at each robot
            # watched for the first time, in the order shown (a streak counts robots)
            history = self.preferences.history
            earlier = history[: len(history) - answers]  # this pair's answers are the last
            watched = {row for p in earlier for row in (p.first, p.second)}
            watched |= {row for pair in self.unanswered_pairs for row in pair}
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
        # where the trial's work runs (prefevo.run.offload): the models trained there
        # come back, and their state becomes this trial's own models'
        model, committee = self.work.run(train_models, self.model, self.committee, x, c, iterations)
        adopt(self.model, model)
        if self.committee is not None:
            adopt(self.committee, committee)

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
        if isinstance(answer, int):
            self.preferences.record(first_row, second_row, answer, generation)
            self._after_answer(first_row, second_row, generation)
            return
        # a crowd's (prefevo.users.crowd): every answer enters P, with its member
        for given in answer:
            self.preferences.record(first_row, second_row, given.answer, generation, given.member)
        self._after_answer(first_row, second_row, generation, answers=len(answer))
        if not answer:
            self.unanswered_pairs = (*self.unanswered_pairs, (first_row, second_row))

    def _query_round(self, generation: int) -> None:
        pool = self._query_pool()
        if len(self.preferences) == 0:
            if len(pool) < 2:
                return  # a quality-diversity archive of one elite: the pair waits
            self._fit_scaling()
            # Section 2.2: two policies chosen at random are shown first.
            first, second = self._query_rng.choice(len(pool), 2, replace=False)
            a, b = self._show(pool, int(first)), self._show(pool, int(second))
            self._ask(a, b, generation, trained_rows=0)
        else:
            shown = set(self.shown.ids)
            unseen = np.array([int(i) not in shown for i in pool.ids], dtype=bool)
            if not unseen.any():
                return  # every member was shown already: nothing new to ask
            if self.committee is not None:
                inputs = self._features(pool.seen.as_behaviors())
                new_row = self._show(pool, self.committee.choose(inputs, unseen))
            elif self.config.query_strategy == "random":
                new_row = self._show(pool, RandomUnseen.pick(self._query_rng, unseen))
            elif self.config.query_strategy == "uncertain-best":
                # (the config's: a model that knows its uncertainty)
                assert isinstance(self.model, (GaussianProcessUserModel, EnsembleUserModel))
                inputs = self._features(pool.seen.as_behaviors())
                predicted, std = self.model.predict(inputs), self.model.predict_std(inputs)
                new_row = self._show(pool, UncertainAmongBest.pick(predicted, std, unseen))
            else:
                predicted = self._predict(pool.seen.as_behaviors())
                new_row = self._show(pool, HighestPredictedScore.pick(predicted, unseen))
            pairs = pairs_for_new_policy(
                new_row, self.config.comparisons_per_policy, self._query_rng
            )
            for earlier, new in pairs:
                self._ask(earlier, new, generation, trained_rows=new_row)
        # c is recomputed now that P is complete; train on it before evolving on.
        self._train(self.config.train_after_round, len(self.preferences))

    def _fit_scaling(self) -> None:
        """Fix the model's input scaling on the population as the user sees it (under
        a quality-diversity search the batch, a fuller sample than an archive that may
        hold two elites when its first pair is shown)."""
        if isinstance(self.model, OracleModel):
            return  # reads dEdge and dEnd, not the sensors
        inputs = self._features(self.seen.as_behaviors())
        for model in [self._model(), *(self.committee.members if self.committee else [])]:
            model.fit_scaling(inputs)

    def _model(self) -> LearnedModel:
        assert isinstance(self.model, (UserModel, GaussianProcessUserModel, EnsembleUserModel))
        return self.model
