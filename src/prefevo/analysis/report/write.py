"""The experiment report: Markdown and HTML from the same data, with the Fig. 3 figures.

For each user-model condition the report shows the Fig. 3-style figure and a table
of final best distances to the target (dEnd, eq. 7) per variant: mean +/- s.e.m.,
the share of trials that reached the target (final best dEnd below a threshold,
about one body length), and pairwise two-sided Mann-Whitney U tests with Cliff's
delta as the effect size. It also lists the experiment's configuration, the
versions and machines that ran its trials, trial counts by status, failed trials'
errors and, where :mod:`prefevo.analysis.explain.show` is installed, a top-down picture of
the robot paths of one finished trial per variant and condition (issue 6).

Where the experiment ran the oracle user model, each condition's figure and table
also show PPL (oracle) and FS-PPL (oracle), each under its variant, and the tests
add FS-PPL vs FS-PPL (oracle), the learning gap, and FS-PPL (oracle) vs FS,
whether the world holds the paper's premise. The tables' numbers as a JSON-ready
dict (``prefevo report --json``) are
:func:`prefevo.analysis.report.as_json.report_numbers`.

Only finished trials count; the store is opened read-only, so a report may be
written while the experiment still runs. Both files are rendered from one
:class:`prefevo.analysis.report.document.Document`, built by
:mod:`prefevo.analysis.report.content` (its tables' text by
:mod:`prefevo.analysis.report.tables`, its pictures by
:mod:`prefevo.analysis.report.pictures`); this module loads the data, draws the
figures and writes the files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from prefevo.analysis.report.content import build_document
from prefevo.analysis.report.document import Document
from prefevo.analysis.report.experiment_cells import DEFAULT_REACHED_BELOW, ExperimentData
from prefevo.analysis.report.experiment_data import load
from prefevo.analysis.report.pictures import PICKS, Picture, path_pictures
from prefevo.analysis.report.pictures import pick_trial as pick_trial
from prefevo.analysis.report.plots import FigureFiles, save_figures

if TYPE_CHECKING:
    from prefevo.store import Store


# --- the report ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ReportFiles:
    markdown: Path
    html: Path
    figures: list[FigureFiles]
    pictures: list[Picture]
    pictures_unavailable: str | None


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
    options of :func:`prefevo.analysis.report.experiment_data.load` (``recompute``, ``every``,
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
