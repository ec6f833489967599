"""Find the controllers shipped in ``prefevo/data/`` with CMA-ES (the ``cma`` package).

``--objective around`` (the reference controller) minimises dEdge + dEnd (eq. 6 and
7): the robot must reach the barrier's right edge by T/2 and the target by T. This
is an oracle that knows the robot's absolute position, used only to show that the
calibrated robot can solve the task; the search variants never see it.

``--objective fitness`` maximises eq. 1 alone, which walks the robot into the
barrier: the deceptive local optimum (``barrier_controller.npy``).

    python scripts/find_reference.py --objective around --seed 3 --generations 400

``--world NAME`` or ``--world-file FILE.toml`` searches in that world's robot and task
(a robot with a clock has 48 weights; a task with noise in evaluation scores each
candidate as the mean of its starts, Task.evaluation_starts). At the end the script
prints from how many of the robust count's 20 starts at 0.5 degrees the controller
ends within 1 m of the light (prefevo.run.robustness).

``--resample-starts K --start-degrees D`` is the upper bound on a world's robustness:
each generation scores every candidate as the mean of K runs from fresh starts, the
hips turned by up to D degrees (seeds 10000 + generation, never the robust count's),
so that the search cannot fit a few fixed starts; ``--statistic worst`` scores it by its
worst run instead of the runs' mean, so that only a walk that gets there from every
start scores well (a selection that rewards recovery directly). Every ``--check-every`` generations
it prints the robust count of CMA-ES's mean and saves it to ``--out``: the weights to
resume from (``--x0``) when the search is stopped.

    python scripts/find_reference.py --world-file experiments/worlds/v2-clock1.toml \
        --resample-starts 4 --start-degrees 0.5 --generations 2000 --out clock1.npy

``--handover-at G`` is the oracle handover outside the trial (docs/measurements/search.md):
the objective for the first G generations, eq. 1's fitness from then on, CMA-ES going on
from its state (``--handover-sigma S``: a new search from its mean with step S, as a
second run of this script with ``--x0`` would be). ``--record FILE.json`` writes the
held-out outcome of CMA-ES's mean (mean dEnd and count at the light from the 20 starts)
at every check and at the end.

    python scripts/find_reference.py --world-file experiments/worlds/v2-half27.toml \
        --objective around --resample-starts 4 --start-degrees 2 --generations 300 \
        --handover-at 150 --check-every 50 --seed 3 --record probe-3.json

``--draws-of-trial SEED`` (with ``--resample-starts``) draws as a trial of that seed
does (``prefevo.run.trial``): CMA-ES's samples from the trial's search stream, each
generation's starts from its fresh starts (``Task.fresh_start_angles``). The probe
then repeats that CMA-ES trial's search (the trial's seed is in its store:
``cmaes_means.py --json``): the instrument that tells a difference of code from one of
the draws.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, positive_float, positive_int
from prefevo.robot.evaluate import Behaviors, evaluate
from prefevo.robot.parameters import RobotParameters
from prefevo.run.robustness import (
    REACHED_WITHIN,
    ROBUST_DEGREES,
    ROBUST_STARTS,
    held_out_d_ends,
)
from prefevo.run.trial import trial_streams
from prefevo.search.cmaes import sampling_options
from prefevo.task import Task, load_task


def objective_loss(objective: str, behaviors: Behaviors) -> np.ndarray:
    """Each row's loss under ``objective`` (lower is better)."""
    if objective == "around":
        return behaviors.d_edge + behaviors.d_end
    if objective == "staged":  # the light counts once the edge is reached
        return behaviors.d_edge + np.where(behaviors.d_edge < 1.0, behaviors.d_end, 10.0)
    if objective == "end":  # stay on the way around: keep passing near the edge at T/2
        return behaviors.d_end + np.maximum(behaviors.d_edge - 1.0, 0.0)
    if objective == "light":  # the light alone, wherever the robot is at T/2
        return behaviors.d_end
    return -behaviors.fitness


def evaluate_runs(
    candidates: np.ndarray,
    task: Task,
    robot: RobotParameters,
    threads: int,
    angles: np.ndarray | None = None,
) -> Behaviors:
    """Every candidate's run from each of ``angles`` (default: the noisy task's starts),
    one row per run (candidate-major), instead of :func:`evaluate`'s mean over them."""
    angles = task.start_angles() if angles is None else angles
    runs = np.repeat(candidates, len(angles), axis=0)
    hips = np.tile(angles, (len(candidates), 1))
    plain = task.model_copy(update={"evaluation_starts": 1, "start_noise_deg": 0.0})
    return evaluate(runs, plain, robot, threads=threads, hip_angles=hips)


def held_out_outcome(
    genome: np.ndarray, task: Task, robot: RobotParameters, threads: int
) -> dict[str, float | int]:
    """The genome from the held-out starts: mean dEnd and the starts ending at the light."""
    (d_ends,) = held_out_d_ends(genome[None], task, robot, threads=threads)
    return {"mean_d_end": float(d_ends.mean()), "at_light": int((d_ends < REACHED_WITHIN).sum())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--generations", type=int, default=300)
    parser.add_argument("--popsize", type=int, default=24)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--objective",
        choices=["around", "staged", "end", "light", "fitness"],
        default="around",
        help="around: dEdge + dEnd; staged: dEdge, and dEnd once the edge is within 1 m at "
        "T/2 (for a slow robot that dEdge + dEnd stops in front of the barrier); end: dEnd "
        "(polish a controller that goes around); light: dEnd alone (phototaxis, e.g. in "
        "experiments/worlds/v2-open.toml); fitness: eq. 1",
    )
    parser.add_argument("--task", help="task TOML file (default: the world's, or the paper's)")
    add_world_options(parser)  # default v1: the paper's task and v1's robot
    parser.add_argument("--x0", help="start from these weights (.npy), e.g. to polish")
    parser.add_argument("--sigma", type=float, default=1.0)
    parser.add_argument("--out", default="reference.npy")
    parser.add_argument(
        "--resample-starts",
        type=positive_int,
        help="score each candidate as the mean of this many fresh perturbed starts",
    )
    parser.add_argument("--start-degrees", type=positive_float, default=ROBUST_DEGREES)
    parser.add_argument(
        "--statistic",
        choices=["mean", "worst"],
        default="mean",
        help="with --resample-starts: a candidate's loss is the loss of its runs' mean "
        "behaviour (mean) or its worst run's loss (worst: every start must get there)",
    )
    parser.add_argument("--check-every", type=positive_int, default=100)
    parser.add_argument(
        "--handover-at",
        type=positive_int,
        help="from this generation on the objective is eq. 1's fitness (the oracle handover)",
    )
    parser.add_argument(
        "--handover-sigma",
        type=positive_float,
        help="with --handover-at: restart CMA-ES from its mean with this step size "
        "(default: go on with its state)",
    )
    parser.add_argument("--record", help="write the mean's held-out outcomes to this JSON file")
    parser.add_argument(
        "--draws-of-trial",
        type=int,
        metavar="SEED",
        help="with --resample-starts: draw CMA-ES's samples and each generation's starts "
        "as the trial of this seed does (the probe repeats that trial's search; --seed "
        "is then unused)",
    )
    args = parser.parse_args()
    if args.handover_sigma is not None and args.handover_at is None:
        parser.error("--handover-sigma needs --handover-at")
    if args.draws_of_trial is not None:
        if not args.resample_starts:
            parser.error("--draws-of-trial needs --resample-starts (a trial's fresh starts)")
        if args.handover_sigma is not None:
            parser.error("--draws-of-trial and --handover-sigma: a trial never restarts CMA-ES")
        if args.statistic != "mean":
            parser.error("--draws-of-trial scores by the runs' mean, as a trial does")
    try:
        import cma
    except ImportError:
        message = "this script needs the 'cma' package: pip install 'prefevo[search]'"
        raise SystemExit(message) from None

    world = chosen_world(args)
    robot, task = world.robot, world.task
    if args.task:
        task = load_task(args.task)
    x0 = np.load(args.x0) if args.x0 else np.zeros(robot.n_weights)
    options: dict[str, object] = {"popsize": args.popsize, "seed": args.seed, "verbose": -9}
    if args.draws_of_trial is not None:
        search_stream = trial_streams(args.draws_of_trial)[0]  # the trial's own draws
        options.update(sampling_options(np.random.default_rng(search_stream)))
    strategy = cma.CMAEvolutionStrategy(x0, args.sigma, options)
    best_loss, best = np.inf, np.zeros(robot.n_weights)
    objective = args.objective
    record: list[dict[str, object]] = []
    start = time.time()
    for generation in range(args.generations):
        if generation == args.handover_at:
            objective, best_loss = "fitness", np.inf  # the losses change meaning here
            if args.handover_sigma is not None:
                strategy = cma.CMAEvolutionStrategy(
                    np.asarray(strategy.mean),
                    args.handover_sigma,
                    {"popsize": args.popsize, "seed": args.seed + 1, "verbose": -9},
                )
            print(f"gen {generation:4d} hands over to fitness", flush=True)
        candidates = np.array(strategy.ask())
        if args.resample_starts:
            task = task.model_copy(
                update={
                    "evaluation_starts": args.resample_starts,
                    "start_noise_deg": args.start_degrees,
                    "start_noise_seed": 10_000 + generation,
                }
            )
        if args.draws_of_trial is not None:  # the trial's starts of this generation
            angles = task.fresh_start_angles(args.draws_of_trial, generation)
            behaviors = evaluate_runs(candidates, task, robot, args.threads, angles)
            behaviors = behaviors.mean_over(len(angles))
            loss = objective_loss(objective, behaviors)
        elif args.resample_starts and args.statistic == "worst":
            runs = evaluate_runs(candidates, task, robot, args.threads)
            losses = objective_loss(objective, runs).reshape(len(candidates), -1)
            loss = losses.max(axis=1)
            behaviors = runs.take(np.arange(len(candidates)) * args.resample_starts)
        else:
            behaviors = evaluate(candidates, task, robot, threads=args.threads)
            loss = objective_loss(objective, behaviors)
        strategy.tell(list(candidates), list(loss))
        i = int(np.argmin(loss))
        if loss[i] < best_loss:
            best_loss, best = float(loss[i]), candidates[i].copy()
            print(
                f"gen {generation:4d} {time.time() - start:6.0f}s loss {loss[i]:.2f} d_edge "
                f"{behaviors.d_edge[i]:.2f} d_end {behaviors.d_end[i]:.2f} "
                f"fitness {behaviors.fitness[i]:.4f} max_y {behaviors.max_y[i]:.2f}",
                flush=True,
            )
        if args.resample_starts and (generation + 1) % args.check_every == 0:
            mean = np.asarray(strategy.mean)
            np.save(args.out, mean)
            outcome = held_out_outcome(mean, task, robot, args.threads)
            record.append({"generation": generation + 1, "objective": objective, **outcome})
            print(
                f"gen {generation:4d} {time.time() - start:6.0f}s mean at the light from "
                f"{outcome['at_light']} of {ROBUST_STARTS} starts (mean dEnd "
                f"{outcome['mean_d_end']:.2f} m); sigma {strategy.sigma:.3f}; saved {args.out}",
                flush=True,
            )
    if args.resample_starts:  # the best of one generation's fresh starts is luck
        best = np.asarray(strategy.mean)
    np.save(args.out, best)
    check = evaluate(best, task, robot)
    outcome = held_out_outcome(best, task, robot, args.threads)
    print(
        f"saved {args.out}: d_end {check.d_end[0]:.3f} fitness {check.fitness[0]:.4f}; "
        f"at the light from {outcome['at_light']} of {ROBUST_STARTS} starts "
        f"at {ROBUST_DEGREES} deg (mean dEnd {outcome['mean_d_end']:.2f} m)"
    )
    if args.record:
        final = {"generation": args.generations, "objective": objective, **outcome}
        summary = {
            "seed": args.seed,
            "args": vars(args),
            "checks": record,
            "final": final,
            "cpu_seconds": time.process_time(),
        }
        Path(args.record).write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
