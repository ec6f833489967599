"""Quality-diversity on pyribs behind the trial's ask/tell seam (search = "map-elites",
"cma-mae", "local-competition"): reproducible, resumable and lockstep bit for bit, the
final population from the elites, and what bad input gets."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from prefevo.cli import main
from prefevo.engine import current_engine
from prefevo.errors import ConfigError
from prefevo.extras import MissingExtraError
from prefevo.run.lockstep import run_in_lockstep, run_trial
from prefevo.run.trial import Trial
from prefevo.search.afpo import AskTellError
from prefevo.search.quality_diversity import QDConfig, QualityDiversity
from prefevo.vocabulary import QD_SEARCHES
from test_trial import digest, small

pytest.importorskip("ribs", reason="the quality-diversity searches need the extra qd")


def qd(search, variant="fs", **overrides):
    return small(variant, **{"search": search, "generations": 6, "population": 8, **overrides})


@pytest.mark.parametrize("search", QD_SEARCHES)
@pytest.mark.bit_exact
def test_a_qd_trial_repeats_and_resumes_bit_for_bit(search):
    config = qd(search, checkpoint_every=3)
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert digest(whole) == digest(run_trial(config))
    assert digest(run_trial(config, resume_from=checkpoints[3])) == digest(whole)
    assert whole.records[-1].evaluations == 6 * 8  # a batch of 8 a generation


@pytest.mark.parametrize("search", QD_SEARCHES)
def test_the_final_population_is_the_best_elites_by_quality(search):
    trial = Trial(qd(search))
    for _ in range(6):
        trial.step()
    result = trial.result()
    assert 1 <= len(result.final_ids) <= 8
    assert np.all(np.diff(result.final_qualities) <= 0)  # best first
    assert set(result.final_ids) <= set(range(6 * 8))  # genomes the trial evaluated
    # the record's best dEnd is the final population's, from which the final robot comes
    assert result.records[-1].best_d_end == result.best_d_end
    assert trial.search.filled_cells >= 1
    # and the web page's best robot so far is that robot, not the batch's best
    from prefevo.web.line import best_of

    best = best_of(trial)
    assert best is not None and best.key == result.records[-1].best_d_end_genome_id
    assert best.d_end == result.best_d_end


def test_map_elites_starts_from_the_population_afpo_starts_from():
    afpo, elites = Trial(small("fs")), Trial(qd("map-elites"))
    assert np.array_equal(afpo.ask(), elites.ask())


@pytest.mark.bit_exact
def test_qd_trials_in_lockstep_are_the_trials_alone():
    configs = [qd("map-elites", seed=1), qd("cma-mae", seed=2), qd("local-competition", seed=3)]
    trials = [Trial(c) for c in configs]
    run_in_lockstep(trials)
    assert [digest(t.result()) for t in trials] == [digest(run_trial(c)) for c in configs]


def test_a_user_steers_a_qd_search():
    result = run_trial(qd("map-elites", "fs-ppl", user_model="oracle", generations=7))
    assert len(result.preferences) >= 1


def test_ask_and_tell_out_of_order_are_refused():
    config = QDConfig("map-elites", ((-1.0, 1.0), (-1.0, 1.0)), population=4)
    search = QualityDiversity(config, np.random.default_rng(0), np.zeros((4, 3)))
    with pytest.raises(AskTellError, match="without calling ask"):
        search.tell(np.zeros(4), np.zeros((4, 2)), np.zeros(4))
    search.ask()
    with pytest.raises(AskTellError, match="twice"):
        search.ask()
    with pytest.raises(ValueError, match="measures"):
        search.tell(np.zeros(4), np.zeros((4, 3)), np.zeros(4))


@pytest.mark.parametrize(
    "overrides, says",
    [
        ({"search": "map-elite"}, "search"),
        ({"search": "map-elites", "qd": {"cells": [0, 20]}}, "qd.cells"),
        ({"search": "cma-mae", "qd": {"learning_rate": 2.0}}, "qd.learning_rate"),
        ({"search": "local-competition", "qd": {"k": 0}}, "qd.k"),
        ({"search": "map-elites", "qd": {"grid": 3}}, "qd.grid"),
        ({"search": "map-elites", "qd": {"cells": [20, 500]}}, r"do not fit the arena"),
        ({"qd": {"cells": [10, 10]}}, "need a quality-diversity search"),
    ],
)
def test_bad_qd_settings_get_one_line_each(overrides, says):
    with pytest.raises(ConfigError, match=says):
        small("fs", **overrides)


def test_without_ribs_the_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ribs.archives", None)  # import fails
    with pytest.raises(MissingExtraError, match=r"prefevo\[qd\]"):
        Trial(qd("map-elites"))


@pytest.mark.parametrize("command", ["trial", "experiment"])
def test_without_ribs_the_command_says_so_and_writes_nothing(
    command, monkeypatch, tmp_path, capsys
):
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "ribs" else real_find_spec(name, *a),
    )
    monkeypatch.chdir(tmp_path)
    if command == "trial":
        argv = ["trial", "--variant", "fs", "--seed", "1", "--search", "cma-mae", "--out", "t.db"]
    else:
        Path("qd.toml").write_text(
            'name = "qd"\nvariants = ["fs"]\ntrials = 1\n[trial]\nsearch = "map-elites"\n'
        )
        argv = ["experiment", "qd.toml", "--out", "t.db"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'prefevo[qd]'" in err[0], err
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted(
        ["qd.toml"] if command == "experiment" else []
    )


def test_the_engine_names_the_searches_libraries():
    engine = current_engine()
    assert engine["ribs"] not in ("absent", "unknown") and engine["cma"] != "absent"


FRESH = {"steps": 100, "evaluation_starts": 2, "start_noise_deg": 2.0, "fresh_starts": True}


def _map_elites(reevaluated):
    config = QDConfig("map-elites", ((-1.0, 1.0), (-1.0, 1.0)), 4, cells=(2, 2))
    config = QDConfig(**{**config.__dict__, "reevaluated": reevaluated})
    return QualityDiversity(config, np.random.default_rng(0), np.eye(4))


def test_a_reevaluated_archive_keeps_an_elites_latest_value_not_its_luckiest():
    """Flageat and Cully's case: a lucky first run. The naive archive keeps it; the
    re-run one keeps what the elite does now, and may lose its cell."""
    for reevaluated, keeps in ((0, 0.9), (1, 0.2)):
        search = _map_elites(reevaluated)
        search.ask()  # the trial's own four genomes, then one elite in a cell
        search.tell(np.array([0.9, 0.0, 0.0, 0.0]), np.full((4, 2), 0.5), np.ones(4))
        batch = search.ask()
        assert batch.shape == (4, 4)
        if reevaluated:
            assert np.array_equal(batch[-1], search.result_archive.data()["solution"][0])
        # new genomes far from the elite's cell, and the elite's second run worse
        measures = np.array([[-0.5, -0.5], [-0.5, 0.5], [0.5, -0.5], [0.5, 0.5]])
        search.tell(np.array([0.1, 0.1, 0.1, 0.2]), measures, np.ones(4))
        elites = search.elites(4)
        in_cell = elites["qualities"][np.all(elites["measures"] > 0, axis=1)]
        assert in_cell.tolist() == [keeps], reevaluated


def test_elites_are_rerun_longest_ago_first_in_turn():
    search = _map_elites(2)
    search.ask()
    corners = np.array([[-0.5, -0.5], [-0.5, 0.5], [0.5, -0.5], [0.5, 0.5]])
    search.tell(np.array([0.4, 0.3, 0.2, 0.1]), corners, np.ones(4))  # four cells, ids 0-3
    genome_of = {int(i): g for i, g in zip(search.ids, search.genomes, strict=True)}
    search.ask()
    rerun = search.genomes[2:]
    assert [np.array_equal(rerun[k], genome_of[k]) for k in (0, 1)] == [True, True]
    search.tell(np.zeros(4) + 0.05, np.full((4, 2), 2.0), np.ones(4))  # newcomers clip to a corner
    search.ask()
    rerun = search.genomes[2:]
    assert [np.array_equal(rerun[k], genome_of[k + 2]) for k in (0, 1)] == [True, True]


@pytest.mark.bit_exact
def test_a_reevaluated_map_elites_trial_repeats_and_resumes_bit_for_bit():
    config = qd("map-elites", checkpoint_every=3, task=FRESH, qd={"reevaluated": 3})
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert digest(whole) == digest(run_trial(config))
    assert digest(run_trial(config, resume_from=checkpoints[3])) == digest(whole)
    naive = run_trial(qd("map-elites", task=FRESH))
    assert digest(naive) != digest(whole)
    assert whole.records[-1].evaluations == naive.records[-1].evaluations == 6 * 8 * 2


@pytest.mark.parametrize(
    "overrides, says",
    [
        ({"search": "cma-mae", "task": FRESH, "qd": {"reevaluated": 2}}, "map-elites"),
        ({"search": "map-elites", "qd": {"reevaluated": 2}}, "fresh_starts"),
        ({"search": "map-elites", "task": FRESH, "qd": {"reevaluated": 8}}, "below the population"),
        ({"search": "map-elites", "task": FRESH, "qd": {"reevaluated": -1}}, "qd.reevaluated"),
    ],
)
def test_bad_reevaluation_settings_get_one_line_each(overrides, says):
    with pytest.raises(ConfigError, match=says):
        small("fs", **overrides)


def test_the_naive_archive_keeps_its_stored_form():
    config = qd("map-elites")
    assert "reevaluated" not in config.model_dump()["qd"]
    assert (
        qd("map-elites", task=FRESH, qd={"reevaluated": 2}).model_dump()["qd"]["reevaluated"] == 2
    )


def _elites_by_id(trial):
    """The result archive's elites the trial's user can be shown, by genome id."""
    elites = trial.search.elites(trial.config.population)
    return {
        int(key): (genome, d_end)
        for key, genome, d_end in zip(
            elites["ids"], elites["genomes"], elites["d_end"], strict=True
        )
    }


@pytest.mark.parametrize(
    "search, overrides",
    [
        ("map-elites", {}),
        ("cma-mae", {}),
        ("local-competition", {}),
        ("map-elites", {"query_strategy": "random"}),
        ("map-elites", {"query_strategy": "committee", "committee_size": 3}),
        ("map-elites", {"query_strategy": "uncertain-best", "user_model": "gp"}),
        ("map-elites", {"user_model": "oracle"}),
    ],
)
def test_under_qd_the_user_is_shown_the_result_archives_elites(search, overrides):
    """Issue 43: the user is shown archive members, the pool the final robot comes
    from, not the batch: the first pair and every policy after it, each as it was when
    it entered the archive."""
    trial = Trial(qd(search, "ppl", generations=10, query_interval=2, **overrides))
    from_the_last_batch = 0
    while not trial.done:
        elites, last_batch = _elites_by_id(trial), set(trial.search.ids.tolist())
        before = len(trial.shown.policies)
        trial.step()
        for policy in trial.shown.policies[before:]:
            assert policy.key in elites, (trial.generation, policy.key)
            genome, d_end = elites[policy.key]
            assert np.array_equal(policy.genome, genome) and policy.d_end == d_end
            from_the_last_batch += policy.key in last_batch
    # generation 0's archive is empty: the first pair waits for two elites
    assert trial.preferences.history[0].generation >= 1
    assert len(trial.shown.policies) >= 4
    assert from_the_last_batch < len(trial.shown.policies)  # elites outlive their batch
    # what is kept beside the elites stays within the result archive
    assert set(trial.search.kept) <= set(
        np.asarray(trial.search.result_archive.data()["genome_id"]).tolist()
    )


def test_under_qd_and_fresh_starts_the_user_watches_an_elites_own_run():
    trial = Trial(qd("map-elites", "ppl", generations=8, query_interval=2, task=FRESH))
    while not trial.done:
        elites = set(_elites_by_id(trial))
        kept = dict(trial.search.kept)
        before = len(trial.shown.policies)
        trial.step()
        for policy in trial.shown.policies[before:]:
            assert policy.key in elites
            assert policy.start_hips == kept[policy.key].start is not None
            assert policy.d_end == float(kept[policy.key].seen.d_end[0])
    assert len(trial.shown.policies) >= 2


def test_a_qd_trial_without_a_user_keeps_nothing_beside_its_elites():
    trial = Trial(qd("map-elites"))
    for _ in range(3):
        trial.step()
    assert trial.search.kept == {}


@pytest.mark.parametrize("search", QD_SEARCHES)
@pytest.mark.bit_exact
def test_a_qd_trial_with_a_user_repeats_and_resumes_bit_for_bit(search):
    config = qd(search, "fs-ppl", generations=9, query_interval=2, checkpoint_every=3)
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    assert len(whole.preferences) >= 3
    assert digest(whole) == digest(run_trial(config))
    for generation in (3, 6):
        assert digest(run_trial(config, resume_from=checkpoints[generation])) == digest(whole)


def test_a_qd_search_pickled_before_it_kept_anything_still_loads():
    import pickle

    trial = Trial(qd("map-elites"))
    trial.step()
    state = pickle.loads(pickle.dumps(trial.search))
    del state.__dict__["kept"]
    assert pickle.loads(pickle.dumps(state)).kept == {}
