"""Each arm of an experiment in a results store, trial by trial, judged where selection
never looked; and each arm's summary with its test against a baseline arm.

An arm is one cell of one experiment (its variant and user model), named
``experiment/arm`` (``peers-v2-fs/fs``, ``replication-v2/fs-ppl-oracle``). For each
trial (:func:`rows_of`): its final best robot from the 20 held-out starts (mean dEnd and
the starts that end within 1 m of the light; computed where the store lacks them), its
best dEnd from its own start, the generation its user stopped answering, its CPU time,
its simulated runs and the arena's cells it reached. For each arm (:func:`summary`): the
median held-out mean dEnd, the trials that reach the light robustly, and a two-sided
Mann-Whitney test of its held-out mean dEnd against a baseline arm.

Arms of different experiments compare because an experiment's trial seeds depend on the
experiment's seed and the trial's place only: files with the same seed share their
trials' seeds arm by arm. Read by scripts/search_rows.py (docs/measurements/search.md)
and by the peers' table (:mod:`prefevo.analysis.report.peers`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from prefevo.analysis.report.held_out import trial_outcomes
from prefevo.analysis.report.stats import compare
from prefevo.run.robustness import ROBUST_STARTS
from prefevo.store import Store

Arms = dict[str, list[dict[str, Any]]]
"""``experiment/arm`` -> its trials (dicts, by replicate), as :func:`rows_of` gives them."""


def arm_name(row: Any) -> str:
    """A trial's arm within its experiment: ``fs``, or ``VARIANT-USER_MODEL``."""
    return row.variant if row.variant == "fs" else f"{row.variant}-{row.user_model}"


def rows_of(
    store: Store,
    experiments: list[str],
    save: Callable[[list[dict[str, Any]]], None] | None = None,
) -> Arms:
    """``experiment/arm`` -> its finished trials, by replicate, with their outcomes.

    The held-out outcomes the store lacks are computed; ``save`` (a
    :class:`~prefevo.analysis.report.held_out.StoreSaver`) keeps them, where given."""
    rows = [row for name in experiments for row in store.trials(name) if row.status == "done"]
    outcomes = trial_outcomes(store, rows, save=save)
    cpu = {
        int(r["id"]): r["cpu_seconds"]
        for r in store.query("SELECT id, cpu_seconds FROM trials WHERE status = 'done'")
    }
    runs = {  # the simulated runs of the whole trial: its last generation's count
        int(r["trial_id"]): int(r["runs"])
        for r in store.query(
            "SELECT trial_id, MAX(evaluations) AS runs FROM generations GROUP BY trial_id"
        )
    }
    arms: Arms = {}
    for row in sorted(rows, key=lambda r: r.replicate):
        final = outcomes[row.id].final
        arms.setdefault(f"{row.experiment}/{arm_name(row)}", []).append(
            {
                "replicate": row.replicate,
                "seed": row.seed,
                "held_out_mean_d_end": final.mean_d_end,
                "held_out_at_light": int(round(final.share * ROBUST_STARTS)),
                "robust": final.robust,
                "exact_start_d_end": row.best_d_end,
                "user_stopped_at": row.user_stopped_at,
                "cpu_seconds": cpu[row.id],
                "evaluations": runs.get(row.id),
                # the arena's cells reached (None for trials stored before they were kept)
                "coverage": store.result(row.id)["summary"].get("coverage_cells"),
            }
        )
    return arms


def _median(values: list[Any]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.median(known)) if known else None


def _count(cells: list[int] | None) -> int | None:
    return None if cells is None else len(cells)


def _union(cell_lists: list[list[int] | None]) -> int | None:
    """The cells any trial of the arm reached (None unless every trial kept them)."""
    known = [cells for cells in cell_lists if cells is not None]
    if not cell_lists or len(known) < len(cell_lists):
        return None
    return len(set().union(*known))


def _mean(values: list[Any]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def summary(arms: Arms, against: str | None) -> dict[str, dict[str, Any]]:
    """Each arm's numbers (the module docstring) and, where its baseline is among the
    arms, its test against it: ``against``, else the FS arm of its own experiment."""
    out = {}
    for key, trials in arms.items():
        held_out = [t["held_out_mean_d_end"] for t in trials]
        baseline = against or f"{key.split('/')[0]}/fs"  # a probe arm: against = None
        entry: dict[str, Any] = {
            "n": len(trials),
            "held_out_median": float(np.median(held_out)),
            "robust": sum(t["robust"] for t in trials),
            "exact_start_median": _median([t["exact_start_d_end"] for t in trials]),
            "cpu_seconds_median": _median([t["cpu_seconds"] for t in trials]),
            "evaluations_mean": _mean([t.get("evaluations") for t in trials]),
            "coverage_median": _median([_count(t.get("coverage")) for t in trials]),
            "coverage_union": _union([t.get("coverage") for t in trials]),
            "trials": trials,
        }
        if baseline != key and baseline in arms:
            test = compare(
                baseline, [t["held_out_mean_d_end"] for t in arms[baseline]], key, held_out
            )
            entry["against"] = {"arm": baseline, "p": test.p, "cliffs_delta": test.delta}
        out[key] = entry
    return out
