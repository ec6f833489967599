"""docs/measurements/peers.md is what its stores give: every row of its table, from the
committed compact stores through scripts/peers_table.py (the way what-it-takes.md's
rows are tied to theirs in tests/test_scripts.py)."""

from __future__ import annotations

import json
import os
import re
import shutil
import sqlite3
from pathlib import Path

import pytest

from test_scripts import RESULTS, run

PAGE = Path(__file__).resolve().parents[1] / "docs" / "measurements" / "peers.md"


def page_rows() -> list[list[str]]:
    """The table's rows: eleven cells, the last the arm in backticks."""
    table = [
        [cell.strip() for cell in line.strip().strip("|").split("|")]
        for line in PAGE.read_text().splitlines()
        if line.startswith("| ")
    ]
    return [cells for cells in table if len(cells) == 11 and cells[-1].startswith("`")]


def test_the_peers_table_is_what_the_stores_give(tmp_path):
    from prefevo.analysis.report.peers import committed_stores

    stores = committed_stores(RESULTS)
    copies = []
    for store in stores:  # the script keeps the held-out outcomes it computes: copies
        copies.append(tmp_path / f"{store.parent.name}-{store.name}")
        shutil.copy(store, copies[-1])
    done = run("peers_table.py", *copies, "--json")
    assert done.returncode == 0, done.stderr
    entries = {entry["arm"]: entry for entry in json.loads(done.stdout)}
    rows = page_rows()
    figure = tmp_path / "peers.png"  # the page's picture of the table, drawn beside it
    markdown = run("peers_table.py", *copies, "--figure", figure)
    assert markdown.returncode == 0, markdown.stderr
    assert figure.read_bytes().startswith(b"\x89PNG")
    printed = {
        re.search(r"`([^`]+)`", line).group(1): line
        for line in markdown.stdout.splitlines()
        if line.startswith("| ") and "`" in line
    }
    # the page shows every row the stores give, and no other
    assert [cells[-1].strip("`") for cells in rows] == list(printed)
    for cells in rows:
        arm = cells[-1].strip("`")
        assert arm in entries, f"{arm}: not in the stores"
        assert int(cells[2]) == entries[arm]["n"], arm
        assert "| " + " | ".join(cells) + " |" == printed[arm], arm
    # placed.md shows the placed world's group as this table prints it, every row in order
    from prefevo.analysis.report.peers import PLACED

    placed = (PAGE.parent / "placed.md").read_text().splitlines()
    group = [line for line in printed.values() if line.startswith(f"| {PLACED} |")]
    assert len(group) >= 2
    assert [line for line in placed if line.startswith(f"| {PLACED} |")] == group


def test_a_row_whose_older_trials_lack_the_coverage_says_whose_it_is():
    """A row whose store predates the coverage measure for some trials (FS on v2-half27):
    the median of the trials that kept it, and how many, never a union of some."""
    from prefevo.analysis.report.peers import _coverage

    trials = [{"coverage": None}, {"coverage": [1, 2]}, {"coverage": [2, 3, 4]}]
    entry = {"coverage_median": 2.5, "coverage_union": None, "trials": trials}
    assert _coverage(entry) == "2 (the 2 newer trials)"  # f"{2.5:.0f}": round half even
    assert _coverage({**entry, "coverage_union": 4}) == "2 (4)"
    assert _coverage({**entry, "coverage_median": None}) == "-"


def under_the_engine_of(store: Path) -> dict[str, str]:
    """The environment that runs a script under the numpy SIMD level the store's trials
    were made at (numpy can switch levels off, never on), so that a re-run of its robots
    is the store's bit for bit on a processor at that level or above."""
    from prefevo.engine import SIMD_OFF, current_engine, emulating

    with sqlite3.connect(store) as db:
        (engine_json,) = db.execute("SELECT engine_json FROM trials LIMIT 1").fetchone()
    recorded, here = json.loads(engine_json), current_engine()
    env = {**os.environ}
    if recorded["simd"] == here["simd"]:
        return env
    if not emulating(recorded, here):
        pytest.skip(f"{store.name} was made at numpy SIMD {recorded['simd']}: not this processor's")
    env["NPY_DISABLE_CPU_FEATURES"] = SIMD_OFF[recorded["simd"]]
    return env


def test_final_choice_runs_every_member_of_the_final_population(tmp_path):
    """scripts/final_choice.py on a committed compact store: the chosen robot is the
    table's (the same held-out mean dEnd, run under the store's engine), the perfect
    choice no farther than it."""
    store = RESULTS / "peers" / "v2-cma-mae.db"
    env = under_the_engine_of(store)
    arguments = [store, "--first", "1", "--json", "--validate", "3"]
    done = run("final_choice.py", *arguments, env=env)
    assert done.returncode == 0, done.stderr
    (entry,) = json.loads(done.stdout).values()
    table = run("peers_table.py", store, "--json")
    (row,) = [r for r in json.loads(table.stdout) if r["arm"] == "peers-v2-cma-mae/fs"]
    chosen = [t["chosen_held_out"] for t in entry["trials"]]
    assert len(chosen) == 1
    assert chosen == [t["held_out_mean_d_end"] for t in row["trials"][:1]]
    for trial in entry["trials"]:
        assert trial["best_held_out"] <= trial["chosen_held_out"]
        assert trial["best_held_out"] <= trial["validated_held_out"]  # the perfect choice
        assert trial["members"] == 30 and trial["validation_runs"] == 30 * 3
    assert run("final_choice.py", tmp_path / "nope.db").returncode == 2
    refused = run("final_choice.py", store, "--validate", "-1")
    assert refused.returncode == 2 and "--validate must be in" in refused.stderr


def test_the_crowds_held_out_table_is_what_its_stores_give():
    """docs/crowds.md's "What a crowd's trial reaches": each row's seeds, median and
    range, and the p, from the committed compact stores."""
    page = (PAGE.parent.parent / "crowds.md").read_text()
    stores = [
        RESULTS / "crowds" / "v2-crowd-fs-ppl-mlp.db",
        RESULTS / "crowds" / "v2-one-fs-ppl-mlp.db",
    ]
    done = run(
        "search_rows.py", *stores, "--against", "crowds-v2-one-fs-ppl-mlp/fs-ppl-mlp", "--json"
    )
    assert done.returncode == 0, done.stderr
    table = json.loads(done.stdout)
    for label, arm in (
        ("one surrogate (eq. 8)", "crowds-v2-one-fs-ppl-mlp/fs-ppl-mlp"),
        ("a crowd of five", "crowds-v2-fs-ppl-mlp/fs-ppl-mlp"),
    ):
        entry = table[arm]
        d_ends = [t["held_out_mean_d_end"] for t in entry["trials"]]
        row = f"| {label} | {entry['n']} | {entry['held_out_median']:.2f} m "
        row += f"({min(d_ends):.2f} - {max(d_ends):.2f}) | {entry['robust']} |"
        assert row in page, row
    p = table["crowds-v2-fs-ppl-mlp/fs-ppl-mlp"]["against"]["p"]
    assert f"p = {p:.2f}" in page


def test_the_plan_names_every_row_of_this_engine_and_its_seeds():
    """scripts/peers_plan.py: the table's rows made here, each with its experiment file,
    and the seeds the rule plans (v2-half27's rows go to 20 where their first ten differ
    from FS at p < 0.1: novelty with fitness at 0.0091 does, CMA-MAE at 0.85 does not)."""
    done = run("peers_plan.py")
    assert done.returncode == 0, done.stderr
    lines = {
        cells[0]: cells
        for line in done.stdout.splitlines()
        if line.startswith("| ") and not line.startswith("| row ")
        for cells in [[c.strip() for c in line.strip().strip("|").split("|")]]
    }
    assert "replication-v2" not in " ".join(lines)  # the grid's rows: another engine
    planned = {name: int(cells[2]) for name, cells in lines.items()}
    assert planned["v2-fs"] == 20 and planned["v2-novelty-4x"] == 10
    assert planned["search-v2-half27-cmaes-k4-fs"] == 20
    assert planned["v2-half27-k4-novelty-fitness"] == 20
    assert planned["v2-half27-k4-cma-mae"] == 10
    # the compact store's count is the table's seeds
    table = {re.search(r"`([^`]+)`", "|".join(c)).group(1): c for c in page_rows()}
    assert int(lines["v2-fs"][3]) == int(table["peers-v2-fs/fs"][2])


def test_the_plan_refuses_a_row_it_does_not_know():
    done = run("peers_plan.py", "--run", "v2-novelty-8x")
    assert done.returncode == 2
    assert "unknown row 'v2-novelty-8x'" in done.stderr and "Traceback" not in done.stderr
