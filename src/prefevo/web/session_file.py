"""The session's file: its meta checked (or written, for a new file), its secret, and
its permissions.

A new session file gets the trial's configuration, a salt (for the left/right order
of the pairs), a random ``web_secret`` the server's token and CSRF token are derived
from (:func:`prefevo.web.app.session_tokens`, so that a tab opened on the session
keeps working when the same file is served again), and the checkpoint the search
starts from. The file is therefore made readable by its owner only.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import time
from typing import Any

from prefevo import files
from prefevo.config import TrialConfig
from prefevo.trial import Trial
from prefevo.web.db import Checkpoint, SessionDB, SessionDBError
from prefevo.web.human import HumanUser

log = logging.getLogger(__name__)

SESSION_FORMAT = files.SESSION_FORMAT
#: The meta key of the secret the server's tokens are derived from.
SECRET_KEY = "web_secret"


def open_session_file(db: SessionDB, config: TrialConfig) -> tuple[str, str]:
    """Check or create the session's meta; returns (salt, web secret).

    Raises SessionDBError if the file is not a session, or holds another configuration.
    """
    meta = db.meta()
    config_json = json.dumps(config.model_dump(mode="json"), sort_keys=True)
    if not meta:
        # before anything secret is written, so that no copy of it is ever readable
        _owner_only(db)
        salt = secrets.token_hex(16)
        secret = secrets.token_hex(32)
        db.init_meta(
            {
                "format": SESSION_FORMAT,
                "config_json": config_json,
                "salt": salt,
                SECRET_KEY: secret,
                "created": repr(time.time()),
            }
        )
        trial = Trial(config, user=HumanUser(None))
        start = Checkpoint(0, 0, trial.checkpoint())
        db.put_progress([], [start], config.query_interval)
        return salt, secret
    if meta.get("format") != SESSION_FORMAT or "config_json" not in meta:
        raise SessionDBError(f"{str(db.path)!r} is not a prefevo web session")
    if meta["config_json"] != config_json:
        raise SessionDBError(
            f"{str(db.path)!r} holds a session with another configuration: "
            f"{describe_config(json.loads(meta['config_json']))}"
        )
    if SECRET_KEY in meta:
        return meta["salt"], meta[SECRET_KEY]
    # a file made before sessions kept a secret: give it one now, kept from here on
    _owner_only(db)
    return meta["salt"], db.meta_setdefault(SECRET_KEY, secrets.token_hex(32))


def _owner_only(db: SessionDB) -> None:
    """Let only the file's owner read the session (its secret lets one in)."""
    # SQLite's -wal and -shm files hold the same pages: they need it too
    for path in (
        db.path,
        *(db.path.with_name(db.path.name + s) for s in ("-wal", "-shm")),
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
