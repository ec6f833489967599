"""The table of docs/measurements/peers.md: the field's answers to deception against
fitness alone, each row an arm of a results store, judged where selection never looked.

Each row is one arm (``experiment/arm``, as scripts/search_rows.py names them) of the
stores given, in the order of :data:`ROWS`; arms the stores lack are left out, so a
table of the rows run so far prints as well as the whole one. Per row: the seeds, the
median and range over its trials of the held-out mean dEnd (each trial's final robot
from the 20 held-out starts), the trials robust at the light, a two-sided Mann-Whitney
test against the FS row of its group, the stored dEnd's median (the exact start's on
v2), the mean simulated runs a trial, the arena cells reached (of a 20 x 20 grid over
the final (x, y) of every run: the median a trial, and in brackets by any of the row's
trials; "-" for stores that predate it) and the median CPU a trial.

    python scripts/peers_table.py results/replication.db results/peers/*.db
    python scripts/peers_table.py results/replication.db results/peers/*.db --json
    python scripts/peers_table.py STORES... --figure docs/measurements/peers.png

``--figure`` also draws the table: a panel a group, each row's trials as dots at their
held-out mean dEnd (a robust trial filled), its median as a bar, the group's FS median
as a dashed line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from search_rows import rows_of, summary

from prefevo.analysis.report.held_out import StoreSaver
from prefevo.store import Store, StoreError

# (group, method, arm); a group's first row is the FS row its others are tested against
ROWS: tuple[tuple[str, str, str], ...] = (
    # the peers against FS on their own engine: the grid's FS row run again beside them
    ("v2", "fitness alone (FS), AFPO: the paper, on the peers' engine", "peers-v2-fs/fs"),
    ("v2", "novelty search", "peers-v2-novelty/fs"),
    ("v2", "novelty with fitness", "peers-v2-novelty-fitness/fs"),
    ("v2", "novelty, fitness and eq. 4's oracle", "peers-v2-novelty-fitness-oracle/fs-ppl-oracle"),
    ("v2", "novelty, fitness and the 6-3-1 model", "peers-v2-novelty-fitness-mlp/fs-ppl-mlp"),
    ("v2", "novelty, fitness and the GP", "peers-v2-novelty-fitness-gp/fs-ppl-gp"),
    ("v2", "MAP-Elites", "peers-v2-map-elites/fs"),
    ("v2", "CMA-MAE", "peers-v2-cma-mae/fs"),
    ("v2", "novelty search with local competition", "peers-v2-local-competition/fs"),
    ("v2", "fitness alone (FS), 4x the runs", "peers-v2-fs-4x/fs"),
    ("v2", "novelty search, 4x the runs", "peers-v2-novelty-4x/fs"),
    ("v2", "CMA-MAE, 4x the runs", "peers-v2-cma-mae-4x/fs"),
    (
        "v2",
        "FS-PPL, eq. 4's oracle, the grid's row run again",
        "peers-v2-fs-ppl-oracle/fs-ppl-oracle",
    ),
    # the committed Fig. 3 grid, made under another engine: its FS row and its upper bound
    ("v2, the grid's engine", "fitness alone (FS), the grid's", "replication-v2/fs"),
    ("v2, the grid's engine", "FS-PPL, eq. 4's oracle, the grid's", "replication-v2/fs-ppl-oracle"),
    ("v2-half27, 4 fresh starts", "fitness alone (FS), CMA-ES", "search-v2-half27-cmaes-k4-fs/fs"),
    ("v2-half27, 4 fresh starts", "novelty with fitness", "peers-v2-half27-k4-novelty-fitness/fs"),
    (
        "v2-half27, 4 fresh starts",
        "novelty, fitness and eq. 4's oracle",
        "peers-v2-half27-k4-novelty-fitness-oracle/fs-ppl-oracle",
    ),
    ("v2-half27, 4 fresh starts", "novelty search", "peers-v2-half27-k4-novelty/fs"),
    ("v2-half27, 4 fresh starts", "CMA-MAE", "peers-v2-half27-k4-cma-mae/fs"),
    (
        "v2-half27, 4 fresh starts",
        "CMA-MAE, its final robot chosen from 60 validation starts",
        "peers-v2-half27-k4-cma-mae-validated/fs",
    ),
    ("v2-half27, 4 fresh starts", "MAP-Elites, naive archive", "peers-v2-half27-k4-map-elites/fs"),
    (
        "v2-half27, 4 fresh starts",
        "MAP-Elites, re-run elites",
        "peers-v2-half27-k4-map-elites-reevaluated/fs",
    ),
)

HEADER = (
    "| group | method | seeds | held-out mean dEnd: median (range) | robust | p against FS "
    "| stored dEnd | runs a trial | cells reached: a trial (all) | CPU a trial "
    "| arm in the stores |"
)


def table_rows(arms: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """The rows of :data:`ROWS` the arms hold, each with its group's FS row's test."""
    out = []
    for group in dict.fromkeys(g for g, _, _ in ROWS):
        members = [(method, arm) for g, method, arm in ROWS if g == group and arm in arms]
        if not members:
            continue
        baseline = members[0][1]
        entries = summary({arm: arms[arm] for _, arm in members}, baseline)
        for method, arm in members:
            out.append({"group": group, "method": method, "arm": arm, **entries[arm]})
    return out


def _median_range(entry: dict[str, Any]) -> str:
    d_ends = [t["held_out_mean_d_end"] for t in entry["trials"]]
    return f"{entry['held_out_median']:.2f} ({min(d_ends):.2f} - {max(d_ends):.2f})"


def _against(entry: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    test = entry.get("against")
    if test is None:
        return ""
    fs = next(r for r in rows if r["arm"] == test["arm"])
    side = "nearer" if entry["held_out_median"] < fs["held_out_median"] else "farther"
    return f"{test['p']:.2g} ({side})"


def _coverage(entry: dict[str, Any]) -> str:
    """The cells a trial reaches (median) and, in brackets, any trial of the row; where
    only the newer trials kept the measure, the median of theirs and how many."""
    cells, union = entry["coverage_median"], entry["coverage_union"]
    if cells is None:
        return "-"
    if union is not None:
        return f"{cells:.0f} ({union})"
    kept = sum(t.get("coverage") is not None for t in entry["trials"])
    return f"{cells:.0f} (the {kept} newer trials)"


def markdown_line(entry: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    """One row of the page's table."""
    runs = entry["evaluations_mean"]
    cpu = entry["cpu_seconds_median"]
    return (
        f"| {entry['group']} | {entry['method']} | {entry['n']} | {_median_range(entry)} "
        f"| {entry['robust']} | {_against(entry, rows)} "
        f"| {entry['exact_start_median']:.2f} m "
        f"| {'-' if runs is None else f'{runs:,.0f}'} "
        f"| {_coverage(entry)} "
        f"| {'-' if cpu is None else f'{cpu:.0f} s'} | `{entry['arm']}` |"
    )


def draw(rows: list[dict[str, Any]], path: Path) -> None:
    """The table as a picture (see the module docstring), written to ``path``."""
    import numpy as np

    from prefevo.analysis.report.plots import _matplotlib_figure

    groups = list(dict.fromkeys(r["group"] for r in rows))
    sizes = [sum(r["group"] == g for r in rows) for g in groups]
    figure = _matplotlib_figure()(figsize=(8.5, 1.2 + 0.42 * sum(sizes)), layout="constrained")
    panels = figure.subplots(len(groups), 1, sharex=True, height_ratios=sizes, squeeze=False)
    spread = np.random.default_rng(0)  # the dots' vertical jitter only, fixed for the page
    for axes, group in zip(panels[:, 0], groups, strict=True):
        members = [r for r in rows if r["group"] == group]
        axes.axvline(members[0]["held_out_median"], color="0.5", ls="--", lw=1, zorder=0)
        axes.axvspan(0.5, 1.0, color="tab:green", alpha=0.12, lw=0, zorder=0)
        for place, entry in enumerate(members):
            y = len(members) - 1 - place
            d_ends = np.array([t["held_out_mean_d_end"] for t in entry["trials"]])
            robust = np.array([bool(t.get("robust")) for t in entry["trials"]])
            jitter = y + spread.uniform(-0.18, 0.18, d_ends.size)
            colour = "tab:blue" if place == 0 else "tab:orange"
            axes.scatter(
                d_ends[~robust], jitter[~robust], s=14, facecolors="none", edgecolors=colour, lw=0.9
            )
            axes.scatter(d_ends[robust], jitter[robust], s=14, color=colour)
            median = entry["held_out_median"]
            axes.plot([median, median], [y - 0.32, y + 0.32], color="k", lw=2)
        axes.set_yticks(range(len(members)))
        axes.set_yticklabels([f"{r['method']} ({r['n']})" for r in reversed(members)], fontsize=8)
        axes.set_ylim(-0.6, len(members) - 0.4)
        axes.set_title(group, fontsize=9, loc="left")
        axes.set_xscale("log")
        axes.grid(axis="x", color="0.9", lw=0.6)
    axis = panels[-1, 0]
    axis.set_xlabel("held-out mean dEnd of the final robot from 20 starts, m (log scale)")
    figure.suptitle(
        "Each dot a trial (filled: robust); bar: the row's median; dashed: its group's FS; "
        "green: within 1 m of the light",
        fontsize=8,
    )
    axis.set_xlim(0.8, None)
    ticks = [1, 2, 3, 4, 5, 7, 10, 15]
    axis.set_xticks(ticks)
    axis.set_xticklabels([str(t) for t in ticks])
    figure.savefig(path, dpi=110)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", type=Path, nargs="+", metavar="STORE", help="results stores")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--figure", type=Path, metavar="PNG", help="also draw the table here")
    args = parser.parse_args()
    arms: dict[str, list[dict[str, Any]]] = {}
    for path in args.stores:
        if not path.is_file():
            sys.stderr.write(f"peers_table: error: {path}: no such results store\n")
            return 2
        saver = StoreSaver(path)  # held-out outcomes computed are kept, as search_rows does
        try:
            with saver, Store(path, readonly=True) as store:
                arms.update(rows_of(store, store.experiments(), saver))
        except StoreError as error:
            sys.stderr.write(f"peers_table: error: {path}: {error}\n")
            return 2
    rows = table_rows(arms)
    if args.figure is not None:
        draw(rows, args.figure)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(HEADER)
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for entry in rows:
        print(markdown_line(entry, rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
