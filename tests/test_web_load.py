"""Load: twenty participants of a study answering at once through the HTTP API, each
with a client of their own. No request may fail and every answer must be stored
exactly once; the p95 response time is printed, never asserted (the machines are
shared and noisy: benchmarks/bench_study_load.py measures it)."""

from __future__ import annotations

import sqlite3
import threading
import time
from collections import Counter

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from prefevo.web.compute import ComputeSlots  # noqa: E402
from prefevo.web.study.load import run_participants, summary  # noqa: E402
from study_helpers import (  # noqa: E402
    WAIT,
    Person,
    client_of,
    condition,
    fresh_client,
    small_study,
    study_server,
)

PARTICIPANTS = 20


def test_twenty_participants_at_once_every_answer_stored_once_and_no_request_fails(tmp_path):
    db = tmp_path / "load.db"
    study = small_study(
        conditions=[
            condition("ppl-mlp", "ppl", "mlp", PARTICIPANTS // 2),
            condition("fs-ppl-mlp", "fs-ppl", "mlp", PARTICIPANTS // 2),
        ]
    )
    server = study_server(db, study)
    clients = [client_of(server) for _ in range(PARTICIPANTS)]
    try:
        people = run_participants(clients, deadline_seconds=240)
    finally:
        for client in clients:
            client.__exit__(None, None, None)
        server.close()
    assert [p.error for p in people] == [None] * PARTICIPANTS
    figures = summary(people)
    assert figures["failed"] == 0 and figures["answers"] >= 2 * PARTICIPANTS
    with sqlite3.connect(db) as conn:
        rows = conn.execute(
            "SELECT trial_id, question, request_id FROM web_answers WHERE undone_at IS NULL"
        ).fetchall()
        preferences = conn.execute("SELECT trial_id, seq FROM preferences").fetchall()
        done = conn.execute("SELECT COUNT(*) FROM trials WHERE status = 'done'").fetchone()[0]
    given = [(a["request_id"], a["question"]) for p in people for a in p.answers]
    assert sorted((r, q) for _, q, r in rows) == sorted(given)  # each answer, once
    assert max(Counter((t, q) for t, q, _ in rows).values()) == 1
    assert len(preferences) == len(rows) and done == PARTICIPANTS
    overall = figures["all"]
    print(
        f"\n{PARTICIPANTS} participants, {figures['requests']} requests, "
        f"{figures['answers']} answers: p50 {overall['p50'] * 1000:.0f} ms, "
        f"p95 {overall['p95'] * 1000:.0f} ms, slowest {overall['max'] * 1000:.0f} ms"
    )
    for name, row in figures.items():
        if isinstance(row, dict) and name != "all":
            print(f"  {name}: n {row['n']}, p95 {row['p95'] * 1000:.0f} ms")


def test_a_search_waiting_for_its_person_leaves_the_processor_to_the_others(tmp_path):
    """With one turn at the processor for every search, A's pair waits unanswered
    while B answers to the end: a search gives its turn up while it waits (if it kept
    it, B's search would never run)."""
    server = study_server(tmp_path / "one.db", small_study(), compute_slots=1)
    a, b = (Person(fresh_client(server), server) for _ in range(2))
    try:
        a.agree()
        b.agree()
        assert a.next_question() == 0  # A's search trains while the pair waits
        assert b.answer_to_the_end() == [0, 1, 2]
        assert server.session_of(a.participant).pending is not None
        assert a.answer_to_the_end() == [0, 1, 2]
    finally:
        for person in (a, b):
            person.client.__exit__(None, None, None)
        server.close()


def test_turns_are_handed_over_first_come_first_served():
    slots = ComputeSlots(1)
    slots.acquire()
    order: list[int] = []
    started = []
    for i in range(3):

        def take(i: int = i) -> None:
            slots.acquire()
            order.append(i)
            slots.release()

        thread = threading.Thread(target=take)
        thread.start()
        while slots.waiting < i + 1:  # queued in this order
            time.sleep(0.001)
        started.append(thread)
    slots.release()
    for thread in started:
        thread.join()
    assert order == [0, 1, 2] and slots.waiting == 0


def test_opening_one_participants_trial_holds_up_no_one_else(tmp_path, monkeypatch):
    """A's trial opening (made to wait here) does not hold the server: B, whose trial
    is open, is served meanwhile, and A's request goes on once it is open."""
    server = study_server(tmp_path / "open.db", small_study())
    a, b = (Person(fresh_client(server), server) for _ in range(2))
    opening, release = threading.Event(), threading.Event()
    try:
        a.agree()
        b.agree()
        assert b.client.get("/api/scene").status_code == 200  # B's trial is open
        real = server._open_trial

        def slow_open(participant):
            opening.set()
            assert release.wait(WAIT)
            return real(participant)

        monkeypatch.setattr(server, "_open_trial", slow_open)
        answered: list[int] = []
        waiting = threading.Thread(
            target=lambda: answered.append(a.client.get("/api/scene").status_code)
        )
        waiting.start()
        assert opening.wait(WAIT)
        served: list[int] = []  # B's request while A's trial opens, in a thread: were
        other = threading.Thread(  # the server held, it would wait, and the join time out
            target=lambda: served.append(b.client.get("/api/state").status_code)
        )
        other.start()
        other.join(WAIT)
        assert served == [200] and not answered
        release.set()
        waiting.join(WAIT)
        assert answered == [200]
    finally:
        release.set()
        for person in (a, b):
            person.client.__exit__(None, None, None)
        server.close()
