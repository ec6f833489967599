"""One protocol for every user: a surrogate program or a person at a web page.

The search asks a user to compare two shown policies with :meth:`User.request`,
then polls the returned :class:`PendingAnswer` and trains the user model between
polls, as the paper trains "until the user supplies a new preference". A
surrogate answers after a set number of polls (its latency, in training
iterations); a person answers when they click.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class ShownPolicy:
    """What a user is shown of one policy: its key and what it did."""

    key: int
    """The policy's unique id in the search."""
    d_edge: float
    """Eq. 6 (surrogates read it; a person judges the replay)."""
    d_end: float
    """Eq. 7."""
    max_y: float
    position_half: tuple[float, float]
    position_end: tuple[float, float]
    genome: np.ndarray
    """The 40 weights, so that a replay can be simulated for a person."""
    start_hips: tuple[float, ...] | None = None
    """The hips' start angles (radians) of the run shown: under fresh starts its latest
    evaluation's first (``Task.fresh_starts``), so that a person's replay is the walk
    the surrogate would judge; a fifth value, the obstacles' shift along x, in a world
    that places them (``Task.placement_x_m``); None: the task's own start."""


@dataclass(frozen=True)
class MemberAnswer:
    """One crowd member's answer to a pair (prefevo.users.crowd)."""

    member: int
    """The member's index in the crowd (a surrogate's place, a participant's number)."""
    answer: int
    """+1 first preferred, -1 second, 0 can't tell."""


class PendingAnswer(Protocol):
    """A comparison in progress."""

    def poll(self, trained: int) -> int | list[MemberAnswer] | None:
        """The answer (+1 first preferred, -1 second, 0 can't tell) once given, else None;
        a crowd's: the answers its members gave, once the pair is closed (none, where
        every member skipped it).

        ``trained`` is the number of training iterations the user model ran since
        the pair was shown or since the previous poll (a surrogate's clock).
        """
        ...


class StopsPastTheBarrier:
    """Section 2.3's stop, for every user who can be FS-PPL's: a surrogate, a crowd of
    them (who share one stop, since they watch the same robots) and a person.

    The user stops answering for good once a look got past the barrier (a highest y
    above ``stop_above_y``); beyond the paper, only once ``passes_needed`` looks in a
    row did (the paper: 1). ``stop_above_y`` None: never stop (PPL). The attributes
    are the instance's own, set where they were before this class held the rule, so
    that checkpoints pickle as they did and those pickled earlier load unchanged.
    """

    stop_above_y: float | None = None
    passes_needed = 1
    passes_in_a_row = 0
    """Class defaults: users pickled before the streak existed stop at the first pass."""
    _stopped = False

    def _set_stop(self, stop_above_y: float | None, passes_needed: int) -> None:
        if passes_needed < 1:
            raise ValueError(f"passes_needed must be at least 1, got {passes_needed!r}")
        self.stop_above_y = stop_above_y
        self.passes_needed = passes_needed

    @property
    def active(self) -> bool:
        return not self._stopped

    def observe(self, max_y: np.ndarray) -> None:
        """One call is one look: the search calls this with the highest y of the
        policies the stop rule counts, a generation's simulated policies ("any") or
        one robot the user has just watched for the first time ("shown"). A look
        passes if any of them got past."""
        if self.stop_above_y is None:
            return
        passed = bool(np.any(np.asarray(max_y) > self.stop_above_y))
        self.passes_in_a_row = self.passes_in_a_row + 1 if passed else 0
        if self.passes_in_a_row >= self.passes_needed:
            self._stopped = True


class User(Protocol):
    """Anyone who compares policies: a surrogate user or a person."""

    @property
    def active(self) -> bool:
        """False once the user has stopped answering for good."""
        ...

    def observe(self, max_y: np.ndarray) -> None:
        """See the highest y each newly evaluated policy reached (FS-PPL's stop rule)."""
        ...

    def request(self, first: ShownPolicy, second: ShownPolicy) -> PendingAnswer:
        """Show a pair; answer through the returned :class:`PendingAnswer`."""
        ...
