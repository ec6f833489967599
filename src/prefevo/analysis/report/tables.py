"""The report's tables as text: a condition's cells and its tests, row by row.

The same header and rows make the Markdown and the HTML table
(:class:`prefevo.analysis.report.document.Document`), so numbers are formatted once, here: a
value that does not exist (the s.e.m. of one trial, anything of none) reads "n/a".
"""

from __future__ import annotations

import math

from prefevo.analysis.report.condition_tables import ConditionTable
from prefevo.analysis.report.document import Document
from prefevo.analysis.report.stats import delta_magnitude

# --- numbers as text ---------------------------------------------------------------------


def _num(value: float, digits: int = 3) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.{digits}f}"


def _p(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.3g}"


def _mean_sem(mean: float, sem: float, n: int) -> str:
    if n == 0:
        return "n/a"
    if not math.isfinite(sem):
        return f"{_num(mean)} (s.e.m. n/a, n = {n})"
    return f"{_num(mean)} \u00b1 {_num(sem)}"


def _minutes(minutes: float | None) -> str:
    if minutes is None:
        return "-"
    return f"{minutes:.1f}" if minutes < 10 else f"{minutes:.0f}"


def table_rows(
    table: ConditionTable, first_column: str = "variant"
) -> tuple[list[str], list[list[str]]]:
    """The per-variant table of one condition, as header and text rows (``first_column``:
    what its rows are, for a table of other cells: a study's conditions)."""
    threshold = f"{table.reached_below:g}"
    header = [
        first_column,
        "finished trials",
        "held-out dEnd, mean \u00b1 s.e.m.",
        "held-out median",
        "held-out starts at the light (mean share)",
        "reached robustly",
        "exact-start dEnd, mean \u00b1 s.e.m.",
        "exact-start median",
        "exact-start best",
        f"reached from the exact start (dEnd < {threshold})",
        "answers (median)",
        "person-minutes",
        "not finished",
    ]
    rows = []
    for row in table.rows:
        share = (
            f"{row.reached}/{row.final.n} ({100 * row.reached_share:.0f}%)"
            if row.final.n
            else "n/a"
        )
        robust = (
            f"{row.reached_robustly}/{row.final.n}"
            if row.final.n and row.reached_robustly is not None
            else "n/a"
        )
        held = row.held_out
        rows.append(
            [
                row.label,
                str(row.final.n),
                "n/a" if held is None else _mean_sem(held.mean, held.sem, held.n),
                "n/a" if held is None else _num(held.median),
                "n/a" if row.held_out_share is None else f"{100 * row.held_out_share:.0f}%",
                robust,
                _mean_sem(row.final.mean, row.final.sem, row.final.n),
                _num(row.final.median),
                _num(row.final.minimum),
                share,
                "-" if row.answers_median is None else f"{row.answers_median:g}",
                _minutes(row.person_minutes_median),
                str(row.unfinished),
            ]
        )
    return header, rows


def comparison_rows(
    table: ConditionTable, exact_start: bool = False
) -> tuple[list[str], list[list[str]]]:
    """The pairwise Mann-Whitney table of one condition (on its outcome, or with
    ``exact_start`` on the exact start's final dEnd), as header and text rows."""
    header = ["pair", "n", "U", "p (two-sided)", "Cliff's delta", "note"]
    rows = []
    for c in table.exact_comparisons if exact_start else table.comparisons:
        rows.append(
            [
                f"{c.first} vs {c.second}",
                f"{c.n_first} vs {c.n_second}",
                f"{c.u:g}",
                _p(c.p),
                f"{c.delta:+.2f} ({delta_magnitude(c.delta)})",
                c.note,
            ]
        )
    return header, rows


def add_comparisons(doc: Document, table: ConditionTable, exact_start_note: str) -> None:
    """A table's tests: on the held-out outcome where it is known for every trial
    (then those from the exact start too, under ``exact_start_note``), else on the
    exact start's final dEnd. The experiment's report and the study's share it."""
    doc.paragraph(
        "Tests on the held-out outcome (mean dEnd from the held-out starts):"
        if table.outcome == "held-out"
        else "Tests on the exact start's final dEnd (the held-out outcome is not "
        "computed for every trial here):"
    )
    doc.table(*comparison_rows(table))
    if table.outcome == "held-out":
        doc.paragraph(exact_start_note)
        doc.table(*comparison_rows(table, exact_start=True))
