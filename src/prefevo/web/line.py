"""A line of search: one thread running a trial from a checkpoint, the live search
or a look-ahead that has assumed an answer (see :mod:`prefevo.web.session`).

A line gives its trial a :class:`~prefevo.web.human.HumanUser` and is that user's
:class:`~prefevo.web.human.LineHandle`: the pairs the search asks go to the line's
owner (:class:`LineOwner`, which the session is: its ``on_question`` callback), and so
does each generation's end. The owner is passed in, so that this module does not
import the session back. A look-ahead stops ``ahead_limit`` generations on and waits
to be chosen; a cancelled line unwinds at its next check.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from prefevo.config import TrialConfig
from prefevo.run.offload import Work
from prefevo.run.trial import Trial
from prefevo.store.records import GenerationRecord
from prefevo.users.base import PendingAnswer, ShownPolicy
from prefevo.variants import variant
from prefevo.web.compute import ComputeSlots
from prefevo.web.db import Checkpoint, Snapshot
from prefevo.web.human import AnswerSlot, GivenAnswer, HumanUser, LineCancelled

log = logging.getLogger(__name__)


class LineOwner(Protocol):
    """What a line needs of the session that runs it: its settings, its condition
    variable, and the callbacks a line calls as its search goes on."""

    config: TrialConfig
    threads: int
    cond: threading.Condition
    compute: ComputeSlots | None
    """Turns at the processor shared with the server's other searches (None: none)."""
    work: Work
    """Where the trial's simulations and fits run (prefevo.run.offload)."""

    def on_question(self, line: Line, first: ShownPolicy, second: ShownPolicy) -> PendingAnswer:
        """The search asks the person to compare a pair."""

    def on_generation(self, line: Line, record: GenerationRecord) -> None:
        """A generation ended."""

    def on_finished(self, line: Line) -> None:
        """The trial ran its last generation."""

    def on_failed(self, line: Line, error: Exception) -> None:
        """The trial raised."""


@dataclass
class Asked:
    """A pair a line wants the person to compare."""

    generation: int
    first: ShownPolicy
    second: ShownPolicy
    last_of_round: bool
    slot: AnswerSlot = field(default_factory=AnswerSlot)
    model_snapshot: Any = None
    """(model, committee) when the pair was asked: what look-aheads continue from."""


@dataclass
class Best:
    """The member of a population that ends nearest the target (eq. 7)."""

    key: int
    genome: np.ndarray
    d_end: float
    generation: int


class Line(threading.Thread):
    """One thread running a trial from a checkpoint: the live search or a look-ahead."""

    def __init__(
        self,
        session: LineOwner,
        trial: Trial,
        replay: list[GivenAnswer],
        *,
        live: bool,
        name: str,
        model_snapshot: Any = None,
        ahead_limit: int | None = None,
    ) -> None:
        super().__init__(name=name, daemon=True)
        self.session = session
        self.trial = trial
        self._live = live
        self.cancelled = False
        self.ahead_limit = ahead_limit
        self.steps_run = 0
        self.parked: Asked | None = None
        self.forks: dict[int, Line] = {}
        self.finished = False
        self.error: str | None = None
        self.records: list[dict[str, Any]] = []
        self.checkpoints: list[Checkpoint] = []
        self.snapshots: list[Snapshot] = []
        """What the line produced and the session has not stored yet (a look-ahead's
        until it is chosen)."""
        self.best: Best | None = None
        self._holding = False
        """Whether this line holds a slot of the session's ComputeSlots now."""
        restored = trial.user
        hook = None
        if model_snapshot is not None:

            def hook() -> None:
                # the live line's model, trained while this round's pairs were shown
                trial.restore_model_state(model_snapshot)

        cfg = session.config
        stop = cfg.task.cleared_y if variant(cfg.variant).user_stops_past_barrier else None
        user = HumanUser(stop, replay, hook, passes_needed=cfg.stop_after_passes)
        user.carry_stop_from(restored)
        user.attach(self)
        trial.user = user
        # a look-ahead shares the cores with two others; the live line has them all
        trial.threads = session.threads if live else 1
        trial.work = session.work

    # --- LineHandle ---------------------------------------------------------------

    @property
    def live(self) -> bool:
        return self._live

    def make_live(self, threads: int) -> None:
        """This look-ahead is chosen: it becomes the live search, with every core."""
        self._live = True
        self.trial.threads = threads  # read at its next generation

    def check(self) -> None:
        if self.cancelled:
            raise LineCancelled(self.name)

    def wait(self, until: Callable[[], bool]) -> None:
        with self._turn_given_up(), self.session.cond:
            while not until():
                self.check()
                self.session.cond.wait(0.5)
        self.check()

    def pause(self, seconds: float) -> None:
        """Sleep, the processor given up meanwhile (between two bursts of training)."""
        with self._turn_given_up():
            time.sleep(seconds)
        self.check()

    @contextmanager
    def _turn_given_up(self) -> Iterator[None]:
        """Give the compute slot back while waiting, and take a turn again after."""
        compute = self.session.compute
        if compute is None or not self._holding:
            yield
            return
        compute.release()
        self._holding = False
        try:
            yield
        finally:
            compute.acquire()
            self._holding = True

    @contextmanager
    def _turn(self) -> Iterator[None]:
        """A turn at the processor for one generation (its waits give it up)."""
        compute = self.session.compute
        if compute is None:
            yield
            return
        compute.acquire()
        self._holding = True
        try:
            yield
        finally:
            self._holding = False
            compute.release()

    def ask(self, first: ShownPolicy, second: ShownPolicy) -> PendingAnswer:
        return self.session.on_question(self, first, second)

    # --- the thread ---------------------------------------------------------------

    def run(self) -> None:
        try:
            while not self.trial.done:
                ahead = self.ahead_limit
                if not self._live and ahead is not None and self.steps_run >= ahead:
                    self.wait(lambda: self._live)  # far enough ahead: wait to be chosen
                with self._turn():
                    self.check()
                    record = self.trial.step()
                    self.steps_run += 1
                    self.session.on_generation(self, record)
            self.session.on_finished(self)
        except LineCancelled:
            return
        except Exception as error:
            log.exception("line %s failed", self.name)
            self.session.on_failed(self, error)


def best_of(trial: Trial) -> Best | None:
    """The member of the trial's final population as it stands (its population, or a
    quality-diversity search's best elites: Trial.final_population) ending nearest the
    target (eq. 7), if evaluated: the robot the trial would end with now."""
    if trial.generation == 0:
        return None
    final = trial.final_population()
    d_end = final["d_end"]
    if not np.isfinite(d_end).any():
        return None
    row = int(np.nanargmin(d_end))
    return Best(
        key=int(final["ids"][row]),
        genome=final["genomes"][row].copy(),
        d_end=float(d_end[row]),
        generation=trial.generation - 1,
    )
