"""The generation record: what each generation of a trial ends with.

Defined once, here, in a module that imports nothing heavy: the trial writes it
(:mod:`prefevo.run.trial`), the results store derives its ``generations`` table and
the order of its columns from it (:mod:`prefevo.store`), and the exports and
reports read those columns by the same names.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any


@dataclass
class GenerationRecord:
    """What a generation ended with (one row of the results store)."""

    generation: int
    best_d_end: float
    """Smallest dEnd (eq. 7) in the population: the paper's Fig. 3 measure."""
    best_d_edge: float
    """Smallest dEdge (eq. 6) in the population: how near the barrier's edge at T/2."""
    highest_y: float
    """Highest y any member reached (above task.cleared_y: past the barrier)."""
    best_fitness: float
    best_model_score: float | None
    """Highest predicted user-model score in the population (None for FS)."""
    best_quality: float
    preferences: int
    """Preferences given so far."""
    user_active: bool
    evaluations: int
    """Simulations run so far."""
    best_d_end_genome_id: int

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


GENERATION_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(GenerationRecord))
"""The record's fields in order: the columns of the store's ``generations`` table."""

# SQLite column types of the record's annotations (strings: postponed annotations)
_SQL_TYPES = {
    "int": "INTEGER NOT NULL",
    "bool": "INTEGER NOT NULL",
    "float": "REAL NOT NULL",
    "float | None": "REAL",
}


def generation_columns_sql() -> str:
    """The record's fields as the column definitions of a ``CREATE TABLE``."""
    return ",\n    ".join(f"{f.name} {_SQL_TYPES[str(f.type)]}" for f in fields(GenerationRecord))
