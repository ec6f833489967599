"""Novelty as an objective (prefevo.search.novelty, TrialConfig.objectives): the archive's
rule and score by hand, AFPO with more objectives, and trials that use them,
reproducible and resumable bit for bit."""

import json

import numpy as np
import pytest

from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.run.lockstep import run_trial
from prefevo.run.objectives import min_replaced
from prefevo.run.trial import Trial
from prefevo.search.afpo import AgeFitnessPareto, SearchConfig, crowding_distance
from prefevo.search.arena import ArenaGrid, Coverage
from prefevo.search.novelty import NoveltyArchive, NoveltyConfig, mean_distance_to_nearest
from prefevo.world import WORLDS
from test_trial import digest, small


def test_novelty_is_the_mean_distance_to_the_k_nearest_others():
    line = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [7.0, 0.0]])
    # k = 2, itself left out: 0 -> (1 + 3) / 2; 1 -> (1 + 2) / 2; 3 -> (2 + 3) / 2; 7 -> (4 + 6) / 2
    got = mean_distance_to_nearest(line, line, 2, leave_out_self=True)
    assert np.allclose(got, [2.0, 1.5, 2.5, 5.0])
    # fewer others than k: the mean over all of them
    assert np.allclose(mean_distance_to_nearest(line[:2], line[:2], 5, leave_out_self=True), [1, 1])
    # a duplicate is a neighbour at distance 0, not itself
    twins = np.array([[0.0, 0.0], [0.0, 0.0], [4.0, 0.0]])
    assert np.allclose(mean_distance_to_nearest(twins, twins, 1, leave_out_self=True), [0, 0, 4])


def test_the_archive_counts_in_novelty_and_adapts_its_threshold():
    archive = NoveltyArchive(NoveltyConfig(k=1, threshold=2.0, stall_generations=2, raise_above=1))
    population = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])
    entered = archive.admit(population, np.array([0, 1, 2]))
    assert entered.tolist() == [False, False, True]  # novelties 1, 1, 4 against 2
    assert len(archive) == 1 and archive.threshold == 2.0
    # the archived (5, 0) now counts: (4.5, 0) is 0.5 from it, (0, 0) 4.5 from (4.5, 0)
    assert np.allclose(archive.novelty(np.array([[0.0, 0.0], [4.5, 0.0]])), [4.5, 0.5])
    for _ in range(2):  # two generations without an addition lower it once
        archive.admit(population, np.array([0]))
    assert archive.threshold == pytest.approx(2.0 * 0.95)
    far = np.array([[100.0, 0.0], [-100.0, 0.0], [0.0, 100.0]])
    assert archive.admit(far, np.array([0, 1, 2])).all()  # 3 > raise_above: raised
    assert archive.threshold == pytest.approx(2.0 * 0.95 * 1.2)
    assert archive.additions == [1, 0, 0, 3]
    with pytest.raises(ValueError, match="dimensions"):
        archive.novelty(np.zeros((2, 4)))


@pytest.mark.parametrize(
    "settings, says",
    [({"k": 0}, "k must"), ({"threshold": 0.0}, "threshold"), ({"lower_by": 1.5}, "lower_by")],
)
def test_bad_archive_settings_are_refused(settings, says):
    with pytest.raises(ValueError, match=says):
        NoveltyConfig(**settings)


def test_crowding_distance_by_hand():
    front = np.array([[0.0, 4.0], [1.0, 3.0], [3.0, 1.0], [4.0, 0.0]])
    got = crowding_distance(front)
    assert np.isinf(got[0]) and np.isinf(got[3])
    # (3 - 0) / 4 + (4 - 1) / 4 for both inner points
    assert np.allclose(got[1:3], [1.5, 1.5])


def test_afpo_with_three_objectives_still_makes_offspring():
    """With more objectives most of a small population is on the front; min_replaced
    replaces its most crowded members too, so offspring still come."""
    rng = np.random.default_rng(0)
    config = SearchConfig(population=10, objectives=2, min_replaced=5)
    search = AgeFitnessPareto(config, rng, lambda r, n: r.normal(size=(n, 3)))
    first = search.ask()
    # two opposed objectives: every member on the front
    search.tell(np.column_stack([first[:, 0], -first[:, 0]]))
    assert search.front().all()
    asked = search.ask()
    assert len(asked) == 5  # four offspring and the newcomer
    with pytest.raises(ValueError, match=r"shape \(5, 2\)"):
        search.tell(np.zeros(5))
    search.tell(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="min_replaced"):
        SearchConfig(population=10, min_replaced=10)


def tiny(variant="fs", **overrides):
    return small(variant, **{"generations": 6, "population": 8, **overrides})


@pytest.mark.parametrize(
    "variant, objectives",
    [
        ("fs", ["novelty"]),
        ("fs", ["fitness", "novelty"]),
        ("fs-ppl", ["fitness", "novelty", "user"]),
        ("ppl", ["quality", "novelty"]),
    ],
)
@pytest.mark.bit_exact
def test_a_trial_with_novelty_repeats_and_resumes_bit_for_bit(variant, objectives):
    config = tiny(variant, objectives=objectives, checkpoint_every=3)
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert digest(whole) == digest(run_trial(config))
    assert digest(run_trial(config, resume_from=checkpoints[3])) == digest(whole)
    assert whole.archive_size is not None and whole.archive_size > 0
    assert whole.summary()["archive_size"] == whole.archive_size
    if len(objectives) > 1:
        assert whole.final_qualities.shape == (8, len(objectives))


def test_novelty_search_is_not_the_paper_search():
    """The objectives change the search: same seed, another trial."""
    assert digest(run_trial(tiny("fs", objectives=["novelty"]))) != digest(run_trial(tiny("fs")))


def test_the_papers_objectives_keep_the_stored_form_and_the_turnover():
    paper = tiny("fs")
    assert "objectives" not in paper.model_dump(mode="json")
    assert "novelty" not in paper.model_dump(mode="json")
    assert min_replaced(paper) == 1
    assert min_replaced(tiny("fs", objectives=["fitness", "novelty"])) == 4  # half of 8
    assert min_replaced(tiny("fs", objectives=["novelty"])) == 1  # age and one: the paper's
    named = tiny("fs", objectives=["novelty"], novelty={"k": 3})
    assert named.model_dump(mode="json")["novelty"]["k"] == 3


def test_the_half_and_end_descriptor_reads_four_numbers():
    trial = Trial(tiny("fs", objectives=["novelty"], novelty={"descriptor": "half_and_end"}))
    trial.step()
    assert trial.objectives is not None and trial.objectives.archive is not None
    assert trial.objectives.archive.descriptors.shape[1] == 4


@pytest.mark.parametrize(
    "overrides, says",
    [
        ({"variant": "fs", "objectives": ["user"]}, "needs a variant with a user"),
        ({"objectives": ["novelty", "novelty"]}, "each once"),
        ({"objectives": []}, "each once"),
        ({"objectives": ["speed"]}, "objectives.0"),
        ({"search": "cma-es", "objectives": ["novelty"]}, "need search = 'afpo'"),
        ({"search": "map-elites", "objectives": ["novelty"]}, "need search = 'afpo'"),
        ({"min_replaced": 8}, "below the population"),
        ({"novelty": {"k": 0}}, "novelty.k"),
        ({"novelty": {"descriptor": "start"}}, "novelty.descriptor"),
        ({"novelty": {"k": 5}}, "need 'novelty' in objectives"),
        ({"evaluations": 0}, "evaluations"),
    ],
)
def test_bad_objective_settings_get_one_line_each(overrides, says):
    base = {"variant": "fs-ppl", "population": 8, "task": {"steps": 100}}
    with pytest.raises(ConfigError, match=says):
        trial_config({**base, **overrides})


def test_an_evaluation_budget_stops_the_trial():
    result = run_trial(tiny("fs", generations=1000, evaluations=20))
    last = result.records[-1].evaluations
    assert last >= 20 and result.records[-2].evaluations < 20  # the first generation past it
    assert result.generations < 1000


def test_coverage_counts_the_cells_reached_and_clips_to_the_border():
    grid = ArenaGrid(((0.0, 2.0), (0.0, 1.0)), cells=(2, 2))
    assert grid.cell_of(np.array([[0.1, 0.1], [1.9, 0.9], [-5.0, 0.6], [9.0, -9.0]])).tolist() == [
        0,
        3,
        1,
        2,
    ]
    coverage = Coverage(grid)
    coverage.add(np.array([[0.1, 0.1], [0.2, 0.2]]))
    assert coverage.cells == [0]
    with pytest.raises(ValueError, match="low < high"):
        ArenaGrid(((1.0, 1.0), (0.0, 1.0)))
    result = run_trial(tiny("fs"))
    assert 1 <= len(result.summary()["coverage_cells"]) <= 400


def test_the_arena_holds_the_start_the_light_and_the_barrier():
    task = WORLDS["v2"].task
    (x_low, x_high), (y_low, y_high) = task.arena()
    for x, y in (task.start, task.target, task.edge_point):
        assert x_low < x < x_high and y_low < y < y_high
    barrier = task.obstacles[0]
    assert x_low < barrier.x_range[0] and barrier.x_range[1] < x_high


def test_a_person_on_the_web_page_is_the_user_of_the_papers_future_work(tmp_path):
    """Fitness, novelty and the user model's score with a person's answers, through the
    page's HTTP API to the search's end: the stored trial is that search."""
    pytest.importorskip("fastapi")
    from prefevo.store import Store
    from test_web_store import config, run_to_the_end

    objectives = ["fitness", "novelty", "user"]
    db = tmp_path / "person.db"
    choices = run_to_the_end(db, config("fs-ppl", objectives=objectives), undo_at=None)
    assert len(choices) >= 3
    with Store(db, readonly=True) as store:
        (row,) = store.trials("person")
        assert row.status == "done" and row.user_model == "person"
        assert json.loads(row.config_json)["objectives"] == objectives
        assert len(store.preferences(row.id)) == len(choices)
