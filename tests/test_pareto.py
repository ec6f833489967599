import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from prefevo.search.afpo import AgeFitnessPareto, AskTellError, SearchConfig
from prefevo.search.pareto import afpo_objectives, dominates, non_dominated

points = arrays(
    np.float64,
    st.tuples(st.integers(1, 25), st.just(2)),
    elements=st.floats(-5, 5, allow_nan=False).map(lambda v: round(v, 1)),
)


@given(points)
def test_front_members_are_not_dominated(objectives):
    front = non_dominated(objectives)
    assert front.any()
    for i in np.flatnonzero(front):
        assert not any(dominates(objectives[j], objectives[i]) for j in range(len(objectives)))


@given(points)
def test_every_excluded_point_is_dominated_by_a_front_member(objectives):
    front = non_dominated(objectives)
    for i in np.flatnonzero(~front):
        assert any(dominates(objectives[j], objectives[i]) for j in np.flatnonzero(front))


def test_hand_made_front():
    quality = np.array([0.9, 0.5, 0.9, 0.2, 0.95])
    age = np.array([5, 1, 3, 1, 9])
    front = non_dominated(afpo_objectives(quality, age))
    # (0.9, 3) dominates (0.9, 5); (0.5, 1) dominates (0.2, 1)
    np.testing.assert_array_equal(front, [False, True, True, False, True])


def _genomes(rng, n):
    return rng.uniform(-1, 1, size=(n, 4))


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    population=st.integers(2, 20),
    generations=st.integers(1, 15),
)
def test_afpo_invariants(seed, population, generations):
    rng = np.random.default_rng(seed)
    search = AgeFitnessPareto(SearchConfig(population=population), rng, _genomes)
    quality_of = np.random.default_rng(seed + 1)
    search.tell(quality_of.random(len(search.ask())))
    for _ in range(generations):
        before_ids, before_ages = search.ids.copy(), search.ages.copy()
        front = search.front()
        asked = search.ask()
        slots = search.pending
        assert search.genomes.shape == (population, 4)  # size constant
        newcomers = search.ages[slots] == 1
        assert newcomers.sum() >= 1  # one newcomer each generation
        kept = np.setdiff1d(np.arange(population), slots)
        # survivors are the front (all of it, bar at most one slot given up for the newcomer)
        assert front[kept].all()
        np.testing.assert_array_equal(search.ids[kept], before_ids[kept])
        np.testing.assert_array_equal(search.ages[kept], before_ages[kept] + 1)  # aged by one
        # offspring inherit their parent's (new) age: an age of a front member + 1
        parents_ages = set((before_ages[front] + 1).tolist())
        for slot in slots[~newcomers]:
            assert int(search.ages[slot]) in parents_ages
        assert len(set(search.ids.tolist())) == population
        search.tell(quality_of.random(len(asked)))


def test_exactly_one_newcomer_per_generation():
    rng = np.random.default_rng(0)
    search = AgeFitnessPareto(SearchConfig(population=30), rng, _genomes)
    search.ask()
    search.tell(np.linspace(0, 1, 30))
    quality = np.random.default_rng(1)
    for _ in range(20):
        asked = search.ask()
        slots = search.pending
        newest = search.ids[slots]
        # exactly one genome of age 1 came from the factory (offspring of age-1 parents are 2)
        assert int((search.ages[slots] == 1).sum()) == 1
        assert len(newest) == len(asked)
        search.tell(quality.random(len(asked)))


def test_misuse_is_reported():
    search = AgeFitnessPareto(SearchConfig(population=4), np.random.default_rng(0), _genomes)
    try:
        search.tell(np.zeros(4))
    except AskTellError as error:
        assert "without calling ask()" in str(error)
    else:
        raise AssertionError("tell before ask must raise")
    search.ask()
    for bad in (np.zeros(3), np.full(4, np.nan)):
        try:
            search.tell(bad)
        except ValueError:
            pass
        else:
            raise AssertionError("bad qualities must raise")
    try:
        search.ask()
    except AskTellError as error:
        assert "twice" in str(error)
    else:
        raise AssertionError("ask twice must raise")


def test_bad_search_config():
    for kwargs in ({"population": 1}, {"mutation_rate": 0.0}, {"mutation_sigma": -1.0}):
        try:
            SearchConfig(**kwargs)
        except ValueError:
            continue
        raise AssertionError(f"{kwargs} must be refused")


def test_offspring_differ_from_parents():
    rng = np.random.default_rng(3)
    search = AgeFitnessPareto(SearchConfig(population=10), rng, _genomes)
    search.ask()
    search.tell(np.arange(10.0))
    before = search.genomes.copy()
    search.ask()
    for slot in search.pending:
        assert not any(np.array_equal(search.genomes[slot], g) for g in before)
