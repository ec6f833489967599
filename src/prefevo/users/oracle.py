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

With ``noise`` > 0 the oracle misjudges: it reads each policy's criterion with an
error drawn from N(0, noise^2) metres, the same error every time it sees that
policy (:func:`policy_noise`, a hash of what the policy did and the trial's key).
A learned model errs in the same way, consistently per policy, so an oracle as
inaccurate as a model (its rank correlation with the true criterion lowered to
the model's held-out Spearman) tells how well a model must learn for the search
to reach the light: the learning gap measured as a required accuracy.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtri

from prefevo.users.surrogate import criterion
from prefevo.vocabulary import Rule


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 (wrapping arithmetic): well-spread bits."""
    x = x + np.uint64(0x9E3779B97F4A7C15)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def policy_noise(d_edge: np.ndarray, d_end: np.ndarray, key: int) -> np.ndarray:
    """A standard normal value per policy, ``(n,)``, a pure function of the bits of
    its dEdge and dEnd and of ``key``: the same policy (simulated bit for bit the
    same) always gets the same value, and no random stream is consumed."""
    edge = np.ascontiguousarray(d_edge, dtype=np.float64).view(np.uint64)
    end = np.ascontiguousarray(d_end, dtype=np.float64).view(np.uint64)
    with np.errstate(over="ignore"):
        bits = _mix(_mix(edge ^ np.uint64(key % 2**64)) ^ end)
    uniform = ((bits >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53  # in (0, 1)
    return ndtri(uniform)


class OracleModel:
    """Eq. 4's scores as a perfect model of them would predict (module docstring).

    ``reads = "criterion"`` is a further instrument, beyond what any answers can
    teach: the oracle scores every policy by the criterion itself, ``1 / (1 +
    criterion)`` in (0, 1], from the first generation on, whatever was shown or
    answered: the user's strategy with perfect information and unlimited resolution.
    The gap between it and the eq. 4 oracle is what learning from a few shown
    policies' ranks costs the search, however well it learns.
    """

    noise = 0.0
    key = 0
    """Class defaults: oracles pickled before noise existed read their criteria exactly."""
    reads = "preferences"
    """Class default: oracles pickled before ``reads`` existed fit eq. 4's scores."""

    def __init__(
        self, rule: Rule, noise: float = 0.0, key: int = 0, reads: str = "preferences"
    ) -> None:
        if not noise >= 0.0:
            raise ValueError(f"noise must be at least 0, got {noise!r}")
        if reads not in ("preferences", "criterion"):
            raise ValueError(f"reads must be 'preferences' or 'criterion', got {reads!r}")
        self.rule = rule
        self.noise = float(noise)
        self.key = int(key)
        self.reads = reads
        self.trained = False
        self._criteria = np.zeros(0)
        self._scores = np.zeros(0)

    def fit(self, d_edge: np.ndarray, d_end: np.ndarray, scores: np.ndarray) -> None:
        """Fit the shown policies' eq. 4 ``scores`` exactly, ``(m,)`` arrays each."""
        values = self.perceived(d_edge, d_end)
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
        values = self.perceived(d_edge, d_end)
        if self.reads == "criterion":
            return 1.0 / (1.0 + np.maximum(values, 0.0))
        if not self.trained:
            return np.full(values.shape[0], 0.5)
        if self._criteria.size == 1:  # every shown policy did the same
            return np.full(values.shape[0], float(self._scores[0]))
        return np.interp(values, self._criteria, self._scores)

    def perceived(self, d_edge: np.ndarray, d_end: np.ndarray) -> np.ndarray:
        """The criterion as this oracle reads it: exact, or with its per-policy error."""
        values = criterion(self.rule, d_edge, d_end)
        if self.noise == 0.0:
            return values
        return values + self.noise * policy_noise(d_edge, d_end, self.key)
