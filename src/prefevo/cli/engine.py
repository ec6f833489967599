"""``prefevo engine``: the versions that decide a trial's bits here (:mod:`prefevo.engine`)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from prefevo.engine import current_engine, engine_line


def cmd_engine(args: argparse.Namespace) -> int:
    """``prefevo engine``: the engine this environment runs."""
    engine = current_engine()
    if args.json:
        print(json.dumps(engine, indent=2, sort_keys=True))
    else:
        print(engine_line(engine))
        print(f"prefevo {engine['prefevo']}")
    return 0


def register(commands: Any) -> None:
    engine = commands.add_parser(
        "engine",
        help="the versions that decide a trial's bits here (MuJoCo, numpy, numba, ...)",
    )
    engine.add_argument("--json", action="store_true", help="one JSON object")
    engine.set_defaults(handler=cmd_engine)
