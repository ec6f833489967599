"""What the stored trials say, by trade: a sub-package each, none of them writing a trial.

* :mod:`prefevo.analysis.report`: an experiment's report (``prefevo report``, ``plot``,
  ``export``, the demo's page): Fig. 3's cells, tables, figures and tests, the held-out
  outcome, the engines that made the trials, flat tables for pandas or R, and the
  calibration's table.
* :mod:`prefevo.analysis.explain`: what a user model learned and what the robots did
  (``prefevo explain``, ``show``): section 4.1's symbolic regression, a stored trial and
  its population re-simulated, the top-down picture and the video.
* :mod:`prefevo.analysis.study`: a study with people (``prefevo report STUDY.db``): its
  participants' answers, their agreement with the surrogate's rule and within a crowd,
  its report.

What they may import: ``study`` imports ``report``, ``report`` imports ``explain`` (for
its pictures of robot paths), ``explain`` neither; all of them import what runs trials
(:mod:`prefevo.run`) and what is below it (users, robot, search, store, the shared
modules), never :mod:`prefevo.web` or :mod:`prefevo.cli` (tests/test_packages.py checks
the order).

The modules that were here before the sub-packages are found at their old paths too,
with a FutureWarning naming the new place (:data:`MOVED`); ``prefevo.analysis.report``
and ``prefevo.analysis.explain``, once modules, are the packages and give the names
those modules had.
"""

from __future__ import annotations

from prefevo import moved_modules

MOVED = {
    "report_document": "prefevo.analysis.report.content",
    "report_json": "prefevo.analysis.report.as_json",
    "report_pictures": "prefevo.analysis.report.pictures",
    "report_tables": "prefevo.analysis.report.tables",
    **{
        name: f"prefevo.analysis.report.{name}"
        for name in (
            "condition_tables",
            "demo_page",
            "document",
            "experiment_cells",
            "experiment_data",
            "export",
            "held_out",
            "plots",
            "stats",
            "trial_engines",
        )
    },
    "explain_output": "prefevo.analysis.explain.output",
    **{
        name: f"prefevo.analysis.explain.{name}"
        for name in (
            "expressions",
            "population",
            "regression",
            "show",
            "stored",
            "video",
            "video_render",
        )
    },
    "study_agreement": "prefevo.analysis.study.agreement",
    "study_data": "prefevo.analysis.study.data",
    "study_json": "prefevo.analysis.study.as_json",
    "study_report": "prefevo.analysis.study.report",
    "study_results": "prefevo.analysis.study.results",
}
"""Former module of this package (its name here) -> where it lives now."""

moved_modules(__name__, MOVED)
