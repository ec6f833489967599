"""The rows of docs/measurements/search.md: each arm of each experiment in a results
store, trial by trial, judged where selection never looked.

An arm is one cell of one experiment (its variant and user model). For each trial:
its final best robot from the 20 held-out starts (mean dEnd and the starts that end
within 1 m of the light; computed and kept in the store where it lacks them), its
best dEnd from its own start, the generation its user stopped answering and its CPU
time. For each arm: the median held-out mean dEnd, the trials that reach the light
robustly (from >= 80 % of the held-out starts), and a two-sided Mann-Whitney test of
its held-out mean dEnd against a baseline arm (``--against``; default: the FS arm of
the same experiment, where it has one). Arms of different experiments compare
because an experiment's trial seeds depend on the experiment's seed and the trial's
place only: files with the same seed share their trials' seeds arm by arm.

    python scripts/search_rows.py search.db
    python scripts/search_rows.py search.db --against search-v2-half27-cmaes-k1/fs --json
    python scripts/search_rows.py results/search.db k4.db --against search-v2-half27-cmaes-k4/fs

``--probe NAME FILE...`` adds the arm ``probe/NAME``: searches run outside the trial by
``scripts/find_reference.py --record`` (one JSON file a seed), each judged by CMA-ES's
final mean from the same 20 held-out starts, so that they compare with the stored arms:

    python scripts/search_rows.py results/search-k4/fs.db \
        --against search-v2-half27-cmaes-k4-fs/fs \
        --probe handover results/probes/handover/seed-*.json

``--first EXPERIMENT/ARM=N`` judges an arm by its first N replicates only: the arm as
it stood when a section was measured against it (search.md's sections were measured
against FS's first ten seeds, before its store held twenty).

The arms and their summaries are :mod:`prefevo.analysis.report.arms`'s (the peers' table
reads them too); this script adds the probes, ``--first`` and the table it prints.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from prefevo.analysis.report.arms import rows_of, summary
from prefevo.analysis.report.held_out import StoreSaver
from prefevo.run.robustness import ROBUST_SHARE, ROBUST_STARTS
from prefevo.store import Store, StoreError


def probe_trials(files: list[Path]) -> list[dict[str, Any]]:
    """The trials of a probe arm: find_reference.py's records, by seed; ValueError
    naming the file that is not one."""
    trials = []
    for path in files:
        try:
            record = json.loads(path.read_text())
            final, seed = record["final"], int(record["seed"])
            mean_d_end, at_light = float(final["mean_d_end"]), int(final["at_light"])
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise ValueError(f"{path}: not a find_reference.py --record file ({error})") from None
        trials.append(
            {
                "replicate": seed,
                "seed": seed,
                "held_out_mean_d_end": mean_d_end,
                "held_out_at_light": at_light,
                "robust": at_light >= ROBUST_SHARE * ROBUST_STARTS,
                "exact_start_d_end": None,
                "user_stopped_at": None,
                "cpu_seconds": record.get("cpu_seconds"),
                "checks": record.get("checks", []),
            }
        )
    return sorted(trials, key=lambda t: t["seed"])


def _numbers(values: list[Any], digits: int = 2) -> str:
    return ", ".join("-" if v is None else f"{v:.{digits}f}" for v in values)


def _metres(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f} m"


def _seconds(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f} s"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "stores", type=Path, nargs="+", metavar="STORE", help="results stores (full or compact)"
    )
    parser.add_argument("--experiment", action="append", help="only these (repeatable)")
    parser.add_argument("--against", metavar="EXPERIMENT/ARM", help="the baseline arm")
    parser.add_argument(
        "--probe",
        action="append",
        default=[],
        nargs="+",
        metavar="NAME FILE",
        help="an arm of find_reference.py --record files: its name, then the files "
        "(repeatable; after the stores, since it takes every name up to the next option)",
    )
    parser.add_argument(
        "--first",
        action="append",
        default=[],
        metavar="EXPERIMENT/ARM=N",
        help="judge this arm by its first N replicates only (repeatable)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    first: dict[str, int] = {}
    for given in args.first:
        arm, _, count = given.rpartition("=")
        if not arm or not count.isdigit() or int(count) < 1:
            parser.error(f"--first {given}: give EXPERIMENT/ARM=N with N a whole number >= 1")
        first[arm] = int(count)
    probes: dict[str, list[Path]] = {}
    for name, *files in args.probe:
        if not files:
            parser.error(f"--probe {name}: give the arm's name, then its record files")
        probes[name] = [Path(f) for f in files]
    missing = [path for path in args.stores if not path.is_file()]
    for path in missing:
        sys.stderr.write(f"search_rows: error: {path}: no such results store\n")
    if missing:
        return 2
    probe_arms: dict[str, list[dict[str, Any]]] = {}
    for name, files in probes.items():
        try:
            probe_arms[f"probe/{name}"] = probe_trials(files)
        except ValueError as error:
            sys.stderr.write(f"search_rows: error: {error}\n")
            return 2
    arms: dict[str, list[dict[str, Any]]] = {}
    wanted = set(args.experiment or [])
    for path in args.stores:
        # read through a read-only connection (a committed store stays as it is); what
        # was computed is written once the reader is done, as the report does
        saver = StoreSaver(path)
        try:
            with saver, Store(path, readonly=True) as store:
                names = [n for n in store.experiments() if not wanted or n in wanted]
                wanted -= set(names)
                arms.update(rows_of(store, names, saver))
        except StoreError as error:
            sys.stderr.write(f"search_rows: error: {path}: {error}\n")
            return 2
    arms.update(probe_arms)
    if args.experiment and wanted:
        sys.stderr.write(f"search_rows: error: no experiment {', '.join(sorted(wanted))}\n")
        return 2
    for arm, count in first.items():
        if arm not in arms:
            sys.stderr.write(f"search_rows: error: --first {arm}: no finished arm {arm} there\n")
            return 2
        arms[arm] = arms[arm][:count]  # by replicate (rows_of sorts them)
    if args.against is not None and args.against not in arms:
        sys.stderr.write(f"search_rows: error: no finished arm {args.against} there\n")
        return 2
    table = summary(arms, args.against)
    if args.json:
        print(json.dumps(table, indent=1))
        return 0
    print(
        "| arm | held-out mean dEnd per trial (m) | median | at the light, of 20 "
        "| robustly | exact start: median | user stopped at | CPU a trial | p against |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for key, entry in table.items():
        trials = entry["trials"]
        test = entry.get("against")
        against = "" if test is None else f"{test['p']:.2g} ({test['arm']})"
        stops = ["-" if t["user_stopped_at"] is None else str(t["user_stopped_at"]) for t in trials]
        print(
            f"| {key} | {_numbers([t['held_out_mean_d_end'] for t in trials])} "
            f"| {entry['held_out_median']:.2f} "
            f"| {', '.join(str(t['held_out_at_light']) for t in trials)} "
            f"| {entry['robust']}/{entry['n']} | {_metres(entry['exact_start_median'])} "
            f"| {', '.join(stops)} "
            f"| {_seconds(entry['cpu_seconds_median'])} "
            f"| {against} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
