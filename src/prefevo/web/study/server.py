"""A study's server side: many participants, each with their own token and trial, in
one results store (``prefevo study``).

:class:`StudyServer` keeps the study's participants (:mod:`prefevo.web.study.store`),
finds the one a token belongs to, takes new arrivals (assigned by the study's rule,
:func:`prefevo.web.study.file.assign`), and opens each participant's trial as a
:class:`~prefevo.web.session.Session` with its own app (:func:`prefevo.web.app.create_app`)
only when that participant makes a request: a restarted server resumes every
participant from the store, and a participant who stays away costs nothing.
:meth:`StudyServer.tidy` closes the trials of participants who are done, out of
time, or silent for :data:`LEFT_AFTER_MINUTES` while a pair waits for them; a request
of theirs opens it again.

A participant's **state**: ``done`` once their trial has run its generations;
``left`` once they are past the study's time limit (``timed_out``) or have sent no
request for :data:`LEFT_AFTER_MINUTES`; ``answering`` otherwise. Their **minutes**
run from their consent to the end of their trial, or to now.

**Replacement.** A crowd's member past the time limit leaves their place to the next
arrival of their condition: the condition counts them no more when the next arrival is
assigned, and the one who takes their place is tagged with their pseudonym
(``replaces``). A lone participant keeps their place (their trial is theirs).

Every timeout (the time limit, the silence, a crowd's open pair) reads one monotonic
clock, :class:`~prefevo.web.study.clock.StudyClock`; the store keeps wall-clock times.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefevo.config import stored_trial_config
from prefevo.engine import current_engine
from prefevo.run.offload import Work, WorkerPool
from prefevo.web.access import Access, PublicURL
from prefevo.web.app import SAFE_METHODS, create_app, secret_tokens
from prefevo.web.compute import ComputeSlots
from prefevo.web.session import Session
from prefevo.web.study.clock import StudyClock
from prefevo.web.study.crowd import CrowdSession
from prefevo.web.study.file import StudyConfig, assign
from prefevo.web.study.store import Participant, Progress, StudyStore

LEFT_AFTER_MINUTES = 10.0
"""A participant with no request for this long has left (their page polls every few
seconds while it is open)."""
THREADS_PER_PARTICIPANT = 1
"""Simulation threads of a participant's live search: many share the machine."""


def admin_token(admin_secret: str) -> str:
    """The researcher's token, derived from the study's secret in the store."""
    digest = hmac.new(
        bytes.fromhex(admin_secret), b"prefevo study admin token", hashlib.sha256
    ).digest()
    return base64.urlsafe_b64encode(digest).rstrip(b"=").decode()


def _digest(token: str) -> bytes:
    # looked up by digest: a dictionary's timing says nothing about the tokens
    return hashlib.sha256(token.encode()).digest()


@dataclass(frozen=True)
class ParticipantState:
    """Where a participant stands (see the module docstring)."""

    state: str
    """``answering``, ``done`` or ``left``."""
    timed_out: bool
    minutes: float
    minutes_left: float | None
    """Until the time limit (None: the study has none)."""
    progress: Progress


class _Open:
    """A trial being served: its session, each of its participants' apps (a crowd's
    trial has several), requests in flight."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.apps: dict[str, Any] = {}
        self.lock = threading.Lock()
        """Guards ``apps`` (a member's app is made on their first request)."""
        self.requests = 0


class StudyServer:
    """The study ``study`` in the results store ``db_path``; see the module docstring.

    Args:
        hosts, port: what each participant's app accepts (:func:`prefevo.web.app.allowed_hosts`)
            and the port that names its cookie.
        public: the URL the participants' browsers use behind a reverse proxy
            (``--public-url``): its host and origin are accepted too, its links printed
            and shown (:class:`prefevo.web.access.Access`).
        clock: the monotonic clock every timeout reads (seconds, as time.monotonic;
            :class:`~prefevo.web.study.clock.StudyClock`).
        lookahead, threads: each participant's :class:`~prefevo.web.session.Session`'s.
        compute_slots: how many searches compute at once (default: the cores there are;
            :mod:`prefevo.web.compute`).
        work: where every trial's simulations and fits, and the replays, run
            (:mod:`prefevo.run.offload`). Default: a :class:`~prefevo.run.offload.WorkerPool`
            of the cores there are, made for this server and closed with it, so that no
            request waits on a fit or a simulation for the interpreter's lock.
    """

    def __init__(
        self,
        study: StudyConfig,
        db_path: str | Path,
        *,
        hosts: set[str],
        port: int,
        public: PublicURL | None = None,
        clock: Callable[[], float] = time.monotonic,
        lookahead: bool = True,
        threads: int = THREADS_PER_PARTICIPANT,
        allow_engine_change: bool = False,
        compute_slots: int | None = None,
        work: Work | None = None,
    ) -> None:
        self.study = study
        self.db_path = Path(db_path)
        self.hosts = hosts
        self.port = port
        self.public = public
        self.access = Access.of(hosts, public)
        """Who the study's pages let in, and whether their cookies are Secure."""
        self.clock = StudyClock(clock)
        """Every timeout's clock; its stamps are the times the store keeps."""
        self.lookahead = lookahead
        self.threads = threads
        self.allow_engine_change = allow_engine_change
        self.compute = ComputeSlots(compute_slots)
        """Every participant's search takes turns at the processor (prefevo.web.compute)."""
        self._pool: WorkerPool | None = None
        """The workers this server made (and closes)."""
        if work is None:
            work = self._pool = WorkerPool()
        self.work: Work = work
        try:
            self.store = StudyStore(self.db_path, study, allow_engine_change)
        except BaseException:
            self._close_pool()
            raise
        # the engine's versions, read now: their imports take seconds, which the first
        # participants' requests would otherwise wait for together
        current_engine()
        self.admin_token = admin_token(self.store.admin_secret)
        self._admin_digest = _digest(self.admin_token)
        self._lock = threading.RLock()
        self._participants: dict[str, Participant] = {}
        self._by_token: dict[bytes, str] = {}
        self._by_platform: dict[str, str] = {}
        self._by_arrival: dict[str, str] = {}
        self._open: dict[str, _Open] = {}
        self._opening: dict[str, threading.Lock] = {}
        """One lock per trial being opened, so that it is opened once."""
        self._seen: dict[str, float] = {}
        for participant in self.store.participants():
            self._index(participant)

    def _index(self, participant: Participant) -> None:
        name = participant.pseudonym
        self._participants[name] = participant
        self._by_token[_digest(self.tokens(participant)[0])] = name
        self._by_arrival[participant.arrival] = name
        if participant.platform_id is not None:
            self._by_platform[participant.platform_id] = name

    # --- who is asking -------------------------------------------------------------------

    @staticmethod
    def tokens(participant: Participant) -> tuple[str, str]:
        """The participant's (token, CSRF token)."""
        return secret_tokens(participant.web_secret)

    def is_admin(self, token: str) -> bool:
        return bool(token) and secrets.compare_digest(_digest(token), self._admin_digest)

    def by_token(self, token: str) -> Participant | None:
        with self._lock:
            name = self._by_token.get(_digest(token)) if token else None
            return None if name is None else self._participants[name]

    def by_platform(self, platform_id: str) -> Participant | None:
        with self._lock:
            name = self._by_platform.get(platform_id)
            return None if name is None else self._participants[name]

    def participants(self) -> list[Participant]:
        with self._lock:
            return list(self._participants.values())

    def is_full(self) -> bool:
        """Whether no condition takes another arrival (a crowd's leaver's place is free)."""
        with self._lock:
            counts, _ = self._places()
            return assign(self.study, counts, len(self._participants)) is None

    # --- arrivals ------------------------------------------------------------------------

    def arrive(self, arrival: str, platform_id: str | None) -> Participant | None:
        """The participant who agreed with the arrival id ``arrival`` (a form sent
        twice) or the platform id ``platform_id``, or a new one, assigned and stored
        before this returns; None if the study is full."""
        with self._lock:
            for index, key in ((self._by_arrival, arrival), (self._by_platform, platform_id)):
                if key is not None and key in index:
                    return self._participants[index[key]]
            counts, freed = self._places()
            condition = assign(self.study, counts, len(self._participants))
            if condition is None:
                return None
            place = sum(p.condition == condition.name for p in self._participants.values())
            leaver = freed[condition.name][0] if freed[condition.name] else None
            pseudonym = self._new_pseudonym()
            participant = self.store.add_participant(
                condition,
                place,
                pseudonym,
                platform_id,
                arrival,
                self.clock.stamp(),
                replaces=None if leaver is None else leaver.pseudonym,
            )
            self._index(participant)
            self._seen[pseudonym] = self.clock()
            return participant

    def _places(self) -> tuple[dict[str, int], dict[str, list[Participant]]]:
        """Each condition's places taken, and the crowd members whose place is free
        (past the time limit and not replaced yet), in the order they arrived (lock held)."""
        progress = self.store.progress()
        replaced = {p.replaces for p in self._participants.values() if p.replaces is not None}
        counts = {c.name: 0 for c in self.study.conditions}
        freed: dict[str, list[Participant]] = {c.name: [] for c in self.study.conditions}
        for participant in self._participants.values():
            counts[participant.condition] += 1
            if participant.member is None or participant.pseudonym in replaced:
                continue
            if self.state(participant, self.store.progress_in(progress, participant)).timed_out:
                counts[participant.condition] -= 1
                freed[participant.condition].append(participant)
        return counts, freed

    def _new_pseudonym(self) -> str:
        while True:
            # random, not numbered: a pseudonym tells nothing of who came when
            name = "p-" + secrets.token_hex(4)
            if name not in self._participants:
                return name

    # --- where a participant stands --------------------------------------------------------

    def state(self, participant: Participant, progress: Progress | None = None) -> ParticipantState:
        if progress is None:
            progress = self.store.progress_of(participant)
        clock, now = self.clock, self.clock()
        done = progress.status == "done"
        if done and progress.finished_at is not None:
            seconds = progress.finished_at - participant.consented_at  # both as stored
        else:
            seconds = clock.since(participant.consented_at)
        minutes = max(0.0, seconds) / 60
        limit = self.study.time_limit_minutes
        timed_out = not done and limit is not None and minutes > limit
        seen = max(
            self._seen.get(participant.pseudonym, -float("inf")),
            clock.at(participant.consented_at),
            -float("inf") if progress.last_answer_at is None else clock.at(progress.last_answer_at),
        )
        silent = (now - seen) / 60 > LEFT_AFTER_MINUTES
        state = "done" if done else "left" if timed_out or silent else "answering"
        left = None if limit is None else max(0.0, limit - minutes)
        return ParticipantState(state, timed_out, minutes, left, progress)

    def seen(self, participant: Participant) -> None:
        """The participant made a request now."""
        with self._lock:
            self._seen[participant.pseudonym] = self.clock()

    # --- their trials ----------------------------------------------------------------------

    def acquire(self, participant: Participant, method: str) -> Any | None:
        """The participant's app, their trial opened (resumed) if it is not, for a
        request with ``method``; None where their trial is not theirs to use: once
        their time is up, and once it is done except to look (an undo would reopen
        it). Not closed by :meth:`tidy` until :meth:`release`."""
        status = self.store.status_of(participant.trial_id)
        if status != "done" and self._past_time_limit(participant):
            return None
        if status == "done" and method not in SAFE_METHODS:
            return None
        key = participant.session_name(self.study.name)
        while True:
            with self._lock:
                self._seen[participant.pseudonym] = self.clock()
                served = self._open.get(key)
                if served is not None:
                    served.requests += 1  # tidy leaves it open from here on
                    break
                opening = self._opening.setdefault(key, threading.Lock())
            # opened outside the server's lock (a restore takes a while): the others'
            # requests, and the others' trials opening, do not wait for this one
            with opening:
                with self._lock:
                    if key in self._open:
                        continue  # another request opened it meanwhile
                fresh = self._open_trial(participant)
                with self._lock:
                    self._open[key] = fresh
                    self._opening.pop(key, None)
        with served.lock:
            app = served.apps.get(participant.pseudonym)
            if app is None:
                token, csrf = self.tokens(participant)
                app = create_app(
                    served.session,
                    token=token,
                    csrf_token=csrf,
                    hosts=self.hosts,
                    port=self.port,
                    member=participant.member,
                    public=self.public,
                )
                served.apps[participant.pseudonym] = app
        return app

    def _past_time_limit(self, participant: Participant) -> bool:
        limit = self.study.time_limit_minutes
        return limit is not None and self.clock.since(participant.consented_at) / 60 > limit

    def release(self, participant: Participant) -> None:
        """A request :meth:`acquire` let through has been answered."""
        with self._lock:
            served = self._open.get(participant.session_name(self.study.name))
            if served is not None:
                served.requests -= 1

    def _open_trial(self, participant: Participant) -> _Open:
        config = stored_trial_config(self.store.config_json(participant.trial_id))
        options: dict[str, Any] = {
            "experiment": self.study.name,
            "name": participant.session_name(self.study.name),
            "threads": self.threads,
            "allow_engine_change": self.allow_engine_change,
            "compute": self.compute,
            "work": self.work,
            "store": self.store.store,  # one connection: no file check or migration per trial
        }
        condition = self.study.condition(participant.condition)
        session: Session
        if condition.crowd is not None:
            session = CrowdSession(
                config,
                self.db_path,
                needed=condition.crowd,
                timeout_seconds=condition.timeout_seconds,
                clock=self.clock,
                **options,
            )
        else:
            session = Session(config, self.db_path, lookahead=self.lookahead, **options)
        try:
            session.start()
        except BaseException:
            session.close()
            raise
        return _Open(session)

    def session_of(self, participant: Participant) -> Session | None:
        """The participant's session (a crowd's: theirs and the others'), if open now."""
        with self._lock:
            served = self._open.get(participant.session_name(self.study.name))
            return None if served is None else served.session

    def tidy(self) -> list[str]:
        """Close the trials of participants who are done, out of time, or silent while
        a pair waits for them (a search that runs on by itself, FS-PPL's once it stops
        asking, runs to its end), with no request in flight (a crowd's trial: once that
        holds for every member); returns their pseudonyms."""
        progress = self.store.progress()
        closed = []
        with self._lock:
            for key, served in list(self._open.items()):
                waiting = served.session.pending is not None
                members = [
                    p for p in self._participants.values() if p.session_name(self.study.name) == key
                ]
                states = [self.state(p, self.store.progress_in(progress, p)) for p in members]
                # a crowd's trial, once none of its members is answering
                if served.requests == 0 and all(
                    s.state == "done" or s.timed_out or (s.state == "left" and waiting)
                    for s in states
                ):
                    del self._open[key]
                    closed.append(([p.pseudonym for p in members], served))
        # closed outside the lock (closing joins the search's threads): a silent
        # participant back meanwhile gets a session of their own while the old one
        # writes nothing more, its live line waiting on their answer
        for _, served in closed:
            served.session.close()
        return [name for names, _ in closed for name in names]

    def close(self) -> None:
        """Close every trial and the store (everything given is stored already)."""
        with self._lock:
            served = list(self._open.values())
            self._open.clear()
        for one in served:
            one.session.close()
        self.store.close()
        self._close_pool()

    def _close_pool(self) -> None:
        if self._pool is not None:
            self._pool.close()

    # --- the researcher's view ---------------------------------------------------------------

    def rows(self) -> list[dict[str, Any]]:
        """One row per participant, in the order they arrived: what the researcher's
        page, its JSON and its CSV show."""
        progress = self.store.progress()
        out = []
        for participant in self.participants():
            state = self.state(participant, self.store.progress_in(progress, participant))
            condition = self.study.condition(participant.condition)
            out.append(
                {
                    "pseudonym": participant.pseudonym,
                    "platform_id": participant.platform_id,
                    "condition": participant.condition,
                    "state": state.state,
                    "timed_out": state.timed_out,
                    "answers": state.progress.answers,
                    "minutes": round(state.minutes, 1),
                    "generation": state.progress.generation,
                    "generations": condition.generations,
                    "trial_id": participant.trial_id,
                    "member": participant.member,
                    "replaces": participant.replaces,
                    "consented_at": participant.consented_at,
                }
            )
        return out

    def summary(self) -> dict[str, Any]:
        """The study at a glance: each condition's participants and capacity, and the rows."""
        rows = self.rows()
        return {
            "study": self.study.name,
            "participants": len(rows),
            "capacity": self.study.capacity,
            "conditions": [
                {
                    "name": c.name,
                    "variant": c.variant,
                    "user_model": c.user_model,
                    "world": c.world,
                    "participants": sum(r["condition"] == c.name for r in rows),
                    "capacity": c.participants,
                    "crowd": c.crowd,
                }
                for c in self.study.conditions
            ],
            "rows": rows,
        }


__all__ = ["LEFT_AFTER_MINUTES", "ParticipantState", "StudyServer", "admin_token"]
