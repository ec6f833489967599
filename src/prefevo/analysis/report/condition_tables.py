"""The report's table of one user-model condition: its cells' outcomes and their tests.

Per cell of the condition, the final best dEnd from the exact start (what selection
saw), the held-out outcome where it was loaded, how many trials reached the target,
and a person's budget; then two-sided Mann-Whitney tests between the pairs of cells
the condition compares. The tests are on the held-out outcome only where it is known
for every finished trial, so that no pair is tested on a part of its trials. The
report renders these tables as text (:mod:`prefevo.analysis.report.tables`) and
``prefevo report --json`` as numbers (:mod:`prefevo.analysis.report.as_json`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prefevo.analysis.report.experiment_cells import DEFAULT_REACHED_BELOW, Cell, ExperimentData
from prefevo.analysis.report.stats import Comparison, Summary, compare, summarize
from prefevo.run.robustness import ROBUST_SHARE
from prefevo.vocabulary import ORACLE

# --- the report's table ----------------------------------------------------------------


@dataclass(frozen=True)
class VariantRow:
    """One line of a condition's table."""

    variant: str
    label: str
    final: Summary
    reached: int
    """Done trials whose final best dEnd is below the threshold."""
    reached_robustly: int | None
    """Done trials whose final best robot reaches the light robustly (from 80% of 20
    starts at 0.5 degrees, :mod:`prefevo.run.robustness`); None where not computed."""
    unfinished: int
    """Trials of the cell not (yet) done: pending, running or failed."""
    key: str = ""
    answers_median: float | None = None
    """The median answers per done trial (None for FS, which asks none)."""
    person_minutes_median: float | None = None
    """Those answers as a person's minutes, at the data's seconds per answer."""
    held_out: Summary | None = None
    """The done trials' held-out outcomes (mean dEnd from the held-out starts), where
    computed; None where not loaded."""
    held_out_share: float | None = None
    """The mean, over the done trials, of the share of held-out starts that end at the
    light."""

    @property
    def reached_share(self) -> float:
        return self.reached / self.final.n if self.final.n else math.nan


@dataclass(frozen=True)
class ConditionTable:
    condition: str | None
    rows: list[VariantRow]
    comparisons: list[Comparison]
    """The tests on the trials' outcome: held-out where it is known for every done
    trial of both cells (``outcome``), else from the exact start."""
    reached_below: float
    exact_comparisons: list[Comparison] = field(default_factory=list)
    """The same tests on the final best dEnd from the exact start (what selection saw)."""
    outcome: str = "exact start"
    """What ``comparisons`` test: "held-out" or "exact start"."""


def comparison_pairs(data: ExperimentData, condition: str | None) -> list[tuple[Cell, Cell]]:
    """The pairs of cells a condition's table tests, first against second.

    Every pair of the condition's own cells (FS, PPL, FS-PPL: for an oracle-only
    experiment, its oracle cells); then, where the oracle ran beside a learned
    condition, FS-PPL vs FS-PPL (oracle), the learning gap, and FS-PPL (oracle) vs
    FS, whether the world holds the paper's premise that preferences help FS.
    """
    cells = data.cells_of(condition)
    own = [c for c in cells if not c.oracle or condition == ORACLE]
    pairs = [(first, second) for i, first in enumerate(own) for second in own[i + 1 :]]
    if condition not in (None, ORACLE):
        by_key = {c.key: c for c in cells}
        for first, second in (("fs-ppl", "fs-ppl-oracle"), ("fs-ppl-oracle", "fs")):
            if first in by_key and second in by_key:
                pairs.append((by_key[first], by_key[second]))
    return pairs


def _person_budget(cell: Cell, seconds_per_answer: float) -> tuple[float | None, float | None]:
    """The median answers of the cell's done trials, and them as a person's minutes."""
    if cell.variant == "fs" or not cell.answers.size:
        return None, None
    median = float(np.median(cell.answers))
    return median, median * seconds_per_answer / 60


def condition_table(
    data: ExperimentData, condition: str | None, reached_below: float = DEFAULT_REACHED_BELOW
) -> ConditionTable:
    """Final distances per variant and Mann-Whitney tests (comparison_pairs), for one condition."""
    return cells_table(
        data.cells_of(condition),
        comparison_pairs(data, condition),
        data.seconds_per_answer,
        reached_below,
        condition,
    )


def cells_table(
    cells: list[Cell],
    pairs: list[tuple[Cell, Cell]],
    seconds_per_answer: float,
    reached_below: float = DEFAULT_REACHED_BELOW,
    condition: str | None = None,
) -> ConditionTable:
    """The table of any cells: a row each, and the tests of ``pairs`` (a condition's
    cells, :func:`condition_table`; a study's conditions, each a cell of its own)."""
    rows = []
    for cell in cells:
        known = cell.held_out_known
        rows.append(
            VariantRow(
                cell.variant,
                cell.label,
                summarize(cell.finals),
                int(np.sum(cell.finals < reached_below)),
                None if cell.robust is None else int(np.sum(cell.robust >= ROBUST_SHARE)),
                len(cell.rows) - len(cell.done),
                cell.key,
                *_person_budget(cell, seconds_per_answer),
                held_out=None if cell.held_out is None else summarize(known),
                held_out_share=None
                if cell.robust is None or not known.size
                else float(np.nanmean(cell.robust)),
            )
        )
    exact = _tests(pairs, lambda cell: cell.finals)
    complete = all(
        cell.held_out is not None and cell.held_out_known.size == len(cell.done) for cell in cells
    )
    if complete:
        return ConditionTable(
            condition,
            rows,
            _tests(pairs, lambda cell: cell.held_out_known),
            reached_below,
            exact,
            "held-out",
        )
    return ConditionTable(condition, rows, exact, reached_below, exact, "exact start")


def _tests(pairs: list[tuple[Cell, Cell]], values: Any) -> list[Comparison]:
    """Two-sided Mann-Whitney tests of ``values(cell)`` for each pair with trials on both sides."""
    out = []
    for first, second in pairs:
        a, b = values(first), values(second)
        if a.size and b.size:
            out.append(
                compare(first.label, a, second.label, b, first_key=first.key, second_key=second.key)
            )
    return out
