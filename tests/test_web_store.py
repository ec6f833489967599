"""A person's session is a trial of a results store: every analysis command reads the
very file ``prefevo serve`` wrote, beside surrogate trials; Undo rewinds it; an
earlier session file converts; an older store is read as it is and migrated on write."""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
import sqlite3
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi.testclient import TestClient  # noqa: E402

from prefevo.cli import main  # noqa: E402
from prefevo.run.driver import register_single_trial  # noqa: E402
from prefevo.store import Store  # noqa: E402
from prefevo.vocabulary import PERSON_EXPERIMENT, PERSON_USER  # noqa: E402
from prefevo.web import views  # noqa: E402
from prefevo.web.db import SessionDB, SessionDBError, find_session, session_names  # noqa: E402
from prefevo.web.legacy import LEGACY_SCHEMA  # noqa: E402
from prefevo.web.session import Session  # noqa: E402
from stored_trials import make_stored_trial  # noqa: E402
from web_helpers import BASE, CSRF, TOKEN, make_app, rid, web_config  # noqa: E402

WAIT = 60.0
ROOT = Path(__file__).resolve().parents[1]


def config(variant="ppl", generations=6, **overrides):
    """Rounds at generations 0, 2 and 4 (six pairs), then the search runs to 6."""
    return web_config(variant, generations, **overrides)


class Page:
    """What the browser does, through the HTTP API."""

    def __init__(self, client: TestClient, session: Session) -> None:
        self.client, self.session = client, session

    def post(self, path: str, body: dict) -> dict:
        response = self.client.post(path, json=body, headers={"X-CSRF-Token": CSRF})
        assert response.status_code == 200, response.text
        return response.json()

    def next_question(self) -> int | None:
        """The pair on screen's question, once there is one; None once it finished."""

        def ready(s: Session) -> bool:
            return s.pending is not None or views.state(s)["status"] in ("finished", "error")

        assert self.session.wait_for(ready, WAIT)
        state = self.client.get("/api/state").json()
        assert state["status"] != "error", state["error"]
        pair = self.client.get("/api/pair").json()["pair"]
        return None if pair is None else pair["question"]

    def answer(self, question: int, choice: str) -> dict:
        body = {"question": question, "choice": choice, "request_id": rid(), "viewed_ms": 0}
        return self.post("/api/answer", body)

    def undo(self) -> dict:
        return self.post("/api/undo", {"request_id": rid()})


def serve(db: Path, cfg, **options):
    session = Session(cfg, db, **options)
    session.start()
    client = TestClient(make_app(session), base_url=BASE)
    client.__enter__()
    assert client.get(f"/?token={TOKEN}", follow_redirects=False).status_code == 303
    return session, client, Page(client, session)


def run_to_the_end(db: Path, cfg, undo_at: int | None = 2, **options) -> list[str]:
    """Answer every pair through the API (undoing once) until the search ends."""
    session, client, page = serve(db, cfg, **options)
    choices = []
    try:
        while (question := page.next_question()) is not None:
            choice = ("left", "right", "cant_tell")[question % 3]
            page.answer(question, choice)
            choices.append(choice)
            if question == undo_at:
                page.undo()
                undo_at = None
                choices.pop()
        assert views.state(session)["status"] == "finished"
    finally:
        client.__exit__(None, None, None)
        session.close()
    return choices


def file_state(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def cli(capsys, *argv: str) -> str:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return captured.out


@pytest.fixture(scope="module")
def finished_session(tmp_path_factory) -> tuple[Path, list[str]]:
    """A ppl session answered to its end through the API, one answer undone."""
    db = tmp_path_factory.mktemp("served") / "results.db"
    return db, run_to_the_end(db, config())


def test_the_session_is_a_trial_of_the_store(finished_session):
    db, choices = finished_session
    with Store(db, readonly=True) as store:
        assert store.experiments() == [PERSON_EXPERIMENT]
        (row,) = store.trials()
        assert (row.variant, row.user_model, row.status) == ("ppl", PERSON_USER, "done")
        assert row.grid_index == -1 and row.generations_done == 6
        assert json.loads(row.config_json)["user_model"] == "mlp"  # what the search learned
        assert [g["generation"] for g in store.generations(row.id)] == list(range(6))
        assert [s["generation"] for s in store.snapshots(row.id)] == [5]
        assert store.result(row.id)["user_model"] is not None
        answers = store.query("SELECT * FROM web_answers ORDER BY id")
        standing = [a for a in answers if a["undone_at"] is None]
        assert len(answers) == len(standing) + 1 == len(choices) + 1
        assert [a["choice"] for a in standing] == choices
        assert all(a["shown_at"] <= a["answered_at"] for a in answers)
        # the preferences are the answers that stand, in their order
        assert store.preferences(row.id) == [
            {
                "first": a["first_key"],
                "second": a["second_key"],
                "answer": a["answer"],
                "generation": a["generation"],
            }
            for a in standing
        ]
        assert store.result(row.id)["summary"]["preferences"] == len(standing)


def test_every_analysis_command_reads_the_file_the_server_wrote(finished_session, tmp_path, capsys):
    served, choices = finished_session
    folder = tmp_path / "copy"
    folder.mkdir()
    db = folder / "results.db"
    shutil.copy(served, db)
    before = file_state(folder)
    out = tmp_path / "out"

    numbers = json.loads(cli(capsys, "report", db, "--json"))
    # the first report stores the held-out outcome it computed; nothing else writes
    stored = file_state(folder)
    assert set(stored) == set(before)
    (condition,) = numbers["conditions"]
    assert condition["condition"] == PERSON_USER
    assert condition["variants"]["ppl"]["n"] == 1
    cli(capsys, "report", db, "--out", out / "report")
    assert "person" in (out / "report" / "report.md").read_text()
    assert "wrote" in cli(capsys, "show", db, "--trial", 1, "--out", out / "show")
    assert (out / "show" / "trial-1-paths.png").stat().st_size > 0
    cli(capsys, "show", db, "--trial", 1, "--generation", 5, "--out", out / "show")
    assert (out / "show" / "trial-1-gen5-paths.png").exists()
    cli(capsys, "export", db, "--out", out / "export")
    preferences = (out / "export" / "preferences.csv").read_text().splitlines()
    assert len(preferences) == 1 + len(choices)
    assert f",{PERSON_USER}," in preferences[1]
    # the person's answers with their times, the undone one too
    with (out / "export" / "answers.csv").open() as handle:
        answers = list(csv.DictReader(handle))
    assert [a["choice"] for a in answers if not a["undone_at"]] == choices
    assert len(answers) == len(choices) + 1
    assert all(float(a["seconds"]) >= 0 for a in answers)
    assert {a["user_model"] for a in answers} == {PERSON_USER}
    cli(capsys, "export", db, "--format", "store", "--out", out / "compact")
    with Store(out / "compact" / "results.db", readonly=True) as compact:
        kept = compact.query("SELECT choice, undone_at FROM web_answers ORDER BY id")
        assert [row["choice"] for row in kept if row["undone_at"] is None] == choices
        assert compact.query("SELECT * FROM web_meta") == []  # the secret stays home
    cli(capsys, "plot", db, "--out", out / "figures")
    assert (out / "figures" / f"fig3-{PERSON_EXPERIMENT}-{PERSON_USER}.png").exists()
    pytest.importorskip("pyoperon")
    explained = cli(
        capsys, "explain", db, "--trial", 1, "--generations", 2, "--policies", 10,
        "--population", 20, "--json", "--out", out / "explain",
    )  # fmt: skip
    payload = json.loads(explained)
    assert payload["user_model"] == PERSON_USER and payload["variant"] == "ppl"
    assert payload["front"]
    # readers write nothing more, leave no -wal or -shm behind
    assert file_state(folder) == stored


def test_a_person_and_surrogates_in_one_report(tmp_path, capsys):
    db = tmp_path / "results.db"
    with Store(db) as store:
        for variant in ("fs", "fs-ppl"):
            make_stored_trial(store, variant, generations=6, population=10)
    # every robot counts as past the barrier: FS-PPL stops asking after one answer
    person = config("fs-ppl", task={"steps": 100, "cleared_y": -50.0})
    assert run_to_the_end(db, person, undo_at=None, experiment="single") == ["left"]
    numbers = json.loads(cli(capsys, "report", db, "--json"))
    by_condition = {c["condition"]: c["variants"] for c in numbers["conditions"]}
    assert set(by_condition) == {"mlp", PERSON_USER}
    assert by_condition["mlp"]["fs-ppl"]["n"] == 1  # the surrogate's alone
    assert by_condition[PERSON_USER]["fs-ppl"]["n"] == 1  # the person's, beside FS
    assert by_condition[PERSON_USER]["fs"]["n"] == by_condition["mlp"]["fs"]["n"] == 1
    cli(capsys, "report", db, "--out", tmp_path / "report")
    text = (tmp_path / "report" / "report.md").read_text()
    assert "person" in text and "mlp" in text
    # a stand-alone trial of the same config is never the person's to resume
    with Store(db) as store:
        surrogate = register_single_trial(store, person, resume=True)
        assert store.trial(surrogate).user_model == "mlp"


def test_a_store_holds_a_session_per_person_and_resumes_each_by_name(tmp_path, capsys):
    db = tmp_path / "study.db"
    alice, bob = config(), config(seed=9)
    assert run_to_the_end(db, alice, undo_at=None, name="alice")
    assert run_to_the_end(db, bob, undo_at=None, name="bob")
    with Store(db, readonly=True) as store:
        names = session_names(store)
        assert set(names) == {"alice", "bob"} and len(set(names.values())) == 2
        rows = {row.id: row for row in store.trials()}
        assert all(
            rows[i].status == "done" and rows[i].user_model == PERSON_USER for i in names.values()
        )
        assert json.loads(rows[names["bob"]].config_json)["seed"] == 9
        assert find_session(store) is None  # neither is the default session
    for name, cfg in (("alice", alice), ("bob", bob)):
        session = Session(cfg, db, name=name)
        try:
            assert session.db.trial_id == names[name]
        finally:
            session.close()
    with pytest.raises(SessionDBError, match="'bob' with another configuration"):
        Session(alice, db, name="bob")
    # both in one report: the person condition has two PPL trials
    numbers = json.loads(cli(capsys, "report", db, "--json"))
    (condition,) = numbers["conditions"]
    assert condition["condition"] == PERSON_USER and condition["variants"]["ppl"]["n"] == 2


def test_an_undo_after_the_end_reopens_the_trial(tmp_path):
    db = tmp_path / "results.db"
    person = config("fs-ppl", task={"steps": 100, "cleared_y": -50.0})
    run_to_the_end(db, person, undo_at=None)
    session, client, page = serve(db, person)
    try:
        with Store(db, readonly=True) as store:
            assert store.trial(1).status == "done"
        page.undo()
        with Store(db, readonly=True) as store:
            row = store.trial(1)
            assert (row.status, row.generations_done, row.best_d_end) == ("running", 0, None)
            assert store.preferences(1) == [] and store.generations(1) == []
            assert store.query("SELECT COUNT(*) FROM results")[0][0] == 0
        assert page.next_question() == 0  # the same first pair, asked again
        page.answer(0, "right")
        assert page.next_question() is None
    finally:
        client.__exit__(None, None, None)
        session.close()
    with Store(db, readonly=True) as store:
        assert store.trial(1).status == "done"
        assert [p["answer"] for p in store.preferences(1)] in ([1], [-1])


def write_earlier_session(store_path: Path, target: Path) -> None:
    """The session in ``store_path`` as an earlier prefevo serve kept it in a file of its
    own (its meta, answers, checkpoints and records as JSON)."""
    db = SessionDB(store_path)
    try:
        meta = {"format": "1", "config_json": json.dumps(db.config().model_dump(mode="json"))}
        meta.update(db.meta())
        old = sqlite3.connect(target)
        old.executescript(LEGACY_SCHEMA)
        old.executemany("INSERT INTO meta VALUES (?, ?)", meta.items())
        for answer in db.answers(include_undone=True):
            values = answer.as_dict()
            marks = ", ".join("?" * len(values))
            old.execute(f"INSERT INTO answers ({', '.join(values)}) VALUES ({marks})", [
                *values.values()
            ])  # fmt: skip
        old.executemany(
            "INSERT INTO checkpoints VALUES (?, ?, ?, 0)",
            [(c.generation, c.answers, c.blob) for c in db.checkpoints()],
        )
        old.executemany(
            "INSERT INTO generations VALUES (?, ?)",
            [(r["generation"], json.dumps(r)) for r in db.records()],
        )
        old.commit()
        old.close()
    finally:
        db.close()


def test_an_earlier_session_file_converts_and_resumes_where_it_was(tmp_path, capsys):
    served = tmp_path / "served.db"
    session, client, page = serve(served, config(generations=12))
    try:
        for choice in ("left", "right", "cant_tell", "left"):
            page.answer(page.next_question(), choice)
        page.undo()
        page.answer(page.next_question(), "right")
        assert page.next_question() == 4
        expected = views.pair(session)
        assert expected is not None
    finally:
        client.__exit__(None, None, None)
        session.close()
    old = tmp_path / "old" / "session.db"
    old.parent.mkdir()
    write_earlier_session(served, old)
    before = file_state(old.parent)
    new = tmp_path / "new.db"
    out = cli(capsys, "serve", "--convert", old, "--db", new)
    assert "trial 1 of experiment 'person' (ppl, 4 answers" in out
    assert file_state(old.parent) == before  # read, never written
    with Store(served, readonly=True) as a, Store(new, readonly=True) as b:
        for table, columns in (
            ("generations", "*"),
            ("preferences", "*"),
            ("web_answers", "*"),
            ("web_checkpoints", "trial_id, generation, answers, blob"),  # not when made
        ):
            sql = f"SELECT {columns} FROM {table} ORDER BY 1, 2"
            assert [tuple(r) for r in a.query(sql)] == [tuple(r) for r in b.query(sql)], table
        # snapshots come from the checkpoints there are (the rounds' and the latest)
        kept = [c.generation for c in SessionDB(new).checkpoints()]
        assert [s["generation"] for s in b.snapshots(1)] == [g for g in kept if g and g % 5 == 0]
        assert b.trial(1).generations_done == a.trial(1).generations_done
    assert new.stat().st_mode & 0o077 == 0  # it holds the session's secret
    again = Session(config(generations=12), new)
    again.start()
    try:
        assert again.wait_for(lambda s: s.pending is not None, WAIT)
        got = views.pair(again)
        assert got is not None and got["question"] == expected["question"]
        assert (got["left"]["key"], got["right"]["key"]) == (
            expected["left"]["key"],
            expected["right"]["key"],
        )
    finally:
        again.close()
    assert main(["serve", "--convert", str(old), "--db", str(new)]) == 2
    assert "holds session 'default' already" in capsys.readouterr().err


def test_a_version_1_store_is_read_as_it_is_and_migrated_on_write(tmp_path, capsys):
    folder = tmp_path / "v1"
    folder.mkdir()
    db = folder / "paper.db"
    shutil.copy(ROOT / "results" / "paper.db", db)
    with Store(db, readonly=True) as store:
        assert store.query("SELECT value FROM meta WHERE key = 'schema_version'")[0][0] == "1"
        trials = len(store.trials())
    before = file_state(folder)
    cli(capsys, "report", db, "--json", "--no-robust")  # 140 trials: the count costs a minute
    assert file_state(folder) == before
    session = Session(config(), db)  # a writer: the store gets the web tables
    session.close()
    with Store(db, readonly=True) as store:  # the engine columns, held-out (v4), crowds (v5)
        assert store.query("SELECT value FROM meta WHERE key = 'schema_version'")[0][0] == "5"
        columns = {r[1] for r in store.query("PRAGMA table_info(trials)")}
        assert {"engine_json", "engine_changes_json"} <= columns
        assert "member" in {r[1] for r in store.query("PRAGMA table_info(preferences)")}
        assert len(store.trials()) == trials + 1
        assert store.trials(PERSON_EXPERIMENT)[0].user_model == PERSON_USER


def test_a_session_stored_under_another_engine_resumes_only_when_asked(tmp_path):
    from prefevo.engine import current_engine
    from prefevo.store import EngineMismatch

    db = tmp_path / "results.db"
    cfg = config()
    session, client, page = serve(db, cfg)
    try:
        page.answer(page.next_question(), "left")
        assert session.wait_for(lambda s: s.db.store.trial(s.db.trial_id).generations_done, WAIT)
    finally:
        client.__exit__(None, None, None)
        session.close()
    with sqlite3.connect(db) as raw:  # the store says another MuJoCo made the session
        (trial_id, text) = raw.execute("SELECT id, engine_json FROM trials").fetchone()
        engine = {**json.loads(text), "mujoco": "3.0.0"}
        raw.execute("UPDATE trials SET engine_json = ?", (json.dumps(engine),))
    refused = Session(cfg, db)
    try:
        with pytest.raises(EngineMismatch, match="MuJoCo 3.0.0 -> "):
            refused.start()
    finally:
        refused.close()
    session = Session(cfg, db, allow_engine_change=True)
    try:
        session.start()
        (change,) = session.db.store.engine_changes_of(trial_id)
        assert change["engine"] == current_engine()
    finally:
        session.close()
