"""The reading half of the results store: every query an analysis makes.

:class:`StoreReader` holds the queries; :class:`prefevo.store.Store` (the one class
to open: ``Store(path, readonly=True)`` to read) adds the connection and the writes.
A reader gets plain rows and arrays; :mod:`prefevo.analysis.explain.stored` makes a typed
trial of them.
"""

from __future__ import annotations

import functools
import json
import sqlite3
import threading
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from prefevo.store.schema import blob_to_array

__all__ = ["StoreError", "StoreReader", "TrialRow"]


class StoreError(ValueError):
    """The database cannot be used as asked (another config, not a prefevo store)."""


@dataclass(frozen=True)
class TrialRow:
    id: int
    experiment: str
    grid_index: int
    variant: str
    user_model: str | None
    replicate: int
    seed: int
    config_json: str
    status: str
    error: str | None
    generations_done: int
    best_d_end: float | None
    user_stopped_at: int | None


_SELECT_TRIALS = f"SELECT {', '.join(f.name for f in fields(TrialRow))} FROM trials"


class StoreReader:
    """The queries of :class:`prefevo.store.Store`, which opens the connection."""

    path: Path
    _db: sqlite3.Connection
    _lock: threading.RLock

    # --- experiments and trials -------------------------------------------------------

    def experiment_config(self, name: str) -> dict[str, Any]:
        row = self._db.execute(
            "SELECT config_json FROM experiments WHERE name = ?", (name,)
        ).fetchone()
        if row is None:
            raise StoreError(f"no experiment {name!r} in {str(self.path)!r}")
        return dict(json.loads(row[0]))

    def experiments(self) -> list[str]:
        return [r[0] for r in self._db.execute("SELECT name FROM experiments ORDER BY created")]

    def trials(self, experiment: str | None = None) -> list[TrialRow]:
        query = _SELECT_TRIALS
        args: tuple[Any, ...] = ()
        if experiment is not None:
            query += " WHERE experiment = ?"
            args = (experiment,)
        rows = self._db.execute(query + " ORDER BY experiment, grid_index", args)
        return [TrialRow(*row) for row in rows]

    def trial(self, trial_id: int) -> TrialRow:
        for row in self._db.execute(_SELECT_TRIALS + " WHERE id = ?", (trial_id,)):
            return TrialRow(*row)
        raise StoreError(f"no trial {trial_id} in {str(self.path)!r}")

    def checkpoint(self, trial_id: int) -> tuple[int, bytes] | None:
        row = self._db.execute(
            "SELECT generation, blob FROM checkpoints WHERE trial_id = ?", (trial_id,)
        ).fetchone()
        return None if row is None else (int(row[0]), bytes(row[1]))

    # --- what the trials recorded ----------------------------------------------------

    def query(self, sql: str, params: Sequence[Any] | dict[str, Any] = ()) -> list[sqlite3.Row]:
        """The rows of one SELECT, read under the store's lock: for a module that keeps
        tables of its own in the store (:mod:`prefevo.web.db`)."""
        with self._lock:
            return self._db.execute(sql, params).fetchall()

    def tables(self) -> set[str]:
        """The tables the file has (a version 1 store read as it is lacks ``web_*``)."""
        rows = self.query("SELECT name FROM sqlite_master WHERE type = 'table'")
        return {str(row[0]) for row in rows}

    def generations(self, trial_id: int) -> list[dict[str, Any]]:
        rows = self._db.execute(
            "SELECT * FROM generations WHERE trial_id = ? ORDER BY generation", (trial_id,)
        )
        return [dict(row) for row in rows]

    def curves(self, experiment: str) -> dict[int, np.ndarray]:
        """best_d_end per generation of every done trial of an experiment."""
        rows = self._db.execute(
            "SELECT g.trial_id, g.best_d_end FROM generations g JOIN trials t "
            "ON t.id = g.trial_id WHERE t.experiment = ? AND t.status = 'done' "
            "ORDER BY g.trial_id, g.generation",
            (experiment,),
        )
        curves: dict[int, list[float]] = {}
        for trial_id, value in rows:
            curves.setdefault(trial_id, []).append(value)
        return {k: np.array(v) for k, v in curves.items()}

    def snapshots(self, trial_id: int) -> list[dict[str, Any]]:
        """Population snapshots (generation, genomes (n, 40), ids, ages), oldest first."""
        rows = self._db.execute(
            "SELECT generation, genomes, ids, ages FROM snapshots WHERE trial_id = ? "
            "ORDER BY generation",
            (trial_id,),
        )
        return [
            {
                "generation": int(r[0]),
                "genomes": blob_to_array(r[1]),
                "ids": blob_to_array(r[2]),
                "ages": blob_to_array(r[3]),
            }
            for r in rows
        ]

    def answer_counts(self, experiment: str) -> dict[int, int]:
        """The answers (preferences) each of the experiment's trials has, by trial id
        (a trial with none is left out)."""
        rows = self.query(
            "SELECT trial_id, COUNT(*) FROM preferences WHERE trial_id IN "
            "(SELECT id FROM trials WHERE experiment = ?) GROUP BY trial_id",
            (experiment,),
        )
        return {int(trial_id): int(n) for trial_id, n in rows}

    def person_answer_seconds(self) -> list[float]:
        """How long a person took over each answer that stands, from the pair being
        shown to the answer (the web page's ``web_answers``), in seconds; empty where
        no person has answered in this store."""
        if "web_answers" not in self.tables():  # a store from before the web's tables
            return []
        rows = self.query("SELECT answered_at - shown_at FROM web_answers WHERE undone_at IS NULL")
        return [float(seconds) for (seconds,) in rows if seconds is not None and seconds >= 0]

    def preferences(self, trial_id: int) -> list[dict[str, int]]:
        """The trial's answers in order: ``first``, ``second`` (the policies' ids),
        ``answer``, ``generation``, and ``member``, the crowd member who gave it
        (left out for a trial's one user, as TrialResult.preferences leaves it out)."""
        member = "member" if self._has_members else "NULL AS member"
        rows = self._db.execute(
            f"SELECT first_id AS first, second_id AS second, answer, generation, {member} "
            "FROM preferences WHERE trial_id = ? ORDER BY seq",
            (trial_id,),
        )
        return [
            {k: v for k, v in dict(row).items() if k != "member" or v is not None} for row in rows
        ]

    @functools.cached_property
    def _has_members(self) -> bool:
        """Whether the store has schema 5's ``preferences.member`` (read once)."""
        return any(row[1] == "member" for row in self.query("PRAGMA table_info(preferences)"))

    def result(self, trial_id: int) -> dict[str, Any]:
        row = self._db.execute("SELECT * FROM results WHERE trial_id = ?", (trial_id,)).fetchone()
        if row is None:
            raise StoreError(f"trial {trial_id} has no final result (not finished)")
        out: dict[str, Any] = {"summary": json.loads(row["summary_json"])}
        for name in ("final_genomes", "final_ages", "final_qualities", "final_ids", "final_d_end"):
            out[name] = blob_to_array(row[name])
        out["user_model"] = row["user_model"]
        return out

    @functools.cached_property
    def _has_held_out(self) -> bool:
        """Whether the store has schema 4's ``held_out`` table (read once)."""
        return "held_out" in self.tables()

    def held_out_rows(self, trial_ids: Sequence[int] | None = None) -> list[dict[str, Any]]:
        """The stored held-out runs (:mod:`prefevo.analysis.report.held_out`) of the trials
        (every trial's where None): ``trial_id``, ``generation``, ``starts``,
        ``degrees``, ``mean_d_end``, ``share``, ``d_ends`` (an array), ``engine``
        (the engine it was computed under) and ``computed``; an older store has none."""
        if not self._has_held_out:
            return []
        sql = "SELECT * FROM held_out"
        params: tuple[Any, ...] = ()
        if trial_ids is not None:
            wanted = sorted({int(i) for i in trial_ids})
            if not wanted:
                return []
            sql += f" WHERE trial_id IN ({', '.join('?' * len(wanted))})"
            params = tuple(wanted)
        out = []
        for row in self.query(sql + " ORDER BY trial_id, generation", params):
            item = dict(row)
            item["d_ends"] = blob_to_array(item["d_ends"])
            item["engine"] = json.loads(item.pop("engine_json"))
            out.append(item)
        return out

    @property
    def compact_of(self) -> str | None:
        """For a compact store (``prefevo export --format store``): the file it was
        made from; None for a full store."""
        row = self._db.execute("SELECT value FROM meta WHERE key = 'compact_of'").fetchone()
        return None if row is None else str(row[0])

    def environment_of(self, trial_id: int) -> dict[str, str | None]:
        row = self._db.execute(
            "SELECT prefevo_version, numpy_version, mujoco_version, machine FROM trials "
            "WHERE id = ?",
            (trial_id,),
        ).fetchone()
        return dict(row) if row else {}

    @functools.cached_property
    def _has_engine_columns(self) -> bool:
        """Whether the trials table has schema 3's engine columns; read once (a writer
        migrates the store when it opens it, before any query)."""
        columns = {row[1] for row in self.query("PRAGMA table_info(trials)")}
        return "engine_json" in columns

    def engine_of(self, trial_id: int) -> dict[str, str | None]:
        """The engine the trial first ran under (:mod:`prefevo.engine`). A trial of a
        store from before the record gives what its version columns kept (MuJoCo's and
        numpy's versions, where it ran), and a trial that never ran gives ``{}``."""
        if self._has_engine_columns:
            (text,) = self.query("SELECT engine_json FROM trials WHERE id = ?", (trial_id,))[0]
            if text:
                return dict(json.loads(text))
        env = self.environment_of(trial_id)
        legacy = {
            "mujoco": env.get("mujoco_version"),
            "numpy": env.get("numpy_version"),
            "prefevo": env.get("prefevo_version"),
        }
        return {key: value for key, value in legacy.items() if value}

    def latest_engine_of(self, trial_id: int) -> dict[str, str | None]:
        """The engine the trial last went on under: its first (:meth:`engine_of`), or
        the one of its latest forced change."""
        changes = self.engine_changes_of(trial_id)
        return dict(changes[-1]["engine"]) if changes else self.engine_of(trial_id)

    def engine_changes_of(self, trial_id: int) -> list[dict[str, Any]]:
        """Each time the trial was resumed under another engine by request
        (``--allow-engine-change``): when, and the engine it went on under."""
        if not self._has_engine_columns:
            return []
        (text,) = self.query("SELECT engine_changes_json FROM trials WHERE id = ?", (trial_id,))[0]
        return list(json.loads(text)) if text else []
