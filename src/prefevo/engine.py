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
such differences to metres. So ``simd`` is part of the engine.

The BLAS library is too, for a trial that learns: training a user model runs matrix
products through OpenBLAS (numpy's and scipy's), and OpenBLAS picks its kernel for
the processor at run time, or takes the one ``OPENBLAS_CORETYPE`` names. Measured
(``make test-engines``): a v1 FS-PPL trial with the 6-3-1 network trained under the
Haswell kernel ends with other bits than under SkylakeX, on the same processor and
the same numpy SIMD level, while FS trials and trials with the oracle user model give
the same bits under every kernel: they multiply no matrices through BLAS. So ``blas``
decides only a trial whose user model learns (:func:`learns`), and a resume is
refused on it only there. So each stored trial keeps
:func:`current_engine` as it was when the trial first ran, and a trial, an experiment
or a web session is resumed or extended under another engine only when asked to
(:class:`EngineMismatch`; the flag ``--allow-engine-change`` records the change in
the store).

Four entries are recorded and shown but do not refuse a resume:

* ``control_step``: whether the compiled step (:mod:`prefevo.robot.kernel`) or its
  numpy fallback ran. The two give the same bits by construction, and the tests hold
  them to it; the record says which ran, for the reader.
* ``prefevo``: the code's version, with its commit. It changes with every commit,
  docs-only ones included; the digest tests are what keep a code change from moving
  the bits, so refusing on it would refuse every resume of a long experiment across
  commits and protect nothing the tests do not.
* ``cma`` and ``ribs``: the versions of CMA-ES's and the quality-diversity searches'
  libraries (extras ``search`` and ``qd``; "absent" without them). They decide the
  bits of the trials that search with them only, and the lock pins them; stores
  written before them lack them, so a resume compares them with nothing.

This module imports no engine at import time.
"""

from __future__ import annotations

import functools
import importlib
import platform
from collections.abc import Mapping

#: The entries that decide bits, in the order they are shown; a resume under another
#: value of any of these is refused.
DECIDING = ("mujoco", "numpy", "simd", "numba", "scikit_learn", "python", "blas")

#: The deciding entries that decide only a trial that learns a user model (see the
#: module): a trial that learns nothing is compared on the others.
LEARNING_ONLY = ("blas",)

#: Recorded and shown, not compared (see the module).
SHOWN_ONLY = ("control_step", "prefevo", "cma", "ribs")

ENGINE_LABELS = {
    "mujoco": "MuJoCo",
    "numpy": "numpy",
    "simd": "numpy SIMD",
    "numba": "numba",
    "scikit_learn": "scikit-learn",
    "python": "Python",
    "blas": "BLAS",
    "control_step": "control step",
    "prefevo": "prefevo",
    "cma": "cma",
    "ribs": "pyribs",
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
        "blas": blas_kernels(),
        "control_step": "compiled" if fused_kernel() is not None else "numpy",
        "prefevo": code_version(),
        # the searches' libraries (extras search and qd): they decide the bits of the
        # trials that use them only, and are named, not compared ("absent" without them)
        "cma": _version_of("cma"),
        "ribs": _version_of("ribs"),
    }
    return engine


#: What ``NPY_DISABLE_CPU_FEATURES`` switches off to hold numpy at each x86-64 level, on a
#: processor at that level or above (numpy can switch levels off, never on).
SIMD_OFF = {
    "X86_V4": "",
    "X86_V3": "X86_V4 AVX512_ICL AVX512_SPR",
    "X86_V2": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
}


def emulating(recorded: Mapping[str, str | None], current: Mapping[str, str | None]) -> str:
    """The setting that makes this processor run numpy at the ``recorded`` engine's SIMD
    level, where that level is below this one (``NPY_DISABLE_CPU_FEATURES="..."``), else
    the empty string: the one way on from a mismatch that keeps the bits."""
    then, now = recorded.get("simd"), current.get("simd")
    if then in SIMD_OFF and now in SIMD_OFF and then < now:
        return f'NPY_DISABLE_CPU_FEATURES="{SIMD_OFF[then]}"'
    return ""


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


def blas_kernels() -> str:
    """numpy's and scipy's BLAS as threadpoolctl finds them loaded: library, version
    and the kernel it runs (``OpenBLAS 0.3.31 SkylakeX (numpy) + OpenBLAS 0.3.30
    SkylakeX (scipy)``). scipy's is loaded here if it is not yet, so that the record does not
    depend on what the process happened to import before."""
    try:
        import scipy.linalg  # noqa: F401  (loads scipy's BLAS)
        from threadpoolctl import threadpool_info
    except ImportError:
        return "unknown"
    parts = []
    for owner in ("numpy", "scipy"):
        for library in threadpool_info():
            if library.get("user_api") != "blas":
                continue
            if f"{owner}.libs" not in library.get("filepath", "") and (
                f"/{owner}/" not in library.get("filepath", "")
            ):
                continue
            name = {"openblas": "OpenBLAS", "mkl": "MKL", "blis": "BLIS"}.get(
                library.get("internal_api", ""), library.get("internal_api", "BLAS")
            )
            kernel = library.get("architecture") or "kernel unknown"
            parts.append(f"{name} {library.get('version')} {kernel} ({owner})")
            break
    return " + ".join(parts) or "unknown"


def learns(variant_name: str, user_model: str) -> bool:
    """Whether a trial of this variant and user-model condition trains a model on its
    user's answers, so that the BLAS kernel decides its bits (the module)."""
    from prefevo.variants import variant
    from prefevo.vocabulary import LEARNED_CONDITIONS

    return variant(variant_name).uses_user and user_model in LEARNED_CONDITIONS


def deciding_for(learning: bool) -> tuple[str, ...]:
    """The entries that decide the bits of a trial that learns (all of
    :data:`DECIDING`) or of one that does not (all but :data:`LEARNING_ONLY`)."""
    return DECIDING if learning else tuple(k for k in DECIDING if k not in LEARNING_ONLY)


def _version_of(module_name: str) -> str:
    try:
        module = importlib.import_module(module_name)
    except ImportError:
        return "absent"
    return str(getattr(module, "__version__", "unknown"))


def engine_line(engine: Mapping[str, str | None] | None, keys: tuple[str, ...] = DECIDING) -> str:
    """One line for people: ``MuJoCo 4.0.1, numpy 2.4.6, ...``; what a store from
    before the record lacks is said so. ``keys``: the deciding entries to name (those
    of a result that trains no model leave out the BLAS library: :func:`deciding_for`)."""
    if not engine or not any(engine.get(key) for key in keys):
        return NOT_RECORDED
    parts = []
    for key in keys:
        value = engine.get(key)
        if value:
            parts.append(f"{ENGINE_LABELS[key]} {value}")
    step = engine.get("control_step")
    if step:
        parts.append(f"{step} control step")
    line = ", ".join(parts)
    missing = [ENGINE_LABELS[key] for key in keys if not engine.get(key)]
    if missing:
        line += f" ({', '.join(missing)} not recorded)"
    return line


def engine_differences(
    recorded: Mapping[str, str | None],
    current: Mapping[str, str | None],
    *,
    learning: bool = True,
) -> list[str]:
    """The deciding entries on which ``recorded`` and ``current`` differ, as
    ``MuJoCo 4.0.1 -> 4.1.0``; an entry the record lacks (an older store) is not
    compared, nor, where ``learning`` is false (a trial that trains no user model),
    the BLAS library."""
    changes = []
    for key in deciding_for(learning):
        then = recorded.get(key)
        if then and then != current.get(key):
            changes.append(f"{ENGINE_LABELS[key]} {then} -> {current.get(key)}")
    return changes


def mismatch_message(
    what: str,
    recorded: Mapping[str, str | None],
    current: Mapping[str, str],
    *,
    learning: bool = True,
) -> str:
    """The one line that refuses a resume: both engines, and the way on."""
    differences = engine_differences(recorded, current, learning=learning)
    setting = emulating(recorded, current)
    only_simd = setting and all(d.startswith(ENGINE_LABELS["simd"]) for d in differences)
    way_on = (
        f"Run it with {setting} set, which holds this processor's numpy at the level that made it"
        if only_simd
        else "Run it in the environment that made it (make test installs the lock)"
    )
    return (
        f"{what} was made under {engine_line(recorded)}, and this environment runs "
        f"another engine ({'; '.join(differences)}): its bits would not continue the same "
        f"search. {way_on}, or pass --allow-engine-change to go on anyway (the change is "
        "recorded in the store)"
    )
