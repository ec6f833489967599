"""The statistics behind Fig. 3 and the report: summaries, bands and tests.

Pure numbers on arrays of final distances and curves: summaries (mean, SEM, median),
Fig. 3's mean +/- SEM bands, and the Mann-Whitney U test with Cliff's delta between
two groups of trials. :mod:`prefevo.analysis.report.experiment_data` reads an experiment's
trials into the groups these take.

Everything here is numpy; :func:`compare` imports scipy (extra ``plot``) when called.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from prefevo.extras import optional_import

#: Fewer trials than this in a group and a Mann-Whitney p-value says little.
SMALL_N = 10


# --- numbers ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Summary:
    """Mean, standard error of the mean, median and count of some values."""

    n: int
    mean: float
    sem: float
    """Sample standard deviation (ddof 1) over sqrt(n); NaN for fewer than two values."""
    median: float
    minimum: float


def summarize(values: Sequence[float] | np.ndarray) -> Summary:
    """The Summary of a 1-d set of values (NaN everywhere when it is empty)."""
    array = np.asarray(values, dtype=float).ravel()
    n = int(array.size)
    if n == 0:
        return Summary(0, math.nan, math.nan, math.nan, math.nan)
    sem = float(array.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return Summary(n, float(array.mean()), sem, float(np.median(array)), float(array.min()))


@dataclass(frozen=True)
class CurveBand:
    """Mean best dEnd per generation with +/- one s.e.m. (Fig. 3's thick and thin lines)."""

    generations: np.ndarray
    """(n_generations,) generation numbers, from 0."""
    mean: np.ndarray
    sem: np.ndarray
    """(n_generations,); NaN where fewer than two trials."""
    n: int
    """Trials in the band."""
    held: int
    """Trials that ended before the longest one and hold their last value."""


def curve_band(curves: Sequence[np.ndarray]) -> CurveBand:
    """Average per-generation curves of several trials.

    Trials that ended early (a CPU-time budget, as in the paper's 9 hours) keep
    their last value for the remaining generations: a trial's result is its best
    policy at the end, so it still counts there instead of leaving the mean.
    """
    arrays = [np.asarray(c, dtype=float).ravel() for c in curves if len(c) > 0]
    if not arrays:
        empty = np.zeros(0)
        return CurveBand(np.zeros(0, dtype=int), empty, empty, 0, 0)
    length = max(a.size for a in arrays)
    matrix = np.empty((len(arrays), length))
    for row, array in zip(matrix, arrays, strict=True):
        row[: array.size] = array
        row[array.size :] = array[-1]
    n = len(arrays)
    mean = matrix.mean(axis=0)
    sem = matrix.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.full(length, math.nan)
    held = sum(1 for a in arrays if a.size < length)
    return CurveBand(np.arange(length), mean, sem, n, held)


def cliffs_delta(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """Cliff's delta: P(a > b) - P(a < b) over all pairs, in [-1, 1].

    It equals the rank-biserial correlation 2 U_a / (n_a n_b) - 1 of the
    Mann-Whitney U of ``a``. For distances to the target a negative delta means
    that ``a`` tends to get closer than ``b``.
    """
    x = np.asarray(a, dtype=float).ravel()
    y = np.asarray(b, dtype=float).ravel()
    if x.size == 0 or y.size == 0:
        raise ValueError("Cliff's delta needs at least one value in each group")
    greater = int(np.sum(x[:, None] > y[None, :]))
    less = int(np.sum(x[:, None] < y[None, :]))
    return (greater - less) / (x.size * y.size)


def delta_magnitude(delta: float) -> str:
    """Romano et al. (2006)'s words for |Cliff's delta|: negligible, small, medium, large."""
    size = abs(delta)
    if size < 0.147:
        return "negligible"
    if size < 0.33:
        return "small"
    if size < 0.474:
        return "medium"
    return "large"


def smallest_p(n_a: int, n_b: int) -> float:
    """The smallest two-sided exact Mann-Whitney p-value that groups of these sizes allow."""
    return min(1.0, 2.0 / math.comb(n_a + n_b, n_a))


@dataclass(frozen=True)
class Comparison:
    """A two-sided Mann-Whitney U test of two groups' final distances."""

    first: str
    second: str
    n_first: int
    n_second: int
    u: float
    """U of the first group (scipy's statistic)."""
    p: float
    delta: float
    """Cliff's delta, first against second (negative: the first gets closer)."""
    mean_difference: float = math.nan
    """Mean of the first group's values minus the second's."""
    first_key: str = ""
    second_key: str = ""
    """The groups' cell keys (Cell.key: "fs-ppl", "fs-ppl-oracle", ...), where known."""

    @property
    def small(self) -> bool:
        return min(self.n_first, self.n_second) < SMALL_N

    @property
    def note(self) -> str:
        if not self.small:
            return ""
        return (
            f"small n ({self.n_first} vs {self.n_second}): the smallest p these sizes "
            f"allow is {smallest_p(self.n_first, self.n_second):.3g}"
        )


def compare(
    first: str,
    a: Sequence[float] | np.ndarray,
    second: str,
    b: Sequence[float] | np.ndarray,
    *,
    first_key: str = "",
    second_key: str = "",
) -> Comparison:
    """Mann-Whitney U (scipy.stats.mannwhitneyu, two-sided) with Cliff's delta."""
    scipy_stats = optional_import("scipy.stats", "plot", "the Mann-Whitney U test")
    x = np.asarray(a, dtype=float).ravel()
    y = np.asarray(b, dtype=float).ravel()
    if x.size == 0 or y.size == 0:
        raise ValueError(f"cannot compare {first} and {second}: a group has no values")
    result = scipy_stats.mannwhitneyu(x, y, alternative="two-sided")
    return Comparison(
        first,
        second,
        int(x.size),
        int(y.size),
        float(result.statistic),
        float(result.pvalue),
        cliffs_delta(x, y),
        float(x.mean() - y.mean()),
        first_key,
        second_key,
    )
