"""argparse types and flags shared by the commands: each type rejects a bad value with one
clear line."""

from __future__ import annotations

import argparse
import math
from typing import Any


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def positive_int(text: str) -> int:
    value = _whole(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    value = _whole(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def add_engine_change_flag(parser: argparse.ArgumentParser) -> None:
    """``--allow-engine-change``, for the commands that resume stored work."""
    parser.add_argument(
        "--allow-engine-change",
        action="store_true",
        help="resume work stored under another MuJoCo, numpy, numba, scikit-learn or "
        "Python (refused without it: the bits would differ); the change is recorded",
    )


def add_world_options(parser: argparse.ArgumentParser) -> None:
    """``--world NAME`` (a registered world) or ``--world-file FILE.toml`` (a candidate),
    for the commands that measure a world; :func:`chosen_world` reads them."""
    from prefevo.vocabulary import DEFAULT_WORLD, WORLD_NAMES

    where = parser.add_mutually_exclusive_group()
    where.add_argument("--world", choices=WORLD_NAMES, default=DEFAULT_WORLD)
    where.add_argument("--world-file", metavar="FILE.toml", help="a candidate world")


def chosen_world(args: argparse.Namespace) -> Any:
    """The :class:`prefevo.world.World` of :func:`add_world_options`' arguments (a bad
    world file raises ConfigError, one line per problem)."""
    from prefevo.world import load_world, world_named

    return load_world(args.world_file) if args.world_file else world_named(args.world)
