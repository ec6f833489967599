"""The peers' table (docs/measurements/peers.md): the field's answers to deception
against fitness alone, each row an arm of a results store, judged where selection never
looked; its picture; and the demo's section that shows both.

Each row is one arm (``experiment/arm``, :mod:`prefevo.analysis.report.arms`) of the
stores given, in the order of :data:`ROWS`; arms the stores lack are left out, so a
table of the rows run so far prints as well as the whole one. Per row: the seeds, the
median and range over its trials of the held-out mean dEnd (each trial's final robot
from the 20 held-out starts), the trials robust at the light, a two-sided Mann-Whitney
test against the FS row of its group, the stored dEnd's median (the exact start's on
v2), the mean simulated runs a trial, the arena cells reached (of a 20 x 20 grid over
the final (x, y) of every run: the median a trial, and in brackets by any of the row's
trials; "-" for stores that predate it) and the median CPU a trial.

The picture (:func:`draw`): a panel a group, each row's trials as dots at their held-out
mean dEnd (a robust trial filled), its median as a bar, the group's FS median as a
dashed line. scripts/peers_table.py prints the table and draws the picture of the page;
``prefevo demo`` shows them with :func:`peers_document`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from prefevo.analysis.report.arms import Arms, rows_of, summary
from prefevo.analysis.report.document import Document
from prefevo.analysis.report.held_out import StoreSaver
from prefevo.store import Store

PLACED = "v2-half27, barrier placed anew, six rays"
"""The group of the robot with rangefinders on the world whose barrier each start places."""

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
        "novelty with fitness as Mouret and Doncieux ran it: NSGA-II, no age",
        "peers-v2-half27-k4-nsga2-novelty-fitness/fs",
    ),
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
    # the best candidate of a robot that senses the barrier (docs/measurements/placed.md):
    # v2-half27's barrier placed anew at each start, six rangefinders; the paper's arms
    # and the peers on the FS row's 15,000 runs
    (PLACED, "fitness alone (FS), CMA-ES", "search-v2-half27-rays6-range4-placed15/fs"),
    (PLACED, "fitness alone (FS), AFPO", "search-v2-half27-rays6-range4-placed15-afpo/fs"),
    (
        PLACED,
        "relay, perfect information (an upper bound)",
        "search-v2-half27-rays6-range4-placed15/fs-ppl-oracle",
    ),
    (
        PLACED,
        "FS-PPL, eq. 4's oracle",
        "search-v2-half27-rays6-range4-placed15-oracle/fs-ppl-oracle",
    ),
    (
        PLACED,
        "FS-PPL, the 6-3-1 model",
        "search-v2-half27-rays6-range4-placed15-mlp/fs-ppl-mlp",
    ),
    (PLACED, "FS-PPL, the GP", "search-v2-half27-rays6-range4-placed15-gp/fs-ppl-gp"),
    (
        PLACED,
        "novelty with fitness as Mouret and Doncieux ran it: NSGA-II, no age",
        "search-v2-half27-rays6-range4-placed15-nsga2-novelty-fitness/fs",
    ),
    (PLACED, "CMA-MAE", "search-v2-half27-rays6-range4-placed15-cma-mae/fs"),
)

COLUMNS = (
    "group",
    "method",
    "seeds",
    "held-out mean dEnd: median (range)",
    "robust",
    "p against FS",
    "stored dEnd",
    "runs a trial",
    "cells reached: a trial (all)",
    "CPU a trial",
    "arm in the stores",
)
HEADER = "| " + " | ".join(COLUMNS) + " |"

SIGNIFICANT = 0.05
"""The p below which the demo's section names a row nearer or farther than its FS."""


def committed_stores(results: Path) -> list[Path]:
    """The committed stores that hold the table's rows, under ``results/``: the grid,
    every peer's compact store, v2-half27's FS row and the placed world's FS row."""
    return [
        results / "replication.db",
        *sorted((results / "peers").glob("*.db")),
        results / "search-k4" / "fs.db",
        results / "placed" / "rays6-range4-placed15.db",
    ]


def load_arms(paths: Sequence[Path], *, keep: bool = False) -> Arms:
    """Every finished arm of the stores at ``paths``, each read through a read-only
    connection. The held-out outcomes a store lacks are computed, and with ``keep``
    written into it once it is read (:class:`~prefevo.analysis.report.held_out.StoreSaver`);
    without, a committed store stays as it is. Raises StoreError for a store that is
    none."""
    arms: Arms = {}
    for path in paths:
        saver = StoreSaver(path) if keep else None
        with contextlib.ExitStack() as stack:
            if saver is not None:
                stack.enter_context(saver)  # closed last: it writes once the reader is done
            store = stack.enter_context(Store(path, readonly=True))
            arms.update(rows_of(store, store.experiments(), saver))
    return arms


def table_rows(arms: Arms) -> list[dict[str, Any]]:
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


def _side(entry: dict[str, Any], rows: list[dict[str, Any]]) -> str | None:
    """ "nearer" or "farther" than the FS row of its group (None for that row)."""
    test = entry.get("against")
    if test is None:
        return None
    fs = next(r for r in rows if r["arm"] == test["arm"])
    return "nearer" if entry["held_out_median"] < fs["held_out_median"] else "farther"


def _against(entry: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    side = _side(entry, rows)
    return "" if side is None else f"{entry['against']['p']:.2g} ({side})"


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


def cells(entry: dict[str, Any], rows: list[dict[str, Any]]) -> list[str]:
    """One row of the table, a cell per column of :data:`COLUMNS`."""
    runs = entry["evaluations_mean"]
    cpu = entry["cpu_seconds_median"]
    return [
        entry["group"],
        entry["method"],
        str(entry["n"]),
        _median_range(entry),
        str(entry["robust"]),
        _against(entry, rows),
        f"{entry['exact_start_median']:.2f} m",
        "-" if runs is None else f"{runs:,.0f}",
        _coverage(entry),
        "-" if cpu is None else f"{cpu:.0f} s",
        entry["arm"],
    ]


def markdown_line(entry: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    """One row of the page's table, as Markdown (the arm in backticks)."""
    row = cells(entry, rows)
    return "| " + " | ".join([*row[:-1], f"`{row[-1]}`"]) + " |"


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


def verdict(rows: list[dict[str, Any]]) -> list[str]:
    """What the table says, group by group, from its numbers: the rows nearer the light
    than their group's FS row at p < :data:`SIGNIFICANT`, those farther, how many are
    level, and the robust trials of them all."""
    lines = []
    for group in dict.fromkeys(r["group"] for r in rows):
        members = [r for r in rows if r["group"] == group]
        fs, others = members[0], members[1:]
        if not others:
            continue
        sides: dict[str, list[str]] = {"nearer": [], "farther": []}
        for entry in others:
            side = _side(entry, rows)
            if side is not None and entry["against"]["p"] < SIGNIFICANT:
                sides[side].append(
                    f"{entry['method']} ({entry['held_out_median']:.2f} m, "
                    f"p {entry['against']['p']:.2g}, {entry['n']} seeds)"
                )
        level = len(others) - len(sides["nearer"]) - len(sides["farther"])
        said = (
            f"{group}, against {fs['method']} at {fs['held_out_median']:.2f} m ({fs['n']} seeds): "
        )
        said += (
            "nearer the light: " + "; ".join(sides["nearer"])
            if sides["nearer"]
            else "no row nearer the light"
        )
        if sides["farther"]:
            said += "; farther: " + "; ".join(sides["farther"])
        lines.append(said + f"; {level} of {len(others)} level with it (p >= {SIGNIFICANT}).")
    robust = sum(r["robust"] for r in rows)
    trials = sum(r["n"] for r in rows)
    lines.append(
        f"Robust at the light (from >= 16 of the 20 held-out starts): {robust} of {trials} trials."
    )
    return lines


def nearer_line(rows: list[dict[str, Any]]) -> str:
    """One line: the rows nearer the light than their group's FS row at p <
    :data:`SIGNIFICANT`, and the robust trials of them all."""
    nearer = [
        f"{r['method']} ({r['group']}: {r['held_out_median']:.2f} m, p {r['against']['p']:.2g})"
        for r in rows
        if _side(r, rows) == "nearer" and r["against"]["p"] < SIGNIFICANT
    ]
    robust = sum(r["robust"] for r in rows)
    said = "nearer than FS held-out: " + ("; ".join(nearer) if nearer else "none")
    return said + f"; robust trials: {robust}"


def peers_document(rows: list[dict[str, Any]], figure: str | None) -> Document:
    """The demo's section: the answer the table gives, its picture (``figure``, a path
    relative to the page; None where it could not be drawn) and the table."""
    doc = Document("Which method to use: the peers, held-out")
    doc.paragraph(
        "The field's answers to a deceptive task (novelty search, novelty with fitness, "
        "with a user's guidance too, MAP-Elites, CMA-MAE, local competition), each against "
        "fitness alone (FS) at FS's number of simulated runs, judged where selection never "
        "looked: each trial's final robot from the 20 held-out starts (hips turned by up "
        "to 0.5 degrees; on the placed world each start with its own placement). Computed "
        "here from the committed compact stores (results/peers/, results/replication.db, "
        "results/search-k4/fs.db, results/placed/rays6-range4-placed15.db), by the code "
        "that writes "
        "docs/measurements/peers.md; what it means is there."
    )
    doc.paragraph(
        "The answer, as docs/measurements/peers.md reads it: no search ends nearer the "
        "light than fitness alone held-out; what moves the outcome is how the final robot "
        "is chosen (CMA-MAE's from 60 validation starts of its own; MAP-Elites' archive "
        "with its elites run again), and no trial of any row is robust. Group by group, "
        "from the stores (two-sided Mann-Whitney against the group's first row):"
    )
    doc.bullets(verdict(rows))
    if figure is not None:
        doc.figure(figure, "Every trial of the table by its held-out mean dEnd")
    doc.table(COLUMNS, [cells(entry, rows) for entry in rows])
    return doc
