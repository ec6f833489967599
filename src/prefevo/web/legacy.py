"""Session files of an earlier ``prefevo serve``, converted into a results store.

Before a person's session was a trial of a results store, ``prefevo serve`` kept it
in a SQLite file of its own (:data:`LEGACY_SCHEMA`: ``meta`` with format "1",
``answers``, ``checkpoints``, ``generations`` as JSON). Every command refuses such a
file in one line that names ``prefevo serve --convert OLD.db --db NEW.db``, which
calls :func:`convert`: the old file is read without being written, and its session
becomes a trial of NEW.db (a new store, or one that holds other trials and no
session), with everything the web keeps (the salt and secret, so the same link
still opens it; every answer with its times, undone ones too; the checkpoints) and
everything the analysis reads: the generation records, the standing answers as
preferences, population snapshots taken from the checkpoints (every
:data:`~prefevo.run.workers.SNAPSHOT_EVERY` generations that has one) and, for a
session whose search ran to its end, the result.
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefevo.config import TrialConfig, trial_config
from prefevo.errors import ConfigError
from prefevo.run.trial import Trial
from prefevo.run.trial_result import TrialResult
from prefevo.run.workers import SNAPSHOT_EVERY
from prefevo.store.files import connect_readonly, database_problem
from prefevo.store.records import GENERATION_FIELDS
from prefevo.web.db import DEFAULT_SESSION, SessionDB, SessionDBError
from prefevo.web.rows import LEGACY_ANSWER_COLUMNS, Checkpoint, Snapshot, StoredAnswer
from prefevo.web.session_file import owner_only

#: The tables of an earlier session file, as ``prefevo serve`` created them.
LEGACY_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS answers (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    request_id TEXT NOT NULL UNIQUE,
    question INTEGER NOT NULL CHECK (question >= 0),
    generation INTEGER NOT NULL,
    first_key INTEGER NOT NULL,
    second_key INTEGER NOT NULL,
    left_key INTEGER NOT NULL,
    right_key INTEGER NOT NULL,
    choice TEXT NOT NULL CHECK (choice IN ('left', 'right', 'cant_tell')),
    answer INTEGER NOT NULL CHECK (answer IN (-1, 0, 1)),
    shown_at REAL NOT NULL,
    answered_at REAL NOT NULL,
    undone_at REAL,
    undo_request_id TEXT UNIQUE
);
CREATE UNIQUE INDEX IF NOT EXISTS answers_standing_question
    ON answers (question) WHERE undone_at IS NULL;
CREATE TABLE IF NOT EXISTS checkpoints (
    generation INTEGER PRIMARY KEY,
    answers INTEGER NOT NULL,
    blob BLOB NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS generations (
    generation INTEGER PRIMARY KEY,
    record_json TEXT NOT NULL
);
"""

#: What the web keeps of an earlier session's meta (its format and config are the trial's).
_KEPT_META = ("salt", "web_secret", "created")


@dataclass(frozen=True)
class LegacySession:
    """What an earlier session file holds."""

    meta: dict[str, str]
    config: TrialConfig
    answers: list[StoredAnswer]
    """Every answer in the order given, undone ones included."""
    checkpoints: list[Checkpoint]
    """Oldest first; the first is the one the search started from."""
    records: list[dict[str, Any]]


def read_legacy(path: str | Path) -> LegacySession:
    """Read an earlier session file without writing it; SessionDBError (one line) for
    a file that is not one, or whose contents do not hold together."""
    shown = repr(str(path))
    problem = database_problem(path, "session", write=False)
    if problem is not None:
        raise SessionDBError(problem)
    db = connect_readonly(path)
    try:
        meta = {str(k): str(v) for k, v in db.execute("SELECT key, value FROM meta")}
        answers = [
            StoredAnswer(*row)
            for row in db.execute(f"SELECT {LEGACY_ANSWER_COLUMNS} FROM answers ORDER BY id")
        ]
        checkpoints = [
            Checkpoint(int(g), int(a), bytes(b))
            for g, a, b in db.execute(
                "SELECT generation, answers, blob FROM checkpoints ORDER BY generation"
            )
        ]
        raw_records = [row[0] for row in db.execute("SELECT record_json FROM generations")]
    except sqlite3.Error as error:
        raise SessionDBError(f"cannot read the session in {shown}: {error}") from None
    finally:
        db.close()
    if "config_json" not in meta or "salt" not in meta:
        raise SessionDBError(f"{shown} holds no session yet (no configuration): nothing to convert")
    try:
        config = trial_config(json.loads(meta["config_json"]), source=str(path), stored=True)
        records = sorted((json.loads(r) for r in raw_records), key=lambda r: r["generation"])
    except (ConfigError, ValueError, KeyError, TypeError) as error:
        raise SessionDBError(f"the session in {shown} cannot be read: {error}") from None
    missing = sorted({f for r in records for f in GENERATION_FIELDS if f not in r})
    if missing:
        raise SessionDBError(
            f"the generation records in {shown} lack {', '.join(missing)}: it was written "
            "by a prefevo too old to convert it"
        )
    if not checkpoints or checkpoints[0].generation != 0:
        raise SessionDBError(f"{shown} has no checkpoint of the search's start; it is damaged")
    return LegacySession(meta, config, answers, checkpoints, records)


def _snapshots_and_result(session: LegacySession) -> tuple[list[Snapshot], TrialResult | None]:
    """Population snapshots restored from the checkpoints, and the result if the
    latest checkpoint is of a search that ran to its end."""
    snapshots: list[Snapshot] = []
    trial = None
    for checkpoint in session.checkpoints:
        try:
            trial = Trial.restore(checkpoint.blob, session.config)
        except Exception as error:  # an unpicklable or foreign blob: one line, no traceback
            raise SessionDBError(
                f"the checkpoint of generation {checkpoint.generation} cannot be restored "
                f"({type(error).__name__}: {error})"
            ) from None
        generation = checkpoint.generation
        if generation and generation % SNAPSHOT_EVERY == 0:
            search = trial.search
            snapshots.append((generation, search.genomes, search.ids, search.ages))
    result = trial.result() if trial is not None and trial.done else None
    return snapshots, result


def convert(
    old: str | Path, new: str | Path, experiment: str | None = None, name: str = DEFAULT_SESSION
) -> SessionDB:
    """Add the session of the earlier session file ``old`` to the results store ``new``
    as session ``name`` (see the module docstring), in one transaction; returns the
    store, open, for the caller to read what it holds and close. SessionDBError (one
    line) where either file cannot be used; ``old`` is never written."""
    session = read_legacy(old)
    snapshots, result = _snapshots_and_result(session)
    db = SessionDB(new, name)
    try:
        if db.trial_id is not None:
            raise SessionDBError(
                f"{str(new)!r} holds session {name!r} already (trial {db.trial_id}); "
                "convert into another --session or --db"
            )
        owner_only(db)  # the session's secret comes with it
        meta = {k: session.meta[k] for k in _KEPT_META if k in session.meta}
        meta["converted_from"] = str(Path(old).resolve())
        start, *later = session.checkpoints
        with db.store.transaction():
            db.create(session.config, meta, start, experiment)
            db.import_answers(session.answers)
            db.put_progress(session.records, later, session.config.query_interval, snapshots)
            db.mark_running()
            if result is not None:
                db.finish(result)
    except BaseException:
        db.close()
        raise
    return db
