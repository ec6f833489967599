"""The study's report (``prefevo report STUDY.db``): a study of three conditions, one a
crowd, answered through the HTTP API by scripted participants, one of them as the
surrogate's rule would answer and one the opposite; its numbers checked by hand
against the store, as Markdown, HTML and JSON, and its bad inputs."""

from __future__ import annotations

import json
import sqlite3
from typing import Any

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")
scipy_stats = pytest.importorskip("scipy.stats")

from prefevo.analysis.study import data as study_data  # noqa: E402
from prefevo.analysis.study.as_json import study_numbers  # noqa: E402
from prefevo.analysis.study.results import load_study  # noqa: E402
from prefevo.cli import main  # noqa: E402
from prefevo.store import Store  # noqa: E402
from prefevo.web import views  # noqa: E402
from prefevo.web.study import server as web_study  # noqa: E402
from prefevo.web.study import store as study_store  # noqa: E402
from study_helpers import WAIT, Person, condition, fresh_client, small_study, study_server  # noqa: E402
from web_helpers import rid  # noqa: E402

CHOICES = ("left", "right", "cant_tell")
SECONDS = 4.5
"""The viewing time each answer is given, times its question + 1 (see the fixture)."""


def criterion(rule: str, policy: Any) -> float:
    """What the surrogate minimises, written out: eq. 5 for PPL, eq. 8 for FS-PPL."""
    if rule == "eq. 5":
        return (policy.d_edge + policy.d_end) / 2
    return policy.d_edge


class Answerer(Person):
    """A participant who answers each pair by a script, and notes for each question
    what the rule would have answered and what they did (+1 the search's first, -1
    its second, 0 can't tell)."""

    def __init__(self, client: Any, server: Any, script: str, rule: str) -> None:
        super().__init__(client, server)
        self.script, self.rule = script, rule
        self.given: dict[int, tuple[int, int]] = {}
        self.undone = 0

    def next_question(self) -> int | None:
        if not self.csrf:
            self.open_page()
        assert self.client.get("/api/scene").status_code == 200  # opens the trial
        session = self.server.session_of(self.participant)
        member = self.participant.member

        def ready(s: Any) -> bool:
            return views.state(s, member)["status"] in ("answer", "finished", "error")

        assert session is not None and session.wait_for(ready, WAIT), "no pair came"
        pair = self.client.get("/api/pair").json()["pair"]
        return None if pair is None else int(pair["question"])

    def _pending(self, question: int) -> Any:
        pending = self.server.session_of(self.participant).pending
        assert pending is not None and pending.question == question
        return pending

    def rule_says(self, question: int) -> int:
        asked = self._pending(question).asked
        a, b = criterion(self.rule, asked.first), criterion(self.rule, asked.second)
        return 1 if a < b else -1 if b < a else 0

    def send(self, question: int, value: int) -> None:
        """Answer ``value`` in the search's order, as the page would send it."""
        pending, rule = self._pending(question), self.rule_says(question)
        if value == 0:
            choice = "cant_tell"
        else:
            chosen = pending.asked.first if value == 1 else pending.asked.second
            choice = "left" if pending.left.key == chosen.key else "right"
        body = {"question": question, "choice": choice, "request_id": rid(), "viewed_ms": 0}
        sent = self.client.post("/api/answer", json=body, headers={"X-CSRF-Token": self.csrf})
        assert sent.status_code == 200, sent.text
        self.given[question] = (rule, value)

    def answer(self, question: int) -> None:
        rule = self.rule_says(question)
        if self.script == "rule":
            value = rule
        elif self.script == "opposite":
            value = -rule
        else:  # "cyclic": left, right, can't tell by question, as the page's tests do
            choice = CHOICES[question % 3]
            pending = self._pending(question)
            shown = {"left": pending.left, "right": pending.right}.get(choice)
            value = 0 if shown is None else 1 if shown.key == pending.asked.first.key else -1
        self.send(question, value)

    def undo(self) -> None:
        sent = self.client.post(
            "/api/undo", json={"request_id": rid()}, headers={"X-CSRF-Token": self.csrf}
        )
        assert sent.status_code == 200, sent.text
        self.undone += 1

    def to_the_end(self) -> None:
        while (question := self.next_question()) is not None:
            self.answer(question)


def study_file():
    crowd = {**condition("crowd-ppl", "ppl", "mlp", 2), "crowd": 2}
    return small_study(
        conditions=[
            condition("ppl-solo", "ppl", "mlp", 2),
            condition("fs-ppl-solo", "fs-ppl", "mlp", 2),
            crowd,
        ]
    )


SCRIPTS = {
    "ppl-solo": ("rule", "opposite"),
    "fs-ppl-solo": ("cyclic", "rule"),
    "crowd-ppl": ("rule", "opposite"),
}
RULES = {"ppl-solo": "eq. 5", "fs-ppl-solo": "eq. 8", "crowd-ppl": "eq. 5"}


@pytest.fixture(scope="module")
def study_run(tmp_path_factory):
    """Six participants: in ppl-solo one answers as the rule, one the opposite; in
    fs-ppl-solo one answers left, right, can't tell (undoing their first answer once)
    and one answers two pairs and leaves; in the crowd, the rule and its opposite."""
    db = tmp_path_factory.mktemp("study_report") / "study.db"
    server = study_server(db, study_file())
    people: dict[str, list[Answerer]] = {name: [] for name in SCRIPTS}
    for i in range(6):
        client = fresh_client(server)
        joined = Person(client, server).agree(f"PID{i}" if i % 2 == 0 else None)
        place = len(people[joined.condition])
        script = SCRIPTS[joined.condition][place]
        person = Answerer(client, server, script, RULES[joined.condition])
        people[joined.condition].append(person)
    try:
        for person in people["ppl-solo"]:
            person.to_the_end()
        cyclic, leaver = people["fs-ppl-solo"]
        assert cyclic.next_question() == 0
        cyclic.send(0, -cyclic.rule_says(0))  # taken back: the answer below stands
        cyclic.undo()
        cyclic.to_the_end()
        for question in (0, 1):
            assert leaver.next_question() == question
            leaver.answer(question)
        assert leaver.next_question() == 2  # the pair waits for them; they never answer
        first, second = people["crowd-ppl"]
        while (question := first.next_question()) is not None:
            first.answer(question)
            assert second.next_question() == question
            second.answer(question)
    finally:
        for group in people.values():
            for person in group:
                person.client.__exit__(None, None, None)
        server.close()
    with sqlite3.connect(db) as conn:  # the page's viewing times: known values
        conn.execute(
            "UPDATE web_answers SET shown_at = answered_at - (question + 1) * ?", (SECONDS,)
        )
    return {"db": db, "people": people}


@pytest.fixture(scope="module")
def cli_numbers(study_run):
    """The JSON of ``prefevo report STUDY.db --json``, which also stores the held-out
    outcomes (the library's reads below find them there)."""
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["report", str(study_run["db"]), "--json"]) == 0
    return json.loads(out.getvalue())


@pytest.fixture(scope="module")
def study(study_run, cli_numbers):
    with Store(study_run["db"], readonly=True) as store:
        return load_study(store)


def by_pseudonym(study) -> dict[str, Any]:
    return {row.participant.pseudonym: row for row in study.participants}


def stored(db, sql: str, *params: Any) -> list[tuple]:
    with sqlite3.connect(db) as conn:
        return conn.execute(sql, params).fetchall()


# --- the names the report reads the study by --------------------------------------------


def test_the_study_tables_names_are_the_study_stores():
    assert study_data.STUDY_KIND == study_store.STUDY_KIND
    assert (study_data.STUDY_KEY, study_data.CONDITION_KEY, study_data.PSEUDONYM_KEY) == (
        study_store.STUDY_KEY,
        study_store.CONDITION_KEY,
        study_store.PSEUDONYM_KEY,
    )
    assert (study_data.PLATFORM_KEY, study_data.CONSENTED_KEY) == (
        study_store.PLATFORM_KEY,
        study_store.CONSENTED_KEY,
    )
    assert study_data.LEFT_AFTER_MINUTES == web_study.LEFT_AFTER_MINUTES


# --- per participant ---------------------------------------------------------------------


def test_each_participants_numbers_by_hand(study_run, study):
    db = study_run["db"]
    rows = by_pseudonym(study)
    everyone = [p for group in study_run["people"].values() for p in group]
    assert len(rows) == len(everyone) == 6
    for person in everyone:
        who = person.participant
        row = rows[who.pseudonym]
        assert row.participant.condition == who.condition
        assert row.participant.platform_id == who.platform_id
        assert row.participant.member == who.member
        member = -1 if who.member is None else who.member
        answers = stored(
            db,
            "SELECT question, undone_at FROM web_answers WHERE trial_id = ? "
            "AND ifnull(member, -1) = ?",
            who.trial_id,
            member,
        )
        assert row.answers == len(person.given) == sum(1 for _, u in answers if u is None)
        assert row.undone == person.undone
        seconds = sum((question + 1) * SECONDS for question, _ in answers)
        assert row.minutes_answering == pytest.approx(seconds / 60)
        ((status, generations, best),) = stored(
            db, "SELECT status, generations_done, best_d_end FROM trials WHERE id = ?", who.trial_id
        )
        assert row.generations == generations and row.generations_budget == 3
        if status == "done":
            assert row.state == "done" and row.final_d_end == pytest.approx(best)
            ((held_out,),) = stored(
                db,
                "SELECT mean_d_end FROM held_out WHERE trial_id = ? AND generation = ?",
                who.trial_id,
                generations,
            )
            assert row.held_out_d_end == pytest.approx(held_out)
        else:
            assert row.final_d_end is None and row.held_out_d_end is None


def test_agreement_with_the_surrogates_rule_by_hand(study_run, study):
    rows = by_pseudonym(study)
    people = study_run["people"]
    leaver = people["fs-ppl-solo"][1]
    for group in people.values():
        for person in group:
            agreement = rows[person.participant.pseudonym].rule_agreement
            # the leaver's second pair came after the trial's last checkpoint
            unknown = {1} if person is leaver else set()
            judged = [
                (rule, given)
                for question, (rule, given) in person.given.items()
                if given != 0 and rule != 0 and question not in unknown
            ]
            assert agreement.judged == len(judged) > 0
            assert agreement.agree == sum(1 for rule, given in judged if rule == given)
            assert agreement.cant_tell == sum(1 for _, given in person.given.values() if given == 0)
            assert agreement.unknown == len(unknown)
            if person.script == "rule":
                assert agreement.share == 1.0
            if person.script == "opposite":
                assert agreement.share == 0.0
    cyclic = people["fs-ppl-solo"][0]
    assert rows[cyclic.participant.pseudonym].rule_agreement.cant_tell == 1  # question 2
    assert {rows[p.participant.pseudonym].rule for p in people["fs-ppl-solo"]} == {"edge"}
    assert {rows[p.participant.pseudonym].rule for p in people["ppl-solo"]} == {"edge_and_end"}


def test_agreement_within_the_crowd(study_run, study):
    rows = by_pseudonym(study)
    first, second = study_run["people"]["crowd-ppl"]
    one, other = rows[first.participant.pseudonym], rows[second.participant.pseudonym]
    assert [m.pseudonym for m in one.crowd] == [second.participant.pseudonym]
    assert [m.pseudonym for m in other.crowd] == [first.participant.pseudonym]
    preferred = [q for q, (rule, _) in first.given.items() if rule != 0]
    for row in (one, other):
        (member,) = row.crowd
        # the rule and its opposite: they never prefer the same robot
        assert (member.agreement.judged, member.agreement.agree) == (len(preferred), 0)
        assert member.agreement.share == 0.0
    assert one.participant.trial_id == other.participant.trial_id
    for person in study_run["people"]["ppl-solo"]:
        assert rows[person.participant.pseudonym].crowd == []


def test_states_as_the_researchers_page_says(study_run, study_run_now):
    leaver = study_run["people"]["fs-ppl-solo"][1].participant.pseudonym
    for later, expected in ((0.0, "answering"), (11.0, "left")):
        states = {r.participant.pseudonym: r.state for r in study_run_now(later).participants}
        assert states.pop(leaver) == expected
        assert set(states.values()) == {"done"}


@pytest.fixture(scope="module")
def study_run_now(study_run, cli_numbers):
    import time

    def at(minutes_later: float):
        with Store(study_run["db"], readonly=True) as store:
            return load_study(store, now=time.time() + minutes_later * 60)

    return at


# --- per condition -----------------------------------------------------------------------


def test_the_conditions_table_and_tests_by_hand(study_run, study):
    db = study_run["db"]
    held_out: dict[str, list[float]] = {}
    for name, group in study_run["people"].items():
        trials = sorted({p.participant.trial_id for p in group})
        held_out[name] = [
            value
            for (value,) in stored(
                db,
                "SELECT h.mean_d_end FROM held_out h JOIN trials t ON t.id = h.trial_id "
                f"AND h.generation = t.generations_done WHERE t.status = 'done' "
                f"AND t.id IN ({', '.join(map(str, trials))})",
            )
        ]
    assert {k: len(v) for k, v in held_out.items()} == {
        "ppl-solo": 2,
        "fs-ppl-solo": 1,  # the leaver's trial never finished
        "crowd-ppl": 1,  # two members, one trial
    }
    table = study.table()
    rows = {row.key: row for row in table.rows}
    assert list(rows) == ["ppl-solo", "fs-ppl-solo", "crowd-ppl"]
    for name, values in held_out.items():
        assert rows[name].final.n == len(values)
        assert rows[name].held_out.mean == pytest.approx(sum(values) / len(values))
    assert rows["fs-ppl-solo"].unfinished == 1 and rows["crowd-ppl"].unfinished == 0
    assert table.outcome == "held-out"
    pairs = [(c.first_key, c.second_key) for c in table.comparisons]
    assert pairs == [
        ("ppl-solo", "fs-ppl-solo"),
        ("ppl-solo", "crowd-ppl"),
        ("fs-ppl-solo", "crowd-ppl"),
    ]
    for test in table.comparisons:
        a, b = held_out[test.first_key], held_out[test.second_key]
        expected = scipy_stats.mannwhitneyu(a, b, alternative="two-sided")
        assert test.p == pytest.approx(expected.pvalue) and test.u == expected.statistic
    pooled = study.pooled_agreement("ppl-solo")
    rule, opposite = (
        by_pseudonym(study)[p.participant.pseudonym] for p in study_run["people"]["ppl-solo"]
    )
    assert pooled.judged == rule.rule_agreement.judged + opposite.rule_agreement.judged
    assert pooled.agree == rule.rule_agreement.agree  # the opposite agrees on none


# --- the report's files and its JSON ------------------------------------------------------


def test_the_json_carries_the_same_numbers(study, cli_numbers):
    assert cli_numbers == json.loads(json.dumps(study_numbers(study)))
    assert cli_numbers["study"] == "pilot"
    by_name = {p["pseudonym"]: p for p in cli_numbers["participants"]}
    for row in study.participants:
        numbers = by_name[row.participant.pseudonym]
        assert numbers["rule_agreement"]["share"] == row.rule_agreement.share
        assert numbers["answers"] == row.answers and numbers["state"] == row.state
    conditions = {c["condition"]: c for c in cli_numbers["conditions"]}
    assert conditions["crowd-ppl"]["crowd"] == 2 and conditions["crowd-ppl"]["trials"] == 1
    assert conditions["crowd-ppl"]["participants"] == 2 and conditions["ppl-solo"]["n"] == 2
    assert [(t["a"], t["b"]) for t in cli_numbers["tests"]][0] == ("ppl-solo", "fs-ppl-solo")
    assert cli_numbers["outcome"] == "held-out"


def test_the_report_of_a_study_store_is_the_studys(study_run, study, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["report", str(study_run["db"]), "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    markdown = (out / "report.md").read_text(encoding="utf-8")
    page = (out / "report.html").read_text(encoding="utf-8")
    assert markdown.startswith("# prefevo study report: pilot")
    for row in study.participants:
        agreement = row.rule_agreement
        share = f"{agreement.agree}/{agreement.judged} ({100 * agreement.share:.0f}%)"
        line = next(
            x for x in markdown.splitlines() if x.startswith(f"| {row.participant.pseudonym} |")
        )
        assert f"| {share} |" in line and f"| {row.minutes_answering:.1f} |" in line
        assert f"<td>{row.participant.pseudonym}</td>" in page
    assert "ppl-solo vs fs-ppl-solo" in markdown and "ppl-solo vs fs-ppl-solo" in page
    assert study_file().completion_code not in markdown  # a shared report keeps it
    # --study asks for the same report
    again = tmp_path / "again"
    assert main(["report", str(study_run["db"]), "--study", "--out", str(again)]) == 0
    assert (again / "report.md").read_text(encoding="utf-8").splitlines()[4:] == (
        markdown.splitlines()[4:]
    )


def test_a_compact_store_of_a_study_is_the_same_study(study_run, study, cli_numbers, tmp_path):
    """``prefevo export --format store`` of a study keeps its participants' tags (not
    their secrets) and answers: the compact store's report has the same participants,
    answers, crowd agreement and conditions; the rule's agreement, which needs the
    checkpoints, is left out and counted. ``prefevo study`` refuses to go on in it."""
    from prefevo.analysis.report.export import WEB_TAGS_KEPT

    out = tmp_path / "compact"
    assert main(["export", str(study_run["db"]), "--format", "store", "--out", str(out)]) == 0
    (compact,) = out.glob("*.db")
    assert main(["compact", str(compact)]) == 0
    left_out = {"salt", study_store.SECRET_KEY, study_store.ARRIVAL_KEY, "session", "created"}
    for table in ("web_meta", "web_members"):
        keys = {k for (k,) in stored(study_run["db"], f"SELECT DISTINCT key FROM {table}")}
        assert keys <= set(WEB_TAGS_KEPT) | left_out, (table, keys)  # a new key is decided
        kept = {k for (k,) in stored(compact, f"SELECT DISTINCT key FROM {table}")}
        assert kept == keys - left_out, table
    hidden = [
        value
        for table in ("web_meta", "web_members")
        for (value,) in stored(
            study_run["db"],
            f"SELECT value FROM {table} WHERE key IN (?, ?, ?)",
            "salt",
            study_store.SECRET_KEY,
            study_store.ARRIVAL_KEY,
        )
    ]
    held = compact.read_bytes()
    assert hidden and not any(value.encode() in held for value in hidden)
    with Store(compact, readonly=True) as store:
        again = load_study(store)
    assert [p.participant for p in again.participants] == [
        p.participant for p in study.participants
    ]
    for full, small in zip(study.participants, again.participants, strict=True):
        assert (small.answers, small.undone, small.state) == (full.answers, full.undone, full.state)
        assert small.crowd == full.crowd
        assert small.held_out_d_end == full.held_out_d_end
        rule = small.rule_agreement
        assert rule.judged == 0 and rule.unknown + rule.cant_tell == small.answers
    assert [len(c.done) for c in again.cells] == [len(c.done) for c in study.cells]
    from prefevo.cli.study import compact_store_problem

    problem = compact_store_problem(compact)
    assert problem is not None and "is a compact store" in problem and "\n" not in problem
    assert compact_store_problem(study_run["db"]) is None


# --- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, message",
    [
        (["--paths-trial", "best"], "--paths-trial: a study's report draws no robot paths"),
        (["--every", "5"], "--every: a study's report draws no robot paths"),
        (["--json", "--paths-trial", "best"], "--json writes no files"),
    ],
)
def test_options_a_studys_report_does_not_take(study_run, tmp_path, capsys, args, message):
    assert main(["report", str(study_run["db"]), *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and message in captured.err


def test_a_store_without_a_study_asked_for_its_study_report(tmp_path, capsys):
    path = tmp_path / "plain.db"
    with Store(path) as store:
        store.ensure_experiment("plain", {"kind": "a grid"})
    for args in (["--study", "--out", str(tmp_path / "r")], ["--study", "--json"]):
        assert main(["report", str(path), *args]) == 2
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.count("\n") == 1
        assert "--study: experiment 'plain'" in captured.err and "is no study" in captured.err
