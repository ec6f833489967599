"""``prefevo robustness``: does a controller's behaviour belong to it?

The instrument of :mod:`prefevo.run.robustness` on the shipped controllers, a sample of
random ones, or a results store's final best robots, in a world; a table, or
``--json``. With ``--other-python`` it also runs the shipped reference in another
environment (another MuJoCo: ``make test-latest``'s ``.venv-latest/bin/python``) and
reports the difference of its dEnd.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from typing import Any

from prefevo.cli.argtypes import (
    add_world_options,
    chosen_world,
    non_negative_int,
    positive_float,
    positive_int,
    weights_file,
)
from prefevo.errors import UsageError

HELP = (
    "Perturb each controller's weights (relative 1e-9, 1e-6, 1e-3) and its start (hips "
    "turned by up to 0.1, 0.5, 2 degrees; in a world that places its obstacles anew, "
    "their placements too, and beside them the placements alone) and report how far its "
    "end moves, how often it "
    "still ends at the light (dEnd < 1 m) and at the edge at T/2, when two runs 1e-9 "
    "apart part by 1 cm, and whether it reaches the light robustly (from 80% of 20 "
    "starts at 0.5 degrees). Default controllers: the shipped ones and 8 random ones."
)


def _controllers(args: argparse.Namespace, world: Any) -> list[tuple[str, Any, Any, Any]]:
    """(label, genome, task, robot) of every controller asked for, in ``world`` (a
    store's robots each in its trial's own)."""
    import numpy as np

    from prefevo.robot.controller import N_WEIGHTS

    chosen: list[tuple[str, Any, Any, Any]] = []
    nothing_chosen = (
        not args.reference and args.random is None and args.results is None and not args.weights
    )
    shipped = args.reference or nothing_chosen
    if shipped and world.robot.n_weights != N_WEIGHTS:
        if args.reference:
            raise UsageError(
                f"the shipped controllers are the paper's network of {N_WEIGHTS} weights; "
                f"world {world.name}'s robot has {world.robot.n_weights}"
            )
        shipped = False
    if shipped:
        from importlib import resources

        from prefevo.robot.reference import reference_genome

        chosen.append(("reference", reference_genome(), world.task, world.robot))
        with resources.files("prefevo.data").joinpath("barrier_controller.npy").open("rb") as f:
            chosen.append(("barrier", np.load(f), world.task, world.robot))
    count = args.random if args.random is not None else (8 if nothing_chosen else 0)
    if count:
        from prefevo.robot.controller import random_genomes
        from prefevo.run.robustness import ROBUSTNESS_SEED

        rng = np.random.default_rng(ROBUSTNESS_SEED)
        for i, genome in enumerate(random_genomes(rng, count, world.robot.n_weights)):
            chosen.append((f"random {i}", genome, world.task, world.robot))
    for path in args.weights or ():
        chosen += [
            (label, genome, world.task, world.robot)
            for label, genome in _weights_file(path, world.robot.n_weights)
        ]
    if args.results is not None:
        chosen += _stored_best(args.results, args.experiment, args.reached_below)
    return chosen


def _weights_file(path: str, n_weights: int) -> list[tuple[str, Any]]:
    """The controllers of a weights file (:func:`prefevo.cli.argtypes.weights_file`),
    labelled by the file's name."""
    from pathlib import Path

    try:
        rows = weights_file(path, n_weights)
    except UsageError as error:
        raise UsageError(f"--weights {error}") from None
    name = Path(path).stem
    if len(rows) == 1:
        return [(name, rows[0])]
    return [(f"{name} {i}", row) for i, row in enumerate(rows)]


def _stored_best(
    path: str, experiment: str | None, reached_below: float | None = None
) -> list[tuple[str, Any, Any, Any]]:
    """The final robot (prefevo.run.final_choice) of every finished trial, in its own world;
    with ``reached_below``, of the trials whose stored best dEnd is below it only."""
    from prefevo.analysis.report.experiment_data import resolve_experiment
    from prefevo.config import stored_trial_config
    from prefevo.run.final_choice import final_robot_index
    from prefevo.store import Store, StoreError

    try:
        store = Store(path, readonly=True)
    except StoreError as error:
        raise UsageError(str(error)) from None
    with store:
        try:
            names = [resolve_experiment(store, experiment)] if experiment else store.experiments()
        except StoreError as error:
            raise UsageError(str(error)) from None
        found = []
        for name in names:
            for row in store.trials(name):
                if row.status != "done":
                    continue
                if reached_below is not None and not (row.best_d_end or 0) < reached_below:
                    continue
                config = stored_trial_config(row.config_json)
                result = store.result(row.id)
                best = result["final_genomes"][
                    final_robot_index(result["summary"], result["final_d_end"])
                ]
                oracle = " oracle" if row.user_model == "oracle" else ""
                label = f"trial {row.id} {row.variant}{oracle}"
                found.append((label, best, config.task, config.robot))
    if not found:
        raise UsageError(f"{path!r} has no finished trial to measure")
    return found


def _other_engine(python: str, world: str) -> dict[str, Any]:
    """The shipped reference's dEnd under another environment's prefevo."""

    def ask(*argv: str) -> Any:
        try:
            done = subprocess.run(
                [python, "-m", "prefevo.cli", *argv],
                capture_output=True,
                text=True,
                timeout=600,
            )
        except OSError as error:
            raise UsageError(f"--other-python {python!r} cannot run: {error}") from None
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise UsageError(f"--other-python {python!r} failed: {last}")
        return json.loads(done.stdout)

    engine = ask("engine", "--json")
    simulated = ask("simulate", "--reference", "--world", world, "--json")
    return {"engine": engine, "reference_d_end": simulated["d_end"]}


def cmd_robustness(args: argparse.Namespace) -> int:
    from prefevo.engine import current_engine, engine_line
    from prefevo.run.robustness import measure, summary

    if args.results is None and (args.experiment is not None or args.reached_below is not None):
        raise UsageError("--experiment and --reached-below need --results RESULTS.db")
    world = chosen_world(args)
    chosen = _controllers(args, world)
    groups: dict[tuple[str, str], list[int]] = {}
    for i, (_, _, task, robot) in enumerate(chosen):
        key = (task.model_dump_json(), robot.model_dump_json())
        groups.setdefault(key, []).append(i)
    results: list[Any] = [None] * len(chosen)
    for indices in groups.values():
        import numpy as np

        _, _, task, robot = chosen[indices[0]]
        measured = measure(
            np.stack([chosen[i][1] for i in indices]),
            [chosen[i][0] for i in indices],
            task,
            robot,
            draws=args.draws,
            starts=args.starts,
            threads=args.threads,
        )
        for i, result in zip(indices, measured, strict=True):
            results[i] = result
    out: dict[str, Any] = {
        "world": world.name,
        "engine": current_engine(),
        "controllers": [r.as_dict() for r in results],
        "summary": summary(results),
    }
    if args.other_python:
        if args.world_file:
            raise UsageError("--other-python runs a registered --world, not a --world-file")
        other = _other_engine(args.other_python, args.world)
        from prefevo.robot.evaluate import evaluate
        from prefevo.robot.reference import reference_genome

        here = float(evaluate(reference_genome(), world.task, world.robot).d_end[0])
        out["other_engine"] = {
            **other,
            "here_reference_d_end": here,
            "difference": abs(here - other["reference_d_end"]),
        }
    if args.json:
        print(json.dumps(out, indent=1, sort_keys=True))
        return 0
    print(f"world {world.name}; {engine_line(current_engine())}")
    print(format_table(results))
    s = out["summary"]
    print(
        f"{s['reached_robustly']} of {s['controllers']} reach the light robustly; "
        f"{s['diverged']} of {s['controllers']} part by 1 cm from a 1e-9 change"
    )
    if "other_engine" in out:
        o = out["other_engine"]
        print(
            f"the reference's dEnd: {o['here_reference_d_end']:.3f} m here, "
            f"{o['reference_d_end']:.3f} m under {engine_line(o['engine'])} "
            f"(difference {o['difference']:.3f} m)"
        )
    return 0


def format_table(results: list[Any]) -> str:
    """Two tables: how far the end moves, and what the perturbed runs reach."""
    from prefevo.run.robustness import PLACEMENT_ALONE, ROBUST_DEGREES, WEIGHT_SCALES

    def spread(metres: float, moved: float) -> str:
        share = f" ({metres / moved:.2f})" if moved > 0 else ""
        return f"{metres:.4f}{share}"

    # the starts measured, as the results keep them ("0": a placing world's placements alone)
    degrees = list(results[0].start_spread) if results else []
    placed = f"{PLACEMENT_ALONE:g}" in degrees

    def start(d: str) -> str:
        return "placed, hips exact" if d == f"{PLACEMENT_ALONE:g}" else f"start {d} deg"

    head = ["controller", "dEnd", "moved"]
    head += [f"w {s:g}" for s in WEIGHT_SCALES] + [start(d) for d in degrees]
    rows = []
    for r in results:
        cells = [r.label, f"{r.d_end:.2f}", f"{r.displacement:.2f}"]
        cells += [spread(r.weight_spread[f"{s:g}"], r.displacement) for s in WEIGHT_SCALES]
        cells += [spread(r.start_spread[d], r.displacement) for d in degrees]
        rows.append(cells)
    first = _lines(head, rows)
    head = ["controller"] + [f"light {d}" for d in degrees]
    head += [f"edge {d}" for d in degrees]
    head += ["parts at step", "contact/s", "clearance", "robust"]
    rows = []
    for r in results:
        cells = [r.label] + [f"{r.light_share[d]:.2f}" for d in degrees]
        cells += [f"{r.edge_share[d]:.2f}" for d in degrees]
        cells += ["never" if r.divergence_step is None else str(r.divergence_step)]
        clearance = "-" if r.barrier_clearance is None else f"{r.barrier_clearance:.2f}"
        cells += [f"{r.contact_switches_per_s:.1f}", clearance, "yes" if r.robust else "no"]
        rows.append(cells)
    note = "end-position spread, metres (share of the walk's displacement), median over draws"
    shares = (
        "share of perturbed starts ending at the light (dEnd < 1 m) and at the edge at T/2; "
        "contact/s: a foot's touch switches per second (median over the feet); clearance: "
        f"the torso centre's closest approach to the barrier, metres, median over the "
        f"{ROBUST_DEGREES:g} deg starts (at 0.35 v1's and v2's torso touches it)"
    )
    if placed:
        note += (
            "; each start moves the obstacles too (this world places them anew): "
            "'placed, hips exact' and 'light 0' are the same starts' placements alone"
        )
    return f"{note}\n{first}\n\n{shares}\n{_lines(head, rows)}"


def _lines(head: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(str(x)) for x in column) for column in zip(head, *rows, strict=True)]

    def line(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

    return "\n".join([line(head), line(["-" * w for w in widths])] + [line(r) for r in rows])


def register(commands: Any) -> None:
    robustness = commands.add_parser(
        "robustness",
        help="does a controller's behaviour survive a start 0.5 degrees off? (the instrument)",
        description=HELP,
    )
    add_world_options(robustness)
    robustness.add_argument(
        "--reference", action="store_true", help="the shipped controllers (reference, barrier)"
    )
    robustness.add_argument(
        "--random", type=non_negative_int, metavar="N", help="N random controllers"
    )
    robustness.add_argument(
        "--weights",
        action="append",
        metavar="FILE.npy",
        help="controllers saved as weights, (n_weights,) or (k, n_weights); repeatable",
    )
    robustness.add_argument(
        "--results", metavar="RESULTS.db", help="the final best robot of each finished trial"
    )
    robustness.add_argument("--experiment", metavar="NAME", help="with --results: one experiment")
    robustness.add_argument(
        "--reached-below",
        type=positive_float,
        metavar="METRES",
        help="with --results: only the trials whose stored best dEnd is below this",
    )
    robustness.add_argument(
        "--draws", type=positive_int, default=8, help="weight perturbations per scale (8)"
    )
    robustness.add_argument(
        "--starts", type=positive_int, default=20, help="perturbed starts per angle (20)"
    )
    robustness.add_argument("--threads", type=positive_int, help="simulation threads")
    robustness.add_argument(
        "--other-python",
        metavar="PYTHON",
        help="also run the reference under this Python's prefevo (another MuJoCo)",
    )
    robustness.add_argument("--json", action="store_true", help="one JSON object")
    robustness.set_defaults(handler=cmd_robustness)
