"""What selection that sees new starts costs: one trial with and without fresh starts.

    python benchmarks/bench_fresh_starts.py [--world v2] [--generations 20] [--json]

Runs the same FS trial (the paper's population and T, in ``--world``) side by side in
one run: from the exact start (the paper's), and with fresh starts (``Task.fresh_starts``,
0.5 degrees) for K = 1 and K = 4 starts per evaluation, every generation, and K = 1 every
10 generations. Prints each one's simulations, CPU seconds and their ratio to the exact
start's: under fresh starts every member alive is re-run at each new epoch, so a
generation simulates the whole population K times instead of its newcomers once.
"""

from __future__ import annotations

import argparse
import json
import time

from prefevo.cli.argtypes import positive_int
from prefevo.config import trial_config
from prefevo.run.lockstep import run_trial
from prefevo.world import WORLDS, world_named

SETTINGS = {
    "exact start": {},
    "fresh, K = 1": {"evaluation_starts": 1, "fresh_starts": True},
    "fresh, K = 4": {"evaluation_starts": 4, "fresh_starts": True},
    "fresh every 10, K = 1": {"evaluation_starts": 1, "fresh_starts": True, "fresh_every": 10},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", choices=list(WORLDS), default="v2")
    parser.add_argument("--generations", type=positive_int, default=20)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    world = world_named(args.world)
    rows = {}
    for label, task in SETTINGS.items():
        noise = {"start_noise_deg": 0.5} if task else {}
        config = trial_config(
            {
                "variant": "fs",
                "world": args.world,
                "seed": 1,
                "generations": args.generations,
                "task": {**world.task.model_dump(mode="json"), **noise, **task},
            }
        )
        cpu = time.process_time()
        result = run_trial(config)
        rows[label] = {
            "simulations": result.records[-1].evaluations,
            "cpu_seconds": time.process_time() - cpu,
        }
    base = rows["exact start"]
    for row in rows.values():
        row["cpu_ratio"] = row["cpu_seconds"] / base["cpu_seconds"]
        row["simulation_ratio"] = row["simulations"] / base["simulations"]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"FS, world {args.world}, {args.generations} generations, population 30, one thread")
    for label, row in rows.items():
        print(
            f"  {label:24s} {row['simulations']:6d} simulations ({row['simulation_ratio']:4.1f}x)"
            f"  {row['cpu_seconds']:6.1f} CPU s ({row['cpu_ratio']:4.1f}x)"
        )


if __name__ == "__main__":
    main()
