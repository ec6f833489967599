"""A study from one command: one link, twelve participants in three conditions, each
their own token and trial in one store; balanced assignment, resume after a restart,
completion, the researcher's page, isolation between tokens, and bad study files."""

from __future__ import annotations

import csv
import io
import json
import re
import sqlite3
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi.testclient import TestClient  # noqa: E402

from prefevo.cli import main  # noqa: E402
from prefevo.web.app import create_app  # noqa: E402
from prefevo.web.study.app import create_study_app, study_pages  # noqa: E402
from prefevo.web.study.file import assign, tie_order  # noqa: E402
from prefevo.web.study.pages import COLUMNS  # noqa: E402
from study_helpers import (  # noqa: E402
    CODE,
    COOKIE,
    Clock,
    Person,
    condition,
    fresh_client,
    one_line,
    small_study,
    store_rows,
    study_raw,
    study_server,
    toml_text,
)
from web_helpers import BASE, PORT, rid  # noqa: E402

# --- twelve participants, three conditions, a restart ---------------------------------


@pytest.fixture(scope="module")
def study_run(tmp_path_factory):
    """Twelve arrivals (ten with a platform id); six answer to the end, six answer
    once; the server is rebuilt from the store; those six answer on to the end."""
    db = tmp_path_factory.mktemp("study") / "study.db"
    study = small_study()
    server = study_server(db, study)
    people = [Person(fresh_client(server), server) for _ in range(12)]
    platform_ids = [f"PID{i:02d}" if i < 10 else None for i in range(12)]
    arrived = [p.agree(pid) for p, pid in zip(people, platform_ids, strict=True)]
    finished = [p.answer_to_the_end() for p in people[:6]]
    first = []
    for person in people[6:]:
        question = person.next_question()
        assert question == 0 and person.answer(0).status_code == 200
        first.append(question)
    tokens = [p.token for p in people]
    for person in people:
        person.client.__exit__(None, None, None)
    server.close()

    server = study_server(db, study)  # the same store: a restart
    resumed = []
    for person, token in zip(people, tokens, strict=True):
        person.client, person.server = fresh_client(server, token), server
    for person in people[6:]:
        resumed.append(person.next_question())
        finished.append([0, *person.answer_to_the_end()])
    yield {
        "db": db,
        "study": study,
        "server": server,
        "people": people,
        "arrived": arrived,
        "platform_ids": platform_ids,
        "finished": finished,
        "resumed": resumed,
    }
    for person in people:
        person.client.__exit__(None, None, None)
    server.close()


def test_arrivals_are_balanced_and_the_same_arrivals_give_the_same_assignment(study_run, tmp_path):
    study = study_run["study"]
    conditions = [p.condition for p in study_run["arrived"]]
    counts = dict.fromkeys((c.name for c in study.conditions), 0)
    for arrival, name in enumerate(conditions):
        assert assign(study, counts, arrival).name == name  # the rule, replayed
        counts[name] += 1
        assert max(counts.values()) - min(counts.values()) <= 1
    assert counts == {"ppl-mlp": 4, "fs-ppl-mlp": 4, "ppl-linear": 4}
    # the same arrivals on a fresh store: the same conditions, in the same order
    again = study_server(tmp_path / "again.db", study)
    try:
        replayed = [Person(fresh_client(again), again).agree().condition for _ in range(12)]
    finally:
        again.close()
    assert replayed == conditions
    # a condition's k-th participant has the seed of every condition's k-th
    seeds: dict[str, list[int]] = {}
    with sqlite3.connect(study_run["db"]) as conn:
        for participant in study_run["arrived"]:
            (config,) = conn.execute(
                "SELECT config_json FROM trials WHERE id = ?", (participant.trial_id,)
            ).fetchone()
            seeds.setdefault(participant.condition, []).append(json.loads(config)["seed"])
    assert len({tuple(s) for s in seeds.values()}) == 1 and len(set(seeds["ppl-mlp"])) == 4


def test_ties_are_broken_by_the_seed_and_a_full_condition_is_skipped():
    study = small_study(
        conditions=[condition("a", "ppl", "mlp", 1), condition("b", "ppl", "mlp", 3)]
    )
    counts = {"a": 0, "b": 0}
    for arrival in range(4):
        counts[assign(study, counts, arrival).name] += 1
    assert counts == {"a": 1, "b": 3} and assign(study, counts, 4) is None
    # the order is drawn from the seed, not fixed: the first arrival goes anywhere
    firsts = {tie_order(seed, 0, 3)[0] for seed in range(20)}
    assert firsts == {0, 1, 2}
    empty = dict.fromkeys(("ppl-mlp", "fs-ppl-mlp", "ppl-linear"), 0)
    chosen = {assign(small_study(seed=seed), empty, 0).name for seed in range(20)}
    assert chosen == set(empty)


def test_every_participant_answers_to_the_end_and_gets_the_completion_code(study_run):
    for person, questions in zip(study_run["people"], study_run["finished"], strict=True):
        assert questions and questions == list(range(len(questions)))
        me = person.client.get("/study/me.json").json()
        assert me["state"] == "done" and me["next"] == "/study/done"
        page = person.client.get("/", follow_redirects=False)
        assert page.status_code == 303 and page.headers["location"] == "/study/done"
        done = person.client.get("/study/done")
        assert done.status_code == 200 and CODE in done.text
        # done: to look only (an undo would reopen the trial)
        undo = person.client.post(
            "/api/undo", json={"request_id": rid()}, headers={"X-CSRF-Token": person.csrf}
        )
        assert undo.status_code == 409 and "done" in one_line(undo)


def test_a_restart_resumes_every_participant_where_they_were(study_run):
    # the six who had answered once went on at their second question, with the
    # tokens and CSRF tokens of before the restart
    assert study_run["resumed"] == [1] * 6
    with sqlite3.connect(study_run["db"]) as conn:
        for person, questions in zip(study_run["people"], study_run["finished"], strict=True):
            trial_id = person.participant.trial_id
            stored = conn.execute(
                "SELECT question FROM web_answers WHERE trial_id = ? ORDER BY id", (trial_id,)
            ).fetchall()
            assert [q for (q,) in stored] == questions  # each answer stored once
            (status,) = conn.execute(
                "SELECT status FROM trials WHERE id = ?", (trial_id,)
            ).fetchone()
            assert status == "done"


def test_a_returning_participant_resumes_by_platform_id_or_by_their_token(study_run):
    server, people = study_run["server"], study_run["people"]
    before = len(server.participants())
    browser = fresh_client(server)  # another browser, the same platform id
    page = browser.get("/study?PROLIFIC_PID=PID03")
    assert page.status_code == 200 and people[3].participant.pseudonym in page.text
    assert browser.cookies.get(COOKIE) == people[3].token
    link = fresh_client(server)  # their own link, from the welcome page
    entered = link.get(f"/?token={people[11].token}", follow_redirects=False)
    assert entered.status_code == 303 and link.cookies.get(COOKIE) == people[11].token
    assert link.get("/study/me.json").json()["pseudonym"] == people[11].participant.pseudonym
    # the study is full now: a new arrival is told so, a known one is not
    full = fresh_client(server).get("/study?PROLIFIC_PID=NEWCOMER")
    assert full.status_code == 409 and "all the participants" in one_line(full)
    assert len(server.participants()) == before == 12


def test_the_researchers_page_its_json_and_its_export(study_run):
    server, people = study_run["server"], study_run["people"]
    researcher = fresh_client(server)
    entered = researcher.get(f"/study/admin?token={server.admin_token}", follow_redirects=False)
    assert entered.status_code == 303 and entered.headers["location"] == "/study/admin"
    page = researcher.get("/study/admin")
    assert page.status_code == 200
    summary = researcher.get("/study/admin/status.json").json()
    rows = summary["rows"]
    assert [r["pseudonym"] for r in rows] == [p.participant.pseudonym for p in people]
    assert [r["platform_id"] for r in rows] == study_run["platform_ids"]
    assert [r["condition"] for r in rows] == [p.condition for p in study_run["arrived"]]
    for row, questions in zip(rows, study_run["finished"], strict=True):
        assert row["state"] == "done" and not row["timed_out"]
        assert row["answers"] == len(questions) and row["generation"] == row["generations"] == 3
        assert row["minutes"] >= 0
        assert row["pseudonym"] in page.text
    assert [c["participants"] for c in summary["conditions"]] == [4, 4, 4]
    export = researcher.get("/study/admin/export.csv")
    assert export.status_code == 200 and export.headers["content-type"].startswith("text/csv")
    table = list(csv.DictReader(io.StringIO(export.text)))
    assert list(table[0]) == list(COLUMNS) and len(table) == 12
    for line, row in zip(table, rows, strict=True):
        assert line["pseudonym"] == row["pseudonym"] and line["state"] == "done"
        assert line["platform_id"] == (row["platform_id"] or "")
        assert int(line["answers"]) == row["answers"]


# --- time limits, a full study, the completion URL -------------------------------------


def test_a_participant_past_their_time_limit_gets_a_clear_page(tmp_path):
    clock = Clock()
    server = study_server(tmp_path / "s.db", small_study(time_limit_minutes=30), clock)
    try:
        person = Person(fresh_client(server), server)
        person.agree("PIDLATE")
        question = person.next_question()
        assert person.answer(question).status_code == 200
        pending = person.next_question()
        clock.advance(11)  # silent for 11 minutes while their pair waits: left
        assert server.rows()[0]["state"] == "left" and not server.rows()[0]["timed_out"]
        assert server.tidy() == [person.participant.pseudonym]  # their search stops
        assert server.session_of(person.participant) is None
        assert person.next_question() == pending  # back: resumed where they were
        assert server.rows()[0]["state"] == "answering"
        clock.advance(20)  # 31 minutes since the consent: past the limit
        before = store_rows(server.db_path)
        page = person.client.get("/")
        assert page.status_code == 403 and "time for this study is up" in one_line(page)
        late = person.answer(pending)
        assert late.status_code == 403 and "time" in one_line(late)
        assert person.client.get("/study/done").status_code == 403
        me = person.client.get("/study/me.json").json()
        assert me["timed_out"] and me["state"] == "left" and me["minutes_left"] == 0
        assert store_rows(server.db_path) == before
        row = server.rows()[0]
        assert row["state"] == "left" and row["timed_out"] and row["answers"] == 1
        assert server.tidy() == [person.participant.pseudonym]  # their search stops
        assert server.session_of(person.participant) is None
    finally:
        server.close()


def test_the_study_link_lets_a_browser_send_the_consent_with_its_origin(tmp_path):
    """Under ``Referrer-Policy: no-referrer`` a browser sends the consent form with
    ``Origin: null``, which the guard refuses (tests/test_web_browser.py found it): the
    study's pages send their referrer to this server alone."""
    server = study_server(tmp_path / "s.db", small_study())
    person = Person(fresh_client(server), server)
    try:
        assert person.arrive().headers["referrer-policy"] == "same-origin"
        refused = person.client.post(
            "/study/consent", data={"agree": "yes"}, headers={"Origin": "null"}
        )
        assert refused.status_code == 403 and "requests from" in one_line(refused)
    finally:
        person.client.__exit__(None, None, None)
        server.close()


def test_a_full_study_says_so_and_the_completion_url_redirects(tmp_path):
    url = "https://platform.example/complete?cc=XYZ"
    study = small_study(
        conditions=[condition("a", "ppl", "mlp", 1), condition("b", "fs-ppl", "mlp", 1)],
        completion_code=None,
        completion_url=url,
    )
    server = study_server(tmp_path / "s.db", study)
    try:
        first, second = (Person(fresh_client(server), server) for _ in range(2))
        first.agree("PIDA")
        page = second.arrive("PIDB")
        (arrival,) = re.findall(r'name="arrival" value="([^"]+)"', page.text)
        second.agree("PIDC")  # the last place goes to another arrival meanwhile
        before = store_rows(server.db_path)
        late = second.client.post(
            "/study/consent", data={"arrival": arrival, "agree": "yes", "platform_id": "PIDB"}
        )
        assert late.status_code == 409 and "all the participants" in one_line(late)
        assert fresh_client(server).get("/study").status_code == 409
        assert store_rows(server.db_path) == before
        first.answer_to_the_end()
        done = first.client.get("/study/done", follow_redirects=False)
        assert done.status_code == 303 and done.headers["location"] == url
    finally:
        server.close()


# --- isolation: a token opens its own trial and nothing else ---------------------------

PARTICIPANT_ENDPOINTS = [
    ("GET", "/"),
    ("GET", "/api/scene"),
    ("GET", "/api/state"),
    ("GET", "/api/pair"),
    ("GET", "/api/best"),
    ("GET", "/api/answers"),
    ("POST", "/api/answer"),
    ("POST", "/api/undo"),
    ("GET", "/static/app.js"),
    ("GET", "/study/welcome"),
    ("GET", "/study/me.json"),
    ("GET", "/study/done"),
]
ADMIN_ENDPOINTS = [
    ("GET", "/study/admin"),
    ("GET", "/study/admin/status.json"),
    ("GET", "/study/admin/export.csv"),
]
PUBLIC_PATHS = {"/study", "/study/consent", "/study/static"}
#: credential -> (status on a participant's endpoints, status on the researcher's)
REFUSED = {
    "no token": (401, 401),
    "a made-up token": (401, 401),
    "another study's participant": (401, 401),
    "another study's researcher": (401, 401),
    "the researcher's token": (403, None),
    "a participant's token": (None, 403),
    "a stale token (time up)": (403, 403),
    "a participant's token, another's CSRF": (403, 403),
}


@pytest.fixture
def isolation(tmp_path):
    """One study with a participant past the time limit (stale), and two answering:
    A, who has answered once, and B; another study's store beside it."""
    clock = Clock()
    study = small_study(time_limit_minutes=30)
    server = study_server(tmp_path / "s.db", study, clock)
    other = study_server(tmp_path / "other.db", small_study(name="other"))
    people = []
    try:
        stale = Person(fresh_client(server), server)
        stale.agree("PIDSTALE")
        stale.open_page()
        clock.advance(31)
        a, b = Person(fresh_client(server), server), Person(fresh_client(server), server)
        a.agree("PIDA")
        b.agree("PIDB")
        assert a.answer(a.next_question()).status_code == 200
        question = a.next_question()
        b.next_question()
        foreign = Person(fresh_client(other), other)
        foreign.agree()
        people = [stale, a, b, foreign]
        yield server, other, stale, a, b, foreign, question
    finally:
        for person in people:
            person.client.__exit__(None, None, None)
        server.close()
        other.close()


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"token {token}"}


def test_the_table_covers_every_endpoint(isolation):
    server, _, _, a, *_ = isolation
    session = server.session_of(a.participant)
    routes = {r.path for r in study_pages(server).routes} | {
        r.path
        for r in create_app(session, token="t", csrf_token="c", hosts=set(), port=PORT).routes
    }
    covered = {"/static" if p.startswith("/static/") else p for _, p in PARTICIPANT_ENDPOINTS}
    covered |= {p for _, p in ADMIN_ENDPOINTS} | PUBLIC_PATHS | {"/{rest:path}"}
    assert routes <= covered, routes - covered


def test_a_token_opens_its_own_trial_and_nothing_else(isolation):
    server, other, stale, a, b, foreign, question = isolation
    headers_of = {
        "no token": {},
        "a made-up token": auth("x" * 43),
        "another study's participant": auth(foreign.token),
        "another study's researcher": auth(other.admin_token),
        "the researcher's token": auth(server.admin_token),
        "a participant's token": auth(a.token),
        "a stale token (time up)": auth(stale.token),
        "a participant's token, another's CSRF": {**auth(a.token), "X-CSRF-Token": b.csrf},
    }
    answer = {"question": question, "choice": "left", "request_id": rid(), "viewed_ms": 0}
    bodies = {"/api/answer": answer, "/api/undo": {"request_id": rid()}}
    before = store_rows(server.db_path)
    bare = TestClient(create_study_app(server), base_url=BASE)  # no cookie of anyone
    checked = 0
    for credential, (on_participant, on_admin) in REFUSED.items():
        headers = {"X-CSRF-Token": a.csrf, **headers_of[credential]}
        for endpoints, expected in (
            (PARTICIPANT_ENDPOINTS, on_participant),
            (ADMIN_ENDPOINTS, on_admin),
        ):
            for method, path in endpoints:
                if expected is None or (credential.endswith("CSRF") and method == "GET"):
                    continue  # the token's own endpoints; CSRF guards changes only
                if credential.startswith("a stale") and path == "/study/me.json":
                    continue  # their own state says their time is up (below)
                response = bare.request(
                    method, path, json=bodies.get(path), headers=headers, follow_redirects=False
                )
                where = f"{credential}: {method} {path}"
                assert response.status_code == expected, f"{where}: {response.text}"
                assert one_line(response), where
                checked += 1
    assert checked == 91
    me = bare.get("/study/me.json", headers=auth(stale.token)).json()
    assert me["timed_out"] and me["pseudonym"] == stale.participant.pseudonym
    assert store_rows(server.db_path) == before  # nothing changed
    # what A's token opens is A's trial: A's one answer and pair, not B's none
    own = bare.get("/api/answers", headers=auth(a.token)).json()["answers"]
    assert [r["question"] for r in own] == [0]
    assert bare.get("/api/answers", headers=auth(b.token)).json() == {"answers": []}
    assert bare.get("/api/state", headers=auth(a.token)).json()["question"] == question


# --- the command ---------------------------------------------------------------------


def write_study(folder: Path, raw: dict) -> Path:
    path = folder / "study.toml"
    path.write_text(toml_text(raw))
    return path


def test_the_command_prints_the_study_link_and_the_researchers_link(tmp_path, monkeypatch, capsys):
    import uvicorn

    ran = []
    monkeypatch.setattr(uvicorn.Server, "run", lambda self, sockets=None: ran.append(sockets))
    path, db = write_study(tmp_path, study_raw()), tmp_path / "study.db"
    assert main(["study", str(path), "--db", str(db), "--port", "0"]) == 0
    out = capsys.readouterr().out
    assert ran and "study 'pilot', 3 conditions, 0 of 12 participants so far" in out
    (link,) = re.findall(r"(http://127\.0\.0\.1:\d+/study)\s", out)
    (token,) = re.findall(r"/study/admin\?token=(\S+)", out)
    server = study_server(db, small_study())  # the same store keeps the same token
    try:
        assert server.admin_token == token and link.endswith("/study")
    finally:
        server.close()
    # another study file on that store is refused, the store left as it was
    before = db.read_bytes()
    other = write_study(tmp_path, study_raw(instructions="Something else."))
    assert main(["study", str(other), "--db", str(db), "--port", "0"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "another study file (instructions differ)" in line and db.read_bytes() == before


BAD_STUDIES = [
    ("not TOML", "name = ", "not valid TOML"),
    ("no such file", None, "does not exist"),
    ("an unknown field", study_raw(colour="blue"), "colour: unknown field"),
    ("no conditions", study_raw(conditions=[]), "conditions"),
    ("a condition of fs", study_raw(conditions=[condition("x", "fs", "mlp")]), "variant"),
    ("an oracle", study_raw(conditions=[condition("x", "ppl", "oracle")]), "learns nothing"),
    (
        "an unknown world",
        study_raw(conditions=[{**condition("x", "ppl", "mlp"), "world": "v9"}]),
        "unknown world",
    ),
    ("no participants", study_raw(conditions=[condition("x", "ppl", "mlp", 0)]), "participants"),
    ("names repeat", study_raw(conditions=[condition("x", "ppl", "mlp")] * 2), "must not repeat"),
    ("code and URL", study_raw(completion_url="https://a.example/"), "one of them"),
    ("neither code nor URL", study_raw(completion_code=None), "one of them"),
    ("a URL not on the web", study_raw(completion_code=None, completion_url="ftp://a/"), "http"),
    ("another assignment", study_raw(assignment="random"), "assignment"),
    ("a blank consent", study_raw(consent="  \n "), "blank"),
    ("the token as the parameter", study_raw(participant_param="token"), "'token'"),
    ("no time at all", study_raw(time_limit_minutes=0), "time_limit_minutes"),
    ("a bad name", study_raw(name="my study"), "name"),
    (
        "[trial] sets a condition's field",
        study_raw(trial={"variant": "ppl"}),
        "set by each condition",
    ),
    ("[trial] of a bad value", study_raw(trial={"latency": 0}), "every condition's trial: latency"),
    ("an odd T", study_raw(trial={"task": {"steps": 101}}), "task.steps"),
]


@pytest.mark.parametrize(
    ("raw", "message"), [c[1:] for c in BAD_STUDIES], ids=[c[0] for c in BAD_STUDIES]
)
def test_a_bad_study_file_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, raw, message):
    path = tmp_path / "study.toml"
    if isinstance(raw, dict):
        path.write_text(toml_text(raw))
    elif isinstance(raw, str):
        path.write_text(raw)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["study", str(path), "--db", str(tmp_path / "study.db")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("prefevo study: error: ") and message in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no store, nothing


def test_every_problem_is_a_line_of_its_own(tmp_path, capsys):
    raw = study_raw(seed=-1, conditions=[condition("x", "ppl", "oracle")])
    assert main(["study", str(write_study(tmp_path, raw)), "--db", str(tmp_path / "s.db")]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 and "seed" in lines[0] and "learns nothing" in lines[1]
    assert not (tmp_path / "s.db").exists()


def test_a_bad_db_is_refused_before_anything_is_written(tmp_path, capsys):
    text = tmp_path / "notes.txt"
    text.write_text("not a store")
    path = write_study(tmp_path, study_raw())
    assert main(["study", str(path), "--db", str(text)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "prefevo study: error:" in line and text.read_text() == "not a store"
