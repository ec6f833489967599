"""CMA-ES's own answer on the way: each trial's distribution mean (slot 0 of a
population snapshot, ``prefevo.search.cmaes``) from the 20 held-out starts, at the
generations asked, read from a full results store (a compact one keeps no snapshots).

A trial's held-out outcome is its final population's least dEnd (prefevo.analysis.
held_out); under CMA-ES the mean is the search's answer, and at a handover it is what
the next phase goes on from. This gives it beside find_reference.py's records, which
judge the probes outside the trial by their means at each check.

    python scripts/cmaes_means.py search.db --at 150,300
    python scripts/cmaes_means.py search.db --experiment NAME --at 150 --json > means.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from prefevo.config import stored_trial_config
from prefevo.run.robustness import REACHED_WITHIN, held_out_d_ends
from prefevo.store import Store, StoreError


def generations(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give generations as 150,300") from None
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: generations are whole numbers >= 0")
    return values


def trial_means(store: Store, experiments: list[str], at: list[int]) -> list[dict[str, Any]]:
    """One entry per CMA-ES trial of ``experiments``: its mean's held-out outcome at
    each generation of ``at`` that it has a snapshot of."""
    out = []
    for name in experiments:
        for row in store.trials(name):
            config = stored_trial_config(row.config_json)
            if config.search != "cma-es":
                continue
            snapshots = {int(s["generation"]): s["genomes"] for s in store.snapshots(row.id)}
            kept = [g for g in at if g in snapshots]
            means: dict[str, dict[str, float | int]] = {}
            if kept:
                d_ends = held_out_d_ends(
                    np.stack([snapshots[g][0] for g in kept]), config.task, config.robot
                )
                for g, runs in zip(kept, d_ends, strict=True):
                    means[str(g)] = {
                        "mean_d_end": float(runs.mean()),
                        "at_light": int((runs < REACHED_WITHIN).sum()),
                    }
            out.append(
                {
                    "experiment": name,
                    "variant": row.variant,
                    "user_model": row.user_model,
                    "replicate": row.replicate,
                    "seed": row.seed,
                    "user_stopped_at": row.user_stopped_at,
                    "means": means,
                }
            )
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("store", type=Path, help="a full results store (with snapshots)")
    parser.add_argument("--at", type=generations, required=True, help="e.g. 150,300")
    parser.add_argument("--experiment", action="append", help="only these (repeatable)")
    parser.add_argument("--json", action="store_true", help="print one JSON list")
    args = parser.parse_args()
    if not args.store.is_file():
        sys.stderr.write(f"cmaes_means: error: {args.store}: no such results store\n")
        return 2
    try:
        with Store(args.store, readonly=True) as store:
            names = store.experiments()
            unknown = sorted(set(args.experiment or []) - set(names))
            if unknown:
                sys.stderr.write(f"cmaes_means: error: no experiment {', '.join(unknown)}\n")
                return 2
            entries = trial_means(store, args.experiment or names, args.at)
    except StoreError as error:
        sys.stderr.write(f"cmaes_means: error: {args.store}: {error}\n")
        return 2
    if args.json:
        print(json.dumps(entries, indent=1))
        return 0
    print("experiment/arm replicate seed stopped " + " ".join(f"g{g}" for g in args.at))
    for entry in entries:
        arm = (
            entry["variant"]
            if entry["user_model"] is None
            else f"{entry['variant']}-{entry['user_model']}"
        )
        cells = [
            f"{m['mean_d_end']:.2f}m/{m['at_light']}" if (m := entry["means"].get(str(g))) else "-"
            for g in args.at
        ]
        print(
            f"{entry['experiment']}/{arm} {entry['replicate']} {entry['seed']} "
            f"{entry['user_stopped_at'] or '-'} " + " ".join(cells)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
