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
from prefevo.web.study_file import ConditionConfig, StudyConfig, condition_trial, participant_seed

STUDY_KIND = "a study (prefevo study): one person's trial per participant"

#: The ``web_meta`` keys that tag a participant's trial.
STUDY_KEY, CONDITION_KEY, PSEUDONYM_KEY = "study", "condition", "pseudonym"
PLATFORM_KEY, ARRIVAL_KEY, CONSENTED_KEY = "platform_id", "arrival", "consented_at"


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

    def session_name(self, study: str) -> str:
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

    def __init__(self, path: str | Path, study: StudyConfig) -> None:
        self.path = Path(path)
        self.study = study
        self.store = Store(self.path, durable=True, threaded=True)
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
        rows = self.store.query(
            "SELECT m.trial_id, m.key, m.value FROM web_meta m JOIN trials t "
            "ON t.id = m.trial_id WHERE t.experiment = ? AND t.user_model = ? AND "
            "m.trial_id IN (SELECT trial_id FROM web_meta WHERE key = ? AND value = ?) "
            "ORDER BY m.trial_id",
            (self.study.name, PERSON_USER, STUDY_KEY, self.study.name),
        )
        tags: dict[int, dict[str, str]] = {}
        for trial_id, key, value in rows:
            tags.setdefault(int(trial_id), {})[str(key)] = str(value)
        return [
            Participant(
                trial_id=trial_id,
                pseudonym=meta[PSEUDONYM_KEY],
                condition=meta[CONDITION_KEY],
                platform_id=meta.get(PLATFORM_KEY),
                arrival=meta[ARRIVAL_KEY],
                consented_at=float(meta[CONSENTED_KEY]),
                web_secret=meta[SECRET_KEY],
            )
            for trial_id, meta in tags.items()
        ]

    def add_participant(
        self,
        condition: ConditionConfig,
        place: int,
        pseudonym: str,
        platform_id: str | None,
        arrival: str,
        consented_at: float,
    ) -> Participant:
        """Store a new participant of ``condition``, the ``place``-th (from 0) there:
        their trial, its tags and its first checkpoint, in one transaction."""
        study = self.study
        config = condition_trial(study, condition, participant_seed(study.seed, place))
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
        db = SessionDB(self.path, session_name(study.name, pseudonym))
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

    def progress(self, trial_id: int | None = None) -> dict[int, Progress]:
        """Each participant's trial (or the one ``trial_id``): its status, generation,
        standing answers, when it finished and when it was last answered."""
        only = "" if trial_id is None else " AND t.id = ?"
        rows = self.store.query(
            "SELECT t.id, t.status, t.generations_done, t.finished, "
            "(SELECT COUNT(*) FROM web_answers a WHERE a.trial_id = t.id "
            "AND a.undone_at IS NULL), "
            "(SELECT MAX(answered_at) FROM web_answers a WHERE a.trial_id = t.id) "
            "FROM trials t WHERE t.experiment = ? AND t.user_model = ?" + only,
            (self.study.name, PERSON_USER, *(() if trial_id is None else (trial_id,))),
        )
        return {
            int(row[0]): Progress(str(row[1]), int(row[2]), int(row[4]), row[3], row[5])
            for row in rows
        }

    def progress_of(self, trial_id: int) -> Progress:
        return self.progress(trial_id)[trial_id]

    def config_json(self, trial_id: int) -> str:
        return self.store.trial(trial_id).config_json
