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

A study (``prefevo study``: one server, one link, many participants, each a session):

* :mod:`prefevo.web.study_file`: the study file, its assignment rule and seeds.
* :mod:`prefevo.web.study_store`: the study and its participants in a results store.
* :mod:`prefevo.web.study`: the participants' tokens, states and trials, opened on demand.
* :mod:`prefevo.web.study_app`: its HTTP side, each participant's requests sent by
  token to their own app; :mod:`prefevo.web.study_pages` its pages and CSV.
* :mod:`prefevo.cli.study`: the ``study`` command.

FastAPI and uvicorn are the ``web`` extra; only :mod:`app` and :mod:`cli`'s handler
import them.
"""
