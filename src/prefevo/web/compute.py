"""Turns at the processor for the searches of one server (``prefevo study``).

Every participant's search runs in a thread of the server's one Python process, and
its model trains whenever no answer is in (section 2.2.1), in pure Python that holds
the GIL. Twenty such threads, and three look-aheads each at the end of a round, leave
an HTTP handler waiting behind all of them for every switch of the GIL: under the
load test (tests/test_web_load.py) a page's request took seconds. :class:`ComputeSlots`
lets only ``slots`` searches compute at once (by default as many as the processor has
cores, which is all that can run at once anyway), each in turn, first come first
served: a search holds a slot while it simulates or trains and gives it back whenever
it waits for a person, so the others, and the HTTP handlers, get the processor.
"""

from __future__ import annotations

import os
import threading
from collections import deque


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class ComputeSlots:
    """A fair semaphore: :meth:`acquire` waits its turn, :meth:`release` hands the slot
    to the longest waiting thread (a releasing thread that asks again queues behind
    it, so no search can keep the processor to itself)."""

    def __init__(self, slots: int | None = None) -> None:
        self.slots = available_cores() if slots is None else slots
        if self.slots < 1:
            raise ValueError(f"slots must be at least 1, got {self.slots!r}")
        self._free = self.slots
        self._queue: deque[threading.Event] = deque()
        self._lock = threading.Lock()

    def acquire(self) -> None:
        with self._lock:
            if self._free and not self._queue:
                self._free -= 1
                return
            turn = threading.Event()
            self._queue.append(turn)
        turn.wait()  # set by release(), which hands its slot over

    def release(self) -> None:
        with self._lock:
            if self._queue:
                self._queue.popleft().set()
            else:
                self._free += 1

    @property
    def waiting(self) -> int:
        """Threads waiting for a slot."""
        with self._lock:
            return len(self._queue)


__all__ = ["ComputeSlots", "available_cores"]
