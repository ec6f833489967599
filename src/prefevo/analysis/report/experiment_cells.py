"""An experiment's trials grouped into Fig. 3's cells, and the orders they are shown in.

A cell is one variant's trials in one user-model condition; an experiment's data is
its cells with the conditions it has a figure and a table for. The names and orders
here are shared by the figures, the tables, the report and the JSON, so that each
shows the same cells in the same order; :mod:`prefevo.analysis.report.experiment_data`
fills them from a store.

FS uses no user model, so it runs once per replicate and its trials belong to
every user-model condition, as in Fig. 3 (a: mlp, b: linear, c: no-compass).

The ``oracle`` user model (the surrogate's own rule instead of a learned model) is
not one of Fig. 3's conditions but the upper bound of all three: its PPL and
FS-PPL trials, labelled "PPL (oracle)" and "FS-PPL (oracle)", are shown beside the
learned ones in every condition, like FS. Only an experiment with no learned
condition at all has an ``oracle`` condition of its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prefevo.store import TrialRow
from prefevo.vocabulary import (
    LEARNED_CONDITIONS,
    ORACLE,
    PAPER_CONDITIONS,
    PERSON_USER,
    VARIANTS,
)

# The orders come from prefevo.vocabulary, the light module behind prefevo.variants
# and prefevo.users.model (importing those two loads scikit-learn and MuJoCo, which
# reading a database does not need; test_stats checks both).

#: The variants in the order of the paper (section 2).
VARIANT_ORDER: tuple[str, ...] = VARIANTS
VARIANT_LABELS = {"fs": "FS", "ppl": "PPL", "fs-ppl": "FS-PPL"}
#: The learned user models of Fig. 3a, 3b and 3c.
PAPER_CONDITION_ORDER: tuple[str, ...] = PAPER_CONDITIONS
#: Every user-model condition, the oracle last, in this order in figures, tables and JSON.
CONDITION_ORDER: tuple[str, ...] = (*LEARNED_CONDITIONS, ORACLE)
CONDITION_TITLES: dict[str | None, str] = {
    "mlp": "user model with one hidden layer of three neurons (Fig. 3a)",
    "linear": "user model with no hidden layer (Fig. 3b)",
    "gp": "Gaussian process user model (ARD RBF kernel and noise), beyond the paper",
    "ensemble": "ensemble of five 6-16-1 user models (mean and spread), beyond the paper",
    "no-compass": "user model with a hidden layer, denied the compass input (Fig. 3c)",
    ORACLE: "oracle user model, the surrogate's own rule (the upper bound of learning)",
    PERSON_USER: "a person's preferences instead of the surrogate's (prefevo serve)",
    None: "fitness-based search only",
}
#: "Reached the target": final best dEnd below this, about one body length.
DEFAULT_REACHED_BELOW = 1.0
#: What an answer costs a person, seconds, where the store has no person's own times:
#: the web page's order of magnitude (a pair of 20 s replays watched at speed, then a
#: click; docs/web.md).
DEFAULT_SECONDS_PER_ANSWER = 3.0
#: A person's own times replace the default once they have given this many answers.
MIN_TIMED_ANSWERS = 20
STATUSES = ("pending", "running", "done", "failed")


# --- an experiment's data ----------------------------------------------------------------


@dataclass
class Cell:
    """The trials of one variant in one condition (FS: the same trials in every one)."""

    variant: str
    condition: str | None
    rows: list[TrialRow]
    """All of the cell's trials, whatever their status."""
    curves: list[np.ndarray]
    """Per-generation best dEnd of the done trials, in the order of ``done``."""
    done: list[TrialRow]
    finals: np.ndarray
    """(len(done),) final best dEnd of each done trial."""
    answers: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(len(done),) the answers (preferences) each done trial asked of its user."""
    robust: np.ndarray | None = None
    """(len(done),) for each done trial, the share of the held-out starts from which
    its final best robot ends at the light (:mod:`prefevo.analysis.report.held_out`); None
    where the held-out outcome was not loaded (``load(..., robust=True)``)."""
    held_out: np.ndarray | None = None
    """(len(done),) each done trial's outcome: its final best robot's mean dEnd from
    the held-out starts (NaN where not computed); None where not loaded."""
    held_out_curves: list[list[Any]] = field(default_factory=list)
    """Per done trial, its held-out curve (:class:`prefevo.analysis.report.held_out.HeldOut`
    per ``every`` generations), where loaded with ``every``."""
    name: str | None = None
    """A name of its own, in place of the variant's as its label and key: a study's
    condition (:mod:`prefevo.analysis.study.data`), whose cells are not Fig. 3's."""

    @property
    def held_out_known(self) -> np.ndarray:
        """The finite held-out outcomes (the trials whose outcome is computed)."""
        if self.held_out is None:
            return np.zeros(0)
        return self.held_out[np.isfinite(self.held_out)]

    @property
    def oracle(self) -> bool:
        """Whether the cell's trials use the oracle user model."""
        return self.condition == ORACLE

    @property
    def label(self) -> str:
        """ "FS", "PPL", "FS-PPL", or "PPL (oracle)", "FS-PPL (oracle)"; or its ``name``."""
        if self.name is not None:
            return self.name
        label = VARIANT_LABELS.get(self.variant, self.variant)
        return f"{label} ({ORACLE})" if self.oracle else label

    @property
    def key(self) -> str:
        """The cell's name in JSON: the variant, or "ppl-oracle", "fs-ppl-oracle"; or its
        ``name``."""
        if self.name is not None:
            return self.name
        return f"{self.variant}-{ORACLE}" if self.oracle else self.variant

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(STATUSES, 0)
        for row in self.rows:
            out[row.status] = out.get(row.status, 0) + 1
        return out


@dataclass
class ExperimentData:
    """What the figures and the report need, read once from a store."""

    name: str
    rows: list[TrialRow]
    curves: dict[int, np.ndarray]
    conditions: list[str | None]
    """User-model conditions with a figure and a table of their own, in Fig. 3's
    order: the learned ones present (the oracle's trials are shown in each of
    them), else ["oracle"] if only the oracle ran, else [None] for an FS-only run."""
    variants: list[str]
    cells: dict[tuple[str, str | None], Cell] = field(default_factory=dict)
    seconds_per_answer: float = DEFAULT_SECONDS_PER_ANSWER
    """What an answer costs a person, in seconds: the median of the store's own web
    answers where a person has given at least :data:`MIN_TIMED_ANSWERS`, else
    :data:`DEFAULT_SECONDS_PER_ANSWER`."""
    timed_answers: int = 0
    """The person's timed answers that median is of (0: the default was used)."""
    engines: dict[str, int] = field(default_factory=dict)
    """The engines that made the trials that ran (:func:`prefevo.engine.engine_line`),
    with how many trials each made; trials resumed under another engine by request
    count under "changed"."""
    held_out_engines: list[dict[str, str | None]] = field(default_factory=list)
    """The engines the held-out outcomes were computed under (empty: not loaded)."""
    mixed_engines: str | None = None
    """One line where the trials were made under more than one engine
    (:func:`prefevo.analysis.report.trial_engines.mixed_engines_line`), else None."""

    def cell(self, variant: str, condition: str | None) -> Cell:
        """The variant's trials in a condition (FS ignores the condition)."""
        return self.cells[(variant, None if variant == "fs" else condition)]

    @property
    def user_models(self) -> list[str]:
        """Every user model of a PPL or FS-PPL trial, the oracle included, in order."""
        return _order({m for _, m in self.cells if m is not None}, CONDITION_ORDER)

    @property
    def has_oracle(self) -> bool:
        """Whether any trial uses the oracle user model."""
        return any(cell.oracle for cell in self.cells.values())

    def cells_of(self, condition: str | None) -> list[Cell]:
        """The cells shown in one condition's figure and table, in the paper's order.

        In a learned condition each preference variant is followed by its oracle
        cell, where there is one: FS, PPL, PPL (oracle), FS-PPL, FS-PPL (oracle).
        """
        out = []
        for variant in self.variants:
            if variant == "fs":
                keys: list[tuple[str, str | None]] = [(variant, None)]
            elif condition is None:
                continue
            elif condition == ORACLE:
                keys = [(variant, ORACLE)]
            else:
                keys = [(variant, condition), (variant, ORACLE)]
            out += [self.cells[key] for key in keys if key in self.cells]
        return out

    def all_cells(self) -> list[Cell]:
        """Every cell once, by variant and then user model (FS first, the oracle last)."""
        out = []
        models = self.user_models
        for variant in self.variants:
            for model in [None] if variant == "fs" else models:
                cell = self.cells.get((variant, model))
                if cell is not None:
                    out.append(cell)
        return out

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(STATUSES, 0)
        for row in self.rows:
            out[row.status] = out.get(row.status, 0) + 1
        return out

    @property
    def finished(self) -> int:
        return sum(1 for row in self.rows if row.status == "done")


def held_out_view(data: ExperimentData, condition: str | None) -> str | None:
    """What the held-out panel beside a condition's Fig. 3 can show: ``"curve"`` where
    a held-out curve was loaded (``load(..., every=N)`` on a full store), ``"finals"``
    where only the trials' final outcomes were, None where none was."""
    cells = [cell for cell in data.cells_of(condition) if cell.held_out_known.size]
    if not cells:
        return None
    curves = any(len(curve) > 1 for cell in cells for curve in cell.held_out_curves)
    return "curve" if curves else "finals"


def _order(values: set[Any], order: Sequence[Any]) -> list[Any]:
    known = [v for v in order if v in values]
    return known + sorted(v for v in values if v not in order)
