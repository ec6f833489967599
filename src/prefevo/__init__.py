"""prefevo: evolutionary robotics steered by a fitness function and a user's preferences."""

from __future__ import annotations

import functools
import importlib
import importlib.abc
import importlib.util
import subprocess
import sys
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from importlib.machinery import ModuleSpec
from pathlib import Path
from types import ModuleType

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


class MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Modules that moved, found at their old paths: ``import OLD`` gives the module at its
    new place (the same module object, under both names), with a FutureWarning that names
    the new place. Notebooks and scripts written against an earlier layout keep working;
    a pickle that names an old path loads. Each package lists what moved out of it, in its
    ``__init__`` (:func:`moved_modules`)."""

    def __init__(self) -> None:
        self.moved: dict[str, str] = {}

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
        if fullname not in self.moved:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec: ModuleSpec) -> ModuleType:
        new = self.moved[spec.name]
        warnings.warn(
            f"{spec.name} moved to {new}: import it from there",
            FutureWarning,
            stacklevel=2,  # the line that imported: warnings skips the import system's frames
        )
        module = importlib.import_module(new)
        spec.loader_state = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        # the import system gave the module the old path's spec: it keeps its own
        alias = module.__spec__
        if alias is not None and isinstance(alias.loader_state, ModuleSpec):
            module.__spec__ = alias.loader_state


_FINDER = MovedModules()


def moved_modules(package: str, moves: Mapping[str, str]) -> None:
    """Let ``package.OLD`` import the module at ``moves[OLD]``, a full module path."""
    _FINDER.moved.update({f"{package}.{old}": new for old, new in moves.items()})
    if _FINDER not in sys.meta_path:
        sys.meta_path.append(_FINDER)  # after the real finders: a module that exists wins


def names_of(package: str, module: str, names: Iterable[str]) -> Callable[[str], object]:
    """A package's ``__getattr__`` (PEP 562) giving ``names`` from ``module``, imported on
    first use: a package that took a module's place gives that module's names, and
    importing one of its light modules does not import the heavy one."""
    given = frozenset(names)

    def __getattr__(name: str) -> object:
        if name in given:
            return getattr(importlib.import_module(module), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
