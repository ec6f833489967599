"""``prefevo compact``: tighten compact results stores in place (:mod:`prefevo.store.compact`)."""

from __future__ import annotations

import argparse
from typing import Any


def cmd_compact(args: argparse.Namespace) -> int:
    """``prefevo compact STORE.db...``: each store tightened, one line each."""
    from prefevo.store.compact import tighten

    for path in args.stores:
        print(tighten(path).line(), flush=True)
    return 0


def register(commands: Any) -> None:
    compact = commands.add_parser(
        "compact",
        help="tighten compact stores (export --format store) in place: every row kept, "
        "the arrays deflated, the tables keyed on their primary key",
        description="Tighten compact results stores in place, as results/ is committed: "
        "every table, row and value kept (read back and compared before the store is "
        "replaced), the final populations' and held-out arrays deflated, generations and "
        "preferences WITHOUT ROWID tables on their primary key, 1 KiB "
        "pages. A full store is refused; a tightened one is left as it is.",
    )
    compact.add_argument("stores", nargs="+", metavar="STORE.db", help="compact stores")
    compact.set_defaults(handler=cmd_compact)
