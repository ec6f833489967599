"""A crowd of people answering one trial in a study (a condition's ``crowd = k``),
through the HTTP API: three participants share one trial, each pair closes after k
answers or its timeout, every answer is stored with its participant, the model
trains on all of them, a restart reopens the pair that was open, and a participant's
token opens their own view only."""

from __future__ import annotations

import csv
import json
import sqlite3
from typing import Any

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from prefevo.analysis.report.export import export_tables  # noqa: E402
from prefevo.cli import main  # noqa: E402
from prefevo.store import Store  # noqa: E402
from prefevo.web import views  # noqa: E402
from study_helpers import (  # noqa: E402
    CODE,
    WAIT,
    Clock,
    Person,
    condition,
    fresh_client,
    one_line,
    small_study,
    study_raw,
    study_server,
    toml_text,
)
from web_helpers import rid  # noqa: E402

CHOICES = ("left", "right", "cant_tell")


def crowd_condition(needed: int, participants: int = 3, **more: Any) -> dict:
    """Three pairs (rounds at generations 0 and 2), answered by a crowd."""
    return {**condition("crowd", "ppl", "mlp", participants), "crowd": needed, **more}


def crowd_study(needed: int = 3, **more: Any):
    return small_study(conditions=[crowd_condition(needed, **more)])


class Member(Person):
    """A participant of a crowd: their pair is the crowd's, until they have answered it."""

    def status(self) -> str:
        return str(self.client.get("/api/state").json()["status"])

    def next_question(self) -> int | None:
        """The question they may answer, once there is one; None once the trial is done."""
        if not self.csrf:
            self.open_page()
        assert self.client.get("/api/scene").status_code == 200  # opens the trial
        session = self.server.session_of(self.participant)
        assert session is not None
        member = self.participant.member

        def ready(s: Any) -> bool:
            return views.state(s, member)["status"] in ("answer", "finished", "error")

        assert session.wait_for(ready, WAIT), "no pair came"
        state = self.client.get("/api/state").json()
        assert state["status"] != "error", state["error"]
        pair = self.client.get("/api/pair").json()["pair"]
        return None if pair is None else int(pair["question"])

    def answer(self, question: int) -> Any:
        member = self.participant.member or 0
        body = {
            "question": question,
            "choice": CHOICES[(question + member) % 3],
            "request_id": rid(),
            "viewed_ms": 0,
        }
        return self.client.post("/api/answer", json=body, headers={"X-CSRF-Token": self.csrf})


def crowd_of(server, n: int = 3) -> list[Member]:
    people = [Member(fresh_client(server), server) for _ in range(n)]
    for i, person in enumerate(people):
        person.agree(f"PIDC{i}")
    return people


def close(people: list[Member], server) -> None:
    for person in people:
        person.client.__exit__(None, None, None)
    server.close()


def stored(db) -> list[tuple]:
    with sqlite3.connect(db) as conn:
        return conn.execute(
            "SELECT question, member, answer FROM web_answers ORDER BY id"
        ).fetchall()


# --- three participants, one trial ---------------------------------------------------


def test_three_participants_answer_one_trial_every_answer_kept_with_its_participant(tmp_path):
    db = tmp_path / "crowd.db"
    server = study_server(db, crowd_study(needed=3))
    people = crowd_of(server)
    try:
        trial_ids = {p.participant.trial_id for p in people}
        assert len(trial_ids) == 1 and [p.participant.member for p in people] == [0, 1, 2]
        questions = []
        while (question := people[0].next_question()) is not None:
            for i, person in enumerate(people):
                assert person.next_question() == question  # the crowd's pair, for each
                assert person.answer(question).status_code == 200
                if i < 2:  # the pair waits for the others: theirs to answer, not yours
                    assert person.status() == "waiting"
                    assert person.client.get("/api/pair").json() == {"pair": None}
                    again = person.answer(question)
                    assert again.status_code == 409, again.text
                    assert "answered question" in one_line(again)
            questions.append(question)
        assert questions == [0, 1, 2]
        for person in people:  # the crowd's trial is done: every member's too
            assert person.client.get("/study/done").text.count(CODE) == 1
    finally:
        close(people, server)
    (trial_id,) = trial_ids
    answers = stored(db)
    assert [(q, m) for q, m, _ in answers] == [(q, m) for q in range(3) for m in range(3)]
    with sqlite3.connect(db) as conn:
        preferences = conn.execute(
            "SELECT member, answer FROM preferences WHERE trial_id = ? ORDER BY seq", (trial_id,)
        ).fetchall()
        (summary,) = conn.execute(
            "SELECT summary_json FROM results WHERE trial_id = ?", (trial_id,)
        ).fetchone()
        (last,) = conn.execute(
            "SELECT preferences FROM generations WHERE trial_id = ? ORDER BY generation DESC",
            (trial_id,),
        ).fetchone()
    # the preferences are every answer, with its member, and the model trained on them
    assert preferences == [(m, a) for _, m, a in answers]
    assert json.loads(summary)["preferences"] == last == 9
    with Store(db, readonly=True) as store:  # and the export says who answered
        export_tables(store, tmp_path / "csv")
    with (tmp_path / "csv" / "answers.csv").open(encoding="utf-8") as handle:
        exported = list(csv.DictReader(handle))
    assert [row["member"] for row in exported] == [str(m) for _, m, _ in answers]


def test_k_answers_close_the_pair_and_its_timeout_closes_it_with_fewer(tmp_path):
    clock = Clock()
    server = study_server(tmp_path / "k.db", crowd_study(needed=2, crowd_timeout_seconds=30), clock)
    people = crowd_of(server)
    try:
        first, second, third = people
        question = first.next_question()
        assert first.answer(question).status_code == 200
        assert second.next_question() == third.next_question() == question
        assert second.answer(question).status_code == 200  # the second of two: closed
        late = third.answer(question)
        assert late.status_code == 409 and "not the pair on screen" in one_line(late)
        following = third.next_question()
        assert following == question + 1
        assert third.answer(following).status_code == 200
        clock.advance(0.6)  # 36 s since its one answer: its timeout has run out
        session = server.session_of(first.participant)
        # the search closes it when it next polls, and asks the next pair
        assert session.wait_for(
            lambda s: s.pending is not None and s.pending.question == following + 1, WAIT
        )
        assert first.next_question() == following + 1
    finally:
        close(people, server)
    assert [(q, m) for q, m, _ in stored(tmp_path / "k.db")] == [(0, 0), (0, 1), (1, 2)]


def test_a_restart_reopens_the_open_pair_with_the_answers_it_has(tmp_path):
    db = tmp_path / "restart.db"
    study = crowd_study(needed=3)
    server = study_server(db, study)
    people = crowd_of(server)
    question = people[0].next_question()
    assert people[0].answer(question).status_code == 200
    assert people[1].next_question() == question
    assert people[1].answer(question).status_code == 200
    tokens = [p.token for p in people]
    close(people, server)

    server = study_server(db, study)  # the same store: every answer of the pair is kept
    for person, token in zip(people, tokens, strict=True):
        person.client, person.server, person.csrf = fresh_client(server, token), server, ""
    try:
        assert people[2].next_question() == question  # still open, waiting for the third
        assert people[0].status() == "waiting"
        assert people[2].answer(question).status_code == 200
        assert people[0].next_question() == question + 1
    finally:
        close(people, server)
    assert [(q, m) for q, m, _ in stored(db)] == [(0, 0), (0, 1), (0, 2)]


def test_a_participants_token_opens_their_own_view_only(tmp_path):
    server = study_server(tmp_path / "own.db", crowd_study(needed=3))
    people = crowd_of(server)
    try:
        a, b, c = people
        question = a.next_question()
        assert a.answer(question).status_code == 200
        assert b.next_question() == c.next_question() == question
        # A's answers and A's count; B has none yet, and the pair is B's to answer
        mine = a.client.get("/api/answers").json()["answers"]
        assert [(r["question"], r["member"]) for r in mine] == [(question, 0)]
        assert b.client.get("/api/answers").json() == {"answers": []}
        assert a.client.get("/api/state").json()["preferences"] == 1
        state = b.client.get("/api/state").json()
        assert state["status"] == "answer" and state["preferences"] == 0
        assert not state["can_undo"]
        undo = a.client.post(
            "/api/undo", json={"request_id": rid()}, headers={"X-CSRF-Token": a.csrf}
        )
        assert undo.status_code == 409 and "not taken back" in one_line(undo)
        # B's request id reused by C is not B's answer handed back to C
        body = {"question": question, "choice": "left", "request_id": rid(), "viewed_ms": 0}
        assert (
            b.client.post("/api/answer", json=body, headers={"X-CSRF-Token": b.csrf}).json()[
                "answer"
            ]["member"]
            == 1
        )
        reused = c.client.post("/api/answer", json=body, headers={"X-CSRF-Token": c.csrf})
        assert reused.status_code == 409
        assert [(q, m) for q, m, _ in stored(server.db_path)] == [(0, 0), (0, 1)]
        # the researcher sees one trial, its three members
        assert server.summary()["conditions"][0]["crowd"] == 3
        rows = server.summary()["rows"]
        assert [(r["member"], r["trial_id"]) for r in rows] == [
            (m, a.participant.trial_id) for m in range(3)
        ]
        assert [r["answers"] for r in rows] == [1, 1, 0]
    finally:
        close(people, server)


# --- the study file -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"conditions": [crowd_condition(4)]},
            "crowd = 4 answers a pair needs more than its 3 participants can give",
        ),
        (
            {"conditions": [{**condition("a", "ppl", "mlp"), "crowd_timeout_seconds": 30}]},
            "crowd_timeout_seconds needs crowd = k",
        ),
        (
            {"trial": {"crowd": [{"noise": 0.1}]}},
            "trial: crowd make a crowd of surrogates",
        ),
        ({"conditions": [crowd_condition(0)]}, "conditions.0.crowd"),
    ],
)
def test_a_bad_crowd_in_a_study_file_is_one_line_and_exit_2(tmp_path, capsys, changes, message):
    path = tmp_path / "study.toml"
    path.write_text(toml_text(study_raw(**changes)), encoding="utf-8")
    db = tmp_path / "study.db"
    assert main(["study", str(path), "--db", str(db)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not db.exists()


# --- a whole study: three conditions, one a crowd, twelve participants ----------------


def test_a_study_of_three_conditions_one_a_crowd_with_twelve_participants(tmp_path, capsys):
    """Issue 44's study from one command: twelve arrivals in three conditions (two of one
    person a trial, one a crowd of four answering one trial); everyone answers to the
    end; the researcher's page and the study's report show all twelve, by condition."""
    db = tmp_path / "study.db"
    conditions = [
        condition("solo-ppl", "ppl", "mlp", 4),
        condition("solo-fs-ppl", "fs-ppl", "mlp", 4),
        crowd_condition(needed=4, participants=4),
    ]
    server = study_server(db, small_study(conditions=conditions))
    people = [Member(fresh_client(server), server) for _ in range(12)]
    try:
        arrived = [person.agree(f"PID{i:02d}") for i, person in enumerate(people)]
        by_condition: dict[str, list[Member]] = {}
        for person, participant in zip(people, arrived, strict=True):
            by_condition.setdefault(participant.condition, []).append(person)
        assert {name: len(group) for name, group in by_condition.items()} == {
            "solo-ppl": 4,
            "solo-fs-ppl": 4,
            "crowd": 4,
        }
        crowd = by_condition["crowd"]
        assert len({p.participant.trial_id for p in crowd}) == 1
        solo_trials = {
            p.participant.trial_id for n in ("solo-ppl", "solo-fs-ppl") for p in by_condition[n]
        }
        assert len(solo_trials) == 8
        for person in by_condition["solo-ppl"] + by_condition["solo-fs-ppl"]:
            assert person.answer_to_the_end()
        rounds = 0
        while (question := crowd[0].next_question()) is not None:
            for member in crowd:
                assert member.next_question() == question
                assert member.answer(question).status_code == 200
            rounds += 1
        assert rounds >= 1
        researcher = fresh_client(server)
        researcher.get(f"/study/admin?token={server.admin_token}")
        summary = researcher.get("/study/admin/status.json").json()
        researcher.__exit__(None, None, None)
    finally:
        close(people, server)
    rows = summary["rows"]
    assert [r["condition"] for r in rows] == [p.condition for p in arrived]
    assert all(r["state"] == "done" for r in rows), rows
    assert [c["participants"] for c in summary["conditions"]] == [4, 4, 4]
    # every crowd member's answer is kept, with its member, once a question
    crowd_answers = [(q, m) for q, m, _ in stored(db) if m is not None]
    assert sorted(crowd_answers) == [(q, m) for q in range(rounds) for m in range(4)]
    assert main(["report", str(db), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    text = json.dumps(report)
    for name in ("solo-ppl", "solo-fs-ppl", "crowd"):
        assert name in text
    assert all(p.participant.pseudonym in text for p in people)


# --- a member who leaves, replaced; the clock --------------------------------------------


def test_a_member_past_the_time_limit_is_replaced_by_the_next_arrival(tmp_path):
    """A crowd of two, a time limit of 40 minutes on the server's monotonic clock: A
    arrives, B 30 minutes later, and 15 minutes after that A has left (45 minutes) and B
    has not (15): the study, full until then, takes C, who takes A's place in the same
    trial (tagged with A's pseudonym); the next arrival is turned away."""
    clock = Clock()
    db = tmp_path / "replace.db"
    study = small_study(conditions=[crowd_condition(2, participants=2)], time_limit_minutes=40)
    server = study_server(db, study, clock)
    a, b, c, d = (Member(fresh_client(server), server) for _ in range(4))
    try:
        first = a.agree("PIDA")
        assert a.answer(a.next_question()).status_code == 200
        clock.advance(30)
        second = b.agree("PIDB")
        assert c.arrive("PIDC").status_code == 409  # full: both places taken
        clock.advance(15)
        rows = {r["pseudonym"]: r for r in server.rows()}
        assert rows[first.pseudonym]["timed_out"] and not rows[second.pseudonym]["timed_out"]
        third = c.agree("PIDC")
        assert (third.trial_id, third.member) == (first.trial_id, 2)
        assert third.replaces == first.pseudonym and second.replaces is None
        assert d.arrive("PIDD").status_code == 409  # A's place is taken now
        question = c.next_question()
        assert c.answer(question).status_code == 200  # C answers the crowd's pair
        assert server.rows()[-1]["replaces"] == first.pseudonym
    finally:
        close([a, b, c, d], server)
    server = study_server(db, study, clock)  # the store keeps who took whose place
    try:
        again = {p.pseudonym: p for p in server.participants()}
        assert again[third.pseudonym].replaces == first.pseudonym
        assert server.is_full()
    finally:
        server.close()


def test_every_timeout_reads_the_monotonic_clock_not_the_wall_clock(tmp_path, monkeypatch):
    """The wall clock set a day on (or back) moves no timeout: a participant's time
    limit, their silence and a crowd's open pair follow the server's monotonic clock."""
    import time

    clock = Clock()
    db = tmp_path / "clock.db"
    study = small_study(
        conditions=[crowd_condition(2, participants=2, crowd_timeout_seconds=30)],
        time_limit_minutes=40,
    )
    server = study_server(db, study, clock)
    first, second = (Member(fresh_client(server), server) for _ in range(2))
    real = time.time
    try:
        first.agree("PIDW1")
        second.agree("PIDW2")
        question = first.next_question()
        assert first.answer(question).status_code == 200
        for jump in (86_400.0, -86_400.0):  # a day on, a day back: nothing times out
            monkeypatch.setattr(time, "time", lambda jump=jump: real() + jump)
            row = server.rows()[0]
            assert row["state"] == "answering" and not row["timed_out"]
            assert server.session_of(first.participant).open is not None  # the pair waits
        monkeypatch.setattr(time, "time", real)
        clock.advance(0.6)  # 36 s on the monotonic clock: the pair's timeout has run out
        session = server.session_of(first.participant)
        assert session.wait_for(
            lambda s: s.pending is not None and s.pending.question == question + 1, WAIT
        )
        monkeypatch.setattr(time, "time", lambda: real() - 86_400.0)
        clock.advance(41)  # and past the time limit, whatever the wall clock says
        assert all(r["timed_out"] for r in server.rows())
        assert first.client.get("/").status_code == 403
    finally:
        monkeypatch.setattr(time, "time", real)
        close([first, second], server)
