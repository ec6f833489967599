"""The session's place in its store: its meta checked (or written, for a new session),
its secret, and the file's permissions.

A new session gets its trial in the store (:meth:`SessionDB.create`), a salt (for the
left/right order of the pairs), a random ``web_secret`` the server's token and CSRF
token are derived from (:func:`prefevo.web.app.session_tokens`, so that a tab opened
on the session keeps working when the same file is served again), and the checkpoint
the search starts from. The file is therefore made readable by its owner only.
"""

from __future__ import annotations

import logging
import os
import secrets
import time
from pathlib import Path
from typing import Any

from prefevo.config import TrialConfig
from prefevo.run.trial import Trial
from prefevo.web.db import Checkpoint, SessionDB, SessionDBError
from prefevo.web.human import HumanUser

log = logging.getLogger(__name__)

#: The meta key of the secret the server's tokens are derived from.
SECRET_KEY = "web_secret"


def new_meta() -> dict[str, str]:
    """The meta of a new session: its salt, its secret, when it was made."""
    return {
        "salt": secrets.token_hex(16),
        SECRET_KEY: secrets.token_hex(32),
        "created": repr(time.time()),
    }


def open_session_file(
    db: SessionDB, config: TrialConfig, experiment: str | None = None
) -> tuple[str, str]:
    """Check or create the session in ``db``; returns (salt, web secret).

    ``experiment``: where a new session's trial goes (:meth:`SessionDB.create`); a
    session that exists must be in it, if given. Raises SessionDBError if the store
    holds a session of another configuration or experiment.
    """
    if db.trial_id is None:
        # before anything secret is written, so that no copy of it is ever readable
        owner_only(db)
        meta = new_meta()
        trial = Trial(config, user=HumanUser(None))
        db.create(config, meta, Checkpoint(0, 0, trial.checkpoint()), experiment)
        return meta["salt"], meta[SECRET_KEY]
    stored = db.config()
    if stored.model_dump(mode="json") != config.model_dump(mode="json"):
        raise SessionDBError(
            f"{str(db.path)!r} holds session {db.name!r} with another configuration: "
            f"{describe_config(stored.model_dump(mode='json'))}"
        )
    if experiment is not None and experiment != db.experiment:
        raise SessionDBError(
            f"session {db.name!r} in {str(db.path)!r} is in experiment {db.experiment!r}; "
            "leave --experiment out to resume it, or give another --session for a new one"
        )
    meta = db.meta()
    if SECRET_KEY in meta:
        return meta["salt"], meta[SECRET_KEY]
    # a session made before sessions kept a secret: give it one now, kept from here on
    owner_only(db)
    return meta["salt"], db.meta_setdefault(SECRET_KEY, secrets.token_hex(32))


def owner_only(db: SessionDB) -> None:
    """Let only the file's owner read the store (the session's secret lets one in)."""
    owner_only_file(db.path)


def owner_only_file(store: Path) -> None:
    """Let only the owner read the SQLite file ``store`` and its companions."""
    # SQLite's -wal and -shm files hold the same pages: they need it too
    for path in (
        store,
        *(store.with_name(store.name + s) for s in ("-wal", "-shm")),
    ):
        try:
            if path.exists():
                os.chmod(path, path.stat().st_mode & 0o700)
        except OSError as error:
            log.warning("could not make %s private to its owner: %s", path, error)


def describe_config(raw: dict[str, Any]) -> str:
    """A one-line summary of a stored configuration, for error messages."""
    keys = ("variant", "seed", "population", "generations", "query_interval")
    return ", ".join(f"{k}={raw.get(k)!r}" for k in keys)
