"""``prefevo serve``: start the web page where a person gives the preferences.

The session is a trial of the results store ``--db`` (:mod:`prefevo.web.db`): a new
store, or one with other trials and experiments beside it (``--experiment`` puts
the person's trial in one of them, to compare it with its trials in one report).
A store holds any number of sessions by name (``--session``: one per person of a
study, all in one report).
``--convert OLD.db`` turns a session file of an earlier ``prefevo serve`` into such
a store (:mod:`prefevo.web.legacy`) and exits.

Prints a URL with the session's token, as Jupyter does: made afresh for a new session
file, the same when the file is served again (so that an open tab survives a restart).
FastAPI and uvicorn are imported inside the handler only, so the rest of prefevo works
without the ``web`` extra.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import sys
from pathlib import Path
from typing import Any

from prefevo.cli.argtypes import add_engine_change_flag, add_world_options, world_fields
from prefevo.cli.listen import access, add_listen_options, bind, link_base, warn_beyond_this_machine
from prefevo.errors import UsageError
from prefevo.vocabulary import DEFAULT_WORLD, PERSON_EXPERIMENT, PREFERENCE_VARIANTS
from prefevo.web.db import DEFAULT_SESSION

DEFAULT_DB = "prefevo-session.db"
SESSION_NAME = re.compile(r"[\w.-]{1,64}", re.ASCII)


def register(commands: Any) -> None:
    serve = commands.add_parser(
        "serve",
        help="a local web page where you give the preferences",
        description="Start a local web page where you steer the search by saying which "
        "of two robots you like more. The session is a trial of the results store --db "
        "(user model 'person'; prefevo report, show, explain, export and plot read it); "
        "run the same command again to resume.",
    )
    serve.add_argument("--variant", choices=PREFERENCE_VARIANTS, help="default: fs-ppl")
    add_world_options(
        serve,
        default=None,
        world_help=f"a registered world: its robot and task (default: {DEFAULT_WORLD}, "
        "or the stored session's)",
    )
    serve.add_argument("--task", metavar="FILE", help="task TOML file, in place of the world's")
    serve.add_argument(
        "--db",
        default=DEFAULT_DB,
        metavar="RESULTS.db",
        help=f"the results store that keeps the session (default: {DEFAULT_DB})",
    )
    serve.add_argument(
        "--experiment",
        metavar="NAME",
        help=f"the store's experiment a new session joins or creates (default: "
        f"{PERSON_EXPERIMENT}); name one whose trials it is to be compared with",
    )
    serve.add_argument(
        "--session",
        default=DEFAULT_SESSION,
        metavar="NAME",
        help=f"the session of the store to resume or begin (default: {DEFAULT_SESSION}); "
        "a store holds any number, one per person, say",
    )
    serve.add_argument(
        "--convert",
        metavar="OLD.db",
        help="convert a session file of an earlier prefevo serve into the results "
        "store --db, then exit",
    )
    add_listen_options(
        serve,
        allow_host_help="another name this server may be reached by (Host header); repeatable",
    )
    # Numbers are checked by TrialConfig, which lists every problem together.
    serve.add_argument("--seed", type=int, help="default 0")
    serve.add_argument("--generations", type=int, help="default 300")
    serve.add_argument("--population", type=int, help="default 30")
    serve.add_argument("--query-interval", type=int, help="generations between rounds (10)")
    serve.add_argument(
        "--objectives",
        type=lambda text: text.split(","),
        metavar="A,B",
        help="AFPO's objectives beside age, e.g. fitness,novelty,user: the paper's future "
        "work with you as the user (default: quality, the paper's)",
    )
    add_engine_change_flag(serve)
    serve.set_defaults(handler=cmd_serve)


_TRIAL_OPTIONS = (
    "variant",
    "seed",
    "generations",
    "population",
    "query_interval",
    "objectives",
    "world",
    "world_file",
    "task",
)


def _requested_names(args: argparse.Namespace) -> list[str]:
    """The trial options given on the command line."""
    return [option for option in _TRIAL_OPTIONS if getattr(args, option) is not None]


def _requested(args: argparse.Namespace) -> dict[str, Any]:
    """The trial options given on the command line (not their defaults): a world option
    gives the world, its robot and its task (so that a stored session on another is
    refused); ``--task`` then takes the task's place."""
    raw: dict[str, Any] = {}
    for option in _TRIAL_OPTIONS[: _TRIAL_OPTIONS.index("world")]:
        value = getattr(args, option)
        if value is not None:
            raw[option] = value
    raw.update(world_fields(args, carry=True))
    if args.task:
        from prefevo.task import load_task

        raw["task"] = load_task(args.task).model_dump(mode="json")
    return raw


def _flags(args: argparse.Namespace) -> dict[str, str]:
    """The option that set each of :func:`_requested`'s world keys, for the refusals."""
    world = "--world-file" if args.world_file else "--world"
    return {"world": world, "robot": world, "task": "--task" if args.task else world}


def session_config(
    db: Path,
    requested: dict[str, Any],
    name: str = DEFAULT_SESSION,
    flags: dict[str, str] | None = None,
) -> Any:
    """The TrialConfig to serve: the stored session ``name``'s (options given must
    agree with it), or a new one from the options, variant fs-ppl by default.
    ``flags``: the option that gave a key of ``requested``, where it is not ``--key``."""
    from prefevo.config import trial_config
    from prefevo.store import StoreError
    from prefevo.store.files import Kind, identify
    from prefevo.web.db import SessionDBError, read_session

    problem = _path_problem(db)
    if problem is not None:
        raise UsageError(problem)
    found = None
    if identify(db).kind is Kind.RESULTS:
        try:
            found = read_session(db, name)
        except (StoreError, SessionDBError) as error:
            raise UsageError(str(error)) from None
    if found is None:
        return trial_config({"variant": "fs-ppl", **requested}, source="serve options")
    config = trial_config(json.loads(found.config_json), source=str(db), stored=True)
    dumped = config.model_dump(mode="json")
    for key, value in requested.items():
        if dumped.get(key) != value:
            flag = (flags or {}).get(key, "--" + key.replace("_", "-"))
            if key in ("task", "robot"):
                started = f"another {key} than {flag} gives"
            elif key == "world":
                started = f"world {dumped.get(key)!r}"
            else:
                started = f"--{key.replace('_', '-')} {dumped.get(key)!r}"
            raise UsageError(
                f"session {name!r} in {str(db)!r} was started with {started}; leave "
                f"{flag} out to resume it, or give another --session for a new session"
            )
    return config


def cmd_convert(args: argparse.Namespace) -> int:
    """``prefevo serve --convert OLD.db --db NEW.db``: convert, report, exit."""
    given = [f"--{k.replace('_', '-')}" for k in _requested_names(args)]
    if given:
        raise UsageError(
            f"--convert takes the session's configuration from {args.convert!r}: "
            f"leave out {', '.join(given)}"
        )
    from prefevo.web.db import SessionDBError
    from prefevo.web.legacy import convert

    problem = _path_problem(Path(args.db))
    if problem is not None:
        raise UsageError(problem)
    try:
        db = convert(args.convert, args.db, args.experiment, args.session)
    except SessionDBError as error:
        raise UsageError(str(error)) from None
    try:
        trial = db.store.trial(db.trial_id or 0)
        answers = db.count_answers()
    finally:
        db.close()
    print(
        f"prefevo serve: converted {args.convert} into {args.db}: trial {trial.id} of "
        f"experiment {trial.experiment!r} ({trial.variant}, {answers} answers, "
        f"{trial.generations_done} generations, {trial.status})"
    )
    again = "" if args.session == DEFAULT_SESSION else f" --session {args.session}"
    print(f"    Resume it with: prefevo serve --db {args.db}{again}")
    return 0


def _path_problem(db: Path) -> str | None:
    from prefevo.store.files import database_problem

    return database_problem(db, "results", write=True)


def cmd_serve(args: argparse.Namespace) -> int:
    if args.experiment is not None and not args.experiment.strip():
        raise UsageError("--experiment must name an experiment, got an empty name")
    if not SESSION_NAME.fullmatch(args.session):
        raise UsageError(
            f"--session must be 1 to 64 letters, digits, '.', '-' or '_', got {args.session!r}"
        )
    if args.convert is not None:
        return cmd_convert(args)
    try:
        import fastapi  # noqa: F401
        import uvicorn
    except ModuleNotFoundError:
        raise UsageError("prefevo serve needs the web extra: pip install 'prefevo[web]'") from None
    import warnings

    from sklearn.exceptions import ConvergenceWarning

    from prefevo.web.app import create_app, session_tokens
    from prefevo.web.db import SessionDBError
    from prefevo.web.session import Session

    # the model trains in short bursts that never "converge": not news for the console
    # (catch_warnings in UserModel.train is not thread-safe, so filter for the process)
    warnings.filterwarnings("ignore", category=ConvergenceWarning)
    db = Path(args.db)
    config = session_config(db, _requested(args), args.session, _flags(args))
    sock = bind(args.host, args.port)
    port = int(sock.getsockname()[1])
    try:
        try:
            session = Session(
                config,
                db,
                experiment=args.experiment,
                name=args.session,
                allow_engine_change=args.allow_engine_change,
            )
        except SessionDBError as error:
            raise UsageError(str(error)) from None
        try:
            try:
                session.start()
            except SessionDBError as error:
                raise UsageError(str(error)) from None
            token, csrf_token = session_tokens(session)
            hosts, public = access(args, port)
            app = create_app(
                session, token=token, csrf_token=csrf_token, hosts=hosts, port=port, public=public
            )
            server = uvicorn.Server(
                uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off")
            )
            warn_beyond_this_machine("serve", args.host, "the token is all that keeps others out")
            url = f"{link_base(args, port, args.allow_host)}/?token={token}"
            print(
                f"prefevo serve: session {args.session!r}, {config.variant}, trial "
                f"{session.db.trial_id} of experiment {session.db.experiment!r} in the "
                f"results store {db}"
            )
            print(f"    Open this link in a browser:  {url}")
            print("    Stop with Ctrl+C; every answer is kept, and the same command resumes.")
            sys.stdout.flush()
            # uvicorn re-raises the Ctrl+C it shut down on: here that is a normal stop
            with contextlib.suppress(KeyboardInterrupt):
                server.run(sockets=[sock])
            print(
                f"prefevo serve: stopped; the session is kept in {db} (prefevo report, "
                f"show, explain, export and plot read it)"
            )
        finally:
            session.close()
    finally:
        sock.close()
    return 0
