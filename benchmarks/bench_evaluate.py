"""Throughput and memory of batched evaluation, measured side by side in one run.

    python benchmarks/bench_evaluate.py [--population 30] [--repeats 5]

Prints robot-steps per second of `evaluate` (batched), of a bare `mj_step` loop and
of a naive per-robot Python loop with the same controller, their ratios, the ceiling
(`mujoco.rollout` replaying the engine's motor commands in C on the same threads) and
the engine's share of it at 16 robots, at a lockstep batch of 256 and at 128 robots on
one thread, and the extra resident memory of evaluating the population (without
poses), measured in a fresh subprocess.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from prefevo.robot.bench import run_benchmark
from prefevo.world import world_named

_MEMORY_PROBE = """
import numpy as np
from prefevo.robot.evaluate import evaluate
from prefevo.robot.controller import random_genomes
from prefevo.robot.model import build_model
from prefevo.task import paper_task
task = paper_task()
build_model(task)
evaluate(random_genomes(np.random.default_rng(0), 1), task.model_copy(update={"steps": 2}))
def rss_kb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
before = rss_kb()
behaviors = evaluate(random_genomes(np.random.default_rng(1), POPULATION), task)
after = rss_kb()
print((after - before) / 1024.0)
"""


def extra_memory_mb(population: int) -> float:
    code = _MEMORY_PROBE.replace("POPULATION", str(population))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--population", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    v2 = world_named("v2")
    result = run_benchmark(
        population=args.population, repeats=args.repeats, sensing_world=(v2.task, v2.robot)
    )
    result["extra_memory_mb"] = extra_memory_mb(args.population)
    if args.json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        print(f"{key:32s} {value:,.2f}" if isinstance(value, float) else f"{key:32s} {value}")


if __name__ == "__main__":
    main()
