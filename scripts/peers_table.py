"""The table of docs/measurements/peers.md: the field's answers to deception against
fitness alone, each row an arm of a results store, judged where selection never looked.

Each row is one arm (``experiment/arm``, as scripts/search_rows.py names them) of the
stores given, in the order of ``prefevo.analysis.report.peers.ROWS``; arms the stores
lack are left out, so a table of the rows run so far prints as well as the whole one.
What each column holds, and the picture: :mod:`prefevo.analysis.report.peers`, which
``prefevo demo`` shows the same table and picture with. Held-out outcomes a store lacks
are computed and kept in it.

    python scripts/peers_table.py results/replication.db results/peers/*.db
    python scripts/peers_table.py results/replication.db results/peers/*.db --json
    python scripts/peers_table.py STORES... --figure docs/measurements/peers.png

``--figure`` also draws the table: a panel a group, each row's trials as dots at their
held-out mean dEnd (a robust trial filled), its median as a bar, the group's FS median
as a dashed line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from prefevo.analysis.report.peers import (
    COLUMNS,
    HEADER,
    draw,
    load_arms,
    markdown_line,
    table_rows,
)
from prefevo.store import StoreError


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", type=Path, nargs="+", metavar="STORE", help="results stores")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--figure", type=Path, metavar="PNG", help="also draw the table here")
    args = parser.parse_args()
    arms: dict[str, list[dict[str, Any]]] = {}
    for path in args.stores:
        if not path.is_file():
            sys.stderr.write(f"peers_table: error: {path}: no such results store\n")
            return 2
        try:  # held-out outcomes computed are kept, as search_rows does
            arms.update(load_arms([path], keep=True))
        except StoreError as error:
            sys.stderr.write(f"peers_table: error: {path}: {error}\n")
            return 2
    rows = table_rows(arms)
    if args.figure is not None:
        draw(rows, args.figure)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(HEADER)
    print("|" + "---|" * len(COLUMNS))
    for entry in rows:
        print(markdown_line(entry, rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
