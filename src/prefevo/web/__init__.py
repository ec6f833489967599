"""A person in the loop: ``prefevo serve``, a local web page where a human gives the preferences.

The paper's surrogate user (section 2.2.3) stands in for a person; this package puts
the person back. The search is unchanged: :class:`prefevo.web.human.HumanUser` answers
the same :class:`prefevo.users.base.User` protocol as the surrogate, and the web app
only queues pairs and records answers (DESIGN.md: "the web app is only an adapter").

* :mod:`prefevo.web.db`: the session as a trial of a results store (its records,
  preferences, snapshots and result), with the web's own tables beside it (answers
  with their request ids and times, checkpoints); :mod:`prefevo.web.rows` their rows.
* :mod:`prefevo.web.legacy`: converts a session file of an earlier ``prefevo serve``.
* :mod:`prefevo.web.human`: the user a person plays, one per line of search.
* :mod:`prefevo.web.session_file`: the session's place in its store, its secret, the
  file's permissions.
* :mod:`prefevo.web.line`: a line of search, one thread running a trial.
* :mod:`prefevo.web.pending`: the pair on screen, and the checks of an answer to it.
* :mod:`prefevo.web.session`: runs the search in background threads, looks ahead at
  the end of each query round, resumes and undoes from checkpoints.
* :mod:`prefevo.web.views`: what the HTTP endpoints read of a session.
* :mod:`prefevo.web.replay`: body poses of a policy for the browser's 3D replay.
* :mod:`prefevo.web.app`: the HTTP API and the page (FastAPI), with its guards.
* :mod:`prefevo.web.access`: the ``Host`` and ``Origin`` values the guards accept
  (``--allow-host``, ``--public-url`` behind a proxy), and ``Secure`` cookies.
* :mod:`prefevo.cli.serve`: the ``serve`` command; :mod:`prefevo.cli.listen` the options
  it shares with ``study``: where to listen, whom to answer, the links printed.

A study (``prefevo study``: one server, one link, many participants, each a session,
crowds among them) is the sub-package :mod:`prefevo.web.study`; :mod:`prefevo.cli.study`
is its command.

What it may import: what runs trials (:mod:`prefevo.run`) and what is below it (users,
robot, store, the shared modules); never :mod:`prefevo.web.study`, which builds on it,
nor :mod:`prefevo.analysis` or :mod:`prefevo.cli` (tests/test_packages.py checks the
order). FastAPI and uvicorn are the ``web`` extra; only the apps (:mod:`prefevo.web.app`
and the study's) and :mod:`prefevo.cli`'s handlers import them.

The study's modules that were here before its sub-package are found at their old paths
too, with a FutureWarning naming the new place (:data:`MOVED`); ``prefevo.web.study``,
once the module of the study's server, is the package and gives the names it had.
"""

from __future__ import annotations

from prefevo import moved_modules

MOVED = {
    "study_app": "prefevo.web.study.app",
    "study_store": "prefevo.web.study.store",
    "study_file": "prefevo.web.study.file",
    "study_pages": "prefevo.web.study.pages",
    "study_load": "prefevo.web.study.load",
    "crowd": "prefevo.web.study.crowd",
}
"""Former module of this package (its name here) -> where it lives now."""

moved_modules(__name__, MOVED)
