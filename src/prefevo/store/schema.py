"""The results store's tables, the migration of an older store to them, and how values
are kept in them (arrays as .npy bytes, deflated in a tightened compact store:
:mod:`prefevo.store.compact`; no pickles).

Schema version 2 is version 1 and three tables that only ``prefevo serve`` writes,
for the trials whose user is a person (:data:`PERSON_USER` in ``trials.user_model``):

* ``web_meta``: per session, its salt (the left/right order of the pairs) and the
  secret its tokens are derived from; readable by the store's owner only.
* ``web_answers``: every answer the person gave, undone ones included, with the
  client's request id, the pair, the left/right order shown, when the page showed
  it, when it was answered and when it was undone. The answers that stand are the
  trial's ``preferences``, in the same order.
* ``web_checkpoints``: the search at generation boundaries, so that Undo can go
  back to the start of a query round (the ``checkpoints`` table keeps one per
  trial, for the experiment driver; a person's trial keeps its own here).

Schema version 3 (:data:`prefevo.store.files.RESULTS_SCHEMA_VERSION`) adds two columns to
``trials``: ``engine_json``, the versions that decided the trial's bits when it first
ran (:mod:`prefevo.engine`), and ``engine_changes_json``, each resume forced under
another engine (``--allow-engine-change``).

Schema version 4 adds the table ``held_out``: a trial's outcome where selection never
looked (:mod:`prefevo.analysis.report.held_out`): the best robot of a generation (the trial's
final population at ``generation = generations_done``, and every so many generations
for the held-out Fig. 3 curve) run from the held-out starts, its mean dEnd, the share
of those starts that end at the light, the dEnds themselves, and the engine it was
computed under. Readers compute it once and store it; ``--recompute`` replaces it.

Schema version 5 adds the column ``member`` to ``preferences``: the crowd member who
gave the answer, where several users answer one trial (``TrialConfig.crowd``,
:mod:`prefevo.users.crowd`; a study's crowd of people, :mod:`prefevo.web.study.crowd`); NULL
for a trial's one user, as every earlier row is. ``web_answers`` gets the same column
(each question is answered once per member among the answers that stand), and the
table ``web_members`` keeps what each person of a crowd is tagged with (their
pseudonym, the secret of their tokens...), as ``web_meta`` does for a trial's one
person.

An older store lacks these: readers read it as it is (its trials say "engine not
recorded", or what the version 1 columns kept), and a writer adds them when it opens
it (:func:`create_or_migrate`). This module imports nothing heavy.
"""

from __future__ import annotations

import io
import sqlite3
import zlib
from typing import Any

import numpy as np

from prefevo.store.files import RESULTS_SCHEMA_VERSION
from prefevo.store.records import GENERATION_FIELDS, generation_columns_sql

RESULTS_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS experiments (
    name TEXT PRIMARY KEY,
    config_json TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS trials (
    id INTEGER PRIMARY KEY,
    experiment TEXT NOT NULL REFERENCES experiments(name),
    grid_index INTEGER NOT NULL,
    variant TEXT NOT NULL,
    user_model TEXT,
    replicate INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    config_json TEXT NOT NULL,
    status TEXT NOT NULL DEFAULT 'pending'
        CHECK (status IN ('pending', 'running', 'done', 'failed')),
    error TEXT,
    generations_done INTEGER NOT NULL DEFAULT 0,
    best_d_end REAL,
    user_stopped_at INTEGER,
    cpu_seconds REAL,
    wall_seconds REAL,
    started REAL,
    finished REAL,
    prefevo_version TEXT,
    numpy_version TEXT,
    mujoco_version TEXT,
    machine TEXT,
    engine_json TEXT,
    engine_changes_json TEXT,
    UNIQUE (experiment, grid_index)
);
CREATE TABLE IF NOT EXISTS generations (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    {generation_columns},
    PRIMARY KEY (trial_id, generation)
);
CREATE TABLE IF NOT EXISTS preferences (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    seq INTEGER NOT NULL,
    first_id INTEGER NOT NULL,
    second_id INTEGER NOT NULL,
    answer INTEGER NOT NULL,
    generation INTEGER NOT NULL,
    member INTEGER,
    PRIMARY KEY (trial_id, seq)
);
CREATE TABLE IF NOT EXISTS checkpoints (
    trial_id INTEGER PRIMARY KEY REFERENCES trials(id),
    generation INTEGER NOT NULL,
    blob BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS snapshots (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    generation INTEGER NOT NULL,
    genomes BLOB NOT NULL,
    ids BLOB NOT NULL,
    ages BLOB NOT NULL,
    PRIMARY KEY (trial_id, generation)
);
CREATE TABLE IF NOT EXISTS held_out (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    generation INTEGER NOT NULL,
    starts INTEGER NOT NULL,
    degrees REAL NOT NULL,
    mean_d_end REAL NOT NULL,
    share REAL NOT NULL,
    d_ends BLOB NOT NULL,
    engine_json TEXT NOT NULL,
    computed REAL NOT NULL,
    PRIMARY KEY (trial_id, generation)
);
CREATE TABLE IF NOT EXISTS results (
    trial_id INTEGER PRIMARY KEY REFERENCES trials(id),
    summary_json TEXT NOT NULL,
    final_genomes BLOB NOT NULL,
    final_ages BLOB NOT NULL,
    final_qualities BLOB NOT NULL,
    final_ids BLOB NOT NULL,
    final_d_end BLOB NOT NULL,
    user_model BLOB
);
""".replace("{generation_columns}", generation_columns_sql())

WEB_SCHEMA = """
CREATE TABLE IF NOT EXISTS web_meta (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    key TEXT NOT NULL,
    value TEXT NOT NULL,
    PRIMARY KEY (trial_id, key)
);
CREATE TABLE IF NOT EXISTS web_answers (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    request_id TEXT NOT NULL,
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
    undo_request_id TEXT,
    member INTEGER,
    UNIQUE (trial_id, request_id),
    UNIQUE (trial_id, undo_request_id)
);
CREATE TABLE IF NOT EXISTS web_members (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    member INTEGER NOT NULL,
    key TEXT NOT NULL,
    value TEXT NOT NULL,
    PRIMARY KEY (trial_id, member, key)
);
CREATE TABLE IF NOT EXISTS web_checkpoints (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    generation INTEGER NOT NULL,
    answers INTEGER NOT NULL,
    blob BLOB NOT NULL,
    created REAL NOT NULL,
    PRIMARY KEY (trial_id, generation)
);
"""

#: The columns schema version 3 added to ``trials``.
ENGINE_COLUMNS = ("engine_json", "engine_changes_json")
#: The columns schema version 5 added, by table: (name, SQL type).
CROWD_COLUMNS = {"preferences": (("member", "INTEGER"),), "web_answers": (("member", "INTEGER"),)}

STANDING_ANSWER_INDEX = """
-- each question is answered at most once per member (a session's one person: -1)
-- among the answers that stand
DROP INDEX IF EXISTS web_answers_standing_question;
CREATE UNIQUE INDEX IF NOT EXISTS web_answers_standing_answer
    ON web_answers (trial_id, question, ifnull(member, -1)) WHERE undone_at IS NULL;
"""

INSERT_PREFERENCE = (
    "INSERT OR IGNORE INTO preferences (trial_id, seq, first_id, second_id, answer, "
    "generation, member) VALUES (?, ?, ?, ?, ?, ?, ?)"
)

INSERT_GENERATION = (
    f"INSERT OR IGNORE INTO generations (trial_id, {', '.join(GENERATION_FIELDS)}) "
    f"VALUES ({', '.join('?' * (len(GENERATION_FIELDS) + 1))})"
)


def create_or_migrate(db: sqlite3.Connection) -> None:
    """Create the tables a store lacks and record the schema version it now has.

    A new store gets every table; an older store gets the ``web_*`` and ``held_out``
    tables, the engine columns and the crowd's (its own rows are left as they are, the new columns
    empty) and becomes the current version. Commits.
    """
    db.executescript(RESULTS_SCHEMA + WEB_SCHEMA)
    columns = {row[1] for row in db.execute("PRAGMA table_info(trials)")}
    for column in ENGINE_COLUMNS:
        if column not in columns:
            db.execute(f"ALTER TABLE trials ADD COLUMN {column} TEXT")
    for table, added in CROWD_COLUMNS.items():
        present = {row[1] for row in db.execute(f"PRAGMA table_info({table})")}
        for column, kind in added:
            if column not in present:
                db.execute(f"ALTER TABLE {table} ADD COLUMN {column} {kind}")
    db.executescript(STANDING_ANSWER_INDEX)
    db.execute(
        "INSERT INTO meta VALUES ('schema_version', ?) "
        "ON CONFLICT (key) DO UPDATE SET value = excluded.value",
        (str(RESULTS_SCHEMA_VERSION),),
    )
    db.commit()


# --- how values are kept in the tables ---------------------------------------------------


def array_to_blob(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(array), allow_pickle=False)
    return buffer.getvalue()


#: How an array's .npy bytes begin; bytes that begin otherwise are the same .npy bytes
#: deflated (zlib), as a tightened compact store keeps them (:mod:`prefevo.store.compact`).
NPY_MAGIC = b"\x93NUMPY"


def deflate_blob(blob: bytes) -> bytes:
    """An array's .npy bytes deflated (zlib, level 9), or as they are where that saves
    nothing (already deflated, or too short to gain); :func:`blob_to_array` reads both."""
    blob = bytes(blob)
    if not blob.startswith(NPY_MAGIC):
        return blob
    deflated = zlib.compress(blob, 9)
    return deflated if len(deflated) < len(blob) else blob


def blob_to_array(blob: bytes) -> np.ndarray:
    blob = bytes(blob)
    if not blob.startswith(NPY_MAGIC):
        try:
            blob = zlib.decompress(blob)
        except zlib.error as error:
            raise ValueError(f"neither an array's .npy bytes nor deflated ones ({error})") from None
    return np.load(io.BytesIO(blob), allow_pickle=False)


def sql_value(value: Any) -> Any:
    """A record's value as SQLite keeps it (bools as 0/1, numpy scalars as Python's)."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, np.generic):
        return value.item()
    return value
