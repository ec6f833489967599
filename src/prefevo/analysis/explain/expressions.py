"""The symbolic regression's expressions: simplified and printed as Table 1 prints them.

An expression is a small tuple tree: ``("c", value)``, ``("v", name)``,
``("neg", e)`` or ``(op, left, right)`` with op in + - * / (section 4.1 allows only
these four operators). The regression's trees are converted to these
(:func:`prefevo.analysis.explain.regression.from_operon`) and simplified so that the front
reads like Table 1 ("0.83 - s5"). Every rewrite is an algebraic identity.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

Expr = tuple[Any, ...]
PRECEDENCE = {"+": 1, "-": 1, "*": 2, "/": 2}
"""The binary operators and how tightly each binds."""


def _apply(op: str, a: Any, b: Any) -> Any:
    """``a op b`` for two floats or two numpy arrays alike."""
    if op == "+":
        return a + b
    if op == "-":
        return a - b
    if op == "*":
        return a * b
    return a / b  # a float b is never 0 (simplify leaves such a quotient unfolded)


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
    if kind not in PRECEDENCE:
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
        own = PRECEDENCE[op]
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
        with np.errstate(divide="ignore", invalid="ignore"):  # x/0 is inf or nan: r^2 -inf
            result: np.ndarray = _apply(kind, a, b)
        return result

    return value(e)
