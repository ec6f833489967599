"""search = "nsga2": NSGA-II (Deb et al. 2002) on the trial's objectives with no age, its
parents run again from each generation's fresh starts (Mouret and Doncieux 2012); ranks
and crowding by hand, elitism, misuse refused, resumed and stepped in lockstep bit for
bit."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from prefevo.cli.main import build_parser
from prefevo.cli.run import _trial_config_from_args
from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.run.lockstep import run_in_lockstep, run_trial
from prefevo.run.trial import Trial
from prefevo.search.afpo import AskTellError, gaussian_mutation
from prefevo.search.nsga2 import NSGA2, NSGA2Config, crowded_winners
from prefevo.search.pareto import front_crowding, pareto_ranks
from test_cli import run as run_cli
from test_trial import digest

INF = np.inf

# Six points of two objectives, both maximised: A (4, 1), B (3, 3), G (2, 3.5) and
# C (1, 4) are the first front; D (2, 2) (B and G dominate it) the second; E (1, 1) the
# third. Crowding of the first front: x in order C, G, B, A over a span of 3, y in order
# A, B, G, C over 3: B = (4 - 2) / 3 + (3.5 - 1) / 3 = 1.5, G = (3 - 1) / 3 + (4 - 3) / 3 = 1.
SIX = np.array([[4, 1], [3, 3], [2, 3.5], [1, 4], [2, 2], [1, 1]], dtype=float)
# Eight: P (10, 10) alone first; a (0, 6), b (1, 5), c (3, 4.5), d (4, 2), e (6, 0) the
# second (x up, y down); (0.5, 1) and (1, 0.5) the third. The second front's crowding:
# x over a span of 6, b = c = d = 0.5; y over 6, d = 4.5 / 6, c = 3 / 6, b = 1.5 / 6.
EIGHT = np.array(
    [[10, 10], [0, 6], [1, 5], [3, 4.5], [4, 2], [6, 0], [0.5, 1], [1, 0.5]], dtype=float
)


def genomes(rng, n):
    return rng.uniform(-1, 1, size=(n, 3))


def core(population, objectives=2, seed=0):
    config = NSGA2Config(population=population, objectives=objectives)
    return NSGA2(config, np.random.default_rng(seed), genomes)


@pytest.mark.parametrize(
    ("points", "ranks", "crowding", "kept"),
    [
        (SIX, [0, 0, 0, 0, 1, 2], [INF, 1.5, 1.0, INF, INF, INF], [0, 1, 3]),
        (EIGHT, [0, 1, 1, 1, 1, 1, 2, 2], [INF, INF, 0.75, 1.0, 1.25, INF, INF, INF], [0, 1, 4, 5]),
    ],
)
def test_ranks_crowding_and_survivors_by_hand(points, ranks, crowding, kept):
    np.testing.assert_array_equal(pareto_ranks(points), ranks)
    np.testing.assert_allclose(front_crowding(points, pareto_ranks(points)), crowding)
    search = core(len(points) // 2)
    search.tell(points[: len(search.ask())])
    np.testing.assert_array_equal(search.ranks(), ranks)
    np.testing.assert_allclose(search.crowding(), crowding)
    np.testing.assert_array_equal(search.survivors(), kept)
    before = search.genomes.copy()
    offspring = search.ask()
    free = np.setdiff1d(np.arange(len(points)), kept)
    np.testing.assert_array_equal(search.pending, free)  # offspring where survival dropped
    assert offspring.shape == (len(free), 3)
    np.testing.assert_array_equal(search.genomes[kept], before[kept])  # survivors stay put
    assert np.isnan(search.qualities[free]).all() and not np.isnan(search.qualities[kept]).any()
    assert list(search.ids[free]) == list(range(len(points), len(points) + len(free)))
    assert (search.ages[kept] == 2).all() and (search.ages[free] == 1).all()


def test_the_tournament_is_the_crowded_comparison():
    ranks = np.array([0, 1, 0])
    crowding = np.array([1.0, INF, 2.0])
    winners = crowded_winners(np.array([0, 1, 0, 2, 1]), np.array([1, 0, 2, 0, 1]), ranks, crowding)
    # the lower front wins whatever the crowding; in one front the larger crowding
    np.testing.assert_array_equal(winners, [0, 0, 2, 2, 1])


def test_offspring_are_mutated_tournament_winners():
    search = core(3)
    search.tell(SIX[: len(search.ask())])
    ranks, crowding = search.ranks(), search.crowding()
    kept, parents = search.survivors(), search.genomes.copy()
    rng = np.random.default_rng(0)
    rng.bit_generator.state = search._rng.bit_generator.state
    drawn = kept[rng.integers(0, 3, size=(3, 2))]
    winners = crowded_winners(drawn[:, 0], drawn[:, 1], ranks, crowding)
    expected = gaussian_mutation(parents[winners], rng, 0.1, 0.5)  # AFPO's operator
    np.testing.assert_array_equal(search.ask(), expected)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    population=st.integers(2, 12),
    objectives=st.integers(2, 3),
)
def test_survival_keeps_fronts_in_order_and_every_objectives_best(seed, population, objectives):
    rng = np.random.default_rng(seed)
    search = core(population, objectives, seed)
    values = rng.random((2 * population, objectives))  # continuous draws: no ties
    search.tell(values[: len(search.ask())])
    kept = search.survivors()
    dropped = np.setdiff1d(np.arange(2 * population), kept)
    ranks, crowding = search.ranks(), search.crowding()
    assert kept.size == population
    assert ranks[kept].max() <= ranks[dropped].min()  # a lower front never makes way
    split = ranks[kept].max()
    if split == ranks[dropped].min():  # the front that did not fit: the least crowded kept
        cut = dropped[ranks[dropped] == split]
        assert crowding[kept[ranks[kept] == split]].min() >= crowding[cut].max()
    if (ranks == 0).sum() <= population:
        assert set(np.flatnonzero(ranks == 0)) <= set(kept)  # the first front whole
    if population >= 2 * objectives:  # room for every objective's extremes
        assert set(np.argmax(values, axis=0)) <= set(kept)


def test_elitism_the_best_of_each_objective_never_gets_worse():
    search = core(6, seed=3)

    def objectives(g):
        return np.column_stack([-((g - 1) ** 2).sum(1), -((g + 1) ** 2).sum(1)])

    search.tell(objectives(search.ask()))
    best = search.qualities.max(axis=0)
    for _ in range(25):
        search.tell(objectives(search.ask()))
        kept = search.survivors()
        now = search.qualities[kept].max(axis=0)
        assert (now >= best).all()
        best = now
    assert (best > objectives(np.zeros((1, 3)))[0]).all()  # it moved towards both optima


def test_misuse_is_refused_with_a_clear_error():
    with pytest.raises(ValueError, match="at least 2 objectives"):
        NSGA2Config(population=4, objectives=1)
    with pytest.raises(ValueError, match="population must be an integer >= 2"):
        NSGA2Config(population=1)
    with pytest.raises(ValueError, match="mutation_rate"):
        NSGA2Config(mutation_rate=0.0)
    search = core(2)
    with pytest.raises(AskTellError, match="without calling ask"):
        search.tell(np.zeros((4, 2)))
    search.ask()
    with pytest.raises(AskTellError, match="twice"):
        search.ask()
    with pytest.raises(ValueError, match=r"shape \(4, 2\)"):
        search.tell(np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        search.tell(np.full((4, 2), np.nan))
    with pytest.raises(AskTellError, match="between ask"):
        search.requalify(np.zeros((4, 2)))
    with pytest.raises(AskTellError, match="needs its objectives"):
        search.survivors()
    search.tell(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"shape \(4, 2\)"):
        search.requalify(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="4 slots and 2 objectives"):
        search.restore({**search.state(), "qualities": np.zeros((4, 3))})


def test_state_and_restore_resume_bit_for_bit():
    def objectives(g):
        return np.column_stack([g.sum(1), -np.abs(g).sum(1)])

    search = core(4, seed=7)
    for _ in range(3):
        search.tell(objectives(search.ask()))
    saved, rng_state = search.state(), search._rng.bit_generator.state
    for _ in range(3):
        search.tell(objectives(search.ask()))
    again = core(4, seed=99)
    again.restore(saved)
    again._rng.bit_generator.state = rng_state  # the caller saves the rng (the trial pickles it)
    for _ in range(3):
        again.tell(objectives(again.ask()))
    for name in ("genomes", "ages", "qualities", "ids"):
        np.testing.assert_array_equal(getattr(again, name), getattr(search, name))
    assert again.generation == search.generation == 5  # the first ask makes none


# --- the trial ------------------------------------------------------------------------

K = 2
FRESH = {"steps": 100, "evaluation_starts": K, "start_noise_deg": 2.0, "fresh_starts": True}


def nsga2(variant="fs", **overrides):
    base = dict(
        variant=variant,
        search="nsga2",
        objectives=["fitness", "novelty"],
        seed=5,
        generations=6,
        population=3,
        latency=5,
        train_after_round=5,
        query_interval=2,
        checkpoint_every=2,
        task=FRESH,
    )
    base.update(overrides)
    return trial_config(base)


def test_parents_run_again_from_each_generations_fresh_starts():
    """Every generation every member, parents too, runs from the generation's new
    starts: a parent's stored quality changes with them, and its runs count."""
    trial = Trial(nsga2())
    trial.step()
    assert trial.evaluations == 6 * K  # the first generation: R_0, parents and offspring
    for generation in range(1, 4):
        parents = trial.search.ids[trial.search.survivors()].tolist()
        before = dict(zip(trial.search.ids.tolist(), trial.search.qualities[:, 0], strict=True))
        trial.step()
        after = dict(zip(trial.search.ids.tolist(), trial.search.qualities[:, 0], strict=True))
        assert set(parents) <= set(after)  # survival kept them in their slots
        assert all(after[key] != before[key] for key in parents)  # run again, anew
        # 2 * population members, K starts each: the parents' runs count too
        assert trial.evaluations == trial.records[-1].evaluations == (generation + 1) * 6 * K


def test_without_fresh_starts_only_the_offspring_run():
    trial = Trial(nsga2(task={"steps": 100}))
    trial.step()
    before = dict(zip(trial.search.ids.tolist(), trial.population.fitness, strict=True))
    kept = trial.search.survivors()
    trial.step()
    assert trial.evaluations == 6 + 3  # R_0, then population offspring
    after = dict(zip(trial.search.ids.tolist(), trial.population.fitness, strict=True))
    for key in trial.search.ids[kept].tolist():
        assert after[key] == before[key]  # one start: a parent runs the same again


def test_the_final_population_is_the_parents_survival_keeps():
    trial = Trial(nsga2(generations=3))
    for _ in range(3):
        trial.step()
    result = trial.result()
    kept = trial.search.survivors()
    assert result.final_genomes.shape == (3, 40) and result.final_qualities.shape == (3, 2)
    np.testing.assert_array_equal(result.final_ids, trial.search.ids[kept])
    np.testing.assert_array_equal(result.final_d_end, trial.population.d_end[kept])
    assert result.records[-1].best_d_end == trial.population.d_end[kept].min()


@pytest.mark.bit_exact
@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"variant": "fs-ppl", "user_model": "oracle", "objectives": ["fitness", "novelty", "user"]},
    ],
)
def test_a_resumed_nsga2_trial_is_bit_identical(overrides):
    config = nsga2(**overrides)
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert checkpoints
    for generation in sorted(checkpoints)[:2]:
        assert digest(run_trial(config, resume_from=checkpoints[generation])) == digest(whole)
    assert digest(run_trial(nsga2(**overrides, seed=6))) != digest(whole)


@pytest.mark.bit_exact
def test_nsga2_trials_in_lockstep_are_the_trials_alone():
    configs = [nsga2(seed=1), nsga2(seed=2, objectives=["quality", "novelty"])]
    trials = [Trial(c) for c in configs]
    run_in_lockstep(trials)
    for config, trial in zip(configs, trials, strict=True):
        assert digest(trial.result()) == digest(run_trial(config))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"objectives": ["quality"]}, "search = 'nsga2' needs at least two objectives"),
        ({"objectives": ["novelty"]}, "search = 'nsga2' needs at least two objectives"),
        ({"min_replaced": 2}, "min_replaced is AFPO's"),
        ({"objectives": ["fitness", "user"]}, "'user' needs a variant with a user"),
        ({"qd": {"cells": [4, 4]}}, "qd settings need a quality-diversity search"),
    ],
)
def test_a_bad_nsga2_config_is_refused(overrides, message):
    with pytest.raises(ConfigError, match=message):
        nsga2(**overrides)


def test_a_config_with_nsga2_names_it_in_its_stored_form():
    stored = nsga2().model_dump(mode="json")
    assert stored["search"] == "nsga2" and stored["objectives"] == ["fitness", "novelty"]
    assert "qd" not in stored and "cma_sigma" not in stored
    assert trial_config(stored) == nsga2()


def test_the_cli_offers_nsga2_and_refuses_it_with_one_objective(capsys):
    argv = [
        "trial",
        "--variant",
        "fs",
        "--seed",
        "0",
        "--search",
        "nsga2",
        "--objectives",
        "fitness,novelty",
    ]
    config = _trial_config_from_args(build_parser().parse_args(argv))
    assert config.search == "nsga2" and config.objectives == ("fitness", "novelty")
    code, _, err = run_cli(capsys, "trial", "--variant", "fs", "--seed", "0", "--search", "nsga2")
    assert code == 2 and "needs at least two objectives" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
