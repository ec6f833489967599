"""The upper bound on a world's robustness with a network the product does not build.

Does the paper's single-layer network limit the detour? ``find_reference.py
--resample-starts`` (docs/measurements/upper-bound.md) asks whether any walk of the
paper's network reaches the light robustly; this asks the same of a network with a
hidden layer of ``--hidden`` tanh units between the sensors and the motors, and with
``--recurrent`` of one whose hidden units also read their own values of the step
before (memory: a network that can do two things in turn). No biases, as the paper's.
The robots are stepped one control step at a time (prefevo.robot.episodes), so the
engine's compiled step is not touched; in a world that places its obstacles at each
start (Task.placement_x_m) each placement's runs in the world it makes, the starts'
placements drawn as the trials' and the held-out starts' are.

CMA-ES (the ``cma`` package, popsize ``--popsize``) scores each candidate by dEdge +
dEnd (eq. 6 and 7), each the mean over ``--starts`` runs from fresh starts with the
hips turned by up to ``--start-degrees`` (seeds 10000 + generation, as
find_reference.py's), and every ``--check-every`` generations prints from how many of
the robust count's 20 starts at 0.5 degrees CMA-ES's mean ends within 1 m of the
light, and saves the mean to ``--out``.

    python scripts/hidden_layer_bound.py --world v2 --hidden 6 --generations 600
    python scripts/hidden_layer_bound.py --world v2 --hidden 4 --recurrent
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, positive_float, positive_int
from prefevo.errors import ConfigError
from prefevo.robot.controller import N_MOTORS
from prefevo.robot.episodes import Episodes
from prefevo.robot.parameters import RobotParameters
from prefevo.run.robustness import REACHED_WITHIN, ROBUST_DEGREES, ROBUST_STARTS, held_out_starts
from prefevo.task import PLACEMENT_COLUMN, Task


class HiddenLayerNetwork:
    """``inputs -> tanh(W1 x [+ R h]) = h -> tanh(W2 h)``, a genome's weights in that order
    (``W1`` ``(hidden, inputs)``, ``R`` ``(hidden, hidden)`` if recurrent, ``W2``
    ``(4, hidden)``), each matrix flattened row-major."""

    def __init__(self, n_inputs: int, hidden: int, recurrent: bool) -> None:
        self.n_inputs, self.hidden, self.recurrent = n_inputs, hidden, recurrent
        self.shapes = [(hidden, n_inputs)] + [(hidden, hidden)] * recurrent + [(N_MOTORS, hidden)]
        self.n_weights = sum(rows * columns for rows, columns in self.shapes)

    def matrices(self, genomes: np.ndarray) -> list[np.ndarray]:
        """Each matrix of ``(n, n_weights)`` genomes, ``(n, rows, columns)``."""
        out, start = [], 0
        for rows, columns in self.shapes:
            size = rows * columns
            out.append(genomes[:, start : start + size].reshape(-1, rows, columns))
            start += size
        return out

    def walk(self, genomes: np.ndarray, task: Task, robot: RobotParameters, hips: np.ndarray):
        """dEdge and dEnd ``(n,)`` of each genome's run from its row of ``hips``: four hip
        angles, or start rows of five in a world that places its obstacles at each start
        (Task.placement_x_m), each placement's runs stepped in the world it makes."""
        if hips.shape[1] > PLACEMENT_COLUMN:
            d_edge, d_end = np.empty(len(genomes)), np.empty(len(genomes))
            for shift in np.unique(hips[:, PLACEMENT_COLUMN]):
                rows = hips[:, PLACEMENT_COLUMN] == shift
                d_edge[rows], d_end[rows] = self.walk(
                    genomes[rows], task.placed(float(shift)), robot, hips[rows, :PLACEMENT_COLUMN]
                )
            return d_edge, d_end
        first, *rest = self.matrices(genomes)
        recurrence = rest[0] if self.recurrent else None
        second = rest[-1]
        episodes = Episodes(task, robot, n=len(genomes))
        inputs = episodes.reset(hips)
        state = np.zeros((len(genomes), self.hidden))
        while not episodes.done:
            drive = np.einsum("nhi,ni->nh", first, inputs)
            if recurrence is not None:
                drive += np.einsum("nhj,nj->nh", recurrence, state)
            state = np.tanh(drive)
            episodes.step(np.tanh(np.einsum("nmh,nh->nm", second, state)))
            inputs = episodes.inputs
        return episodes.d_edge, episodes.d_end()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_world_options(parser)
    parser.add_argument("--hidden", type=positive_int, default=6, help="hidden units (6)")
    parser.add_argument("--recurrent", action="store_true", help="hidden units read their past")
    parser.add_argument("--generations", type=positive_int, default=600)
    parser.add_argument("--popsize", type=positive_int, default=24)
    parser.add_argument("--starts", type=positive_int, default=4)
    parser.add_argument("--start-degrees", type=positive_float, default=2.0)
    parser.add_argument("--sigma", type=positive_float, default=1.0)
    parser.add_argument("--seed", type=positive_int, default=1)
    parser.add_argument("--check-every", type=positive_int, default=100)
    parser.add_argument("--out", default="hidden-layer.npy")
    args = parser.parse_args()
    try:
        import cma
    except ImportError:
        message = "this script needs the 'cma' package: pip install 'prefevo[search]'"
        raise SystemExit(message) from None
    try:
        world = chosen_world(args)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    task, robot = world.task, world.robot
    network = HiddenLayerNetwork(robot.n_inputs, args.hidden, args.recurrent)
    strategy = cma.CMAEvolutionStrategy(
        np.zeros(network.n_weights),
        args.sigma,
        {"popsize": args.popsize, "seed": args.seed, "verbose": -9},
    )
    robust_hips = held_out_starts(task, ROBUST_STARTS, ROBUST_DEGREES)
    kind = "recurrent" if args.recurrent else "feed-forward"
    print(f"world {world.name}; {kind}, {args.hidden} hidden units, {network.n_weights} weights")
    began = time.time()
    for generation in range(args.generations):
        candidates = np.array(strategy.ask())
        noisy = task.model_copy(
            update={
                "evaluation_starts": args.starts,
                "start_noise_deg": args.start_degrees,
                "start_noise_seed": 10_000 + generation,
            }
        )
        hips = np.tile(noisy.start_angles(), (len(candidates), 1))
        runs = np.repeat(candidates, args.starts, axis=0)
        d_edge, d_end = network.walk(runs, task, robot, hips)
        loss = (d_edge + d_end).reshape(len(candidates), args.starts).mean(axis=1)
        strategy.tell(list(candidates), list(loss))
        if (generation + 1) % args.check_every == 0:
            mean = np.asarray(strategy.mean)
            np.save(args.out, mean)
            _, ends = network.walk(
                np.repeat(mean[None], ROBUST_STARTS, 0), task, robot, robust_hips
            )
            print(
                f"gen {generation:4d} {time.time() - began:6.0f}s best loss {loss.min():.2f}; "
                f"mean at the light from {int((ends < REACHED_WITHIN).sum())} of "
                f"{ROBUST_STARTS} starts; sigma {strategy.sigma:.3f}; saved {args.out}",
                flush=True,
            )


if __name__ == "__main__":
    main()
