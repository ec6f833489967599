"""The web session and its HTTP API: answers stored once, guards, restart, undo, look-ahead."""

from __future__ import annotations

import json
import pickle
import re
import sqlite3
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi.testclient import TestClient  # noqa: E402

from prefevo.users.base import ShownPolicy  # noqa: E402
from prefevo.web import views  # noqa: E402
from prefevo.web.app import allowed_hosts, create_app  # noqa: E402
from prefevo.web.db import SessionDBError  # noqa: E402
from prefevo.web.human import GivenAnswer, HumanUser, ReplayMismatch  # noqa: E402
from prefevo.web.session import Session  # noqa: E402
from web_helpers import BASE, CSRF, PORT, TOKEN, make_app, rid, web_config  # noqa: E402

WAIT = 30.0


def wait_pending(session: Session, question: int | None = None) -> dict:
    def ready(s: Session) -> bool:
        return s.pending is not None and (question is None or s.pending.question == question)

    assert session.wait_for(ready, WAIT), f"no pair came (state: {views.state(session)['status']})"
    pair = views.pair(session)
    assert pair is not None
    return pair


@dataclass
class Served:
    client: TestClient
    session: Session
    db: Path

    def post(self, path, body, **headers):
        headers.setdefault("X-CSRF-Token", CSRF)
        if isinstance(body, (dict, list)):
            body = json.dumps(body)
        return self.client.post(
            path, content=body, headers={"Content-Type": "application/json", **headers}
        )

    def answer(self, question, choice, request_id=None, viewed_ms=0):
        body = {"question": question, "choice": choice, "request_id": request_id or rid()}
        return self.post("/api/answer", {**body, "viewed_ms": viewed_ms})


@pytest.fixture
def served(tmp_path):
    db = tmp_path / "session.db"
    session = Session(web_config(), db)
    session.start()
    with TestClient(make_app(session), base_url=BASE) as client:
        login = client.get(f"/?token={TOKEN}", follow_redirects=False)
        assert login.status_code == 303
        yield Served(client, session, db)
    session.close()


def stored_rows(db: Path) -> list[dict]:
    conn = sqlite3.connect(db)
    conn.row_factory = sqlite3.Row
    try:
        rows = [dict(r) for r in conn.execute("SELECT * FROM web_answers ORDER BY id")]
        return [{k: v for k, v in r.items() if k != "trial_id"} for r in rows]
    finally:
        conn.close()


# --- the token, Host, Origin and CSRF guards -----------------------------------------


def test_first_visit_trades_the_token_for_a_cookie(tmp_path):
    session = Session(web_config(), tmp_path / "s.db")
    session.start()
    try:
        with TestClient(make_app(session), base_url=BASE) as client:
            first = client.get(f"/?token={TOKEN}", follow_redirects=False)
            assert first.status_code == 303 and first.headers["location"] == "/"
            cookie = first.headers["set-cookie"].lower()
            assert f"prefevo-token-{PORT}={TOKEN}".lower() in cookie
            assert "httponly" in cookie and "samesite=strict" in cookie
            page = client.get("/")  # the cookie alone now
            assert page.status_code == 200
            assert f'<meta name="csrf-token" content="{CSRF}">' in page.text
            assert "Left is better" in page.text and "Can't tell" in page.text
            assert "script-src 'self'" in page.headers["content-security-policy"]
            assert client.get("/static/app.js").status_code == 200
            assert client.get("/static/vendor/three.module.min.js").status_code == 200
    finally:
        session.close()


@pytest.mark.parametrize(
    ("path", "kind"),
    [("/", "html"), ("/api/state", "json"), ("/api/pair", "json"), ("/static/app.js", "html")],
)
def test_no_token_no_entry(tmp_path, path, kind):
    session = Session(web_config(), tmp_path / "s.db")
    try:
        with TestClient(make_app(session), base_url=BASE) as client:
            for attempt in (client.get(path), client.get(path + "?token=wrong-token")):
                assert attempt.status_code == 401
                if kind == "json":
                    assert "token" in attempt.json()["error"]
                else:
                    assert "?token=" in attempt.text
            scripted = client.get("/api/scene", headers={"Authorization": f"token {TOKEN}"})
            assert scripted.status_code == 200
    finally:
        session.close()


def test_foreign_host_is_refused_even_with_the_token(served):
    for host in ("evil.example", f"evil.example:{PORT}", "127.0.0.1:9999"):
        response = served.client.get("/api/state", headers={"Host": host})
        assert response.status_code == 403
        assert "Host" in response.json()["error"]
    assert served.client.get("/api/state", headers={"Host": f"localhost:{PORT}"}).status_code == 200


def test_foreign_origin_is_refused(served):
    pair = wait_pending(served.session)
    evil = {"Origin": "http://evil.example"}
    assert served.client.get("/api/state", headers=evil).status_code == 403
    refused = served.post(
        "/api/answer",
        {"question": pair["question"], "choice": "left", "request_id": rid(), "viewed_ms": 0},
        **evil,
    )
    assert refused.status_code == 403 and "evil.example" in refused.json()["error"]
    cross = served.client.get("/api/state", headers={"Sec-Fetch-Site": "cross-site"})
    assert cross.status_code == 403
    assert served.client.get("/api/state", headers={"Origin": BASE}).status_code == 200
    assert stored_rows(served.db) == []


def test_state_changes_need_the_csrf_token(served):
    pair = wait_pending(served.session)
    body = {"question": pair["question"], "choice": "left", "request_id": rid(), "viewed_ms": 0}
    for headers in ({"X-CSRF-Token": ""}, {"X-CSRF-Token": "wrong"}):
        response = served.post("/api/answer", body, **headers)
        assert response.status_code == 403 and "CSRF" in response.json()["error"]
    assert (
        served.post("/api/undo", {"request_id": rid()}, **{"X-CSRF-Token": "no"}).status_code == 403
    )
    assert stored_rows(served.db) == []
    assert served.session.pending is not None and served.session.pending.question == 0


def test_the_token_and_csrf_token_survive_a_restart_of_the_same_session(tmp_path):
    from prefevo.web.app import session_tokens

    db = tmp_path / "s.db"
    tokens = []
    for run in range(2):
        session = Session(web_config(), db)
        session.start()
        token, csrf = session_tokens(session)
        tokens.append((token, csrf))
        app = create_app(
            session, token=token, csrf_token=csrf, hosts=allowed_hosts("127.0.0.1", PORT), port=PORT
        )
        try:
            with TestClient(app, base_url=BASE) as client:
                if run == 0:
                    assert client.get(f"/?token={token}").status_code == 200
                    cookies = dict(client.cookies)
                    page = client.get("/").text
                else:
                    # the tab of the first run: its cookie, and the CSRF token in its page
                    client.cookies.update(cookies)
                    wait_pending(session, 0)
                    (found,) = re.findall(r'name="csrf-token" content="([^"]+)"', page)
                    body = {"question": 0, "choice": "left", "request_id": rid(), "viewed_ms": 0}
                    response = client.post(
                        "/api/answer", json=body, headers={"X-CSRF-Token": found}
                    )
                    assert response.status_code == 200, response.text
        finally:
            session.close()
    assert tokens[0] == tokens[1]
    token, csrf = tokens[0]
    assert token != csrf and len(token) >= 43 and len(csrf) >= 43
    # another session file: other tokens, made afresh
    other = Session(web_config(), tmp_path / "other.db")
    try:
        assert set(session_tokens(other)).isdisjoint(tokens[0])
    finally:
        other.close()
    if sys.platform != "win32":
        # the file now holds what the token is made from: only its owner may read it
        assert db.stat().st_mode & 0o077 == 0


def test_a_session_file_from_before_gets_a_secret_that_lasts(tmp_path):
    from prefevo.web.app import session_tokens

    db = tmp_path / "s.db"
    Session(web_config(), db).close()
    conn = sqlite3.connect(db)
    with conn:
        conn.execute("DELETE FROM web_meta WHERE key = 'web_secret'")  # as files made earlier
    conn.close()
    first = Session(web_config(), db)
    tokens = session_tokens(first)
    first.close()
    again = Session(web_config(), db)
    try:
        assert session_tokens(again) == tokens
    finally:
        again.close()


def test_allowed_hosts_names_the_port():
    hosts = allowed_hosts("127.0.0.1", 8000)
    assert {"127.0.0.1:8000", "localhost:8000", "[::1]:8000"} <= hosts
    assert "127.0.0.1" not in hosts and "evil.example:8000" not in hosts
    assert "[::1]:8000" in allowed_hosts("::1", 8000)
    assert "box.lan:8000" in allowed_hosts("0.0.0.0", 8000, ["box.lan"])


# --- every endpoint -------------------------------------------------------------------


def test_scene_state_pair_best_answers(served):
    scene = served.client.get("/api/scene").json()
    assert scene["variant"] == "ppl"
    assert scene["obstacles"][0]["half_size"] == [4.5, 0.1, 0.5]
    assert scene["target"] == [0.0, 6.0] and scene["half_step"] == 50
    assert len(scene["robot"]["legs"]) == 4
    pair = wait_pending(served.session)
    got = served.client.get("/api/pair").json()["pair"]
    assert got["question"] == 0 and got["generation"] == 0
    assert got["left"]["key"] != got["right"]["key"]
    for side in ("left", "right"):
        replay = got[side]["replay"]
        # T = 100, a frame every 5 steps, step 0 included; 5 bodies x 7 numbers
        assert replay["frames"] == 21 and len(replay["poses"]) == 21
        assert all(len(frame) == 35 for frame in replay["poses"])
        assert replay["half_frame"] == 10
        assert replay["frame_seconds"] == pytest.approx(0.1)
    assert got["left"]["key"] == pair["left"]["key"]
    state = served.client.get("/api/state").json()
    assert state["status"] == "answer" and state["question"] == 0
    assert state["preferences"] == 0 and state["generation"] == 0
    assert state["generations"] == 80 and not state["can_undo"]
    assert served.client.get("/api/best").json() == {"best": None}  # no generation yet
    assert served.client.get("/api/answers").json() == {"answers": []}
    assert served.answer(0, "left").status_code == 200
    assert served.session.wait_for(lambda s: views.state(s)["generation"] >= 1, WAIT)
    best = served.client.get("/api/best").json()["best"]
    assert best["replay"]["frames"] == 21 and best["d_end"] > 0
    state = served.client.get("/api/state").json()
    assert state["preferences"] == 1 and state["can_undo"]
    assert state["history"][0][0] == 0 and state["best_d_end"] == min(
        h[1] for h in state["history"]
    )


def test_an_answer_is_stored_with_the_pair_and_the_order_shown(served):
    pair = wait_pending(served.session)
    request_id = rid()
    response = served.answer(0, "right", request_id)
    assert response.status_code == 200
    body = response.json()
    assert body["stored"] and not body["duplicate"]
    (row,) = stored_rows(served.db)
    assert row["request_id"] == request_id and row["question"] == 0 and row["generation"] == 0
    assert (row["left_key"], row["right_key"]) == (pair["left"]["key"], pair["right"]["key"])
    assert {row["first_key"], row["second_key"]} == {row["left_key"], row["right_key"]}
    # "right is better": +1 if the search's first policy was on the right
    assert row["answer"] == (1 if row["first_key"] == row["right_key"] else -1)
    assert row["choice"] == "right" and row["undone_at"] is None
    assert row["shown_at"] <= row["answered_at"]
    # the search got it: P holds it once the round is over
    wait_pending(served.session, question=1)
    trial = served.session.live.trial
    first, second = (trial.preferences.index(row[k]) for k in ("first_key", "second_key"))
    assert trial.preferences.matrix[first, second] == row["answer"]


def test_the_same_request_id_is_stored_once(served):
    wait_pending(served.session)
    request_id = rid()
    first = served.answer(0, "left", request_id)
    again = served.answer(0, "left", request_id)
    assert first.status_code == again.status_code == 200
    assert (
        again.json()["duplicate"] and again.json()["answer"]["id"] == first.json()["answer"]["id"]
    )
    other = served.answer(0, "right", request_id)
    assert other.status_code == 409 and "another answer" in other.json()["error"]
    assert len(stored_rows(served.db)) == 1


#: A good answer to question 0; each bad body below spoils one thing of it.
GOOD = {"question": 0, "choice": "left", "request_id": "abcdefgh12", "viewed_ms": 0}


def spoiled(**changes):
    """GOOD with fields changed; a field given as ... is left out."""
    body = {**GOOD, **changes}
    return {k: v for k, v in body.items() if v is not ...}


BAD_BODIES = [
    (spoiled(choice="up"), 422, "choice"),
    (spoiled(request_id=...), 422, "request_id: field required"),
    (spoiled(extra=1), 422, "extra: unknown field"),
    (spoiled(question="0"), 422, "question"),
    (spoiled(question=True), 422, "question"),
    (spoiled(question=-1), 422, "question"),
    (spoiled(request_id="short"), 422, "request_id"),
    (spoiled(request_id="no spaces allowed"), 422, "request_id"),
    (spoiled(viewed_ms=...), 422, "viewed_ms: field required"),
    (spoiled(viewed_ms=-1), 422, "viewed_ms: input should be greater than or equal to 0"),
    (spoiled(viewed_ms="100"), 422, "viewed_ms: input should be a valid number"),
    (spoiled(viewed_ms=True), 422, "viewed_ms: input should be a valid number"),
    (spoiled(viewed_ms=None), 422, "viewed_ms: input should be a valid number"),
    (spoiled(viewed_ms=float("nan")), 422, "viewed_ms: input should be a finite number"),
    (spoiled(viewed_ms=float("inf")), 422, "viewed_ms: input should be a finite number"),
    # longer than the pair has been on offer (years: the server prepared it just now)
    (spoiled(viewed_ms=1e12), 422, "viewed_ms: the page cannot have shown the pair for"),
    ([0, "left"], 422, "body"),
    ("{not json", 422, "JSON"),
    ("", 422, "body"),
    (json.dumps(spoiled(request_id="a" * 5000)), 413, "bytes"),
]


@pytest.mark.parametrize(("body", "status", "says"), BAD_BODIES)
def test_malformed_answers_get_4xx_and_change_nothing(served, body, status, says):
    wait_pending(served.session)
    response = served.post("/api/answer", body)
    assert response.status_code == status
    error = response.json()["error"]
    assert says.lower() in error.lower()
    assert "Traceback" not in response.text and "\n" not in error
    assert stored_rows(served.db) == []
    assert served.session.pending is not None and served.session.pending.question == 0


def test_shown_at_is_when_the_page_showed_the_pair(served):
    pair = wait_pending(served.session)
    time.sleep(0.5)  # the page got the pair late: the person saw it for 200 ms only
    assert served.answer(0, "left", viewed_ms=200).status_code == 200
    (row,) = stored_rows(served.db)
    assert row["answered_at"] - row["shown_at"] == pytest.approx(0.2, abs=1e-6)
    assert row["shown_at"] >= pair["prepared_at"] + 0.3
    retry = served.answer(0, "left", request_id=row["request_id"], viewed_ms=200)
    assert retry.status_code == 200 and retry.json()["duplicate"]
    assert stored_rows(served.db) == [row]  # the retry changed nothing


def test_a_viewing_time_longer_than_the_pair_was_on_offer_is_refused(served):
    wait_pending(served.session)
    request_id = rid()
    # e.g. a page that kept counting across a server restart, which offered the pair anew
    refused = served.answer(0, "left", request_id, viewed_ms=60_000)
    assert refused.status_code == 422
    error = refused.json()["error"]
    assert "60000 ms" in error and "offer" in error and "\n" not in error
    assert stored_rows(served.db) == []
    assert served.session.pending is not None and served.session.pending.question == 0
    # nothing was kept of the refused request: its id can be used at once
    assert served.answer(0, "left", request_id, viewed_ms=1).status_code == 200
    assert len(stored_rows(served.db)) == 1


def test_an_answer_to_a_pair_not_on_screen_is_refused(served):
    wait_pending(served.session)
    response = served.answer(5, "left")
    assert response.status_code == 409 and "not the pair on screen" in response.json()["error"]
    assert stored_rows(served.db) == []
    assert served.client.post("/api/answer").status_code in (403, 413)  # no body, no CSRF
    assert served.client.get("/api/nowhere").status_code == 404
    assert served.client.put("/api/answer", headers={"X-CSRF-Token": CSRF}).status_code in (
        405,
        413,
    )


def test_undo_takes_back_the_last_answer(served):
    pair0 = wait_pending(served.session)
    keys0 = (pair0["left"]["key"], pair0["right"]["key"])
    assert served.answer(0, "left").status_code == 200
    wait_pending(served.session, question=1)
    undo_id = rid()
    response = served.post("/api/undo", {"request_id": undo_id})
    assert response.status_code == 200 and response.json()["undone"]["question"] == 0
    again = served.post("/api/undo", {"request_id": undo_id})
    assert again.status_code == 200 and again.json()["duplicate"]
    # the same pair comes back, in the same order
    back = wait_pending(served.session, question=0)
    assert (back["left"]["key"], back["right"]["key"]) == keys0
    state = served.client.get("/api/state").json()
    assert state["preferences"] == 0 and not state["can_undo"]
    nothing = served.post("/api/undo", {"request_id": rid()})
    assert nothing.status_code == 409 and "no answer" in nothing.json()["error"]
    rows = stored_rows(served.db)
    assert len(rows) == 1 and rows[0]["undone_at"] is not None  # kept, marked undone
    assert rows[0]["undo_request_id"] == undo_id
    assert served.answer(0, "right").status_code == 200  # the question can be answered anew
    assert [r["choice"] for r in stored_rows(served.db)] == ["left", "right"]


# --- concurrency ------------------------------------------------------------------------


def run_server(session: Session):
    """A real uvicorn server on a free port, in a thread; returns (base_url, stop)."""
    import uvicorn

    from prefevo.cli.serve import bind

    sock = bind("127.0.0.1", 0)
    port = sock.getsockname()[1]
    app = create_app(
        session, token=TOKEN, csrf_token=CSRF, hosts=allowed_hosts("127.0.0.1", port), port=port
    )
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="off"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()

    def stop():
        server.should_exit = True
        thread.join(10)
        sock.close()

    return f"http://127.0.0.1:{port}", stop


def test_50_concurrent_answers_are_all_stored_exactly_once(tmp_path):
    import httpx

    session = Session(web_config(generations=200), tmp_path / "s.db")
    session.start()
    base, stop = run_server(session)
    headers = {"Authorization": f"token {TOKEN}", "X-CSRF-Token": CSRF}
    accepted: list[str] = []
    lock = threading.Lock()

    deadline = time.monotonic() + 120

    def worker(n: int) -> None:
        with httpx.Client(base_url=base, headers=headers, timeout=30) as client:
            while time.monotonic() < deadline:
                with lock:
                    if len(accepted) >= 50:
                        return
                pair = client.get("/api/pair").json()["pair"]
                if pair is None:
                    time.sleep(0.01)  # the search is still on its way to the next pair
                    continue
                request_id = rid()
                body = {
                    "question": pair["question"],
                    "choice": "left",
                    "request_id": request_id,
                    "viewed_ms": 0,
                }
                response = client.post("/api/answer", json=body)
                assert response.status_code in (200, 409), response.text
                if response.status_code == 409:
                    time.sleep(0.01)  # another worker answered first
                if response.status_code == 200:
                    assert not response.json()["duplicate"]
                    with lock:
                        accepted.append(request_id)

    try:
        with ThreadPoolExecutor(4) as pool:
            list(pool.map(worker, range(4)))
        assert len(accepted) >= 50, f"only {len(accepted)} answers in two minutes"
        # and a burst at one pair: 25 copies of one request, 25 different requests
        pair = wait_pending(session)
        same = rid()
        bodies = [same] * 25 + [rid() for _ in range(25)]

        def send(request_id: str) -> httpx.Response:
            with httpx.Client(base_url=base, headers=headers, timeout=30) as client:
                body = {
                    "question": pair["question"],
                    "choice": "right",
                    "request_id": request_id,
                    "viewed_ms": 0,
                }
                return client.post("/api/answer", json=body)

        with ThreadPoolExecutor(50) as pool:
            responses = list(pool.map(send, bodies))
    finally:
        stop()
        session.close()
    winners = {b for b, r in zip(bodies, responses, strict=True) if r.status_code == 200}
    assert len(winners) == 1  # one answer for the pair, whichever came first
    assert all(r.status_code in (200, 409) for r in responses)
    rows = stored_rows(tmp_path / "s.db")
    request_ids = [r["request_id"] for r in rows]
    assert len(request_ids) == len(set(request_ids)) == len(accepted) + 1
    assert set(request_ids) == set(accepted) | winners
    assert [r["question"] for r in rows] == list(range(len(rows)))  # each question once


# --- restart, look-ahead, stop rule -----------------------------------------------------


def test_a_restart_resumes_the_same_session(tmp_path):
    db = tmp_path / "s.db"
    config = web_config()
    session = Session(config, db)
    session.start()
    choices = ["left", "right", "cant_tell", "left", "right"]
    for question, choice in enumerate(choices):  # three rounds and a bit of a fourth
        wait_pending(session, question)
        session.answer(question, choice, rid())
    before = wait_pending(session, len(choices))
    trial = session.live.trial
    matrix, genomes = trial.preferences.matrix, trial.search.genomes.copy()
    ids, generation = trial.search.ids.copy(), trial.generation
    records = views.state(session)["history"]
    session.close()

    again = Session(config, db)
    again.start()
    try:
        after = wait_pending(again, len(choices))
        assert (after["left"]["key"], after["right"]["key"]) == (
            before["left"]["key"],
            before["right"]["key"],
        )
        assert after["left"]["replay"] == before["left"]["replay"]
        resumed = again.live.trial
        assert resumed.generation == generation
        np.testing.assert_array_equal(resumed.preferences.matrix, matrix)
        np.testing.assert_array_equal(resumed.search.genomes, genomes)
        np.testing.assert_array_equal(resumed.search.ids, ids)
        assert resumed.model is not None and resumed.model.trained
        assert views.state(again)["history"] == records
        assert views.state(again)["preferences"] == len(choices)
    finally:
        again.close()
    with pytest.raises(SessionDBError, match="another configuration"):
        Session(web_config(seed=5), db)


def test_a_restarted_server_shows_the_same_pending_pair(tmp_path):
    db = tmp_path / "s.db"
    seen = []
    for run in range(2):
        session = Session(web_config(), db)
        session.start()
        try:
            with TestClient(make_app(session), base_url=BASE) as client:
                client.get(f"/?token={TOKEN}")
                served = Served(client, session, db)
                if run == 0:
                    for question, choice in enumerate(["left", "cant_tell"]):
                        wait_pending(session, question)
                        assert served.answer(question, choice).status_code == 200
                wait_pending(session, 2)
                pair = client.get("/api/pair").json()["pair"]
                seen.append((pair["question"], pair["left"]["key"], pair["right"]["key"]))
                state = client.get("/api/state").json()
                assert state["preferences"] == 2 and state["can_undo"]
                assert [a["choice"] for a in client.get("/api/answers").json()["answers"]] == [
                    "left",
                    "cant_tell",
                ]
        finally:
            session.close()
    assert seen[0] == seen[1]


def test_the_next_pair_is_ready_before_the_last_answer_of_a_round(tmp_path):
    session = Session(web_config(), tmp_path / "s.db")
    session.start()
    try:
        wait_pending(session, 0)  # generation 0: one pair, the last of its round
        line = session.pending.line

        def looked_ahead(s: Session) -> bool:
            return len(line.forks) == 3 and all(f.parked for f in line.forks.values())

        assert session.wait_for(looked_ahead, WAIT)
        forks = dict(line.forks)
        # each has run generations 0 and 1 and is in 2, where it asks the next pair;
        # nothing of it is stored before the answer
        assert all(f.steps_run == 2 for f in forks.values())
        assert session.db.records() == [] and views.state(session)["generation"] == 0
        stored, _ = session.answer(0, "left", rid())
        # the look-ahead that assumed this answer is live, with its pair already out
        assert session.pending is not None and session.pending.question == 1
        assert session.live is forks[stored.answer] and session.live.live
        assert line.cancelled and [f.cancelled for f in forks.values()].count(False) == 1
        assert [r["generation"] for r in session.db.records()] == [0, 1]
        for other in (f for f in forks.values() if f.cancelled):
            other.join(WAIT)
            assert not other.is_alive()  # a line not chosen ends
        # and it is the pair a restart from the stored state gives
        expected = views.pair(session)
    finally:
        session.close()
    again = Session(web_config(), tmp_path / "s.db")
    again.start()
    try:
        got = wait_pending(again, 1)
        assert (got["left"]["key"], got["right"]["key"]) == (
            expected["left"]["key"],
            expected["right"]["key"],
        )
    finally:
        again.close()


def test_a_look_ahead_keeps_the_training_done_while_the_person_watched(tmp_path):
    session = Session(web_config(), tmp_path / "s.db")
    session.start()
    try:
        wait_pending(session, 0)
        session.answer(0, "left", rid())
        wait_pending(session, 1)  # generation 2, pair (0, 2): the model trains meanwhile
        model = session.live.trial.model
        before = model.iterations
        assert session.wait_for(lambda s: model.iterations >= before + 100, WAIT)
        session.answer(1, "left", rid())
        wait_pending(session, 2)  # pair (1, 2), the round's last: look-aheads start
        line = session.pending.line
        assert session.wait_for(lambda s: len(line.forks) == 3, WAIT)
        watched = line.forks[1].trial  # restored from generation 2's checkpoint
        assert watched.model.iterations < before + 100
        session.answer(2, "right", rid())
        wait_pending(session, 3)
        # the chosen look-ahead continued from the live model, not the checkpoint's,
        # and trained on the full P after the round (train_after_round = 20)
        assert session.live.trial.model.iterations >= before + 100 + 20
    finally:
        session.close()


def test_a_look_ahead_that_ran_to_the_end_is_stored_as_the_result_when_chosen(tmp_path):
    # rounds at generations 0 (one pair) and 2 (two pairs); after the last pair's
    # look-aheads start they run generation 2 out, and the budget with it
    session = Session(web_config(generations=3), tmp_path / "s.db")
    session.start()
    try:
        for question in range(2):
            wait_pending(session, question)
            session.answer(question, "left", rid())
        wait_pending(session, 2)
        line = session.pending.line

        def all_finished(s: Session) -> bool:
            return len(line.forks) == 3 and all(f.finished for f in line.forks.values())

        assert session.wait_for(all_finished, WAIT)
        assert session.db.store.trial(session.db.trial_id).status == "running"
        forks = dict(line.forks)
        stored, _ = session.answer(2, "right", rid())
        chosen = forks[stored.answer]
        assert session.live is chosen
        assert views.state(session)["status"] == "finished"
        row = session.db.store.trial(session.db.trial_id)
        assert (row.status, row.generations_done) == ("done", 3)
        result = session.db.store.result(row.id)
        np.testing.assert_array_equal(result["final_genomes"], chosen.trial.search.genomes)
        assert result["summary"]["preferences"] == 3
        assert [r["generation"] for r in session.db.records()] == [0, 1, 2]
    finally:
        session.close()


def test_without_look_ahead_the_model_trains_until_the_answer(tmp_path):
    session = Session(web_config(), tmp_path / "s.db", lookahead=False)
    session.start()
    try:
        for question in range(2):
            wait_pending(session, question)
            session.answer(question, "left", rid())
        wait_pending(session, 2)  # the second pair of round 2: policies 0 and 1 are ranked
        model = session.live.trial.model
        start = model.iterations
        assert session.wait_for(lambda s: model.iterations > start + 50, WAIT)
    finally:
        session.close()


def test_fs_ppl_stops_asking_once_a_robot_gets_past(tmp_path):
    # every robot counts as past the barrier: the first answer is the last
    config = web_config("fs-ppl", task={"steps": 100, "cleared_y": -50.0}, generations=8)
    session = Session(config, tmp_path / "s.db")
    session.start()
    try:
        wait_pending(session, 0)
        session.answer(0, "left", rid())
        assert session.wait_for(lambda s: views.state(s)["status"] == "finished", WAIT)
        assert session.pending is None and views.state(session)["generation"] == 8
    finally:
        session.close()


def test_fs_ppl_waits_for_the_streak_its_config_names(tmp_path):
    # every robot is past the barrier, but the person stops only after 1,000 looks in a
    # row (stop_after_passes): the page goes on asking after the first answer
    config = web_config(
        "fs-ppl", task={"steps": 100, "cleared_y": -50.0}, generations=8, stop_after_passes=1000
    )
    session = Session(config, tmp_path / "s.db")
    session.start()
    try:
        wait_pending(session, 0)
        session.answer(0, "left", rid())
        wait_pending(session, 1)
        assert session.live.trial.user.passes_in_a_row >= 2
    finally:
        session.close()


def test_a_persons_stop_streak_survives_a_checkpoint():
    user = HumanUser(1.0, passes_needed=3)
    user.observe(np.array([2.0]))
    user.observe(np.array([2.0]))
    restored = pickle.loads(pickle.dumps(user))
    assert restored.active and restored.passes_in_a_row == 2 and restored.passes_needed == 3
    restored.observe(np.array([2.0]))
    assert not restored.active
    # a session stored before the streak was kept: the paper's rule
    old = HumanUser.__new__(HumanUser)
    old.__setstate__({"stop_above_y": 1.0, "_stopped": False})
    old.observe(np.array([2.0]))
    assert not old.active


def shown(key: int) -> ShownPolicy:
    return ShownPolicy(key, 1.0, 1.0, 0.0, (0.0, 0.0), (0.0, 0.0), np.zeros(40))


def test_a_replayed_pair_must_match_the_stored_one():
    class Line:
        live = True

        def check(self):
            pass

    user = HumanUser(None, [GivenAnswer(1, 2, -1, 0), GivenAnswer(1, 2, 1, 0)])
    user.attach(Line())
    assert user.request(shown(1), shown(2)).poll(0) == -1  # given back, nobody asked
    with pytest.raises(ReplayMismatch, match="different version"):
        user.request(shown(1), shown(3))


def test_fs_is_refused(tmp_path):
    with pytest.raises(ValueError, match="asks no one"):
        Session(web_config("fs"), tmp_path / "s.db")


# --- the command ------------------------------------------------------------------------


def test_serve_names_the_extra_when_it_is_missing(monkeypatch, capsys, tmp_path):
    from prefevo.cli import main

    monkeypatch.setitem(sys.modules, "uvicorn", None)
    code = main(["serve", "--db", str(tmp_path / "s.db"), "--port", "0"])
    assert code == 2
    assert "pip install 'prefevo[web]'" in capsys.readouterr().err


def test_serve_refuses_options_that_disagree_with_the_stored_session(tmp_path):
    from prefevo.cli.serve import session_config
    from prefevo.errors import UsageError

    db = tmp_path / "s.db"
    Session(web_config("ppl"), db).close()
    stored = session_config(db, {})
    assert stored.variant == "ppl" and stored.population == 10
    assert session_config(db, {"variant": "ppl"}) == stored
    with pytest.raises(UsageError, match="--variant 'ppl'"):
        session_config(db, {"variant": "fs-ppl"})
    fresh = session_config(tmp_path / "new.db", {"population": 12})
    assert fresh.variant == "fs-ppl" and fresh.population == 12
    (tmp_path / "junk.db").write_text("not a database at all, just text" * 10)
    with pytest.raises(UsageError):
        session_config(tmp_path / "junk.db", {})


def test_serve_reports_a_taken_port(tmp_path):
    from prefevo.cli.serve import bind
    from prefevo.errors import UsageError

    taken = bind("127.0.0.1", 0)
    try:
        with pytest.raises(UsageError, match="cannot listen"):
            bind("127.0.0.1", taken.getsockname()[1])
    finally:
        taken.close()


def test_the_three_js_licence_ships_with_it():
    import prefevo.web

    static = Path(prefevo.web.__file__).parent / "static"
    licence = (static / "vendor" / "three.LICENSE").read_text()
    assert "MIT License" in licence
    head = (static / "vendor" / "three.module.min.js").read_text()[:200]
    assert re.search(r"SPDX-License-Identifier: MIT", head)
