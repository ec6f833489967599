"""The preference matrix P and the scores c of section 2.2 (eq. 4), and the query schedule.

Policies enter P in the order they are shown to the user; ``P[i, j] = +1`` if the
user preferred policy i over policy j, ``-1`` for the reverse, and 0 on the
diagonal and for "can't tell" (an answer a person may give; the paper's surrogate
never does). A crowd (several users answering one trial, prefevo.users.crowd) adds
its members' answers up: ``P[i, j]`` is the preferences for i over j less those
for j over i, and each answer is one entry of the history, with its member.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np

PREFER_FIRST = 1
PREFER_SECOND = -1
CANT_TELL = 0
ANSWERS = (PREFER_FIRST, PREFER_SECOND, CANT_TELL)


def scores(matrix: np.ndarray, answered: np.ndarray | None = None) -> np.ndarray:
    """Eq. 4: ``c_i = (rowsum_i - min rowsum) / (max rowsum - min rowsum)``.

    The lowest-ranked policy scores 0 and the highest 1. When every row sum is
    equal (no preference yet, or answers that cancel out) the preferences rank no
    policy above another, and every score is 0.5, the middle of the scale.

    ``answered`` (a boolean matrix like P) marks the pairs the user was asked, for a
    matrix that is not a full tournament (``comparisons_per_policy``). Eq. 4 is then
    generalised to each policy's mean answer over the pairs it was in, min-max
    scaled as eq. 4 scales the sums: on a full tournament every mean is its row sum
    over m - 1, so the generalisation gives eq. 4's scores, and the formula as
    written is used there (its bits). A policy in no pair yet scores the mean
    answer's neutral 0 before scaling. For a crowd, ``answered`` counts the answers
    each pair got (P holds their sum): the mean is over answers, and eq. 4 as
    written holds where every pair got as many. Chosen over a Bradley-Terry fit because it is
    eq. 4 where eq. 4 is defined and needs no model of its own; a noisy user over few
    comparisons would be the case for Bradley-Terry.
    """
    p = np.asarray(matrix, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] != p.shape[1]:
        raise ValueError(f"P must be square, got shape {p.shape}")
    if p.shape[0] == 0:
        return np.zeros(0)
    if answered is None or _complete(answered):
        rowsum = p.sum(axis=1)
    else:
        counts = np.asarray(answered).astype(np.int64).sum(axis=1)
        rowsum = np.divide(p.sum(axis=1), counts, out=np.zeros(p.shape[0]), where=counts > 0)
    low, high = rowsum.min(), rowsum.max()
    if high == low:
        return np.full(p.shape[0], 0.5)
    return (rowsum - low) / (high - low)


def _complete(answered: np.ndarray) -> bool:
    """Whether every pair of distinct policies was asked (a full tournament), each as
    many times (a crowd's answers: eq. 4's sums rank as their means do)."""
    counts = np.asarray(answered).astype(np.int64)
    off_diagonal = counts[~np.eye(counts.shape[0], dtype=bool)]
    return bool(off_diagonal.size == 0 or (off_diagonal.min() > 0 and np.ptp(off_diagonal) == 0))


@dataclass(frozen=True)
class Preference:
    """One answer: ``answer`` is +1 if ``first`` was preferred, -1 if ``second``, 0 can't tell."""

    first: int
    """Row of P of the first policy of the pair."""
    second: int
    answer: int
    generation: int
    member: int | None = None
    """The crowd member who gave it (prefevo.users.crowd); None: the trial's one user."""


class PreferenceMatrix:
    """P, growing by a row and a column for each policy shown (section 2.2.2)."""

    def __init__(self) -> None:
        self._keys: list[Hashable] = []
        self._index: dict[Hashable, int] = {}
        self._matrix = np.zeros((0, 0))
        self._answered = np.zeros((0, 0), dtype=bool)
        """Which pairs the user was asked (a "can't tell" is an answer: 0 in P)."""
        self.history: list[Preference] = []

    _counts: np.ndarray | None = None
    """A crowd's answers per pair (None: one user, whose pairs ``_answered`` marks);
    a class default, so that the matrices of one user pickle as they always did."""

    def __setstate__(self, state: dict) -> None:
        # a matrix pickled (in a checkpoint) before the asked pairs were kept: every
        # pair it holds was asked by its history
        self.__dict__.update(state)
        if "_answered" not in state:
            n = len(self._keys)
            self._answered = np.zeros((n, n), dtype=bool)
            for p in self.history:
                self._answered[p.first, p.second] = self._answered[p.second, p.first] = True

    def __len__(self) -> int:
        return len(self._keys)

    @property
    def keys(self) -> list[Hashable]:
        """The shown policies' keys, in row order."""
        return list(self._keys)

    @property
    def matrix(self) -> np.ndarray:
        return self._matrix.copy()

    def __contains__(self, key: Hashable) -> bool:
        return key in self._index

    def index(self, key: Hashable) -> int:
        return self._index[key]

    def add(self, key: Hashable) -> int:
        """Add a newly shown policy; returns its row. Showing one twice is an error."""
        if key in self._index:
            raise ValueError(f"policy {key!r} has already been shown")
        n = len(self._keys)
        grown = np.zeros((n + 1, n + 1))
        grown[:n, :n] = self._matrix
        self._matrix = grown
        asked = np.zeros((n + 1, n + 1), dtype=bool)
        asked[:n, :n] = self._answered
        self._answered = asked
        if self._counts is not None:
            counts = np.zeros((n + 1, n + 1), dtype=np.int64)
            counts[:n, :n] = self._counts
            self._counts = counts
        self._keys.append(key)
        self._index[key] = n
        return n

    def record(
        self, first: int, second: int, answer: int, generation: int = 0, member: int | None = None
    ) -> None:
        """Fill ``P[first, second] = answer`` and ``P[second, first] = -answer``; a crowd
        member's answer (``member`` given) is added to what the pair holds."""
        n = len(self._keys)
        if not (0 <= first < n and 0 <= second < n) or first == second:
            raise ValueError(f"pair ({first}, {second}) is not two distinct rows of a {n}x{n} P")
        if answer not in ANSWERS:
            raise ValueError(f"answer must be +1, -1 or 0, got {answer!r}")
        if member is None:
            self._matrix[first, second] = answer
            self._matrix[second, first] = -answer
        else:
            if self._counts is None:
                self._counts = self._answered.astype(np.int64)
            self._matrix[first, second] += answer
            self._matrix[second, first] -= answer
            self._counts[first, second] += 1
            self._counts[second, first] += 1
        self._answered[first, second] = self._answered[second, first] = True
        self.history.append(Preference(first, second, int(answer), generation, member))

    def scores(self, rows: int | None = None) -> np.ndarray:
        """c of eq. 4, one score per shown policy (of the first ``rows`` alone: while
        the user considers a pair, the policy just shown has no rank yet)."""
        n = len(self._keys) if rows is None else rows
        asked = self._answered if self._counts is None else self._counts
        return scores(self._matrix[:n, :n], asked[:n, :n])

    def state(self) -> dict:
        return {
            "keys": list(self._keys),
            "history": [
                (p.first, p.second, p.answer, p.generation)
                if p.member is None
                else (p.first, p.second, p.answer, p.generation, p.member)
                for p in self.history
            ],
        }

    @classmethod
    def from_state(cls, state: dict) -> PreferenceMatrix:
        matrix = cls()
        for key in state["keys"]:
            matrix.add(key)
        for entry in state["history"]:
            matrix.record(*entry)
        return matrix


def pairs_for_new_policy(
    new_row: int, comparisons: int | None = None, rng: np.random.Generator | None = None
) -> list[tuple[int, int]]:
    """The m comparisons of the m-th new policy: against every policy shown before it.

    Section 2.2.1: "whenever a new policy is drawn from the population, the user must
    supply m new preferences, where m is the number of policies already shown".

    With ``comparisons = k`` (beyond the paper: a person's answers are the budget),
    against k of them only, drawn without replacement from ``rng``, in row order; all
    of them while there are no more than k.
    """
    if comparisons is None or comparisons >= new_row:
        return [(earlier, new_row) for earlier in range(new_row)]
    if rng is None:
        raise ValueError("comparisons per policy are drawn: give the trial's query rng")
    chosen = np.sort(rng.choice(new_row, size=comparisons, replace=False))
    return [(int(earlier), new_row) for earlier in chosen]


@dataclass(frozen=True)
class QuerySchedule:
    """When to ask (section 2.2.2): at the start, then every ``interval`` generations."""

    interval: int = 10

    def __post_init__(self) -> None:
        if not isinstance(self.interval, int) or self.interval < 1:
            raise ValueError(f"query interval must be a positive integer, got {self.interval!r}")

    def due(self, generation: int) -> bool:
        """Whether a query round happens after ``generation`` (0 is the initial population)."""
        return generation % self.interval == 0
