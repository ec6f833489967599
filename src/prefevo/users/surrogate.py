"""The paper's surrogate users (sections 2.2.3 and 2.3), with human traits as options.

* PPL's surrogate prefers the policy with the lower ``(dEdge + dEnd) / 2`` (eq. 5-7).
* FS-PPL's surrogate prefers the lower ``dEdge`` (eq. 8) and stops answering for good
  once any policy has taken the robot past the barrier (``y > task.cleared_y``); beyond
  the paper, ``passes_needed`` > 1 makes it wait until that many robots it watched in a
  row got past (under fresh starts one run past the barrier can be luck).

Options the paper names as human traits (section 2.2.3): ``noise``, the probability
of preferring the worse policy, and latency with fatigue: the user takes
``latency + fatigue * answers_given`` training iterations to answer, so the model
trains longer between answers as the trial goes on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prefevo.users.base import ShownPolicy, StopsPastTheBarrier
from prefevo.users.preferences import CANT_TELL, PREFER_FIRST, PREFER_SECOND
from prefevo.vocabulary import Rule


@dataclass(frozen=True)
class SurrogateConfig:
    """How a surrogate user behaves."""

    noise: float = 0.0
    """Probability of preferring the worse policy of a pair (paper: 0)."""
    latency: int = 100
    """Training iterations of the user model while the user considers a pair."""
    fatigue: float = 0.0
    """Extra iterations per answer already given (answers slow down over a trial)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.noise <= 1.0:
            raise ValueError(f"noise must be in [0, 1], got {self.noise!r}")
        if not isinstance(self.latency, int) or self.latency < 1:
            raise ValueError(f"latency must be a positive integer, got {self.latency!r}")
        if not (self.fatigue >= 0.0 and np.isfinite(self.fatigue)):
            raise ValueError(f"fatigue must be >= 0, got {self.fatigue!r}")


def criterion(rule: Rule, d_edge: np.ndarray, d_end: np.ndarray) -> np.ndarray:
    """What the surrogate minimises: eq. 5's ``(dEdge + dEnd) / 2`` or eq. 8's dEdge."""
    if rule == "edge_and_end":
        return (np.asarray(d_edge) + np.asarray(d_end)) / 2.0  # eq. 5
    if rule == "edge":
        return np.asarray(d_edge, dtype=np.float64)  # eq. 8
    raise ValueError(f"unknown surrogate rule {rule!r}")


def ppl_preference(first: ShownPolicy, second: ShownPolicy) -> int:
    """Eq. 5: prefer the lower mean of dEdge (eq. 6) and dEnd (eq. 7)."""
    a = (first.d_edge + first.d_end) / 2.0
    b = (second.d_edge + second.d_end) / 2.0
    return _lower_is_better(a, b)


def fs_ppl_preference(first: ShownPolicy, second: ShownPolicy) -> int:
    """Eq. 8: prefer the lower dEdge."""
    return _lower_is_better(first.d_edge, second.d_edge)


def _lower_is_better(a: float, b: float) -> int:
    if a < b:
        return PREFER_FIRST
    if b < a:
        return PREFER_SECOND
    return CANT_TELL  # identical behaviour: nothing to prefer


class _CountdownAnswer:
    def __init__(self, answer: int, iterations: int) -> None:
        self._answer = answer
        self._left = iterations

    def poll(self, trained: int) -> int | None:
        self._left -= trained
        return None if self._left > 0 else self._answer


class SurrogateUser(StopsPastTheBarrier):
    """A program that answers like the paper's surrogate user; see the module docstring."""

    def __init__(
        self,
        rule: Rule,
        config: SurrogateConfig,
        rng: np.random.Generator,
        stop_above_y: float | None = None,
        passes_needed: int = 1,
    ) -> None:
        if rule not in ("edge_and_end", "edge"):
            raise ValueError(f"unknown surrogate rule {rule!r}")
        self.rule = rule
        self.config = config
        self._set_stop(stop_above_y, passes_needed)
        self._rng = rng
        self._stopped = False
        self.answers_given = 0

    def judge(self, first: ShownPolicy, second: ShownPolicy) -> int:
        """The noiseless answer of the paper's rule for this pair."""
        if self.rule == "edge_and_end":
            return ppl_preference(first, second)
        return fs_ppl_preference(first, second)

    def request(self, first: ShownPolicy, second: ShownPolicy) -> _CountdownAnswer:
        if self._stopped:
            raise RuntimeError("this surrogate user has stopped answering")
        answer = self.judge(first, second)
        # Draw the noise coin for every answer, so that noise does not change the
        # random stream's use and noise=0 trials match noiseless ones exactly.
        flip = self._rng.random() < self.config.noise
        if flip:
            answer = -answer
        iterations = int(round(self.config.latency + self.config.fatigue * self.answers_given))
        self.answers_given += 1
        return _CountdownAnswer(answer, iterations)
