"""The one clock every timeout of a study's server reads: a monotonic one.

A participant's time limit, their silence (:data:`prefevo.web.study.server.LEFT_AFTER_MINUTES`)
and a crowd's open pair (its ``crowd_timeout_seconds``) are all measured on
:class:`StudyClock`, which reads ``time.monotonic`` (or the clock a test gives it):
setting the machine's clock, or its stepping by NTP, moves none of them. The times the
store keeps (a consent, an answer, a trial's end) are the wall clock's, for the
researcher to read; the clock puts a stored time on its own scale by the difference
between the two clocks, read once when it is made (:meth:`StudyClock.at`), and stamps
what it stores as that difference plus its own reading (:meth:`StudyClock.stamp`), which
reads as the wall clock's and never runs back within one run of the server.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class StudyClock:
    """``monotonic``: the clock every timeout reads (seconds); ``wall``: read once, to
    place the stored times (seconds since the epoch) on it."""

    def __init__(
        self,
        monotonic: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self._monotonic = monotonic
        self._offset = wall() - monotonic()

    def __call__(self) -> float:
        """Now, on the monotonic clock."""
        return self._monotonic()

    def stamp(self) -> float:
        """Now, as the store keeps a time (seconds since the epoch)."""
        return self._monotonic() + self._offset

    def at(self, stored: float) -> float:
        """A stored time (seconds since the epoch) on the monotonic clock."""
        return stored - self._offset

    def since(self, stored: float) -> float:
        """Seconds from a stored time to now, on the monotonic clock."""
        return self._monotonic() - self.at(stored)


__all__ = ["StudyClock"]
