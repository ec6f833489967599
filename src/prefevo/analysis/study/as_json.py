"""The numbers of a study's report as a JSON-ready dict (``prefevo report STUDY.db --json``).

The same numbers as the report's tables (:mod:`prefevo.analysis.study.report`): per
participant, per condition, and the tests between conditions, with null where a
value does not exist, so that the output is strict JSON. A condition's numbers are
those of a cell of the experiment report (:func:`prefevo.analysis.report.as_json.row_numbers`).
"""

from __future__ import annotations

from typing import Any

from prefevo.analysis.report.as_json import experiment_numbers, row_numbers, test_numbers
from prefevo.analysis.report.experiment_cells import DEFAULT_REACHED_BELOW
from prefevo.analysis.study.agreement import Agreement
from prefevo.analysis.study.results import ParticipantRow, StudyData

STATES = ("answering", "done", "left")

#: The equation each surrogate rule is (what the report's tables call it).
RULE_EQUATIONS = {"edge_and_end": "eq. 5", "edge": "eq. 8"}


def rule_numbers(agreement: Agreement) -> dict[str, Any]:
    """``{"judged", "agree", "share", "cant_tell", "rule_cant_tell", "unknown"}``."""
    return {
        "judged": agreement.judged,
        "agree": agreement.agree,
        "share": agreement.share,
        "cant_tell": agreement.cant_tell,
        "rule_cant_tell": agreement.other_cant_tell,
        "unknown": agreement.unknown,
    }


def participant_numbers(row: ParticipantRow) -> dict[str, Any]:
    person = row.participant
    return {
        "pseudonym": person.pseudonym,
        "platform_id": person.platform_id,
        "condition": person.condition,
        "trial_id": person.trial_id,
        "member": person.member,
        "state": row.state,
        "answers": row.answers,
        "undone": row.undone,
        "minutes_answering": row.minutes_answering,
        "generations": row.generations,
        "generations_budget": row.generations_budget,
        "final_best_d_end": row.final_d_end,
        "held_out_d_end": row.held_out_d_end,
        "rule": row.rule,
        "rule_agreement": rule_numbers(row.rule_agreement),
        "crowd_agreement": [
            {
                "with": other.pseudonym,
                "judged": other.agreement.judged,
                "agree": other.agreement.agree,
                "share": other.agreement.share,
                "cant_tell": other.agreement.cant_tell,
                "other_cant_tell": other.agreement.other_cant_tell,
            }
            for other in row.crowd
        ],
    }


def study_numbers(study: StudyData, reached_below: float = DEFAULT_REACHED_BELOW) -> dict[str, Any]:
    """The study report's numbers, ready for json.dumps; the shape is docs/analysis.md's
    (and ``prefevo report --help``'s)."""
    table = study.table(reached_below)
    by_key = {row.key: row for row in table.rows}
    conditions = []
    for condition, cell in zip(study.study.conditions, study.cells, strict=True):
        people = [p for p in study.participants if p.participant.condition == condition.name]
        conditions.append(
            {
                "condition": condition.name,
                "variant": condition.variant,
                "user_model": condition.user_model,
                "crowd": condition.crowd,
                "places": condition.places,
                "participants": len(people),
                "states": {s: sum(1 for p in people if p.state == s) for s in STATES},
                "trials": len(cell.rows),
                "rule_agreement": rule_numbers(study.pooled_agreement(condition.name)),
                **row_numbers(by_key[cell.key]),
            }
        )
    return {
        "study": study.study.name,
        "reached_below": reached_below,
        **experiment_numbers(study.data),
        "participants": [participant_numbers(row) for row in study.participants],
        "conditions": conditions,
        "outcome": table.outcome,
        "tests": test_numbers(table.comparisons),
        "tests_exact_start": test_numbers(table.exact_comparisons),
    }
