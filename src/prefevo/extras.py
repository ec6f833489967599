"""Optional dependencies: import one, or say in one line which extra installs it.

prefevo's core needs few packages; figures, the web page, Parquet, videos and
symbolic regression are extras (pyproject.toml). A command that needs one fails with
the ``pip install`` line instead of an ImportError's traceback.
"""

from __future__ import annotations

import importlib
from types import ModuleType


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message names the extra."""


def optional_import(module: str, extra: str, purpose: str) -> ModuleType:
    """Import an optional dependency, or fail with the ``pip install`` line to fix it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(
            f"{purpose} needs {module.split('.')[0]}: pip install 'prefevo[{extra}]'"
        ) from None
