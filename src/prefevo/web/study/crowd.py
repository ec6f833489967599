"""A crowd of people answering one trial: a study's condition with ``crowd = k``.

The paper's last line of future work is "combining interactions from multiple users".
A :class:`CrowdSession` is a :class:`~prefevo.web.session.Session` whose pairs are
answered by several people, each through their own token and page (the crowd's
*members*, numbered from 0 as they join). Each pair the search asks is shown to every
member who is present; it stays open until ``needed`` members have answered it, or
until ``timeout_seconds`` have passed since its first answer (so an absent crowd
never lets a pair close unanswered: the search waits for somebody, as it waits for a
lone person). Every answer is committed with its member before it is acknowledged;
once the pair closes, all of them go to the search, which adds them up in P
(:class:`prefevo.users.preferences.PreferenceMatrix`) and trains the user model on
them. A member who has answered the open pair sees it as ``waiting`` until it closes.

What differs from a lone person's session, and why:

* **No look-ahead.** A look-ahead runs on from each possible answer; a crowd's
  answers to the last pair of a round are many, in any mix, so there is nothing to
  run ahead from. After a round the search evolves while the members wait.
* **No undo.** An answer, once given, is one of several the pair closed with; the
  others answered on from it.
* **Restarts.** The stored answers of the round in progress are given back by
  question, each closed question's at once. The last one is closed if it has
  ``needed`` answers or its timeout has passed since its first; otherwise it is put
  before the crowd again with the answers it has, and takes the rest.

Threads: the same lock as the session's; the search's thread closes a pair at its
timeout when it polls (between two bursts of training), an HTTP handler when the
k-th answer comes in.
"""

from __future__ import annotations

import hashlib
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prefevo.config import TrialConfig
from prefevo.users.base import MemberAnswer, PendingAnswer, ShownPolicy
from prefevo.web.db import Checkpoint, SessionDBError, StoredAnswer
from prefevo.web.human import GivenAnswer
from prefevo.web.line import Asked, Line
from prefevo.web.pending import Choice, Conflict, Pending, answer_row, check_viewed
from prefevo.web.session import Session
from prefevo.web.study.clock import StudyClock


@dataclass
class CrowdQuestion:
    """A pair open to the crowd: the answers it has, until it closes."""

    question: int
    first_key: int
    second_key: int
    needed: int
    timeout: float
    answers: list[MemberAnswer] = field(default_factory=list)
    first_at: float | None = None
    """When its first answer came (the server's monotonic clock, StudyClock)."""
    closed: bool = False

    def members(self) -> set[int]:
        return {a.member for a in self.answers}

    def add(self, member: int, answer: int, at: float) -> None:
        self.answers.append(MemberAnswer(member, answer))
        self.first_at = at if self.first_at is None else self.first_at
        self.close_if_due(at)

    def close_if_due(self, now: float) -> bool:
        """Close it once it has ``needed`` answers, or its timeout has run since the
        first; whether it is closed."""
        if not self.closed and len(self.answers) >= self.needed:
            self.closed = True
        if not self.closed and self.first_at is not None and now - self.first_at >= self.timeout:
            self.closed = True
        return self.closed


class CrowdPending:
    """The search's side of an open pair (a PendingAnswer): every answer, once closed."""

    _SLEEP = 0.01

    def __init__(self, session: CrowdSession, line: Line, open_question: CrowdQuestion) -> None:
        self._session = session
        self._line = line
        self._question = open_question

    def poll(self, trained: int) -> list[MemberAnswer] | None:
        self._line.check()
        with self._session.cond:
            if self._question.close_if_due(self._session.clock()):
                self._session.closed(self._question)
                return list(self._question.answers)
        # section 2.2.1: the model trains until the answers are in (the caller trains a
        # burst whenever this returns None); a short sleep lets the HTTP threads in
        self._line.pause(self._SLEEP)
        return None


class CrowdSession(Session):
    """A trial answered by a crowd of people; see the module docstring.

    Args:
        needed: the answers that close a pair (the condition's ``crowd = k``).
        timeout_seconds: how long an open pair waits for more once it has its first.
        clock: the server's clock (:class:`~prefevo.web.study.clock.StudyClock`,
            monotonic), which the timeouts read.
    """

    def __init__(
        self,
        config: TrialConfig,
        db_path: str | Path,
        *,
        needed: int,
        timeout_seconds: float,
        clock: StudyClock | None = None,
        **options: Any,
    ) -> None:
        if needed < 1 or not timeout_seconds > 0:
            raise ValueError("a crowd needs at least 1 answer a pair and a timeout above 0")
        self.needed = needed
        self.timeout = timeout_seconds
        self.clock = StudyClock() if clock is None else clock
        self.open: CrowdQuestion | None = None
        """The pair before the crowd (with :attr:`pending`), or None."""
        self._reopen: CrowdQuestion | None = None
        """After a restart, the stored pair still open, to put before the crowd again."""
        super().__init__(config, db_path, lookahead=False, **options)

    # --- restarts --------------------------------------------------------------------

    def _start_live(self, checkpoint: Checkpoint) -> None:
        answers = self.db.answers()
        replay = answers[checkpoint.answers :]
        if any(a.generation != checkpoint.generation for a in replay):
            raise SessionDBError("stored answers and checkpoints disagree; the file is damaged")
        by_question: dict[int, list[StoredAnswer]] = {}
        for answer in replay:
            by_question.setdefault(answer.question, []).append(answer)
        given = [_given(group) for group in by_question.values()]
        self._reopen = None
        if by_question:
            number, last = max(by_question.items())
            held = CrowdQuestion(
                number, last[0].first_key, last[0].second_key, self.needed, self.timeout
            )
            for answer in last:  # stored with the wall clock's time: on the timeouts' clock
                held.add(_member(answer), answer.answer, self.clock.at(answer.answered_at))
            if not held.close_if_due(self.clock()):
                given.pop()  # still open: before the crowd again, with what it has
                self._reopen = held
        self._start_line(checkpoint, given)

    # --- pairs and answers -------------------------------------------------------------

    def on_question(self, line: Line, first: ShownPolicy, second: ShownPolicy) -> PendingAnswer:
        trial = line.trial
        asked = Asked(trial.generation, first, second, last_of_round=False)
        self.replays.ensure(
            [first.key, second.key],
            [first.genome, second.genome],
            [first.start_hips, second.start_hips],
        )
        with self.cond:
            line.check()
            held, self._reopen = self._reopen, None
            if held is None or (held.first_key, held.second_key) != (first.key, second.key):
                number = self.db.count_questions()
                held = CrowdQuestion(number, first.key, second.key, self.needed, self.timeout)
            digest = hashlib.sha256(
                f"{self.salt}:{held.question}:{first.key}:{second.key}".encode()
            ).digest()
            line.parked = asked
            self.pending = Pending(
                held.question, asked, line, prepared_at=time.time(), swapped=bool(digest[0] & 1)
            )
            self.open = held
            self.cond.notify_all()
        return CrowdPending(self, line, held)

    def closed(self, question: CrowdQuestion) -> None:
        """The pair closed: off every member's screen (lock held)."""
        if self.open is question:
            self.open = None
            self.pending = None
            if self.live is not None:
                self.live.parked = None
            self.cond.notify_all()

    def answer(
        self,
        question: int,
        choice: Choice,
        request_id: str,
        viewed_seconds: float = 0.0,
        member: int | None = None,
    ) -> tuple[StoredAnswer, bool]:
        """Store member ``member``'s answer to the pair before the crowd (see
        :meth:`Session.answer`); the pair closes with the ``needed``-th. Conflict if
        the pair closed, or this member answered it already."""
        if member is None:
            raise Conflict("a crowd's trial takes answers from its members only")
        check_viewed(viewed_seconds)
        with self.cond:
            earlier = self.db.answer_by_request(request_id, member)
            if earlier is not None:
                if (earlier.question, earlier.choice) != (question, choice):
                    raise Conflict(f"request id {request_id!r} was used for another answer")
                return earlier, True
            held = self.open
            if held is not None and held.close_if_due(self.clock()):
                self.closed(held)  # its timeout ran out before this answer came
                held = None
            if held is not None and held.question == question and member in held.members():
                raise Conflict(
                    f"you answered question {question} already; it closes once "
                    f"{self.needed} have answered it or its time runs out"
                )
            row = answer_row(self.pending, question, choice, request_id, viewed_seconds)
            assert held is not None  # answer_row found the pair on screen
            try:
                stored = self.db.insert_answer({**row, "member": member})
            except sqlite3.IntegrityError as error:
                raise Conflict(f"answer not stored: {error}") from None
            held.add(member, stored.answer, self.clock())
            if held.closed:
                self.closed(held)
            self.cond.notify_all()
            return stored, False

    def undo(self, request_id: str) -> tuple[StoredAnswer, bool]:
        raise Conflict(
            "in a crowd's trial an answer is not taken back: the pair closed with the "
            "others' answers too"
        )

    def waiting_for_others(self, member: int | None) -> bool:
        """Whether ``member`` has answered the open pair, which waits for the others."""
        with self.cond:
            held = self.open
            return held is not None and member in held.members()


def _member(answer: StoredAnswer) -> int:
    if answer.member is None:
        raise SessionDBError("a crowd's answer without its member; the file is damaged")
    return answer.member


def _given(group: list[StoredAnswer]) -> GivenAnswer:
    """A closed question's answers, given back to the search at once."""
    first = group[0]
    answers = [MemberAnswer(_member(a), a.answer) for a in group]
    return GivenAnswer(first.first_key, first.second_key, answers, first.generation)


__all__ = ["CrowdPending", "CrowdQuestion", "CrowdSession"]
