"""Which engines made an experiment's trials, and the sentences that say so.

The engine decides a trial's bits (:mod:`prefevo.engine`): the same seed repeats its
result only under the same engine. An experiment's trials may have run on several
machines, or been resumed under another engine by request, so the report, the JSON
and the export count the trials per engine and say, in one line, where they differ;
a finding across engines holds only statistically.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from prefevo.engine import DECIDING, ENGINE_LABELS, engine_line
from prefevo.store import TrialRow

if TYPE_CHECKING:
    from prefevo.store import Store


def engines_of_outcomes(outcomes: dict[int, Any]) -> list[dict[str, str | None]]:
    """The distinct engines held-out outcomes were computed under, in first-seen order."""
    seen: list[dict[str, str | None]] = []
    for outcome in outcomes.values():
        if outcome.final.engine not in seen:
            seen.append(outcome.final.engine)
    return seen


def engine_counts(store: Store, rows: Sequence[TrialRow]) -> dict[str, int]:
    """Trials per engine that made them (those never started are left out); a trial
    resumed under another engine by request counts under its first engine and under
    ``changed: ...``."""
    counts: dict[str, int] = {}
    for row in rows:
        if row.status == "pending" and row.generations_done == 0:
            continue
        line = engine_line(store.engine_of(row.id))
        counts[line] = counts.get(line, 0) + 1
        for change in store.engine_changes_of(row.id):
            key = "changed: " + "; ".join(change["changes"])
            counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items()))


def mixed_engines_line(store: Store, rows: Sequence[TrialRow]) -> str | None:
    """Where the trials that ran were made under more than one engine, the one line
    that says so: how many engines, the entries they differ in, and the trials under
    each value (``50 under numpy SIMD X86_V3, 50 under numpy SIMD X86_V4``); None
    where one engine made them all. Each trial counts under the engine that made its
    first generations."""
    engines: dict[str, dict[str, str | None]] = {}
    counts: dict[str, int] = {}
    for row in rows:
        if row.status == "pending" and row.generations_done == 0:
            continue
        recorded = store.engine_of(row.id)
        deciding = {key: recorded.get(key) for key in DECIDING}
        key = json.dumps(deciding, sort_keys=True)
        engines[key] = deciding
        counts[key] = counts.get(key, 0) + 1
    if len(engines) < 2:
        return None
    differ = [k for k in DECIDING if len({str(e.get(k)) for e in engines.values()}) > 1]

    def label(engine: dict[str, str | None]) -> str:
        return ", ".join(f"{ENGINE_LABELS[k]} {engine.get(k) or 'not recorded'}" for k in differ)

    per_engine = "; ".join(
        f"{counts[key]} under {label(engine)}"
        for key, engine in sorted(engines.items(), key=lambda item: label(item[1]))
    )
    return (
        f"These trials ran on {len(engines)} engines, which differ in "
        f"{', '.join(ENGINE_LABELS[k] for k in differ)}: {per_engine} (bits repeat only "
        "within one engine; findings across them hold only statistically)."
    )


def engines_sentence(engines: dict[str, int]) -> str:
    """The report's sentence on what made the results."""
    if not engines:
        return "No trial has run yet."
    made = [(line, n) for line, n in engines.items() if not line.startswith("changed: ")]
    changed = [(line, n) for line, n in engines.items() if line.startswith("changed: ")]
    if len(made) == 1:
        text = f"Every trial that ran was made under {made[0][0]}."
    else:
        text = (
            "The trials were made under several engines: "
            + "; ".join(f"{n} under {line}" for line, n in made)
            + "."
        )
    if changed:
        text += (
            " Resumed under another engine by request (--allow-engine-change): "
            + "; ".join(f"{n} trials ({line.removeprefix('changed: ')})" for line, n in changed)
            + "."
        )
    return text
