"""docs/measurements/peers.md is what its stores give: every row of its table, from the
committed compact stores through scripts/peers_table.py (the way what-it-takes.md's
rows are tied to theirs in tests/test_scripts.py)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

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
    stores = [RESULTS / "replication.db", *sorted((RESULTS / "peers").glob("*.db"))]
    stores.append(RESULTS / "search-k4" / "fs.db")
    copies = []
    for store in stores:  # the script keeps the held-out outcomes it computes: copies
        copies.append(tmp_path / f"{store.parent.name}-{store.name}")
        shutil.copy(store, copies[-1])
    done = run("peers_table.py", *copies, "--json")
    assert done.returncode == 0, done.stderr
    entries = {entry["arm"]: entry for entry in json.loads(done.stdout)}
    rows = page_rows()
    markdown = run("peers_table.py", *copies)
    assert markdown.returncode == 0, markdown.stderr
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
