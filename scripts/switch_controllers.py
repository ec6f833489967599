"""What-if: one controller walks the first S steps, another the rest. Is the second half phototaxis?

The robust count's 20 starts at 0.5 degrees (prefevo.run.robustness) are walked by the
FIRST controller's weights for ``--switch`` control steps, then by the SECOND's until
``--steps``, in the world's robot and arena. It prints where the robots are at the
switch (how many are past the barrier's line, y above the edge point's) and, every
``--report-every`` steps after it, from how many starts the robot is within 1 m of
the light and the median distance. With the same file twice it is the plain walk
(the tests hold it to evaluate's ends). docs/measurements/upper-bound.md hands the v2
upper bound's walk to the phototaxis controller found without the barrier:

    python scripts/switch_controllers.py docs/robustness/v2-upper-bound-2deg-g2000.npy \\
        docs/robustness/v2-open-phototaxis-s1-g200.npy --switch 800 --steps 1800
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, positive_int
from prefevo.errors import ConfigError
from prefevo.robot.controller import N_MOTORS, motor_outputs, validate_genomes
from prefevo.robot.episodes import Episodes
from prefevo.robot.parameters import RobotParameters
from prefevo.run.robustness import REACHED_WITHIN, ROBUST_DEGREES, ROBUST_STARTS, start_angles
from prefevo.task import Task


def switched_walk(
    first: np.ndarray,
    second: np.ndarray,
    switch: int,
    task: Task,
    robot: RobotParameters,
    hips: np.ndarray,
    marks: set[int],
) -> dict[int, np.ndarray]:
    """Step -> the torso's ``(n, 2)`` position after that many control steps, for each
    step in ``marks``, of ``len(hips)`` robots walked by ``first`` for ``switch`` steps
    and by ``second`` after (weights ``(n_weights,)``)."""
    n = len(hips)

    def tiled(genome: np.ndarray) -> np.ndarray:
        return np.repeat(genome.reshape(1, N_MOTORS, robot.n_inputs), n, axis=0)

    # motor_outputs sums as the engine does, so that the same weights twice walk
    # evaluate's walk bit for bit (another order of the sum is another chaotic walk)
    weights = {True: tiled(first), False: tiled(second)}
    episodes = Episodes(task, robot, n=n)
    episodes.reset(hips)
    positions: dict[int, np.ndarray] = {}
    step = 0
    while not episodes.done:
        inputs = episodes.inputs
        episodes.step(motor_outputs(weights[step < switch], inputs))
        step += 1
        if step in marks:
            positions[step] = episodes.torso_xy().copy()
    return positions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("first", help="weights (.npy) for the first --switch steps")
    parser.add_argument("second", help="weights (.npy) for the steps after")
    parser.add_argument("--switch", type=positive_int, required=True)
    parser.add_argument("--steps", type=positive_int, required=True, help="T of the walk")
    parser.add_argument("--report-every", type=positive_int, default=250)
    add_world_options(parser)
    args = parser.parse_args()
    problems = []
    try:
        world = chosen_world(args, fixed_obstacles=True)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    if args.switch >= args.steps:
        problems.append(f"--switch {args.switch} must be below --steps {args.steps}")
    genomes = []
    for path in (args.first, args.second):
        try:
            genomes.append(validate_genomes(np.load(path), world.robot.n_weights)[0])
        except (OSError, ValueError) as error:
            problems.append(f"{path}: {error}")
    if problems:
        for problem in problems:
            print(f"error: {problem}", file=sys.stderr)
        raise SystemExit(2)
    task = world.task.model_copy(update={"steps": args.steps})
    marks = {
        args.switch,
        *range(args.switch + args.report_every, args.steps + 1, args.report_every),
    }
    marks.add(args.steps)
    hips = start_angles(ROBUST_STARTS, ROBUST_DEGREES)
    positions = switched_walk(*genomes, args.switch, task, world.robot, hips, marks)
    light = np.asarray(task.target)
    at_switch = positions[args.switch]
    past = int((at_switch[:, 1] > task.edge_point[1]).sum())
    edge = np.median(np.linalg.norm(at_switch - np.asarray(task.edge_point), axis=1))
    print(
        f"world {world.name}; {ROBUST_STARTS} starts at {ROBUST_DEGREES:g} deg; at the switch "
        f"(step {args.switch}) {past} past the barrier's line, median {edge:.2f} m from the edge"
    )
    for step in sorted(marks - {args.switch}):
        distance = np.linalg.norm(positions[step] - light, axis=1)
        print(
            f"step {step}: within {REACHED_WITHIN:g} m of the light from "
            f"{int((distance < REACHED_WITHIN).sum())} of {ROBUST_STARTS}, median "
            f"{np.median(distance):.2f} m"
        )


if __name__ == "__main__":
    main()
