"""The SQLite file of one ``prefevo serve`` session: nothing a person gives is lost.

One database holds one session: its trial configuration and secret, every answer
(with the pair, the left/right order shown, when the page showed it and when it was
answered, and whether it was undone), the search's checkpoints at generation
boundaries and the generation records that feed the live panel. An answer is
committed before the server acknowledges it; a restart with the same file resumes
from the checkpoints and the stored answers (:mod:`prefevo.web.session`).

It is separate from :mod:`prefevo.store` (the results store of experiments): a web
session is an interactive run whose state changes answer by answer, undo included.

Thread safety: one connection, guarded by a lock; every method is one transaction.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefevo.files import connect_readonly, database_problem

SCHEMA_VERSION = 1

_SCHEMA = """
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
-- each question is answered at most once among the answers that stand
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


class SessionDBError(Exception):
    """The file is not a prefevo web session, or belongs to another configuration."""


@dataclass(frozen=True)
class StoredAnswer:
    """One row of ``answers``. ``answer`` is relative to the search's pair order:
    +1 the first policy preferred, -1 the second, 0 can't tell."""

    id: int
    request_id: str
    question: int
    generation: int
    first_key: int
    second_key: int
    left_key: int
    right_key: int
    choice: str
    answer: int
    shown_at: float
    """When the page showed the pair to the person: ``answered_at`` minus the viewing
    time the page measured (time.time() of the server's clock, as ``answered_at``)."""
    answered_at: float
    undone_at: float | None
    undo_request_id: str | None

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


_ANSWER_COLUMNS = (
    "id, request_id, question, generation, first_key, second_key, left_key, right_key, "
    "choice, answer, shown_at, answered_at, undone_at, undo_request_id"
)


@dataclass(frozen=True)
class Checkpoint:
    generation: int
    """Generations completed when it was taken (the trial's next step is this one)."""
    answers: int
    """Answers the trial had recorded in P by then."""
    blob: bytes


def read_meta(path: str | Path) -> dict[str, str]:
    """A session file's ``meta``, read without writing (empty for a blank file)."""
    db = connect_readonly(path)
    try:
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "meta" not in tables:
            return {}
        return {str(k): str(v) for k, v in db.execute("SELECT key, value FROM meta")}
    finally:
        db.close()


class SessionDB:
    """The session file; see the module docstring."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        # refuse a results store, a foreign or damaged file before writing anything
        problem = database_problem(self.path, "session", write=True)
        if problem is not None:
            raise SessionDBError(problem)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._conn = sqlite3.connect(
                self.path, check_same_thread=False, isolation_level=None, timeout=30.0
            )
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=FULL")  # an acknowledged answer survives
            self._conn.executescript(_SCHEMA)
        except (OSError, sqlite3.DatabaseError) as error:
            raise SessionDBError(
                f"{str(self.path)!r} is not a usable SQLite file: {error}"
            ) from None
        self._lock = threading.RLock()

    def close(self) -> None:
        with self._lock:
            self._conn.close()

    # --- meta -----------------------------------------------------------------------

    def meta(self) -> dict[str, str]:
        with self._lock:
            return dict(self._conn.execute("SELECT key, value FROM meta").fetchall())

    def init_meta(self, values: dict[str, str]) -> None:
        with self._lock, self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            self._conn.executemany(
                "INSERT INTO meta (key, value) VALUES (?, ?)", sorted(values.items())
            )

    def meta_setdefault(self, key: str, value: str) -> str:
        """The value stored under ``key``, storing ``value`` first if there is none."""
        with self._lock, self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            self._conn.execute(
                "INSERT OR IGNORE INTO meta (key, value) VALUES (?, ?)", (key, value)
            )
            (stored,) = self._conn.execute(
                "SELECT value FROM meta WHERE key = ?", (key,)
            ).fetchone()
        return str(stored)

    # --- answers --------------------------------------------------------------------

    def insert_answer(self, row: dict[str, Any]) -> StoredAnswer:
        """Store an answer (committed when this returns). Raises sqlite3.IntegrityError
        if its request id was used before or its question already has a standing answer."""
        with self._lock, self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            cursor = self._conn.execute(
                "INSERT INTO answers (request_id, question, generation, first_key, second_key, "
                "left_key, right_key, choice, answer, shown_at, answered_at) "
                "VALUES (:request_id, :question, :generation, :first_key, :second_key, "
                ":left_key, :right_key, :choice, :answer, :shown_at, :answered_at)",
                row,
            )
            new_id = cursor.lastrowid
        found = self.answer_by_id(int(new_id or 0))
        assert found is not None
        return found

    def _answers(self, where: str = "", params: tuple[Any, ...] = ()) -> list[StoredAnswer]:
        with self._lock:
            rows = self._conn.execute(
                f"SELECT {_ANSWER_COLUMNS} FROM answers {where} ORDER BY id", params
            ).fetchall()
        return [StoredAnswer(*row) for row in rows]

    def answers(self, include_undone: bool = False) -> list[StoredAnswer]:
        """Answers in the order given; by default only those that stand (not undone)."""
        return self._answers("" if include_undone else "WHERE undone_at IS NULL")

    def answer_by_id(self, answer_id: int) -> StoredAnswer | None:
        found = self._answers("WHERE id = ?", (answer_id,))
        return found[0] if found else None

    def answer_by_request(self, request_id: str) -> StoredAnswer | None:
        found = self._answers("WHERE request_id = ?", (request_id,))
        return found[0] if found else None

    def answer_by_undo_request(self, request_id: str) -> StoredAnswer | None:
        found = self._answers("WHERE undo_request_id = ?", (request_id,))
        return found[0] if found else None

    def count_answers(self) -> int:
        with self._lock:
            (n,) = self._conn.execute(
                "SELECT COUNT(*) FROM answers WHERE undone_at IS NULL"
            ).fetchone()
        return int(n)

    def undo_last(self, request_id: str) -> tuple[StoredAnswer, Checkpoint] | None:
        """Mark the last standing answer undone and drop the search state that used it.

        Returns the undone answer and the checkpoint to resume from (the latest one
        taken before that answer entered P), or None if no answer stands. Checkpoints
        and generation records after it are deleted in the same transaction.
        """
        with self._lock, self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            row = self._conn.execute(
                f"SELECT {_ANSWER_COLUMNS} FROM answers WHERE undone_at IS NULL "
                "ORDER BY id DESC LIMIT 1"
            ).fetchone()
            if row is None:
                return None
            last = StoredAnswer(*row)
            self._conn.execute(
                "UPDATE answers SET undone_at = ?, undo_request_id = ? WHERE id = ?",
                (time.time(), request_id, last.id),
            )
            standing = self._conn.execute(
                "SELECT COUNT(*) FROM answers WHERE undone_at IS NULL"
            ).fetchone()[0]
            found = self._conn.execute(
                "SELECT generation, answers, blob FROM checkpoints WHERE answers <= ? "
                "ORDER BY generation DESC LIMIT 1",
                (standing,),
            ).fetchone()
            if found is None:
                raise SessionDBError("no checkpoint precedes the answer being undone")
            checkpoint = Checkpoint(int(found[0]), int(found[1]), bytes(found[2]))
            self._conn.execute(
                "DELETE FROM checkpoints WHERE generation > ?", (checkpoint.generation,)
            )
            self._conn.execute(
                "DELETE FROM generations WHERE generation >= ?", (checkpoint.generation,)
            )
        undone = self.answer_by_id(last.id)
        assert undone is not None
        return undone, checkpoint

    # --- search state ---------------------------------------------------------------

    def put_progress(
        self,
        records: list[dict[str, Any]],
        checkpoints: list[Checkpoint],
        keep_every: int,
    ) -> None:
        """Store generation records and checkpoints in one transaction.

        Checkpoints are pruned to the latest one and those at multiples of
        ``keep_every`` (the query rounds' generations), which undo resumes from.
        """
        if not records and not checkpoints:
            return
        with self._lock, self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            self._conn.executemany(
                "INSERT OR REPLACE INTO generations (generation, record_json) VALUES (?, ?)",
                [(r["generation"], json.dumps(r, sort_keys=True)) for r in records],
            )
            now = time.time()
            self._conn.executemany(
                "INSERT OR REPLACE INTO checkpoints (generation, answers, blob, created) "
                "VALUES (?, ?, ?, ?)",
                [(c.generation, c.answers, c.blob, now) for c in checkpoints],
            )
            if checkpoints:
                latest = max(c.generation for c in checkpoints)
                self._conn.execute(
                    "DELETE FROM checkpoints WHERE generation < ? AND generation % ? != 0",
                    (latest, keep_every),
                )

    def latest_checkpoint(self, max_answers: int) -> Checkpoint | None:
        """The latest checkpoint whose P holds at most ``max_answers`` answers."""
        with self._lock:
            found = self._conn.execute(
                "SELECT generation, answers, blob FROM checkpoints WHERE answers <= ? "
                "ORDER BY generation DESC LIMIT 1",
                (max_answers,),
            ).fetchone()
        if found is None:
            return None
        return Checkpoint(int(found[0]), int(found[1]), bytes(found[2]))

    def checkpoint_at(self, generation: int) -> Checkpoint | None:
        with self._lock:
            found = self._conn.execute(
                "SELECT generation, answers, blob FROM checkpoints WHERE generation = ?",
                (generation,),
            ).fetchone()
        if found is None:
            return None
        return Checkpoint(int(found[0]), int(found[1]), bytes(found[2]))

    def records(self) -> list[dict[str, Any]]:
        with self._lock:
            rows = self._conn.execute(
                "SELECT record_json FROM generations ORDER BY generation"
            ).fetchall()
        return [json.loads(row[0]) for row in rows]


__all__ = ["Checkpoint", "SessionDB", "SessionDBError", "StoredAnswer"]
