"""Export a results database as flat tables for pandas or R: CSV or Parquet.

Four tables, one file each:

* ``trials``: one row per trial of every status, with the versions and machine that
  ran it and, for finished trials, CPU and wall time and the number of preferences;
* ``generations``: one row per trial and generation (the Fig. 3 measure is
  ``best_d_end``), with the trial's experiment, variant, user model, replicate,
  seed and status, so it can be grouped without a join;
* ``preferences``: every answer the user gave, with the same trial columns;
* ``answers``: every answer a person gave on the web page (``prefevo serve``), those
  undone included, with when the page showed the pair, when it was answered and how
  long the person looked; empty for a store of surrogate users only.

Trials that are still running are exported too (filter on ``status == "done"``
for comparable results).

``store`` format (:func:`export_compact_store`): a compact copy of the results store
itself, what the project commits. Every table the analysis reads (experiments, trials,
generations, preferences, final populations, a person's answers) is kept; a person's
tags (a study's participants) are kept without the web page's secrets; its checkpoints,
population snapshots and the pickled user models are left out (they are large, and
pickles load only in the scikit-learn version that wrote them and are unsafe from a
stranger). Every reader works on it (``report``, ``plot``, ``export``, ``show`` of the
final population), and ``prefevo experiment`` extends it with new trials; ``explain``
and ``show --generation`` need the full store. CSV uses the standard library (empty
field for a missing value); Parquet needs pyarrow (extra ``export``) and keeps the
column types below.
"""

from __future__ import annotations

import csv
import sqlite3
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from prefevo.analysis.report.experiment_data import resolve_experiment
from prefevo.engine import engine_line
from prefevo.extras import optional_import
from prefevo.store import GENERATION_FIELDS, Store, StoreError, TrialRow

FORMATS = ("csv", "parquet", "store")

_TRIAL_KEYS = ("experiment", "variant", "user_model", "replicate", "seed", "status")

#: Columns and their Arrow types (``string``, ``int64``, ``float64``).
TRIAL_COLUMNS: tuple[tuple[str, str], ...] = (
    ("id", "int64"),
    ("experiment", "string"),
    ("grid_index", "int64"),
    ("variant", "string"),
    ("user_model", "string"),
    ("replicate", "int64"),
    ("seed", "int64"),
    ("status", "string"),
    ("error", "string"),
    ("generations_done", "int64"),
    ("best_d_end", "float64"),
    ("user_stopped_at", "int64"),
    ("preferences", "int64"),
    ("cpu_seconds", "float64"),
    ("wall_seconds", "float64"),
    ("prefevo_version", "string"),
    ("numpy_version", "string"),
    ("mujoco_version", "string"),
    ("machine", "string"),
    ("engine", "string"),
    ("config_json", "string"),
)
#: Integer fields of a generation record; the others (distances, scores) are floats.
_INTEGER_FIELDS = {"generation", "preferences", "user_active", "evaluations"}
#: The trial's identity, leading every generation and preference row.
_TRIAL_KEY_COLUMNS: tuple[tuple[str, str], ...] = (
    ("trial_id", "int64"),
    ("experiment", "string"),
    ("variant", "string"),
    ("user_model", "string"),
    ("replicate", "int64"),
    ("seed", "int64"),
    ("status", "string"),
)
# every field the store records, so the export follows the schema
GENERATION_COLUMNS: tuple[tuple[str, str], ...] = _TRIAL_KEY_COLUMNS + tuple(
    (name, "int64" if name in _INTEGER_FIELDS or name.endswith("_id") else "float64")
    for name in GENERATION_FIELDS
)
PREFERENCE_COLUMNS: tuple[tuple[str, str], ...] = _TRIAL_KEY_COLUMNS + (
    ("seq", "int64"),
    ("first", "int64"),
    ("second", "int64"),
    ("answer", "int64"),
    ("generation", "int64"),
    ("member", "int64"),
)
"""``member``: the crowd member who answered (TrialConfig.crowd); empty for a trial's
one user."""
ANSWER_COLUMNS: tuple[tuple[str, str], ...] = _TRIAL_KEY_COLUMNS + (
    ("question", "int64"),
    ("request_id", "string"),
    ("generation", "int64"),
    ("first", "int64"),
    ("second", "int64"),
    ("left", "int64"),
    ("right", "int64"),
    ("choice", "string"),
    ("answer", "int64"),
    ("shown_at", "float64"),
    ("answered_at", "float64"),
    ("seconds", "float64"),
    ("undone_at", "float64"),
    ("member", "int64"),
)
"""Times are the server's clock, seconds since the epoch; ``seconds`` is how long the
pair was on the page before the answer; ``member``: the crowd's person who gave it
(prefevo.web.study.crowd), empty for a session's one person."""
TABLES: dict[str, tuple[tuple[str, str], ...]] = {
    "trials": TRIAL_COLUMNS,
    "generations": GENERATION_COLUMNS,
    "preferences": PREFERENCE_COLUMNS,
    "answers": ANSWER_COLUMNS,
}


def _trial_rows(store: Store, experiment: str | None) -> list[TrialRow]:
    if experiment is None:
        return store.trials()
    return store.trials(resolve_experiment(store, experiment))


def _trial_record(store: Store, row: TrialRow) -> dict[str, Any]:
    record: dict[str, Any] = {name: getattr(row, name, None) for name, _ in TRIAL_COLUMNS}
    record.update(store.environment_of(row.id))
    record["engine"] = engine_line(store.engine_of(row.id))
    record.update(preferences=None, cpu_seconds=None, wall_seconds=None)
    if row.status == "done":
        summary = store.result(row.id)["summary"]
        for key in ("preferences", "cpu_seconds", "wall_seconds"):
            record[key] = summary.get(key)
    return record


def _generation_records(store: Store, rows: Iterable[TrialRow]) -> Iterator[dict[str, Any]]:
    for row in rows:
        common = {key: getattr(row, key) for key in _TRIAL_KEYS}
        for generation in store.generations(row.id):
            yield {**common, **generation}


def _preference_records(store: Store, rows: Iterable[TrialRow]) -> Iterator[dict[str, Any]]:
    for row in rows:
        common = {"trial_id": row.id, **{key: getattr(row, key) for key in _TRIAL_KEYS}}
        for seq, answer in enumerate(store.preferences(row.id)):
            yield {**common, "seq": seq, "member": None, **answer}


def _answer_records(store: Store, rows: Iterable[TrialRow]) -> Iterator[dict[str, Any]]:
    if "web_answers" not in store.tables():
        return  # a store from before a person's session could be one of its trials
    # a crowd's person (schema version 5; NULL for a session's one person)
    columns = {r[1] for r in store.query("PRAGMA table_info(web_answers)")}
    member = "member" if "member" in columns else "NULL AS member"
    for row in rows:
        common = {"trial_id": row.id, **{key: getattr(row, key) for key in _TRIAL_KEYS}}
        for answer in store.query(
            "SELECT question, request_id, generation, first_key AS first, "
            "second_key AS second, left_key AS left, right_key AS right, choice, answer, "
            f"shown_at, answered_at, answered_at - shown_at AS seconds, undone_at, {member} "
            "FROM web_answers WHERE trial_id = ? ORDER BY id",
            (row.id,),
        ):
            yield {**common, **dict(answer)}


def _write_csv(path: Path, columns: tuple[tuple[str, str], ...], records: Iterable[dict]) -> int:
    names = [name for name, _ in columns]
    count = 0
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(names)
        for record in records:
            writer.writerow(["" if record.get(n) is None else record.get(n) for n in names])
            count += 1
    return count


def _write_parquet(
    path: Path, columns: tuple[tuple[str, str], ...], records: Iterable[dict]
) -> int:
    pa = optional_import("pyarrow", "export", "--format parquet")
    parquet = optional_import("pyarrow.parquet", "export", "--format parquet")
    data: dict[str, list[Any]] = {name: [] for name, _ in columns}
    for record in records:
        for name in data:
            data[name].append(record.get(name))
    schema = pa.schema([(name, getattr(pa, kind)()) for name, kind in columns])
    table = pa.table(data, schema=schema)
    parquet.write_table(table, path)
    return int(table.num_rows)


def export_tables(
    store: Store, out_dir: str | Path, fmt: str = "csv", experiment: str | None = None
) -> dict[str, tuple[Path, int]]:
    """Write the four tables as ``<table>.<fmt>`` under ``out_dir``.

    ``experiment`` limits the export to one experiment (default: all). Returns each
    table's path and row count. Raises StoreError for an unknown experiment and
    MissingExtraError when Parquet is asked for without pyarrow.
    """
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    if fmt == "store":
        target = Path(out_dir) / f"{store.path.stem}.db"
        return {"store": (target, export_compact_store(store, target, experiment))}
    if fmt == "parquet":  # fail before writing anything
        optional_import("pyarrow.parquet", "export", "--format parquet")
    rows = _trial_rows(store, experiment)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    writer = _write_csv if fmt == "csv" else _write_parquet
    sources = {
        "trials": (_trial_record(store, row) for row in rows),
        "generations": _generation_records(store, rows),
        "preferences": _preference_records(store, rows),
        "answers": _answer_records(store, rows),
    }
    written = {}
    for name, records in sources.items():
        path = out / f"{name}.{fmt}"
        written[name] = (path, writer(path, TABLES[name], records))
    return written


#: Tables copied whole into a compact store (``results`` is copied without its
#: pickled user models; ``checkpoints`` and ``snapshots`` stay empty). The held-out
#: outcomes come along: a compact store has no snapshots to compute its curve from.
_COMPACT_TABLES = (
    "experiments",
    "trials",
    "generations",
    "preferences",
    "web_answers",
    "held_out",
)

#: The tags of a study's trials (``web_meta``) and of a crowd's members
#: (``web_members``) a compact store keeps: what a study's report reads
#: (prefevo.web.study.store's keys: the study, the condition, the crowd, the pseudonym,
#: the platform id, when they agreed, whom a crowd's member replaces). The rest stays
#: home: the secret the tokens are derived from, the salt of the left/right order, the
#: arrival id a consent form resumes by, the session's name and when it was made
#: (tests/test_study_report.py checks that every key is one or the other).
WEB_TAGS_KEPT = (
    "study",
    "condition",
    "crowd",
    "pseudonym",
    "platform_id",
    "consented_at",
    "replaces",
)


def _copy_compact(
    source: Store, target: Store, experiments: list[str], trial_ids: list[int], compact_of: str
) -> None:
    """Copy ``source``'s experiments and trials, without checkpoints, snapshots or
    pickled user models, into the new store ``target``. Of the web's tables a person's
    answers come along, and of their tags :data:`WEB_TAGS_KEPT` (a session's secret
    stays home), so that a study stays a study."""
    marks = ", ".join("?" * len(trial_ids)) or "NULL"
    names = ", ".join("?" * len(experiments)) or "NULL"
    present = source.tables()  # a store of version 1 has no web_answers, < 4 no held_out
    copied = [("experiments", f"name IN ({names})", experiments)] + [
        (table, f"{'id' if table == 'trials' else 'trial_id'} IN ({marks})", trial_ids)
        for table in _COMPACT_TABLES[1:]
        if table in present
    ]
    with target.transaction() as db:
        db.execute("INSERT INTO meta VALUES ('compact_of', ?)", (compact_of,))
        for table, where, args in copied:
            columns = [r[1] for r in db.execute(f"PRAGMA table_info({table})")]
            # a column an older source lacks (the engine record) is copied empty
            present_columns = {r[1] for r in source.query(f"PRAGMA table_info({table})")}
            selected = [c if c in present_columns else "NULL" for c in columns]
            rows = source.query(f"SELECT {', '.join(selected)} FROM {table} WHERE {where}", args)
            insert = f"INSERT INTO {table} VALUES ({', '.join('?' * len(columns))})"
            db.executemany(insert, [tuple(r) for r in rows])
        tags = ", ".join("?" * len(WEB_TAGS_KEPT))
        for table in ("web_meta", "web_members"):
            if table not in present:  # before crowds, no web_members
                continue
            columns = [r[1] for r in db.execute(f"PRAGMA table_info({table})")]
            rows = source.query(
                f"SELECT {', '.join(columns)} FROM {table} "
                f"WHERE trial_id IN ({marks}) AND key IN ({tags})",
                [*trial_ids, *WEB_TAGS_KEPT],
            )
            insert = f"INSERT INTO {table} VALUES ({', '.join('?' * len(columns))})"
            db.executemany(insert, [tuple(r) for r in rows])
        columns = [r[1] for r in db.execute("PRAGMA table_info(results)")]
        kept = ["NULL" if c == "user_model" else c for c in columns]
        rows = source.query(
            f"SELECT {', '.join(kept)} FROM results WHERE trial_id IN ({marks})", trial_ids
        )
        db.executemany(
            f"INSERT INTO results VALUES ({', '.join('?' * len(columns))})",
            [tuple(r) for r in rows],
        )


def export_compact_store(store: Store, target: str | Path, experiment: str | None = None) -> int:
    """Write a compact results store at ``target`` (see the module docstring); returns
    the number of trials copied. ``target`` must not exist: an export never
    overwrites a database, least of all its own source."""
    target = Path(target)
    if target.exists():
        raise StoreError(f"{str(target)!r} exists already; a compact store is written new")
    rows = _trial_rows(store, experiment)
    ids = [row.id for row in rows]
    names = sorted({row.experiment for row in rows})
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".partial")
    partial.unlink(missing_ok=True)
    with Store(partial) as compact:
        _copy_compact(store, compact, names, ids, compact_of=str(store.path.name))
    with sqlite3.connect(partial) as db:  # one file, no WAL beside it, nothing slack
        db.execute("PRAGMA journal_mode=DELETE")
    vacuum = sqlite3.connect(partial)
    vacuum.execute("VACUUM")
    vacuum.close()
    partial.replace(target)  # a killed export leaves no half store under the name
    return len(ids)
