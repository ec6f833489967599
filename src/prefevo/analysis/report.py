"""The experiment report: Markdown and HTML from the same data, with the Fig. 3 figures.

For each user-model condition the report shows the Fig. 3-style figure and a table
of final best distances to the target (dEnd, eq. 7) per variant: mean +/- s.e.m.,
the share of trials that reached the target (final best dEnd below a threshold,
about one body length), and pairwise two-sided Mann-Whitney U tests with Cliff's
delta as the effect size. It also lists the experiment's configuration, the
versions and machines that ran its trials, trial counts by status, failed trials'
errors and, where :mod:`prefevo.analysis.show` is installed, a top-down picture of
the robot paths of one finished trial per variant and condition (issue 6).

Where the experiment ran the oracle user model, each condition's figure and table
also show PPL (oracle) and FS-PPL (oracle), each under its variant, and the tests
add FS-PPL vs FS-PPL (oracle), the learning gap, and FS-PPL (oracle) vs FS,
whether the world holds the paper's premise. The tables' numbers as a JSON-ready
dict (``prefevo report --json``) are
:func:`prefevo.analysis.experiment_data.report_numbers`.

Only finished trials count; the store is opened read-only, so a report may be
written while the experiment still runs. Both files are rendered from one
:class:`prefevo.analysis.document.Document`.
"""

from __future__ import annotations

import datetime
import json
import math
import platform
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from prefevo import __version__
from prefevo.analysis.document import Document
from prefevo.analysis.experiment_data import (
    CONDITION_TITLES,
    DEFAULT_REACHED_BELOW,
    STATUSES,
    Cell,
    ConditionTable,
    ExperimentData,
    condition_table,
    engines_sentence,
    held_out_view,
    load,
)
from prefevo.analysis.plots import FigureFiles, save_figures
from prefevo.analysis.stats import delta_magnitude
from prefevo.engine import engine_line
from prefevo.store import TrialRow

if TYPE_CHECKING:
    from prefevo.store import Store

PICKS = ("median", "best")
MAX_FAILED_LISTED = 50
MAX_ERROR_CHARS = 2000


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


def table_rows(table: ConditionTable) -> tuple[list[str], list[list[str]]]:
    """The per-variant table of one condition, as header and text rows."""
    threshold = f"{table.reached_below:g}"
    header = [
        "variant",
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


# --- pictures of robot paths (issue 6) -------------------------------------------------


def pick_trial(cell: Cell, pick: str = "median") -> tuple[TrialRow, float] | None:
    """The finished trial of a cell to picture: the median (lower median) or the best.

    Ties in final distance go to the lower trial id, so the choice is repeatable.
    """
    if pick not in PICKS:
        raise ValueError(f"pick must be one of {PICKS}, got {pick!r}")
    if not cell.done:
        return None
    order = sorted(range(len(cell.done)), key=lambda i: (cell.finals[i], cell.done[i].id))
    index = order[0] if pick == "best" else order[(len(order) - 1) // 2]
    return cell.done[index], float(cell.finals[index])


@dataclass(frozen=True)
class Picture:
    cell: Cell
    trial: TrialRow
    final: float
    path: Path | None
    problem: str | None


def path_pictures(
    store: Store, data: ExperimentData, out_dir: Path, pick: str
) -> tuple[list[Picture], str | None]:
    """Draw one trial's robot paths per cell; returns them, or why they are unavailable."""
    try:
        from prefevo.analysis.show import save_paths_figure
    except ImportError as error:
        return [], f"prefevo.analysis.show cannot be imported ({error})"
    pictures = []
    for cell in data.all_cells():
        chosen = pick_trial(cell, pick)
        if chosen is None:
            continue
        row, final = chosen
        target = out_dir / f"paths-{cell.variant}-{cell.condition or 'all'}-trial{row.id}.png"
        try:
            path: Path | None = Path(save_paths_figure(store, row.id, target))
            problem = None
        except Exception as error:  # another module's failure must not lose the report
            path, problem = None, f"{type(error).__name__}: {error}"
        pictures.append(Picture(cell, row, final, path, problem))
    drawn = {picture.path.name for picture in pictures if picture.path is not None}
    for earlier in out_dir.glob("paths-*-trial*.png"):
        if earlier.name not in drawn:  # an earlier report's median trial: the page shows it no more
            earlier.unlink()
    return pictures, None


# --- the report ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ReportFiles:
    markdown: Path
    html: Path
    figures: list[FigureFiles]
    pictures: list[Picture]
    pictures_unavailable: str | None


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
            doc.paragraph(
                "Tests on the held-out outcome (mean dEnd from the held-out starts):"
                if table.outcome == "held-out"
                else "Tests on the exact start's final dEnd (the held-out outcome is not "
                "computed for every trial here):"
            )
            doc.table(*comparison_rows(table))
            if table.outcome == "held-out":
                doc.paragraph(
                    "The same tests from the exact start only (the start selection saw; "
                    "not an outcome):"
                )
                doc.table(*comparison_rows(table, exact_start=True))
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


def write_report(
    store: Store,
    out_dir: str | Path,
    experiment: str | None = None,
    *,
    reached_below: float = DEFAULT_REACHED_BELOW,
    pick: str = "median",
    robust: bool = True,
    on_robust_progress: Any = None,
    held_out: dict[str, Any] | None = None,
) -> ReportFiles:
    """Write ``report.md``, ``report.html``, ``figures/`` and ``paths/`` under ``out_dir``.

    Raises StoreError if the experiment is absent or has no finished trial, and
    ValueError for a bad threshold or pick.
    """
    out = Path(out_dir)
    rendered = render_report(
        store,
        out,
        experiment,
        reached_below=reached_below,
        pick=pick,
        robust=robust,
        on_robust_progress=on_robust_progress,
        held_out=held_out,
    )
    markdown, page = write_document(rendered.document, out)
    files = rendered.files
    return ReportFiles(markdown, page, files.figures, files.pictures, files.pictures_unavailable)


@dataclass(frozen=True)
class RenderedReport:
    """A report's content and the figure files it refers to, before any page is written
    (:func:`render_report`)."""

    document: Document
    data: ExperimentData
    files: ReportFiles
    """The figures and pictures; ``markdown`` and ``html`` are where the page would go."""


def render_report(
    store: Store,
    files_dir: Path,
    experiment: str | None = None,
    *,
    page_dir: Path | None = None,
    reached_below: float = DEFAULT_REACHED_BELOW,
    pick: str = "median",
    robust: bool = True,
    on_robust_progress: Any = None,
    compare_variants: bool = True,
    held_out: dict[str, Any] | None = None,
) -> RenderedReport:
    """Write the figures under ``files_dir`` and return the report's document, with
    image paths relative to ``page_dir`` (default ``files_dir``): so that one page can
    hold several reports (``prefevo demo``). ``held_out``: the held-out outcome's
    options of :func:`prefevo.analysis.experiment_data.load` (``recompute``, ``every``,
    ``save``). Raises as :func:`write_report`."""
    if not math.isfinite(reached_below) or reached_below <= 0:
        raise ValueError(f"the reached-target threshold must be > 0, got {reached_below!r}")
    if pick not in PICKS:
        raise ValueError(f"pick must be one of {PICKS}, got {pick!r}")
    data = load(
        store, experiment, robust=robust, on_robust_progress=on_robust_progress, **(held_out or {})
    )
    files_dir.mkdir(parents=True, exist_ok=True)
    page = files_dir if page_dir is None else page_dir
    figures = save_figures(data, files_dir / "figures")
    paths_dir = files_dir / "paths"
    paths_dir.mkdir(exist_ok=True)
    pictures, unavailable = path_pictures(store, data, paths_dir, pick)
    doc = build_document(
        store, data, page, figures, pictures, unavailable, reached_below, pick, compare_variants
    )
    files = ReportFiles(page / "report.md", page / "report.html", figures, pictures, unavailable)
    return RenderedReport(doc, data, files)


def write_document(doc: Document, out_dir: Path) -> tuple[Path, Path]:
    """``report.md`` and ``report.html`` of ``doc`` in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    markdown = out_dir / "report.md"
    markdown.write_text(doc.markdown(), encoding="utf-8")
    page = out_dir / "report.html"
    page.write_text(doc.html(), encoding="utf-8")
    return markdown, page
