"""What the study tests share: a tiny study file, its server and app on the test
port, and a scripted participant who answers through the HTTP API as the page does.
Import after ``pytest.importorskip("fastapi")``: the app needs the ``web`` extra."""

from __future__ import annotations

import atexit
import functools
import re
import sqlite3
import time
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from prefevo.run.offload import WorkerPool
from prefevo.web import views
from prefevo.web.app import allowed_hosts, cookie_name
from prefevo.web.study.app import create_study_app
from prefevo.web.study.file import StudyConfig, study_from_dict
from prefevo.web.study.server import StudyServer
from prefevo.web.study.store import Participant
from web_helpers import BASE, PORT, rid

WAIT = 60.0
CODE = "C0MPLETE42"
COOKIE = cookie_name(PORT)


def condition(name: str, variant: str, user_model: str, participants: int = 4) -> dict:
    """Rounds at generations 0 and 2 of 8 robots walking T = 100 steps: three pairs."""
    return {
        "name": name,
        "variant": variant,
        "user_model": user_model,
        "world": "v1",
        "generations": 3,
        "population": 8,
        "query_interval": 2,
        "participants": participants,
    }


def study_raw(**changes: Any) -> dict:
    """Three conditions of four participants, tiny trials; ``changes`` replace fields
    (a field given as None is left out)."""
    raw: dict[str, Any] = {
        "name": "pilot",
        "seed": 7,
        "assignment": "balanced",
        "consent": "You agree that your answers are stored.\n\nYou may stop at any time.",
        "instructions": "Say which robot you like more.",
        "completion_code": CODE,
        "conditions": [
            condition("ppl-mlp", "ppl", "mlp"),
            condition("fs-ppl-mlp", "fs-ppl", "mlp"),
            condition("ppl-linear", "ppl", "linear"),
        ],
        "trial": {"train_after_round": 20, "train_burst": 5, "task": {"steps": 100}},
    }
    raw.update(changes)
    return {k: v for k, v in raw.items() if v is not None}


def small_study(**changes: Any) -> StudyConfig:
    return study_from_dict(study_raw(**changes))


def toml_text(raw: dict, table: str = "") -> str:
    """A study mapping as TOML (the few types a study file holds)."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines, tables, arrays = [], [], []
    for key, v in raw.items():
        if isinstance(v, dict):
            tables.append((key, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((key, v))
        else:
            lines.append(f"{key} = {value(v)}")
    out = "\n".join(lines) + "\n"
    for key, v in tables:
        name = f"{table}.{key}" if table else key
        out += f"\n[{name}]\n" + toml_text(v, name)
    for key, items in arrays:
        name = f"{table}.{key}" if table else key
        for item in items:
            out += f"\n[[{name}]]\n" + toml_text(item, name)
    return out


class Clock:
    """The server's monotonic clock: now, moved on by the tests (no test waits for time
    to pass)."""

    def __init__(self) -> None:
        self.offset = 0.0

    def __call__(self) -> float:
        return time.monotonic() + self.offset

    def advance(self, minutes: float) -> None:
        self.offset += minutes * 60


@functools.cache
def shared_workers() -> WorkerPool:
    """The worker processes every test's study server hands its simulations and fits
    to, as a server hands them to its own: spawned once for the tests, not per server,
    and not niced (a server's are: tests/test_offload.py checks it), so that the other
    test workers running beside them do not starve them."""
    pool = WorkerPool(2, nice=0)
    atexit.register(pool.close)
    return pool


def study_server(
    db: Path, study: StudyConfig, clock: Clock | None = None, **options: Any
) -> StudyServer:
    options.setdefault("work", shared_workers())
    return StudyServer(
        study,
        db,
        hosts=allowed_hosts("127.0.0.1", PORT),
        port=PORT,
        clock=clock or Clock(),
        threads=1,
        **options,
    )


def client_of(server: StudyServer) -> TestClient:
    client = TestClient(create_study_app(server), base_url=BASE)
    client.__enter__()
    return client


def fresh_client(server, token: str | None = None) -> TestClient:
    """A browser of its own, holding ``token`` as its cookie if given."""
    client = client_of(server)
    if token is not None:
        client.cookies.set(COOKIE, token)
    return client


def store_rows(db: Path) -> dict[str, list[tuple]]:
    """Every row of every table of the store, to see that nothing changed."""
    conn = sqlite3.connect(db)
    try:
        tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")]
        return {t: conn.execute(f"SELECT * FROM {t} ORDER BY rowid").fetchall() for t in tables}
    finally:
        conn.close()


def one_line(response) -> str:
    """The one-line message of a refusal: JSON's ``error``, or the page's message."""
    if response.headers.get("content-type", "").startswith("application/json"):
        message = response.json()["error"]
    else:
        (message,) = re.findall(r'<p class="message">(.*?)</p>', response.text)
    assert message and "\n" not in message, response.text
    return message


class Person:
    """A participant, through the HTTP API as the page does: arrive at the study
    link, agree, load the page (its CSRF token), answer every pair."""

    def __init__(self, client: TestClient, server: StudyServer) -> None:
        self.client, self.server = client, server
        self.csrf = ""

    @property
    def token(self) -> str:
        return self.client.cookies.get(cookie_name(PORT)) or ""

    @property
    def participant(self) -> Participant:
        found = self.server.by_token(self.token)
        assert found is not None, "this person has no participant's token"
        return found

    def arrive(self, platform_id: str | None = None) -> Any:
        query = "" if platform_id is None else f"?PROLIFIC_PID={platform_id}"
        return self.client.get(f"/study{query}", follow_redirects=False)

    def agree(self, platform_id: str | None = None) -> Participant:
        page = self.arrive(platform_id)
        assert page.status_code == 200, page.text
        (arrival,) = re.findall(r'name="arrival" value="([^"]+)"', page.text)
        form = {"arrival": arrival, "agree": "yes"}
        if platform_id is not None:
            form["platform_id"] = platform_id
        sent = self.client.post("/study/consent", data=form, follow_redirects=False)
        assert sent.status_code == 303 and sent.headers["location"] == "/study/welcome", sent.text
        assert "participant id" in self.client.get("/study/welcome").text
        return self.participant

    def open_page(self) -> None:
        page = self.client.get("/")
        assert page.status_code == 200, page.text
        (self.csrf,) = re.findall(r'name="csrf-token" content="([^"]+)"', page.text)

    def next_question(self) -> int | None:
        """The question on screen, once there is one; None once the trial is done."""
        if not self.csrf:
            self.open_page()
        assert self.client.get("/api/scene").status_code == 200  # opens the trial
        session = self.server.session_of(self.participant)
        assert session is not None

        def ready(s: Any) -> bool:
            return s.pending is not None or views.state(s)["status"] in ("finished", "error")

        assert session.wait_for(ready, WAIT), "no pair came"
        state = self.client.get("/api/state").json()
        assert state["status"] != "error", state["error"]
        pair = self.client.get("/api/pair").json()["pair"]
        return None if pair is None else int(pair["question"])

    def answer(self, question: int) -> Any:
        body = {
            "question": question,
            "choice": ("left", "right", "cant_tell")[question % 3],
            "request_id": rid(),
            "viewed_ms": 0,
        }
        return self.client.post("/api/answer", json=body, headers={"X-CSRF-Token": self.csrf})

    def answer_to_the_end(self) -> list[int]:
        questions = []
        while (question := self.next_question()) is not None:
            assert self.answer(question).status_code == 200
            questions.append(question)
        return questions
