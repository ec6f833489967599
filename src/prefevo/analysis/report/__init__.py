"""An experiment's report: what its stored trials say, in tables, figures and tests.

* The data: :mod:`~prefevo.analysis.report.experiment_data` reads an experiment's
  trials into Fig. 3's cells (:mod:`~prefevo.analysis.report.experiment_cells`);
  :mod:`~prefevo.analysis.report.held_out` judges each trial where selection never
  looked; :mod:`~prefevo.analysis.report.trial_engines` says which engines made them.
* The numbers: :mod:`~prefevo.analysis.report.stats` (summaries, bands, Mann-Whitney
  with Cliff's delta), :mod:`~prefevo.analysis.report.condition_tables` (a condition's
  table and its tests), :mod:`~prefevo.analysis.report.as_json` (``report --json``).
* The pages: :mod:`~prefevo.analysis.report.write` writes the report's Markdown and
  HTML from one :mod:`~prefevo.analysis.report.document`, built by
  :mod:`~prefevo.analysis.report.content` with :mod:`~prefevo.analysis.report.tables`,
  :mod:`~prefevo.analysis.report.plots` (Fig. 3) and
  :mod:`~prefevo.analysis.report.pictures` (robot paths);
  :mod:`~prefevo.analysis.report.demo_page` is ``prefevo demo``'s page.
* Across experiments: :mod:`~prefevo.analysis.report.arms` judges each arm (an
  experiment's cell) of any stores held-out and tests it against a baseline arm;
  :mod:`~prefevo.analysis.report.peers` is the peers' table and its picture
  (docs/measurements/peers.md, and the demo's page).
* :mod:`~prefevo.analysis.report.export`: flat tables for pandas or R, and the compact
  store; :mod:`~prefevo.analysis.report.calibration`: ``prefevo calibrate``'s table.

It may import :mod:`prefevo.analysis.explain` (the pictures draw with its ``show``),
what runs trials (:mod:`prefevo.run`) and what is below it; not
:mod:`prefevo.analysis.study`, :mod:`prefevo.web` or :mod:`prefevo.cli`.

``prefevo.analysis.report`` was the module that writes the report before it was this
package: the names it had (``write_report``, ``render_report``, ...) are given here
too, from :mod:`~prefevo.analysis.report.write`, imported on first use so that the
light modules here stay light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from prefevo import names_of

if TYPE_CHECKING:
    from prefevo.analysis.report.write import (
        DEFAULT_REACHED_BELOW,
        PICKS,
        Document,
        ExperimentData,
        FigureFiles,
        Picture,
        RenderedReport,
        ReportFiles,
        build_document,
        load,
        path_pictures,
        pick_trial,
        render_report,
        save_figures,
        write_document,
        write_report,
    )

__all__ = [
    "DEFAULT_REACHED_BELOW",
    "PICKS",
    "Document",
    "ExperimentData",
    "FigureFiles",
    "Picture",
    "RenderedReport",
    "ReportFiles",
    "build_document",
    "load",
    "path_pictures",
    "pick_trial",
    "render_report",
    "save_figures",
    "write_document",
    "write_report",
]

__getattr__ = names_of(__name__, "prefevo.analysis.report.write", __all__)
