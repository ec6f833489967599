"""The user a person plays: the :class:`~prefevo.users.base.User` protocol over a web page.

The search calls :meth:`HumanUser.request` with a pair and then polls the returned
answer, training the user model between polls, exactly as with a surrogate: section
2.2.1, "backpropagation continues to iterate ... until the user supplies a new
preference". Here the poll reads a thread-safe slot that the HTTP handler fills once
the answer is safely stored. Nothing in the search knows a person is there.

A human user belongs to one *line* of search (:class:`prefevo.web.line.Line`): the
live search, or a look-ahead that has assumed an answer. Two more duties follow:

* **Replay**: after a restart or an undo, the search resumes from a checkpoint at the
  start of the round in progress and the user first gives back the answers already
  stored for that round, at once (the same pairs come out again: trials are
  deterministic given the seed). A pair that differs from the stored one is an error.
* **Cancellation**: a line that is no longer wanted (another answer was given, an
  undo, a shutdown) raises :class:`LineCancelled` from inside the search's call, which
  unwinds that thread.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from prefevo.users.base import MemberAnswer, PendingAnswer, ShownPolicy, StopsPastTheBarrier


class LineCancelled(Exception):
    """This line of search is no longer wanted; its thread ends."""


class ReplayMismatch(RuntimeError):
    """The search asked a different pair than the one stored for this question."""


@dataclass(frozen=True)
class GivenAnswer:
    """An answer to give back without asking: stored before, or assumed by a look-ahead."""

    first_key: int
    second_key: int
    answer: int | list[MemberAnswer]
    """The person's answer, or a crowd's (prefevo.web.study.crowd): every answer to the pair."""
    generation: int


class AnswerSlot:
    """A one-shot, thread-safe place for one answer (+1, -1 or 0)."""

    def __init__(self) -> None:
        self._value: int | None = None
        self._lock = threading.Lock()

    def put(self, value: int) -> None:
        with self._lock:
            if self._value is not None:
                raise RuntimeError("this pair was answered already")
            self._value = value

    def peek(self) -> int | None:
        with self._lock:
            return self._value


class LineHandle(Protocol):
    """What a human user needs of the line it belongs to."""

    @property
    def live(self) -> bool: ...

    def check(self) -> None:
        """Raise LineCancelled if the line is no longer wanted."""
        ...

    def wait(self, until: Callable[[], bool]) -> None:
        """Block until ``until()`` holds (re-checked on every change), or raise LineCancelled."""
        ...

    def pause(self, seconds: float) -> None:
        """Sleep (the processor given to the server's other searches meanwhile)."""
        ...

    def ask(self, first: ShownPolicy, second: ShownPolicy) -> PendingAnswer:
        """Put a new pair before the person (or a crowd of people)."""
        ...


class _Given:
    def __init__(self, answer: int | list[MemberAnswer]) -> None:
        self._answer = answer

    def poll(self, trained: int) -> int | list[MemberAnswer] | None:
        return self._answer


class HumanPending:
    """A pair before the person. :meth:`poll` returns None until the answer is in.

    ``block``: wait inside poll instead of returning None, so the search does not
    train meanwhile. Used for the last pair of a round while look-aheads run the next
    generations for each possible answer: training now would be thrown away, and
    the cores are better spent on the look-aheads (see :mod:`prefevo.web.session`).
    A line that is only a look-ahead always waits until it becomes live.
    """

    _MIN_GAP = 0.002
    _IDLE_SLEEP = 0.02
    _YIELD = 0.001

    def __init__(self, line: LineHandle, slot: AnswerSlot, block: bool) -> None:
        self._line = line
        self.slot = slot
        self.block = block
        self._last_poll = time.perf_counter()

    def poll(self, trained: int) -> int | None:
        self._line.check()
        if not self._line.live:
            self._line.wait(lambda: self._line.live)
        if self.block:
            self._line.wait(lambda: self.slot.peek() is not None)
            return self.slot.peek()
        value = self.slot.peek()
        if value is not None:
            return value
        # section 2.2.1: the model trains until the answer arrives (the caller trains
        # one burst whenever this returns None)
        now = time.perf_counter()
        # Training is pure Python in bursts and holds the GIL; a short sleep between
        # bursts lets the HTTP server's thread in at once instead of after a switch
        # interval per system call. A poll right after the previous one means nothing
        # was trained (one ranked policy cannot train): sleep longer instead of spinning.
        self._line.pause(self._IDLE_SLEEP if now - self._last_poll < self._MIN_GAP else self._YIELD)
        self._last_poll = time.perf_counter()
        return None


class HumanUser(StopsPastTheBarrier):
    """A person answering through the web page; see the module docstring.

    Args:
        stop_above_y: FS-PPL's stop (section 2.3): once a robot the person was shown
            got past the barrier (y above this), the page stops asking and the fitness
            function guides the rest of the search. None: never stop (PPL).
        passes_needed: beyond the paper, stop only once this many looks in a row got
            past (``TrialConfig.stop_after_passes``; 1 is the paper's rule).
        replay: answers to give back, in order, before asking the person anything.
        on_first_request: called once, before the first pair is answered or asked
            (a look-ahead puts the live search's current user model in place here).
    """

    def __init__(
        self,
        stop_above_y: float | None,
        replay: list[GivenAnswer] | None = None,
        on_first_request: Callable[[], None] | None = None,
        passes_needed: int = 1,
    ) -> None:
        self._set_stop(stop_above_y, passes_needed)
        self._stopped = False
        self._replay = list(replay or [])
        self._on_first_request = on_first_request
        self._line: LineHandle | None = None

    def attach(self, line: LineHandle) -> None:
        self._line = line

    @property
    def replaying(self) -> bool:
        return bool(self._replay)

    def stop(self) -> None:
        """Stop answering for good (FS-PPL's user once a robot got past the barrier;
        a restored session whose person had stopped)."""
        self._stopped = True

    def request(self, first: ShownPolicy, second: ShownPolicy) -> PendingAnswer:
        if self._line is None:
            raise RuntimeError("a human user must be attached to a line before it is asked")
        self._line.check()
        if self._on_first_request is not None:
            hook, self._on_first_request = self._on_first_request, None
            hook()
        if self._replay:
            given = self._replay.pop(0)
            if (given.first_key, given.second_key) != (first.key, second.key):
                raise ReplayMismatch(
                    f"the search asked policies ({first.key}, {second.key}) where the session "
                    f"stored an answer to ({given.first_key}, {given.second_key}); the "
                    "database was written by a different version of prefevo"
                )
            return _Given(given.answer)
        return self._line.ask(first, second)

    # A checkpoint pickles the trial and so its user: keep only what lasts.
    def __getstate__(self) -> dict[str, Any]:
        return {
            "stop_above_y": self.stop_above_y,
            "_stopped": self._stopped,
            "passes_needed": self.passes_needed,
            "passes_in_a_row": self.passes_in_a_row,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        # sessions stored before the streak was kept: the paper's rule, no streak yet
        self.__init__(  # type: ignore[misc]
            state["stop_above_y"], passes_needed=int(state.get("passes_needed", 1))
        )
        self._stopped = bool(state["_stopped"])
        self.passes_in_a_row = int(state.get("passes_in_a_row", 0))

    def carry_stop_from(self, earlier: object) -> None:
        """Take the stop's state (stopped, the streak) of the user this one replaces."""
        if isinstance(earlier, HumanUser):
            self._stopped = earlier._stopped
            self.passes_in_a_row = earlier.passes_in_a_row

    def __deepcopy__(self, memo: dict[int, Any]) -> HumanUser:
        clone = HumanUser(self.stop_above_y, passes_needed=self.passes_needed)
        clone.carry_stop_from(self)
        return clone


__all__ = [
    "AnswerSlot",
    "GivenAnswer",
    "HumanPending",
    "HumanUser",
    "LineCancelled",
    "ReplayMismatch",
]
