"""The ``simulate`` and ``bench`` commands: one controller on a task, and the
engine's throughput (registered by :mod:`prefevo.cli`).

The engine (MuJoCo, through :mod:`prefevo.robot.evaluate`) is imported inside the
handlers, so that ``prefevo --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, non_negative_int, positive_int
from prefevo.errors import UsageError
from prefevo.vocabulary import DEFAULT_WORLD


def _world(args: argparse.Namespace) -> tuple[Any, Any]:
    """The robot and task: the world's (``--world`` or ``--world-file``), with ``--task
    FILE`` in place of its task."""
    from prefevo.task import load_task

    world = chosen_world(args)
    return world.robot, load_task(args.task) if args.task else world.task


def _load_weights(path: str, n_weights: int) -> np.ndarray:
    """One genome of ``n_weights`` from a ``.npy`` array (never unpickled) or a text/CSV
    file of numbers."""
    from prefevo.robot.controller import validate_genomes

    source = Path(path)
    if source.is_dir():
        raise UsageError(f"weights file {path!r} is a folder")
    try:
        with source.open("rb") as handle:
            is_npy = handle.read(6) == b"\x93NUMPY"
    except FileNotFoundError:
        raise UsageError(f"weights file {path!r} does not exist") from None
    except OSError as error:
        raise UsageError(f"weights file {path!r} cannot be read: {error.strerror}") from None
    expected = f"expected {n_weights} numbers (a .npy array, or text with commas or spaces)"
    try:
        if is_npy:
            try:
                weights = np.load(source, allow_pickle=False)
            except ValueError:  # an object array: loading it would run a pickle
                raise UsageError(
                    f"weights file {path!r} is a .npy array of Python objects, which "
                    f"prefevo never unpickles; {expected}"
                ) from None
        else:
            text = source.read_text()
            weights = np.array([float(v) for v in text.replace(",", " ").split()])
    except UnicodeDecodeError:
        raise UsageError(
            f"weights file {path!r} is neither a .npy array nor text; {expected}"
        ) from None
    except ValueError as error:
        raise UsageError(f"weights file {path!r}: {error}; {expected}") from None
    if weights.dtype.kind not in "fiu" or weights.size != n_weights:
        raise UsageError(
            f"weights file {path!r} holds an array of shape {weights.shape} and type "
            f"{weights.dtype}; {expected}"
        )
    try:
        genomes = validate_genomes(weights.astype(np.float64).reshape(1, n_weights), n_weights)
    except ValueError as error:
        raise UsageError(f"weights file {path!r}: {error}") from None
    return genomes[0]


def cmd_simulate(args: argparse.Namespace) -> int:
    from prefevo.robot.controller import random_genomes
    from prefevo.robot.evaluate import evaluate
    from prefevo.robot.reference import reference_genome

    robot, task = _world(args)
    if args.reference:
        genome = reference_genome()
        if robot.n_weights != genome.size:
            raise UsageError(
                f"the shipped reference has {genome.size} weights, the paper's network; "
                f"this world's robot has {robot.n_weights} (a clock): give --weights"
            )
    elif args.weights is not None:
        genome = _load_weights(args.weights, robot.n_weights)
    else:
        genome = random_genomes(np.random.default_rng(args.random), 1, robot.n_weights)[0]
    behavior = evaluate(genome[None, :], task, robot)
    result = {
        "fitness": float(behavior.fitness[0]),
        "d_edge": float(behavior.d_edge[0]),
        "d_end": float(behavior.d_end[0]),
        "max_y": float(behavior.max_y[0]),
        "x_half": float(behavior.position_half[0, 0]),
        "y_half": float(behavior.position_half[0, 1]),
        "x_end": float(behavior.position_end[0, 0]),
        "y_end": float(behavior.position_end[0, 1]),
        "steps": task.steps,
    }
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        print(f"fitness (eq. 1)         {result['fitness']:.4f}")
        print(f"position at T/2         ({result['x_half']:.2f}, {result['y_half']:.2f})")
        print(f"position at T           ({result['x_end']:.2f}, {result['y_end']:.2f})")
        print(f"dEdge (eq. 6)           {result['d_edge']:.3f}")
        print(f"dEnd (eq. 7)            {result['d_end']:.3f}")
        print(f"highest y reached       {result['max_y']:.2f}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from prefevo.robot.bench import run_benchmark

    if args.population < 1 or args.steps < 2 or args.steps % 2:
        raise UsageError("--population must be >= 1 and --steps an even number >= 2")
    from prefevo.world import world_named

    v2 = world_named("v2")
    result = run_benchmark(
        population=args.population,
        steps=args.steps,
        repeats=args.repeats,
        sensing_world=(v2.task, v2.robot),
    )
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        for key, value in result.items():
            print(f"{key:32s} {value:,.2f}" if isinstance(value, float) else f"{key:32s} {value}")
    return 0


def register(commands: Any) -> None:
    simulate = commands.add_parser("simulate", help="evaluate one controller on a task")
    add_world_options(
        simulate,
        world_help=f"a registered world: its robot and task (default: {DEFAULT_WORLD}, "
        "the paper's)",
    )
    simulate.add_argument("--task", help="task TOML file, in place of the world's task")
    which = simulate.add_mutually_exclusive_group(required=True)
    which.add_argument("--reference", action="store_true", help="the shipped reference")
    which.add_argument("--weights", metavar="FILE.npy", help="40 weights in a .npy file")
    which.add_argument(
        "--random", type=non_negative_int, metavar="SEED", help="a random controller"
    )
    simulate.add_argument("--json", action="store_true", help="print one JSON object")
    simulate.set_defaults(handler=cmd_simulate)

    bench = commands.add_parser("bench", help="measure simulation throughput")
    bench.add_argument("--population", type=positive_int, default=30)
    bench.add_argument("--steps", type=positive_int, default=1000)
    bench.add_argument("--repeats", type=positive_int, default=5)
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.set_defaults(handler=cmd_bench)
