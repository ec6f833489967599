"""An experiment's results, read from a store into Fig. 3's cells and tables.

The measure is the paper's: the best (smallest) distance to the target, dEnd
(eq. 7), in the population at each generation; a trial's *final* distance is that
value at its last generation. Only finished trials (status ``done``) count: the
store may be read while the experiment driver is still writing, and a running
trial's curve is not yet comparable with the others.

FS uses no user model, so it runs once per replicate and its trials belong to
every user-model condition, as in Fig. 3 (a: mlp, b: linear, c: no-compass).

The ``oracle`` user model (the surrogate's own rule instead of a learned model) is
not one of Fig. 3's conditions but the upper bound of all three: its PPL and
FS-PPL trials, labelled "PPL (oracle)" and "FS-PPL (oracle)", are shown beside the
learned ones in every condition, like FS. Only an experiment with no learned
condition at all has an ``oracle`` condition of its own.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from prefevo.analysis.stats import Comparison, Summary, compare, summarize
from prefevo.engine import DECIDING, ENGINE_LABELS, engine_line
from prefevo.run.robustness import ROBUST_DEGREES, ROBUST_SHARE, ROBUST_STARTS
from prefevo.store import StoreError, TrialRow
from prefevo.vocabulary import (
    LEARNED_CONDITIONS,
    ORACLE,
    PAPER_CONDITIONS,
    PERSON_USER,
    VARIANTS,
)

if TYPE_CHECKING:
    from prefevo.store import Store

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


def resolve_experiment(store: Store, name: str | None) -> str:
    """The experiment to read: ``name``, or the store's only one."""
    names = store.experiments()
    if name is not None:
        if name not in names:
            have = ", ".join(names) if names else "none"
            raise StoreError(f"no experiment {name!r} in {str(store.path)!r} (it has: {have})")
        return name
    if not names:
        raise StoreError(f"{str(store.path)!r} holds no experiments yet")
    if len(names) > 1:
        raise StoreError(
            f"{str(store.path)!r} holds several experiments ({', '.join(names)}); "
            "choose one with --experiment"
        )
    return names[0]


def final_distance(row: TrialRow, curve: np.ndarray | None) -> float:
    """A finished trial's final best dEnd (its row, else its curve's last value)."""
    if row.best_d_end is not None:
        return float(row.best_d_end)
    if curve is not None and curve.size:
        return float(curve[-1])
    raise StoreError(f"trial {row.id} is done but has no final distance")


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
    its final best robot ends at the light (:mod:`prefevo.analysis.held_out`); None
    where the held-out outcome was not loaded (``load(..., robust=True)``)."""
    held_out: np.ndarray | None = None
    """(len(done),) each done trial's outcome: its final best robot's mean dEnd from
    the held-out starts (NaN where not computed); None where not loaded."""
    held_out_curves: list[list[Any]] = field(default_factory=list)
    """Per done trial, its held-out curve (:class:`prefevo.analysis.held_out.HeldOut`
    per ``every`` generations), where loaded with ``every``."""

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
        """ "FS", "PPL", "FS-PPL", or "PPL (oracle)", "FS-PPL (oracle)"."""
        label = VARIANT_LABELS.get(self.variant, self.variant)
        return f"{label} ({ORACLE})" if self.oracle else label

    @property
    def key(self) -> str:
        """The cell's name in JSON: the variant, or "ppl-oracle", "fs-ppl-oracle"."""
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
    (:func:`mixed_engines_line`), else None."""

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


def load(
    store: Store,
    experiment: str | None = None,
    *,
    require_done: bool = True,
    robust: bool = False,
    on_robust_progress: Any = None,
    compute: bool = True,
    recompute: bool = False,
    every: int | None = None,
    save: Any = None,
) -> ExperimentData:
    """Read an experiment's trials and the curves of its finished ones.

    ``robust``: also each finished trial's held-out outcome and robust count
    (:func:`prefevo.analysis.held_out.trial_outcomes`: what the store holds, the rest
    computed unless ``compute`` is false, all of it anew with ``recompute``; the
    held-out curve every ``every`` generations; ``save`` keeps what was computed;
    ``on_robust_progress(done, total)``). Computing loads MuJoCo and takes about a
    second per 20 robots on two cores.

    Raises StoreError if the experiment is absent or, with ``require_done``, has no
    finished trial yet (the message says how many are running or pending).
    """
    name = resolve_experiment(store, experiment)
    rows = store.trials(name)
    curves = store.curves(name)
    variants = _order({row.variant for row in rows}, VARIANT_ORDER)
    present = {row.user_model for row in rows if row.variant != "fs"}
    present.discard(None)
    user_models = _order(present, CONDITION_ORDER)
    learned = [m for m in user_models if m != ORACLE]
    conditions: list[str | None] = list(learned or user_models) or [None]
    data = ExperimentData(name, rows, curves, conditions, variants)
    data.engines = engine_counts(store, rows)
    data.mixed_engines = mixed_engines_line(store, rows)
    answers = store.answer_counts(name)
    timed = store.person_answer_seconds()
    if len(timed) >= MIN_TIMED_ANSWERS:
        data.seconds_per_answer, data.timed_answers = float(np.median(timed)), len(timed)
    for row in rows:
        key = (row.variant, None if row.variant == "fs" else row.user_model)
        cell = data.cells.get(key)
        if cell is None:
            cell = data.cells[key] = Cell(row.variant, key[1], [], [], [], np.zeros(0))
        cell.rows.append(row)
        if row.status == "done":
            curve = curves.get(row.id)
            cell.done.append(row)
            cell.curves.append(curve if curve is not None else np.zeros(0))
    for cell in data.cells.values():
        cell.finals = np.array(
            [final_distance(r, c) for r, c in zip(cell.done, cell.curves, strict=True)]
        )
        cell.answers = np.array([answers.get(r.id, 0) for r in cell.done], dtype=np.int64)
    if robust:
        from prefevo.analysis.held_out import trial_outcomes

        outcomes = trial_outcomes(
            store,
            rows,
            compute=compute,
            recompute=recompute,
            every=every,
            save=save,
            on_progress=on_robust_progress,
        )
        data.held_out_engines = engines_of_outcomes(outcomes)
        for cell in data.cells.values():
            known = [outcomes.get(r.id) for r in cell.done]
            cell.robust = np.array(
                [math.nan if o is None else o.final.share for o in known], dtype=np.float64
            )
            cell.held_out = np.array(
                [math.nan if o is None else o.final.mean_d_end for o in known], dtype=np.float64
            )
            cell.held_out_curves = [[] if o is None else o.curve for o in known]
    if require_done and data.finished == 0:
        counts = data.counts()
        raise StoreError(
            f"experiment {name!r} has no finished trials yet ({counts['running']} running, "
            f"{counts['pending']} pending, {counts['failed']} failed)"
        )
    return data


def engines_of_outcomes(outcomes: dict[int, Any]) -> list[dict[str, str | None]]:
    """The distinct engines held-out outcomes were computed under, in first-seen order."""
    seen: list[dict[str, str | None]] = []
    for outcome in outcomes.values():
        if outcome.final.engine not in seen:
            seen.append(outcome.final.engine)
    return seen


def engine_counts(store: Store, rows: Sequence[TrialRow]) -> dict[str, int]:
    """Trials per engine that made them (those never started are left out); a trial
    resumed under another engine by request counts under its first engine and under
    ``changed: ...``."""
    counts: dict[str, int] = {}
    for row in rows:
        if row.status == "pending" and row.generations_done == 0:
            continue
        line = engine_line(store.engine_of(row.id))
        counts[line] = counts.get(line, 0) + 1
        for change in store.engine_changes_of(row.id):
            key = "changed: " + "; ".join(change["changes"])
            counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items()))


def mixed_engines_line(store: Store, rows: Sequence[TrialRow]) -> str | None:
    """Where the trials that ran were made under more than one engine, the one line
    that says so: how many engines, the entries they differ in, and the trials under
    each value (``50 under numpy SIMD X86_V3, 50 under numpy SIMD X86_V4``); None
    where one engine made them all. Each trial counts under the engine that made its
    first generations."""
    engines: dict[str, dict[str, str | None]] = {}
    counts: dict[str, int] = {}
    for row in rows:
        if row.status == "pending" and row.generations_done == 0:
            continue
        recorded = store.engine_of(row.id)
        deciding = {key: recorded.get(key) for key in DECIDING}
        key = json.dumps(deciding, sort_keys=True)
        engines[key] = deciding
        counts[key] = counts.get(key, 0) + 1
    if len(engines) < 2:
        return None
    differ = [k for k in DECIDING if len({str(e.get(k)) for e in engines.values()}) > 1]

    def label(engine: dict[str, str | None]) -> str:
        return ", ".join(f"{ENGINE_LABELS[k]} {engine.get(k) or 'not recorded'}" for k in differ)

    per_engine = "; ".join(
        f"{counts[key]} under {label(engine)}"
        for key, engine in sorted(engines.items(), key=lambda item: label(item[1]))
    )
    return (
        f"These trials ran on {len(engines)} engines, which differ in "
        f"{', '.join(ENGINE_LABELS[k] for k in differ)}: {per_engine} (bits repeat only "
        "within one engine; findings across them hold only statistically)."
    )


def engines_sentence(engines: dict[str, int]) -> str:
    """The report's sentence on what made the results."""
    if not engines:
        return "No trial has run yet."
    made = [(line, n) for line, n in engines.items() if not line.startswith("changed: ")]
    changed = [(line, n) for line, n in engines.items() if line.startswith("changed: ")]
    if len(made) == 1:
        text = f"Every trial that ran was made under {made[0][0]}."
    else:
        text = (
            "The trials were made under several engines: "
            + "; ".join(f"{n} under {line}" for line, n in made)
            + "."
        )
    if changed:
        text += (
            " Resumed under another engine by request (--allow-engine-change): "
            + "; ".join(f"{n} trials ({line.removeprefix('changed: ')})" for line, n in changed)
            + "."
        )
    return text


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
    rows = []
    for cell in data.cells_of(condition):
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
                *_person_budget(cell, data.seconds_per_answer),
                held_out=None if cell.held_out is None else summarize(known),
                held_out_share=None
                if cell.robust is None or not known.size
                else float(np.nanmean(cell.robust)),
            )
        )
    pairs = comparison_pairs(data, condition)
    exact = _tests(pairs, lambda cell: cell.finals)
    complete = all(
        cell.held_out is not None and cell.held_out_known.size == len(cell.done)
        for cell in data.cells_of(condition)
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


# --- the numbers as JSON -----------------------------------------------------------------


def _finite(value: float) -> float | None:
    """A number for JSON: NaN (no value, e.g. the s.e.m. of one trial) becomes null."""
    return float(value) if math.isfinite(value) else None


def _test_numbers(comparisons: list[Comparison]) -> list[dict[str, Any]]:
    return [
        {
            "a": c.first_key,
            "b": c.second_key,
            "p": _finite(c.p),
            "delta": _finite(c.mean_difference),
            "cliffs_delta": _finite(c.delta),
        }
        for c in comparisons
    ]


def report_numbers(
    data: ExperimentData, reached_below: float = DEFAULT_REACHED_BELOW
) -> dict[str, Any]:
    """The numbers of the report's tables, ready for json.dumps (``prefevo report --json``).

    ``{"experiment", "reached_below", "engines", "conditions": [{"condition", "variants",
    "tests"}]}``: ``engines`` lists ``{"engine", "trials"}``, the engines that made the
    trials (:func:`engine_counts`); ``mixed_engines`` is the line that says they were
    more than one (:func:`mixed_engines_line`), or null.
    per condition of the report (null for an FS-only experiment), ``variants`` maps
    each cell key ("fs", "ppl", "fs-ppl" and, where the oracle ran, "ppl-oracle",
    "fs-ppl-oracle") to ``{"n", "mean", "sem", "reached", "reached_robustly", "answers_median",
    "person_minutes_median"}``: finished trials, mean
    and standard error of their final best dEnd, and the share of them whose final
    best dEnd is below ``reached_below``, ``reached_robustly`` the share that reached
    it robustly (null where not computed), ``answers_median`` the median answers per
    trial and ``person_minutes_median`` them as a person's minutes at
    ``seconds_per_answer`` (a person's own median over ``timed_answers`` web
    answers, or the default 3 s where ``timed_answers`` is 0; both null for FS).
    ``tests`` are the table's two-sided
    Mann-Whitney tests ``{"a", "b", "p", "delta", "cliffs_delta"}``: cell keys,
    the p-value, mean(a) - mean(b) and Cliff's delta of a against b. A value that
    does not exist (the s.e.m. of one trial, anything of none) is null.
    """
    conditions = []
    for condition in data.conditions:
        table = condition_table(data, condition, reached_below)
        variants = {
            row.key: {
                "n": row.final.n,
                "mean": _finite(row.final.mean),
                "sem": _finite(row.final.sem),
                "reached": _finite(row.reached_share),
                "reached_robustly": None
                if row.reached_robustly is None or not row.final.n
                else row.reached_robustly / row.final.n,
                "answers_median": row.answers_median,
                "person_minutes_median": row.person_minutes_median,
                "held_out_mean": None if row.held_out is None else _finite(row.held_out.mean),
                "held_out_median": None if row.held_out is None else _finite(row.held_out.median),
                "held_out_sem": None if row.held_out is None else _finite(row.held_out.sem),
                "held_out_share": row.held_out_share,
            }
            for row in table.rows
        }
        conditions.append(
            {
                "condition": condition,
                "variants": variants,
                "outcome": table.outcome,
                "tests": _test_numbers(table.comparisons),
                "tests_exact_start": _test_numbers(table.exact_comparisons),
            }
        )
    engines = [{"engine": line, "trials": n} for line, n in data.engines.items()]
    return {
        "experiment": data.name,
        "reached_below": reached_below,
        "seconds_per_answer": data.seconds_per_answer,
        "timed_answers": data.timed_answers,
        "engines": engines,
        "mixed_engines": data.mixed_engines,
        "held_out": None
        if not data.held_out_engines
        else {
            "starts": ROBUST_STARTS,
            "degrees": ROBUST_DEGREES,
            "computed_under": [engine_line(e) for e in data.held_out_engines],
        },
        "conditions": conditions,
    }
