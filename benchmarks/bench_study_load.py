"""Response times of `prefevo study` with many participants answering at once.

    python benchmarks/bench_study_load.py [--participants 20] [--generations 3]
        [--population 8] [--steps 100] [--query-interval 2]
        [--work in-process|pool|both] [--json]

Starts `prefevo study` on a study of two conditions (PPL and FS-PPL with the 6-3-1
network, world v1, the given trial size) in a fresh store, on a free port, in a
process of its own; then as many scripted participants as asked answer through HTTP
from this process, a thread and an httpx client each, doing what a participant's
page does (prefevo.web.study.load: the study link, consent, the page, polling
/api/state every 0.2 s and the banner's /study/me.json, each pair answered at once)
until their trials have run their generations. Prints the requests, the failures and
the p50, p95 and slowest response overall and per endpoint. The defaults are the
load test's (tests/test_web_load.py), whose server runs in the test's own process.

``--work``: where the server runs the trials' simulations and fits
(prefevo.run.offload): ``pool``, its worker processes (the default of ``prefevo
study``), ``in-process``, its own threads (``--workers 0``, as before the pool), or
``both``, one after the other in this one run, each in a fresh store, with a table of
the two side by side at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

from prefevo.web.study.load import run_participants, summary


def study_toml(participants: int, generations: int, population: int, interval: int, steps: int):
    conditions = ""
    for name, variant in (("ppl-mlp", "ppl"), ("fs-ppl-mlp", "fs-ppl")):
        share = participants // 2 if variant == "ppl" else participants - participants // 2
        conditions += f"""
[[conditions]]
name = "{name}"
variant = "{variant}"
user_model = "mlp"
world = "v1"
generations = {generations}
population = {population}
query_interval = {interval}
participants = {share}
"""
    return f"""name = "load"
seed = 1
consent = "A load test: nothing here is a person."
instructions = "Answer at once."
completion_code = "LOADDONE"

[trial]
train_after_round = 20
train_burst = 5

[trial.task]
steps = {steps}
{conditions}"""


def start_server(folder: Path, toml: str, work: str) -> tuple[subprocess.Popen, str]:
    study = folder / "load.toml"
    study.write_text(toml, encoding="utf-8")
    command = [
        sys.executable,
        "-m",
        "prefevo",
        "study",
        str(study),
        "--db",
        str(folder / "load.db"),
        *(["--workers", "0"] if work == "in-process" else []),
    ]
    server = subprocess.Popen(
        [*command, "--port", "0"], stdout=subprocess.PIPE, text=True, env=os.environ.copy()
    )
    assert server.stdout is not None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = server.stdout.readline()
        if not line:
            break
        found = re.search(r"(http://[^/\s]+)/study\s*$", line)
        if found:
            return server, found.group(1)
    server.kill()
    raise SystemExit("prefevo study did not print its study link")


def measure(args: argparse.Namespace, work: str) -> dict[str, Any]:
    """One run of the study, its server's work ``work``: the figures of its requests."""
    toml = study_toml(
        args.participants, args.generations, args.population, args.query_interval, args.steps
    )
    with tempfile.TemporaryDirectory() as folder:
        server, base = start_server(Path(folder), toml, work)
        clients = [httpx.Client(base_url=base, timeout=60.0) for _ in range(args.participants)]
        try:
            started = time.perf_counter()
            people = run_participants(clients, deadline_seconds=600)
            wall = time.perf_counter() - started
        finally:
            for client in clients:
                client.close()
            server.send_signal(signal.SIGINT)
            try:
                server.wait(30)
            except subprocess.TimeoutExpired:
                server.kill()
    figures = summary(people)
    figures["work"] = work
    figures["errors"] = [p.error for p in people if p.error]
    figures["wall_seconds"] = wall
    return figures


def ms(seconds: float) -> str:
    return f"{seconds * 1000:.0f} ms"


def report(args: argparse.Namespace, figures: dict[str, Any]) -> None:
    overall = figures["all"]
    print(
        f"work {figures['work']}: {args.participants} participants at once, "
        f"{figures['requests']} requests, {figures['failed']} failed, "
        f"{figures['answers']} answers, {figures['wall_seconds']:.1f} s"
    )
    print(
        f"response: p50 {ms(overall['p50'])}, p95 {ms(overall['p95'])}, "
        f"slowest {ms(overall['max'])}"
    )
    for name, row in figures.items():
        if isinstance(row, dict) and name != "all":
            print(
                f"  {name:<22} n {row['n']:>5}  p50 {row['p50'] * 1000:>6.0f} ms  "
                f"p95 {row['p95'] * 1000:>6.0f} ms  max {row['max'] * 1000:>6.0f} ms"
            )
    for error in figures["errors"]:
        print(f"  error: {error}")


def side_by_side(runs: list[dict[str, Any]]) -> None:
    """All requests and GET /api/scene, each run a column."""
    print()
    print(f"{'':<24}" + "".join(f"{run['work']:>20}" for run in runs))
    print(f"{'requests':<24}" + "".join(f"{run['requests']:>20}" for run in runs))
    for name in ("all", "GET /api/scene", "GET /api/state", "POST /api/answer"):
        for key, label in (("p50", "p50"), ("p95", "p95"), ("max", "worst")):
            cells = "".join(f"{ms(run[name][key]):>20}" for run in runs if name in run)
            print(f"{name + ' ' + label:<24}{cells}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument("--generations", type=int, default=3)
    parser.add_argument("--population", type=int, default=8)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--query-interval", type=int, default=2)
    parser.add_argument(
        "--work",
        choices=("pool", "in-process", "both"),
        default="pool",
        help="where the server simulates and trains: its worker processes, its own "
        "threads, or both in turn (default: pool)",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    works = ["in-process", "pool"] if args.work == "both" else [args.work]
    runs = [measure(args, work) for work in works]
    failed = any(run["errors"] for run in runs)
    if args.json:
        print(json.dumps(runs if len(runs) > 1 else runs[0], indent=2))
        return 1 if failed else 0
    for run in runs:
        report(args, run)
    if len(runs) > 1:
        side_by_side(runs)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
