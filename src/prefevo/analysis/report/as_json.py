"""The numbers of the report's tables as a JSON-ready dict (``prefevo report --json``).

Scripts and notebooks read these instead of the report's text: the same cells and
tests as the tables (:mod:`prefevo.analysis.report.condition_tables`), with null where a
value does not exist, so that the output is strict JSON.
"""

from __future__ import annotations

import math
from typing import Any

from prefevo.analysis.report.condition_tables import VariantRow, condition_table
from prefevo.analysis.report.experiment_cells import DEFAULT_REACHED_BELOW, ExperimentData
from prefevo.analysis.report.stats import Comparison
from prefevo.engine import engine_line
from prefevo.run.robustness import ROBUST_DEGREES, ROBUST_STARTS

# --- the numbers as JSON -----------------------------------------------------------------


def _finite(value: float) -> float | None:
    """A number for JSON: NaN (no value, e.g. the s.e.m. of one trial) becomes null."""
    return float(value) if math.isfinite(value) else None


def test_numbers(comparisons: list[Comparison]) -> list[dict[str, Any]]:
    """A table's tests: ``{"a", "b", "p", "delta", "cliffs_delta"}`` each."""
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


def row_numbers(row: VariantRow) -> dict[str, Any]:
    """One row of a table: ``{"n", "mean", "sem", "reached", ...}`` (:func:`report_numbers`)."""
    return {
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


def experiment_numbers(data: ExperimentData) -> dict[str, Any]:
    """What every report's JSON says of its data, beside its tables: the engines, a
    person's seconds per answer, how the held-out outcome was taken."""
    return {
        "seconds_per_answer": data.seconds_per_answer,
        "timed_answers": data.timed_answers,
        "engines": [{"engine": line, "trials": n} for line, n in data.engines.items()],
        "mixed_engines": data.mixed_engines,
        "held_out": None
        if not data.held_out_engines
        else {
            "starts": ROBUST_STARTS,
            "degrees": ROBUST_DEGREES,
            "computed_under": [engine_line(e) for e in data.held_out_engines],
        },
    }


def report_numbers(
    data: ExperimentData, reached_below: float = DEFAULT_REACHED_BELOW
) -> dict[str, Any]:
    """The numbers of the report's tables, ready for json.dumps (``prefevo report --json``).

    ``{"experiment", "reached_below", "engines", "conditions": [{"condition", "variants",
    "tests"}]}``: ``engines`` lists ``{"engine", "trials"}``, the engines that made the
    trials (:func:`prefevo.analysis.report.trial_engines.engine_counts`); ``mixed_engines`` is
    the line that says they were more than one
    (:func:`prefevo.analysis.report.trial_engines.mixed_engines_line`), or null.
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
        variants = {row.key: row_numbers(row) for row in table.rows}
        conditions.append(
            {
                "condition": condition,
                "variants": variants,
                "outcome": table.outcome,
                "tests": test_numbers(table.comparisons),
                "tests_exact_start": test_numbers(table.exact_comparisons),
            }
        )
    return {
        "experiment": data.name,
        "reached_below": reached_below,
        **experiment_numbers(data),
        "conditions": conditions,
    }
