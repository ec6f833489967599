"""The results store: what it records about the code that made a result."""

import subprocess
from pathlib import Path

import prefevo
from prefevo.store import Store
from stored_trials import make_stored_trial

ROOT = Path(prefevo.__file__).resolve().parents[2]


def test_a_stored_trial_names_the_commit_that_made_it(tmp_path):
    # read afresh: the version is cached for the process's life, and a commit made while
    # the suite runs would otherwise leave it naming the commit before
    prefevo.code_version.cache_clear()
    version = prefevo.code_version()
    assert version.startswith(prefevo.__version__)
    if (ROOT / ".git").exists():  # a checkout: the version names its commit
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        assert f"+g{head}" in version
    with Store(tmp_path / "r.db") as store:
        trial_id = make_stored_trial(store, "fs", generations=1, population=4, steps=20)
        assert store.environment_of(trial_id)["prefevo_version"] == version


def test_the_generations_table_is_the_record_and_unchanged(tmp_path):
    """The table is derived from GenerationRecord: same columns, in order, and the
    same columns, types, constraints and primary key as results/paper.db, the record of
    the first schema, written before it was derived (tightened, paper.db's table is
    that definition WITHOUT ROWID: the same columns and key, stored on the key)."""
    import sqlite3
    from dataclasses import fields

    from prefevo.store.records import GenerationRecord

    def table(path):
        """The definition (less a WITHOUT ROWID) and every column's PRAGMA table_info:
        position, name, type, NOT NULL, default and place in the primary key."""
        db = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
        try:
            sql = "SELECT sql FROM sqlite_master WHERE name = 'generations'"
            definition = db.execute(sql).fetchone()[0].removesuffix(" WITHOUT ROWID")
            return definition, db.execute("PRAGMA table_info(generations)").fetchall()
        finally:
            db.close()

    Store(tmp_path / "new.db").close()
    new, first = table(tmp_path / "new.db"), table(ROOT / "results" / "paper.db")
    assert new == first
    info = new[1]
    assert [row[1] for row in info] == ["trial_id", *(f.name for f in fields(GenerationRecord))]
    key = [row[1] for row in sorted(info, key=lambda row: row[5]) if row[5] > 0]
    assert key == ["trial_id", "generation"]


def test_configs_and_the_store_load_without_the_engines():
    """Reading a config or a results store must not load MuJoCo or scikit-learn."""
    import sys

    code = (
        "import sys, prefevo.config, prefevo.world, prefevo.store, prefevo.vocabulary, "
        "prefevo.store.files, prefevo.store.records; "
        "print(sorted(m for m in ('mujoco', 'sklearn', 'scipy', 'numba') if m in sys.modules))"
    )
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert loaded.returncode == 0, loaded.stderr
    assert loaded.stdout.strip() == "[]"
