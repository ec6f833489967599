"""What a path on disk is, found out before anything touches it.

A researcher's results database is the one thing prefevo must never harm. So every
command asks here first, and refuses with one line naming what it found and what it
wanted, *before* it creates, migrates or switches anything:

* :func:`identify` reads a database file without writing it: missing, a folder,
  unreadable, empty, not SQLite, damaged (``PRAGMA quick_check``), a prefevo results
  store of some schema version, a session file of an earlier ``prefevo serve`` (its
  own schema, before sessions were trials of a results store), or another program's SQLite.
* :func:`database_problem` turns that into the refusal for what a command wants
  (a results store, to read or to write; an earlier session file, to convert it), or
  ``None``.
* :func:`connect_readonly` opens a database for reading without leaving ``-wal`` or
  ``-shm`` files behind.
* :func:`output_file_problem` and :func:`output_folder_problem` check an output path
  before long work starts, so that work never ends in a lost result because of a path.

This module imports nothing heavy: the CLI calls it before importing the engines.
"""

from __future__ import annotations

import os
import sqlite3
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Literal
from urllib.parse import quote

from prefevo.errors import UsageError

SQLITE_HEADER = b"SQLite format 3\x00"

#: The schema version of the results store this prefevo writes (version 2 added
#: the ``web_*`` tables of a person's sessions, version 3 the engine each trial ran
#: under, version 4 the held-out outcomes, version 5 a crowd's members:
#: :mod:`prefevo.store.schema`).
RESULTS_SCHEMA_VERSION = 5

#: Every schema version this prefevo reads; a writer migrates an older store to
#: :data:`RESULTS_SCHEMA_VERSION` when it opens it (a reader never writes).
READABLE_RESULTS_VERSIONS = (1, 2, 3, 4, 5)

#: The ``format`` a session file of an earlier ``prefevo serve`` recorded in its own
#: ``meta`` table (sessions are now trials of a results store; such a file is converted
#: by :data:`CONVERT_HINT`).
SESSION_FORMAT = "1"

#: How an earlier ``prefevo serve`` session file becomes a results store.
CONVERT_HINT = "convert it with: prefevo serve --convert {path} --db NEW.db"

Want = Literal["results", "session"]

_WANTED = {
    "results": "prefevo results store",
    "session": "session file of an earlier prefevo serve",
}


class Kind(Enum):
    MISSING = "missing"
    FOLDER = "a folder"
    UNREADABLE = "unreadable"
    EMPTY = "an empty file"
    NOT_SQLITE = "not a SQLite database"
    DAMAGED = "a damaged SQLite database"
    BLANK = "a SQLite database with no tables"
    RESULTS = "a prefevo results store"
    SESSION = "a session file of an earlier prefevo serve"
    FOREIGN = "another program's SQLite database"


@dataclass(frozen=True)
class Identity:
    kind: Kind
    schema_version: int | None = None
    """For a results store: the schema version recorded in its ``meta`` table."""
    detail: str = ""
    """What was found, in words (the tables of a foreign database, SQLite's message)."""


def _uri(path: Path, immutable: bool) -> str:
    flags = "mode=ro&immutable=1" if immutable else "mode=ro"
    return f"file:{quote(str(path.resolve()))}?{flags}"


def connect_readonly(path: str | Path) -> sqlite3.Connection:
    """A read-only connection that leaves no ``-wal``/``-shm`` files behind.

    SQLite's ``mode=ro`` on a database in WAL mode creates both files and, being
    read-only, cannot remove them when it closes. Where no ``-wal`` file exists (or
    an empty one), every committed page is in the main file, so the connection opens
    it as immutable: no locks, no side files. Where a ``-wal`` holds commits, a writer
    is running (``prefevo report`` during an experiment) and the files are its: then
    ``mode=ro`` reads the writer's latest commits. (An immutable reader that a writer
    checkpoints under may see a torn page and stop with an error; it never writes.)
    """
    path = Path(path)
    wal = path.with_name(path.name + "-wal")
    # an empty -wal holds no commits: what a reader killed before it could clean up
    # leaves behind, or a writer that has not written yet
    quiet = not wal.exists() or wal.stat().st_size == 0
    return sqlite3.connect(_uri(path, immutable=quiet), uri=True, timeout=30.0)


def identify(path: str | Path, check_integrity: bool = True) -> Identity:
    """What ``path`` is, read without writing anything."""
    path = Path(path)
    if not path.exists():
        return Identity(Kind.MISSING)
    if path.is_dir():
        return Identity(Kind.FOLDER)
    try:
        with path.open("rb") as handle:
            header = handle.read(len(SQLITE_HEADER))
    except OSError as error:
        return Identity(Kind.UNREADABLE, detail=error.strerror or str(error))
    if not header:
        return Identity(Kind.EMPTY)
    if header != SQLITE_HEADER:
        return Identity(Kind.NOT_SQLITE)
    try:
        db = connect_readonly(path)
    except sqlite3.Error as error:
        return Identity(Kind.UNREADABLE, detail=str(error))
    try:
        if check_integrity:
            verdict = [row[0] for row in db.execute("PRAGMA quick_check(3)")]
            if verdict != ["ok"]:
                lines = " ".join(str(v) for v in verdict).splitlines()
                found = [line.strip() for line in lines if line.strip() and "***" not in line]
                return Identity(Kind.DAMAGED, detail="; ".join(found))
        tables = {row[0] for row in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not tables:
            return Identity(Kind.BLANK)
        meta: dict[str, str] = {}
        if "meta" in tables:
            try:
                meta = {str(k): str(v) for k, v in db.execute("SELECT key, value FROM meta")}
            except sqlite3.Error:
                meta = {}
        if {"experiments", "trials"} <= tables and "schema_version" in meta:
            try:
                version = int(meta["schema_version"])
            except ValueError:
                return Identity(Kind.FOREIGN, detail="its schema version is not a number")
            return Identity(Kind.RESULTS, schema_version=version)
        if "answers" in tables and (meta.get("format") == SESSION_FORMAT or not meta):
            return Identity(Kind.SESSION)
        return Identity(Kind.FOREIGN, detail="its tables: " + ", ".join(sorted(tables)))
    except sqlite3.DatabaseError as error:
        return Identity(Kind.DAMAGED, detail=str(error))
    finally:
        db.close()


def database_problem(path: str | Path, want: Want, write: bool) -> str | None:
    """Why ``path`` cannot be used as the ``want`` database of a command that reads it
    (``write=False``) or writes it; ``None`` where it can. A missing file is fine for
    a writer whose folder can be made; a blank SQLite file is fine for a writer too."""
    shown = repr(str(path))
    wanted = _WANTED[want]
    found = identify(path)
    kind = found.kind
    if kind is Kind.MISSING:
        if not write:
            return f"{shown} does not exist"
        return _creatable_problem(Path(path), "file")
    if kind is Kind.FOLDER:
        return f"{shown} is a folder, not a {wanted}"
    if kind is Kind.UNREADABLE:
        return f"{shown} cannot be read: {found.detail}"
    if kind is Kind.DAMAGED:
        return f"{shown} is a damaged SQLite database ({found.detail}); restore it from a copy"
    usable = (
        (kind is Kind.RESULTS and want == "results")
        or (kind is Kind.SESSION and want == "session")
        or (kind is Kind.BLANK and write)
    )
    if not usable:
        if kind is Kind.RESULTS:
            return (
                f"{shown} is a prefevo results store already, not a {wanted}; "
                "prefevo serve --db serves it as it is"
            )
        if kind is Kind.SESSION:
            return (
                f"{shown} is a session file of an earlier prefevo serve (a person's "
                "answers, in a schema of its own), not a prefevo results store; "
                + CONVERT_HINT.format(path=shown)
            )
        detail = f" ({found.detail})" if found.detail else ""
        return f"{shown} is {kind.value}{detail}, not a {wanted}; give another path"
    version = found.schema_version
    if kind is Kind.RESULTS and version not in READABLE_RESULTS_VERSIONS:
        newer = version is not None and version > RESULTS_SCHEMA_VERSION
        return (
            f"{shown} is a prefevo results store of schema version {version}, "
            + ("newer than this prefevo" if newer else "unknown to this prefevo")
            + f" (it reads versions {', '.join(map(str, READABLE_RESULTS_VERSIONS))})"
            + ("; upgrade prefevo to use it" if newer else "")
        )
    if write:
        return _writable_problem(Path(path))
    return None


def _writable_problem(path: Path) -> str | None:
    """An existing database is written in place, with its journal beside it."""
    if _read_only(path):
        return f"{str(path)!r} is read-only"
    folder = path.resolve().parent
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"the folder of {str(path)!r} is not writable (SQLite keeps its journal there)"
    return None


def _read_only(path: Path) -> bool:
    """No write permission, or no write bit at all: a file its owner made read-only
    stays untouched even for a user (root) whom the system would let write it."""
    return not os.access(path, os.W_OK) or not path.stat().st_mode & 0o222


def _creatable_problem(path: Path, what: str) -> str | None:
    """Whether a missing ``path`` can be created: its nearest existing ancestor must be
    a writable folder (the folders between are made when the work starts)."""
    ancestor = path.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        return f"cannot create the {what} {str(path)!r}: {str(ancestor)!r} is a file, not a folder"
    if not os.access(ancestor, os.W_OK | os.X_OK):
        return f"cannot create the {what} {str(path)!r}: {str(ancestor)!r} is not writable"
    return None


def output_file_problem(path: str | Path) -> str | None:
    """Why an output file (a figure, a video, a JSON table) cannot be written at
    ``path``; ``None`` where it can. An existing file is overwritten."""
    path = Path(path)
    if path.is_dir():
        return f"{str(path)!r} is a folder, not a file to write"
    if path.exists():
        if _read_only(path):
            return f"{str(path)!r} is read-only"
        return None
    return _creatable_problem(path, "file")


def output_folder_problem(path: str | Path) -> str | None:
    """Why an output folder cannot be used at ``path`` (made if missing)."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            return f"{str(path)!r} is a file, not a folder for the output"
        if not os.access(path, os.W_OK | os.X_OK):
            return f"the folder {str(path)!r} is not writable"
        return None
    return _creatable_problem(path, "folder")


def require_output_file(path: str | Path) -> None:
    """:func:`output_file_problem` as the CLI's one-line refusal."""
    problem = output_file_problem(path)
    if problem is not None:
        raise UsageError(problem)


def require_output_folder(path: str | Path) -> None:
    """:func:`output_folder_problem` as the CLI's one-line refusal."""
    problem = output_folder_problem(path)
    if problem is not None:
        raise UsageError(problem)
