"""The upper bound on a world's robustness with a controller the product does not build.

Does the paper's single-layer network limit the detour? ``find_reference.py
--resample-starts`` (docs/measurements/upper-bound.md) asks whether any walk of the
paper's network reaches the light robustly; this asks the same of another controller
class:

- ``--controller hidden``: a hidden layer of ``--hidden`` tanh units between the
  sensors and the motors, and with ``--recurrent`` one whose hidden units also read
  their own values of the step before (memory: a network that can do two things in
  turn). No biases, as the paper's.
- ``--controller steer`` (a robot with rangefinders, or ``--sense placement``): a steer
  the senses set on a gait they do not touch. The gait is the paper's network on every
  input but the rays (and their products with a clock), ``g = tanh(W x)``; the rays
  set each leg's stride gain, ``1 + tanh(U r)`` in (0, 2), and the motor command is
  ``clip(g * gain, -1, 1)``. With nothing in range the gain is 1 and the walk is the
  gait's alone. ``--steer sides`` ties ``U`` so that a reading shifts the two sides'
  strides against each other (one weight a ray, the left legs' gain up where the right
  legs' goes down); ``--steer legs`` frees it (four a ray). In the paper's network a
  reading adds to each motor's target, so a steer must be found inside the gait; here
  the search can keep a gait and learn a steer.
- ``--controller paper``: the paper's network itself, ``tanh(W x)`` on every input (for
  ``--sense placement``).

``--sense placement`` is the what-if with perfect information on a world that places
its obstacles anew (Task.placement_x_m): one more input, the run's shift over
``placement_x_m`` (in -1 .. 1, constant through the run), read as a ray is (a steered
gait steers by it). No sense tells the robot more about where the barrier is; a class
that cannot use it cannot use a ray.

The robots are stepped one control step at a time (prefevo.robot.episodes), so the
engine's compiled step is not touched; in a world that places its obstacles at each
start (Task.placement_x_m) each placement's runs in the world it makes, the starts'
placements drawn as the trials' and the held-out starts' are.

CMA-ES (the ``cma`` package, popsize ``--popsize``) scores each candidate by dEdge +
dEnd (eq. 6 and 7), each the mean over ``--starts`` runs from fresh starts with the
hips turned by up to ``--start-degrees`` (seeds 10000 + generation, as
find_reference.py's), and every ``--check-every`` generations prints from how many of
the robust count's 20 held-out starts at 0.5 degrees CMA-ES's mean ends within 1 m of
the light, and saves the mean to ``--out``. ``--x0 FILE.npy`` starts CMA-ES there: a
genome of the class, or (the steer, the paper's network) a gait alone on the inputs
other than the senses, whose weights then start at 0 (the v2-half27 reference is such a
gait); ``--steer-only`` holds the gait at
``--x0`` and searches the steer's weights alone (does a steer exist for that walk?).
``--record FILE.json`` writes each check's outcome and, at the end, the mean's
outcomes at 0.5 and 2 degrees seeing and with its senses blinded (their weights 0).

    python scripts/controller_bound.py --world v2 --hidden 6 --generations 600
    python scripts/controller_bound.py --world v2 --hidden 4 --recurrent
    python scripts/controller_bound.py \\
        --world-file experiments/worlds/v2-half27-rays6-range4-placed15.toml --controller steer \\
        --steer sides --generations 400 --check-every 50 --record steer.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, positive_float, positive_int
from prefevo.errors import ConfigError
from prefevo.robot.controller import N_MOTORS
from prefevo.robot.episodes import Episodes
from prefevo.robot.parameters import LEG_CORNERS, RobotParameters
from prefevo.run.robustness import REACHED_WITHIN, ROBUST_DEGREES, ROBUST_STARTS, held_out_starts
from prefevo.task import PLACEMENT_COLUMN, Task

Policy = Callable[[np.ndarray], np.ndarray]
"""One run's controller for a batch: the step's inputs ``(n, inputs)`` to commands ``(n, 4)``."""

LEFT_SIDE = np.array([1.0 if cx < 0 else -1.0 for cx, _ in LEG_CORNERS])
"""+1 for a leg on the torso's left (x < 0 in its frame), -1 on its right."""

BLINDED_DEGREES = 2.0
"""The second spread the end's record reads (v3's reference bar: 16 of 20 there)."""


class HiddenLayerNetwork:
    """``inputs -> tanh(W1 x [+ R h]) = h -> tanh(W2 h)``, a genome's weights in that order
    (``W1`` ``(hidden, inputs)``, ``R`` ``(hidden, hidden)`` if recurrent, ``W2``
    ``(4, hidden)``), each matrix flattened row-major."""

    def __init__(self, n_inputs: int, hidden: int, recurrent: bool) -> None:
        self.n_inputs, self.hidden, self.recurrent = n_inputs, hidden, recurrent
        self.shapes = [(hidden, n_inputs)] + [(hidden, hidden)] * recurrent + [(N_MOTORS, hidden)]
        self.n_weights = sum(rows * columns for rows, columns in self.shapes)
        self.sensing: np.ndarray = np.zeros(0, dtype=int)
        """The input columns of the barrier's senses (rays, a placement), which
        :meth:`blinded` cuts (none unless set)."""

    def describe(self) -> str:
        kind = "recurrent" if self.recurrent else "feed-forward"
        return f"{kind}, {self.hidden} hidden units, {self.n_weights} weights"

    def matrices(self, genomes: np.ndarray) -> list[np.ndarray]:
        """Each matrix of ``(n, n_weights)`` genomes, ``(n, rows, columns)``."""
        out, start = [], 0
        for rows, columns in self.shapes:
            size = rows * columns
            out.append(genomes[:, start : start + size].reshape(-1, rows, columns))
            start += size
        return out

    def policy(self, genomes: np.ndarray) -> Policy:
        first, *rest = self.matrices(genomes)
        recurrence = rest[0] if self.recurrent else None
        second = rest[-1]
        state = np.zeros((len(genomes), self.hidden))

        def commands(inputs: np.ndarray) -> np.ndarray:
            nonlocal state
            drive = np.einsum("nhi,ni->nh", first, inputs)
            if recurrence is not None:
                drive += np.einsum("nhj,nj->nh", recurrence, state)
            state = np.tanh(drive)
            return np.tanh(np.einsum("nmh,nh->nm", second, state))

        return commands

    def blinded(self, genome: np.ndarray) -> np.ndarray:
        """The genome with the first layer's weights from the senses 0."""
        out = genome.copy()
        out[: self.hidden * self.n_inputs].reshape(self.hidden, self.n_inputs)[:, self.sensing] = 0
        return out


class PaperNetwork:
    """The paper's network, ``tanh(W x)``, ``W`` ``(4, inputs)`` flattened row-major."""

    def __init__(self, n_inputs: int, sensing: np.ndarray) -> None:
        self.n_inputs, self.sensing = n_inputs, sensing
        self.n_weights = N_MOTORS * n_inputs
        self.gait_columns = np.setdiff1d(np.arange(n_inputs), sensing)

    def from_gait(self, gait: np.ndarray) -> np.ndarray:
        """The genome of a network that reads no sense: ``gait`` ``(4 x others,)`` on the
        other columns, 0 from the senses."""
        weights = np.zeros((N_MOTORS, self.n_inputs))
        weights[:, self.gait_columns] = gait.reshape(N_MOTORS, -1)
        return weights.ravel()

    def describe(self) -> str:
        return f"the paper's network, {self.n_weights} weights"

    def policy(self, genomes: np.ndarray) -> Policy:
        weights = genomes.reshape(len(genomes), N_MOTORS, self.n_inputs)
        return lambda inputs: np.tanh(np.einsum("nmi,ni->nm", weights, inputs))

    def blinded(self, genome: np.ndarray) -> np.ndarray:
        """The genome with the weights from the senses 0."""
        out = genome.copy()
        out.reshape(N_MOTORS, self.n_inputs)[:, self.sensing] = 0
        return out


class SteeredGait:
    """The gait ``tanh(W x)`` on every input but the senses of the barrier (``sensing``:
    the rays, a placement), times a stride gain per leg that they set, ``1 + tanh(U
    r)``; a genome is ``W`` ``(4, gait inputs)`` then the steer's weights (``sides``:
    one a sense, ``U = LEFT_SIDE v``; ``legs``: ``U`` ``(4, senses)``), each flattened
    row-major."""

    def __init__(self, n_inputs: int, sensing: np.ndarray, steer: str) -> None:
        if not len(sensing):
            raise ConfigError(
                ["--controller steer needs a robot with rangefinders (or --sense placement)"]
            )
        if steer not in ("sides", "legs"):
            raise ConfigError([f"--steer must be sides or legs, got {steer!r}"])
        self.steer, self.sensing, self.n_inputs = steer, sensing, n_inputs
        self.gait_columns = np.setdiff1d(np.arange(n_inputs), sensing)
        self.n_gait = N_MOTORS * len(self.gait_columns)
        self.n_steer = len(sensing) * (1 if steer == "sides" else N_MOTORS)
        self.n_weights = self.n_gait + self.n_steer

    def from_gait(self, gait: np.ndarray) -> np.ndarray:
        """The genome of ``gait`` ``(n_gait,)`` with the steer's weights 0."""
        return np.concatenate([gait, np.zeros(self.n_steer)])

    def describe(self) -> str:
        return f"a steered gait ({self.steer}), {self.n_gait} + {self.n_steer} weights"

    def steer_matrix(self, genomes: np.ndarray) -> np.ndarray:
        """``U`` ``(n, 4, rays)`` of ``(n, n_weights)`` genomes."""
        steer = genomes[:, self.n_gait :]
        if self.steer == "sides":
            return LEFT_SIDE[None, :, None] * steer[:, None, :]
        return steer.reshape(len(genomes), N_MOTORS, -1)

    def policy(self, genomes: np.ndarray) -> Policy:
        gait = genomes[:, : self.n_gait].reshape(len(genomes), N_MOTORS, -1)
        steer = self.steer_matrix(genomes)

        def commands(inputs: np.ndarray) -> np.ndarray:
            stride = np.tanh(np.einsum("nmi,ni->nm", gait, inputs[:, self.gait_columns]))
            gain = 1.0 + np.tanh(np.einsum("nmk,nk->nm", steer, inputs[:, self.sensing]))
            return np.clip(stride * gain, -1.0, 1.0)

        return commands

    def blinded(self, genome: np.ndarray) -> np.ndarray:
        """The genome with the steer's weights 0: the gait alone."""
        out = genome.copy()
        out[self.n_gait :] = 0
        return out


def walk(
    controller,
    genomes: np.ndarray,
    task: Task,
    robot: RobotParameters,
    hips: np.ndarray,
    told: float = 0.0,
):
    """dEdge and dEnd ``(n,)`` of each genome's run from its row of ``hips``: four hip
    angles, or start rows of five in a world that places its obstacles at each start
    (Task.placement_x_m), each placement's runs stepped in the world it makes (and, for
    a controller that senses the placement, told its shift over placement_x_m)."""
    if hips.shape[1] > PLACEMENT_COLUMN:
        d_edge, d_end = np.empty(len(genomes)), np.empty(len(genomes))
        for shift in np.unique(hips[:, PLACEMENT_COLUMN]):
            rows = hips[:, PLACEMENT_COLUMN] == shift
            d_edge[rows], d_end[rows] = walk(
                controller,
                genomes[rows],
                task.placed(float(shift)),
                robot,
                hips[rows, :PLACEMENT_COLUMN],
                float(shift) / task.placement_x_m,
            )
        return d_edge, d_end
    commands = controller.policy(genomes)
    episodes = Episodes(task, robot, n=len(genomes))
    inputs = episodes.reset(hips)
    told_inputs = np.full((len(genomes), controller.n_inputs), told)
    while not episodes.done:
        told_inputs[:, : robot.n_inputs] = inputs  # the placement's column stays
        episodes.step(commands(told_inputs))
        inputs = episodes.inputs
    return episodes.d_edge, episodes.d_end()


def held_out(controller, genome: np.ndarray, task: Task, robot: RobotParameters, degrees: float):
    """Mean dEnd and the count at the light from the 20 held-out starts at ``degrees``."""
    starts = held_out_starts(task, ROBUST_STARTS, degrees)
    _, ends = walk(controller, np.repeat(genome[None], ROBUST_STARTS, 0), task, robot, starts)
    return {"mean_d_end": float(ends.mean()), "at_light": int((ends < REACHED_WITHIN).sum())}


def first_genome(controller, x0: np.ndarray | None) -> np.ndarray:
    """CMA-ES's start: zeros, ``x0``, or (the paper's network, the steered gait) a gait
    ``x0`` on the inputs other than the senses, which then start at 0."""
    if x0 is None:
        return np.zeros(controller.n_weights)
    if x0.shape == (controller.n_weights,):
        return x0.astype(np.float64)
    gait = N_MOTORS * len(getattr(controller, "gait_columns", ()))
    if gait and x0.shape == (gait,):
        return controller.from_gait(x0.astype(np.float64))
    sizes = f"{controller.n_weights}" + (f" or a gait's {gait}" if gait else "")
    raise ConfigError([f"--x0 holds {x0.shape} weights; this controller takes {sizes}"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_world_options(parser)
    parser.add_argument("--controller", choices=("hidden", "steer", "paper"), default="hidden")
    parser.add_argument(
        "--sense", choices=("placement",),
        help="one more input: the run's obstacle shift (perfect information; a placing world)",
    )  # fmt: skip
    parser.add_argument("--hidden", type=positive_int, default=6, help="hidden units (6)")
    parser.add_argument("--recurrent", action="store_true", help="hidden units read their past")
    parser.add_argument(
        "--steer", choices=("sides", "legs"), default="sides",
        help="with --controller steer: one weight a ray, the sides against each other "
        "(sides), or four, a gain per leg (legs)",
    )  # fmt: skip
    parser.add_argument("--steer-only", action="store_true", help="hold the gait at --x0")
    parser.add_argument("--x0", metavar="FILE.npy", help="CMA-ES's start (default: zeros)")
    parser.add_argument("--generations", type=positive_int, default=600)
    parser.add_argument("--popsize", type=positive_int, default=24)
    parser.add_argument("--starts", type=positive_int, default=4)
    parser.add_argument("--start-degrees", type=positive_float, default=2.0)
    parser.add_argument("--sigma", type=positive_float, default=1.0)
    parser.add_argument("--seed", type=positive_int, default=1)
    parser.add_argument("--check-every", type=positive_int, default=100)
    parser.add_argument("--out", default="controller-bound.npy")
    parser.add_argument("--record", metavar="FILE.json", help="write the checks' outcomes here")
    args = parser.parse_args()
    try:
        import cma
    except ImportError:
        message = "this script needs the 'cma' package: pip install 'prefevo[search]'"
        raise SystemExit(message) from None
    try:
        world = chosen_world(args)
        if args.steer_only and (args.controller != "steer" or not args.x0):
            raise ConfigError(["--steer-only needs --controller steer and --x0 (the gait)"])
        if args.sense and not world.task.places_obstacles:
            raise ConfigError(["--sense placement needs a world with placement_x_m > 0"])
        n_inputs = world.robot.n_inputs + (args.sense is not None)
        columns = np.arange(n_inputs)
        robot_senses = (world.robot.rangefinder_columns, world.robot.product_columns)
        sensing = np.concatenate([columns[each] for each in robot_senses])
        if args.sense:
            sensing = np.append(sensing, n_inputs - 1)
        controller: HiddenLayerNetwork | PaperNetwork | SteeredGait
        if args.controller == "steer":
            controller = SteeredGait(n_inputs, sensing, args.steer)
        elif args.controller == "paper":
            controller = PaperNetwork(n_inputs, sensing)
        else:
            controller = HiddenLayerNetwork(n_inputs, args.hidden, args.recurrent)
            controller.sensing = sensing
        try:
            x0 = np.load(args.x0) if args.x0 else None
        except (OSError, ValueError) as error:
            raise ConfigError([f"--x0 {args.x0}: {error}"]) from None
        start = first_genome(controller, x0)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    task, robot = world.task, world.robot
    # --steer-only: CMA-ES moves the steer's weights; the gait stays at x0
    free = slice(controller.n_gait, None) if args.steer_only else slice(None)

    def genomes_of(candidates: np.ndarray) -> np.ndarray:
        full = np.tile(start, (len(candidates), 1))
        full[:, free] = candidates
        return full

    strategy = cma.CMAEvolutionStrategy(
        start[free], args.sigma, {"popsize": args.popsize, "seed": args.seed, "verbose": -9}
    )
    told = ", told its placement" if args.sense else ""
    held = ", the gait held" if args.steer_only else ""
    print(f"world {world.name}; {controller.describe()}{told}{held}")
    checks: list[dict[str, object]] = []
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
        runs = np.repeat(genomes_of(candidates), args.starts, axis=0)
        d_edge, d_end = walk(controller, runs, task, robot, hips)
        loss = (d_edge + d_end).reshape(len(candidates), args.starts).mean(axis=1)
        strategy.tell(list(candidates), list(loss))
        if (generation + 1) % args.check_every == 0:
            mean = genomes_of(np.asarray(strategy.mean)[None])[0]
            np.save(args.out, mean)
            outcome = held_out(controller, mean, task, robot, ROBUST_DEGREES)
            checks.append({"generation": generation + 1, **outcome})
            print(
                f"gen {generation:4d} {time.time() - began:6.0f}s best loss {loss.min():.2f}; "
                f"mean at the light from {outcome['at_light']} of {ROBUST_STARTS} starts "
                f"(mean dEnd {outcome['mean_d_end']:.2f} m); sigma {strategy.sigma:.3f}; "
                f"saved {args.out}",
                flush=True,
            )
    if args.record:
        mean = genomes_of(np.asarray(strategy.mean)[None])[0]
        final = {
            f"{sight} at {degrees} degrees": held_out(controller, genome, task, robot, degrees)
            for degrees in (ROBUST_DEGREES, BLINDED_DEGREES)
            for sight, genome in (("seeing", mean), ("blinded", controller.blinded(mean)))
        }
        summary = {
            "seed": args.seed,
            "args": vars(args),
            "controller": controller.describe(),
            "checks": checks,
            "final": {"generation": args.generations, **final},
            "cpu_seconds": time.process_time(),
        }
        Path(args.record).write_text(json.dumps(summary, indent=1) + "\n")
        print(f"recorded {args.record}: " + "; ".join(
            f"{key} {value['at_light']} of {ROBUST_STARTS}" for key, value in final.items()
        ))  # fmt: skip


if __name__ == "__main__":
    main()
