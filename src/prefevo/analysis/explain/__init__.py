"""What a user model learned, and what a trial's robots did: section 4.1 and Fig. 1.

* :mod:`~prefevo.analysis.explain.stored`: one stored trial, read once and typed;
  :mod:`~prefevo.analysis.explain.population`: a stored population, re-simulated on
  the trial's own world.
* :mod:`~prefevo.analysis.explain.procedure`: section 4.1's procedure on a stored trial
  (sample the policies, re-run them, read the user model); its symbolic regression is
  :mod:`~prefevo.analysis.explain.regression` (pyoperon: arrays in, a Pareto front out)
  with :mod:`~prefevo.analysis.explain.expressions` (simplified and printed as Table 1);
  :mod:`~prefevo.analysis.explain.output` writes the table, CSVs and figures
  (``prefevo explain``).
* :mod:`~prefevo.analysis.explain.show`: the top-down picture of a trial's robots
  (``prefevo show``); :mod:`~prefevo.analysis.explain.video` films the best one, in a
  render process of its own (:mod:`~prefevo.analysis.explain.video_render`).

It may import what runs trials (:mod:`prefevo.run`) and what is below it (users, robot,
search, store, the shared modules); nothing else of :mod:`prefevo.analysis`, and not
:mod:`prefevo.web` or :mod:`prefevo.cli`.

``prefevo.analysis.explain`` was the module of section 4.1's procedure before it was
this package: the names it had (``explain_trial``, ``load_user_model``, ...) are given
here too, from :mod:`~prefevo.analysis.explain.procedure`, imported on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from prefevo import names_of

if TYPE_CHECKING:
    from prefevo.analysis.explain.procedure import (
        DEFAULT_REGRESSION,
        HALF_AND_END_NAMES,
        HALF_NAMES,
        SENSOR_MEANINGS,
        Explanation,
        ProgressPoint,
        Regression,
        RegressionConfig,
        StoredTrial,
        explain_trial,
        load_user_model,
        read_trial,
        resimulate,
        sample_policies,
        symbolic_regression,
        trained_user_model,
    )

__all__ = [
    "DEFAULT_REGRESSION",
    "HALF_AND_END_NAMES",
    "HALF_NAMES",
    "SENSOR_MEANINGS",
    "Explanation",
    "ProgressPoint",
    "Regression",
    "RegressionConfig",
    "StoredTrial",
    "explain_trial",
    "load_user_model",
    "read_trial",
    "resimulate",
    "sample_policies",
    "symbolic_regression",
    "trained_user_model",
]

__getattr__ = names_of(__name__, "prefevo.analysis.explain.procedure", __all__)
