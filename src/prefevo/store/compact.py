"""Tighten a compact results store in place: every row and every value kept, in less room.

A compact store (``prefevo export FULL.db --format store``) has no checkpoints, no
population snapshots and no pickled user models; what is left is every experiment,
trial, generation record, preference, final population, held-out outcome and a
person's answers. :func:`tighten` (``prefevo compact STORE.db...``) keeps all of it and
stores it in less room; it is how the stores under ``results/`` are committed:

* the arrays of ``results`` (a trial's final population: genomes, ages, qualities,
  ids, dEnds) and of ``held_out`` (the dEnds of the held-out starts) are deflated:
  zlib over the same .npy bytes (:func:`prefevo.store.schema.deflate_blob`; the
  reader reads either). A final population deflates to about half: its members
  are children of a few parents, and share most of their weights;
* ``generations`` and ``preferences`` become ``WITHOUT ROWID`` tables on the
  primary key they already had: a rowid table keeps its rows in rowid order and the
  key in an index beside them, a second copy of every key; keyed on it, the rows are
  the key's index. A store of every schema version is rebuilt, version 1
  (``results/paper.db``, ``results/ablation.db``) too: the definition is the one it
  was written with and ``WITHOUT ROWID``, the columns and key the same, and its
  ``schema_version`` stays the version that wrote it (a reader reads it as before);
* the pages are 1 KiB, not SQLite's 4 KiB (a compact store's many empty tables take
  a page each), and the file is vacuumed.

No table, column, row or value changes: before the tightened copy replaces the
store, every table is read back from both, row by row in key order, the arrays
decoded and compared bit for bit, and a difference leaves the store as it was
(:class:`~prefevo.store.reader.StoreError`). Readers, ``report``, ``plot``,
``export``, the scripts' SQL and ``prefevo experiment`` (which extends a compact
store, writing its new rows as a new store's) see the same store. A tightened store
is left as it is, byte for byte. A full store is refused: it is an experiment's,
which may be running, and its checkpoints are what it resumes from.

This module imports nothing heavy.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import zip_longest
from pathlib import Path
from typing import Any

from prefevo.store.files import connect_readonly, database_problem
from prefevo.store.reader import StoreError
from prefevo.store.schema import NPY_MAGIC, blob_to_array, deflate_blob

#: The tables rebuilt ``WITHOUT ROWID`` (their primary key is the rows' order).
WITHOUT_ROWID_TABLES = ("generations", "preferences")

#: The array columns deflated, by table.
ARRAY_COLUMNS: dict[str, tuple[str, ...]] = {
    "results": ("final_genomes", "final_ages", "final_qualities", "final_ids", "final_d_end"),
    "held_out": ("d_ends",),
}

#: The page size of a tightened store, in bytes.
PAGE_SIZE = 1024


@dataclass(frozen=True)
class Tightened:
    """What :func:`tighten` did to one store."""

    path: Path
    before: int
    """The file's size in bytes before."""
    after: int
    rebuilt: tuple[str, ...]
    """The tables rebuilt ``WITHOUT ROWID`` (none where they were already)."""
    deflated: int
    """The arrays deflated (none where they were already)."""
    rows: int
    """The rows read back the same from both files."""

    def line(self) -> str:
        """One line for the command line."""
        done = []
        if self.rebuilt:
            done.append(f"{', '.join(self.rebuilt)} without rowid")
        if self.deflated:
            done.append(f"{self.deflated:,} arrays deflated")
        what = "; ".join(done) if done else "already tight"
        return (
            f"{self.path}: {self.before / 2**20:.1f} MB -> {self.after / 2**20:.1f} MB "
            f"({what}; {self.rows:,} rows read back the same)"
        )


def tighten(path: str | Path) -> Tightened:
    """Tighten the compact store at ``path`` in place (see the module docstring).

    The work is done on a copy beside it (``NAME.db.tightening``), which replaces the
    store only once every row has been read back the same; a killed run leaves the
    store as it was. StoreError for a store that is not a compact one, or where a
    row would differ."""
    path = Path(path)
    tight = _compact_store(path)
    work = path.with_name(path.name + ".tightening")
    work.unlink(missing_ok=True)
    before = path.stat().st_size
    shutil.copyfile(path, work)
    shutil.copymode(path, work)
    try:
        db = sqlite3.connect(work, isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode = DELETE")
            db.execute("BEGIN IMMEDIATE")
            rebuilt = _rebuild_without_rowid(db)
            deflated = _deflate_arrays(db)
            db.execute("COMMIT")
            db.execute(f"PRAGMA page_size = {PAGE_SIZE}")
            db.execute("VACUUM")
            verdict = [row[0] for row in db.execute("PRAGMA integrity_check")]
        finally:
            db.close()
        if verdict != ["ok"]:
            raise StoreError(f"{str(path)!r}: the tightened copy is not sound ({verdict[0]})")
        rows = same_rows(path, work, rebuilt)
        if rebuilt or deflated or not tight:  # else the same file, its counters aside
            os.replace(work, path)
    finally:
        work.unlink(missing_ok=True)
    return Tightened(path, before, path.stat().st_size, rebuilt, deflated, rows)


def _compact_store(path: Path) -> bool:
    """Whether the pages of the compact store at ``path`` are :data:`PAGE_SIZE` with
    none free; StoreError for another file."""
    if not path.exists():
        raise StoreError(f"{str(path)!r} does not exist")
    problem = database_problem(path, "results", write=True)
    if problem is not None:
        raise StoreError(problem)
    wal = path.with_name(path.name + "-wal")
    if wal.exists() and wal.stat().st_size > 0:
        raise StoreError(f"{str(path)!r} is being written (its -wal holds commits)")
    db = connect_readonly(path)
    try:
        meta = dict(db.execute("SELECT key, value FROM meta").fetchall())
        pages = db.execute("PRAGMA page_size").fetchone()[0]
        free = db.execute("PRAGMA freelist_count").fetchone()[0]
    finally:
        db.close()
    if "compact_of" not in meta:
        raise StoreError(
            f"{str(path)!r} is a full store, not a compact one; tighten the compact store "
            "prefevo export --format store writes of it"
        )
    return pages == PAGE_SIZE and free == 0


def _rebuild_without_rowid(db: sqlite3.Connection) -> tuple[str, ...]:
    """Rebuild :data:`WITHOUT_ROWID_TABLES` as ``WITHOUT ROWID`` tables, with the same
    definition, rows and indexes; the tables rebuilt."""
    rebuilt = []
    for table in WITHOUT_ROWID_TABLES:
        row = db.execute(
            "SELECT sql FROM sqlite_master WHERE type = 'table' AND name = ?", (table,)
        ).fetchone()
        if row is None or row[0].rstrip().upper().endswith("WITHOUT ROWID"):
            continue
        indexes = [
            sql
            for (sql,) in db.execute(
                "SELECT sql FROM sqlite_master WHERE type = 'index' AND tbl_name = ? "
                "AND sql IS NOT NULL",
                (table,),
            )
        ]
        old = f"_rowid_{table}"
        db.execute(f"ALTER TABLE {table} RENAME TO {old}")
        db.execute(row[0] + " WITHOUT ROWID")
        db.execute(f"INSERT INTO {table} SELECT * FROM {old}")
        db.execute(f"DROP TABLE {old}")
        for sql in indexes:
            db.execute(sql)
        rebuilt.append(table)
    return tuple(rebuilt)


def _deflate_arrays(db: sqlite3.Connection) -> int:
    """Deflate every array of :data:`ARRAY_COLUMNS`; how many were."""
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    count = 0
    for table, columns in ARRAY_COLUMNS.items():
        if table not in tables:
            continue
        for column in columns:
            rows = db.execute(f"SELECT rowid, {column} FROM {table}").fetchall()
            for rowid, blob in rows:
                if blob is None or not bytes(blob).startswith(NPY_MAGIC):
                    continue
                deflated = deflate_blob(blob)
                if deflated != bytes(blob):
                    update = f"UPDATE {table} SET {column} = ? WHERE rowid = ?"
                    db.execute(update, (deflated, rowid))
                    count += 1
    return count


def same_rows(original: str | Path, tightened: str | Path, rebuilt: tuple[str, ...] = ()) -> int:
    """The rows of every table of ``original``, read back the same from ``tightened``
    (the arrays decoded and compared bit for bit); their count. StoreError naming the
    first table or row that differs. ``rebuilt``: the tables whose definition may
    differ by ``WITHOUT ROWID`` alone."""
    a, b = connect_readonly(original), connect_readonly(tightened)
    try:
        schema_a, schema_b = _schema(a), _schema(b)
        if set(schema_a) != set(schema_b):
            raise StoreError(f"the tables differ: {sorted(schema_a)} and {sorted(schema_b)}")
        for name, (kind, sql) in schema_a.items():
            suffixed = {sql + " WITHOUT ROWID"} if kind == "table" and name in rebuilt else set()
            if schema_b[name][1] not in {sql} | suffixed:
                raise StoreError(f"the definition of {name} differs")
        count = 0
        for table in (name for name, (kind, _) in schema_a.items() if kind == "table"):
            columns = [r[1] for r in a.execute(f"PRAGMA table_info({table})")]
            if columns != [r[1] for r in b.execute(f"PRAGMA table_info({table})")]:
                raise StoreError(f"the columns of {table} differ")
            arrays = {i for i, c in enumerate(columns) if c in ARRAY_COLUMNS.get(table, ())}
            for left, right in zip_longest(_rows(a, table), _rows(b, table)):
                if left is None or right is None:
                    raise StoreError(f"{table} holds another number of rows")
                if not _same_row(left, right, arrays):
                    raise StoreError(f"a row of {table} differs: it begins {left[:2]}")
                count += 1
        return count
    finally:
        a.close()
        b.close()


def _schema(db: sqlite3.Connection) -> dict[str, tuple[str, str]]:
    """Every table, explicit index, view and trigger, by name: its kind and definition."""
    rows = db.execute(
        "SELECT name, type, sql FROM sqlite_master "
        "WHERE type IN ('table', 'index', 'view', 'trigger') AND sql IS NOT NULL"
    )
    return {name: (kind, sql) for name, kind, sql in rows}


def _rows(db: sqlite3.Connection, table: str) -> Iterator[tuple[Any, ...]]:
    """A table's rows in the order of its primary key (of every column where it has none)."""
    info = list(db.execute(f"PRAGMA table_info({table})"))
    key = [r[1] for r in sorted(info, key=lambda r: r[5]) if r[5] > 0] or [r[1] for r in info]
    return iter(db.execute(f"SELECT * FROM {table} ORDER BY {', '.join(key)}"))


def _same_row(left: tuple[Any, ...], right: tuple[Any, ...], arrays: set[int]) -> bool:
    """Whether two rows hold the same values: of the same type and equal (NaN equal
    to NaN), the arrays decoded and equal bit for bit."""
    for i, (x, y) in enumerate(zip(left, right, strict=True)):
        if i in arrays and x is not None and y is not None:
            p, q = blob_to_array(x), blob_to_array(y)
            if p.dtype != q.dtype or p.shape != q.shape or p.tobytes() != q.tobytes():
                return False
        elif type(x) is not type(y) or (x != y and not _both_nan(x, y)):
            return False
    return True


def _both_nan(x: Any, y: Any) -> bool:
    return isinstance(x, float) and x != x and y != y
