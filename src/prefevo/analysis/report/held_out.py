"""The held-out outcome: a trial judged where selection never looked.

Selection sees one start: the paper's exact one (or, with start noise, the starts it
drew). A robot that ends at the light from it may have found a lucky bit pattern of
that start, not a way to the light (docs/robustness.md). So a trial's **outcome** is
its final best robot (the final population's least dEnd from the exact start) run
from the :data:`~prefevo.run.robustness.ROBUST_STARTS` held-out starts, its hips turned
uniformly within :data:`~prefevo.run.robustness.ROBUST_DEGREES` degrees by draws of a
seed no search uses (:func:`prefevo.run.robustness.start_angles`): the **held-out mean
dEnd**, and the share of those starts that end within 1 m of the light, whose
reaching 80 % is the robust count. Every command that judges a trial (``report``,
``report --json``, ``calibrate``, ``show``) takes it from :func:`trial_outcomes`.

It is stored with the trial once computed (the store's ``held_out`` table, with the
engine it was computed under), so that a report does not re-simulate a grid each
time; ``--recompute`` computes it anew. The held-out Fig. 3 curve is the same
measure for the best robot of every ``every``-th generation, taken from the full
store's population snapshots (a compact store keeps the computed values, not the
snapshots).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prefevo.engine import current_engine, deciding_for, engine_differences
from prefevo.run.final_choice import final_robot_index
from prefevo.run.robustness import (
    REACHED_WITHIN,
    ROBUST_DEGREES,
    ROBUST_SHARE,
    ROBUST_STARTS,
    held_out_d_ends,
)

#: Trials run together per call of the simulation (their robots in one batch).
CHUNK = 16


@dataclass(frozen=True)
class HeldOut:
    """One robot from the held-out starts."""

    generation: int
    """The generations the trial had run when this was its best robot."""
    mean_d_end: float
    share: float
    """Of the held-out starts, those that end within 1 m of the light."""
    engine: dict[str, str | None]
    """The engine it was computed under (what decides a walk: not the BLAS kernel)."""

    @property
    def robust(self) -> bool:
        return bool(self.share >= ROBUST_SHARE)


@dataclass
class TrialOutcome:
    """A finished trial's held-out outcome, and its held-out curve where computed."""

    final: HeldOut
    curve: list[HeldOut] = field(default_factory=list)
    """Every ``every``-th generation's best robot, oldest first (empty where none)."""


def _held_out(row: dict[str, Any]) -> HeldOut:
    return HeldOut(
        int(row["generation"]), float(row["mean_d_end"]), float(row["share"]), row["engine"]
    )


def _row(trial_id: int, generation: int, d_ends: np.ndarray) -> dict[str, Any]:
    return {
        "trial_id": trial_id,
        "generation": generation,
        "starts": ROBUST_STARTS,
        "degrees": ROBUST_DEGREES,
        "mean_d_end": float(d_ends.mean()),
        "share": float(np.mean(d_ends < REACHED_WITHIN)),
        "d_ends": d_ends,
        "engine": {k: current_engine()[k] for k in deciding_for(learning=False)},
        "computed": time.time(),
    }


def _snapshot_best(store: Any, trial_id: int, every: int) -> list[tuple[int, np.ndarray]]:
    """(generation, genome) of the best robot (least dEnd from the trial's own start)
    of each population snapshot at a multiple of ``every`` generations."""
    records = {r["generation"]: r for r in store.generations(trial_id)}
    out = []
    for snapshot in store.snapshots(trial_id):
        generation = int(snapshot["generation"])
        record = records.get(generation - 1)  # the record of the generation just run
        if generation % every or record is None:
            continue
        where = np.flatnonzero(snapshot["ids"] == record["best_d_end_genome_id"])
        if where.size:
            out.append((generation, snapshot["genomes"][int(where[0])]))
    return out


def trial_outcomes(
    store: Any,
    rows: Sequence[Any],
    *,
    compute: bool = True,
    recompute: bool = False,
    every: int | None = None,
    save: Callable[[list[dict[str, Any]]], None] | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    threads: int | None = None,
) -> dict[int, TrialOutcome]:
    """Trial id -> its :class:`TrialOutcome`, for each finished trial of ``rows``.

    What the store holds is used as it is; what it lacks is computed (unless
    ``compute`` is false: those trials are then left out), and all of it with
    ``recompute``. ``every``: the held-out curve too, at each multiple of ``every``
    generations where the store has a population snapshot. ``save(rows)`` keeps the
    newly computed runs (a :meth:`prefevo.store.Store.save_held_out`), chunk by chunk,
    so that an interrupted computation keeps what it did. ``on_progress(done, total)``
    counts robots."""
    from prefevo.config import stored_trial_config

    done = [row for row in rows if row.status == "done"]
    stored: dict[int, dict[int, HeldOut]] = {}
    if not recompute:
        for item in store.held_out_rows([row.id for row in done]):
            stored.setdefault(item["trial_id"], {})[item["generation"]] = _held_out(item)
    wanted: dict[tuple[str, str], list[tuple[int, int, np.ndarray]]] = {}
    worlds: dict[tuple[str, str], tuple[Any, Any]] = {}
    for row in done:
        have = stored.get(row.id, {})
        robots: list[tuple[int, np.ndarray]] = []
        if row.generations_done not in have:
            result = store.result(row.id)
            best = result["final_genomes"][
                final_robot_index(result["summary"], result["final_d_end"])
            ]
            robots.append((row.generations_done, best))
        if every:
            robots += [
                (g, genome)
                for g, genome in _snapshot_best(store, row.id, every)
                if g not in have and g != row.generations_done
            ]
        if not robots or not compute:
            continue
        config = stored_trial_config(row.config_json)
        key = (config.task.model_dump_json(), config.robot.model_dump_json())
        worlds[key] = (config.task, config.robot)
        wanted.setdefault(key, []).extend((row.id, g, genome) for g, genome in robots)
    total = sum(len(v) for v in wanted.values())
    computing = {trial_id for members in wanted.values() for trial_id, _, _ in members}
    _warn_of_other_engines(store, [row for row in done if row.id in computing])
    finished = 0
    for key, members in wanted.items():
        task, robot = worlds[key]
        for start in range(0, len(members), CHUNK):
            part = members[start : start + CHUNK]
            d_ends = held_out_d_ends(
                np.stack([g for _, _, g in part]), task, robot, threads=threads
            )
            new = [_row(i, g, d) for (i, g, _), d in zip(part, d_ends, strict=True)]
            for item in new:
                stored.setdefault(item["trial_id"], {})[item["generation"]] = _held_out(item)
            if save is not None:
                save(new)
            finished += len(part)
            if on_progress is not None:
                on_progress(finished, total)
    outcomes = {}
    for row in done:
        have = stored.get(row.id, {})
        if row.generations_done not in have:
            continue
        curve = [
            have[g]
            for g in sorted(have)
            if not every or g % every == 0 or g == row.generations_done
        ]
        outcomes[row.id] = TrialOutcome(have[row.generations_done], curve)
    return outcomes


def _warn_of_other_engines(store: Any, rows: Sequence[Any]) -> None:
    """A warning, one line, where held-out runs are about to be computed for trials made
    under another engine: the outcomes are this engine's (as each row records), not
    their trials', and a row of a table should not mix the two. Held-out runs train no
    user model, so BLAS does not count."""
    current = current_engine()
    differing: dict[str, int] = {}
    for row in rows:
        for change in engine_differences(store.engine_of(row.id), current, learning=False):
            differing[change] = differing.get(change, 0) + 1
    if differing:
        import warnings

        changes = "; ".join(f"{change} ({count} trials)" for change, count in differing.items())
        warnings.warn(
            f"held-out runs computed under another engine than their trials': {changes}. "
            "Hold the engine that made them (prefevo engine; NPY_DISABLE_CPU_FEATURES for "
            "numpy's SIMD level) to compute them on theirs",
            stacklevel=3,
        )


class StoreSaver:
    """``save`` for :func:`trial_outcomes`: keeps what was computed and writes it into
    the results store at ``path`` when closed, after the reader is done (a report
    reads through its own read-only connection, which a write under it could tear).
    A store that cannot be written (a read-only file) is not an error: ``problem``
    says why, and the next report computes the outcomes again."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.problem: str | None = None
        self.saved = 0
        self._rows: list[dict[str, Any]] = []

    def __call__(self, rows: list[dict[str, Any]]) -> None:
        self._rows.extend(rows)

    def close(self) -> None:
        """Write what was kept (also when the computation was interrupted)."""
        if not self._rows:
            return
        import sqlite3

        from prefevo.store import Store, StoreError

        rows, self._rows = self._rows, []
        try:
            with Store(self.path) as store:
                store.save_held_out(rows)
            self.saved += len(rows)
        except (StoreError, sqlite3.Error, OSError) as error:
            self.problem = str(error)

    def __enter__(self) -> StoreSaver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
