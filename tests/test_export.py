"""Export to CSV (standard library) and Parquet (pyarrow): columns, rows, round trips."""

import csv
import sys

import pytest

from prefevo.analysis.report import export
from prefevo.cli import main
from prefevo.run.driver import run_experiment
from prefevo.run.experiment import experiment_from_dict
from prefevo.store import GENERATION_FIELDS, Store
from stored_trials import small_experiment
from test_stats import fill_store  # the hand-made store shared by the analysis tests

SMALL = small_experiment("t", generations=3)


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    """A real experiment (7 trials of 3 generations) and a hand-made one, in one store."""
    path = tmp_path_factory.mktemp("export") / "r.db"
    with Store(path) as store:
        run_experiment(experiment_from_dict(SMALL), store, workers=1)
    fill_store(path).close()
    return path


def read_csv(path):
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_csv_tables_have_the_columns_and_rows(db, tmp_path):
    with Store(db, readonly=True) as store:
        written = export.export_tables(store, tmp_path / "x")
        trials = store.trials()
        generations = sum(len(store.generations(t.id)) for t in trials)
        preferences = sum(len(store.preferences(t.id)) for t in trials)
    assert set(written) == {"trials", "generations", "preferences", "answers"}
    assert len(trials) == 7 + 10
    counts = [count for _, count in written.values()]
    assert counts == [len(trials), generations, preferences, 0]  # no person answered here
    # real: 7 trials x 3; hand: six curves of 3, one of 2, and the running trial's one
    assert generations == 7 * 3 + (6 * 3 + 2) + 1
    rows = read_csv(tmp_path / "x" / "trials.csv")
    assert list(rows[0]) == [name for name, _ in export.TRIAL_COLUMNS]
    assert len(rows) == len(trials)
    real = [r for r in rows if r["experiment"] == "t"]
    assert all(r["mujoco_version"] and r["machine"] and r["status"] == "done" for r in real)
    assert {r["variant"] for r in real} == {"fs", "ppl", "fs-ppl"}
    assert [r["user_model"] for r in real if r["variant"] == "fs"] == [""]  # missing: empty
    hand = {r["grid_index"]: r for r in rows if r["experiment"] == "hand"}
    assert hand["2"]["status"] == "pending" and hand["2"]["mujoco_version"] == ""
    assert hand["0"]["cpu_seconds"] == "1.5" and hand["0"]["best_d_end"] == "3.0"
    assert "simulated | failure" in hand["8"]["error"]
    gens = read_csv(tmp_path / "x" / "generations.csv")
    assert list(gens[0])[:7] == ["trial_id", "experiment", "variant", "user_model"] + [
        "replicate",
        "seed",
        "status",
    ]
    assert set(GENERATION_FIELDS) <= set(gens[0])  # every recorded field is exported
    assert {g["status"] for g in gens if g["experiment"] == "hand"} == {"done", "running"}
    prefs = read_csv(tmp_path / "x" / "preferences.csv")
    assert list(prefs[0]) == [name for name, _ in export.PREFERENCE_COLUMNS]
    assert all(p["answer"] in {"1", "-1", "0"} for p in prefs)
    header = (tmp_path / "x" / "answers.csv").read_text().splitlines()
    assert header == [",".join(name for name, _ in export.ANSWER_COLUMNS)]


def test_one_experiment_only(db, tmp_path):
    with Store(db, readonly=True) as store:
        written = export.export_tables(store, tmp_path / "x", experiment="t")
    assert written["trials"][1] == 7
    assert written["generations"][1] == 21
    assert {r["experiment"] for r in read_csv(written["generations"][0])} == {"t"}


def test_parquet_round_trips(db, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    with Store(db, readonly=True) as store:
        written = export.export_tables(store, tmp_path / "p", "parquet")
        expected = {t.id: t for t in store.trials()}
        first = store.generations(1)
    trials = pq.read_table(written["trials"][0])
    assert trials.num_rows == len(expected)
    assert trials.schema.field("best_d_end").type == "double"
    assert trials.schema.field("seed").type == "int64"
    assert trials.schema.field("user_model").type == "string"
    for row in trials.to_pylist():
        stored = expected[row["id"]]
        assert (row["variant"], row["user_model"], row["seed"], row["status"]) == (
            stored.variant,
            stored.user_model,
            stored.seed,
            stored.status,
        )
        assert row["best_d_end"] == stored.best_d_end  # exactly, None included
    gens = pq.read_table(written["generations"][0]).to_pylist()
    mine = [g for g in gens if g["trial_id"] == 1]
    assert [g["best_d_end"] for g in mine] == [g["best_d_end"] for g in first]
    assert written["preferences"][1] == pq.read_table(written["preferences"][0]).num_rows


def test_export_command_csv_and_parquet(db, tmp_path, capsys):
    assert main(["export", str(db), "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "trials.csv (17 rows)" in out
    pytest.importorskip("pyarrow")
    args = ["export", str(db), "--format", "parquet", "--experiment", "t"]
    assert main([*args, "--out", str(tmp_path / "p")]) == 0
    assert "trials.parquet (7 rows)" in capsys.readouterr().out


def test_parquet_without_pyarrow_names_the_extra(db, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    out = tmp_path / "p"
    assert main(["export", str(db), "--format", "parquet", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'prefevo[export]'" in err
    assert not out.exists()  # nothing half-written


def test_export_of_an_unknown_experiment(db, tmp_path, capsys):
    assert main(["export", str(db), "--out", str(tmp_path / "e"), "--experiment", "zz"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no experiment 'zz'" in err


def test_export_of_an_unknown_format(db, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:  # argparse's own check, exit code 2
        main(["export", str(db), "--out", str(tmp_path / "e"), "--format", "xlsx"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid choice: 'xlsx'" in err


def test_export_to_a_file_path_is_one_line(db, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["export", str(db), "--out", str(blocker)]) == 2
    err = capsys.readouterr().err
    assert (
        err.count("\n") == 1
        and err.startswith("prefevo export: error:")
        and "is a file, not a folder" in err
    )


def test_a_compact_store_reports_the_same_numbers_and_extends(db, tmp_path, capsys):
    """What the project commits: no checkpoints, snapshots or pickles; every number
    of the report unchanged; explain says why it cannot run; the experiment goes on."""
    import shutil

    source = tmp_path / "r.db"
    shutil.copy(db, source)
    before = source.read_bytes()
    assert main(["export", str(source), "--format", "store", "--out", str(tmp_path / "c")]) == 0
    compact = tmp_path / "c" / "r.db"
    assert source.read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["r.db"]  # no -wal beside it
    capsys.readouterr()
    reports = []
    for path in (source, compact):
        assert main(["report", str(path), "--experiment", "t", "--json"]) == 0
        reports.append(capsys.readouterr().out)
    assert reports[0] == reports[1] and '"conditions"' in reports[0]
    with Store(compact, readonly=True) as store:
        assert store.compact_of == "r.db"
        counts = {
            table: store._db.execute(f"SELECT count(*) FROM {table}").fetchone()[0]
            for table in ("checkpoints", "snapshots", "trials", "generations", "preferences")
        }
        pickles = store._db.execute("SELECT count(user_model) FROM results").fetchone()[0]
        learned = next(r.id for r in store.trials("t") if r.variant == "ppl")
    assert counts["checkpoints"] == counts["snapshots"] == pickles == 0
    assert counts["trials"] > 0 and counts["generations"] > 0 and counts["preferences"] > 0
    assert main(["explain", str(compact), "--trial", str(learned)]) == 2
    assert "compact store" in capsys.readouterr().err
    # the export never overwrites, not even its own source's name
    assert main(["export", str(compact), "--format", "store", "--out", str(tmp_path / "c")]) == 2
    # more replicates extend the committed store: finished trials need no checkpoint
    with Store(compact) as store:
        progress = run_experiment(experiment_from_dict({**SMALL, "trials": 2}), store, workers=1)
        assert progress.done == 14 and progress.failed == 0
