"""prefevo: evolutionary robotics steered by a fitness function and a user's preferences."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

__version__ = "0.1.0"


@functools.cache
def code_version() -> str:
    """The version of the code that runs, stored with every trial's result.

    The package version alone names a release, not the code: from a git checkout of
    prefevo (an editable install, CI) it is followed by the commit, and ``.dirty``
    where the checkout has uncommitted changes, e.g. ``0.1.0+g3a5885d1f2c4.dirty``.
    """
    root = Path(__file__).resolve().parents[2]
    if not (root / "pyproject.toml").is_file() or not (root / ".git").exists():
        return __version__  # an installed wheel, or a copy without its history

    def git(*args: str) -> str:
        done = subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10
        )
        if done.returncode != 0:
            raise OSError(done.stderr.strip())
        return done.stdout.strip()

    try:
        commit = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return __version__  # no git on this machine
    return f"{__version__}+g{commit}" + (".dirty" if dirty else "")
