"""Figures behind docs/worlds.md, "Why these numbers": is the barrier a real local optimum of eq. 1?

Prints, for the paper's task:
  * fitness, dEnd and highest y of the shipped reference (around the barrier) and
    barrier (fitness-only CMA-ES) controllers;
  * for perturbations of the barrier controller at several step sizes: the share
    whose fitness beats it, the share that gets past the barrier (y > 3), and the
    best fitness among those that get past;
  * the same shares for random controllers.

    python scripts/calibrate.py [--samples 200]
"""

from __future__ import annotations

import argparse
from importlib import resources

import numpy as np

from prefevo.robot.controller import random_genomes
from prefevo.robot.evaluate import evaluate
from prefevo.task import paper_task


def _load(name: str) -> np.ndarray:
    with resources.files("prefevo.data").joinpath(name).open("rb") as f:
        return np.load(f)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    task = paper_task()
    rng = np.random.default_rng(args.seed)
    reference, barrier = _load("reference_controller.npy"), _load("barrier_controller.npy")
    both = evaluate(np.stack([reference, barrier]), task)
    for label, i in (("reference", 0), ("barrier", 1)):
        print(
            f"{label:10s} fitness {both.fitness[i]:.4f}  dEnd {both.d_end[i]:.2f}  "
            f"max y {both.max_y[i]:.2f}"
        )
    base = both.fitness[1]
    print(f"\nperturbations of the barrier controller ({args.samples} each):")
    print("sigma  better  past-barrier  best-fitness-past  best-fitness")
    for sigma in (0.05, 0.1, 0.3, 1.0):
        genomes = barrier + rng.normal(0.0, sigma, size=(args.samples, barrier.size))
        b = evaluate(genomes, task)
        past = b.max_y > task.cleared_y
        best_past = b.fitness[past].max() if past.any() else float("nan")
        print(
            f"{sigma:5.2f}  {np.mean(b.fitness > base):6.3f}  {past.mean():12.3f}  "
            f"{best_past:17.4f}  {b.fitness.max():.4f}"
        )
    b = evaluate(random_genomes(rng, args.samples), task)
    past = b.max_y > task.cleared_y
    print(
        f"\nrandom controllers: past barrier {past.mean():.3f}, best fitness "
        f"{b.fitness.max():.4f}, mean displacement "
        f"{np.linalg.norm(b.position_end - np.array(task.start), axis=1).mean():.2f}"
    )


if __name__ == "__main__":
    main()
