"""Is a robust walk anywhere in what a search ended with? The final choice's what-if.

A trial's outcome is one robot: the member of its final population nearest the light
from the exact start (prefevo.analysis.report.held_out). Where that robot fails held-out,
either the search found no robust walk, or it found one and the exact start chose
another. This instrument tells which: every member of each finished trial's final
population (a quality-diversity search's: the archive's best elites by quality) is
run from the 20 held-out starts, and the trial is judged by the member a perfect
choice would take (the least held-out mean dEnd) beside the one it did take.

Per arm (``experiment/arm``, as scripts/search_rows.py names them): the median over
trials of the chosen robot's held-out mean dEnd, of the perfect choice's, the trials
whose perfect choice is robust (>= 80 % of the held-out starts within 1 m of the
light), and the median count of robust members a final population holds.

    python scripts/final_choice.py results/peers/v2-cma-mae.db results/replication.db
    python scripts/final_choice.py STORE... --experiment peers-v2-cma-mae --json
    python scripts/final_choice.py results/replication.db --arm replication-v2/fs
    python scripts/final_choice.py results/peers/v2-half27-k4-cma-mae.db --validate 20

``--validate K`` adds the choice a trial makes with ``final_choice_starts = K``
(prefevo.run.final_choice): every member run from K validation starts (hips turned as
the held-out starts are, from a seed of their own, so none is a held-out start), the
least mean dEnd taken, and judged from the held-out starts like the other two; its runs
a trial are reported. The perfect choice is chosen on the very draws it is judged by,
so it flatters: the validated one is what a trial could have.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from prefevo.analysis.report.arms import arm_name
from prefevo.config import stored_trial_config
from prefevo.run.final_choice import final_robot_index, validation_d_ends
from prefevo.run.robustness import REACHED_WITHIN, ROBUST_SHARE, held_out_d_ends
from prefevo.store import Store, StoreError


def trial_choice(store: Store, row: Any, validate: int = 0) -> dict[str, Any]:
    """One finished trial's final population from the held-out starts (and from
    ``validate`` validation starts, where above 0)."""
    result = store.result(row.id)
    config = stored_trial_config(row.config_json)
    genomes = np.asarray(result["final_genomes"])
    exact = np.asarray(result["final_d_end"])
    d_ends = held_out_d_ends(genomes, config.task, config.robot)
    means = d_ends.mean(axis=1)
    robust = (d_ends < REACHED_WITHIN).mean(axis=1) >= ROBUST_SHARE
    chosen = final_robot_index(result["summary"], exact)  # the trial's final robot
    best = int(np.argmin(means))
    entry = {
        "trial": row.id,
        "replicate": row.replicate,
        "members": len(genomes),
        "chosen_held_out": float(means[chosen]),
        "best_held_out": float(means[best]),
        "best_is_robust": bool(robust[best]),
        "robust_members": int(robust.sum()),
    }
    if validate:
        validation = validation_d_ends(genomes, config.task, config.robot, validate)
        validated = int(np.argmin(validation.mean(axis=1)))
        entry["validated_held_out"] = float(means[validated])
        entry["validated_is_robust"] = bool(robust[validated])
        entry["validation_runs"] = len(genomes) * validate
    return entry


def arms_of(
    store: Store,
    experiments: list[str],
    first: int | None = None,
    only: list[str] | None = None,
    validate: int = 0,
) -> dict[str, list[dict[str, Any]]]:
    """``experiment/arm`` -> its finished trials' choices (the ``first`` replicates; the
    arms ``only`` names, if given)."""
    arms: dict[str, list[dict[str, Any]]] = {}
    for name in experiments:
        for row in sorted(store.trials(name), key=lambda r: r.replicate):
            arm = f"{name}/{arm_name(row)}"
            if row.status != "done" or (first is not None and row.replicate >= first):
                continue
            if only is None or arm in only:
                arms.setdefault(arm, []).append(trial_choice(store, row, validate))
    return arms


def summary(trials: list[dict[str, Any]]) -> dict[str, Any]:
    entry = {
        "n": len(trials),
        "chosen_median": float(np.median([t["chosen_held_out"] for t in trials])),
        "best_median": float(np.median([t["best_held_out"] for t in trials])),
        "robust_best": sum(t["best_is_robust"] for t in trials),
        "robust_members_median": float(np.median([t["robust_members"] for t in trials])),
        "trials": trials,
    }
    if trials and "validated_held_out" in trials[0]:
        entry["validated_median"] = float(np.median([t["validated_held_out"] for t in trials]))
        entry["robust_validated"] = sum(t["validated_is_robust"] for t in trials)
        entry["validation_runs"] = trials[0]["validation_runs"]
    return entry


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", type=Path, nargs="+", metavar="STORE", help="results stores")
    parser.add_argument("--experiment", action="append", help="only these (repeatable)")
    parser.add_argument("--arm", action="append", metavar="EXPERIMENT/ARM", help="only these")
    parser.add_argument("--first", type=int, metavar="N", help="only replicates 0 to N-1")
    parser.add_argument(
        "--validate", type=int, default=0, metavar="K", help="also choose by K validation starts"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if args.first is not None and args.first < 1:
        parser.error(f"--first must be at least 1, got {args.first}")
    if not 0 <= args.validate <= 1000:
        parser.error(f"--validate must be in [0, 1000], got {args.validate}")
    arms: dict[str, list[dict[str, Any]]] = {}
    for path in args.stores:
        if not path.is_file():
            sys.stderr.write(f"final_choice: error: {path}: no such results store\n")
            return 2
        try:
            with Store(path, readonly=True) as store:
                wanted = [
                    n for n in store.experiments() if not args.experiment or n in args.experiment
                ]
                arms.update(arms_of(store, wanted, args.first, args.arm, args.validate))
        except StoreError as error:
            sys.stderr.write(f"final_choice: error: {path}: {error}\n")
            return 2
    table = {arm: summary(trials) for arm, trials in arms.items()}
    if args.json:
        print(json.dumps(table, indent=1))
        return 0
    validated = " validated choice, held-out: median (robust) |" if args.validate else ""
    print(
        "| arm | seeds | chosen robot, held-out: median | perfect choice, held-out: median "
        f"| trials whose perfect choice is robust | robust members a final population |{validated}"
    )
    print("|---|---|---|---|---|---|" + ("---|" if args.validate else ""))
    for arm, entry in table.items():
        extra = (
            f" {entry['validated_median']:.2f} m ({entry['robust_validated']}) |"
            if args.validate
            else ""
        )
        print(
            f"| {arm} | {entry['n']} | {entry['chosen_median']:.2f} m "
            f"| {entry['best_median']:.2f} m | {entry['robust_best']} "
            f"| {entry['robust_members_median']:.0f} |{extra}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
