"""The pair on screen, and what an answer to it is: checked, and made a stored row.

:class:`Pending` is the pair the person sees (left and right as shown);
:func:`answer_row` checks an answer against it and gives the row that
:meth:`prefevo.web.db.SessionDB.insert_answer` stores, or raises :class:`Conflict`
(HTTP 409) or :class:`InvalidAnswer` (HTTP 422). Nothing here holds a lock or
touches the store.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from prefevo.users.base import ShownPolicy

if TYPE_CHECKING:
    from prefevo.web.line import Asked, Line

Choice = Literal["left", "right", "cant_tell"]


class Conflict(Exception):
    """The request cannot be applied to the session as it is now (HTTP 409)."""


class InvalidAnswer(ValueError):
    """An answer whose values cannot be true, e.g. a pair watched for longer than it
    has been on offer (HTTP 422)."""


@dataclass
class Pending:
    """The pair on screen."""

    question: int
    """How many answers stood when it was shown (0 for the first pair)."""
    asked: Asked
    line: Line
    prepared_at: float
    """When the server put it on offer (time.time()); the person sees it later."""
    swapped: bool
    """True: the search's second policy is shown on the left."""

    @property
    def left(self) -> ShownPolicy:
        return self.asked.second if self.swapped else self.asked.first

    @property
    def right(self) -> ShownPolicy:
        return self.asked.first if self.swapped else self.asked.second


def check_viewed(viewed_seconds: float) -> None:
    """InvalidAnswer unless the viewing time is a finite number >= 0."""
    if not (math.isfinite(viewed_seconds) and viewed_seconds >= 0):
        raise InvalidAnswer(
            f"viewed_ms: must be a finite number >= 0, got {viewed_seconds * 1000!r}"
        )


def answer_row(
    pending: Pending | None,
    question: int,
    choice: Choice,
    request_id: str,
    viewed_seconds: float,
) -> dict[str, Any]:
    """The ``web_answers`` row of an answer to ``question`` on the pair ``pending``.

    ``answer`` is relative to the search's pair order (+1 the first policy, -1 the
    second, 0 can't tell); ``shown_at`` is the time of the answer minus the viewing
    time the page measured. Raises Conflict if ``question`` is not the pair on
    screen, InvalidAnswer if the pair cannot have been watched that long.
    """
    check_viewed(viewed_seconds)
    if pending is None or pending.question != question:
        on_screen = "no pair" if pending is None else f"question {pending.question}"
        raise Conflict(
            f"question {question} is not the pair on screen ({on_screen} is); reload the pair"
        )
    answered_at = time.time()
    on_offer = answered_at - pending.prepared_at
    if viewed_seconds > on_offer:
        viewed_ms, on_offer_ms = viewed_seconds * 1000, on_offer * 1000
        raise InvalidAnswer(
            f"viewed_ms: the page cannot have shown the pair for {viewed_ms:.0f} ms: "
            f"it has been on offer for {on_offer_ms:.0f} ms (after a restart of the "
            "server it is offered anew; reload the pair)"
        )
    asked = pending.asked
    if choice == "cant_tell":
        value = 0
    else:
        chosen = pending.left if choice == "left" else pending.right
        value = 1 if chosen.key == asked.first.key else -1
    return {
        "request_id": request_id,
        "question": question,
        "generation": asked.generation,
        "first_key": asked.first.key,
        "second_key": asked.second.key,
        "left_key": pending.left.key,
        "right_key": pending.right.key,
        "choice": choice,
        "answer": value,
        "shown_at": answered_at - viewed_seconds,
        "answered_at": answered_at,
    }
