"""The held-out outcome: a trial's final best robot from starts no selection saw, computed
once, stored with the engine it was computed under, and what every report tests."""

import json
from pathlib import Path

import numpy as np
import pytest

from prefevo.analysis.report import held_out as held_out_module
from prefevo.analysis.report.held_out import StoreSaver, trial_outcomes
from prefevo.cli import main
from prefevo.config import stored_trial_config
from prefevo.engine import current_engine, deciding_for
from prefevo.run.robustness import REACHED_WITHIN, ROBUST_STARTS, held_out_d_ends, start_angles
from prefevo.store import Store
from prefevo.world import load_world, world_named
from stored_trials import make_stored_trial

ROOT = Path(__file__).resolve().parents[1]


def test_a_robot_that_stands_still_ends_where_it_started():
    """Every held-out start leaves a still robot at the start: its held-out dEnd is the
    start's distance to the light (4.8 m in v2), from every start, and it never arrives."""
    v2 = world_named("v2")
    d_ends = held_out_d_ends(np.zeros(40), v2.task, v2.robot)
    distance = float(np.hypot(*np.subtract(v2.task.target, v2.task.start)))
    assert d_ends.shape == (1, ROBUST_STARTS)
    assert d_ends.mean() == pytest.approx(distance, abs=0.01)
    assert np.all(d_ends > REACHED_WITHIN)


def test_the_v2_half_upper_bound_reaches_the_light_from_most_held_out_starts():
    """docs/robustness/v2-half-upper-bound-g600.npy: the upper-bound search's robot, which
    reached the light from 18 of 20 starts drawn outside the project; from the project's
    held-out starts, 17 of 20."""
    world = load_world(ROOT / "experiments/worlds/v2-half.toml")
    genome = np.load(ROOT / "docs/robustness/v2-half-upper-bound-g600.npy")
    d_ends = held_out_d_ends(genome, world.task, world.robot)
    share = float(np.mean(d_ends < REACHED_WITHIN))
    assert 0.8 <= share <= 0.95
    assert d_ends.mean() < 1.0


def test_the_held_out_starts_are_fixed_and_not_the_exact_one():
    angles = start_angles(ROBUST_STARTS, 0.5)
    assert np.array_equal(angles, start_angles(ROBUST_STARTS, 0.5))
    assert np.all(np.abs(angles) <= np.radians(0.5)) and np.all(angles != 0.0)


@pytest.fixture
def stored(tmp_path):
    db = tmp_path / "r.db"
    with Store(db) as store:
        ids = [make_stored_trial(store, "fs", generations=10, seed=s) for s in (1, 2)]
    return db, ids


def test_outcomes_are_computed_once_stored_and_recomputed_only_when_asked(stored, monkeypatch):
    db, ids = stored
    with Store(db) as store:
        rows = [store.trial(i) for i in ids]
        first = trial_outcomes(store, rows, save=store.save_held_out)
        assert sorted(first) == ids
        for trial_id in ids:
            result = store.result(trial_id)
            best = result["final_genomes"][int(np.argmin(result["final_d_end"]))]
            config = stored_trial_config(store.trial(trial_id).config_json)
            expected = held_out_d_ends(best, config.task, config.robot)[0]
            outcome = first[trial_id].final
            assert outcome.generation == 10
            assert outcome.mean_d_end == float(expected.mean())
            assert outcome.share == float(np.mean(expected < REACHED_WITHIN))
            assert outcome.engine == {k: current_engine()[k] for k in deciding_for(False)}
        (row,) = [r for r in store.held_out_rows([ids[0]])]
        assert row["starts"] == ROBUST_STARTS and row["d_ends"].shape == (ROBUST_STARTS,)

        def no_simulation(*args, **kwargs):
            raise AssertionError("a stored outcome was simulated again")

        monkeypatch.setattr(held_out_module, "held_out_d_ends", no_simulation)
        again = trial_outcomes(store, rows)
        assert {i: o.final for i, o in again.items()} == {i: o.final for i, o in first.items()}
        with pytest.raises(AssertionError, match="simulated again"):
            trial_outcomes(store, rows, recompute=True)
        # without compute, a trial with nothing stored is left out
        assert trial_outcomes(Store(db, readonly=True), rows, compute=False).keys() == first.keys()


def test_held_out_runs_for_trials_of_another_engine_are_warned_of(stored):
    """Outcomes computed here for a trial made under another numpy SIMD level are this
    engine's, not the trial's: one warning names the difference and the trials; a
    trial of this engine, or an outcome already stored, is computed with no warning."""
    import sqlite3
    import warnings

    db, ids = stored
    other = "X86_V2" if current_engine()["simd"] != "X86_V2" else "X86_V3"
    raw = sqlite3.connect(db)
    (engine_json,) = raw.execute(
        "SELECT engine_json FROM trials WHERE id = ?", (ids[0],)
    ).fetchone()
    engine = {**json.loads(engine_json), "simd": other}
    raw.execute("UPDATE trials SET engine_json = ? WHERE id = ?", (json.dumps(engine), ids[0]))
    raw.commit()
    raw.close()
    with Store(db) as store:
        with pytest.warns(UserWarning, match=f"numpy SIMD {other} -> .* \\(1 trials\\)"):
            trial_outcomes(store, [store.trial(ids[0])], save=store.save_held_out)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            trial_outcomes(store, [store.trial(i) for i in ids], save=store.save_held_out)


def test_the_held_out_curve_takes_the_snapshots_best_robots(stored):
    db, ids = stored
    with Store(db) as store:
        rows = [store.trial(ids[0])]
        outcomes = trial_outcomes(store, rows, every=5, save=store.save_held_out)
        curve = outcomes[ids[0]].curve
        assert [point.generation for point in curve] == [5, 10]
        assert curve[-1] == outcomes[ids[0]].final
        # the generation-5 robot is the snapshot's member named by the record's best id
        (snapshot,) = [s for s in store.snapshots(ids[0]) if s["generation"] == 5]
        record = store.generations(ids[0])[4]
        member = int(np.flatnonzero(snapshot["ids"] == record["best_d_end_genome_id"])[0])
        config = stored_trial_config(store.trial(ids[0]).config_json)
        d_ends = held_out_d_ends(snapshot["genomes"][member], config.task, config.robot)
        assert curve[0].mean_d_end == float(d_ends.mean())


def test_a_saver_writes_after_the_reader_and_says_why_it_could_not(stored, tmp_path):
    db, ids = stored
    with Store(db, readonly=True) as reader, StoreSaver(db) as saver:
        trial_outcomes(reader, [reader.trial(i) for i in ids], save=saver)
        with Store(db, readonly=True) as other:
            assert other.held_out_rows() == []  # nothing written while reading
    assert saver.saved == 2 and saver.problem is None
    with Store(db, readonly=True) as reader:
        assert len(reader.held_out_rows()) == 2
    not_a_store = tmp_path / "notes.txt"
    not_a_store.write_text("not a database")
    refused = StoreSaver(not_a_store)
    with Store(db, readonly=True) as reader:
        refused(reader.held_out_rows())
    refused.close()
    assert "not a SQLite database" in str(refused.problem) and refused.saved == 0
    assert not_a_store.read_text() == "not a database"


def test_the_report_tests_the_held_out_outcome_and_keeps_the_exact_start_beside_it(stored, capsys):
    db, ids = stored
    assert main(["report", str(db), "--json"]) == 0
    numbers = json.loads(capsys.readouterr().out)
    assert numbers["held_out"]["starts"] == ROBUST_STARTS
    (condition,) = numbers["conditions"]
    fs = condition["variants"]["fs"]
    with Store(db, readonly=True) as store:
        rows = [store.trial(i) for i in ids]
        outcomes = trial_outcomes(store, rows, compute=False)
    values = [outcomes[i].final.mean_d_end for i in ids]
    assert fs["held_out_median"] == pytest.approx(float(np.median(values)))
    assert fs["held_out_share"] == pytest.approx(np.mean([outcomes[i].final.share for i in ids]))
    assert condition["outcome"] == "held-out"
    assert "tests_exact_start" in condition


def test_show_says_the_held_out_outcome_beside_the_exact_start(stored, capsys, tmp_path):
    db, ids = stored
    assert main(["show", str(db), "--trial", str(ids[0]), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert f"trial {ids[0]}'s final best robot from 20 held-out starts" in out
    assert "from the exact start" in out


def test_a_compact_store_keeps_the_held_out_outcomes(stored, tmp_path, capsys):
    db, ids = stored
    assert main(["report", str(db), "--json", "--every", "5"]) == 0
    capsys.readouterr()
    assert main(["export", str(db), "--format", "store", "--out", str(tmp_path / "c")]) == 0
    capsys.readouterr()
    (compact,) = (tmp_path / "c").glob("*.db")
    with Store(compact, readonly=True) as small, Store(db, readonly=True) as full:
        assert small.snapshots(ids[0]) == []
        kept = trial_outcomes(small, small.trials(), compute=False, every=5)
        whole = trial_outcomes(full, full.trials(), compute=False, every=5)
        assert {i: o.curve for i, o in kept.items()} == {i: o.curve for i, o in whole.items()}
        assert len(kept[ids[0]].curve) == 2


def test_the_committed_held_out_outcomes_are_their_trials_engines():
    """Every held-out outcome in results/ was computed under the engine its trial ran
    under (MuJoCo, numpy, its SIMD level, numba, Python): a table's row must not mix
    engines."""
    import sqlite3

    from prefevo.engine import engine_differences

    elsewhere = {}
    for path in sorted((ROOT / "results").rglob("*.db")):
        db = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
        try:
            tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master")}
            if "held_out" not in tables:
                continue
            sql = (
                "SELECT h.engine_json, t.engine_json FROM held_out h "
                "JOIN trials t ON t.id = h.trial_id WHERE t.engine_json IS NOT NULL"
            )
            count = sum(
                bool(engine_differences(json.loads(trial), json.loads(judged), learning=False))
                for judged, trial in db.execute(sql)
            )
        finally:
            db.close()
        if count:
            elsewhere[path.name] = count
    assert elsewhere == {}
