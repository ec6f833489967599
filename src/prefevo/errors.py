"""Errors for bad input from outside: config files, CLI arguments, HTTP bodies."""

from __future__ import annotations

import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from pydantic import ValidationError


class ConfigError(ValueError):
    """Bad user input; ``problems`` holds one human-readable line per problem."""

    def __init__(self, problems: Iterable[str]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


class UsageError(Exception):
    """A mistake in how a command was called; the CLI prints it as one line, exit code 2."""


def format_validation_error(error: ValidationError, prefix: str = "") -> list[str]:
    """One line per pydantic error: ``prefix: field.path: message (got value)``.

    A check of the whole config (a model validator, at the top level) names the
    fields it compares in its message; its input, the whole config, is left out."""
    lines = []
    for item in error.errors():
        where = ".".join(str(part) for part in item["loc"]) or "(top level)"
        message = item["msg"]
        if item["type"] == "extra_forbidden":
            message = "unknown field (check the spelling)"
        got = item.get("input")
        quiet = item["type"] in ("missing", "extra_forbidden") or not item["loc"]
        shown = "" if quiet else f" (got {got!r})"
        head = f"{prefix}: " if prefix else ""
        lines.append(f"{head}{where}: {message}{shown}")
    return lines


def read_toml(path: str | Path, kind: str) -> dict[str, Any]:
    """The mapping in a TOML file; a missing, unreadable or invalid ``kind`` file
    ("task", "experiment", "world") is a ConfigError of one line."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError([f"{kind} file {str(path)!r} does not exist"]) from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError([f"{kind} file {str(path)!r} cannot be read: {error}"]) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError([f"{kind} file {str(path)!r} is not valid TOML: {error}"]) from None
