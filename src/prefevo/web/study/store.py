"""A study in a results store: its experiment, its researcher's secret, its participants.

A study is an **experiment** of the store, named after it, whose configuration is
``{"kind": ..., "study": the study file}`` (so that the same store served with
another study file is refused). The secret the researcher's token is derived from
is a row of the store's ``meta`` table (key ``study NAME admin secret``), written in
the same transaction, and so readable only by whoever can read the store.

Each **participant** is a person's session of that experiment, stored exactly as a
``prefevo serve`` session is (:mod:`prefevo.web.db`): a trial whose user is a person,
its answers, checkpoints, records and result. Its session is named
``STUDY.PSEUDONYM``; its ``web_meta`` rows tag it with the study, the condition, the
pseudonym, the platform's id (if the study link carried one), the arrival's id (a
consent sent twice makes one participant) and when they agreed, beside the session's
own salt and secret (its token survives a restart). All of it is written in one
transaction, with the trial and the checkpoint it starts from.

The participants of a **crowd** condition (``crowd = k``, :mod:`prefevo.web.study.crowd`)
share one trial, the session ``STUDY.crowd.CONDITION``, made when the first of them
agrees (its ``web_meta`` tags it with the study, the condition and ``crowd``, the
answers a pair needs). Each of them is a member of it, numbered from 0 as they
arrive, with the same tags as a lone participant's (and their own secret) in the
store's ``web_members`` table, written in one transaction; their answers are the
trial's, each with its member. A member who took the place of one past the time limit
is tagged ``replaces`` with the leaver's pseudonym.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from pathlib import Path

from prefevo.run.trial import Trial
from prefevo.store import Store, StoreError
from prefevo.vocabulary import PERSON_USER
from prefevo.web.db import Checkpoint, SessionDB, SessionDBError
from prefevo.web.human import HumanUser
from prefevo.web.session_file import SECRET_KEY, new_meta, owner_only_file
from prefevo.web.study.file import ConditionConfig, StudyConfig, condition_trial, participant_seed

STUDY_KIND = "a study (prefevo study): one person's trial per participant"

#: The ``web_meta`` keys that tag a participant's trial.
STUDY_KEY, CONDITION_KEY, PSEUDONYM_KEY = "study", "condition", "pseudonym"
PLATFORM_KEY, ARRIVAL_KEY, CONSENTED_KEY = "platform_id", "arrival", "consented_at"
CROWD_KEY = "crowd"
"""The ``web_meta`` key of a crowd's trial: the answers a pair needs."""
REPLACES_KEY = "replaces"
"""The tag of a crowd member who took the place of one who left: the leaver's pseudonym."""


def admin_secret_key(study: str) -> str:
    """The store's ``meta`` key of a study's researcher secret."""
    return f"study {study} admin secret"


@dataclass(frozen=True)
class Participant:
    """A participant of the study, as the store keeps them."""

    trial_id: int
    pseudonym: str
    condition: str
    platform_id: str | None
    arrival: str
    consented_at: float
    web_secret: str
    """What the participant's tokens are derived from (never shown)."""
    member: int | None = None
    """Their number in their condition's crowd (prefevo.web.study.crowd); None: a trial of
    their own."""
    replaces: str | None = None
    """The pseudonym of the crowd member whose place they took (who left); None: none."""

    def session_name(self, study: str) -> str:
        """The session of their trial (a crowd's is shared by its members)."""
        if self.member is not None:
            return crowd_session_name(study, self.condition)
        return session_name(study, self.pseudonym)


@dataclass(frozen=True)
class Progress:
    """How far a participant's trial is, read from the store."""

    status: str
    generation: int
    answers: int
    finished_at: float | None
    last_answer_at: float | None


def session_name(study: str, pseudonym: str) -> str:
    return f"{study}.{pseudonym}"


def crowd_session_name(study: str, condition: str) -> str:
    """The session a crowd condition's participants share (three parts: never a
    participant's own, which has two)."""
    return f"{study}.crowd.{condition}"


def stored_study_problem(
    path: Path, study: StudyConfig, allow_engine_change: bool = False
) -> str | None:
    """Why the results store at ``path`` cannot serve ``study``, read without writing
    (None: a new file, a store without it, or a store of this very study whose trials
    may go on under this engine)."""
    if not path.exists():
        return None
    with Store(path, readonly=True, allow_engine_change=allow_engine_change) as store:
        if study.name not in store.experiments():
            return None
        return _mismatch(store, path, study) or store.engine_problem(study.name)


def _mismatch(store: Store, path: Path, study: StudyConfig) -> str | None:
    stored = store.experiment_config(study.name)
    if stored.get("kind") != STUDY_KIND:
        return (
            f"{str(path)!r} has an experiment {study.name!r} that is not a study; "
            "give the study another name, or another --db"
        )
    theirs, ours = stored.get("study", {}), study.identity()
    differ = sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k))
    if differ:
        return (
            f"study {study.name!r} in {str(path)!r} was started with another study file "
            f"({', '.join(differ)} differ); serve it with the file it was started with, "
            "or give another --db"
        )
    return None


class StudyStore:
    """The study ``study`` in the results store at ``path``, created if it has none."""

    def __init__(
        self, path: str | Path, study: StudyConfig, allow_engine_change: bool = False
    ) -> None:
        """``allow_engine_change``: the participants' trials go on under this engine
        (the store is theirs too: :class:`~prefevo.web.session.Session` shares it)."""
        self.path = Path(path)
        self.study = study
        self.store = Store(
            self.path, durable=True, threaded=True, allow_engine_change=allow_engine_change
        )
        try:
            self._admin_secret = self._ensure()
        except BaseException:
            self.store.close()
            raise

    def close(self) -> None:
        self.store.close()

    @property
    def admin_secret(self) -> str:
        return self._admin_secret

    def _ensure(self) -> str:
        study, store = self.study, self.store
        key = admin_secret_key(study.name)
        # before the secret is written, so that no copy of it is ever readable
        owner_only_file(self.path)
        with store.transaction() as db:
            if study.name in store.experiments():
                problem = _mismatch(store, self.path, study)
                if problem is not None:
                    raise StoreError(problem)
            else:
                config = {"kind": STUDY_KIND, "study": study.identity()}
                store.ensure_experiment(study.name, config)
            db.execute(
                "INSERT OR IGNORE INTO meta (key, value) VALUES (?, ?)",
                (key, secrets.token_hex(32)),
            )
            (secret,) = db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return str(secret)

    def participants(self) -> list[Participant]:
        """Every participant of the study, in the order they arrived."""
        of_study = (
            "t.experiment = ? AND t.user_model = ? AND m.trial_id IN "
            "(SELECT trial_id FROM web_meta WHERE key = ? AND value = ?)"
        )
        params = (self.study.name, PERSON_USER, STUDY_KEY, self.study.name)
        rows = self.store.query(
            "SELECT m.trial_id, NULL, m.key, m.value FROM web_meta m JOIN trials t "
            f"ON t.id = m.trial_id WHERE {of_study} UNION ALL "
            "SELECT m.trial_id, m.member, m.key, m.value FROM web_members m JOIN trials t "
            f"ON t.id = m.trial_id WHERE {of_study}",
            params + params,
        )
        tags: dict[tuple[int, int | None], dict[str, str]] = {}
        for trial_id, member, key, value in rows:
            where = (int(trial_id), None if member is None else int(member))
            tags.setdefault(where, {})[str(key)] = str(value)
        found = [
            Participant(
                trial_id=trial_id,
                pseudonym=meta[PSEUDONYM_KEY],
                condition=meta[CONDITION_KEY],
                platform_id=meta.get(PLATFORM_KEY),
                arrival=meta[ARRIVAL_KEY],
                consented_at=float(meta[CONSENTED_KEY]),
                web_secret=meta[SECRET_KEY],
                member=member,
                replaces=meta.get(REPLACES_KEY),
            )
            for (trial_id, member), meta in tags.items()
            if PSEUDONYM_KEY in meta  # not a crowd's own trial, whose members are people
        ]
        return sorted(found, key=lambda p: (p.consented_at, p.trial_id, p.member or 0))

    def add_participant(
        self,
        condition: ConditionConfig,
        place: int,
        pseudonym: str,
        platform_id: str | None,
        arrival: str,
        consented_at: float,
        replaces: str | None = None,
    ) -> Participant:
        """Store a new participant of ``condition``, the ``place``-th (from 0) there:
        their trial, its tags and its first checkpoint, in one transaction; a crowd's
        member who ``replaces`` one who left, tagged with the leaver's pseudonym."""
        study = self.study
        meta = {
            **new_meta(),
            STUDY_KEY: study.name,
            CONDITION_KEY: condition.name,
            PSEUDONYM_KEY: pseudonym,
            ARRIVAL_KEY: arrival,
            CONSENTED_KEY: repr(consented_at),
        }
        if platform_id is not None:
            meta[PLATFORM_KEY] = platform_id
        if condition.crowd is not None:
            if replaces is not None:
                meta[REPLACES_KEY] = replaces
            return self._add_member(condition, meta)
        if replaces is not None:
            raise ValueError("only a crowd's member takes the place of one who left")
        config = condition_trial(study, condition, participant_seed(study.seed, place))
        db = SessionDB(self.path, session_name(study.name, pseudonym), store=self.store)
        try:
            if db.trial_id is not None:
                raise SessionDBError(f"session {db.name!r} exists already")
            start = Trial(config, user=HumanUser(None)).checkpoint()
            trial_id = db.create(config, meta, Checkpoint(0, 0, start), study.name)
        finally:
            db.close()
        return Participant(
            trial_id,
            pseudonym,
            condition.name,
            platform_id,
            arrival,
            consented_at,
            meta[SECRET_KEY],
        )

    def _add_member(self, condition: ConditionConfig, tags: dict[str, str]) -> Participant:
        """A new member of ``condition``'s crowd (its trial made if it has none yet)."""
        study = self.study
        assert condition.crowd is not None
        db = SessionDB(self.path, crowd_session_name(study.name, condition.name), store=self.store)
        try:
            if db.trial_id is None:
                config = condition_trial(study, condition, participant_seed(study.seed, 0))
                meta = {
                    **new_meta(),
                    STUDY_KEY: study.name,
                    CONDITION_KEY: condition.name,
                    CROWD_KEY: str(condition.crowd),
                }
                start = Trial(config, user=HumanUser(None)).checkpoint()
                db.create(config, meta, Checkpoint(0, 0, start), study.name)
            trial_id = db.trial_id
            assert trial_id is not None
            with db.store.transaction() as conn:
                ((member,),) = conn.execute(
                    "SELECT COALESCE(MAX(member) + 1, 0) FROM web_members WHERE trial_id = ?",
                    (trial_id,),
                ).fetchall()
                conn.executemany(
                    "INSERT INTO web_members (trial_id, member, key, value) VALUES (?, ?, ?, ?)",
                    [(trial_id, member, key, value) for key, value in sorted(tags.items())],
                )
        finally:
            db.close()
        return Participant(
            trial_id,
            tags[PSEUDONYM_KEY],
            condition.name,
            tags.get(PLATFORM_KEY),
            tags[ARRIVAL_KEY],
            float(tags[CONSENTED_KEY]),
            tags[SECRET_KEY],
            int(member),
            tags.get(REPLACES_KEY),
        )

    def progress(self, trial_id: int | None = None) -> dict[tuple[int, int | None], Progress]:
        """Each trial of the study (or the one ``trial_id``), by (trial id, None), and
        each crowd member's, by (trial id, member): its status, generation, standing
        answers (the member's own), when it finished and when it was last answered
        (by the member)."""
        only = "" if trial_id is None else " AND t.id = ?"
        params = (self.study.name, PERSON_USER, *(() if trial_id is None else (trial_id,)))
        trials = self.store.query(
            "SELECT t.id, t.status, t.generations_done, t.finished FROM trials t "
            "WHERE t.experiment = ? AND t.user_model = ?" + only,
            params,
        )
        answered = self.store.query(
            "SELECT a.trial_id, a.member, SUM(a.undone_at IS NULL), MAX(a.answered_at) "
            "FROM web_answers a JOIN trials t ON t.id = a.trial_id "
            "WHERE t.experiment = ? AND t.user_model = ?" + only + " GROUP BY a.trial_id, a.member",
            params,
        )
        counts = {(int(r[0]), r[1]): (int(r[2]), r[3]) for r in answered}
        out: dict[tuple[int, int | None], Progress] = {}
        for trial_id, status, generation, finished in trials:
            answers, last = counts.get((int(trial_id), None), (0, None))
            out[int(trial_id), None] = Progress(
                str(status), int(generation), answers, finished, last
            )
        for (trial_id, member), (answers, last) in counts.items():
            if member is not None and (trial_id, None) in out:
                trial = out[trial_id, None]
                out[trial_id, int(member)] = Progress(
                    trial.status, trial.generation, answers, trial.finished_at, last
                )
        return out

    @staticmethod
    def progress_in(table: dict[tuple[int, int | None], Progress], one: Participant) -> Progress:
        """A participant's progress in :meth:`progress`'s table (a crowd member who has
        not answered yet: their trial's, with no answers)."""
        found = table.get((one.trial_id, one.member))
        if found is None:
            trial = table[one.trial_id, None]
            found = Progress(trial.status, trial.generation, 0, trial.finished_at, None)
        return found

    def progress_of(self, participant: Participant) -> Progress:
        return self.progress_in(self.progress(participant.trial_id), participant)

    def status_of(self, trial_id: int) -> str:
        """A trial's status (``running``, ``done``...), read cheaply: every request of a
        participant asks it."""
        ((status,),) = self.store.query("SELECT status FROM trials WHERE id = ?", (trial_id,))
        return str(status)

    def config_json(self, trial_id: int) -> str:
        return self.store.trial(trial_id).config_json
