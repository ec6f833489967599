"""Trials per hour of an experiment grid: one trial per worker against lockstep groups.

    python benchmarks/bench_experiment.py [--trials 4] [--generations 30] [--json]

Runs the same small grid (FS and FS-PPL with the paper's model, ``--trials``
replicates each, the paper's population and T) twice in one run, each into a fresh
database with the experiment driver on every core:

* ``old``: one trial per worker process at a time (``--lockstep 1``) on the numpy
  step loop (``PREFEVO_NUMBA=0``), as experiments ran before this change;
* ``kernel``: one trial per worker, on the compiled step (what the kernel alone buys);
* ``lockstep``: each worker steps a group of trials together on the compiled step,
  simulating all their new robots in one call (the default grouping).

All must store identical results (checked). Prints trials per hour of each, the
ratios, and the share of each trial's wall time spent outside simulation
(user-model training, AFPO, storing), read from the trials' own accounts.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from prefevo.robot.evaluate import default_threads
from prefevo.run.driver import run_experiment
from prefevo.run.experiment import experiment_from_dict
from prefevo.store import Store


def grid(trials: int, generations: int) -> dict:
    return {
        "name": "bench",
        "seed": 5,
        "variants": ["fs", "fs-ppl"],
        "user_models": ["mlp"],
        "trials": trials,
        "generations": generations,
        "chunk": generations,
    }


def run(
    config: dict, folder: Path, label: str, workers: int, lockstep: int | None, numba: bool
) -> dict:
    path = folder / f"{label}.db"
    os.environ["PREFEVO_NUMBA"] = "1" if numba else "0"  # the spawned workers read it
    start = time.perf_counter()
    with Store(path) as store:
        run_experiment(experiment_from_dict(config), store, workers=workers, lockstep=lockstep)
        wall = time.perf_counter() - start
        rows = store.trials("bench")
        summaries = [store.result(r.id)["summary"] for r in rows]
        results = [(r.grid_index, bytes(store.result(r.id)["final_genomes"])) for r in rows]
    trial_wall = sum(s["wall_seconds"] for s in summaries)
    simulating = sum(s.get("simulation_seconds", 0.0) for s in summaries)
    return {
        "wall_s": wall,
        "trials": len(rows),
        "trials_per_hour": len(rows) * 3600.0 / wall,
        "outside_simulation_share": 1.0 - simulating / trial_wall,
        "results": results,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=4, help="replicates per variant")
    parser.add_argument("--generations", type=int, default=30)
    parser.add_argument("--workers", type=int, default=default_threads())
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    config = grid(args.trials, args.generations)
    with tempfile.TemporaryDirectory() as folder:
        old = run(config, Path(folder), "old", args.workers, lockstep=1, numba=False)
        kernel = run(config, Path(folder), "kernel", args.workers, lockstep=1, numba=True)
        new = run(config, Path(folder), "lockstep", args.workers, lockstep=None, numba=True)
    if not old.pop("results") == kernel.pop("results") == new.pop("results"):
        raise SystemExit("the runs stored different results: the engine or lockstep is not exact")
    out = {
        "trials": old["trials"],
        "generations": args.generations,
        "workers": args.workers,
        "wall_s_old": old["wall_s"],
        "wall_s_kernel": kernel["wall_s"],
        "wall_s_lockstep": new["wall_s"],
        "trials_per_hour_old": old["trials_per_hour"],
        "trials_per_hour_kernel": kernel["trials_per_hour"],
        "trials_per_hour_lockstep": new["trials_per_hour"],
        "ratio": new["trials_per_hour"] / old["trials_per_hour"],
        "ratio_lockstep_vs_kernel": new["trials_per_hour"] / kernel["trials_per_hour"],
        "outside_simulation_share_old": old["outside_simulation_share"],
        "outside_simulation_share_lockstep": new["outside_simulation_share"],
        "identical_results": True,
    }
    if args.json:
        print(json.dumps(out, sort_keys=True))
    else:
        for key, value in out.items():
            print(f"{key:36s} {value:,.3f}" if isinstance(value, float) else f"{key:36s} {value}")


if __name__ == "__main__":
    main()
