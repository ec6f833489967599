"""``prefevo study STUDY.toml --db STUDY.db``: one server, one link, many participants.

The study file (:mod:`prefevo.web.study.file`) names the conditions, the texts and
how a participant finishes; each participant who agrees gets a pseudonym, a token and
a trial of their condition in the results store ``--db``, stored as a ``prefevo
serve`` session is (:mod:`prefevo.web.study.store`). Prints the study link and the
researcher's link; the same command resumes every participant. The study file and
the store are checked before anything is written; FastAPI and uvicorn are imported
inside the handler only.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import threading
from pathlib import Path
from typing import Any

from prefevo.cli.argtypes import add_engine_change_flag, non_negative_int
from prefevo.cli.listen import access, add_listen_options, bind, link_base, warn_beyond_this_machine
from prefevo.errors import UsageError

TIDY_SECONDS = 60.0
"""How often the trials of participants who are done, out of time or away are closed."""


def register(commands: Any) -> None:
    study = commands.add_parser(
        "study",
        help="serve a study: one link, many participants, each with their own trial",
        description="Serve the study STUDY.toml: participants arrive at one link, agree, "
        "are assigned to a condition and steer their own trial, kept in the results "
        "store --db; the researcher's link shows every participant. Run the same "
        "command again to resume every participant.",
    )
    study.add_argument("study_file", metavar="STUDY.toml", help="the study file")
    study.add_argument(
        "--db", required=True, metavar="STUDY.db", help="the results store that keeps the study"
    )
    add_listen_options(
        study,
        allow_host_help="another name this server may be reached by (Host header); "
        "repeatable; the first names the printed links (unless --public-url is given)",
    )
    study.add_argument(
        "--workers",
        type=non_negative_int,
        default=None,
        metavar="N",
        help="worker processes that run every trial's simulations and fits, so that no "
        "request waits on them (default: one per core; 0: in the server's own process)",
    )
    add_engine_change_flag(study)
    study.set_defaults(handler=cmd_study)


def cmd_study(args: argparse.Namespace) -> int:
    from prefevo.store.files import database_problem
    from prefevo.web.study.file import load_study
    from prefevo.web.study.store import stored_study_problem

    study = load_study(args.study_file)
    db = Path(args.db)
    problem = (
        database_problem(db, "results", write=True)
        or compact_store_problem(db)
        or stored_study_problem(db, study, args.allow_engine_change)
    )
    if problem is not None:
        raise UsageError(problem)
    try:
        import fastapi  # noqa: F401
        import uvicorn
    except ModuleNotFoundError:
        raise UsageError("prefevo study needs the web extra: pip install 'prefevo[web]'") from None
    import warnings

    from sklearn.exceptions import ConvergenceWarning

    from prefevo.run.offload import IN_PROCESS, Work, WorkerPool
    from prefevo.web.study.app import create_study_app
    from prefevo.web.study.server import StudyServer

    # the models train in short bursts that never "converge": not news for the console
    warnings.filterwarnings("ignore", category=ConvergenceWarning)
    sock = bind(args.host, args.port)
    port = int(sock.getsockname()[1])
    work: Work | None = None  # the server's own pool, one worker per core
    if args.workers is not None:
        work = IN_PROCESS if args.workers == 0 else WorkerPool(args.workers)
    try:
        hosts, public = access(args, port)
        server = StudyServer(
            study,
            db,
            hosts=hosts,
            port=port,
            public=public,
            allow_engine_change=args.allow_engine_change,
            work=work,
        )
        stop = threading.Event()
        tidying = threading.Thread(
            target=_tidy, args=(server, stop), name="prefevo-study-tidy", daemon=True
        )
        try:
            app = create_study_app(server)
            web = uvicorn.Server(
                uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off")
            )
            warn_beyond_this_machine("study", args.host, "the tokens are all that keep others out")
            base = link_base(args, port, args.allow_host)
            arrived = len(server.participants())
            print(
                f"prefevo study: study {study.name!r}, {len(study.conditions)} conditions, "
                f"{arrived} of {study.capacity} participants so far, in the results store {db}"
            )
            print(f"    The study link, for every participant:  {base}/study")
            print(
                f"      (a recruiting platform adds ?{study.participant_param}=...; "
                "a participant who comes back with it resumes)"
            )
            admin = f"{base}/study/admin?token={server.admin_token}"
            print(f"    The researcher's page, yours alone:  {admin}")
            print("    Stop with Ctrl+C; every answer is kept, and the same command resumes.")
            sys.stdout.flush()
            tidying.start()
            # uvicorn re-raises the Ctrl+C it shut down on: here that is a normal stop
            with contextlib.suppress(KeyboardInterrupt):
                web.run(sockets=[sock])
            print(f"prefevo study: stopped; the study is kept in {db}")
        finally:
            stop.set()
            if tidying.is_alive():
                tidying.join(5.0)
            server.close()
    finally:
        sock.close()
        if isinstance(work, WorkerPool):
            work.close()
    return 0


def compact_store_problem(db: Path) -> str | None:
    """Why a study cannot go on in ``db``: a compact store (``prefevo export --format
    store``) keeps its participants' answers and tags, not the checkpoints their trials
    resume from nor the secrets of their tokens. None for any other file."""
    from prefevo.store import Store
    from prefevo.store.files import Kind, identify

    if identify(db).kind is not Kind.RESULTS:
        return None
    with Store(db, readonly=True) as store:
        made_from = store.compact_of
    if made_from is None:
        return None
    return (
        f"{str(db)!r} is a compact store (made from {made_from}): it keeps no checkpoints "
        "and no secrets of the participants' tokens, so a study cannot go on in it; serve "
        "the full store, or give another --db"
    )


def _tidy(server: Any, stop: threading.Event) -> None:
    """Close, now and then, the trials of participants who are not answering."""
    while not stop.wait(TIDY_SECONDS):
        try:
            server.tidy()
        except Exception as error:  # a failed tidy must not end the study
            sys.stderr.write(f"prefevo study: warning: tidying up failed: {error}\n")
