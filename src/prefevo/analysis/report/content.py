"""The report's content as one document, from which both its Markdown and HTML are written.

What the report says, section by section (see :mod:`prefevo.analysis.report.write`): the
results per user-model condition with their figures and tables, the pictures of robot
paths, the trials by status with the failed ones' errors, the engines, versions and
machines, and the configuration. It reads the store only for what the loaded data
does not hold (trial environments, the configuration) and writes no file.
"""

from __future__ import annotations

import datetime
import json
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from prefevo import __version__
from prefevo.analysis.report.condition_tables import condition_table
from prefevo.analysis.report.document import Document
from prefevo.analysis.report.experiment_cells import (
    CONDITION_TITLES,
    STATUSES,
    ExperimentData,
    held_out_view,
)
from prefevo.analysis.report.pictures import Picture
from prefevo.analysis.report.plots import FigureFiles
from prefevo.analysis.report.tables import add_comparisons, table_rows
from prefevo.analysis.report.trial_engines import engines_sentence
from prefevo.engine import engine_line
from prefevo.store import TrialRow

if TYPE_CHECKING:
    from prefevo.store import Store

MAX_FAILED_LISTED = 50
MAX_ERROR_CHARS = 2000


def _relative(path: Path, base: Path) -> str:
    return path.resolve().relative_to(base.resolve()).as_posix()


def _condition_name(condition: str | None) -> str:
    return "FS only" if condition is None else condition


def _environments(store: Store, rows: Sequence[TrialRow]) -> list[list[str]]:
    groups: dict[tuple[str, ...], int] = {}
    for row in rows:
        if row.status == "pending":
            continue
        env = store.environment_of(row.id)
        key = tuple(
            str(env.get(k) or "unknown")
            for k in ("prefevo_version", "numpy_version", "mujoco_version", "machine")
        )
        groups[key] = groups.get(key, 0) + 1
    return [[*key, str(count)] for key, count in sorted(groups.items())]


def _reporter_versions() -> str:
    parts = [f"prefevo {__version__}", f"python {platform.python_version()}"]
    parts.append(f"numpy {np.__version__}")
    for name in ("scipy", "matplotlib"):
        try:
            module = __import__(name)
            parts.append(f"{name} {module.__version__}")
        except ImportError:
            pass
    return ", ".join(parts)


def build_document(
    store: Store,
    data: ExperimentData,
    out_dir: Path,
    figures: list[FigureFiles],
    pictures: list[Picture],
    pictures_unavailable: str | None,
    reached_below: float,
    pick: str,
    compare_variants: bool = True,
) -> Document:
    """The report's content; see the module docstring. ``out_dir`` is the folder of the
    page (its figures' paths are relative to it). With ``compare_variants`` False the
    tables keep their counts and leave out the Mann-Whitney tests, and say why: for a
    run too small to compare variants (the demo's live run)."""
    counts = data.counts()
    doc = Document(f"prefevo experiment report: {data.name}")
    if data.mixed_engines:
        doc.paragraph(f"**{data.mixed_engines}**")
    now = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    doc.paragraph(
        f"Results database {store.path} (read-only), experiment {data.name}. "
        f"Written {now} with {_reporter_versions()}. "
        f"{counts['done']} of {len(data.rows)} trials have finished; figures and tables "
        "show finished trials only. " + engines_sentence(data.engines)
    )
    if counts["pending"] or counts["running"]:
        doc.paragraph(
            f"The experiment is not complete ({counts['running']} running, "
            f"{counts['pending']} pending): the numbers below will change."
        )

    doc.heading(1, "Results per user-model condition")
    doc.paragraph(
        "A trial's outcome is measured where selection never looked: its final best "
        "robot (the final population's least dEnd, eq. 7, from the exact start) run from "
        "20 held-out starts, its hips turned uniformly by up to 0.5 degrees (the same 20 "
        "for every trial, drawn from a seed no search uses). The held-out dEnd is its "
        'mean dEnd over them; "reached robustly" means it ends within 1 m of the light '
        "from at least 80% of them. A robot that reaches the light from the exact start "
        "only has found a lucky bit pattern, not a way to the light (prefevo "
        "robustness). The exact-start columns are the paper's measure (the best dEnd in "
        "the population at the last generation), shown beside the outcome. FS uses no user "
        "model: the same FS trials appear in every condition. Cliff's delta is "
        "P(first > second) - P(first < second) over pairs of trials (the rank-biserial "
        "correlation of U): negative means the first variant got closer to the target. "
        "Magnitudes follow Romano et al. (2006). p-values are two-sided Mann-Whitney U "
        "(scipy.stats.mannwhitneyu), not corrected for multiple comparisons."
        + (
            " The held-out outcomes were computed under "
            + "; ".join(engine_line(e) for e in data.held_out_engines)
            + " (stored with the trials; prefevo report --recompute computes them anew)."
            if data.held_out_engines
            else " The held-out outcome was not computed (--no-robust)."
        )
    )
    doc.paragraph(
        "A person's budget: the answers a trial asked of its user (the median over a "
        "cell's finished trials; the paper's schedule costs m - 1 answers for the m-th "
        "policy shown), and them as a person's minutes at "
        + (
            f"{data.seconds_per_answer:.1f} s an answer, the median of the "
            f"{data.timed_answers} answers a person gave on the web page in this store."
            if data.timed_answers
            else f"{data.seconds_per_answer:g} s an answer (no person's own times in this store)."
        )
    )
    if not compare_variants:
        doc.paragraph(
            "This run is too small to compare variants: its tables count what each "
            "trial reached and leave out the tests. A difference between its rows is "
            "not a finding."
        )
    if data.has_oracle:
        doc.paragraph(
            "PPL (oracle) and FS-PPL (oracle) replace the learned user model by the "
            "oracle, the surrogate user's own rule: the upper bound of what learning "
            "can give. They learn nothing, so, like FS, the same oracle trials appear in "
            "every condition, each under its variant. Besides the tests of the "
            "condition's own variants, FS-PPL vs FS-PPL (oracle) measures the learning "
            "gap and FS-PPL (oracle) vs FS whether the world holds the paper's premise "
            "(that preferences, given perfectly, help fitness-based search)."
        )
    by_condition = {f.condition: f for f in figures}
    for condition in data.conditions:
        doc.heading(2, f"{_condition_name(condition)}: {CONDITION_TITLES.get(condition, '')}")
        files = by_condition.get(condition)
        if files is not None and "png" in files.paths:
            counts_text = ", ".join(f"{k} n = {v}" for k, v in files.counts.items())
            pdf = files.paths.get("pdf")
            caption = f"Mean best dEnd per generation, thin lines \u00b1 1 s.e.m. ({counts_text})."
            panel = held_out_view(data, condition)
            if panel is not None:
                caption = (
                    "Left: mean best dEnd per generation from the exact start (what "
                    f"selection saw), thin lines \u00b1 1 s.e.m. ({counts_text}). Right: "
                    "the same trials where selection never looked: "
                    + (
                        "the generations' best robots from the 20 held-out starts."
                        if panel == "curve"
                        else "each trial's final best robot, its mean dEnd from the 20 "
                        "held-out starts (filled) beside its exact-start dEnd (hollow); "
                        "bars are the medians (the store keeps no snapshots for a "
                        "held-out curve: prefevo report --every N on a full store draws it)."
                    )
                )
            doc.figure(
                _relative(files.paths["png"], out_dir),
                caption,
                None if pdf is None else _relative(pdf, out_dir),
            )
        table = condition_table(data, condition, reached_below)
        doc.table(*table_rows(table))
        if compare_variants and table.comparisons:
            add_comparisons(
                doc,
                table,
                "The same tests from the exact start only (the start selection saw; "
                "not an outcome):",
            )
        elif compare_variants:
            doc.paragraph("No pair of variants has finished trials to compare.")

    doc.heading(1, "Robot paths")
    if pictures_unavailable is not None:
        doc.paragraph(f"Pictures of robot paths are unavailable: {pictures_unavailable}.")
    elif not pictures:
        doc.paragraph("No finished trial to picture.")
    else:
        which = "median" if pick == "median" else "best (smallest)"
        doc.paragraph(
            f"Top-down robot paths of one finished trial per variant and condition: the "
            f"one with the {which} final distance to the target"
            + (" (of an even count, the lower middle one)." if pick == "median" else ".")
        )
        for pic in pictures:
            where = "all conditions" if pic.cell.condition is None else pic.cell.condition
            name = pic.cell.label if pic.cell.oracle else f"{pic.cell.label} ({where})"
            caption = (
                f"{name}: trial {pic.trial.id}, replicate "
                f"{pic.trial.replicate}, final dEnd {pic.final:.3f} ({which} of "
                f"{len(pic.cell.done)})"
            )
            if pic.path is not None:
                doc.figure(_relative(pic.path, out_dir), caption)
            else:
                doc.paragraph(f"{caption}: picture failed ({pic.problem}).")

    doc.heading(1, "Trials")
    status_rows = []
    for cell in data.all_cells():
        c = cell.counts()
        status_rows.append(
            [cell.label, cell.condition or "-"]
            + [str(c[s]) for s in STATUSES]
            + [str(len(cell.rows))]
        )
    status_rows.append(["all", ""] + [str(counts[s]) for s in STATUSES] + [str(len(data.rows))])
    doc.table(["variant", "user model", *STATUSES, "total"], status_rows)
    failed = [row for row in data.rows if row.status == "failed"]
    if failed:
        doc.heading(2, f"Failed trials ({len(failed)})")
        for row in failed[:MAX_FAILED_LISTED]:
            doc.paragraph(
                f"Trial {row.id}: {row.variant}, user model {row.user_model or '-'}, "
                f"replicate {row.replicate}, seed {row.seed}, after "
                f"{row.generations_done} generations."
            )
            doc.code((row.error or "(no error recorded)")[:MAX_ERROR_CHARS])
        if len(failed) > MAX_FAILED_LISTED:
            doc.paragraph(f"... and {len(failed) - MAX_FAILED_LISTED} more failed trials.")

    doc.heading(1, "Engine, versions and machines")
    doc.paragraph(
        "The engine is what decides a trial's bits (MuJoCo, numpy, numba, scikit-learn, "
        "Python): the same seed gives the same result only under the same engine."
    )
    if data.engines:
        doc.table(["engine", "trials"], [[line, str(n)] for line, n in data.engines.items()])
    env_rows = _environments(store, data.rows)
    if env_rows:
        doc.table(["prefevo", "numpy", "mujoco", "machine", "trials"], env_rows)
    else:
        doc.paragraph("No trial has started yet.")

    doc.heading(1, "Configuration")
    doc.code(json.dumps(store.experiment_config(data.name), indent=2, sort_keys=True), "json")
    return doc
