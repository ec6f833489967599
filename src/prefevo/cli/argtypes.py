"""argparse types and flags shared by the commands: each type rejects a bad value with one
clear line."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from prefevo.errors import ConfigError
from prefevo.vocabulary import DEFAULT_WORLD, WORLD_NAMES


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


def add_world_options(
    parser: argparse.ArgumentParser,
    *,
    default: str | None = DEFAULT_WORLD,
    world_help: str | None = None,
) -> None:
    """``--world NAME`` (a registered world) or ``--world-file FILE.toml`` (a candidate),
    for every command that runs a robot in a world; :func:`chosen_world` and
    :func:`world_fields` read them. ``default``: ``--world``'s when neither is given
    (``None`` where the command takes the world from elsewhere then, a stored trial's;
    :func:`chosen_world` reads ``None`` as the default world)."""
    if default is not None and default not in WORLD_NAMES:
        raise ValueError(f"unknown world {default!r}")
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--world",
        choices=WORLD_NAMES,
        default=default,
        help=world_help or f"a registered world: its robot and task (default: {DEFAULT_WORLD})",
    )
    where.add_argument(
        "--world-file",
        metavar="FILE.toml",
        help="a candidate world: a TOML of a base world and the fields it changes",
    )


def chosen_world(args: argparse.Namespace, *, fixed_obstacles: bool = False) -> Any:
    """The :class:`prefevo.world.World` of :func:`add_world_options`' arguments (a bad
    world file raises ConfigError, one line per problem). ``fixed_obstacles``: for a
    measure that steps one fixed world (prefevo.robot.episodes), which a world that
    places its obstacles anew at each start (Task.placement_x_m) is not: refused."""
    from prefevo.config import trial_config
    from prefevo.world import load_world, world_named

    if args.world_file:
        world = load_world(args.world_file)
        # its search setting's values, checked as a trial's (one line per problem)
        trial_config({**world.trial, "world": world.base}, source=f"{args.world_file}: trial")
    else:
        world = world_named(args.world or DEFAULT_WORLD)
    if fixed_obstacles and world.task.places_obstacles:
        raise ConfigError(
            [
                f"world {world.name!r} places its obstacles anew at each start "
                "(placement_x_m), and this measure steps one fixed world"
            ]
        )
    return world


def world_fields(args: argparse.Namespace, *, carry: bool = False) -> dict[str, Any]:
    """The TrialConfig fields of :func:`add_world_options`' arguments.

    ``--world NAME``: ``world`` (the trial's robot, task and search setting are then
    that world's; ``carry`` gives robot and task too, to compare with a stored trial's).
    ``--world-file``: the candidate's base as ``world``, and its robot, task and search
    setting, which the trial then carries.
    Neither given, with no default: ``{}``. Robot and task are JSON-ready
    (``model_dump(mode="json")``), as a stored configuration holds them.
    """
    if not args.world_file and args.world is None:
        return {}
    world = chosen_world(args)
    fields: dict[str, Any] = {"world": world.base or world.name}
    if args.world_file or carry:
        fields["robot"] = world.robot.model_dump(mode="json")
        fields["task"] = world.task.model_dump(mode="json")
    if args.world_file:
        fields.update(world.trial)  # a candidate's search setting (a registered world's
        # comes with its name); the command's own options, applied after, override it
    return fields


def weights_file(path: str | Path, n_weights: int) -> Any:
    """The controllers of a ``.npy`` file of ``(n_weights,)`` or ``(k, n_weights)`` weights
    (what ``scripts/find_reference.py`` saves), as a ``(k, n_weights)`` float64 array; a
    file that is not one raises UsageError, one line naming it."""
    import numpy as np

    from prefevo.errors import UsageError

    try:
        weights = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise UsageError(f"{str(path)!r}: not a readable .npy file ({error})") from None
    if weights.ndim not in (1, 2) or weights.shape[-1] != n_weights:
        raise UsageError(
            f"{str(path)!r}: shape {weights.shape}; this world's robot has "
            f"{n_weights} weights, so ({n_weights},) or (k, {n_weights})"
        )
    if not np.issubdtype(weights.dtype, np.number) or not np.all(np.isfinite(weights)):
        raise UsageError(f"{str(path)!r}: the weights must be finite numbers")
    return np.atleast_2d(weights.astype(np.float64))


def labelled_weights(paths: Sequence[str | Path], n_weights: int) -> list[tuple[str, Any]]:
    """Every controller of the weights files (:func:`weights_file`), each labelled by its
    file's path, and by its row too where a file holds several (``PATH 2``)."""
    controllers = []
    for path in paths:
        rows = weights_file(path, n_weights)
        controllers += [
            (str(path) if len(rows) == 1 else f"{path} {i}", genome)
            for i, genome in enumerate(rows)
        ]
    return controllers
