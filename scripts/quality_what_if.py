"""What-if: would another quality keep the robots that reach the light?

A calibration's populations find robots that end at the light and lose them
(docs/measurements/budget.md): eq. 1 ranks them just below a fittest
member that ends elsewhere. This script replays stored population snapshots of a
`prefevo calibrate` database one control step at a time (prefevo.robot.episodes,
bit-identical to the evaluation: the replayed eq. 1 is checked against it), keeps
every step's eq. 1 term, and ranks each population under other qualities computed
from the same walks:

* ``eq1``: eq. 1 over t = 1..T, as the search uses it;
* ``eq1-second-half``: eq. 1's form over t = T/2+1..T only (the paper's own account of
  FS-PPL: "the fitness function will favor those that get closer to the target object
  in the latter half of the evaluation period");
* ``eq1-last-quarter``: over t = 3T/4+1..T;
* ``final``: eq. 1's form on the readings at t = T alone;
* ``-dEnd``: perfect knowledge of the goal (an upper bound, not a sensor quality).

The qualities change no walk: each member does what it did, so the question is only
how each would rank it. For every member within ``--near`` m of the light at T, it
prints the median rank (0 the best of its population, 1 the worst) under each
quality, and for each quality the share of populations with such a member whose
best member is one of them (what keeps the light: AFPO drops a young member that
does not beat the old ones' quality within a generation or two).

Usage: ``python scripts/quality_what_if.py calibration.db NAME [--from 100] [--every 10]``
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from prefevo.config import stored_trial_config
from prefevo.robot.controller import motor_outputs
from prefevo.robot.episodes import Episodes
from prefevo.robot.evaluate import evaluate
from prefevo.store import Store

QUALITIES = ("eq1", "eq1-second-half", "eq1-last-quarter", "final", "-dEnd")


def walk_qualities(episodes: Episodes, genomes: np.ndarray) -> dict[str, np.ndarray]:
    """Each quality of each genome's walk, higher is better (``-dEnd`` holds -dEnd)."""
    steps = episodes.task.steps
    weights = genomes.reshape(len(genomes), 4, 10)
    inputs = episodes.reset()
    terms = np.empty((steps, len(genomes)))
    for t in range(steps):
        terms[t] = episodes.step(motor_outputs(weights, inputs))
        inputs = episodes.inputs
    d_end = episodes.d_end()

    def form(error_sum: np.ndarray, count: int) -> np.ndarray:
        return 1.0 / (1.0 + error_sum / (5.0 * count))  # eq. 1's form

    half, quarter = steps // 2, (3 * steps) // 4
    qualities = {
        "eq1": episodes.fitness(),
        "eq1-second-half": form(terms[half:].sum(axis=0), steps - half),
        "eq1-last-quarter": form(terms[quarter:].sum(axis=0), steps - quarter),
        "final": form(terms[-1], 1),
        "-dEnd": -d_end,
    }
    return qualities


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("database")
    parser.add_argument("experiment")
    parser.add_argument("--from", dest="start", type=int, default=100)
    parser.add_argument("--every", type=int, default=10, help="use every k-th stored snapshot")
    parser.add_argument("--near", type=float, default=1.0)
    args = parser.parse_args()
    ranks: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    kept: dict[str, dict[str, list[bool]]] = defaultdict(lambda: defaultdict(list))
    populations: dict[str, int] = defaultdict(int)
    checked = False
    with Store(args.database, readonly=True) as store:
        for row in store.trials(args.experiment):
            config = stored_trial_config(row.config_json)
            arm = row.variant if row.user_model is None else f"{row.variant} ({row.user_model})"
            snapshots = [s for s in store.snapshots(row.id) if s["generation"] >= args.start]
            episodes: Episodes | None = None
            for snapshot in snapshots[:: args.every]:
                genomes = snapshot["genomes"]
                if episodes is None or episodes.n != len(genomes):
                    episodes = Episodes(config.task, config.robot, n=len(genomes), threads=2)
                qualities = walk_qualities(episodes, genomes)
                if not checked:  # the replay is the evaluation, bit for bit
                    direct = evaluate(genomes, config.task, config.robot)
                    assert np.array_equal(direct.fitness, qualities["eq1"]), "replay differs"
                    checked = True
                populations[arm] += 1
                near = np.flatnonzero(-qualities["-dEnd"] < args.near)
                if near.size == 0:
                    continue
                for name, values in qualities.items():
                    order = (-values).argsort(kind="stable").argsort()  # 0: the best
                    ranks[arm][name].extend(order[near] / (len(values) - 1))
                    kept[arm][name].append(bool(np.argmax(values) in set(near.tolist())))
    for arm in sorted(populations):
        with_near = len(kept[arm]["eq1"]) if arm in kept else 0
        print(
            f"{arm}: {populations[arm]} populations replayed, {with_near} with a member "
            f"within {args.near:g} m of the light "
            f"({len(ranks[arm]['eq1'])} members)"
        )
        if not with_near:
            continue
        for name in QUALITIES:
            print(
                f"  {name:18s} median rank of those members {np.median(ranks[arm][name]):.2f}; "
                f"best member is one of them in {np.mean(kept[arm][name]):.0%} of populations"
            )


if __name__ == "__main__":
    main()
