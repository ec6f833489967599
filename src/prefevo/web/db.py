"""A person's session as a trial of a results store: nothing a person gives is lost.

``prefevo serve --db FILE`` keeps the session in a results store (:mod:`prefevo.store`):
an experiment row, and a trial row whose variant is ppl or fs-ppl and whose user is a
person (``user_model`` :data:`~prefevo.store.schema.PERSON_USER`, grid index -1,
-2, ...: never one of an experiment's grid). Like every trial, it has its
generation records in ``generations``, its preferences in ``preferences`` (the
answers that stand, in order), population snapshots every
:data:`~prefevo.run.workers.SNAPSHOT_EVERY` generations in ``snapshots``, and a
``results`` row once the search has run to its end, so that ``report``, ``show``,
``explain``, ``export`` and ``plot`` read it as they read any other trial. What
only the web needs is kept beside it in the store's ``web_*`` tables
(:mod:`prefevo.store.schema`): the session's salt and secret, every answer with its
request id and its times (undone ones too), and a checkpoint per generation
boundary (pruned to the query rounds' and the latest) for Undo and restarts.

An answer is committed (``synchronous=FULL``) before the server acknowledges it;
a restart with the same file resumes from the checkpoints and the stored answers
(:mod:`prefevo.web.session`). An Undo rewinds the trial: the checkpoints, records,
snapshots and result after the answer's round are deleted with it, and the trial
is running again.

A store holds any number of sessions, each named (``prefevo serve --session NAME``,
default :data:`DEFAULT_SESSION`: one per person of a study, say), and any other
trials and experiments beside them. A session's name is its ``web_meta`` key
``session``; one stored before sessions had names is the default one.

Thread safety: the store's connection is shared by the HTTP handlers and the
search's threads, one transaction at a time (:meth:`prefevo.store.Store.transaction`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefevo.config import TrialConfig, stored_trial_config
from prefevo.run.trial_result import TrialResult
from prefevo.store import Store, StoreError
from prefevo.store.records import GENERATION_FIELDS
from prefevo.vocabulary import PERSON_EXPERIMENT, PERSON_USER
from prefevo.web.rows import ANSWER_COLUMNS, Checkpoint, Snapshot, StoredAnswer

PERSON_EXPERIMENT_CONFIG = {"kind": "a person's sessions (prefevo serve), one trial each"}

DEFAULT_SESSION = "default"
"""The name of the session ``prefevo serve`` resumes unless ``--session`` names one."""
SESSION_KEY = "session"
"""The ``web_meta`` key of a session's name."""


class SessionDBError(Exception):
    """The file cannot hold this session: not a results store, another session's."""


@dataclass(frozen=True)
class StoredSession:
    """Where a store keeps its session: the trial, its experiment and configuration."""

    trial_id: int
    experiment: str
    config_json: str


def session_names(store: Store) -> dict[str, int]:
    """Every session the store holds: its name and its trial's id, oldest first."""
    if "web_meta" not in store.tables():  # a version 1 store, read as it is
        return {}
    rows = store.query(
        "SELECT t.id, (SELECT value FROM web_meta m WHERE m.trial_id = t.id AND m.key = ?) "
        "FROM trials t WHERE t.user_model = ? AND t.id IN (SELECT trial_id FROM web_meta) "
        "ORDER BY t.id",
        (SESSION_KEY, PERSON_USER),
    )
    return {str(name or DEFAULT_SESSION): int(trial_id) for trial_id, name in rows}


def find_session(store: Store, name: str = DEFAULT_SESSION) -> StoredSession | None:
    """The session called ``name`` in a store (None if there is none by that name)."""
    trial_id = session_names(store).get(name)
    if trial_id is None:
        return None
    row = store.trial(trial_id)
    return StoredSession(row.id, row.experiment, row.config_json)


def read_session(path: str | Path, name: str = DEFAULT_SESSION) -> StoredSession | None:
    """The session ``name`` in the results store at ``path``, read without writing
    (None for a missing file or a store without it). StoreError for a file that is
    no store."""
    with Store(path, readonly=True) as store:
        return find_session(store, name)


class SessionDB:
    """The session ``name`` in a results store; see the module docstring.

    Opening it creates the store, or migrates an older one; :meth:`create` adds the
    session's trial where there is none yet (:attr:`trial_id` is None until then).
    """

    def __init__(
        self,
        path: str | Path,
        name: str = DEFAULT_SESSION,
        *,
        allow_engine_change: bool = False,
        store: Store | None = None,
    ) -> None:
        """``store``: an open store of ``path`` (durable, threaded) to use and leave
        open, as a study's sessions share their server's; None: one of its own."""
        self.path = Path(path)
        self.name = name
        self._own_store = store is None
        if store is None:
            try:
                store = Store(
                    self.path, durable=True, threaded=True, allow_engine_change=allow_engine_change
                )
            except StoreError as error:
                raise SessionDBError(str(error)) from None
        self.store = store
        self._counted: dict[int | None, int] = {}
        """Standing answers by member (None: all of them), as this session wrote them:
        the page polls its count, which need not be read from the file each time."""
        found = find_session(self.store, name)
        self.trial_id: int | None = None if found is None else found.trial_id
        self.experiment: str | None = None if found is None else found.experiment

    def close(self) -> None:
        if self._own_store:
            self.store.close()

    def _trial(self) -> int:
        if self.trial_id is None:
            raise SessionDBError(f"{str(self.path)!r} holds no session yet")
        return self.trial_id

    # --- the session's trial and meta ------------------------------------------------------

    def config(self) -> TrialConfig:
        return stored_trial_config(self.store.trial(self._trial()).config_json)

    def create(
        self,
        config: TrialConfig,
        meta: dict[str, str],
        start: Checkpoint,
        experiment: str | None = None,
    ) -> int:
        """Add the session's trial, its meta and the checkpoint it starts from, in one
        transaction; returns the trial's id. ``experiment``: an experiment of the store
        to join (a person beside its surrogates) or to create; default
        :data:`PERSON_EXPERIMENT`."""
        if self.trial_id is not None:
            raise SessionDBError(f"{str(self.path)!r} holds session {self.name!r} already")
        meta = {**meta, SESSION_KEY: self.name}
        name = experiment or PERSON_EXPERIMENT
        store = self.store
        with store.transaction() as db:
            if name not in store.experiments():
                store.ensure_experiment(name, PERSON_EXPERIMENT_CONFIG)
            lowest = min((row.grid_index for row in store.trials(name)), default=0)
            store.add_trials(
                name,
                [
                    {
                        # below every grid's indices, which start at 0
                        "grid_index": min(lowest, 0) - 1,
                        "variant": config.variant,
                        "user_model": PERSON_USER,
                        "replicate": 0,
                        "seed": config.seed,
                        "config_json": config.model_dump_json(),
                    }
                ],
            )
            (row,) = db.execute(
                "SELECT id FROM trials WHERE experiment = ? AND grid_index = ?",
                (name, min(lowest, 0) - 1),
            ).fetchall()
            trial_id = int(row[0])
            db.executemany(
                "INSERT INTO web_meta (trial_id, key, value) VALUES (?, ?, ?)",
                [(trial_id, key, value) for key, value in sorted(meta.items())],
            )
            self._put_checkpoints(db, trial_id, [start], keep_every=1)
        self.trial_id, self.experiment = trial_id, name
        return trial_id

    def meta(self) -> dict[str, str]:
        rows = self.store.query(
            "SELECT key, value FROM web_meta WHERE trial_id = ?", (self._trial(),)
        )
        return {str(key): str(value) for key, value in rows}

    def meta_setdefault(self, key: str, value: str) -> str:
        """The value stored under ``key``, storing ``value`` first if there is none."""
        trial_id = self._trial()
        with self.store.transaction() as db:
            db.execute(
                "INSERT OR IGNORE INTO web_meta (trial_id, key, value) VALUES (?, ?, ?)",
                (trial_id, key, value),
            )
            (stored,) = db.execute(
                "SELECT value FROM web_meta WHERE trial_id = ? AND key = ?", (trial_id, key)
            ).fetchone()
        return str(stored)

    def mark_running(self) -> None:
        """Record that the session's search runs (now, on this machine and version)."""
        trial_id = self._trial()
        if self.store.trial(trial_id).status != "done":
            self.store.mark_running(trial_id)

    def finish(self, result: TrialResult) -> None:
        """Store the trial's result: the search ran to its end."""
        self.store.finish(self._trial(), result)

    # --- answers ---------------------------------------------------------------------------

    def insert_answer(self, row: dict[str, Any]) -> StoredAnswer:
        """Store an answer and the trial's preference it is (committed when this
        returns). Raises sqlite3.IntegrityError if its request id was used before or
        its question already has a standing answer."""
        trial_id = self._trial()
        with self.store.transaction() as db:
            standing = self.count_answers(db)
            cursor = db.execute(
                "INSERT INTO web_answers (trial_id, request_id, question, generation, "
                "first_key, second_key, left_key, right_key, choice, answer, shown_at, "
                "answered_at, member) VALUES (:trial_id, :request_id, :question, :generation, "
                ":first_key, :second_key, :left_key, :right_key, :choice, :answer, "
                ":shown_at, :answered_at, :member)",
                {"trial_id": trial_id, "member": None, **row},
            )
            stored = self._answers(db, "AND id = ?", (cursor.lastrowid,))[0]
            self.store.add_preference(trial_id, standing, stored.preference())
        self._counted.pop(stored.member, None)  # read again when next asked
        self._counted[None] = standing + 1
        return stored

    def import_answers(self, answers: list[StoredAnswer]) -> None:
        """Store answers as they were, undone ones included, and the standing ones as
        the trial's preferences (the conversion of an earlier session file)."""
        trial_id = self._trial()
        self._counted.clear()
        with self.store.transaction() as db:
            for answer in answers:
                values = answer.as_dict()
                del values["id"]
                columns = ", ".join(values)
                marks = ", ".join(f":{name}" for name in values)
                db.execute(
                    f"INSERT INTO web_answers (trial_id, {columns}) VALUES (:trial_id, {marks})",
                    {"trial_id": trial_id, **values},
                )
            standing = [a for a in answers if a.undone_at is None]
            for seq, answer in enumerate(standing):
                self.store.add_preference(trial_id, seq, answer.preference())

    def _rows(self, db: Any, sql: str, args: tuple[Any, ...]) -> list[Any]:
        """Rows read on ``db`` (the connection of a transaction in progress) or, for
        None, by the store's :meth:`~prefevo.store.Store.query`."""
        return self.store.query(sql, args) if db is None else db.execute(sql, args).fetchall()

    def _answers(self, db: Any, where: str = "", params: tuple[Any, ...] = ()) -> list:
        sql = f"SELECT {ANSWER_COLUMNS} FROM web_answers WHERE trial_id = ? {where} ORDER BY id"
        return [StoredAnswer(*row) for row in self._rows(db, sql, (self._trial(), *params))]

    def answers(self, include_undone: bool = False) -> list[StoredAnswer]:
        """Answers in the order given; by default only those that stand (not undone)."""
        return self._answers(None, "" if include_undone else "AND undone_at IS NULL")

    def answer_by_request(self, request_id: str, member: int | None = None) -> StoredAnswer | None:
        """The answer sent with ``request_id`` (by the crowd's ``member``, if given)."""
        found = self._answers(None, "AND request_id = ? AND member IS ?", (request_id, member))
        return found[0] if found else None

    def answer_by_undo_request(self, request_id: str) -> StoredAnswer | None:
        found = self._answers(None, "AND undo_request_id = ?", (request_id,))
        return found[0] if found else None

    def count_answers(self, db: Any = None, member: int | None = None) -> int:
        """How many answers stand (of the crowd's ``member``, if given), read on ``db``
        (see :meth:`_rows`), or, outside a transaction, as this session last wrote or
        read them."""
        if db is None and member in self._counted:
            return self._counted[member]
        sql = "SELECT COUNT(*) FROM web_answers WHERE trial_id = ? AND undone_at IS NULL"
        params: tuple[Any, ...] = (self._trial(),)
        if member is not None:
            sql, params = sql + " AND member = ?", (*params, member)
        ((n,),) = self._rows(db, sql, params)
        if db is None:
            self._counted[member] = int(n)
        return int(n)

    def count_questions(self) -> int:
        """How many questions have standing answers (a crowd's have several each)."""
        sql = (
            "SELECT COUNT(DISTINCT question) FROM web_answers WHERE trial_id = ? "
            "AND undone_at IS NULL"
        )
        ((n,),) = self._rows(None, sql, (self._trial(),))
        return int(n)

    def member_answers(self, member: int) -> list[StoredAnswer]:
        """The crowd member ``member``'s answers, in the order given."""
        return self._answers(None, "AND member = ?", (member,))

    def undo_last(self, request_id: str) -> tuple[StoredAnswer, Checkpoint] | None:
        """Mark the last standing answer undone and rewind the trial to before it.

        Returns the undone answer and the checkpoint to resume from (the latest one
        taken before that answer entered P), or None if no answer stands. Later
        checkpoints, and the trial's records, snapshots, preferences and result after
        it, are deleted in the same transaction (:meth:`prefevo.store.Store.rewind`).
        """
        trial_id = self._trial()
        with self.store.transaction() as db:
            standing = self._answers(db, "AND undone_at IS NULL")
            if not standing:
                return None
            last = standing[-1]
            db.execute(
                "UPDATE web_answers SET undone_at = ?, undo_request_id = ? WHERE id = ?",
                (time.time(), request_id, last.id),
            )
            checkpoint = self._checkpoint(db, "answers <= ?", (len(standing) - 1,))
            if checkpoint is None:
                raise SessionDBError("no checkpoint precedes the answer being undone")
            db.execute(
                "DELETE FROM web_checkpoints WHERE trial_id = ? AND generation > ?",
                (trial_id, checkpoint.generation),
            )
            self.store.rewind(trial_id, checkpoint.generation, len(standing) - 1)
            (undone,) = self._answers(db, "AND id = ?", (last.id,))
        self._counted = {None: len(standing) - 1}
        return undone, checkpoint

    # --- search state ----------------------------------------------------------------------

    def put_progress(
        self,
        records: list[dict[str, Any]],
        checkpoints: list[Checkpoint],
        keep_every: int,
        snapshots: list[Snapshot] | None = None,
    ) -> None:
        """Store generation records, snapshots and checkpoints in one transaction.

        Checkpoints are pruned to the latest one and those at multiples of
        ``keep_every`` (the query rounds' generations), which undo resumes from.
        """
        if not records and not checkpoints and not snapshots:
            return
        trial_id = self._trial()
        with self.store.transaction() as db:
            self.store.save_generations(trial_id, records, snapshots or ())
            self._put_checkpoints(db, trial_id, checkpoints, keep_every)

    @staticmethod
    def _put_checkpoints(
        db: Any, trial_id: int, checkpoints: list[Checkpoint], keep_every: int
    ) -> None:
        now = time.time()
        db.executemany(
            "INSERT OR REPLACE INTO web_checkpoints (trial_id, generation, answers, blob, "
            "created) VALUES (?, ?, ?, ?, ?)",
            [(trial_id, c.generation, c.answers, c.blob, now) for c in checkpoints],
        )
        if checkpoints:
            latest = max(c.generation for c in checkpoints)
            db.execute(
                "DELETE FROM web_checkpoints WHERE trial_id = ? AND generation < ? "
                "AND generation % ? != 0",
                (trial_id, latest, keep_every),
            )

    def _checkpoint(self, db: Any, where: str, params: tuple[Any, ...]) -> Checkpoint | None:
        """The latest checkpoint that meets ``where`` (read on ``db``, see :meth:`_rows`)."""
        sql = (
            "SELECT generation, answers, blob FROM web_checkpoints WHERE trial_id = ? "
            f"AND {where} ORDER BY generation DESC LIMIT 1"
        )
        rows = self._rows(db, sql, (self._trial(), *params))
        if not rows:
            return None
        generation, answers, blob = rows[0]
        return Checkpoint(int(generation), int(answers), bytes(blob))

    def latest_checkpoint(self, max_answers: int) -> Checkpoint | None:
        """The latest checkpoint whose P holds at most ``max_answers`` answers."""
        return self._checkpoint(None, "answers <= ?", (max_answers,))

    def checkpoint_at(self, generation: int) -> Checkpoint | None:
        return self._checkpoint(None, "generation = ?", (generation,))

    def checkpoints(self) -> list[Checkpoint]:
        """Every checkpoint kept, oldest first."""
        rows = self.store.query(
            "SELECT generation, answers, blob FROM web_checkpoints WHERE trial_id = ? "
            "ORDER BY generation",
            (self._trial(),),
        )
        return [Checkpoint(int(g), int(a), bytes(b)) for g, a, b in rows]

    def records(self) -> list[dict[str, Any]]:
        """The trial's generation records, oldest first (as GenerationRecord.as_dict)."""
        out = []
        for stored in self.store.generations(self._trial()):
            record = {name: stored[name] for name in GENERATION_FIELDS}
            record["user_active"] = bool(record["user_active"])
            out.append(record)
        return out


__all__ = [
    "Checkpoint",
    "SessionDB",
    "SessionDBError",
    "StoredAnswer",
    "find_session",
    "read_session",
]
