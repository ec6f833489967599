"""The SQLite results store: the only module that writes results.

One database holds experiments, their trials, each trial's per-generation records,
every preference, the latest checkpoint of each running trial and the final
results; and, for a trial whose user is a person, what ``prefevo serve`` keeps of
its session (the ``web_*`` tables, :mod:`prefevo.store.schema`, written by
:mod:`prefevo.web.db` inside this store's transactions). It runs in WAL mode so
that readers (``prefevo plot``, ``report``) may read while the single writer (the
experiment driver, or ``prefevo serve``) runs. Each chunk of a trial is
written in one transaction together with its checkpoint, so a killed driver leaves
every trial at a consistent generation from which it resumes.
"""

from __future__ import annotations

import json
import platform
import sqlite3
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from prefevo import code_version
from prefevo.engine import current_engine, engine_differences, learns, mismatch_message
from prefevo.store.files import RESULTS_SCHEMA_VERSION, connect_readonly, database_problem
from prefevo.store.reader import StoreError, StoreReader, TrialRow
from prefevo.store.records import GENERATION_FIELDS
from prefevo.store.schema import (
    INSERT_GENERATION,
    INSERT_PREFERENCE,
    array_to_blob,
    create_or_migrate,
    sql_value,
)

__all__ = ["SCHEMA_VERSION", "EngineMismatch", "Store", "StoreError", "TrialRow"]

SCHEMA_VERSION = RESULTS_SCHEMA_VERSION


def environment() -> dict[str, str]:
    """Versions and machine recorded with each trial."""
    import mujoco  # the version only, when a trial starts: readers stay light

    return {
        "prefevo_version": code_version(),
        "numpy_version": np.__version__,
        "mujoco_version": mujoco.__version__,
        "machine": f"{platform.node()} {platform.machine()} {platform.system()} "
        f"{platform.release()} python {platform.python_version()}",
    }


#: The held-out row's fields that are not kept as they are.
_ARRAYS = ("d_ends", "engine")


class EngineMismatch(StoreError):
    """A trial or an experiment made under one engine would go on under another
    (:mod:`prefevo.engine`); the store is left as it was."""


_WRITERS: dict[Path, threading.RLock] = {}
_WRITERS_LOCK = threading.Lock()


def _writer_lock(path: Path) -> threading.RLock:
    """One lock per results file in this process, held by a write transaction from
    BEGIN to COMMIT: the stores of one file (a study's sessions, each its own
    connection) queue for SQLite's write lock here, woken in turn, instead of in
    SQLite's busy handler, which polls with sleeps of up to 100 ms and lets a request
    wait seconds behind a few checkpoints under load (tests/test_web_load.py)."""
    key = path.resolve()
    with _WRITERS_LOCK:
        return _WRITERS.setdefault(key, threading.RLock())


class Store(StoreReader):
    """A results database. Open one per process; only one process should write.

    The queries are :class:`~prefevo.store.reader.StoreReader`'s; this class opens the
    file and writes."""

    def __init__(
        self,
        path: str | Path,
        readonly: bool = False,
        *,
        durable: bool = False,
        threaded: bool = False,
        allow_engine_change: bool = False,
    ) -> None:
        """``durable``: every commit reaches the disk before it returns (SQLite's
        ``synchronous=FULL``: a person's acknowledged answer survives a power cut).
        ``threaded``: the connection may be used from several threads, one
        :meth:`transaction` at a time. ``allow_engine_change``: a trial made under
        another engine goes on under this one, the change recorded, instead of
        :class:`EngineMismatch` (the CLI's ``--allow-engine-change``)."""
        self.path = Path(path)
        self.allow_engine_change = allow_engine_change
        # what the file is, found out before anything is created, migrated or
        # switched to WAL: a refused file stays byte for byte as it was
        problem = database_problem(self.path, "results", write=not readonly)
        if problem is not None:
            raise StoreError(problem)
        try:
            if readonly:
                self._db = connect_readonly(self.path)
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._db = sqlite3.connect(self.path, timeout=30.0, check_same_thread=not threaded)
        except (OSError, sqlite3.Error) as error:
            raise StoreError(f"cannot open {str(self.path)!r}: {error}") from None
        self._db.row_factory = sqlite3.Row
        self._lock = threading.RLock()
        self._writer = _writer_lock(self.path)
        self._depth = 0  # of nested transactions: only the outermost commits
        if not readonly:
            try:
                self._db.execute("PRAGMA journal_mode=WAL")
                self._db.execute(f"PRAGMA synchronous={'FULL' if durable else 'NORMAL'}")
                create_or_migrate(self._db)
            except sqlite3.DatabaseError as error:
                self._db.close()
                raise StoreError(f"cannot write {str(self.path)!r}: {error}") from None

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction, committed when the block ends or rolled back if it
        raises; a transaction opened inside it is part of it. Holds the store's lock
        (one thread at a time), and SQLite's write lock from its start."""
        with self._lock:
            if self._depth:
                self._depth += 1
                try:
                    yield self._db
                finally:
                    self._depth -= 1
                return
            self._depth = 1
            try:
                with self._writer:
                    self._db.execute("BEGIN IMMEDIATE")
                    try:
                        yield self._db
                        self._db.commit()
                    except BaseException:
                        self._db.rollback()
                        raise
            finally:
                self._depth = 0

    # --- experiments and trials -------------------------------------------------------

    def ensure_experiment(self, name: str, config: dict[str, Any]) -> None:
        """Register an experiment, or check that it was registered with this config."""
        text = json.dumps(config, sort_keys=True)
        row = self._db.execute(
            "SELECT config_json FROM experiments WHERE name = ?", (name,)
        ).fetchone()
        if row is None:
            with self.transaction() as db:
                db.execute("INSERT INTO experiments VALUES (?, ?, ?)", (name, text, time.time()))
        elif row[0] != text:
            differing = ", ".join(_differing_fields(json.loads(row[0]), json.loads(text))[:4])
            raise StoreError(
                f"experiment {name!r} in {str(self.path)!r} was run with another "
                f"configuration ({differing} differ); use another --out database or "
                "another experiment name"
            )

    def add_trials(self, experiment: str, trials: Sequence[dict[str, Any]]) -> None:
        """Insert the grid's trials that are not there yet (dicts of TrialRow fields)."""
        with self.transaction() as db:
            db.executemany(
                "INSERT OR IGNORE INTO trials (experiment, grid_index, variant, user_model, "
                "replicate, seed, config_json) VALUES (:experiment, :grid_index, :variant, "
                ":user_model, :replicate, :seed, :config_json)",
                [{"experiment": experiment, **t} for t in trials],
            )

    def mark_running(self, trial_id: int) -> None:
        """The trial's work starts (or resumes) in this process: its engine is recorded
        when it first runs, and checked against this process's when it resumes
        (:class:`EngineMismatch`, unless the store allows the change, which is then
        appended to the trial's record). The BLAS library is compared only for a
        trial that learns a user model: it decides no other trial's bits."""
        engine = current_engine()
        with self.transaction() as db:
            learning = self._learns(self.trial(trial_id).config_json)
            recorded = self.engine_of(trial_id)
            latest = self.latest_engine_of(trial_id)  # after a forced change, the new one
            (done,) = db.execute(
                "SELECT generations_done FROM trials WHERE id = ?", (trial_id,)
            ).fetchone()
            started = done > 0 or self.checkpoint(trial_id) is not None
            changes = engine_differences(latest, engine, learning=learning) if started else []
            if changes and not self.allow_engine_change:
                raise EngineMismatch(
                    mismatch_message(f"trial {trial_id}", latest, engine, learning=learning)
                )
            if changes:
                history = self.engine_changes_of(trial_id)
                history.append({"at": time.time(), "changes": changes, "engine": engine})
                db.execute(
                    "UPDATE trials SET engine_changes_json = ? WHERE id = ?",
                    (json.dumps(history, sort_keys=True), trial_id),
                )
            # the engine that made the trial's first generations stays its record
            first = recorded if started else engine
            db.execute(
                "UPDATE trials SET status = 'running', started = COALESCE(started, :now), "
                "prefevo_version = :prefevo, numpy_version = :numpy, mujoco_version = :mujoco, "
                "machine = :machine, engine_json = :engine WHERE id = :id",
                {
                    "now": time.time(),
                    "id": trial_id,
                    "engine": json.dumps(first or engine, sort_keys=True),
                    **_env_params(),
                },
            )

    def engine_problem(self, experiment: str) -> str | None:
        """Why the experiment cannot go on (resumed, or extended with more trials) in
        this process without ``allow_engine_change``: the first of its trials whose
        latest engine is another; None where all that ran went on under this one."""
        if self.allow_engine_change:
            return None
        engine = current_engine()
        for row in self.trials(experiment):
            if row.generations_done == 0 and row.status != "done":
                continue
            latest = self.latest_engine_of(row.id)
            learning = self._learns(row.config_json)
            if engine_differences(latest, engine, learning=learning):
                return mismatch_message(
                    f"experiment {experiment!r} (its trial {row.id})",
                    latest,
                    engine,
                    learning=learning,
                )
        return None

    @staticmethod
    def _learns(config_json: str) -> bool:
        """Whether the stored trial trains a user model (its bits then go through BLAS)."""
        config = json.loads(config_json)
        return learns(config.get("variant", "fs"), config.get("user_model", "mlp"))

    def save_chunk(
        self,
        trial_id: int,
        records: Sequence[dict[str, Any]],
        preferences: Sequence[dict[str, int]],
        checkpoint: tuple[int, bytes] | None,
        snapshots: Sequence[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = (),
    ) -> None:
        """Append generation records and preferences, and replace the checkpoint, atomically.

        ``snapshots`` are (generation, genomes, ids, ages) of the population, kept for
        later analysis (``prefevo explain`` samples policies from them).
        Rows already stored (a chunk re-run after a crash) are left as they were.
        """
        with self.transaction() as db:
            db.executemany(
                "INSERT OR IGNORE INTO snapshots VALUES (?, ?, ?, ?, ?)",
                [
                    (trial_id, g, array_to_blob(genomes), array_to_blob(ids), array_to_blob(ages))
                    for g, genomes, ids, ages in snapshots
                ],
            )
            _append(db, trial_id, records, preferences)
            if checkpoint is not None:
                generation, blob = checkpoint
                db.execute(
                    "INSERT OR REPLACE INTO checkpoints VALUES (?, ?, ?)",
                    (trial_id, generation, blob),
                )
                db.execute(
                    "UPDATE trials SET generations_done = ? WHERE id = ?", (generation, trial_id)
                )

    def save_held_out(self, rows: Sequence[dict[str, Any]]) -> None:
        """Store held-out runs (:meth:`~prefevo.store.reader.StoreReader.held_out_rows`'
        fields, ``d_ends`` an array, ``engine`` a mapping), replacing those of the same
        trial and generation."""
        with self.transaction() as db:
            db.executemany(
                "INSERT OR REPLACE INTO held_out VALUES (:trial_id, :generation, :starts, "
                ":degrees, :mean_d_end, :share, :d_ends, :engine_json, :computed)",
                [
                    {
                        **{
                            k: sql_value(v) for k, v in row.items() if k not in ("d_ends", "engine")
                        },
                        "d_ends": array_to_blob(np.asarray(row["d_ends"], dtype=np.float64)),
                        "engine_json": json.dumps(dict(row["engine"]), sort_keys=True),
                    }
                    for row in rows
                ],
            )
        self.__dict__.pop("_has_held_out", None)

    def finish(self, trial_id: int, result: Any) -> None:
        """Store a TrialResult and mark the trial done; its checkpoint is dropped."""
        summary = result.summary()
        records = [r.as_dict() for r in result.records]
        with self.transaction() as db:
            _append(db, trial_id, records, result.preferences)
            db.execute(
                "INSERT OR REPLACE INTO results VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    trial_id,
                    json.dumps(summary, sort_keys=True),
                    array_to_blob(result.final_genomes),
                    array_to_blob(result.final_ages),
                    array_to_blob(result.final_qualities),
                    array_to_blob(result.final_ids),
                    array_to_blob(result.final_d_end),
                    result.user_model,
                ),
            )
            db.execute(
                "UPDATE trials SET status = 'done', error = NULL, generations_done = ?, "
                "best_d_end = ?, user_stopped_at = ?, cpu_seconds = ?, wall_seconds = ?, "
                "finished = ? WHERE id = ?",
                (
                    result.generations,
                    result.best_d_end,
                    result.user_stopped_at,
                    result.cpu_seconds,
                    result.wall_seconds,
                    time.time(),
                    trial_id,
                ),
            )
            db.execute("DELETE FROM checkpoints WHERE trial_id = ?", (trial_id,))

    def fail(self, trial_id: int, error: str) -> None:
        with self.transaction() as db:
            db.execute(
                "UPDATE trials SET status = 'failed', error = ?, finished = ? WHERE id = ?",
                (error, time.time(), trial_id),
            )

    def reset_failed(self, experiment: str) -> int:
        """Put failed trials back to pending (a rerun retries them); returns how many."""
        with self.transaction() as db:
            cursor = db.execute(
                "UPDATE trials SET status = 'pending', error = NULL "
                "WHERE experiment = ? AND status = 'failed'",
                (experiment,),
            )
            return cursor.rowcount

    # --- a trial that grows and rewinds (a person's session, prefevo.web.db) -------------

    def save_generations(
        self,
        trial_id: int,
        records: Sequence[dict[str, Any]],
        snapshots: Sequence[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = (),
    ) -> None:
        """Append generation records and population snapshots (as :meth:`save_chunk`)
        without a checkpoint; ``generations_done`` becomes the number of records stored."""
        with self.transaction() as db:
            self.save_chunk(trial_id, records, (), None, snapshots)
            db.execute(
                "UPDATE trials SET generations_done = "
                "(SELECT COUNT(*) FROM generations WHERE trial_id = :id) WHERE id = :id",
                {"id": trial_id},
            )

    def add_preference(self, trial_id: int, seq: int, preference: dict[str, int]) -> None:
        """Store the trial's preference number ``seq`` (first, second, answer, generation)."""
        with self.transaction() as db:
            db.execute(
                INSERT_PREFERENCE.replace("INSERT OR IGNORE", "INSERT"),
                _preference_values(trial_id, seq, preference),
            )

    def rewind(self, trial_id: int, generation: int, preferences: int) -> None:
        """Take a trial back to where ``generation`` generations were done and its first
        ``preferences`` preferences given: what came after is deleted, a result too,
        and the trial is running again (a person's Undo)."""
        with self.transaction() as db:
            for table, where in (
                ("generations", "generation >= :generation"),
                ("snapshots", "generation > :generation"),
                ("preferences", "seq >= :preferences"),
                ("results", "1"),
            ):
                db.execute(
                    f"DELETE FROM {table} WHERE trial_id = :id AND {where}",
                    {"id": trial_id, "generation": generation, "preferences": preferences},
                )
            db.execute(
                "UPDATE trials SET status = 'running', error = NULL, generations_done = ?, "
                "best_d_end = NULL, user_stopped_at = NULL, cpu_seconds = NULL, "
                "wall_seconds = NULL, finished = NULL WHERE id = ?",
                (generation, trial_id),
            )


def _append(
    db: sqlite3.Connection,
    trial_id: int,
    records: Sequence[dict[str, Any]],
    preferences: Sequence[dict[str, int]],
) -> None:
    """Insert generation records and preferences; rows already there are kept as they are."""
    db.executemany(
        INSERT_GENERATION,
        [(trial_id, *[sql_value(r[k]) for k in GENERATION_FIELDS]) for r in records],
    )
    db.executemany(
        INSERT_PREFERENCE,
        [_preference_values(trial_id, seq, p) for seq, p in enumerate(preferences)],
    )


def _preference_values(trial_id: int, seq: int, preference: dict[str, int]) -> tuple:
    """A preference's row; ``member`` NULL for a trial's one user (no crowd)."""
    return (
        trial_id,
        seq,
        preference["first"],
        preference["second"],
        preference["answer"],
        preference["generation"],
        preference.get("member"),
    )


def _env_params() -> dict[str, str]:
    env = environment()
    return {
        "prefevo": env["prefevo_version"],
        "numpy": env["numpy_version"],
        "mujoco": env["mujoco_version"],
        "machine": env["machine"],
    }


def _differing_fields(stored: Any, given: Any, prefix: str = "") -> list[str]:
    """The dotted paths at which two JSON configurations differ (for a refusal that
    says what changed, e.g. ``robot.rangefinder_angles_deg``)."""
    if isinstance(stored, dict) and isinstance(given, dict):
        found: list[str] = []
        for key in sorted(set(stored) | set(given)):
            if stored.get(key, _ABSENT) != given.get(key, _ABSENT):
                if key in stored and key in given:
                    found += _differing_fields(stored[key], given[key], f"{prefix}{key}.")
                else:
                    found.append(f"{prefix}{key}")
        return found
    return [prefix.rstrip(".") or "the configuration"]


_ABSENT = object()
