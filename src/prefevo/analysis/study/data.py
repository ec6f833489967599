"""A study's participants and answers, read from a results store without writing.

``prefevo study`` keeps a study as an experiment of the store named after it
(:mod:`prefevo.web.study.store` writes it): its configuration is ``{"kind":
STUDY_KIND, "study": the study file}``; each participant is a trial whose user is a
person, tagged in ``web_meta`` with the study, their condition, pseudonym, platform id
and the time they agreed. The participants of a crowd condition share one trial
(tagged ``crowd``), each of them a ``member`` of it with the same tags in
``web_members``; their answers in ``web_answers`` carry the member.

The names those tables use are repeated here (tests/test_study_report.py checks that
they agree with :mod:`prefevo.web.study.store`'s), because importing that module loads
the whole search: a report of a store that holds no study should not pay for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from prefevo.store import Store

STUDY_KIND = "a study (prefevo study): one person's trial per participant"
"""prefevo.web.study.store.STUDY_KIND: the configuration's ``kind`` of a study."""
STUDY_KEY, CONDITION_KEY, PSEUDONYM_KEY = "study", "condition", "pseudonym"
PLATFORM_KEY, CONSENTED_KEY = "platform_id", "consented_at"
LEFT_AFTER_MINUTES = 10.0
"""prefevo.web.study.server.LEFT_AFTER_MINUTES: a participant silent this long has left."""


@dataclass(frozen=True)
class StudyCondition:
    """One condition of the study file, as the store keeps it."""

    name: str
    variant: str
    user_model: str
    crowd: int | None
    """The answers that close a crowd's pair (None: a trial per participant)."""
    places: int
    """The most participants it takes (the study file's ``participants``)."""


@dataclass(frozen=True)
class StudyParticipant:
    """A participant: their trial (a crowd's is shared) and their tags."""

    trial_id: int
    member: int | None
    """Their number in their condition's crowd; None: a trial of their own."""
    pseudonym: str
    platform_id: str | None
    condition: str
    consented_at: float


@dataclass(frozen=True)
class WebAnswer:
    """One of a participant's answers (``web_answers``), undone ones too."""

    question: int
    first_key: int
    second_key: int
    """The pair's policies, by their ids in the search, in the search's order."""
    answer: int
    """+1 the first preferred, -1 the second, 0 can't tell."""
    shown_at: float
    answered_at: float
    undone: bool


@dataclass(frozen=True)
class StudyFile:
    """What the report needs of the study file."""

    name: str
    conditions: list[StudyCondition]
    time_limit_minutes: float | None


def stored_study(store: Store, experiment: str) -> StudyFile | None:
    """The study file of ``experiment``, or None where the experiment is no study."""
    config = store.experiment_config(experiment)
    if config.get("kind") != STUDY_KIND:
        return None
    study: dict[str, Any] = config.get("study", {})
    conditions = [
        StudyCondition(
            str(c["name"]),
            str(c["variant"]),
            str(c["user_model"]),
            None if c.get("crowd") is None else int(c["crowd"]),
            int(c["participants"]),
        )
        for c in study.get("conditions", [])
    ]
    limit = study.get("time_limit_minutes")
    return StudyFile(experiment, conditions, None if limit is None else float(limit))


def _columns(store: Store, table: str) -> set[str]:
    return {str(row[1]) for row in store.query(f"PRAGMA table_info({table})")}


def study_participants(store: Store, study: str) -> list[StudyParticipant]:
    """Every participant of ``study``, in the order they agreed (as
    :meth:`prefevo.web.study.store.StudyStore.participants` lists them)."""
    tables = store.tables()
    if "web_meta" not in tables:
        return []
    of_study = (
        "t.experiment = ? AND m.trial_id IN "
        "(SELECT trial_id FROM web_meta WHERE key = ? AND value = ?)"
    )
    params: tuple[Any, ...] = (study, STUDY_KEY, study)
    sql = (
        "SELECT m.trial_id, NULL, m.key, m.value FROM web_meta m "
        f"JOIN trials t ON t.id = m.trial_id WHERE {of_study}"
    )
    if "web_members" in tables:  # a store from before crowds has none
        sql += (
            " UNION ALL SELECT m.trial_id, m.member, m.key, m.value FROM web_members m "
            f"JOIN trials t ON t.id = m.trial_id WHERE {of_study}"
        )
        params += params
    tags: dict[tuple[int, int | None], dict[str, str]] = {}
    for trial_id, member, key, value in store.query(sql, params):
        where = (int(trial_id), None if member is None else int(member))
        tags.setdefault(where, {})[str(key)] = str(value)
    found = [
        StudyParticipant(
            trial_id,
            member,
            meta[PSEUDONYM_KEY],
            meta.get(PLATFORM_KEY),
            meta[CONDITION_KEY],
            float(meta[CONSENTED_KEY]),
        )
        for (trial_id, member), meta in tags.items()
        if PSEUDONYM_KEY in meta  # not a crowd's own trial, whose members are the people
    ]
    return sorted(found, key=lambda p: (p.consented_at, p.trial_id, p.member or 0))


def web_answers(
    store: Store, trial_ids: list[int]
) -> dict[tuple[int, int | None], list[WebAnswer]]:
    """Each participant's answers, in the order given, by (trial id, member)."""
    if not trial_ids or "web_answers" not in store.tables():
        return {}
    member = "member" if "member" in _columns(store, "web_answers") else "NULL"
    marks = ", ".join("?" for _ in trial_ids)
    rows = store.query(
        f"SELECT trial_id, {member}, question, first_key, second_key, answer, shown_at, "
        f"answered_at, undone_at FROM web_answers WHERE trial_id IN ({marks}) ORDER BY id",
        tuple(trial_ids),
    )
    out: dict[tuple[int, int | None], list[WebAnswer]] = {}
    for trial_id, who, question, first, second, answer, shown, answered, undone in rows:
        key = (int(trial_id), None if who is None else int(who))
        out.setdefault(key, []).append(
            WebAnswer(
                int(question),
                int(first),
                int(second),
                int(answer),
                float(shown),
                float(answered),
                undone is not None,
            )
        )
    return out


def participant_state(
    done: bool,
    consented_at: float,
    last_answer_at: float | None,
    time_limit_minutes: float | None,
    now: float,
) -> str:
    """``done``, ``left`` or ``answering``, as the researcher's page says
    (:meth:`prefevo.web.study.server.StudyServer.state`), from the store alone: a participant
    who sent a request but no answer in the last minutes looks silent here."""
    if done:
        return "done"
    timed_out = time_limit_minutes is not None and (now - consented_at) / 60 > time_limit_minutes
    last = max(consented_at, last_answer_at or 0.0)
    silent = (now - last) / 60 > LEFT_AFTER_MINUTES
    return "left" if timed_out or silent else "answering"
