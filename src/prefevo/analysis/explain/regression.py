"""Symbolic regression with + - * / (section 4.1): arrays in, a Pareto front out.

The paper gives Eureqa the tuples ``(s1, ..., s6, o)`` with only + - * / allowed,
and reads its Pareto front of error against size (Fig. 4b, Table 1). Eureqa is
closed; we use pyoperon, a maintained open-source engine that evolves the same kind
of front (NSGA-II on r^2 and expression length). pyoperon is an optional extra
(``prefevo[explain]``), imported where the search runs.

Determinism: the search runs on one thread with a seed and a budget in generations,
so the same data, seed and budget give the same front bit for bit. A wall-clock cap
(``seconds``) stops the search wherever the machine has got to, which differs from
run to run: it trades determinism for a bounded run time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import numpy as np

from prefevo.analysis.explain.expressions import (
    PRECEDENCE,
    Expr,
    display_number,
    evaluate_expression,
    round_constants,
    simplify,
    size,
    to_string,
)
from prefevo.errors import UsageError
from prefevo.search.pareto import non_dominated

SYMBOLS = "add,sub,mul,div,constant,variable"
"""Section 4.1: only the four algebraic operators + - * /, constants and sensors."""


@dataclass(frozen=True)
class RegressionConfig:
    """The symbolic regression's budget and search settings."""

    generations: int = 200
    """Generations of the search in all: the deterministic budget."""
    population_size: int = 1000
    progress_every: int = 10
    """Generations between two progress records (Fig. 4a); the search runs in chunks
    of this many generations, each continuing from the last (pyoperon's warm start)."""
    max_length: int = 40
    """Longest expression (nodes) the search may build; Table 1's longest is 22."""
    max_depth: int = 12
    local_iterations: int = 5
    """Levenberg-Marquardt steps that tune each expression's constants."""
    seed: int = 0
    seconds: float | None = None
    """Optional wall-clock cap; the run is then no longer deterministic."""

    def __post_init__(self) -> None:
        for name in ("generations", "population_size", "progress_every", "max_length"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(self.max_depth, int) or self.max_depth < 2:
            raise ValueError(f"max_depth must be an integer >= 2, got {self.max_depth!r}")
        if not isinstance(self.local_iterations, int) or self.local_iterations < 0:
            raise ValueError(f"local_iterations must be >= 0, got {self.local_iterations!r}")
        if not isinstance(self.seed, int) or not 0 <= self.seed < 2**63:
            raise ValueError(f"seed must be an integer in [0, 2**63), got {self.seed!r}")
        if self.seconds is not None and not (self.seconds > 0 and math.isfinite(self.seconds)):
            raise ValueError(f"seconds must be positive, got {self.seconds!r}")


DEFAULT_REGRESSION = RegressionConfig()
"""The settings :func:`symbolic_regression` and ``explain`` use unless told otherwise."""


def from_operon(tree: Any, names_by_hash: dict[int, str]) -> Expr:
    """Convert a pyoperon Tree (postfix nodes; variables carry a weight) to an Expr."""
    nodes = list(tree.Nodes)

    def build(index: int) -> Expr:
        node = nodes[index]
        if node.IsConstant:
            return ("c", float(node.Value))
        if node.IsVariable:
            name = names_by_hash[node.HashValue]
            weight = float(node.Value)
            return ("v", name) if weight == 1.0 else ("*", ("c", weight), ("v", name))
        children = [build(i) for i in tree.Indices(index)]
        op = node.Name
        if op not in PRECEDENCE:
            raise ValueError(f"symbolic regression returned an unexpected node {op!r}")
        if len(children) == 1:  # operon's unary forms: -x and 1/x
            return ("neg", children[0]) if op == "-" else (op, ("c", 1.0), children[0])
        out = children[0]
        for child in children[1:]:
            out = (op, out, child)
        return out

    return build(len(nodes) - 1)


@dataclass(frozen=True)
class FrontModel:
    """One model of the Pareto front: a row of Table 1."""

    size: int
    """Operators and operands of :attr:`expression`."""
    r2: float
    """Variation of o explained by the (unrounded) model on the data."""
    expression: str
    """The model with three significant digits, e.g. ``0.83 - s5``."""
    exact: str
    """The same model at full precision; evaluable with numpy arrays s1, s2, ..."""

    @property
    def equation(self) -> str:
        return f"o = {self.expression}"


@dataclass(frozen=True)
class ProgressPoint:
    """The search's state after some generations (Fig. 4a)."""

    generation: int
    seconds: float
    best_r2: float
    """r^2 of the most accurate model found so far."""
    front_size: int
    """Models on the front so far."""


@dataclass
class Regression:
    """Result of :func:`symbolic_regression`."""

    front: list[FrontModel]
    """Non-dominated models, by size (smallest first); r^2 rises with size."""
    progress: list[ProgressPoint]
    names: tuple[str, ...]
    generations: int
    """Generations actually run (fewer than asked when ``seconds`` ran out)."""
    seconds: float
    engine: str
    deterministic: bool


def r_squared(y: np.ndarray, prediction: np.ndarray) -> float:
    """Coefficient of determination, 1 - SS_res / SS_tot; -inf for non-finite predictions."""
    prediction = np.asarray(prediction, dtype=np.float64)
    if prediction.shape != y.shape or not np.isfinite(prediction).all():
        return -math.inf
    total = float(np.sum((y - y.mean()) ** 2))
    return 1.0 - float(np.sum((y - prediction) ** 2)) / total


def pareto_front(models: Sequence[FrontModel]) -> list[FrontModel]:
    """The models no other model beats in both size (smaller) and r^2 (larger), by size.

    Of models with equal size and r^2, the first is kept.
    """
    usable = [m for m in models if math.isfinite(m.r2)]
    if not usable:
        return []
    objectives = np.array([[m.r2, -m.size] for m in usable], dtype=np.float64)
    keep = non_dominated(objectives)
    front: list[FrontModel] = []
    seen: set[tuple[int, float]] = set()
    for model, kept in zip(usable, keep, strict=True):
        if kept and (model.size, model.r2) not in seen:
            seen.add((model.size, model.r2))
            front.append(model)
    return sorted(front, key=lambda m: (m.size, m.r2))


def _front_model(e: Expr, inputs: np.ndarray, y: np.ndarray, names: Sequence[str]) -> FrontModel:
    exact = simplify(e)
    # an offset of 1e-4 of the output's size is invisible at three digits
    negligible = 1e-4 * float(np.abs(y).max())
    shown = simplify(round_constants(exact, negligible=negligible))
    return FrontModel(
        size=size(shown),
        r2=r_squared(y, evaluate_expression(exact, inputs, names)),
        expression=to_string(shown, display_number),
        exact=to_string(exact),
    )


def require_pyoperon() -> Any:
    try:
        from pyoperon.sklearn import SymbolicRegressor
    except ImportError:
        raise UsageError(
            "symbolic regression needs pyoperon: pip install 'prefevo[explain]'"
        ) from None
    return SymbolicRegressor


def symbolic_regression(
    inputs: np.ndarray,
    outputs: np.ndarray,
    names: Sequence[str],
    config: RegressionConfig = DEFAULT_REGRESSION,
    on_progress: Callable[[ProgressPoint], None] | None = None,
) -> Regression:
    """Evolve expressions in + - * / for ``outputs ~ f(inputs)``: the front of Fig. 4b.

    Args:
        inputs: ``(n, d)`` finite values, columns named ``names``.
        outputs: ``(n,)`` targets (the user model's output o); must not be constant.
        config: budget and settings; deterministic unless ``config.seconds`` is set.
        on_progress: called after each chunk of ``config.progress_every`` generations.

    The search (NSGA-II on r^2 and length) runs in chunks that continue from one
    another; after each, its front is merged into the front so far, so the recorded
    progress never goes back. The constant model ``o = mean(o)`` (size 1, r^2 0) is
    always on the front, as in Table 1's first row.
    """
    regressor_class = require_pyoperon()
    import pyoperon

    x = np.asarray(inputs, dtype=np.float64)
    y = np.asarray(outputs, dtype=np.float64)
    names = tuple(names)
    if x.ndim != 2 or y.shape != (x.shape[0],) or x.shape[0] < 2:
        raise ValueError(
            f"need (n, d) inputs and (n,) outputs with n >= 2, got {x.shape}, {y.shape}"
        )
    if len(names) != x.shape[1]:
        raise ValueError(f"{len(names)} names for {x.shape[1]} input columns")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("inputs and outputs must be finite")
    if float(np.ptp(y)) <= 1e-12 * max(1.0, float(np.abs(y).max())):
        raise ValueError(
            f"the output is the same ({y[0]:.6g}) for every row: there is nothing to explain"
        )
    chunks = math.ceil(config.generations / config.progress_every)
    seeds = np.random.SeedSequence(config.seed).generate_state(chunks, np.uint64)
    regressor = regressor_class(
        allowed_symbols=SYMBOLS,
        objectives=["r2", "length"],
        population_size=config.population_size,
        max_length=config.max_length,
        max_depth=config.max_depth,
        optimizer_iterations=config.local_iterations,
        max_evaluations=2**62,  # the budget is generations (or seconds), never evaluations
        n_threads=1,  # one thread: the same seed gives the same front
        warm_start=True,
    )
    constant = _front_model(("c", float(y.mean())), x, y, names)
    front = [constant]
    # the first point is the constant model, before the search: r^2 = 0
    progress = [ProgressPoint(generation=0, seconds=0.0, best_r2=constant.r2, front_size=1)]
    start = time.perf_counter()
    done = 0
    for chunk in range(chunks):
        generations = min(config.progress_every, config.generations - done)
        params: dict[str, Any] = {"generations": generations, "random_state": int(seeds[chunk])}
        if config.seconds is not None:
            left = config.seconds - (time.perf_counter() - start)
            if left <= 0:
                break
            params["max_time"] = max(1, math.ceil(left))
        regressor.set_params(**params)
        regressor.fit(x, y)
        names_by_hash = {h: names[i] for i, h in enumerate(regressor.variables_)}
        found = []
        for solution in regressor.pareto_front_:
            try:
                found.append(
                    _front_model(from_operon(solution["tree"], names_by_hash), x, y, names)
                )
            except (ValueError, KeyError):
                continue  # a node outside + - * / cannot occur with SYMBOLS; skip it if it does
        front = pareto_front(front + found)
        done += generations
        point = ProgressPoint(
            generation=done,
            seconds=time.perf_counter() - start,
            best_r2=max(m.r2 for m in front),
            front_size=len(front),
        )
        progress.append(point)
        if on_progress is not None:
            on_progress(point)
    return Regression(
        front=front,
        progress=progress,
        names=names,
        generations=done,
        seconds=time.perf_counter() - start,
        engine=f"pyoperon {getattr(pyoperon, '__version__', _version('pyoperon'))}",
        deterministic=config.seconds is None,
    )


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"
