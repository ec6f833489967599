"""A study on one server (``prefevo study``): one link, many participants, each with a
pseudonym, a token and a trial of their own in one results store; crowds among them.

* :mod:`~prefevo.web.study.file`: the study file (conditions, texts, time limit), its
  assignment rule and seeds.
* :mod:`~prefevo.web.study.store`: the study and its participants in a results store.
* :mod:`~prefevo.web.study.server`: the participants' tokens, states and trials, each
  opened on demand as a session of :mod:`prefevo.web`.
* :mod:`~prefevo.web.study.crowd`: a crowd of people answering one trial (a
  condition's ``crowd = k``), a session whose pairs several members answer.
* :mod:`~prefevo.web.study.clock`: the one monotonic clock every timeout reads.
* :mod:`~prefevo.web.study.app`: its HTTP side, each participant's requests sent by
  token to their own app (:func:`prefevo.web.app.create_app`);
  :mod:`~prefevo.web.study.pages` its pages and CSV.
* :mod:`~prefevo.web.study.load`: scripted participants, the study's load test
  (``benchmarks/bench_study_load.py``).

It may import :mod:`prefevo.web` (a participant's trial is a person's session, served
by its app), what runs trials (:mod:`prefevo.run`) and what is below it; not
:mod:`prefevo.analysis` or :mod:`prefevo.cli`.

``prefevo.web.study`` was the module of the study's server before it was this package:
the names it had (``StudyServer``, ``admin_token``, ...) are given here too, from
:mod:`~prefevo.web.study.server`, imported on first use (so that reading a study file
does not import FastAPI).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from prefevo import names_of

if TYPE_CHECKING:
    from prefevo.web.study.server import (
        LEFT_AFTER_MINUTES,
        SAFE_METHODS,
        THREADS_PER_PARTICIPANT,
        Access,
        ComputeSlots,
        CrowdSession,
        Participant,
        ParticipantState,
        Progress,
        PublicURL,
        Session,
        StudyConfig,
        StudyServer,
        StudyStore,
        admin_token,
        assign,
        create_app,
        current_engine,
        secret_tokens,
        stored_trial_config,
    )

__all__ = [
    "LEFT_AFTER_MINUTES",
    "SAFE_METHODS",
    "THREADS_PER_PARTICIPANT",
    "Access",
    "ComputeSlots",
    "CrowdSession",
    "Participant",
    "ParticipantState",
    "Progress",
    "PublicURL",
    "Session",
    "StudyConfig",
    "StudyServer",
    "StudyStore",
    "admin_token",
    "assign",
    "create_app",
    "current_engine",
    "secret_tokens",
    "stored_trial_config",
]

__getattr__ = names_of(__name__, "prefevo.web.study.server", __all__)
