"""A person's session: the search running in the background, answers in, pairs out.

The search is :class:`prefevo.run.trial.Trial`, unchanged, run generation by generation
in a background thread: a *line* (:mod:`prefevo.web.line`). Its
:class:`~prefevo.web.human.HumanUser` puts each pair the search asks before the
person (:func:`prefevo.web.views.pair`) and hands the answer back once it is stored
(:meth:`Session.answer`). While the person watches, the line trains the user model,
as the paper does (section 2.2.1).

**Looking ahead.** Within a query round the next pair is known at once (the new
policy meets every policy shown before it, section 2.2.1). After the last pair of a
round, though, the search evolves ``query_interval`` generations (section 2.2.2:
ten) before it draws the next policy. So that the next pair is ready before the
person answers, the session starts, when that last pair is shown, one look-ahead
line per possible answer (+1, -1, can't tell): each restores the round's checkpoint,
takes the live line's current user model, gives back the round's stored answers and
its assumed one, and runs on until it has the next pair (or ``query_interval + 1``
generations). The answer picks one look-ahead, which becomes the live line; the
others and the old line are cancelled. The model does not train during that last
pair (that training would be thrown away with the old line); it trains while every
other pair is on screen.

**Nothing lost.** The session is a trial of a results store (:mod:`prefevo.web.db`).
Every answer is committed there, as the trial's preference, before it is acknowledged
or given to the search. The live line stores its generation records, a snapshot of
its population every few generations and a checkpoint at each generation boundary;
once the search has run to its end, the trial's result. A restart, or an undo,
restores the latest checkpoint taken before the answers that stand and replays the
stored answers of the round in progress: trials are deterministic given the seed, so
the same pairs come out again.

The session's place in its store (its meta, its secret, its permissions) is
:mod:`prefevo.web.session_file`; a line of search is :class:`prefevo.web.line.Line`;
the pair on screen and the checks of an answer are :mod:`prefevo.web.pending`; what
the HTTP endpoints read of a session is :mod:`prefevo.web.views`.

Threads: HTTP handlers and lines share one lock (with a condition variable). No
method holds it while simulating or training.
"""

from __future__ import annotations

import hashlib
import logging
import sqlite3
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from prefevo.config import TrialConfig
from prefevo.robot.evaluate import default_threads
from prefevo.run.offload import IN_PROCESS, Work
from prefevo.run.trial import Trial
from prefevo.run.workers import SNAPSHOT_EVERY
from prefevo.store import Store
from prefevo.store.records import GenerationRecord
from prefevo.users.base import PendingAnswer, ShownPolicy
from prefevo.variants import variant
from prefevo.web.compute import ComputeSlots
from prefevo.web.db import DEFAULT_SESSION, Checkpoint, SessionDB, SessionDBError, StoredAnswer
from prefevo.web.human import GivenAnswer, HumanPending
from prefevo.web.line import Asked, Best, Line, best_of
from prefevo.web.pending import Choice, Conflict, InvalidAnswer, Pending, answer_row, check_viewed
from prefevo.web.replay import ReplayCache, scene
from prefevo.web.session_file import open_session_file

__all__ = ["ANSWER_VALUES", "Choice", "Conflict", "InvalidAnswer", "Pending", "Session"]

log = logging.getLogger(__name__)

#: Look-aheads, one per possible answer (the order they are started in).
ANSWER_VALUES = (1, -1, 0)


class Session:
    """One person's session, stored in the results store ``db_path``; see the module
    docstring.

    Args:
        config: the trial (variant ppl or fs-ppl). A store that holds a session
            must hold this same configuration.
        experiment: the store's experiment a new session's trial joins (or creates);
            default ``person`` (:data:`prefevo.vocabulary.PERSON_EXPERIMENT`).
        name: the session's name in the store (one store may hold many: one per
            person, say); the session of that name is resumed or begun.
        lookahead: run the next generations ahead for each possible answer at the
            end of a round (see the module docstring).
        threads: simulation threads of the live line (default: the cores available);
            look-aheads use one each.
    """

    def __init__(
        self,
        config: TrialConfig,
        db_path: str | Path,
        *,
        experiment: str | None = None,
        name: str = DEFAULT_SESSION,
        lookahead: bool = True,
        threads: int | None = None,
        allow_engine_change: bool = False,
        compute: ComputeSlots | None = None,
        store: Store | None = None,
        work: Work = IN_PROCESS,
    ) -> None:
        """``allow_engine_change``: a session stored under another engine goes on under
        this one, the change recorded (:class:`prefevo.store.EngineMismatch` without).
        ``compute``: turns at the processor its lines share with other sessions'
        (:mod:`prefevo.web.compute`; None: its lines compute whenever they can).
        ``store``: an open store of ``db_path`` to share (a study's), left open.
        ``work``: where its lines' simulations and fits, and its replays, run
        (:mod:`prefevo.run.offload`: by default in their own threads; a study's server
        gives its worker processes)."""
        if not variant(config.variant).uses_user:
            raise ValueError(f"the {config.variant} variant asks no one; use ppl or fs-ppl")
        self.config = config
        self.lookahead = lookahead
        self.threads = default_threads() if threads is None else threads
        self.compute = compute
        self.work = work
        self.db = SessionDB(db_path, name, allow_engine_change=allow_engine_change, store=store)
        self.lock = threading.RLock()
        self.cond = threading.Condition(self.lock)
        # the trial's robot (v2's photosensors are directional): the walks evaluated
        self.replays = ReplayCache(config.task, config.robot, work=work)
        self.scene = scene(config.task, config.robot)
        self.pending: Pending | None = None
        self.live: Line | None = None
        self.error: str | None = None
        self._lines: set[Line] = set()
        """Lines that may still be chosen (the live one and its look-aheads)."""
        self._threads: list[Line] = []
        """Every line started, cancelled ones included, to be joined on close."""
        self.records: list[dict[str, Any]] = []
        """The generation records of the search so far, as stored."""
        self.best_robot: Best | None = None
        """The best robot of the live line's latest population."""
        self._closed = False
        self._line_count = 0
        try:
            self.salt, self.web_secret = open_session_file(self.db, config, experiment)
        except BaseException:
            self.db.close()
            raise

    # --- lifecycle ----------------------------------------------------------------------

    def start(self) -> None:
        """Resume (or begin) the search from the stored state."""
        with self.cond:
            self.records = self.db.records()
            checkpoint = self.db.latest_checkpoint(self.db.count_answers())
            if checkpoint is None:
                raise SessionDBError("the session has no checkpoint to start from")
            self.db.mark_running()
            self._start_live(checkpoint)

    def _start_live(self, checkpoint: Checkpoint) -> None:
        answers = self.db.answers()
        replay = answers[checkpoint.answers :]
        if any(a.generation != checkpoint.generation for a in replay):
            raise SessionDBError("stored answers and checkpoints disagree; the file is damaged")
        self._start_line(checkpoint, [_given(a) for a in replay])

    def _start_line(self, checkpoint: Checkpoint, replay: list[GivenAnswer]) -> None:
        """The live line from ``checkpoint``, giving ``replay`` back first (lock held)."""
        trial = Trial.restore(checkpoint.blob, self.config)
        self.best_robot = best_of(trial)
        line = self._new_line(trial, replay, live=True)
        self.live = line
        line.start()

    def _new_line(self, trial: Trial, replay: list[GivenAnswer], **options: Any) -> Line:
        self._line_count += 1
        kind = "live" if options.get("live") else "ahead"
        line = Line(self, trial, replay, name=f"prefevo-{kind}-{self._line_count}", **options)
        self._lines.add(line)
        self._threads = [t for t in self._threads if t.is_alive()] + [line]
        return line

    def close(self, timeout: float = 10.0) -> None:
        """Stop every line and close the database (what is stored stays)."""
        with self.cond:
            if self._closed:
                return
            self._closed = True
            lines = list(self._threads)
            for line in lines:
                line.cancelled = True
            self.cond.notify_all()
        deadline = time.monotonic() + timeout
        for line in lines:
            if line.is_alive():
                line.join(max(0.0, deadline - time.monotonic()))
        self.db.close()

    # --- called by lines (on their threads) -------------------------------------------

    def on_generation(self, line: Line, record: GenerationRecord) -> None:
        trial = line.trial
        blob = trial.checkpoint()
        checkpoint = Checkpoint(trial.generation, len(trial.preferences.history), blob)
        best = best_of(trial)
        search = trial.search
        snapshot = None
        if trial.generation % SNAPSHOT_EVERY == 0:  # as an experiment's trials keep them
            copies = (search.genomes.copy(), search.ids.copy(), search.ages.copy())
            snapshot = (trial.generation, *copies)
        with self.cond:
            line.check()
            line.records.append(record.as_dict())
            line.checkpoints.append(checkpoint)
            if snapshot is not None:
                line.snapshots.append(snapshot)
            line.best = best
            if line.live:
                self._flush(line)
            self.cond.notify_all()

    def _flush(self, line: Line) -> None:
        """Store what a live line produced (lock held)."""
        self.db.put_progress(
            line.records, line.checkpoints, self.config.query_interval, line.snapshots
        )
        by_generation = {r["generation"]: r for r in self.records}
        by_generation.update({r["generation"]: r for r in line.records})
        self.records = [by_generation[g] for g in sorted(by_generation)]
        if line.best is not None:
            self.best_robot = line.best
        line.records, line.checkpoints, line.snapshots = [], [], []
        if line.finished:
            self.db.finish(line.trial.result())

    def on_finished(self, line: Line) -> None:
        with self.cond:
            line.finished = True
            if line.live:
                self.db.finish(line.trial.result())  # a look-ahead's, once it is chosen
            self.cond.notify_all()

    def on_failed(self, line: Line, error: Exception) -> None:
        with self.cond:
            line.error = f"{type(error).__name__}: {error}"
            if line.live:
                self.error = line.error
            self.cond.notify_all()

    def on_question(self, line: Line, first: ShownPolicy, second: ShownPolicy) -> PendingAnswer:
        trial = line.trial
        rows = trial.preferences.index(first.key), trial.preferences.index(second.key)
        n = len(trial.preferences)
        last = rows == (n - 2, n - 1)  # section 2.2.1: the new policy meets the last one
        asked = Asked(trial.generation, first, second, last)
        if last and self.lookahead:
            asked.model_snapshot = trial.model_state()
        # the replays are simulated now, so the pair is complete when it is shown
        self.replays.ensure(
            [first.key, second.key],
            [first.genome, second.genome],
            [first.start_hips, second.start_hips],
        )
        with self.cond:
            line.check()
            line.parked = asked
            if line.live:
                self._publish(line, asked)
            self.cond.notify_all()
        return HumanPending(line, asked.slot, block=last and self.lookahead)

    # --- pairs and answers ---------------------------------------------------------------

    def _publish(self, line: Line, asked: Asked) -> None:
        """Put a line's pair on screen (lock held) and, after a round's last pair, look ahead."""
        question = self.db.count_answers()
        digest = hashlib.sha256(
            f"{self.salt}:{question}:{asked.first.key}:{asked.second.key}".encode()
        ).digest()
        # left/right order: unbiased, and the same after a refresh or a restart
        self.pending = Pending(
            question, asked, line, prepared_at=time.time(), swapped=bool(digest[0] & 1)
        )
        if asked.last_of_round and self.lookahead and not line.forks:
            self._look_ahead(line, asked)

    def _look_ahead(self, line: Line, asked: Asked) -> None:
        checkpoint = self.db.checkpoint_at(asked.generation)
        round_answers = [a for a in self.db.answers() if a.generation == asked.generation]
        if checkpoint is None or checkpoint.answers + len(round_answers) != self.db.count_answers():
            log.warning("no checkpoint for round %d: no look-ahead", asked.generation)
            return
        for value in ANSWER_VALUES:
            assumed = GivenAnswer(asked.first.key, asked.second.key, value, asked.generation)
            trial = Trial.restore(checkpoint.blob, self.config)
            fork = self._new_line(
                trial,
                [*map(_given, round_answers), assumed],
                live=False,
                model_snapshot=asked.model_snapshot,
                ahead_limit=self.config.query_interval + 1,
            )
            line.forks[value] = fork
            fork.start()

    def answer(
        self,
        question: int,
        choice: Choice,
        request_id: str,
        viewed_seconds: float = 0.0,
        member: int | None = None,
    ) -> tuple[StoredAnswer, bool]:
        """Store the answer to the pair on screen and give it to the search.

        ``viewed_seconds``: how long the person saw the pair before answering, as the
        page measured it; the answer's ``shown_at`` is ``answered_at`` minus it (the
        server only knows when it offered the pair, which may be well before the page
        showed it). Returns the stored answer and whether this request id had been
        stored before (then nothing changes, whatever ``viewed_seconds`` is). Raises
        Conflict if ``question`` is not the pair on screen or the request id was used
        for another answer, InvalidAnswer if ``viewed_seconds`` is negative, not finite,
        or longer than the pair has been on offer. ``member`` is a crowd's
        (:class:`prefevo.web.study.crowd.CrowdSession`): a person's own session takes
        none, a Conflict.
        """
        if member is not None:
            raise Conflict(f"this trial has no crowd: no member {member} answers it")
        check_viewed(viewed_seconds)
        with self.cond:
            earlier = self.db.answer_by_request(request_id)
            if earlier is not None:
                if (earlier.question, earlier.choice) != (question, choice):
                    raise Conflict(f"request id {request_id!r} was used for another answer")
                return earlier, True
            pending = self.pending
            row = answer_row(pending, question, choice, request_id, viewed_seconds)
            assert pending is not None
            try:
                stored = self.db.insert_answer(row)
            except sqlite3.IntegrityError as error:
                raise Conflict(f"answer not stored: {error}") from None
            asked, value = pending.asked, stored.answer
            self.pending = None
            line = pending.line
            line.parked = None
            chosen_fork = line.forks.get(value)
            if asked.last_of_round and chosen_fork is not None and chosen_fork.error is None:
                self._adopt(chosen_fork, replaced=line)
            else:
                for fork in line.forks.values():
                    self._cancel(fork)
                line.forks = {}
                asked.slot.put(value)
            self.cond.notify_all()
            return stored, False

    def _adopt(self, fork: Line, replaced: Line) -> None:
        """Make a look-ahead the live line (lock held)."""
        for other in replaced.forks.values():
            if other is not fork:
                self._cancel(other)
        replaced.forks = {}
        self._cancel(replaced)
        fork.make_live(self.threads)
        self.live = fork
        self._flush(fork)
        if fork.error is not None:
            self.error = fork.error
        if fork.parked is not None:
            self._publish(fork, fork.parked)

    def _cancel(self, line: Line) -> None:
        line.cancelled = True
        for fork in line.forks.values():
            self._cancel(fork)
        self._lines.discard(line)

    def undo(self, request_id: str) -> tuple[StoredAnswer, bool]:
        """Take back the last standing answer; the search resumes from before it.

        Returns the undone answer and whether this request id had undone it before.
        Raises Conflict if no answer stands.
        """
        with self.cond:
            earlier = self.db.answer_by_undo_request(request_id)
            if earlier is not None:
                return earlier, True
            if self.db.answer_by_request(request_id) is not None:
                raise Conflict(f"request id {request_id!r} was used for an answer")
            result = self.db.undo_last(request_id)
            if result is None:
                raise Conflict("no answer to undo")
            undone, checkpoint = result
            for line in list(self._lines):
                self._cancel(line)
            self.pending = None
            self.error = None
            self.records = self.db.records()
            self._start_live(checkpoint)
            self.cond.notify_all()
            return undone, False

    def waiting_for_others(self, member: int | None) -> bool:
        """Whether ``member`` answered the pair on screen, which waits for others' answers
        (a crowd's, prefevo.web.study.crowd); a lone person never waits for anybody."""
        return False

    def wait_for(self, predicate: Callable[[Session], bool], timeout: float) -> bool:
        """Block until ``predicate(self)`` holds (for tests and the CLI); False on timeout."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate(self):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.2))
        return True


def _given(answer: StoredAnswer) -> GivenAnswer:
    return GivenAnswer(answer.first_key, answer.second_key, answer.answer, answer.generation)
