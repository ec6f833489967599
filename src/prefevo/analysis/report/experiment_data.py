"""An experiment's results, read from a store into Fig. 3's cells.

The measure is the paper's: the best (smallest) distance to the target, dEnd
(eq. 7), in the population at each generation; a trial's *final* distance is that
value at its last generation. Only finished trials (status ``done``) count: the
store may be read while the experiment driver is still writing, and a running
trial's curve is not yet comparable with the others.

The cells and their orders are :mod:`prefevo.analysis.report.experiment_cells`, the engines
that made the trials :mod:`prefevo.analysis.report.trial_engines`, a condition's table
:mod:`prefevo.analysis.report.condition_tables` and its numbers as JSON
:mod:`prefevo.analysis.report.as_json`. The names the tests reach through this module
(``condition_table``, ``report_numbers``, the orders and titles) are imported here
too, so that ``experiment_data.load`` and what is done with its data sit side by side.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from prefevo.analysis.report.as_json import report_numbers as report_numbers
from prefevo.analysis.report.condition_tables import condition_table as condition_table
from prefevo.analysis.report.experiment_cells import (
    CONDITION_ORDER,
    MIN_TIMED_ANSWERS,
    VARIANT_ORDER,
    Cell,
    ExperimentData,
    _order,
)
from prefevo.analysis.report.experiment_cells import CONDITION_TITLES as CONDITION_TITLES
from prefevo.analysis.report.experiment_cells import DEFAULT_REACHED_BELOW as DEFAULT_REACHED_BELOW
from prefevo.analysis.report.experiment_cells import PAPER_CONDITION_ORDER as PAPER_CONDITION_ORDER
from prefevo.analysis.report.trial_engines import (
    engine_counts,
    engines_of_outcomes,
    mixed_engines_line,
)
from prefevo.store import StoreError, TrialRow
from prefevo.vocabulary import ORACLE

if TYPE_CHECKING:
    from prefevo.store import Store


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
    (:func:`prefevo.analysis.report.held_out.trial_outcomes`: what the store holds, the rest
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
        from prefevo.analysis.report.held_out import trial_outcomes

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
