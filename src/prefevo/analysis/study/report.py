"""A study's report (``prefevo report STUDY.db``): its participants and its conditions.

Written as ``report.md`` and ``report.html`` from one
:class:`~prefevo.analysis.report.document.Document`, as the experiment report is. Its
sections: each participant (their answers, minutes, state, trial, and how their
answers agree with the surrogate's rule and with the rest of their crowd), each
crowd's agreement among its members, each condition's trials in the experiment
report's table with its Mann-Whitney tests, the engines, and the study file as
stored. The numbers are :mod:`prefevo.analysis.study.results`'s; as JSON,
:func:`prefevo.analysis.study.as_json.study_numbers`.
"""

from __future__ import annotations

import datetime
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from prefevo import __version__
from prefevo.analysis.report.document import Document
from prefevo.analysis.report.experiment_cells import DEFAULT_REACHED_BELOW
from prefevo.analysis.report.tables import add_comparisons, table_rows
from prefevo.analysis.report.trial_engines import engines_sentence
from prefevo.analysis.report.write import write_document
from prefevo.analysis.study.agreement import Agreement
from prefevo.analysis.study.as_json import RULE_EQUATIONS, STATES
from prefevo.analysis.study.results import StudyData, load_study
from prefevo.engine import engine_line

if TYPE_CHECKING:
    from prefevo.store import Store


def write_study_report(
    store: Store,
    out_dir: str | Path,
    experiment: str | None = None,
    *,
    reached_below: float = DEFAULT_REACHED_BELOW,
    robust: bool = True,
    on_robust_progress: Any = None,
    held_out: dict[str, Any] | None = None,
) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.html`` of the study ``experiment`` under
    ``out_dir``; ``held_out``: ``recompute`` and ``save`` of the held-out outcome.
    Raises StoreError where the experiment is no study."""
    if not math.isfinite(reached_below) or reached_below <= 0:
        raise ValueError(f"the reached-target threshold must be > 0, got {reached_below!r}")
    study = load_study(
        store, experiment, robust=robust, on_robust_progress=on_robust_progress, **(held_out or {})
    )
    return write_document(study_document(store, study, reached_below), Path(out_dir))


def _num(value: float | None, digits: int = 3) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _share(agreement: Agreement) -> str:
    share = agreement.share
    if share is None:
        return "n/a"
    return f"{agreement.agree}/{agreement.judged} ({100 * share:.0f}%)"


def _left_out(agreement: Agreement, other: str) -> str:
    parts = [f"can't tell {agreement.cant_tell}"]
    if agreement.other_cant_tell:
        parts.append(f"{other} can't tell {agreement.other_cant_tell}")
    if agreement.unknown:
        parts.append(f"pair not in a checkpoint {agreement.unknown}")
    return ", ".join(parts)


def participant_rows(study: StudyData) -> tuple[list[str], list[list[str]]]:
    header = [
        "participant",
        "platform id",
        "condition",
        "state",
        "answers (standing)",
        "undone",
        "minutes answering",
        "generations",
        "final best dEnd",
        "held-out dEnd",
        "surrogate's rule",
        "agrees with the rule",
        "left out",
        "agrees with the crowd",
    ]
    rows = []
    for row in study.participants:
        person = row.participant
        crowd = "; ".join(f"{m.pseudonym} {_share(m.agreement)}" for m in row.crowd)
        rows.append(
            [
                person.pseudonym,
                person.platform_id or "-",
                person.condition,
                row.state,
                str(row.answers),
                str(row.undone),
                f"{row.minutes_answering:.1f}",
                f"{row.generations}/{row.generations_budget}",
                _num(row.final_d_end),
                _num(row.held_out_d_end),
                RULE_EQUATIONS[row.rule],
                _share(row.rule_agreement),
                _left_out(row.rule_agreement, "the rule"),
                crowd or "-",
            ]
        )
    return header, rows


def crowd_rows(study: StudyData, condition: str) -> list[list[str]]:
    """Every two members of a crowd condition, once."""
    members = [p for p in study.participants if p.participant.condition == condition]
    seen: set[frozenset[str]] = set()
    rows = []
    for row in members:
        for other in row.crowd:
            pair = frozenset((row.participant.pseudonym, other.pseudonym))
            if pair in seen:
                continue
            seen.add(pair)
            a = other.agreement
            rows.append(
                [
                    row.participant.pseudonym,
                    other.pseudonym,
                    str(a.judged),
                    _share(a),
                    str(a.cant_tell + a.other_cant_tell),
                ]
            )
    return rows


def condition_rows(study: StudyData) -> list[list[str]]:
    rows = []
    for condition, cell in zip(study.study.conditions, study.cells, strict=True):
        people = [p for p in study.participants if p.participant.condition == condition.name]
        states = ", ".join(f"{sum(1 for p in people if p.state == s)} {s}" for s in STATES)
        rows.append(
            [
                condition.name,
                condition.variant,
                condition.user_model,
                "-" if condition.crowd is None else f"{condition.crowd} answers a pair",
                f"{len(people)} of {condition.places} ({states})",
                str(len(cell.rows)),
                _share(study.pooled_agreement(condition.name)),
            ]
        )
    return rows


def study_document(
    store: Store, study: StudyData, reached_below: float = DEFAULT_REACHED_BELOW
) -> Document:
    """The study report's content; see the module docstring."""
    data = study.data
    doc = Document(f"prefevo study report: {study.study.name}")
    if data.mixed_engines:
        doc.paragraph(f"**{data.mixed_engines}**")
    now = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    done = sum(1 for row in data.rows if row.status == "done")
    doc.paragraph(
        f"Results store {store.path} (read-only), study {study.study.name}: "
        f"{len(study.participants)} participants in {len(study.study.conditions)} "
        f"conditions, {done} of {len(data.rows)} trials finished. Written {now} with "
        f"prefevo {__version__}. " + engines_sentence(data.engines)
    )

    doc.heading(1, "Participants")
    doc.paragraph(
        'Answers: those that stand ("can\'t tell" among them), and those undone. Minutes '
        "answering: the time the pairs they answered were on their screen (web_answers' "
        "answered_at - shown_at, the viewing time the page measured), summed over every "
        "answer, undone ones too. State: done once their trial has run its generations; "
        "left past the time limit or after 10 minutes without an answer; else answering "
        "(judged now, from the store: a participant watching a pair without answering "
        "looks silent). Generations and the final best dEnd (eq. 7) are their trial's, a "
        "crowd's shared by its members; the held-out dEnd is its final best robot's mean "
        "from the 20 held-out starts."
    )
    doc.paragraph(
        "Agreement with the surrogate's rule: for each answer that stands, what the "
        "paper's surrogate user of their trial would have answered on the same two "
        "robots, from what those walks did as the trial's checkpoints keep it (PPL: eq. "
        "5, the lower (dEdge + dEnd) / 2; FS-PPL: eq. 8, the lower dEdge), and the share "
        'of the answers that agree. Left out and counted: their "can\'t tell", pairs the '
        "rule cannot tell apart, and pairs no checkpoint holds yet (the last answers of "
        "a trial that stopped between two generation boundaries). Agreement with the "
        "crowd: with each other member, on the pairs both answered with a preference."
    )
    if study.participants:
        doc.table(*participant_rows(study))
    else:
        doc.paragraph("No participant has agreed yet.")

    crowds = [c for c in study.study.conditions if c.crowd is not None]
    if crowds:
        doc.heading(1, "Agreement within crowds")
        for condition in crowds:
            doc.heading(2, f"{condition.name}: a crowd of its participants, one trial")
            rows = crowd_rows(study, condition.name)
            if rows:
                header = ["member", "member", "pairs both preferred", "agree", "can't tell"]
                doc.table(header, rows)
            else:
                doc.paragraph("Fewer than two members so far.")

    doc.heading(1, "Results per condition")
    doc.paragraph(
        "Each participant's trial is one trial of their condition (a crowd's one trial "
        "is one, whatever its members). Its outcome is measured where selection never "
        "looked: its final best robot from 20 held-out starts, hips turned by up to 0.5 "
        "degrees (the experiment report's held-out outcome); the exact-start columns are "
        "the paper's measure. The tests are two-sided Mann-Whitney U between every two "
        "conditions (scipy.stats.mannwhitneyu), with Cliff's delta (negative: the first "
        "got closer to the light), not corrected for multiple comparisons."
        + (
            " The held-out outcomes were computed under "
            + "; ".join(engine_line(e) for e in data.held_out_engines)
            + " (stored with the trials)."
            if data.held_out_engines
            else " No trial has finished yet: no held-out outcome."
            if not done
            else " The held-out outcome was not computed (--no-robust)."
        )
    )
    doc.table(
        [
            "condition",
            "variant",
            "user model",
            "crowd",
            "participants",
            "trials",
            "agrees with the rule (pooled)",
        ],
        condition_rows(study),
    )
    table = study.table(reached_below)
    doc.table(*table_rows(table, "condition"))
    if table.comparisons:
        add_comparisons(doc, table, "The same tests from the exact start only (not an outcome):")
    else:
        doc.paragraph("No two conditions have finished trials to compare yet.")

    doc.heading(1, "Engine")
    if data.engines:
        doc.table(["engine", "trials"], [[line, str(n)] for line, n in data.engines.items()])
    else:
        doc.paragraph("No trial has started yet.")
    doc.heading(1, "Study file")
    stored = dict(store.experiment_config(study.study.name).get("study", {}))
    if stored.get("completion_code") is not None:
        # what a participant shows to be paid: a report may be shared, the code must not be
        stored["completion_code"] = "(in the store, not repeated here)"
    doc.code(json.dumps(stored, indent=2, sort_keys=True), "json")
    return doc
