"""Optional dependencies: import one, or say in one line which extra installs it.

prefevo's core needs few packages; figures, the web page, Parquet, videos and
symbolic regression are extras (pyproject.toml). A command that needs one fails with
the ``pip install`` line instead of an ImportError's traceback.
"""

from __future__ import annotations

import importlib
import importlib.util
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


def require(module: str, extra: str, purpose: str) -> None:
    """Fail now, with :func:`optional_import`'s line, if ``module`` is not installed.

    Checked before a command writes anything (a store, a trial), so that a missing
    extra changes nothing; finding the module's spec does not import it."""
    if importlib.util.find_spec(module) is None:
        raise MissingExtraError(f"{purpose} needs {module}: pip install 'prefevo[{extra}]'")
