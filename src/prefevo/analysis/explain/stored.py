"""One stored trial, read once and typed: what ``show`` and ``explain`` look inside.

:func:`read_trial` gathers what the results store keeps of a trial (its row, its
configuration, its generation records and its final result) into a frozen
:class:`StoredTrial`. Population snapshots, the bulk of a trial's storage, are read
only when asked for.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from prefevo.config import TrialConfig, stored_trial_config
from prefevo.store import Store, StoreError, TrialRow
from prefevo.store.records import GENERATION_FIELDS, GenerationRecord


@dataclass(frozen=True)
class StoredResult:
    """A finished trial's final population and summary (the store's ``results`` row)."""

    summary: dict[str, Any]
    genomes: np.ndarray
    """``(n, 40)`` genomes of the final population."""
    ids: np.ndarray
    """``(n,)`` their genome ids (unique within the trial)."""
    ages: np.ndarray
    qualities: np.ndarray
    d_end: np.ndarray
    """``(n,)`` each genome's dEnd (eq. 7) as the trial simulated it."""
    user_model_pickle: bytes | None
    """The trained user model, pickled; None for FS, and in a compact store."""


@dataclass(frozen=True)
class Snapshot:
    """A population the trial stored on its way (``prefevo explain`` samples from these)."""

    generation: int
    """Generations completed when this population existed."""
    genomes: np.ndarray
    ids: np.ndarray
    ages: np.ndarray


@dataclass(frozen=True)
class StoredTrial:
    """What the results store keeps of one trial; see :func:`read_trial`."""

    row: TrialRow
    config: TrialConfig
    """The trial's configuration: its variant, task, robot and world."""
    generations: tuple[GenerationRecord, ...]
    """One record per generation completed, oldest first."""
    result: StoredResult | None
    """The final result; None while the trial has not finished."""
    store: Store = field(repr=False, compare=False)
    """Where the snapshots are read from, on first use (the store must still be open)."""

    @property
    def id(self) -> int:
        return self.row.id

    def require_result(self) -> StoredResult:
        """The final result; StoreError for a trial that has not finished."""
        if self.result is None:
            raise StoreError(f"trial {self.id} has no final result (not finished)")
        return self.result

    @cached_property
    def snapshots(self) -> tuple[Snapshot, ...]:
        """The population snapshots, oldest first."""
        return tuple(
            Snapshot(
                generation=snapshot["generation"],
                genomes=snapshot["genomes"],
                ids=snapshot["ids"],
                ages=snapshot["ages"],
            )
            for snapshot in self.store.snapshots(self.id)
        )


def read_trial(store: Store, trial_id: int) -> StoredTrial:
    """The stored trial ``trial_id``; StoreError naming the store for an unknown id.

    The configuration is read as a stored one: a trial stored before worlds had
    names is on world v1 (``prefevo.config.stored_trial_config``).
    """
    row = store.trial(trial_id)
    return StoredTrial(
        row=row,
        config=stored_trial_config(row.config_json),
        generations=tuple(_generation_record(r) for r in store.generations(trial_id)),
        # the store writes the result and the status "done" in one transaction
        result=_stored_result(store.result(trial_id)) if row.status == "done" else None,
        store=store,
    )


def _generation_record(stored: dict[str, Any]) -> GenerationRecord:
    values = {name: stored[name] for name in GENERATION_FIELDS}
    values["user_active"] = bool(values["user_active"])  # SQLite keeps a bool as 0 or 1
    return GenerationRecord(**values)


def _stored_result(stored: dict[str, Any]) -> StoredResult:
    return StoredResult(
        summary=stored["summary"],
        genomes=stored["final_genomes"],
        ids=stored["final_ids"],
        ages=stored["final_ages"],
        qualities=stored["final_qualities"],
        d_end=stored["final_d_end"],
        user_model_pickle=stored["user_model"],
    )
