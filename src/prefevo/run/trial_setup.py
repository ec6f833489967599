"""What a trial is made of, from its config: its search, its user model (and committee),
its surrogate user (or crowd of them), and which of its members are its final population.

:class:`prefevo.run.trial.Trial` builds these once, in this order, from the streams of
its one seed; kept here so that the trial's module holds its loop.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from prefevo.config import TrialConfig
from prefevo.extras import require
from prefevo.robot.controller import random_genomes
from prefevo.run.objectives import min_replaced
from prefevo.run.trial_state import PopulationBehaviors
from prefevo.search.afpo import AgeFitnessPareto, SearchConfig
from prefevo.search.cmaes import CMAConfig, CovarianceMatrixAdaptation
from prefevo.search.nsga2 import NSGA2, NSGA2Config
from prefevo.search.quality_diversity import QDConfig, QualityDiversity
from prefevo.users.crowd import CrowdMemberTraits, SurrogateCrowd
from prefevo.users.model import ORACLE, UserModelConfig
from prefevo.users.oracle import OracleModel
from prefevo.users.query import QueryByCommittee
from prefevo.users.registry import LearnedModel, learned_model
from prefevo.users.surrogate import SurrogateConfig, SurrogateUser
from prefevo.variants import Variant
from prefevo.vocabulary import QD_SEARCHES

Search = AgeFitnessPareto | CovarianceMatrixAdaptation | QualityDiversity | NSGA2
"""Every search behind the trial's ask/tell seam."""


def member_slots(config: TrialConfig) -> int:
    """The members a trial keeps behaviours of, slot by slot as its search holds them:
    ``population``, or NSGA-II's parents and offspring together (twice it)."""
    if config.search == "nsga2":
        return NSGA2Config(config.population, objectives=len(config.objectives)).slots
    return config.population


def require_extras(config: TrialConfig) -> None:
    """Fail (MissingExtraError, one line naming the extra) before anything is written
    if the config's search needs a library that is not installed."""
    if config.search == "cma-es":
        require("cma", "search", "search = 'cma-es'")
    elif config.search in QD_SEARCHES:
        require("ribs", "qd", f"search = {config.search!r}")


def make_search(config: TrialConfig, search_rng: np.random.Generator) -> Search:
    """The search ``config.search`` names, drawing from the trial's search stream."""
    if config.search in QD_SEARCHES:
        # the population AFPO starts from is the first batch (drawn before the archives'
        # seeds, from the same stream)
        first = random_genomes(search_rng, config.population, config.robot.n_weights)
        settings = config.qd
        return QualityDiversity(
            QDConfig(
                config.search,
                config.task.arena(),
                config.population,
                cells=(settings.cells[0], settings.cells[1]),
                sigma=settings.sigma,
                learning_rate=settings.learning_rate,
                k=settings.k,
                novelty_threshold=settings.novelty_threshold,
                reevaluated=settings.reevaluated,
            ),
            search_rng,
            first,
        )
    if config.search == "cma-es":
        return CovarianceMatrixAdaptation(
            CMAConfig(config.population, config.cma_sigma), search_rng, config.robot.n_weights
        )
    if config.search == "nsga2":
        return NSGA2(
            NSGA2Config(
                config.population,
                objectives=len(config.objectives),
                mutation_rate=config.mutation_rate,
                mutation_sigma=config.mutation_sigma,
            ),
            search_rng,
            partial(random_genomes, n_weights=config.robot.n_weights),
        )
    return AgeFitnessPareto(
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


def make_user_model(
    config: TrialConfig, variant: Variant, model_seed: int, committee_seeds: np.ndarray
) -> tuple[LearnedModel | OracleModel | None, QueryByCommittee | None]:
    """The user model (None for a variant without a user) and, with the committee query
    strategy, its committee."""
    if not variant.uses_user:
        return None, None
    if config.user_model == ORACLE:
        assert variant.surrogate_rule is not None
        oracle = OracleModel(
            variant.surrogate_rule, config.oracle_noise, model_seed, config.oracle_reads
        )
        return oracle, None
    model_config = UserModelConfig(
        condition=config.user_model,
        hidden=config.hidden,
        learning_rate=config.learning_rate,
        standardize=config.standardize_inputs,
    )
    learner = learned_model(model_config, model_seed)
    if config.query_strategy != "committee":
        return learner, None
    members = [learned_model(model_config, int(s)) for s in committee_seeds[1:]]
    return learner, QueryByCommittee(learner, members)


def make_surrogate(
    config: TrialConfig, variant: Variant, user_rng: np.random.Generator
) -> SurrogateUser:
    """The surrogate user of the variant (eq. 5 or eq. 8), where no person answers."""
    assert variant.surrogate_rule is not None
    return SurrogateUser(
        variant.surrogate_rule,
        SurrogateConfig(config.noise, config.latency, config.fatigue),
        user_rng,
        stop_above_y=config.task.cleared_y if variant.user_stops_past_barrier else None,
        passes_needed=config.stop_after_passes,
    )


def make_crowd(
    config: TrialConfig, variant: Variant, user_seed: np.random.SeedSequence
) -> SurrogateCrowd:
    """The crowd of surrogates ``config.crowd`` (prefevo.users.crowd), each member's rule
    the variant's where it names none, from the trial's user stream."""
    assert variant.surrogate_rule is not None
    members = [
        CrowdMemberTraits(
            rule=member.rule or variant.surrogate_rule,
            noise=member.noise,
            latency=member.latency,
            fatigue=member.fatigue,
            skip=member.skip,
        )
        for member in config.crowd
    ]
    return SurrogateCrowd(
        members,
        user_seed,
        needed=config.crowd_answers,
        stop_above_y=config.task.cleared_y if variant.user_stops_past_barrier else None,
        passes_needed=config.stop_after_passes,
    )


def final_population(
    search: Search, population: PopulationBehaviors, size: int
) -> dict[str, np.ndarray]:
    """The trial's final population: its search's members with their dEnds, or a
    quality-diversity search's ``size`` best elites by quality, or the parents NSGA-II's
    survival keeps of its parents and offspring (``size`` of them, in slot order). The
    final robot is, as for every trial, the one of them nearest the light
    (TrialResult.final_best_genome)."""
    if isinstance(search, QualityDiversity):
        pool = search.elites(size)
        return {
            "genomes": pool["genomes"],
            "ages": np.ones(len(pool["ids"]), dtype=np.int64),
            "qualities": pool["qualities"],
            "ids": pool["ids"],
            "d_end": pool["d_end"],
        }
    kept = search.survivors() if isinstance(search, NSGA2) else slice(None)
    return {
        "genomes": search.genomes[kept].copy(),
        "ages": search.ages[kept].copy(),
        "qualities": search.qualities[kept].copy(),
        "ids": search.ids[kept].copy(),
        "d_end": population.d_end[kept].copy(),
    }
