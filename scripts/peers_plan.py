"""What the peers' table (docs/measurements/peers.md) still lacks, and the one command
that runs a row on towards it.

Every row of the peers' table (``prefevo.analysis.report.peers.ROWS``) made on this
project's engine is an experiment file with a compact store (committed) and a full one
(checkpoints and snapshots; made here, never committed). A row's planned seeds: 20 on
v2, 10 for the rows at four times the runs; on v2-half27 with four fresh starts, 20 for
FS (the yardstick) and 10 for the others, taken to 20 where their first ten differ from
FS's first ten at p < 0.1 (two-sided Mann-Whitney of the held-out mean dEnd). The grid's
rows (another engine, complete) are not planned here.

    python scripts/peers_plan.py                      # each row: planned, stored, CPU left
    python scripts/peers_plan.py --run v2-novelty-4x  # run it on to its plan, then ingest
    python scripts/peers_plan.py --ingest v2-novelty-4x

``--run ROW`` extends the row's full store (a copy of the compact store where there is
none yet) with ``prefevo experiment FILE --out FULL --trials PLANNED``, which resumes
where it stopped; then ``--ingest``: the held-out outcomes of its finished trials are
computed into the full store and the compact store is exported from it (``prefevo
export --format store``, then ``prefevo compact``, as results/ is committed). Stopped at
any point, the same command goes on.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

from prefevo.analysis.report.arms import rows_of
from prefevo.analysis.report.held_out import StoreSaver
from prefevo.analysis.report.peers import ROWS
from prefevo.analysis.report.stats import compare
from prefevo.store import Store, StoreError

ROOT = Path(__file__).resolve().parents[1]
PLANNED_V2, PLANNED_LONG, PLANNED_FIRST, PLANNED_MORE = 20, 10, 10, 20
MORE_BELOW_P = 0.1


@dataclass(frozen=True)
class Row:
    """One planned row: its arm in the stores and where its files are."""

    name: str
    """What ``--run`` and ``--ingest`` take: the experiment file's name."""
    group: str
    arm: str
    experiment_file: Path
    compact: Path
    full: Path

    @property
    def experiment(self) -> str:
        return self.arm.split("/")[0]


def planned_rows() -> list[Row]:
    """The table's rows made on this engine, in its order."""
    rows = []
    for group, _, arm in ROWS:
        experiment = arm.split("/")[0]
        if experiment.startswith("peers-"):
            name = experiment.removeprefix("peers-")
            file, compact = f"experiments/peers/{name}.toml", f"results/peers/{name}.db"
        elif experiment == "search-v2-half27-cmaes-k4-fs":
            name = experiment
            file, compact = (
                "experiments/search/v2-half27-cmaes-k4-fs.toml",
                "results/search-k4/fs.db",
            )
        else:
            continue  # the grid's rows: another engine, complete
        rows.append(
            Row(name, group, arm, ROOT / file, ROOT / compact, ROOT / f"{experiment}-full.db")
        )
    return rows


def done_trials(path: Path, experiment: str) -> int:
    """The finished trials of ``experiment`` in the store at ``path`` (0: no store)."""
    if not path.is_file():
        return 0
    with Store(path, readonly=True) as store:
        return sum(row.status == "done" for row in store.trials(experiment))


def cpu_a_trial(path: Path, experiment: str) -> float | None:
    if not path.is_file():
        return None
    with Store(path, readonly=True) as store:
        cpu = sorted(
            float(r["cpu_seconds"])
            for r in store.query(
                "SELECT cpu_seconds FROM trials WHERE experiment = ? AND status = 'done' "
                "AND cpu_seconds IS NOT NULL",
                (experiment,),
            )
        )
    return statistics.median(cpu) if cpu else None


def evaluations(row: Row) -> int | None:
    """The row's budget of simulated runs a trial (``[trial] evaluations``), if it has one."""
    with row.experiment_file.open("rb") as file:
        return tomllib.load(file).get("trial", {}).get("evaluations")


def cpu_estimate(row: Row, rows: list[Row]) -> tuple[float | None, bool]:
    """The row's CPU a trial as measured, else estimated from its group's FS row by the
    runs a trial (True: an estimate)."""
    measured = cpu_a_trial(row.compact, row.experiment) or cpu_a_trial(row.full, row.experiment)
    if measured is not None:
        return measured, False
    fs = next(r for r in rows if r.group == row.group)
    base = cpu_a_trial(fs.compact, fs.experiment)
    if base is None:
        return None, True
    runs, fs_runs = evaluations(row), evaluations(fs) or stored_runs(fs)
    return (base * runs / fs_runs if runs and fs_runs else base), True


def stored_runs(row: Row) -> float | None:
    """The median simulated runs a finished trial of the row's compact store ran."""
    if not row.compact.is_file():
        return None
    with Store(row.compact, readonly=True) as store:
        runs = [
            float(r["runs"])
            for r in store.query(
                "SELECT MAX(g.evaluations) AS runs FROM generations g JOIN trials t "
                "ON t.id = g.trial_id WHERE t.experiment = ? AND t.status = 'done' "
                "GROUP BY g.trial_id",
                (row.experiment,),
            )
            if r["runs"] is not None
        ]
    return statistics.median(runs) if runs else None


def held_out_first(row: Row, count: int) -> list[float]:
    """The held-out mean dEnd of the row's first ``count`` finished trials, by replicate
    (outcomes the compact store lacks are computed into it, as peers_table.py does)."""
    if not row.compact.is_file():
        return []
    saver = StoreSaver(row.compact)
    with saver, Store(row.compact, readonly=True) as store:
        trials = rows_of(store, [row.experiment], saver).get(row.arm, [])
    return [t["held_out_mean_d_end"] for t in trials[:count]]


def planned(row: Row, rows: list[Row]) -> int:
    """The row's planned seeds (the module docstring's rule)."""
    if row.group == "v2":
        return PLANNED_LONG if row.name.endswith("-4x") else PLANNED_V2
    fs = next(r for r in rows if r.group == row.group)
    if row is fs:
        return PLANNED_MORE
    first, baseline = held_out_first(row, PLANNED_FIRST), held_out_first(fs, PLANNED_FIRST)
    if len(first) < PLANNED_FIRST or len(baseline) < PLANNED_FIRST:
        return PLANNED_FIRST
    test = compare(fs.arm, baseline, row.arm, first)
    return PLANNED_MORE if test.p < MORE_BELOW_P else PLANNED_FIRST


def status(rows: list[Row]) -> None:
    print("| row | group | planned | compact store | full store | CPU a trial | CPU left |")
    print("|---|---|---|---|---|---|---|")
    total = 0.0
    for row in rows:
        plan = planned(row, rows)
        compact = done_trials(row.compact, row.experiment)
        full = done_trials(row.full, row.experiment)
        cpu, estimated = cpu_estimate(row, rows)
        left = max(0, plan - max(compact, full))
        cost = None if cpu is None else left * cpu
        total += cost or 0.0
        about = "~" if estimated else ""
        full_text = full if row.full.is_file() else "-"
        cpu_text = "-" if cpu is None else f"{about}{cpu:.0f} s"
        left_text = "none" if not left else "-" if cost is None else f"{about}{cost / 3600:.1f} h"
        print(
            f"| {row.name} | {row.group} | {plan} | {compact} | {full_text} | {cpu_text} "
            f"| {left_text} |"
        )
    print(f"\nCPU left: {total / 3600:.1f} h (~: estimated from the group's FS row, by runs)")


def run(row: Row, rows: list[Row], workers: int) -> int:
    plan = planned(row, rows)
    if not row.full.is_file() and row.compact.is_file():
        shutil.copy(row.compact, row.full)  # a compact store resumes: no checkpoints lost
    command = [sys.executable, "-m", "prefevo", "experiment", str(row.experiment_file)]
    command += ["--out", str(row.full), "--trials", str(plan), "--workers", str(workers)]
    print("peers_plan:", " ".join(command[2:]), flush=True)
    done = subprocess.run(command, cwd=ROOT, check=False)
    if done.returncode != 0:
        return done.returncode
    return ingest(row)


def ingest(row: Row) -> int:
    if not row.full.is_file():
        sys.stderr.write(f"peers_plan: error: {row.name}: no full store at {row.full}\n")
        return 2
    saver = StoreSaver(row.full)
    with saver, Store(row.full, readonly=True) as store:
        rows_of(store, [row.experiment], saver)  # the held-out outcomes, kept in the store
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, "-m", "prefevo", "export", str(row.full), "--format", "store"]
        done = subprocess.run([*command, "--out", folder], cwd=ROOT, check=False)
        if done.returncode != 0:
            return done.returncode
        (exported,) = Path(folder).glob("*.db")
        command = [sys.executable, "-m", "prefevo", "compact", str(exported)]
        done = subprocess.run(command, cwd=ROOT, check=False)
        if done.returncode != 0:
            return done.returncode
        row.compact.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(exported, row.compact)
    count = done_trials(row.compact, row.experiment)
    print(f"peers_plan: {row.compact.relative_to(ROOT)}: {count} finished trials of {row.arm}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    action = parser.add_mutually_exclusive_group()
    action.add_argument("--run", metavar="ROW", help="run a row on to its plan, then ingest it")
    action.add_argument("--ingest", metavar="ROW", help="a row's full store into its compact one")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (--run)")
    args = parser.parse_args()
    rows = planned_rows()
    names = {row.name: row for row in rows}
    chosen = args.run or args.ingest
    if chosen is not None and chosen not in names:
        parser.error(f"unknown row {chosen!r}; the rows: {', '.join(names)}")
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    try:
        if args.run:
            return run(names[args.run], rows, args.workers)
        if args.ingest:
            return ingest(names[args.ingest])
        status(rows)
    except StoreError as error:
        sys.stderr.write(f"peers_plan: error: {error}\n")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
