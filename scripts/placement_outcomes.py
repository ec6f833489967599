"""Where do a placing world's trials get round? Each arm's held-out starts by placement.

In a world that places its barrier anew at each start (Task.placement_x_m), each of the
20 held-out starts has its own placement (prefevo.run.robustness.held_out_starts), the
same for every trial. For each arm of the stores given (``experiment/arm``, as
scripts/search_rows.py names them), this counts, placement by placement, the trials
whose final robot reaches the light (dEnd < 1 m) from that start, and sums them into
bins of the barrier's right end, x = edge + shift: which geometries the arm's walks get
round, beside those at which a specialist of one placement finds a robust walk
(docs/measurements/placed.md). A cell is "reached / runs" (trials x the bin's starts).
Held-out outcomes a store lacks are computed and kept in it.

    python scripts/placement_outcomes.py results/placed/*.db
    python scripts/placement_outcomes.py results/placed/*.db results/peers/placed-*.db --bins 3
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from prefevo.analysis.report.arms import arm_name, rows_of
from prefevo.analysis.report.held_out import StoreSaver
from prefevo.cli.argtypes import positive_int
from prefevo.config import stored_trial_config
from prefevo.run.robustness import REACHED_WITHIN, ROBUST_DEGREES, ROBUST_STARTS, held_out_starts
from prefevo.store import Store, StoreError
from prefevo.task import PLACEMENT_COLUMN, Task


def arm_counts(path: Path) -> dict[str, tuple[Task, np.ndarray]]:
    """``experiment/arm`` -> (its task, ``(trials, starts)`` booleans: reached from each
    held-out start); StoreError for a store that is none, ValueError for a world that
    keeps its barrier in place."""
    out: dict[str, tuple[Task, list[np.ndarray]]] = {}
    saver = StoreSaver(path)  # writes what it computed once the reader is closed
    with saver, Store(path, readonly=True) as store:
        rows_of(store, store.experiments(), saver)
    with Store(path, readonly=True) as store:
        names = store.experiments()
        done = [row for name in names for row in store.trials(name) if row.status == "done"]
        final = {
            (item["trial_id"], item["generation"]): item["d_ends"]
            for item in store.held_out_rows([row.id for row in done])
        }
        for row in done:
            task = stored_trial_config(row.config_json).task
            if not task.places_obstacles:
                raise ValueError(f"{path}: {row.experiment} keeps its barrier in place")
            d_ends = final[(row.id, row.generations_done)]
            key = f"{row.experiment}/{arm_name(row)}"
            out.setdefault(key, (task, []))[1].append(np.asarray(d_ends) < REACHED_WITHIN)
    return {key: (task, np.array(reached)) for key, (task, reached) in out.items()}


def table(arms: dict[str, tuple[Task, np.ndarray]], bins: int) -> list[str]:
    """The Markdown table: a row an arm, a column a bin of the barrier's right end."""
    lines: list[str] = []
    header_of: tuple[Any, ...] | None = None
    for key, (task, reached) in arms.items():
        shifts = held_out_starts(task, ROBUST_STARTS, ROBUST_DEGREES)[:, PLACEMENT_COLUMN]
        edges = np.linspace(-task.placement_x_m, task.placement_x_m, bins + 1)
        which = np.clip(np.searchsorted(edges, shifts, side="right") - 1, 0, bins - 1)
        right = task.edge_point[0] + edges
        bounds = zip(right[:-1], right[1:], strict=True)
        header = tuple(f"{low:.1f} - {high:.1f} m" for low, high in bounds)
        if header_of is None:
            header_of = header
            lines.append(
                "| arm | trials | reached / runs, by the barrier's right end: "
                + " | ".join(header)
                + " | all |"
            )
            lines.append("|---|---|" + "---|" * (bins + 1))
        elif header != header_of:
            raise ValueError(f"{key}: its placements' bins differ from the first arm's")
        cells = []
        for b in range(bins):
            starts = reached[:, which == b]
            cells.append(f"{int(starts.sum())} / {starts.size}")
        cells.append(f"{int(reached.sum())} / {reached.size}")
        lines.append(f"| `{key}` | {reached.shape[0]} | " + " | ".join(cells) + " |")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", type=Path, nargs="+", metavar="STORE", help="results stores")
    parser.add_argument(
        "--bins", type=positive_int, default=6, help="bins over the placements' range (6)"
    )
    args = parser.parse_args()
    missing = [path for path in args.stores if not path.is_file()]
    for path in missing:
        sys.stderr.write(f"placement_outcomes: error: {path}: no such results store\n")
    if missing:
        return 2
    arms: dict[str, tuple[Task, np.ndarray]] = {}
    try:
        for path in args.stores:
            arms.update(arm_counts(path))
        lines = table(arms, args.bins)
    except (StoreError, ValueError) as error:  # not a store; a world that does not place
        sys.stderr.write(f"placement_outcomes: error: {error}\n")
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
