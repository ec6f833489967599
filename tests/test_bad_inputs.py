"""Every command against a table of bad inputs: exit 2, one line, nothing touched.

Each case runs in a fresh copy of one folder of files (a results store, a session
file of an earlier ``prefevo serve``, another program's SQLite file, a damaged and a
truncated store, a store of a newer schema, a read-only store, an empty file, a text
file, a folder). After the
command, every file in the folder must be byte for byte what it was, and no file may
have appeared (no ``-wal``/``-shm``, no half-written output).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from prefevo.cli import main
from prefevo.store import Store
from prefevo.web.legacy import LEGACY_SCHEMA
from prefevo.web.study.file import load_study
from stored_trials import make_stored_trial

# the bad databases, by the name of their file in the case folder
MISSING = "nope.db"
REFUSED_BY_ALL = {  # neither a reader nor a writer of a results store may use these
    "folder": "folder",
    "text file": "afile",
    "empty file": "empty.db",
    "foreign SQLite": "other.db",
    "earlier web session": "web.db",
    "damaged store": "damaged.db",
    "truncated store": "truncated.db",
    "newer schema": "newer.db",
}
READER_BAD = {"missing": MISSING, **REFUSED_BY_ALL, "in a missing folder": "missing/t.db"}
WRITER_BAD = {**REFUSED_BY_ALL, "read-only store": "readonly.db", "under a file": "afile/t.db"}
SERVE_BAD = WRITER_BAD  # a results store is what serve keeps a session in


def _cases() -> list[tuple[str, list[str]]]:
    cases: list[tuple[str, list[str]]] = []
    readers = {
        "show": ["show", "{db}", "--trial", "1"],
        "report": ["report", "{db}"],
        "report --json": ["report", "{db}", "--json"],
        "plot": ["plot", "{db}"],
        "export": ["export", "{db}"],
        "explain": ["explain", "{db}", "--trial", "1", "--generations", "2"],
    }
    for command, argv in readers.items():
        for what, name in READER_BAD.items():
            cases.append((f"{command} on {what}", [a.replace("{db}", name) for a in argv]))
    short = ["--generations", "2"]
    writers = {
        "trial --out": ["trial", "--variant", "fs", "--seed", "1", *short, "--out", "{db}"],
        "experiment --out": ["experiment", "--preset", "demo", "--trials", "1", *short],
        "calibrate --out": ["calibrate", "--seeds", "1", "--budgets", "2", "--quiet"],
    }
    for command, argv in writers.items():
        for what, name in WRITER_BAD.items():
            full = [a.replace("{db}", name) for a in argv]
            if "{db}" not in argv:
                full += ["--out", name]
            cases.append((f"{command} {what}", full))
    for what, name in SERVE_BAD.items():
        cases.append((f"serve --db {what}", ["serve", "--db", name, "--port", "0"]))
    for what, name in {**READER_BAD, "results store": "t.db"}.items():
        if name != "web.db":
            cases.append((f"serve --convert {what}", ["serve", "--convert", name, "--db", "n.db"]))
    for what, name in WRITER_BAD.items():
        if name != "web.db":
            cases.append(
                (f"serve --convert into {what}", ["serve", "--convert", "web.db", "--db", name])
            )
    cases += [
        (
            "serve --convert a session without a start",
            ["serve", "--convert", "web.db", "--db", "n.db"],
        ),
        ("serve --convert with --variant", ["serve", "--convert", "web.db", "--variant", "ppl"]),
        ("serve --experiment empty", ["serve", "--experiment", " ", "--db", "n.db", "--port", "0"]),
        ("serve --session a path", ["serve", "--session", "../x", "--db", "n.db", "--port", "0"]),
        ("serve --session empty", ["serve", "--session", "", "--db", "n.db", "--port", "0"]),
    ]
    outputs = {
        "show --out a file": ["show", "t.db", "--trial", "1", "--out", "afile"],
        "show --out under a file": ["show", "t.db", "--trial", "1", "--out", "afile/x"],
        "show --video under a file": ["show", "t.db", "--trial", "1", "--video", "afile/x.mp4"],
        "show --video a folder": ["show", "t.db", "--trial", "1", "--video", "folder"],
        "explain --out a file": ["explain", "t.db", "--trial", "1", "--out", "afile"],
        "plot --out a file": ["plot", "t.db", "--out", "afile"],
        "report --out a file": ["report", "t.db", "--out", "afile"],
        "export --out a file": ["export", "t.db", "--out", "afile"],
        "demo --out a file": ["demo", "--out", "afile"],
        "calibrate --json under a file": [
            *["calibrate", "--seeds", "1", "--budgets", "2", "--quiet"],
            *["--out", "new.db", "--json", "afile/table.json"],
        ],
        "calibrate --json a folder": [
            *["calibrate", "--seeds", "1", "--budgets", "2", "--quiet"],
            *["--out", "new.db", "--json", "folder"],
        ],
    }
    cases += list(outputs.items())
    inputs = {
        "simulate --weights text": ["simulate", "--weights", "afile"],
        "simulate --weights missing": ["simulate", "--weights", "nope.npy"],
        "simulate --weights a folder": ["simulate", "--weights", "folder"],
        "simulate --weights pickle": ["simulate", "--weights", "objects.npy"],
        "simulate --weights wrong shape": ["simulate", "--weights", "short.npy"],
        "simulate --weights a store": ["simulate", "--weights", "t.db"],
        "simulate --task text": ["simulate", "--reference", "--task", "afile"],
        "simulate --task missing": ["simulate", "--reference", "--task", "nope.toml"],
        "simulate --world unknown": ["simulate", "--reference", "--world", "v9"],
        "trial --task a folder": ["trial", "--variant", "fs", "--seed", "1", "--task", "folder"],
        "experiment file text": ["experiment", "afile", "--out", "new.db"],
        "experiment file missing": ["experiment", "nope.toml", "--out", "new.db"],
        "calibrate --world-file text": ["calibrate", "--world-file", "afile", "--out", "new.db"],
        "serve --task text": ["serve", "--task", "afile", "--db", "new.db", "--port", "0"],
        "show a missing trial": ["show", "t.db", "--trial", "99"],
        "explain a trial with no model": ["explain", "t.db", "--trial", "1"],
        "report a missing experiment": ["report", "t.db", "--experiment", "nope"],
        "bench --population 0": ["bench", "--population", "0"],
        "model --xml a folder": ["model", "--xml", "folder"],
        "model --xml under a file": ["model", "--xml", "afile/world.xml"],
        "model --task text": ["model", "--task", "afile", "--xml", "world.xml"],
        "model --results a session": [
            "model",
            "--results",
            "web.db",
            "--trial",
            "1",
            "--xml",
            "w.xml",
        ],
        "model --results damaged": [
            "model",
            "--results",
            "damaged.db",
            "--trial",
            "1",
            "--xml",
            "w.xml",
        ],
        "model --results a missing trial": [
            "model",
            "--results",
            "t.db",
            "--trial",
            "9",
            "--xml",
            "w.xml",
        ],
    }
    cases += list(inputs.items())
    trial = ["trial", "--variant", "fs", "--seed", "1", "--out", "new.db"]
    searches = {  # the peers' settings (issue 43): searches, objectives, descriptors, grids
        "trial --search unknown": [*trial, "--search", "nope"],
        "trial --objectives unknown": [*trial, "--objectives", "quality,wings"],
        "trial --objectives twice": [*trial, "--objectives", "novelty,novelty"],
        "trial --objectives user without a user": [*trial, "--objectives", "user"],
        "trial --objectives with a QD search": [
            *[*trial, "--search", "map-elites", "--objectives", "fitness,novelty"]
        ],
        "trial --evaluations 0": [*trial, "--evaluations", "0"],
        "serve --objectives unknown": ["serve", "--objectives", "wings", "--db", "n.db"],
        **{
            f"experiment with {name}": ["experiment", f"{name}.toml", "--out", "new.db"]
            for name in BAD_SEARCH_TRIALS
        },
    }
    cases += list(searches.items())
    for what, url in BAD_PUBLIC_URLS.items():  # checked before a store or a port is touched
        cases.append((f"serve --public-url {what}", ["serve", "--db", "n.db", "--public-url", url]))
        cases.append(
            (f"study --public-url {what}", ["study", STUDY, "--db", "n.db", "--public-url", url])
        )
    return cases


# what a --public-url must not be (tests/test_web_proxy.py: what each says)
BAD_PUBLIC_URLS = {
    "without a scheme": "study.example.org",
    "of another scheme": "ftp://study.example.org",
    "without a host": "https://",
    "with a path": "https://study.example.org/study",
    "with a query": "https://study.example.org/?a=1",
    "with a fragment": "https://study.example.org#top",
    "with a user name": "https://me@study.example.org",
    "with a port out of range": "https://study.example.org:70000",
}
STUDY = "study.toml"
"""A valid study file, so that a study's only problem is the one its case gives."""


# experiment files whose [trial] table sets the peers' searches wrongly
BAD_SEARCH_TRIALS = {
    "an-unknown-search": 'search = "nsga"',
    "an-unknown-objective": 'objectives = ["age"]',
    "an-unknown-descriptor": 'objectives = ["novelty"]\nnovelty = { descriptor = "heading" }',
    "novelty-k-0": 'objectives = ["novelty"]\nnovelty = { k = 0 }',
    "novelty-settings-without-novelty": "novelty = { k = 5 }",
    "qd-k-0": 'search = "local-competition"\nqd = { k = 0 }',
    "a-grid-finer-than-the-arena": 'search = "map-elites"\nqd = { cells = [500, 20] }',
    "a-grid-of-one-axis": 'search = "map-elites"\nqd = { cells = [20] }',
    "qd-settings-without-qd": "qd = { cells = [10, 10] }",
}


CASES = _cases()


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """The folder every case copies: one file or folder of each kind."""
    root = tmp_path_factory.mktemp("bad-inputs")
    with Store(root / "t.db") as store:
        make_stored_trial(store, "fs", generations=2, population=4, steps=20)
    (root / "afile").write_text("not a database\n")
    (root / "empty.db").write_bytes(b"")
    (root / "folder").mkdir()
    foreign = sqlite3.connect(root / "other.db")
    foreign.executescript("create table meta(k int); insert into meta values(1);")
    foreign.commit()
    foreign.close()
    session = sqlite3.connect(root / "web.db")  # as an earlier prefevo serve made them
    session.executescript(LEGACY_SCHEMA)
    meta = {"format": "1", "config_json": "{}", "salt": "0", "created": "0"}
    session.executemany("INSERT INTO meta VALUES (?, ?)", meta.items())
    session.commit()
    session.close()
    data = (root / "t.db").read_bytes()
    page = 4096
    assert len(data) >= 4 * page
    # bytes overwritten mid-file: a b-tree page of the store becomes garbage
    damaged = bytearray(data)
    damaged[2 * page : 3 * page] = bytes(range(256)) * (page // 256)
    (root / "damaged.db").write_bytes(bytes(damaged))
    (root / "truncated.db").write_bytes(data[: len(data) // 2])
    shutil.copy(root / "t.db", root / "newer.db")
    newer = sqlite3.connect(root / "newer.db")
    newer.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    newer.commit()
    newer.execute("PRAGMA journal_mode=DELETE")  # no -wal beside it, like a copied file
    newer.close()
    shutil.copy(root / "t.db", root / "readonly.db")
    os.chmod(root / "readonly.db", 0o444)
    np.save(root / "objects.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    np.save(root / "short.npy", np.zeros(39))
    (root / STUDY).write_text(
        'name = "pilot"\nseed = 1\nassignment = "balanced"\ncompletion_code = "C0DE"\n'
        'consent = "Agree."\ninstructions = "Choose."\n[[conditions]]\nname = "a"\n'
        'variant = "ppl"\nuser_model = "mlp"\nworld = "v1"\ngenerations = 2\n'
        "participants = 1\n"
    )
    assert load_study(root / STUDY).name == "pilot"
    for name, trial in BAD_SEARCH_TRIALS.items():
        (root / f"{name}.toml").write_text(
            f'name = "bad"\nworld = "v2"\nvariants = ["fs"]\ntrials = 1\n[trial]\n{trial}\n'
        )
    return root


def _state(folder: Path) -> dict[str, str]:
    """Every file and folder below ``folder``, with the hash of each file's bytes."""
    state = {}
    for path in sorted(folder.rglob("*")):
        name = str(path.relative_to(folder))
        state[name] = "folder" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()
    return state


@pytest.mark.parametrize("argv", [argv for _, argv in CASES], ids=[name for name, _ in CASES])
def test_a_bad_input_gets_one_line_exit_2_and_changes_nothing(
    argv, files, tmp_path, monkeypatch, capsys
):
    case = tmp_path / "case"
    shutil.copytree(files, case)
    monkeypatch.chdir(case)
    before = _state(case)
    code = _run(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("prefevo "), err
    assert _state(case) == before


def _run(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exit_:  # argparse's own errors
        return int(exit_.code or 0)


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("web.db", "session file of an earlier prefevo serve"),
        ("web.db", "convert it with: prefevo serve --convert 'web.db' --db NEW.db"),
        ("other.db", "another program's SQLite database"),
        ("damaged.db", "damaged"),
        ("newer.db", "schema version 99, newer than this prefevo"),
        ("empty.db", "an empty file"),
        ("afile", "not a SQLite database"),
    ],
)
def test_the_refusal_names_what_it_found(name, says, files, tmp_path, monkeypatch, capsys):
    shutil.copytree(files, tmp_path / "case")
    monkeypatch.chdir(tmp_path / "case")
    assert _run(["report", name, "--json"]) == 2
    assert says in capsys.readouterr().err


def test_readers_leave_no_side_files(files, tmp_path, monkeypatch, capsys):
    """A store in WAL mode, read by report: no -wal or -shm appear beside it. The first
    report stores the held-out outcomes it computed (once the reader has closed); a
    report that finds them stored leaves the file byte for byte."""
    shutil.copytree(files, tmp_path / "case")
    monkeypatch.chdir(tmp_path / "case")
    before = _state(tmp_path / "case")
    assert _run(["report", "t.db", "--json"]) == 0
    stored = _state(tmp_path / "case")
    assert set(stored) == set(before) and stored["t.db"] != before["t.db"]
    assert _run(["report", "t.db", "--json"]) == 0
    assert _state(tmp_path / "case") == stored
    assert _run(["report", "t.db", "--json", "--no-robust"]) == 0
    assert _state(tmp_path / "case") == stored
    capsys.readouterr()


def test_a_read_only_store_is_reported_with_its_outcomes_unstored(
    files, tmp_path, monkeypatch, capsys
):
    shutil.copytree(files, tmp_path / "case")
    monkeypatch.chdir(tmp_path / "case")
    before = _state(tmp_path / "case")
    assert _run(["report", "readonly.db", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["held_out"]["starts"] == 20
    assert (
        err.startswith("prefevo report: held-out outcomes not stored (")
        and len(err.splitlines()) == 1
    )
    assert _state(tmp_path / "case") == before


def test_a_blank_sqlite_file_becomes_a_store(tmp_path, monkeypatch, capsys):
    """A SQLite file with no tables is no one's data: a writer may use it."""
    monkeypatch.chdir(tmp_path)
    sqlite3.connect("blank.db").execute("PRAGMA user_version = 0").connection.close()
    argv = ["trial", "--variant", "fs", "--seed", "1", "--generations", "1", "--json"]
    assert _run([*argv, "--population", "4", "--out", "blank.db"]) == 0
    with Store("blank.db", readonly=True) as store:
        assert len(store.trials()) == 1
    capsys.readouterr()
