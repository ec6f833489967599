"""The package's layout: every command in cli/, what runs trials in run/, the store in
store/; no import circle; and a checkpoint pickled before the move still resumes."""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

from engine_fixtures import no_fixture_sentence
from prefevo.config import stored_trial_config
from prefevo.engine import current_engine, engine_differences
from prefevo.run.lockstep import run_trial
from prefevo.store import Store
from test_trial import digest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "prefevo"
BEFORE_THE_MOVE = ROOT / "tests" / "data" / "checkpoint-before-packages.db"
"""A store holding one FS-PPL trial (the 6-3-1 model) killed after 10 of 16 generations,
its checkpoint pickled by prefevo before its modules were grouped into packages by role
(it names prefevo.trial_state, prefevo.records, ...)."""


def module_names() -> dict[str, Path]:
    names = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


def import_graph() -> dict[str, set[str]]:
    """Module -> the prefevo modules it imports, anywhere in it (at the top, inside a
    function, under TYPE_CHECKING): a circle through a lazy import is a circle too."""
    names = module_names()

    def resolve(name: str) -> str | None:
        while name and name not in names:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, path in names.items():
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [resolve(alias.name) for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [
                    resolve(f"{node.module}.{alias.name}") or resolve(node.module)
                    for alias in node.names
                ]
            else:
                continue
            edges |= {t for t in targets if t and t.startswith("prefevo") and t != name}
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for other in sorted(graph[node]):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            group = []
            while True:
                member = stack.pop()
                group.append(member)
                if member == node:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_no_import_circle():
    assert cycles(import_graph()) == []


def test_the_circle_finder_finds_a_circle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]


def test_every_command_is_in_cli_and_nothing_below_imports_it():
    assert [p.name for p in PACKAGE.rglob("*_cli.py")] == []
    graph = import_graph()
    below = {
        m: e
        for m, e in graph.items()
        if not m.startswith("prefevo.cli") and m != "prefevo.__main__"
    }
    assert {m for m, e in below.items() if any(t.startswith("prefevo.cli") for t in e)} == set()
    registered = [
        line
        for line in (PACKAGE / "cli" / "main.py").read_text().splitlines()
        if '"prefevo.' in line and "#" in line
    ]
    assert all('"prefevo.cli.' in line for line in registered)
    # every module of prefevo.cli with commands is registered, once
    with_commands = {
        f"prefevo.cli.{path.stem}"
        for path in (PACKAGE / "cli").glob("*.py")
        if "\ndef register(" in path.read_text()
    }
    named = [line.split('"')[1] for line in registered]
    assert sorted(named) == sorted(with_commands) and len(named) == len(set(named))


def test_at_most_ten_modules_at_the_top():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= 10, top


def test_a_checkpoint_pickled_before_the_move_resumes_bit_for_bit(tmp_path):
    db = tmp_path / "before.db"
    shutil.copy(BEFORE_THE_MOVE, db)
    with Store(db, readonly=True) as store:
        (row,) = store.trials()
        made_under = store.engine_of(row.id)
        generation, blob = store.checkpoint(row.id)
    assert generation == 10 and b"prefevo.trial_state" in blob and b"prefevo.run" not in blob
    if engine_differences(made_under, current_engine(), learning=True):
        pytest.skip(no_fixture_sentence([made_under], current_engine(), learning=True))
    config = stored_trial_config(row.config_json)
    resumed = run_trial(config, resume_from=blob)
    assert resumed.generations == 16
    assert digest(resumed) == digest(run_trial(config))


def test_the_old_checkpoint_finds_its_classes_in_their_new_modules():
    from prefevo.run import checkpoints
    from prefevo.run.trial import Trial

    with Store(BEFORE_THE_MOVE, readonly=True) as store:
        (row,) = store.trials()
        _, blob = store.checkpoint(row.id)
    trial = Trial.restore(blob, stored_trial_config(row.config_json))
    assert type(trial).__module__ == "prefevo.run.trial"
    assert type(trial.records[0]).__module__ == "prefevo.store.records"
    assert set(checkpoints.MOVED_MODULES.values()) <= set(module_names())
