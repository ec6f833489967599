"""Does selection for speed bring the chaos back? The fastest gait of a world, measured.

Random controllers of a world can be calm while the gaits a search selects are not:
evolution rewards walking far, and in this robot the fast gaits may be the ones whose
feet switch contact at the control rate. This script runs CMA-ES (the ``cma``
package) on one objective only, the distance from the start to the end of the walk,
in the world's arena without its barrier, and then runs the robustness instrument
(:func:`prefevo.run.robustness.measure`) on the fastest controller it met: how far its end
moves under 1e-9 - 1e-3 weight and 0.1 - 2 degree start perturbations (as shares of
its walk), when two runs 1e-9 apart part by 1 cm, and its feet's contact rate.

``--no-touch`` holds the weights of the four touch inputs at zero, so that the
controller has no contact feedback (an open-loop gait, with a clock where the world
has one): is the sensitivity in the controller's touch loop, or in the body and the
floor? ``--open-loop`` (a world with a clock) holds every sensor's weights at zero:
the clock alone drives the legs, a periodic target trajectory with no feedback at all,
so that what the instrument then measures belongs to the body and the floor.

    python scripts/fastest_gait.py --world v2 --json docs/robustness/fastest-v2.json
    python scripts/fastest_gait.py --world-file experiments/worlds/v2-clock1.toml --no-touch
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, positive_int
from prefevo.robot.controller import N_MOTORS
from prefevo.robot.evaluate import evaluate
from prefevo.robot.parameters import PAPER_INPUTS
from prefevo.run.robustness import measure

TOUCH_INPUTS = 4


def fastest(world, generations: int, popsize: int, seed: int, no_touch: bool, open_loop: bool):
    """The fastest controller CMA-ES meets on displacement alone, and its distance."""
    import cma

    task = world.task.model_copy(update={"obstacles": ()})
    mask = np.ones((N_MOTORS, world.robot.n_inputs))
    if no_touch:
        mask[:, :TOUCH_INPUTS] = 0.0
    if open_loop:  # only the clock's two inputs, after the paper's ten, keep weights
        mask[:, :PAPER_INPUTS] = 0.0
    mask = mask.ravel()
    strategy = cma.CMAEvolutionStrategy(
        np.zeros(world.robot.n_weights), 1.0, {"popsize": popsize, "seed": seed, "verbose": -9}
    )
    best, best_genome = -1.0, np.zeros(world.robot.n_weights)
    start = np.asarray(task.start, dtype=np.float64)
    for _ in range(generations):
        candidates = np.array(strategy.ask()) * mask
        behaviors = evaluate(candidates, task, world.robot, threads=1)
        moved = np.linalg.norm(behaviors.position_end - start, axis=1)
        strategy.tell(list(candidates), list(-moved))
        i = int(np.argmax(moved))
        if moved[i] > best:
            best, best_genome = float(moved[i]), candidates[i].copy()
    return task, best, best_genome


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_world_options(parser)
    parser.add_argument("--generations", type=positive_int, default=60)
    parser.add_argument("--popsize", type=positive_int, default=16)
    parser.add_argument("--seed", type=positive_int, default=1)
    parser.add_argument("--draws", type=positive_int, default=4)
    parser.add_argument("--starts", type=positive_int, default=10)
    parser.add_argument("--no-touch", action="store_true", help="no contact feedback")
    parser.add_argument(
        "--open-loop", action="store_true", help="no sensor feedback: the clock alone (needs one)"
    )
    parser.add_argument("--json", metavar="FILE", help="also write every number here")
    args = parser.parse_args()
    try:
        import cma  # noqa: F401
    except ImportError:
        print("this script needs the 'cma' package: pip install 'prefevo[search]'", file=sys.stderr)
        return 2
    world = chosen_world(args)
    if args.open_loop and not world.robot.has_clock:
        print(f"--open-loop needs a world with a clock; {world.name} has none", file=sys.stderr)
        return 2
    task, distance, genome = fastest(
        world, args.generations, args.popsize, args.seed, args.no_touch, args.open_loop
    )
    (found,) = measure(
        genome[None], ["fastest"], task, world.robot, draws=args.draws, starts=args.starts
    )

    def share(metres: float) -> str:
        return f"{metres / found.displacement:.3f}" if found.displacement > 0 else "n/a"

    touch = " open-loop" if args.open_loop else " without touch" if args.no_touch else ""
    print(
        f"{world.name}{touch}: the fastest of {args.generations} generations walks "
        f"{distance:.2f} m in {task.steps} steps; its end moves (share of the walk) "
        + ", ".join(f"w {k} {share(v)}" for k, v in found.weight_spread.items())
        + ", "
        + ", ".join(f"start {k} deg {share(v)}" for k, v in found.start_spread.items())
        + f"; parts by 1 cm at step {found.divergence_step or 'never'}; "
        f"contact {found.contact_switches_per_s:.1f}/s"
    )
    if args.json:
        out = {
            "world": world.name,
            "no_touch": args.no_touch,
            "open_loop": args.open_loop,
            "generations": args.generations,
            "popsize": args.popsize,
            "seed": args.seed,
            "distance": distance,
            "genome": [float(w) for w in genome],
            "robustness": found.as_dict(),
        }
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=1, sort_keys=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
