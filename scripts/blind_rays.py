"""Does a walk use its rangefinders? The same controller seeing, and blinded.

For each controller (weights ``.npy`` of a robot with rangefinders,
RobotParameters.rangefinder_angles_deg), its held-out outcome from the 20 held-out
starts at 0.5 degrees (prefevo.run.robustness: mean dEnd, starts that end within 1 m of
the light) as it is, and with its rays blinded: every weight from a ray's input (and
from its products with the clock, where the robot has them) set to 0, so that the
network reads 0 on every ray whatever is in front of it. A walk round the barrier that
closes its loop on the rays loses starts blinded; a timed trajectory that ignores them
loses none. Also from 2-degree starts (the trials' fresh-start noise), where a sense
has more to correct.

    python scripts/blind_rays.py --world-file experiments/worlds/v2-half27-rays6-range4.toml \
        docs/robustness/v2-half27-rays6-range4-upper-bound-seed1.npy --json blind.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, labelled_weights
from prefevo.errors import ConfigError, UsageError
from prefevo.robot.controller import N_MOTORS
from prefevo.robot.parameters import RobotParameters
from prefevo.run.robustness import REACHED_WITHIN, ROBUST_SHARE, held_out_d_ends

DEGREES = (0.5, 2.0)
"""The held-out starts' spread, and the trials' fresh-start noise."""


def blinded(genome: np.ndarray, robot: RobotParameters) -> np.ndarray:
    """``genome`` with every weight from a ray's input (and its clock products) 0."""
    weights = genome.reshape(N_MOTORS, robot.n_inputs).copy()
    weights[:, robot.rangefinder_columns] = 0.0
    weights[:, robot.product_columns] = 0.0
    return weights.ravel()


def outcome(d_ends: np.ndarray) -> dict[str, float | int | bool]:
    reached = int((d_ends < REACHED_WITHIN).sum())
    return {
        "mean_d_end": float(d_ends.mean()),
        "at_the_light": reached,
        "robust": bool(reached >= ROBUST_SHARE * len(d_ends)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_world_options(parser)
    parser.add_argument("weights", nargs="+", type=Path, help="controllers, .npy")
    parser.add_argument("--json", type=Path, help="write the outcomes here")
    args = parser.parse_args(argv)
    try:
        world = chosen_world(args)
        robot, task = world.robot, world.task
        if not robot.n_rangefinders:
            raise UsageError(f"world {world.name!r}'s robot has no rangefinders to blind")
        rows = []
        controllers = labelled_weights(args.weights, robot.n_weights)
        for label, genome in controllers:
            row: dict[str, object] = {"weights": label}
            for degrees in DEGREES:
                pair = np.stack([genome, blinded(genome, robot)])
                d_ends = held_out_d_ends(pair, task, robot, degrees=degrees)
                row[f"seeing_{degrees:g}deg"] = outcome(d_ends[0])
                row[f"blinded_{degrees:g}deg"] = outcome(d_ends[1])
            rows.append(row)
    except (UsageError, ConfigError) as error:
        print(f"blind_rays.py: error: {error}", file=sys.stderr)
        return 2
    for row in rows:
        print(row["weights"])
        for degrees in DEGREES:
            for how in ("seeing", "blinded"):
                o = row[f"{how}_{degrees:g}deg"]
                assert isinstance(o, dict)
                print(
                    f"  {how:8s} {degrees:g} deg: at the light from {o['at_the_light']} of 20, "
                    f"mean dEnd {o['mean_d_end']:.2f} m"
                )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
