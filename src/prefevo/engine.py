"""The engine: the versions that decide a simulated trial's bits, recorded with each trial.

The same seed gives the same result bit for bit only under the same engine. MuJoCo
decides every contact and every step (4.0.1 and 4.1.0 send the shipped reference
controller to different places); numpy and numba decide the sensors and the
controller's arithmetic; scikit-learn trains the user models; the Python minor
version decides which wheels of those run. And the processor does too: numpy picks
its ``tanh`` (the controller, eq. 2) at run time by the SIMD the processor has, and
the choices differ in the last bit. Measured: a stored 6-generation v1 trial
(tests/data/legacy_v1_trials.json) reruns on an AVX2 machine (x86-64 level 3) to a
best dEnd 3e-15 m from what the machine that made it computed (a level 4, AVX-512,
machine: the level 2 and 3 paths both give other bits), and with level 3 switched
off (``NPY_DISABLE_CPU_FEATURES=X86_V3``) 2e-12 m from it; the walk's chaos grows
such differences to metres. So ``simd`` is part of the engine. So each stored trial keeps
:func:`current_engine` as it was when the trial first ran, and a trial, an experiment
or a web session is resumed or extended under another engine only when asked to
(:class:`EngineMismatch`; the flag ``--allow-engine-change`` records the change in
the store).

Two entries are recorded and shown but do not refuse a resume:

* ``control_step``: whether the compiled step (:mod:`prefevo.robot.kernel`) or its
  numpy fallback ran. The two give the same bits by construction, and the tests hold
  them to it; the record says which ran, for the reader.
* ``prefevo``: the code's version, with its commit. It changes with every commit,
  docs-only ones included; the digest tests are what keep a code change from moving
  the bits, so refusing on it would refuse every resume of a long experiment across
  commits and protect nothing the tests do not.

This module imports no engine at import time.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import platform
from collections.abc import Mapping
from typing import Any

#: The entries that decide bits, in the order they are shown; a resume under another
#: value of any of these is refused.
DECIDING = ("mujoco", "numpy", "simd", "numba", "scikit_learn", "python")

#: Recorded and shown, not compared (see the module).
SHOWN_ONLY = ("control_step", "prefevo")

_LABELS = {
    "mujoco": "MuJoCo",
    "numpy": "numpy",
    "simd": "numpy SIMD",
    "numba": "numba",
    "scikit_learn": "scikit-learn",
    "python": "Python",
    "control_step": "control step",
    "prefevo": "prefevo",
}

NOT_RECORDED = "engine not recorded"


@functools.cache
def current_engine() -> dict[str, str]:
    """The versions this process simulates and learns with."""
    from prefevo import code_version
    from prefevo.robot.kernel import fused_kernel

    engine = {
        "mujoco": _version_of("mujoco"),
        "numpy": _version_of("numpy"),
        "simd": numpy_simd(),
        "numba": _version_of("numba"),
        "scikit_learn": _version_of("sklearn"),
        # the minor version picks the wheels; a patch release changes no arithmetic
        "python": ".".join(platform.python_version_tuple()[:2]),
        "control_step": "compiled" if fused_kernel() is not None else "numpy",
        "prefevo": code_version(),
    }
    return engine


def numpy_simd() -> str:
    """The SIMD level numpy dispatches its loops to on this processor: the highest
    x86-64 level (``X86_V3``: AVX2 and FMA; ``X86_V4``: AVX-512) or, elsewhere, the
    extensions found beyond numpy's baseline. What ``NPY_DISABLE_CPU_FEATURES``
    switches off does not count."""
    try:
        from numpy._core._multiarray_umath import (
            __cpu_baseline__,
            __cpu_dispatch__,
            __cpu_features__,
        )
    except ImportError:  # pragma: no cover - numpy's internals moved
        return "unknown"
    found = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]
    levels = [name for name in [*__cpu_baseline__, *found] if name.startswith("X86_V")]
    if levels:
        return max(levels)
    return " ".join(found) or "baseline"


def _version_of(module_name: str) -> str:
    try:
        module = importlib.import_module(module_name)
    except ImportError:
        return "absent"
    return str(getattr(module, "__version__", "unknown"))


def engine_line(engine: Mapping[str, str | None] | None) -> str:
    """One line for people: ``MuJoCo 4.0.1, numpy 2.4.6, ...``; what a store from
    before the record lacks is said so."""
    if not engine or not any(engine.get(key) for key in DECIDING):
        return NOT_RECORDED
    parts = []
    for key in DECIDING:
        value = engine.get(key)
        if value:
            parts.append(f"{_LABELS[key]} {value}")
    step = engine.get("control_step")
    if step:
        parts.append(f"{step} control step")
    line = ", ".join(parts)
    missing = [_LABELS[key] for key in DECIDING if not engine.get(key)]
    if missing:
        line += f" ({', '.join(missing)} not recorded)"
    return line


def engine_differences(recorded: Mapping[str, str | None], current: Mapping[str, str]) -> list[str]:
    """The deciding entries on which ``recorded`` and ``current`` differ, as
    ``MuJoCo 4.0.1 -> 4.1.0``; an entry the record lacks (an older store) is not
    compared."""
    changes = []
    for key in DECIDING:
        then = recorded.get(key)
        if then and then != current.get(key):
            changes.append(f"{_LABELS[key]} {then} -> {current.get(key)}")
    return changes


def mismatch_message(
    what: str, recorded: Mapping[str, str | None], current: Mapping[str, str]
) -> str:
    """The one line that refuses a resume: both engines, and the way on."""
    changes = "; ".join(engine_differences(recorded, current))
    return (
        f"{what} was made under {engine_line(recorded)}, and this environment runs "
        f"another engine ({changes}): its bits would not continue the same search. "
        "Run it in the environment that made it (make test installs the lock), or pass "
        "--allow-engine-change to go on anyway (the change is recorded in the store)"
    )


def cmd_engine(args: argparse.Namespace) -> int:
    """``prefevo engine``: the engine this environment runs."""
    engine = current_engine()
    if args.json:
        print(json.dumps(engine, indent=2, sort_keys=True))
    else:
        print(engine_line(engine))
        print(f"prefevo {engine['prefevo']}")
    return 0


def register(commands: Any) -> None:
    engine = commands.add_parser(
        "engine",
        help="the versions that decide a trial's bits here (MuJoCo, numpy, numba, ...)",
    )
    engine.add_argument("--json", action="store_true", help="one JSON object")
    engine.set_defaults(handler=cmd_engine)
