"""What did a trained user model learn? Symbolic regression of its output (section 4.1).

The paper takes the user model of a successful FS-PPL trial and 200 policies drawn
at random from the trial's later generations, re-runs each policy, records the six
sensor values at T/2 and the model's output o, and gives the 200 tuples
``(s1, ..., s6, o)`` to Eureqa with only + - * / allowed. Eureqa's Pareto front of
error against size (Fig. 4b, Table 1) then says which sensor combinations the model
rewards. Eureqa is closed; we use pyoperon, a maintained open-source engine that
evolves the same kind of front (NSGA-II on r^2 and expression length).

Sensor names (ours, in ``prefevo.robot.model.PHOTO_BODIES`` order; the paper labels
its legs differently): s1 torso, s2 front_left, s3 front_right, s4 back_right,
s5 back_left photosensors, s6 compass, all at T/2. A PPL model also sees the six at
T, named s7..s12 in the same order.

Determinism: the search runs on one thread with a seed and a budget in generations,
so the same trial, seed and budget give the same front bit for bit. A wall-clock
cap (``seconds``) stops the search wherever the machine has got to, which differs
from run to run: it trades determinism for a bounded run time.

:func:`symbolic_regression` is the engine-facing core (arrays in, front out), and
:func:`explain_trial` the whole section 4.1 procedure on a stored trial.
"""

from __future__ import annotations

import csv
import math
import pickle
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prefevo.errors import UsageError
from prefevo.search.pareto import non_dominated
from prefevo.store import Store, StoreError

SYMBOLS = "add,sub,mul,div,constant,variable"
"""Section 4.1: only the four algebraic operators + - * /, constants and sensors."""
HALF_NAMES = ("s1", "s2", "s3", "s4", "s5", "s6")
"""FS-PPL's inputs at T/2: torso, front_left, front_right, back_right, back_left, compass."""
HALF_AND_END_NAMES = HALF_NAMES + ("s7", "s8", "s9", "s10", "s11", "s12")
"""PPL's inputs: s1..s6 at T/2, then the same six sensors at T as s7..s12."""
SENSOR_MEANINGS = {
    "s1": "torso photosensor",
    "s2": "front-left leg photosensor",
    "s3": "front-right leg photosensor",
    "s4": "back-right leg photosensor",
    "s5": "back-left leg photosensor",
    "s6": "compass",
}


# --- configuration -----------------------------------------------------------------------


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


# --- expressions ---------------------------------------------------------------------------

# An expression is a small tuple tree: ("c", value), ("v", name), ("neg", e) or
# (op, left, right) with op in + - * /. Operon's trees are converted to these and
# simplified so that the front reads like Table 1 ("0.83 - s5").
Expr = tuple[Any, ...]
_PRECEDENCE = {"+": 1, "-": 1, "*": 2, "/": 2}


def _apply(op: str, a: float, b: float) -> float:
    if op == "+":
        return a + b
    if op == "-":
        return a - b
    if op == "*":
        return a * b
    return a / b  # never called with b == 0: such a quotient is left unfolded


def _coefficient(e: Expr) -> tuple[float, Expr]:
    """``e`` as ``k * rest`` with the constant factor k pulled out (k = 1 if there is none).

    Sees through quotients: ``(-6.97*s1)/s3`` is ``-6.97 * (s1/s3)`` and ``2/x`` is
    ``2 * (1/x)``.
    """
    if e[0] == "c":
        return float(e[1]), ("c", 1.0)
    if e[0] == "*" and e[1][0] == "c":
        return float(e[1][1]), e[2]
    if e[0] == "neg":
        k, rest = _coefficient(e[1])
        return -k, rest
    if e[0] == "/":
        k, rest = _coefficient(e[1])
        if k != 1:
            return k, ("/", rest, e[2])
    return 1.0, e


def _finite(value: float) -> bool:
    return math.isfinite(value)


def _scaled(k: float, e: Expr) -> Expr:
    """``k * e``, simplified."""
    return simplify(("*", ("c", k), e))


def _additive_terms(e: Expr, sign: int, out: list[tuple[int, Expr]]) -> None:
    """Flatten a chain of + - and unary minus into signed terms."""
    if e[0] == "+":
        _additive_terms(e[1], sign, out)
        _additive_terms(e[2], sign, out)
    elif e[0] == "-":
        _additive_terms(e[1], sign, out)
        _additive_terms(e[2], -sign, out)
    elif e[0] == "neg":
        _additive_terms(e[1], -sign, out)
    else:
        out.append((sign, e))


def _sum(terms: Sequence[tuple[int, Expr]]) -> Expr:
    """Rebuild signed terms: constants summed first (as "0.991 - s4 - 0.308*s6")."""
    constant = sum(sign * float(t[1]) for sign, t in terms if t[0] == "c")
    keep_constants = not _finite(constant)  # an overflow stays written out
    if keep_constants:
        constant = 0.0
    others: list[tuple[int, Expr]] = []
    for sign, term in terms:
        if term[0] == "c" and not keep_constants:
            continue
        k, rest = _coefficient(term)
        if k < 0:  # show the sign on the operator: "- 0.2*s6", not "+ -0.2*s6"
            sign, term = -sign, _scaled(-k, rest)
        others.append((sign, term))
    if not others:
        return ("c", constant)
    out: Expr | None = ("c", constant) if constant != 0 else None
    for sign, term in others:
        if out is None:
            out = term if sign > 0 else simplify(("neg", term))
        else:
            out = ("+" if sign > 0 else "-", out, term)
    assert out is not None
    return out


def _factors(e: Expr, out: list[Expr]) -> None:
    """Flatten a chain of * (and unary minus, as the factor -1) into factors."""
    if e[0] == "*":
        _factors(e[1], out)
        _factors(e[2], out)
    elif e[0] == "neg":
        out.append(("c", -1.0))
        _factors(e[1], out)
    else:
        out.append(e)


def _distributable(e: Expr) -> bool:
    """Whether every term of the sum ``e`` carries a constant factor to absorb one more."""
    terms: list[tuple[int, Expr]] = []
    _additive_terms(e, 1, terms)
    return all(t[0] == "c" or _coefficient(t)[0] != 1 for _, t in terms)


def _product(a: Expr, b: Expr) -> Expr:
    """``a * b`` with the constant factors multiplied into one, written first."""
    factors: list[Expr] = []
    _factors(a, factors)
    _factors(b, factors)
    constant = math.prod(float(f[1]) for f in factors if f[0] == "c")
    others = [f for f in factors if f[0] != "c"]
    if not _finite(constant):
        return ("*", a, b)  # an overflow stays written out
    if not others:
        return ("c", constant)
    if constant == 0:
        return ("c", 0.0)
    if len(others) == 1:
        only = others[0]
        if only[0] == "/" and constant != 1:  # c * (n / d) = (c n) / d
            return ("/", _scaled(constant, only[1]), only[2])
        if only[0] in ("+", "-") and constant != 1 and _distributable(only):
            terms: list[tuple[int, Expr]] = []
            _additive_terms(only, 1, terms)
            return _sum([(sign, _scaled(constant, t)) for sign, t in terms])
    body = others[0]
    for factor in others[1:]:
        body = ("*", body, factor)
    if constant == 1:
        return body
    if constant == -1:
        return ("neg", body)
    return ("*", ("c", constant), body)


def _quotient(a: Expr, b: Expr) -> Expr:
    """``a / b``, scaled so that the denominator's first variable term has coefficient 1.

    Table 1 writes ``0.0733 / (0.194 + s6)`` rather than ``0.221 / (0.585 + 3.01*s6)``;
    the rewrite is made only where it shortens the expression.
    """
    if b[0] == "c" and b[1] == 1:
        return a
    if b[0] == "c" and b[1] != 0 and _finite(_coefficient(a)[0] / b[1]):
        return _scaled(1.0 / b[1], a)
    k_a, rest_a = _coefficient(a)
    k_b, rest_b = _coefficient(b)
    if k_b not in (0, 1) and _finite(1.0 / k_b):  # a / (k x) = (a / k) / x
        if k_a != 1 and _finite(k_a / k_b):
            return ("/", _scaled(k_a / k_b, rest_a), rest_b)
        if a[0] in ("+", "-") and _distributable(a):
            return ("/", _scaled(1.0 / k_b, a), rest_b)
    if b[0] in ("+", "-") and k_a != 1:
        terms: list[tuple[int, Expr]] = []
        _additive_terms(b, 1, terms)
        variables = [t for _, t in terms if t[0] != "c"]
        if variables and all(_coefficient(t)[0] != 1 for t in variables):
            k = _coefficient(variables[0])[0]
            if k != 0 and _finite(1.0 / k) and _finite(k_a / k):
                scaled = [(sign, _scaled(1.0 / k, t)) for sign, t in terms]
                return ("/", _scaled(k_a / k, rest_a), _sum(scaled))
    if b[0] in ("+", "-") and (k_a != 1 or a[0] == "c"):
        terms = []
        _additive_terms(b, 1, terms)
        signs = [sign * (-1 if _coefficient(t)[0] < 0 else 1) for sign, t in terms]
        if signs[0] < 0 and sum(signs) <= 0:  # -a / (-c - x) = a / (c + x)
            return ("/", _scaled(-1.0, a), _sum([(-sign, t) for sign, t in terms]))
    return ("/", a, b)


def simplify(e: Expr) -> Expr:
    """Fold constants and tidy signs (``c + -x`` -> ``c - x``, ``1 * x`` -> ``x``).

    Every rule is an algebraic identity, so the value is unchanged up to rounding.
    """
    kind = e[0]
    if kind in ("c", "v"):
        return e
    if kind == "neg":
        a = simplify(e[1])
        if a[0] == "c":
            return ("c", -a[1])
        return _product(("c", -1.0), a)
    if kind not in _PRECEDENCE:
        raise ValueError(f"unknown operator {kind!r} in expression")
    a, b = simplify(e[1]), simplify(e[2])
    if a[0] == "c" and b[0] == "c" and not (kind == "/" and b[1] == 0):
        folded = _apply(kind, a[1], b[1])
        if math.isfinite(folded):  # an overflow stays written out
            return ("c", folded)
    if kind == "*":
        return _product(a, b)
    if kind == "/":
        return _quotient(a, b)
    terms: list[tuple[int, Expr]] = []
    _additive_terms(a, 1, terms)
    _additive_terms(b, 1 if kind == "+" else -1, terms)
    return _sum(terms)


def round_constants(e: Expr, digits: int = 3, negligible: float = 0.0) -> Expr:
    """``e`` with every constant rounded to ``digits`` significant digits.

    Constants added or subtracted that are smaller than ``negligible`` become 0
    (operon's linear scaling leaves offsets such as 1e-9 behind), so that
    :func:`simplify` drops them.
    """

    def rounded(node: Expr, additive: bool) -> Expr:
        if node[0] == "c":
            value = float(node[1])
            if additive and abs(value) < negligible:
                return ("c", 0.0)
            return ("c", float(f"{value:.{digits}g}"))
        if node[0] == "v":
            return node
        inside_sum = node[0] in ("+", "-")
        return (node[0], *(rounded(child, inside_sum) for child in node[1:]))

    return rounded(e, True)


def size(e: Expr) -> int:
    """Operators and operands in ``e``: Table 1's "size" ("0.83 - s5" has size 3)."""
    if e[0] in ("c", "v"):
        return 1
    return 1 + sum(size(child) for child in e[1:])


def to_string(e: Expr, number: Callable[[float], str] | None = None) -> str:
    """Infix text of ``e``; with the default ``number`` (repr) numpy can evaluate it."""
    fmt = number or (lambda v: repr(float(v)))

    def render(node: Expr) -> tuple[str, int]:
        kind = node[0]
        if kind == "c":
            text = fmt(node[1])
            return text, 1 if text.startswith("-") else 4
        if kind == "v":
            return str(node[1]), 4
        if kind == "neg":
            inner, prec = render(node[1])
            return "-" + (inner if prec >= 2 else f"({inner})"), 1
        op = kind
        own = _PRECEDENCE[op]
        left, lp = render(node[1])
        right, rp = render(node[2])
        if node[1][0] == "c":
            lp = 4  # a leading minus binds tighter than * and /: "-0.2*s6" needs no brackets
        if lp < own:
            left = f"({left})"
        if rp < own or (rp == own and op in "-/"):
            right = f"({right})"
        joiner = f" {op} " if op in "+-" else op
        return left + joiner + right, own

    return render(e)[0]


def display_number(value: float) -> str:
    """A constant as Table 1 prints it: three significant digits."""
    return f"{value:.3g}"


def evaluate_expression(e: Expr, inputs: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """Value of ``e`` on ``(n, d)`` inputs whose columns are ``names``, ``(n,)``."""
    columns = {name: inputs[:, i] for i, name in enumerate(names)}

    def value(node: Expr) -> np.ndarray:
        kind = node[0]
        if kind == "c":
            return np.full(inputs.shape[0], float(node[1]))
        if kind == "v":
            return np.asarray(columns[node[1]], dtype=np.float64)
        if kind == "neg":
            return -value(node[1])
        a, b = value(node[1]), value(node[2])
        with np.errstate(divide="ignore", invalid="ignore"):
            if kind == "+":
                return a + b
            if kind == "-":
                return a - b
            if kind == "*":
                return a * b
            return a / b

    return value(e)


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
        if op not in _PRECEDENCE:
            raise ValueError(f"symbolic regression returned an unexpected node {op!r}")
        if len(children) == 1:  # operon's unary forms: -x and 1/x
            return ("neg", children[0]) if op == "-" else (op, ("c", 1.0), children[0])
        out = children[0]
        for child in children[1:]:
            out = (op, out, child)
        return out

    return build(len(nodes) - 1)


# --- the front -----------------------------------------------------------------------------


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
    config: RegressionConfig = RegressionConfig(),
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
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"


# --- the section 4.1 procedure on a stored trial -------------------------------------------


@dataclass
class Explanation:
    """Symbolic regression of one trial's user model (section 4.1)."""

    trial_id: int
    variant: str
    user_model: str | None
    generation_range: tuple[int, int]
    """Oldest and newest generation of the populations the policies came from."""
    policies: int
    inputs: np.ndarray
    """``(policies, 6)`` (FS-PPL) or ``(policies, 12)`` (PPL): the model's inputs."""
    outputs: np.ndarray
    """``(policies,)``: the model's output o for each policy."""
    regression: Regression
    notes: list[str] = field(default_factory=list)

    @property
    def names(self) -> tuple[str, ...]:
        return self.regression.names


def sample_policies(
    store: Store, trial_id: int, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, tuple[int, int]]:
    """``count`` distinct policies drawn at random from the trial's later generations.

    The pool is every distinct genome (by id) of the population snapshots from the
    second half of the trial and of its final population; when that holds fewer
    than ``count``, earlier snapshots are added, newest first, until it is large
    enough (or the trial has no more). Returns ``(genomes (k, 40), (oldest, newest
    generation used))`` with ``k = min(count, pool size)``.
    """
    row = store.trial(trial_id)
    result = store.result(trial_id)
    last = row.generations_done
    sources = [(last, result["final_genomes"], result["final_ids"])]
    for snapshot in reversed(store.snapshots(trial_id)):
        sources.append((snapshot["generation"], snapshot["genomes"], snapshot["ids"]))
    pool: dict[int, np.ndarray] = {}
    oldest = last
    for generation, genomes, ids in sources:
        if generation < last / 2 and len(pool) >= count:
            break
        oldest = min(oldest, generation)
        for genome, genome_id in zip(genomes, ids, strict=True):
            pool.setdefault(int(genome_id), genome)
    keys = sorted(pool)
    chosen = rng.choice(len(keys), size=min(count, len(keys)), replace=False)
    return np.array([pool[keys[i]] for i in sorted(chosen)]), (oldest, last)


def load_user_model(store: Store, trial_id: int) -> Any:
    """The trained UserModel of a finished PPL or FS-PPL trial; StoreError otherwise."""
    row = store.trial(trial_id)
    if row.variant == "fs":
        raise StoreError(
            f"trial {trial_id} is an fs trial: it has no user model to explain "
            "(choose a ppl or fs-ppl trial)"
        )
    if row.user_model == "oracle":
        raise StoreError(
            f"trial {trial_id} uses the oracle user model: it learned nothing to explain "
            "(choose a trial of a learned user model)"
        )
    if row.status != "done":
        raise StoreError(f"trial {trial_id} is {row.status}, not finished")
    blob = store.result(trial_id)["user_model"]
    if blob is None and store.compact_of is not None:
        raise StoreError(
            f"{str(store.path)!r} is a compact store (made from {store.compact_of}): it "
            "keeps no user models; explain needs the full store (docs/replication.md "
            "says how to regenerate it)"
        )
    if blob is None:
        raise StoreError(f"trial {trial_id} has no stored user model")
    return pickle.loads(blob)


def explain_trial(
    store: Store,
    trial_id: int,
    policies: int = 200,
    config: RegressionConfig = RegressionConfig(),
    *,
    threads: int | None = None,
    on_progress: Callable[[ProgressPoint], None] | None = None,
) -> Explanation:
    """Section 4.1 on a stored trial: sample, re-run, read the model, regress.

    ``policies`` are drawn with ``config.seed`` (:func:`sample_policies`), re-run on
    the trial's task, and their model inputs (:data:`HALF_NAMES` for FS-PPL,
    :data:`HALF_AND_END_NAMES` for PPL) fed to the trial's user model; the model's
    raw output o (before FS-PPL clips it to [0, 1]) is the regression's target.
    Raises StoreError for an unknown, unfinished or FS trial.
    """
    from prefevo.analysis.show import trial_config
    from prefevo.robot.evaluate import evaluate
    from prefevo.users.model import features
    from prefevo.variants import variant

    if not isinstance(policies, int) or policies < 2:
        raise ValueError(f"policies must be an integer >= 2, got {policies!r}")
    model = load_user_model(store, trial_id)
    row = store.trial(trial_id)
    trial = trial_config(store, trial_id)
    inputs_kind = variant(row.variant).model_inputs
    assert inputs_kind is not None
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(trial_id,)))
    genomes, generations = sample_policies(store, trial_id, policies, rng)
    behaviors = evaluate(genomes, trial.task, threads=threads)
    x = features(behaviors, inputs_kind, trial.user_model)
    o = np.asarray(model.predict(x), dtype=np.float64)
    names = HALF_NAMES if inputs_kind == "half" else HALF_AND_END_NAMES
    notes = []
    if len(genomes) < policies:
        notes.append(
            f"the trial holds only {len(genomes)} distinct policies in its snapshots; "
            f"all of them were used instead of {policies}"
        )
    if trial.user_model == "no-compass":
        notes.append("no-compass model: its compass inputs are the constant 1 (section 3)")
    try:
        regression = symbolic_regression(x, o, names, config, on_progress=on_progress)
    except ValueError as error:
        raise StoreError(f"trial {trial_id}: {error}") from None
    return Explanation(
        trial_id=trial_id,
        variant=row.variant,
        user_model=row.user_model,
        generation_range=generations,
        policies=len(genomes),
        inputs=x,
        outputs=o,
        regression=regression,
        notes=notes,
    )


# --- output: table, CSV, figures -----------------------------------------------------------


def format_r2(value: float) -> str:
    """r^2 as Table 1 prints it: three digits, tiny values in e-notation, more digits near 1."""
    if 0.999 <= value < 1.0:
        return f"{value:.6f}"
    return f"{value:.3g}" if abs(value) >= 1e-3 or value == 0 else f"{value:.2e}"


def format_table(front: Sequence[FrontModel]) -> str:
    """The front as a text table like Table 1: size, r^2, user model."""
    lines = [f"{'size':>4}  {'r^2':>9}  user model"]
    for model in front:
        lines.append(f"{model.size:>4}  {format_r2(model.r2):>9}  {model.equation}")
    return "\n".join(lines)


def describe(explanation: Explanation) -> str:
    """A heading for the table: which trial, data and search produced it."""
    e = explanation
    reg = e.regression
    kind = e.variant.upper() + (f" ({e.user_model})" if e.user_model else "")
    first, last = e.generation_range
    names = ", ".join(f"{n} {SENSOR_MEANINGS[n]}" for n in HALF_NAMES)
    lines = [
        f"User model of trial {e.trial_id}, {kind}: {e.policies} policies from generations "
        f"{first}..{last}, re-run; o = the model's output.",
        f"Symbolic regression with + - * / ({reg.engine}), {reg.generations} generations, "
        f"{reg.seconds:.0f} s, {'deterministic' if reg.deterministic else 'wall-clock capped'}.",
        f"Inputs at T/2: {names}."
        + (" s7..s12: the same sensors at T." if len(e.names) > 6 else ""),
    ]
    lines.extend(f"Note: {note}." for note in e.notes)
    return "\n".join(lines)


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[object]]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def save_front_csv(front: Sequence[FrontModel], path: Path) -> Path:
    rows = ([m.size, repr(m.r2), m.expression, m.exact] for m in front)
    return _write_csv(path, ["size", "r2", "expression", "exact"], rows)


def save_data_csv(explanation: Explanation, path: Path) -> Path:
    """The regression's data: one row per policy, the inputs s1.. and the output o."""
    rows = (
        [*(repr(float(v)) for v in row), repr(float(o))]
        for row, o in zip(explanation.inputs, explanation.outputs, strict=True)
    )
    return _write_csv(path, [*explanation.names, "o"], rows)


def save_progress_csv(progress: Sequence[ProgressPoint], path: Path) -> Path:
    rows = ([p.generation, f"{p.seconds:.3f}", repr(p.best_r2), p.front_size] for p in progress)
    return _write_csv(path, ["generation", "seconds", "best_r2", "front_size"], rows)


FIGURE_INCHES = (7.0, 5.0)
FIGURE_DPI = 100
FIGURE_PIXELS = (700, 500)
"""(width, height) of the front and progress figures."""


def _figure() -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise UsageError("figures need matplotlib: pip install 'prefevo[plot]'") from None
    return Figure(figsize=FIGURE_INCHES, dpi=FIGURE_DPI)


def save_front_figure(front: Sequence[FrontModel], path: Path, title: str = "") -> Path:
    """Fig. 4b-style: the final front, r^2 against size."""
    figure = _figure()
    ax = figure.add_subplot()
    sizes = [m.size for m in front]
    r2 = [m.r2 for m in front]
    ax.step(sizes, r2, where="post", color="tab:blue", alpha=0.5, label="front (staircase)")
    ax.plot(sizes, r2, "o", color="tab:blue", markeredgecolor="k", label="non-dominated model")
    ax.set_xlabel("size (operators and operands)")
    ax.set_ylabel("r$^2$ (variation of o explained)")
    ax.set_ylim(min(0.0, min(r2, default=0.0)) - 0.02, 1.02)
    ax.grid(True, color="0.9")
    ax.legend(loc="lower right")
    ax.set_title(title or "Pareto front of the symbolic regression (cf. Fig. 4b)", fontsize=10)
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png", dpi=FIGURE_DPI)
    return path


def save_progress_figure(progress: Sequence[ProgressPoint], path: Path, title: str = "") -> Path:
    """Fig. 4a-style: how the most accurate model improved over the search."""
    figure = _figure()
    ax = figure.add_subplot()
    generations = [p.generation for p in progress]
    error = [max(1.0 - p.best_r2, 1e-16) for p in progress]
    ax.semilogy(
        generations, error, "-o", color="tab:red", ms=3, label="1 - r$^2$ of the best model"
    )
    ax.set_xlabel("generation of the symbolic regression")
    ax.set_ylabel("1 - r$^2$ (unexplained variation)")
    ax.grid(True, color="0.9", which="both")
    twin = ax.twinx()
    twin.plot(
        generations,
        [p.front_size for p in progress],
        "--",
        color="tab:gray",
        label="models on the front",
    )
    twin.set_ylabel("models on the front")
    from matplotlib.ticker import MaxNLocator

    twin.yaxis.set_major_locator(MaxNLocator(integer=True))
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="upper right")
    ax.set_title(title or "Progress of the symbolic regression (cf. Fig. 4a)", fontsize=10)
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png", dpi=FIGURE_DPI)
    return path


def save_explanation(explanation: Explanation, directory: Path) -> dict[str, Path]:
    """Write front CSV, data CSV, progress CSV, front and progress figures into ``directory``."""
    directory = Path(directory)
    stem = f"trial-{explanation.trial_id}"
    reg = explanation.regression
    title = f"trial {explanation.trial_id} ({explanation.variant.upper()})"
    return {
        "front_csv": save_front_csv(reg.front, directory / f"{stem}-front.csv"),
        "data_csv": save_data_csv(explanation, directory / f"{stem}-data.csv"),
        "progress_csv": save_progress_csv(reg.progress, directory / f"{stem}-progress.csv"),
        "front_png": save_front_figure(
            reg.front, directory / f"{stem}-front.png", f"Pareto front, {title} (cf. Fig. 4b)"
        ),
        "progress_png": save_progress_figure(
            reg.progress,
            directory / f"{stem}-progress.png",
            f"Symbolic regression progress, {title} (cf. Fig. 4a)",
        ),
    }
