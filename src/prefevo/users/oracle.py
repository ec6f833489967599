"""The oracle user model: the surrogate's own rule, on eq. 4's scale. An instrument.

It bounds what learning can give: the gap between the oracle and a learned model is
the learning gap; the gap between the oracle and the target is the world's.

A learned model is trained on the shown policies' scores c (eq. 4), which rank them
by the user's answers. A model that fitted those scores perfectly, and knew the
surrogate's criterion (eq. 5 for PPL, eq. 8 for FS-PPL) of every policy, would
give each shown policy its c and any other policy the c of where its criterion
falls among the shown ones. The oracle does exactly that: it interpolates c
linearly in the criterion between the shown policies (sorted by criterion, equal
criteria sharing their mean c) and holds the end values beyond them, as a saturating
network does. So it lives on the same [0, 1] scale as a learned model, and its
scale moves as the shown policies do, as a retrained model's would. It uses the
answers the user actually gave (noise included) and nothing more: it is asked the
same questions, on the same schedule, and stops learning when the user stops.
Before the first answers it scores every policy 0.5, as an untrained model.
"""

from __future__ import annotations

import numpy as np

from prefevo.users.surrogate import criterion
from prefevo.vocabulary import Rule


class OracleModel:
    """Eq. 4's scores as a perfect model of them would predict (module docstring)."""

    def __init__(self, rule: Rule) -> None:
        self.rule = rule
        self.trained = False
        self._criteria = np.zeros(0)
        self._scores = np.zeros(0)

    def fit(self, d_edge: np.ndarray, d_end: np.ndarray, scores: np.ndarray) -> None:
        """Fit the shown policies' eq. 4 ``scores`` exactly, ``(m,)`` arrays each."""
        values = criterion(self.rule, d_edge, d_end)
        scores = np.asarray(scores, dtype=np.float64)
        if values.shape != scores.shape or values.ndim != 1 or values.size < 2:
            raise ValueError(
                f"fit() needs (m,) criteria and scores, m >= 2; got {values.shape}, {scores.shape}"
            )
        unique, which = np.unique(values, return_inverse=True)
        mean = np.bincount(which, weights=scores) / np.bincount(which)
        self._criteria, self._scores = unique, mean
        self.trained = True

    def predict(self, d_edge: np.ndarray, d_end: np.ndarray) -> np.ndarray:
        """The score of each policy, ``(n,)``, from what it did (dEdge, dEnd)."""
        values = criterion(self.rule, d_edge, d_end)
        if not self.trained:
            return np.full(values.shape[0], 0.5)
        if self._criteria.size == 1:  # every shown policy did the same
            return np.full(values.shape[0], float(self._scores[0]))
        return np.interp(values, self._criteria, self._scores)
