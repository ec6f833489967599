"""Why a calibration's populations lose the robots that reach the light.

Re-simulates the population snapshots of a `prefevo calibrate` database (every 5th
generation, from ``--from`` on) and, for every member that ends within ``--near`` m
of the light, says where eq. 1 ranks it in its population and how far it was from
the barrier's edge at T/2 (what FS-PPL's score rewards, eq. 8), beside the
population's fittest member.

Usage: ``python scripts/lost_at_the_light.py calibration.db NAME [--from 500] [--near 1.0]``
"""

from __future__ import annotations

import argparse

import numpy as np

from prefevo.config import stored_trial_config
from prefevo.robot.evaluate import evaluate
from prefevo.store import Store


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("database")
    parser.add_argument("experiment")
    parser.add_argument("--from", dest="start", type=int, default=500)
    parser.add_argument("--near", type=float, default=1.0)
    args = parser.parse_args()
    found: dict[str, list[tuple[float, float, float, float, float]]] = {}
    with Store(args.database, readonly=True) as store:
        for row in store.trials(args.experiment):
            config = stored_trial_config(row.config_json)
            world_task, robot = config.task, config.robot
            arm = row.variant if row.user_model is None else f"{row.variant} ({row.user_model})"
            for snapshot in store.snapshots(row.id):
                if snapshot["generation"] < args.start:
                    continue
                b = evaluate(snapshot["genomes"], world_task, robot)
                near = np.flatnonzero(b.d_end < args.near)
                if near.size == 0:
                    continue
                fittest = int(np.argmax(b.fitness))
                ranks = (-b.fitness).argsort().argsort()  # 0: the fittest
                for i in near:
                    found.setdefault(arm, []).append(
                        (
                            float(ranks[i]) / (len(b.fitness) - 1),
                            float(b.fitness[fittest] - b.fitness[i]),
                            float(b.d_edge[i]),
                            float(b.d_edge[fittest]),
                            float(b.d_end[fittest]),
                        )
                    )
    for arm, rows in sorted(found.items()):
        data = np.array(rows)
        print(
            f"{arm}: {len(rows)} members within {args.near:g} m of the light in the snapshots; "
            f"their eq. 1 rank (0 fittest, 1 least fit) median {np.median(data[:, 0]):.2f}, "
            f"fittest's eq. 1 lead over them median {np.median(data[:, 1]):.4f}; "
            f"their dEdge median {np.median(data[:, 2]):.2f} vs the fittest's "
            f"{np.median(data[:, 3]):.2f} (fittest's dEnd median {np.median(data[:, 4]):.2f})"
        )


if __name__ == "__main__":
    main()
