"""A person's session: the search running in the background, answers in, pairs out.

The search is :class:`prefevo.trial.Trial`, unchanged, run generation by generation
in a background thread: a *line*. Its :class:`~prefevo.web.human.HumanUser` puts each
pair the search asks before the person (:meth:`Session.pair`) and hands the answer
back once it is stored (:meth:`Session.answer`). While the person watches, the line
trains the user model, as the paper does (section 2.2.1).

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

**Nothing lost.** Every answer is committed to SQLite (:mod:`prefevo.web.db`) before
it is acknowledged or given to the search. The live line stores a checkpoint at each
generation boundary. A restart, or an undo, restores the latest checkpoint taken
before the answers that stand and replays the stored answers of the round in
progress: trials are deterministic given the seed, so the same pairs come out again.

**The secret.** A new session file also gets a random ``web_secret`` in its meta: the
server's token and CSRF token are derived from it (:func:`prefevo.web.app.session_tokens`),
so a tab opened on the session keeps working when the same file is served again. The
file is therefore made readable by its owner only.

Threads: HTTP handlers and lines share one lock (with a condition variable). No
method holds it while simulating or training.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import secrets
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from prefevo import files
from prefevo.config import TrialConfig
from prefevo.robot.evaluate import default_threads
from prefevo.trial import GenerationRecord, Trial
from prefevo.users.base import ShownPolicy
from prefevo.variants import variant
from prefevo.web.db import Checkpoint, SessionDB, SessionDBError, StoredAnswer
from prefevo.web.human import (
    AnswerSlot,
    GivenAnswer,
    HumanPending,
    HumanUser,
    LineCancelled,
)
from prefevo.web.replay import ReplayCache, scene

log = logging.getLogger(__name__)

Choice = Literal["left", "right", "cant_tell"]
SESSION_FORMAT = files.SESSION_FORMAT
#: The meta key of the secret the server's tokens are derived from.
SECRET_KEY = "web_secret"
#: Look-aheads, one per possible answer (the order they are started in).
ANSWER_VALUES = (1, -1, 0)


class Conflict(Exception):
    """The request cannot be applied to the session as it is now (HTTP 409)."""


class InvalidAnswer(ValueError):
    """An answer whose values cannot be true, e.g. a pair watched for longer than it
    has been on offer (HTTP 422)."""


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


@dataclass
class _Best:
    key: int
    genome: np.ndarray
    d_end: float
    generation: int


class Line(threading.Thread):
    """One thread running a trial from a checkpoint: the live search or a look-ahead."""

    def __init__(
        self,
        session: Session,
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
        self.best: _Best | None = None
        restored = trial.user
        hook = None
        if model_snapshot is not None:

            def hook() -> None:
                # the live line's model, trained while this round's pairs were shown
                trial.restore_model_state(model_snapshot)

        cfg = session.config
        stop = cfg.task.cleared_y if variant(cfg.variant).user_stops_past_barrier else None
        user = HumanUser(stop, replay, hook)
        if isinstance(restored, HumanUser) and not restored.active:
            user.stop()
        user.attach(self)
        trial.user = user
        # a look-ahead shares the cores with two others; the live line has them all
        trial.threads = session.threads if live else 1

    # --- LineHandle ---------------------------------------------------------------

    @property
    def live(self) -> bool:
        return self._live

    def check(self) -> None:
        if self.cancelled:
            raise LineCancelled(self.name)

    def wait(self, until: Callable[[], bool]) -> None:
        with self.session.cond:
            while not until():
                self.check()
                self.session.cond.wait(0.5)
        self.check()

    def ask(self, first: ShownPolicy, second: ShownPolicy) -> HumanPending:
        return self.session._on_question(self, first, second)

    # --- the thread ---------------------------------------------------------------

    def run(self) -> None:
        try:
            while not self.trial.done:
                ahead = self.ahead_limit
                if not self._live and ahead is not None and self.steps_run >= ahead:
                    self.wait(lambda: self._live)  # far enough ahead: wait to be chosen
                record = self.trial.step()
                self.steps_run += 1
                self.session._on_generation(self, record)
            self.session._on_finished(self)
        except LineCancelled:
            return
        except Exception as error:
            log.exception("line %s failed", self.name)
            self.session._on_failed(self, error)


class Session:
    """One person's session, stored in ``db_path``; see the module docstring.

    Args:
        config: the trial (variant ppl or fs-ppl). A database that holds a session
            must hold this same configuration.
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
        lookahead: bool = True,
        threads: int | None = None,
    ) -> None:
        if not variant(config.variant).uses_user:
            raise ValueError(f"the {config.variant} variant asks no one; use ppl or fs-ppl")
        self.config = config
        self.lookahead = lookahead
        self.threads = default_threads() if threads is None else threads
        self.db = SessionDB(db_path)
        self.lock = threading.RLock()
        self.cond = threading.Condition(self.lock)
        self.replays = ReplayCache(config.task)
        self.scene = scene(config.task)
        self.pending: Pending | None = None
        self.live: Line | None = None
        self.error: str | None = None
        self._lines: set[Line] = set()
        """Lines that may still be chosen (the live one and its look-aheads)."""
        self._threads: list[Line] = []
        """Every line started, cancelled ones included, to be joined on close."""
        self._records: list[dict[str, Any]] = []
        self._best: _Best | None = None
        self._closed = False
        self._line_count = 0
        self.salt, self.web_secret = self._open()

    # --- setup ----------------------------------------------------------------------

    def _open(self) -> tuple[str, str]:
        """Check or create the session's meta; returns (salt, web secret)."""
        meta = self.db.meta()
        config_json = json.dumps(self.config.model_dump(mode="json"), sort_keys=True)
        if not meta:
            # before anything secret is written, so that no copy of it is ever readable
            self._owner_only()
            salt = secrets.token_hex(16)
            secret = secrets.token_hex(32)
            self.db.init_meta(
                {
                    "format": SESSION_FORMAT,
                    "config_json": config_json,
                    "salt": salt,
                    SECRET_KEY: secret,
                    "created": repr(time.time()),
                }
            )
            trial = Trial(self.config, user=HumanUser(None))
            start = Checkpoint(0, 0, trial.checkpoint())
            self.db.put_progress([], [start], self.config.query_interval)
            return salt, secret
        if meta.get("format") != SESSION_FORMAT or "config_json" not in meta:
            raise SessionDBError(f"{str(self.db.path)!r} is not a prefevo web session")
        if meta["config_json"] != config_json:
            raise SessionDBError(
                f"{str(self.db.path)!r} holds a session with another configuration: "
                f"{describe_config(json.loads(meta['config_json']))}"
            )
        if SECRET_KEY in meta:
            return meta["salt"], meta[SECRET_KEY]
        # a file made before sessions kept a secret: give it one now, kept from here on
        self._owner_only()
        return meta["salt"], self.db.meta_setdefault(SECRET_KEY, secrets.token_hex(32))

    def _owner_only(self) -> None:
        """Let only the file's owner read the session (its secret lets one in)."""
        # SQLite's -wal and -shm files hold the same pages: they need it too
        for path in (
            self.db.path,
            *(self.db.path.with_name(self.db.path.name + s) for s in ("-wal", "-shm")),
        ):
            try:
                if path.exists():
                    os.chmod(path, path.stat().st_mode & 0o700)
            except OSError as error:
                log.warning("could not make %s private to its owner: %s", path, error)

    def start(self) -> None:
        """Resume (or begin) the search from the stored state."""
        with self.cond:
            self._records = self.db.records()
            checkpoint = self.db.latest_checkpoint(self.db.count_answers())
            if checkpoint is None:
                raise SessionDBError("the session has no checkpoint to start from")
            self._start_live(checkpoint)

    def _start_live(self, checkpoint: Checkpoint) -> None:
        answers = self.db.answers()
        replay = answers[checkpoint.answers :]
        if any(a.generation != checkpoint.generation for a in replay):
            raise SessionDBError("stored answers and checkpoints disagree; the file is damaged")
        trial = Trial.restore(checkpoint.blob, self.config)
        self._best = _best_of(trial)
        line = self._new_line(trial, [_given(a) for a in replay], live=True)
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

    def _on_generation(self, line: Line, record: GenerationRecord) -> None:
        trial = line.trial
        blob = trial.checkpoint()
        checkpoint = Checkpoint(trial.generation, len(trial.preferences.history), blob)
        best = _best_of(trial)
        with self.cond:
            line.check()
            line.records.append(record.as_dict())
            line.checkpoints.append(checkpoint)
            line.best = best
            if line.live:
                self._flush(line)
            self.cond.notify_all()

    def _flush(self, line: Line) -> None:
        """Store what a live line produced (lock held)."""
        self.db.put_progress(line.records, line.checkpoints, self.config.query_interval)
        by_generation = {r["generation"]: r for r in self._records}
        by_generation.update({r["generation"]: r for r in line.records})
        self._records = [by_generation[g] for g in sorted(by_generation)]
        if line.best is not None:
            self._best = line.best
        line.records, line.checkpoints = [], []

    def _on_finished(self, line: Line) -> None:
        with self.cond:
            line.finished = True
            self.cond.notify_all()

    def _on_failed(self, line: Line, error: Exception) -> None:
        with self.cond:
            line.error = f"{type(error).__name__}: {error}"
            if line.live:
                self.error = line.error
            self.cond.notify_all()

    def _on_question(self, line: Line, first: ShownPolicy, second: ShownPolicy) -> HumanPending:
        trial = line.trial
        rows = trial.preferences.index(first.key), trial.preferences.index(second.key)
        n = len(trial.preferences)
        last = rows == (n - 2, n - 1)  # section 2.2.1: the new policy meets the last one
        asked = Asked(trial.generation, first, second, last)
        if last and self.lookahead:
            asked.model_snapshot = trial.model_state()
        # the replays are simulated now, so the pair is complete when it is shown
        self.replays.ensure([first.key, second.key], [first.genome, second.genome])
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
    ) -> tuple[StoredAnswer, bool]:
        """Store the answer to the pair on screen and give it to the search.

        ``viewed_seconds``: how long the person saw the pair before answering, as the
        page measured it; the answer's ``shown_at`` is ``answered_at`` minus it (the
        server only knows when it offered the pair, which may be well before the page
        showed it). Returns the stored answer and whether this request id had been
        stored before (then nothing changes, whatever ``viewed_seconds`` is). Raises
        Conflict if ``question`` is not the pair on screen or the request id was used
        for another answer, InvalidAnswer if ``viewed_seconds`` is negative, not finite,
        or longer than the pair has been on offer.
        """
        if not (math.isfinite(viewed_seconds) and viewed_seconds >= 0):
            raise InvalidAnswer(
                f"viewed_ms: must be a finite number >= 0, got {viewed_seconds * 1000!r}"
            )
        with self.cond:
            earlier = self.db.answer_by_request(request_id)
            if earlier is not None:
                if (earlier.question, earlier.choice) != (question, choice):
                    raise Conflict(f"request id {request_id!r} was used for another answer")
                return earlier, True
            pending = self.pending
            if pending is None or pending.question != question:
                on_screen = "no pair" if pending is None else f"question {pending.question}"
                raise Conflict(
                    f"question {question} is not the pair on screen ({on_screen} is); "
                    "reload the pair"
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
            try:
                stored = self.db.insert_answer(
                    {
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
                )
            except sqlite3.IntegrityError as error:
                raise Conflict(f"answer not stored: {error}") from None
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
        fork._live = True
        fork.trial.threads = self.threads  # read at its next generation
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
            self._records = self.db.records()
            self._start_live(checkpoint)
            self.cond.notify_all()
            return undone, False

    # --- views ----------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """The live panel: answers given, generation, best distance, its history."""
        with self.cond:
            live = self.live
            records = list(self._records)
            pending = self.pending
            if self.error is not None:
                status = "error"
            elif pending is not None:
                status = "answer"
            elif live is not None and live.finished:
                status = "finished"
            elif live is not None and live.trial.user is not None and not live.trial.user.active:
                status = "done-asking"
            else:
                status = "evolving"
            answers = self.db.count_answers()
        best_so_far = min((r["best_d_end"] for r in records), default=None)
        return {
            "variant": self.config.variant,
            "status": status,
            "error": self.error,
            "question": None if pending is None else pending.question,
            # with the question, tells the page when the pair was offered anew (a
            # restart, an undo elsewhere): it then reloads it and restarts its clock
            "prepared_at": None if pending is None else pending.prepared_at,
            "preferences": answers,
            "generation": len(records),
            "generations": self.config.generations,
            "best_d_end": best_so_far,
            "history": [[r["generation"], r["best_d_end"]] for r in records],
            "can_undo": answers > 0,
        }

    def pair(self) -> dict[str, Any] | None:
        """The pair on screen with both replays, left and right as shown; None if none."""
        with self.cond:
            pending = self.pending
        if pending is None:
            return None
        left, right = pending.left, pending.right
        replays = self.replays.ensure([left.key, right.key], [left.genome, right.genome])
        return {
            "question": pending.question,
            "generation": pending.asked.generation,
            "prepared_at": pending.prepared_at,
            "left": {"key": left.key, "replay": replays[0]},
            "right": {"key": right.key, "replay": replays[1]},
        }

    def best(self) -> dict[str, Any] | None:
        """The robot of the current population that ends nearest the target (eq. 7)."""
        with self.cond:
            best = self._best
        if best is None:
            return None
        (replay,) = self.replays.ensure([best.key], [best.genome])
        return {
            "key": best.key,
            "d_end": best.d_end,
            "generation": best.generation,
            "replay": replay,
        }

    def answers(self, include_undone: bool = True) -> list[dict[str, Any]]:
        return [a.as_dict() for a in self.db.answers(include_undone=include_undone)]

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


def _best_of(trial: Trial) -> _Best | None:
    """The member of the population ending nearest the target (eq. 7), if evaluated."""
    d_end = trial.population.d_end
    if trial.generation == 0 or not np.isfinite(d_end).any():
        return None
    slot = int(np.nanargmin(d_end))
    return _Best(
        key=int(trial.search.ids[slot]),
        genome=trial.search.genomes[slot].copy(),
        d_end=float(d_end[slot]),
        generation=trial.generation - 1,
    )


def _given(answer: StoredAnswer) -> GivenAnswer:
    return GivenAnswer(answer.first_key, answer.second_key, answer.answer, answer.generation)


def describe_config(raw: dict[str, Any]) -> str:
    """A one-line summary of a stored configuration, for error messages."""
    keys = ("variant", "seed", "population", "generations", "query_interval")
    return ", ".join(f"{k}={raw.get(k)!r}" for k in keys)


__all__ = [
    "ANSWER_VALUES",
    "SECRET_KEY",
    "Conflict",
    "InvalidAnswer",
    "Line",
    "Pending",
    "Session",
    "describe_config",
]
