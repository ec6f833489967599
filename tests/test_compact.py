"""``prefevo compact``: a compact store tightened in place keeps every row and value, is
left as it is once tight, refuses a full store, and goes on extending; the committed
stores are tightened, and ``results/`` stays within its bound."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from prefevo.cli import main
from prefevo.run.driver import run_experiment
from prefevo.run.experiment import experiment_from_dict
from prefevo.store import Store, StoreError
from prefevo.store import compact as compact_module
from prefevo.store.compact import ARRAY_COLUMNS, PAGE_SIZE, WITHOUT_ROWID_TABLES, tighten
from prefevo.store.schema import NPY_MAGIC, array_to_blob, blob_to_array, deflate_blob
from stored_trials import small_experiment

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
RESULTS_BOUND = 44 * 2**20
"""The most the files under results/ may hold together (bytes). 40 MiB when the stores
were first tightened (37 MB); 44 for the rays' short arms at five seeds and NSGA-II's
row at twenty (41.7 MB with eight of the eleven arms at five; the other three add about
0.6 MB: each store keeps its trials' final populations, which the final-choice
what-ifs run again). 42.0 MB with the placed world's stores, and 40.6 MB once paper.db
and ablation.db, the stores of schema version 1, were rebuilt WITHOUT ROWID as the
others are (1.3 MB less); 42.8 MB with the placed world's yardstick (its FS and relay at
twenty seeds and five more arms in results/peers/placed-*.db)."""

SMALL = small_experiment("t", generations=3, variants=["fs", "ppl"], user_models=["mlp"])


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """A real experiment (an FS and a PPL trial of 3 generations) and its compact store."""
    folder = tmp_path_factory.mktemp("compact")
    full = folder / "r.db"
    with Store(full) as store:
        run_experiment(experiment_from_dict(SMALL), store, workers=1)
    assert main(["export", str(full), "--format", "store", "--out", str(folder / "c")]) == 0
    return full, folder / "c" / "r.db"


def everything(path):
    """What the store's reader gives of every trial."""
    with Store(path, readonly=True) as store:
        out = []
        for row in store.trials():
            result = store.result(row.id) if row.status == "done" else None
            out.append((row, store.generations(row.id), store.preferences(row.id), result))
        return out, store.held_out_rows()


def same(a, b):
    """Equal, arrays bit for bit."""
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def definitions(path):
    db = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
    try:
        return dict(db.execute("SELECT name, sql FROM sqlite_master WHERE sql IS NOT NULL"))
    finally:
        db.close()


def test_an_array_reads_back_deflated_or_not():
    genomes = np.repeat(np.arange(40.0)[None], 30, axis=0)
    blob = array_to_blob(genomes)
    deflated = deflate_blob(blob)
    assert len(deflated) < len(blob) and not deflated.startswith(NPY_MAGIC)
    assert deflate_blob(deflated) == deflated  # already deflated: as it is
    for stored in (blob, deflated):
        assert same(blob_to_array(stored), genomes)
    with pytest.raises(ValueError, match="neither an array's .npy bytes"):
        blob_to_array(b"not an array")


def test_a_tightened_store_keeps_every_row_and_the_report(stores, tmp_path, capsys):
    _, compact = stores
    loose, tight = tmp_path / "loose" / "r.db", tmp_path / "tight" / "r.db"
    for path in (loose, tight):
        path.parent.mkdir()
        shutil.copy(compact, path)
    before = everything(loose)
    capsys.readouterr()
    assert main(["compact", str(tight)]) == 0
    line = capsys.readouterr().out
    assert "generations, preferences without rowid" in line and "arrays deflated" in line
    assert tight.stat().st_size < loose.stat().st_size
    assert same(everything(tight), before)
    old, new = definitions(loose), definitions(tight)
    for table in WITHOUT_ROWID_TABLES:
        assert new.pop(table) == old.pop(table) + " WITHOUT ROWID"
    assert new == old
    # tight: left as it is, byte for byte, with nothing beside it
    data = tight.read_bytes()
    assert main(["compact", str(tight)]) == 0
    assert "already tight" in capsys.readouterr().out and tight.read_bytes() == data
    assert [p.name for p in tight.parent.iterdir()] == ["r.db"]
    reports = []  # the report computes the held-out outcomes and keeps them: in both
    for path in (loose, tight):
        assert main(["report", str(path), "--experiment", "t", "--json"]) == 0
        reports.append(capsys.readouterr().out)
    assert reports[0] == reports[1] and '"conditions"' in reports[0]


def test_a_tightened_store_goes_on(stores, tmp_path, capsys):
    """More replicates extend a tightened store as they do a compact one; tightened
    again, the new rows are deflated too."""
    _, compact = stores
    tight = tmp_path / "r.db"
    shutil.copy(compact, tight)
    tighten(tight)
    with Store(tight) as store:
        progress = run_experiment(experiment_from_dict({**SMALL, "trials": 2}), store, workers=1)
        assert progress.done == 4 and progress.failed == 0
    assert tighten(tight).deflated == 2 * len(ARRAY_COLUMNS["results"])
    assert main(["report", str(tight), "--experiment", "t", "--json"]) == 0


def test_a_full_store_and_other_files_are_refused(stores, tmp_path, capsys):
    full, _ = stores
    data = full.read_bytes()
    assert main(["compact", str(full)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a full store, not a compact one" in err
    assert full.read_bytes() == data
    (tmp_path / "x.txt").write_text("x")
    for path in (tmp_path / "none.db", tmp_path / "x.txt"):
        assert main(["compact", str(path)]) == 2
        assert capsys.readouterr().err.startswith("prefevo compact: error:")


def test_a_row_that_would_differ_leaves_the_store_as_it_was(stores, tmp_path, monkeypatch):
    _, compact = stores
    store = tmp_path / "r.db"
    shutil.copy(compact, store)
    data = store.read_bytes()

    def wrong(blob):
        array = blob_to_array(blob)
        return deflate_blob(array_to_blob(array + 1)) if array.dtype.kind == "f" else blob

    monkeypatch.setattr(compact_module, "deflate_blob", wrong)
    with pytest.raises(StoreError, match="a row of results differs"):
        tighten(store)
    assert store.read_bytes() == data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.db"]


def loosened_version_1_store(path, trials=(1, 2, 5)):
    """A small store of schema version 1 as ``prefevo export`` wrote one, before it was
    tightened: ``results/paper.db``'s first FS, PPL and FS-PPL trials (the rest deleted),
    its ``generations`` and ``preferences`` rowid tables again, on 4 KiB pages."""
    shutil.copy(RESULTS / "paper.db", path)
    db = sqlite3.connect(path, isolation_level=None)
    try:
        assert dict(db.execute("SELECT key, value FROM meta"))["schema_version"] == "1"
        db.execute("BEGIN")
        for table in WITHOUT_ROWID_TABLES:
            (sql,) = db.execute("SELECT sql FROM sqlite_master WHERE name = ?", (table,)).fetchone()
            db.execute(f"ALTER TABLE {table} RENAME TO _old_{table}")
            db.execute(sql.removesuffix(" WITHOUT ROWID"))
            db.execute(f"INSERT INTO {table} SELECT * FROM _old_{table}")
            db.execute(f"DROP TABLE _old_{table}")
        keep = ", ".join(str(i) for i in trials)
        for table in ("generations", "preferences", "results"):
            db.execute(f"DELETE FROM {table} WHERE trial_id NOT IN ({keep})")
        db.execute(f"DELETE FROM trials WHERE id NOT IN ({keep})")
        db.execute("COMMIT")
        db.execute("PRAGMA page_size = 4096")
        db.execute("VACUUM")
    finally:
        db.close()
    return path


def test_a_version_1_store_is_tightened_and_stays_version_1(tmp_path, capsys):
    """A store of the first schema is rebuilt as a newer one is: every row reads back
    the same, its tables are its definitions WITHOUT ROWID, and its schema_version says
    it is still the first schema's (a reader reads it as before)."""
    loose = loosened_version_1_store(tmp_path / "loose.db")
    tight = tmp_path / "tight" / "paper.db"
    tight.parent.mkdir()
    shutil.copy(loose, tight)
    old = definitions(loose)
    assert not any(old[table].endswith("WITHOUT ROWID") for table in WITHOUT_ROWID_TABLES)
    before = everything(loose)
    assert len(before[0]) == 3 and all(len(g) == 150 for _, g, _, _ in before[0])
    assert sum(len(p) for _, _, p, _ in before[0]) > 0
    done = tighten(tight)
    assert done.rebuilt == WITHOUT_ROWID_TABLES and done.deflated == 0
    assert done.after < done.before
    assert same(everything(tight), before)
    assert compact_module.same_rows(loose, tight, WITHOUT_ROWID_TABLES) == done.rows
    new = definitions(tight)
    for table in WITHOUT_ROWID_TABLES:
        assert new.pop(table) == old.pop(table) + " WITHOUT ROWID"
    assert new == old
    with Store(tight, readonly=True) as store:
        assert store.query("SELECT value FROM meta WHERE key = 'schema_version'")[0][0] == "1"
    data = tight.read_bytes()
    assert tighten(tight).rebuilt == () and tight.read_bytes() == data
    assert [p.name for p in tight.parent.iterdir()] == ["paper.db"]


def committed_stores():
    return sorted(RESULTS.rglob("*.db"))


@pytest.mark.parametrize("path", committed_stores(), ids=lambda p: str(p.relative_to(RESULTS)))
def test_the_committed_stores_are_tightened(path):
    """Every store under results/ is as ``prefevo compact`` leaves it (docs/replication.md
    says how they are made)."""
    db = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
    try:
        meta = dict(db.execute("SELECT key, value FROM meta"))
        assert "compact_of" in meta
        assert db.execute("PRAGMA page_size").fetchone()[0] == PAGE_SIZE
        assert db.execute("PRAGMA freelist_count").fetchone()[0] == 0
        tables = dict(db.execute("SELECT name, sql FROM sqlite_master WHERE type = 'table'"))
        for table in WITHOUT_ROWID_TABLES:  # of every schema version, the first's too
            assert tables[table].endswith(" WITHOUT ROWID"), table
        for table, columns in ARRAY_COLUMNS.items():
            for column in columns if table in tables else ():
                sql = f"SELECT {column} FROM {table} WHERE {column} IS NOT NULL"
                loose = [b for (b,) in db.execute(sql) if bytes(b).startswith(NPY_MAGIC)]
                assert all(deflate_blob(b) == bytes(b) for b in loose), (table, column)
    finally:
        db.close()


def test_the_committed_results_are_within_bounds():
    # SQLite's -shm and -wal files beside a store a reader left open are not committed
    transient = ("-shm", "-wal")
    held = sum(
        p.stat().st_size
        for p in RESULTS.rglob("*")
        if p.is_file() and not p.name.endswith(transient)
    )
    assert held < RESULTS_BOUND, (
        f"results/ holds {held / 2**20:.1f} MB, over {RESULTS_BOUND / 2**20:.0f} MB: "
        "tighten new stores with prefevo compact (docs/replication.md)"
    )
