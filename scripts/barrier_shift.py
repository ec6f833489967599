"""Does a walk round the barrier find the barrier, or a place? The same controller from
the held-out starts with the barrier moved.

A detour timed from the start (dead reckoning) goes round the barrier where it was when
the walk was found; a walk that closes its loop on a sense of the barrier goes round it
where it is. For each controller (weights ``.npy``), its held-out outcome
(prefevo.run.robustness: mean dEnd over the 20 held-out starts at 0.5 degrees, the
starts that end within 1 m of the light) with every obstacle of the world's task moved
by each shift: sideways (``--lateral``, along x: towards the edge the walks go round
for a positive shift) and towards the light (``--forward``, along y). The light, the
start and the robot stay where they are. A world in which the barrier is placed anew
at each start asks a walk to hold across such shifts; this says, before any such world
is built, how far each walk found so far holds.

    python scripts/barrier_shift.py --world-file experiments/worlds/v2-half27.toml \
        docs/robustness/v2-half27-reference.npy --json shifts.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, labelled_weights
from prefevo.errors import ConfigError, UsageError
from prefevo.run.robustness import REACHED_WITHIN, ROBUST_SHARE, held_out_d_ends

LATERAL = (-1.0, -0.5, -0.25, -0.1, 0.0, 0.1, 0.25, 0.5, 1.0)
FORWARD = (-0.5, -0.25, 0.25, 0.5)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_world_options(parser)
    parser.add_argument("weights", nargs="+", type=Path, help="controllers, .npy")
    parser.add_argument(
        "--lateral", type=float, nargs="+", default=list(LATERAL), metavar="M",
        help="sideways shifts, metres along x (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--forward", type=float, nargs="*", default=list(FORWARD), metavar="M",
        help="shifts towards the light, metres along y (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument("--json", type=Path, help="write the outcomes here")
    args = parser.parse_args(argv)
    shifts = [(dx, 0.0) for dx in args.lateral] + [(0.0, dy) for dy in args.forward]
    try:
        world = chosen_world(args)
        robot, task = world.robot, world.task
        if not task.obstacles:
            raise UsageError(f"world {world.name!r} has no barrier to move")
        too_far = [s for s in args.lateral + args.forward if not abs(s) <= 5.0]
        if too_far:
            raise UsageError(f"shifts {too_far}: give shifts within +-5 m")
        controllers = labelled_weights(args.weights, robot.n_weights)
    except (UsageError, ConfigError) as error:
        print(f"barrier_shift.py: error: {error}", file=sys.stderr)
        return 2
    rows: list[dict[str, object]] = [
        {"weights": label, "world": world.name, "shifts": []} for label, _ in controllers
    ]
    genomes = np.stack([genome for _, genome in controllers])
    for dx, dy in shifts:
        d_ends = held_out_d_ends(genomes, task.placed(dx, dy), robot)
        for row, ends in zip(rows, d_ends, strict=True):
            reached = int((ends < REACHED_WITHIN).sum())
            row["shifts"].append(  # type: ignore[attr-defined]
                {
                    "lateral": dx,
                    "forward": dy,
                    "mean_d_end": float(ends.mean()),
                    "at_the_light": reached,
                    "robust": bool(reached >= ROBUST_SHARE * ends.size),
                }
            )
    for row in rows:
        print(f"{row['weights']} (world {row['world']}): at the light, of 20, barrier moved")
        for shift in row["shifts"]:  # type: ignore[attr-defined]
            where = (
                f"sideways {shift['lateral']:+.2f} m"
                if shift["forward"] == 0.0
                else f"forward {shift['forward']:+.2f} m"
            )
            print(f"  {where}: {shift['at_the_light']:2d}, mean dEnd {shift['mean_d_end']:.2f} m")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
