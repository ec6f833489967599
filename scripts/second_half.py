"""How the final best robots spend the walk's second half: far enough, the right way?

For every finished trial of the experiments named, the final population is
re-simulated with its torso's track, and for the member nearest the light at T (the
trial's best dEnd) the script prints where it is at T/2 (dEdge, and how far the
light is from there), how far it walks in each half (the straight displacement and
the track's length), and how much of the second half's displacement goes towards
the light (the displacement projected on the direction from the T/2 place to the
light). A robot at the edge at T/2 still has 5.41 m to the light in v1's geometry,
as far as from the start to the edge: where the second half's track is as long as
the first's but its projection small, the robot walks fast enough and fails to
turn; where the track itself is short, it is too slow.

Usage: ``python scripts/second_half.py calibration.db EXPERIMENT [EXPERIMENT ...]``
"""

from __future__ import annotations

import argparse

import numpy as np

from prefevo.config import stored_trial_config
from prefevo.robot.evaluate import evaluate
from prefevo.store import Store

TRACK_POINTS = 40
"""Poses recorded per walk, for the track's length."""


def length(points: np.ndarray) -> float:
    """The length of a track of (x, y) points."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("database")
    parser.add_argument("experiments", nargs="+")
    args = parser.parse_args()
    header = (
        "trial  variant  user_model  dEdge  light@T/2  1st: disp  track  2nd: disp  track"
        "  toward  dEnd"
    )
    with Store(args.database, readonly=True) as store:
        for experiment in args.experiments:
            print(f"{experiment}\n{header}")
            towards = []
            for row in store.trials(experiment):
                if row.status != "done":
                    continue
                config = stored_trial_config(row.config_json)
                task = config.task
                every = task.steps // TRACK_POINTS
                genomes = store.result(row.id)["final_genomes"]
                b = evaluate(genomes, task, config.robot, pose_every=every)
                best = int(np.argmin(b.d_end))
                assert b.poses is not None
                track = b.poses[best, :, 0, :2]  # the torso's (x, y) every `every` steps
                half = task.half_step // every
                first, second = track[: half + 1], track[half:]
                light = np.asarray(task.target)
                to_light = light - track[half]
                remaining = float(np.linalg.norm(to_light))
                step = second[-1] - second[0]
                toward = float(step @ to_light / remaining) if remaining > 0 else 0.0
                towards.append(toward)

                print(
                    f"{row.id:<5d}  {row.variant:7s}  "
                    f"{row.user_model or '-':10s}  {b.d_edge[best]:5.2f}  {remaining:9.2f}  "
                    f"{np.linalg.norm(first[-1] - first[0]):9.2f}  {length(first):5.2f}  "
                    f"{np.linalg.norm(step):9.2f}  {length(second):5.2f}  {toward:6.2f}  "
                    f"{b.d_end[best]:4.2f}"
                )
            if towards:
                print(
                    f"median walked towards the light in the 2nd half: {np.median(towards):.2f} m"
                )


if __name__ == "__main__":
    main()
