"""A study's numbers: each participant's, and each condition's trials as a cell.

Per participant (:class:`ParticipantRow`): their answers that stand and those they
undid, the minutes the pairs they answered were on their screen (``web_answers``:
``answered_at - shown_at``, the viewing time the page measured, summed over every
answer, undone ones too), their state, their trial's generations and final best dEnd
(a crowd's members share theirs), and how their answers agree with the surrogate's
rule and with the other members of their crowd (:mod:`prefevo.analysis.study.agreement`).

Per condition of the study file, its trials are one cell of a table
(:func:`prefevo.analysis.report.condition_tables.cells_table`), so that the study's table
and its tests are the experiment report's: the held-out outcome of each finished
trial (:func:`prefevo.analysis.report.held_out.trial_outcomes`, through
:func:`prefevo.analysis.report.experiment_data.load`, which stores it) and two-sided
Mann-Whitney tests between every two conditions. A crowd's trial is one trial of its
condition, whatever the number of its members.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from prefevo.analysis.report.condition_tables import ConditionTable, cells_table
from prefevo.analysis.report.experiment_cells import DEFAULT_REACHED_BELOW, Cell, ExperimentData
from prefevo.analysis.report.experiment_data import load, resolve_experiment
from prefevo.analysis.study.agreement import (
    Agreement,
    member_agreement,
    rule_agreement,
    shown_policies,
    standing,
    surrogate_rule,
)
from prefevo.analysis.study.data import (
    StudyFile,
    StudyParticipant,
    WebAnswer,
    participant_state,
    stored_study,
    study_participants,
    web_answers,
)
from prefevo.store import StoreError, TrialRow
from prefevo.vocabulary import PERSON_USER

if TYPE_CHECKING:
    from prefevo.store import Store
    from prefevo.vocabulary import Rule


@dataclass(frozen=True)
class MemberRow:
    """A crowd member's agreement with one other member of their crowd."""

    pseudonym: str
    agreement: Agreement


@dataclass(frozen=True)
class ParticipantRow:
    """One participant's numbers (see the module docstring)."""

    participant: StudyParticipant
    state: str
    """``answering``, ``done`` or ``left`` (:func:`.study_data.participant_state`)."""
    answers: int
    """Their answers that stand (a "can't tell" among them)."""
    undone: int
    minutes_answering: float
    generations: int
    generations_budget: int
    final_d_end: float | None
    """Their trial's final best dEnd (eq. 7), once it is done."""
    held_out_d_end: float | None
    """Their trial's held-out outcome, where computed."""
    rule: Rule
    rule_agreement: Agreement
    crowd: list[MemberRow]
    """Against each other member of their crowd, in the order they arrived (empty: no crowd)."""


@dataclass
class StudyData:
    """What the study's report shows, read once from a store."""

    study: StudyFile
    data: ExperimentData
    """The study's experiment, loaded as any experiment (engines, held-out outcomes)."""
    participants: list[ParticipantRow]
    cells: list[Cell]
    """One per condition of the study file, in its order, named after it."""

    def table(self, reached_below: float = DEFAULT_REACHED_BELOW) -> ConditionTable:
        """The conditions' table: a row each and the tests of every two of them."""
        pairs = [(a, b) for i, a in enumerate(self.cells) for b in self.cells[i + 1 :]]
        return cells_table(self.cells, pairs, self.data.seconds_per_answer, reached_below)

    def pooled_agreement(self, condition: str) -> Agreement:
        """The rule agreement of a condition's participants, their answers pooled."""
        rows = [p.rule_agreement for p in self.participants if p.participant.condition == condition]
        return Agreement(
            sum(a.judged for a in rows),
            sum(a.agree for a in rows),
            sum(a.cant_tell for a in rows),
            sum(a.other_cant_tell for a in rows),
            sum(a.unknown for a in rows),
        )


def load_study(
    store: Store,
    experiment: str | None = None,
    *,
    robust: bool = True,
    now: float | None = None,
    on_robust_progress: Any = None,
    recompute: bool = False,
    save: Any = None,
) -> StudyData:
    """Read the study ``experiment`` (default: the store's only experiment).

    ``robust``, ``recompute``, ``save``, ``on_robust_progress``: the held-out outcome's,
    as :func:`prefevo.analysis.report.experiment_data.load` takes them. ``now``: the time the
    participants' states are judged at (default: now). Raises StoreError where the
    experiment is no study.
    """
    name = resolve_experiment(store, experiment)
    study = stored_study(store, name)
    if study is None:
        raise StoreError(
            f"experiment {name!r} in {str(store.path)!r} is not a study (prefevo study "
            "makes one); prefevo report without --study reports it"
        )
    data = load(
        store,
        name,
        require_done=False,
        robust=robust,
        on_robust_progress=on_robust_progress,
        recompute=recompute,
        save=save,
    )
    people = study_participants(store, name)
    trials = {row.id: row for row in data.rows if row.user_model == PERSON_USER}
    trial_ids = sorted({p.trial_id for p in people if p.trial_id in trials})
    answers = web_answers(store, trial_ids)
    outcomes = _trial_outcomes(data)
    rows = []
    for trial_id in trial_ids:
        members = [p for p in people if p.trial_id == trial_id]
        rows += _participant_rows(
            store,
            trials[trial_id],
            members,
            answers,
            outcomes,
            study,
            time.time() if now is None else now,
        )
    order = {p.pseudonym: i for i, p in enumerate(people)}
    rows.sort(key=lambda r: order[r.participant.pseudonym])
    condition_of = {p.trial_id: p.condition for p in people}
    cells = [
        _condition_cell(
            condition.name,
            condition.variant,
            [row for row in trials.values() if condition_of.get(row.id) == condition.name],
            outcomes,
            robust,
        )
        for condition in study.conditions
    ]
    return StudyData(study, data, rows, cells)


@dataclass(frozen=True)
class _Outcome:
    """A finished trial's numbers as the loaded data's cells hold them."""

    curve: np.ndarray
    final: float
    answers: int
    robust: float
    held_out: float
    held_out_curve: list[Any]


def _trial_outcomes(data: ExperimentData) -> dict[int, _Outcome]:
    out = {}
    for cell in data.cells.values():
        for i, row in enumerate(cell.done):
            out[row.id] = _Outcome(
                cell.curves[i],
                float(cell.finals[i]),
                int(cell.answers[i]),
                math.nan if cell.robust is None else float(cell.robust[i]),
                math.nan if cell.held_out is None else float(cell.held_out[i]),
                cell.held_out_curves[i] if cell.held_out_curves else [],
            )
    return out


def _condition_cell(
    name: str, variant: str, rows: list[TrialRow], outcomes: dict[int, _Outcome], robust: bool
) -> Cell:
    """The trials of one study condition as a cell of its own (named after it)."""
    rows = sorted(rows, key=lambda row: row.id)
    done = [row for row in rows if row.id in outcomes]
    known = [outcomes[row.id] for row in done]
    cell = Cell(
        variant,
        PERSON_USER,
        rows,
        [o.curve for o in known],
        done,
        np.array([o.final for o in known], dtype=np.float64),
        np.array([o.answers for o in known], dtype=np.int64),
        name=name,
    )
    if robust:
        cell.robust = np.array([o.robust for o in known], dtype=np.float64)
        cell.held_out = np.array([o.held_out for o in known], dtype=np.float64)
        cell.held_out_curves = [o.held_out_curve for o in known]
    return cell


def _participant_rows(
    store: Store,
    trial: TrialRow,
    members: list[StudyParticipant],
    answers: dict[tuple[int, int | None], list[WebAnswer]],
    outcomes: dict[int, _Outcome],
    study: StudyFile,
    now: float,
) -> list[ParticipantRow]:
    """The rows of the participants of one trial (a crowd's members, or its one person)."""
    own = {p.pseudonym: answers.get((trial.id, p.member), []) for p in members}
    shown = [a for given in own.values() for a in standing(given)]
    keys = {key for a in shown for key in (a.first_key, a.second_key)}
    policies = shown_policies(store, trial.id, keys)
    rule = surrogate_rule(trial.config_json)
    budget = int(json.loads(trial.config_json)["generations"])
    outcome = outcomes.get(trial.id)
    held_out = None if outcome is None or math.isnan(outcome.held_out) else outcome.held_out
    rows = []
    for person in members:
        given = own[person.pseudonym]
        last = max((a.answered_at for a in standing(given)), default=None)
        crowd = [
            MemberRow(other.pseudonym, member_agreement(given, own[other.pseudonym]))
            for other in members
            if other.member is not None and other.pseudonym != person.pseudonym
        ]
        rows.append(
            ParticipantRow(
                participant=person,
                state=participant_state(
                    trial.status == "done",
                    person.consented_at,
                    last,
                    study.time_limit_minutes,
                    now,
                ),
                answers=len(standing(given)),
                undone=sum(1 for a in given if a.undone),
                minutes_answering=sum(max(0.0, a.answered_at - a.shown_at) for a in given) / 60,
                generations=trial.generations_done,
                generations_budget=budget,
                final_d_end=None if outcome is None else outcome.final,
                held_out_d_end=held_out,
                rule=rule,
                rule_agreement=rule_agreement(given, policies, rule),
                crowd=crowd,
            )
        )
    return rows
