"""``prefevo calibrate``'s table: what a calibration's stored trials say of the premise.

:func:`measure` reads the trials :func:`prefevo.run.calibrate.run_calibration` ran:
per arm and budget, the share that reached the light and the median best dEnd from the
exact start; at the last budget, the final best robots' held-out outcomes and robust
count (:mod:`prefevo.analysis.report.held_out`, stored in the calibration's store) and
the premise tested on them (oracle FS-PPL against FS, the report's Mann-Whitney,
:func:`prefevo.analysis.report.stats.compare`); with the learnability and the shipped
controllers' fitness, which :mod:`prefevo.run.calibrate` simulates.
:func:`format_table` is the table as text.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prefevo.analysis.report.held_out import trial_outcomes
from prefevo.analysis.report.stats import compare
from prefevo.analysis.report.trial_engines import mixed_engines_line
from prefevo.run.calibrate import (
    LEARNABILITY_CONDITIONS,
    CalibrationPlan,
    controller_fitness,
    learnability,
)
from prefevo.run.robustness import reached_robustly
from prefevo.store import Store


def measure(plan: CalibrationPlan, store: Store) -> dict[str, Any]:
    """The calibration's table from its stored trials."""
    rows = [
        r
        for experiment in plan.experiments()
        for r in store.trials(experiment.name)
        if r.status == "done"
    ]
    arms: dict[str, list[list[dict[str, Any]]]] = {}
    arm_rows: dict[str, list[Any]] = {}
    for row in rows:
        arm = row.variant if row.variant == "fs" else f"{row.variant} ({row.user_model})"
        arms.setdefault(arm, []).append(store.generations(row.id))
        arm_rows.setdefault(arm, []).append(row)
    # the held-out outcome and the robust count, at the last budget (the trials' end):
    # the final best robots from the held-out starts, stored in the calibration's store
    outcomes = trial_outcomes(store, rows, save=store.save_held_out)
    search = {}
    for arm, records in sorted(arms.items()):
        per_budget = {}
        for budget in plan.budgets:
            final = np.array([trial[budget - 1]["best_d_end"] for trial in records])
            edge = np.array([trial[budget - 1]["best_d_edge"] for trial in records])
            per_budget[str(budget)] = {
                "n": int(final.size),
                "reached": float(np.mean(final < plan.reached_below)),
                "median_d_end": float(np.median(final)),
                "min_d_end": float(final.min()),
                # where the search got at T/2: near the edge means the user's teaching
                # worked and the second half is what fails
                "median_d_edge": float(np.median(edge)),
                "final_d_end": [float(x) for x in final],
            }
        finals = [outcomes[row.id].final for row in arm_rows[arm]]
        last = per_budget[str(max(plan.budgets))]
        last["reached_robustly"] = float(np.mean([reached_robustly(f.share) for f in finals]))
        held_out = [f.mean_d_end for f in finals]
        last["held_out_d_end"] = held_out
        last["held_out_median_d_end"] = float(np.median(held_out))
        last["held_out_share"] = float(np.mean([f.share for f in finals]))
        search[arm] = per_budget
    oracle_rows = [r for r in rows if r.variant == "fs-ppl" and r.user_model == "oracle"]
    return {
        "world": plan.world.model_dump(mode="json"),
        "experiment": plan.name,
        "trial": dict(plan.trial),
        "seeds": plan.seeds,
        "reached_below": plan.reached_below,
        "search": search,
        "premise": premise_verdict(search, plan.budgets),
        "mixed_engines": mixed_engines_line(store, rows),
        "learnability": learnability(plan, store, oracle_rows),
        "controllers": controller_fitness(plan.world),
    }


def premise_verdict(search: dict[str, Any], budgets: tuple[int, ...]) -> dict[str, Any] | None:
    """Whether the trials hold the paper's premise where selection never looked: oracle
    FS-PPL's held-out outcomes against FS's at the last budget (two-sided Mann-Whitney;
    "holds" where oracle FS-PPL ends nearer the light with p < 0.05, "reversed" where
    FS does), or None where either arm is missing."""
    last = str(max(budgets))
    fs, oracle = search.get("fs", {}).get(last), search.get("fs-ppl (oracle)", {}).get(last)
    if not fs or not oracle:
        return None
    a, b = np.array(oracle["held_out_d_end"]), np.array(fs["held_out_d_end"])
    p = compare("FS-PPL (oracle)", a, "FS", b).p if a.size and b.size else 1.0
    nearer = float(np.median(a)) < float(np.median(b))
    verdict = "holds" if p < 0.05 and nearer else "reversed" if p < 0.05 else "not shown"
    return {
        "budget": int(last),
        "fs_held_out_median": float(np.median(b)),
        "oracle_held_out_median": float(np.median(a)),
        "p": p,
        "verdict": verdict,
    }


def format_table(table: dict[str, Any]) -> str:
    """The calibration as text: one block per measure."""
    budgets = list(next(iter(table["search"].values())).keys()) if table["search"] else []
    lines = [line for line in [table.get("mixed_engines")] if line]
    lines += [
        f"world {table['world']['name']}: {table['world']['description']}",
        f"{table['seeds']} seeds; reached = best dEnd < {table['reached_below']} m; "
        "robustly = the final best robot from 80% of 20 starts at 0.5 deg of hip noise",
        "",
        f"{'search':24s}" + "".join(f"  {'g' + b:>6s} reached  median" for b in budgets),
    ]
    for arm, per_budget in table["search"].items():
        cells = "".join(
            f"  {'':6s} {v['reached']:7.0%}  {v['median_d_end']:6.2f}" for v in per_budget.values()
        )
        last = per_budget[budgets[-1]]
        if "reached_robustly" in last:
            cells += f"  robustly {last['reached_robustly']:.0%}"
        if "held_out_median_d_end" in last:
            cells += f"  held-out median {last['held_out_median_d_end']:.2f}"
        lines.append(f"{arm:24s}{cells}")
    premise = table.get("premise")
    if premise:
        lines.append(
            f"premise on held-out outcomes (g{premise['budget']}): oracle FS-PPL median "
            f"{premise['oracle_held_out_median']:.2f} m vs FS {premise['fs_held_out_median']:.2f}"
            f" m, Mann-Whitney p = {premise['p']:.2g}: {premise['verdict']}"
        )
    learn = table["learnability"]
    if learn:
        shown = [k for k in learn["mlp"]]
        lines += [
            "",
            f"learnability: held-out Spearman with -dEdge, {learn['policies']} loop policies",
            f"{'model':24s}" + "".join(f"  m={m:>4s}" for m in shown),
        ]
        for condition in LEARNABILITY_CONDITIONS:
            lines.append(
                f"{condition:24s}" + "".join(f"  {learn[condition][m]:6.3f}" for m in shown)
            )
    lines += ["", "controllers in this world:"]
    for label, c in table["controllers"].items():
        lines.append(
            f"  {label:10s} fitness {c['fitness']:.4f}  dEnd {c['d_end']:.2f}  "
            f"max y {c['max_y']:.2f}"
        )
    return "\n".join(lines)
