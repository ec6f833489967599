"""The package's layout: every command in cli/, what runs trials in run/, the store in
store/; the packages in layers, no import running up or sideways and no circle; the old
module paths that moved still import; and a checkpoint pickled before the move still
resumes."""

from __future__ import annotations

import ast
import functools
import importlib
import shutil
import subprocess
import sys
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


@functools.cache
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
    function, under TYPE_CHECKING): a circle through a lazy import is a circle too.
    A fresh copy each time, the tests add faults to it."""
    return {module: set(targets) for module, targets in _import_graph().items()}


@functools.cache
def _import_graph() -> dict[str, set[str]]:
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


# --- the layers ---------------------------------------------------------------------------

LAYERS: tuple[tuple[str, ...], ...] = (
    ("__main__",),  # python -m prefevo
    ("cli",),
    ("web.study", "analysis.study"),
    ("web", "analysis.report"),
    ("analysis.explain",),
    ("analysis",),  # its __init__: the table of the modules that moved
    ("run", "envs"),
    ("users", "config"),
    ("world", "store"),
    ("engine",),
    ("robot", "search"),
    ("task", "variants"),
    ("prefevo", "errors", "extras", "vocabulary", "data", "presets"),
)
"""The packages (and the modules at the top, each on its own) from the highest down, as
they are: a package imports only from packages on lower lines, never from its own line
or above. Measured, not wished for: web and analysis share no import (APART); envs sits
beside run (nothing imports it); the store is above the robot (it records the engine,
and engine.py reads which control step the robot compiled); config and world are above
the robot (they hold its parameters), the task below it; search is beside the robot,
knowing nothing of MuJoCo."""

APART = (("web", "analysis"),)
"""Trees of packages that share no import either way, whatever their lines."""

KNOWN_UPWARD: dict[tuple[str, str], str] = {}
"""Imports that run up, each with its reason, left out of the checks until moved: one
that is gone fails :func:`test_the_known_upward_imports_are_still_there`, so the list
only shrinks."""


def package_of(module: str) -> str:
    """``prefevo.analysis.report.write`` -> ``analysis.report``; a module at the top is a
    package of its own (``prefevo.world`` -> ``world``, ``prefevo`` -> ``prefevo``)."""
    path = module_names()[module]
    parts = path.relative_to(PACKAGE).parts
    if len(parts) == 1 and parts[0] != "__init__.py":
        return module.removeprefix("prefevo.") if module != "prefevo" else "prefevo"
    return ".".join(parts[:-1]) or "prefevo"


def package_graph(
    graph: dict[str, set[str]], known: dict[tuple[str, str], str] = KNOWN_UPWARD
) -> dict[str, dict[str, set[str]]]:
    """Package -> the packages it imports -> the module imports that make each edge."""
    out: dict[str, dict[str, set[str]]] = {}
    for module, targets in graph.items():
        edges = out.setdefault(package_of(module), {})
        for target in targets:
            if (module, target) in known or package_of(target) == package_of(module):
                continue
            edges.setdefault(package_of(target), set()).add(f"{module} -> {target}")
    return out


def layer_problems(
    packages: dict[str, dict[str, set[str]]],
    layers: tuple[tuple[str, ...], ...] = LAYERS,
    apart: tuple[tuple[str, str], ...] = APART,
) -> list[str]:
    """Every import between packages that the layers do not allow, one line each."""
    line = {name: index for index, names in enumerate(layers) for name in names}
    problems = [f"{name}: on no line of LAYERS" for name in sorted(set(packages) - set(line))]

    def under(package: str, tree: str) -> bool:
        return package == tree or package.startswith(f"{tree}.")

    for package, edges in sorted(packages.items()):
        for target, imports in sorted(edges.items()):
            how = "; ".join(sorted(imports))
            if package not in line or target not in line:
                continue
            if any(
                (under(package, a) and under(target, b)) or (under(package, b) and under(target, a))
                for a, b in apart
            ):
                problems.append(f"{package} imports {target}, which it is apart from: {how}")
            elif line[target] <= line[package]:
                where = "its own line" if line[target] == line[package] else "a higher line"
                problems.append(f"{package} imports {target}, on {where}: {how}")
    return problems


def test_every_import_runs_down_the_layers():
    assert layer_problems(package_graph(import_graph())) == []


def test_no_circle_between_packages():
    packages = package_graph(import_graph())
    assert cycles({p: set(edges) for p, edges in packages.items()}) == []


def test_the_known_upward_imports_are_still_there():
    graph = import_graph()
    assert [edge for edge in KNOWN_UPWARD if edge[1] not in graph.get(edge[0], set())] == []


def test_the_layer_check_finds_an_import_up_sideways_or_apart():
    """The checks above on a graph with the faults put in: each is found, with the
    import that makes it."""
    graph = import_graph()
    faults = {
        "prefevo.store.reader": "prefevo.analysis.report.stats",  # up
        "prefevo.users.base": "prefevo.config",  # along its own line
        "prefevo.web.session": "prefevo.analysis.report.stats",  # web and analysis apart
        "prefevo.analysis.explain.show": "prefevo.analysis.report.plots",  # up, inside
    }
    for module, target in faults.items():
        graph[module] = graph[module] | {target}
    problems = layer_problems(package_graph(graph))
    assert len(problems) == len(faults)
    for (module, target), problem in zip(sorted(faults.items()), problems, strict=True):
        assert f"{module} -> {target}" in problem
    # a circle between packages, through modules that are no circle themselves
    graph = import_graph()
    graph["prefevo.store.files"] = graph["prefevo.store.files"] | {"prefevo.run.trial"}
    packages = package_graph(graph)
    assert ["run", "store"] in cycles({p: set(edges) for p, edges in packages.items()})
    # and a package nobody placed
    assert layer_problems({"newcomer": {}}) == ["newcomer: on no line of LAYERS"]


def test_each_new_package_says_what_it_holds_and_what_it_may_import():
    for name in (
        "analysis",
        "analysis.report",
        "analysis.explain",
        "analysis.study",
        "web",
        "web.study",
        "search",
    ):
        init = PACKAGE.joinpath(*name.split("."), "__init__.py")
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
        assert doc and "import" in doc, name


# --- the old paths --------------------------------------------------------------------------


def moved() -> dict[str, str]:
    from prefevo import analysis, web

    return {
        **{f"prefevo.analysis.{old}": new for old, new in analysis.MOVED.items()},
        **{f"prefevo.web.{old}": new for old, new in web.MOVED.items()},
    }


def test_every_moved_module_is_where_the_table_says_and_not_at_its_old_place():
    names = module_names()
    for old, new in moved().items():
        assert new in names and old not in names, (old, new)


@pytest.mark.parametrize("old", sorted(moved()))
def test_a_moved_module_imports_at_its_old_path_with_a_warning_naming_the_new(old, monkeypatch):
    new = moved()[old]
    if new.startswith("prefevo.web"):
        pytest.importorskip("fastapi")
    monkeypatch.delitem(sys.modules, old, raising=False)
    with pytest.warns(FutureWarning, match=f"{old} moved to {new}"):
        module = importlib.import_module(old)
    assert module is importlib.import_module(new)
    assert module.__name__ == module.__spec__.name == new  # it keeps its own spec
    monkeypatch.delitem(sys.modules, old)


@pytest.mark.parametrize(
    ("package", "module"),
    [
        ("prefevo.analysis.report", "prefevo.analysis.report.write"),
        ("prefevo.analysis.explain", "prefevo.analysis.explain.procedure"),
        ("prefevo.web.study", "prefevo.web.study.server"),
    ],
)
def test_a_package_in_a_modules_place_gives_the_names_it_had(package, module):
    if package.startswith("prefevo.web"):
        pytest.importorskip("fastapi")
    given = importlib.import_module(package)
    inside = importlib.import_module(module)
    assert given.__all__ and all(getattr(given, n) is getattr(inside, n) for n in given.__all__)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        given.nothing  # noqa: B018


def test_the_old_paths_a_notebook_has_still_import():
    pytest.importorskip("fastapi")
    code = (
        "from prefevo.analysis.report import write_report, render_report\n"
        "from prefevo.analysis.explain import explain_trial, load_user_model\n"
        "from prefevo.web.app import create_app\n"
        "from prefevo.web.study import StudyServer\n"
        "from prefevo.analysis.held_out import trial_outcomes\n"
        "from prefevo.analysis import stats\n"
        "print(write_report.__module__, explain_trial.__module__, StudyServer.__module__,"
        " trial_outcomes.__module__, stats.__name__)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [
        "prefevo.analysis.report.write",
        "prefevo.analysis.explain.procedure",
        "prefevo.web.study.server",
        "prefevo.analysis.report.held_out",
        "prefevo.analysis.report.stats",
    ]
    # the warnings name the new places, at the notebook's line
    assert (
        "<string>:5: FutureWarning: prefevo.analysis.held_out moved to "
        "prefevo.analysis.report.held_out" in done.stderr
    )


def test_a_light_module_of_a_package_that_took_a_modules_place_stays_light():
    code = (
        "import sys\n"
        "import prefevo.analysis.report.experiment_cells, prefevo.analysis.explain.expressions\n"
        "import prefevo.web.study.file\n"
        "heavy = ('prefevo.analysis.report.write', 'prefevo.analysis.explain.procedure',"
        " 'prefevo.web.study.server', 'fastapi', 'mujoco', 'sklearn')\n"
        "print([name for name in heavy if name in sys.modules])\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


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
