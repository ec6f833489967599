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
    start_hips: tuple[float, float, float, float] | None = None
    """The hips' start angles (radians) of the run shown: under fresh starts its latest
    evaluation's first (``Task.fresh_starts``), so that a person's replay is the walk
    the surrogate would judge; None: the task's own start."""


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
