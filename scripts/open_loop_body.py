"""Is the sensitivity in the body? Open-loop gaits of the paper's body and of others.

A what-if for bodies the product does not build. The robot of a world (v2 by
default), or the same robot with a knee in each leg (``--body knee``: the leg split
in two at its middle, the lower half on a hinge of the hip's axis, with its own
position servo, so that a leg can lift its foot by folding), and optionally softer
or more damped contacts (``--solref "TIMECONST DAMPRATIO"``, MuJoCo's contact
``solref`` on every geom), driven by a clock alone: each motor's target is ``tanh(w1
A sin(2 pi f t) + w2 A cos(2 pi f t))`` times its range (f = 1 Hz, A = 2, as
``experiments/worlds/v2-clock1.toml``), with no sensor at all. CMA-ES (the ``cma``
package) searches the weights for the farthest walk in 20 s in the arena without its
barrier (``--consistent K`` instead scores the mean of K ends from starts 0.5 degrees
off less ``--penalty`` times their spread: fast and the same). Then how far the
walk's end moves, as a share of its length, from 10 starts with the hips turned by
up to 0.1, 0.5 and 2 degrees, and from 4 draws of a 1e-9 relative change of its
weights (docs/robustness.md#the-body-and-the-floor-alone).

    python scripts/open_loop_body.py --body knee --seed 1
    python scripts/open_loop_body.py --body paper --solref "0.1 3" --seed 2

Each run is simulated by MuJoCo step by step in Python, not by prefevo's batched
engine, which builds only the paper's body.
"""

from __future__ import annotations

import argparse
import math
import re
import sys

import mujoco
import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, positive_int
from prefevo.robot.model import build_mjcf, leg_axis
from prefevo.robot.parameters import LEG_CORNERS, LEG_NAMES, RobotParameters
from prefevo.task import Task

CLOCK_HZ = 1.0
CLOCK_AMPLITUDE = 2.0
KNEE_RANGE_DEG = 60.0
START_DEGREES = (0.1, 0.5, 2.0)


def body_xml(task: Task, robot: RobotParameters, body: str, solref: str | None) -> str:
    """The world's MJCF without its sensors, with knees if ``body == "knee"``."""
    xml = re.sub(r"<sensor>.*?</sensor>", "", build_mjcf(task, robot), flags=re.S)
    if body == "knee":
        half = robot.leg_length / 2
        for name, corner in zip(LEG_NAMES, LEG_CORNERS, strict=True):
            ax, ay, az = leg_axis(corner)
            start = xml.index(f'<geom name="{name}_leg"')
            end = xml.index("</body>", start)  # the leg, its foot and its touch site
            leg = (
                f'<geom name="{name}_thigh" type="capsule" fromto="0 0 0 0 0 {-half!r}" '
                f'size="{robot.leg_radius!r}" mass="{robot.leg_mass / 2!r}"/>\n'
                f'        <body name="{name}_shin" pos="0 0 {-half!r}">\n'
                f'          <joint name="{name}_knee" type="hinge" axis="{ax!r} {ay!r} {az!r}" '
                f'range="{-KNEE_RANGE_DEG!r} {KNEE_RANGE_DEG!r}" '
                f'damping="{robot.joint_damping!r}"/>\n'
                f'          <geom name="{name}_leg" type="capsule" fromto="0 0 0 0 0 {-half!r}" '
                f'size="{robot.leg_radius!r}" mass="{robot.leg_mass / 2!r}"/>\n'
                f'          <geom name="{name}_foot" type="sphere" pos="0 0 {-half!r}" '
                f'size="{robot.foot_radius!r}" mass="0.01"/>\n'
                f"        </body>\n        "
            )
            xml = xml[:start] + leg + xml[end:]
        knee_range = math.radians(KNEE_RANGE_DEG)
        motors = "\n".join(
            f'    <position name="{name}_knee_motor" joint="{name}_knee" '
            f'kp="{robot.motor_kp!r}" kv="0" ctrlrange="{-knee_range!r} {knee_range!r}" '
            f'forcerange="{-robot.motor_force!r} {robot.motor_force!r}"/>'
            for name in LEG_NAMES
        )
        xml = xml.replace("  </actuator>", motors + "\n  </actuator>")
    if solref is not None:
        xml = xml.replace('condim="3"/>', f'condim="3" solref="{solref}"/>', 1)
    return xml


class OpenLoopBody:
    """A body driven by the clock alone, simulated one run at a time."""

    def __init__(self, task: Task, robot: RobotParameters, body: str, solref: str | None):
        self.model = mujoco.MjModel.from_xml_string(body_xml(task, robot, body, solref))
        self.hips = [self.model.jnt_qposadr[self.model.joint(f"{n}_hip").id] for n in LEG_NAMES]
        self.ranges = self.model.actuator_ctrlrange[:, 1].copy()
        self.steps, self.dt = task.steps, robot.timestep * robot.substeps
        self.substeps = robot.substeps
        self.start = np.asarray(task.start, dtype=np.float64)

    @property
    def n_weights(self) -> int:
        return 2 * self.model.nu

    def end(self, weights: np.ndarray, hips: np.ndarray | None = None) -> np.ndarray:
        """The torso's (x, y) at T, from the rest pose with the hips turned by ``hips``."""
        data = mujoco.MjData(self.model)
        if hips is not None:
            data.qpos[self.hips] = hips
        mujoco.mj_forward(self.model, data)
        w = np.asarray(weights, dtype=np.float64).reshape(self.model.nu, 2)
        for step in range(self.steps):
            phase = 2.0 * math.pi * CLOCK_HZ * step * self.dt
            clock = CLOCK_AMPLITUDE * np.array([math.sin(phase), math.cos(phase)])
            data.ctrl[:] = np.tanh(w @ clock) * self.ranges
            mujoco.mj_step(self.model, data, nstep=self.substeps)
        return data.qpos[:2].copy()

    def ends(self, weights: np.ndarray, hips: np.ndarray | None = None) -> np.ndarray:
        rows = [None] * len(weights) if hips is None else hips
        return np.array([self.end(w, h) for w, h in zip(weights, rows, strict=True)])


def search(body: OpenLoopBody, args: argparse.Namespace) -> np.ndarray:
    """The best weights CMA-ES met (farthest, or fast and the same with --consistent)."""
    import cma

    strategy = cma.CMAEvolutionStrategy(
        np.zeros(body.n_weights), 1.0, {"popsize": args.popsize, "seed": args.seed, "verbose": -9}
    )
    best_score, best = -np.inf, np.zeros(body.n_weights)
    k = args.consistent or 1
    for generation in range(args.generations):
        candidates = np.array(strategy.ask())
        if args.consistent:
            bound = math.radians(0.5)
            rng = np.random.default_rng(20_000 + generation)
            hips = np.tile(rng.uniform(-bound, bound, size=(k, 4)), (len(candidates), 1))
            runs = body.ends(np.repeat(candidates, k, axis=0), hips)
        else:
            runs = body.ends(candidates)
        ends = runs.reshape(len(candidates), k, 2) - body.start
        mean = ends.mean(axis=1)
        spread = np.sqrt(((ends - mean[:, None]) ** 2).sum(axis=2).mean(axis=1))
        score = np.linalg.norm(mean, axis=1) - args.penalty * spread
        strategy.tell(list(candidates), list(-score))
        i = int(np.argmax(score))
        if score[i] > best_score:
            best_score, best = float(score[i]), candidates[i].copy()
    return best


def sensitivity(body: OpenLoopBody, weights: np.ndarray) -> tuple[float, dict[str, float]]:
    """The walk's length and its end's median moves, as shares of it."""
    end = body.end(weights)
    walk = float(np.linalg.norm(end - body.start))
    rng = np.random.default_rng(7)
    shares = {}
    for degrees in START_DEGREES:
        bound = math.radians(degrees)
        hips = rng.uniform(-bound, bound, size=(10, 4))
        moved = np.linalg.norm(body.ends(np.repeat(weights[None], 10, axis=0), hips) - end, axis=1)
        shares[f"start {degrees:g} deg"] = float(np.median(moved)) / walk if walk else 0.0
    factors = 1 + 1e-9 * np.random.default_rng(8).normal(size=(4, len(weights)))
    moved = np.linalg.norm(body.ends(weights[None] * factors) - end, axis=1)
    shares["w 1e-9"] = float(np.median(moved)) / walk if walk else 0.0
    return walk, shares


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_world_options(parser)
    parser.set_defaults(world="v2")
    parser.add_argument("--body", choices=("paper", "knee"), default="paper")
    parser.add_argument("--solref", help='contacts\' MuJoCo solref, e.g. "0.1 3"')
    parser.add_argument("--generations", type=positive_int, default=60)
    parser.add_argument("--popsize", type=positive_int, default=16)
    parser.add_argument("--seed", type=positive_int, default=1)
    parser.add_argument("--consistent", type=positive_int, metavar="K")
    parser.add_argument("--penalty", type=float, default=0.5)
    args = parser.parse_args()
    try:
        import cma  # noqa: F401
    except ImportError:
        print("this script needs the 'cma' package: pip install 'prefevo[search]'", file=sys.stderr)
        return 2
    if args.solref is not None:
        parts = args.solref.split()
        try:
            ok = len(parts) == 2 and all(math.isfinite(float(p)) for p in parts)
        except ValueError:
            ok = False
        if not ok:
            print(
                f'--solref must be two numbers, e.g. "0.1 3"; got {args.solref!r}', file=sys.stderr
            )
            return 2
    world = chosen_world(args)
    task = world.task.model_copy(update={"obstacles": ()})
    body = OpenLoopBody(task, world.robot, args.body, args.solref)
    weights = search(body, args)
    walk, shares = sensitivity(body, weights)
    how = f"consistent over {args.consistent} starts" if args.consistent else "farthest"
    print(
        f"{world.name}, {args.body} body, solref {args.solref or 'default'}, seed {args.seed}, "
        f"{how}: walks {walk:.2f} m in {task.steps} steps; its end moves (share of the walk) "
        + ", ".join(f"{k} {v:.3f}" for k, v in shares.items())
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
