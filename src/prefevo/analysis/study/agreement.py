"""How a study's participants answered: against the paper's surrogate user, and
against each other in a crowd.

**The surrogate's rule on the same pairs.** Each answer of the web page names the two
policies shown by their ids in the search (``web_answers.first_key``, ``second_key``,
the keys :mod:`prefevo.web.replay` caches a replay under). Every checkpoint of a
person's trial (``web_checkpoints``) pickles the policies shown so far with what they
did, the dEdge (eq. 6) and dEnd (eq. 7) the surrogate reads, so the rule is applied
to the very walks the person watched, with no simulation. The rule is the one the
trial's surrogate would follow (:attr:`prefevo.variants.Variant.surrogate_rule`):
PPL's eq. 5, the lower (dEdge + dEnd) / 2, or FS-PPL's eq. 8, the lower dEdge (or eq. 5
where the trial's ``fs_ppl_prefers`` says so).

Only the answers that stand count. Left out of the share, each counted: the person's
"can't tell", the pairs the rule cannot tell apart (equal criteria), and pairs no
checkpoint holds yet (answers since the last generation boundary of a trial that
never reached another, or a compact store, which keeps no checkpoints).

**Each other, in a crowd.** Two members of a crowd agree on a pair both answered when
they preferred the same policy; a pair either of them could not tell is left out and
counted.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from prefevo.analysis.study.data import WebAnswer

if TYPE_CHECKING:
    from prefevo.store import Store
    from prefevo.users.base import ShownPolicy
    from prefevo.vocabulary import Rule


@dataclass(frozen=True)
class Agreement:
    """How often two answerers preferred the same policy of the same pairs."""

    judged: int
    """Pairs both answered with a preference."""
    agree: int
    cant_tell: int
    """Pairs left out because the participant could not tell."""
    other_cant_tell: int = 0
    """Pairs left out because the other side could not tell (the rule: equal criteria)."""
    unknown: int = 0
    """Pairs left out because no checkpoint holds their policies (the rule only)."""

    @property
    def share(self) -> float | None:
        """The share of the judged pairs they agree on (None: none judged)."""
        return self.agree / self.judged if self.judged else None


def surrogate_rule(config_json: str) -> Rule:
    """The rule a trial's surrogate user would answer by: eq. 5 or eq. 8."""
    from prefevo.config import stored_trial_config
    from prefevo.variants import trial_variant

    config = stored_trial_config(config_json)
    rule = trial_variant(config.variant, config.fs_ppl_prefers).surrogate_rule
    if rule is None:
        raise ValueError(f"a {config.variant} trial asks no user")
    return rule


def rule_answer(rule: Rule, first: ShownPolicy, second: ShownPolicy) -> int:
    """The paper's surrogate's answer on a pair: +1 first, -1 second, 0 equal."""
    from prefevo.users.surrogate import fs_ppl_preference, ppl_preference

    if rule == "edge_and_end":
        return ppl_preference(first, second)  # eq. 5
    return fs_ppl_preference(first, second)  # eq. 8


def shown_policies(store: Store, trial_id: int, keys: set[int]) -> dict[int, ShownPolicy]:
    """The policies of ``keys`` as the trial showed them, from its checkpoints, the
    latest first (an undo deletes the checkpoints after the answer it takes back, so
    that every one kept agrees with the answers that stand); the keys none holds are
    left out."""
    if not keys or "web_checkpoints" not in store.tables():
        return {}
    from prefevo.run.checkpoints import loads

    found: dict[int, ShownPolicy] = {}
    # one blob at a time: a long trial keeps a checkpoint per query round
    generations = store.query(
        "SELECT generation FROM web_checkpoints WHERE trial_id = ? ORDER BY generation DESC",
        (trial_id,),
    )
    for (generation,) in generations:
        ((blob,),) = store.query(
            "SELECT blob FROM web_checkpoints WHERE trial_id = ? AND generation = ?",
            (trial_id, generation),
        )
        shown = loads(bytes(blob))["trial"]["shown"]
        for key, policy in zip(shown.ids, shown.policies, strict=True):
            if key in keys:
                found.setdefault(int(key), policy)
        if len(found) == len(keys):
            break
    return found


def standing(answers: Sequence[WebAnswer]) -> list[WebAnswer]:
    """The answers not undone: those the trial's P holds."""
    return [a for a in answers if not a.undone]


def rule_agreement(
    answers: Sequence[WebAnswer], policies: dict[int, ShownPolicy], rule: Rule
) -> Agreement:
    """A participant's standing answers against the rule on the same pairs."""
    judged = agree = cant_tell = rule_ties = unknown = 0
    for answer in standing(answers):
        if answer.answer == 0:
            cant_tell += 1
            continue
        first, second = policies.get(answer.first_key), policies.get(answer.second_key)
        if first is None or second is None:
            unknown += 1
            continue
        expected = rule_answer(rule, first, second)
        if expected == 0:
            rule_ties += 1
            continue
        judged += 1
        agree += int(expected == answer.answer)
    return Agreement(judged, agree, cant_tell, rule_ties, unknown)


def member_agreement(mine: Sequence[WebAnswer], theirs: Sequence[WebAnswer]) -> Agreement:
    """Two crowd members' standing answers on the questions both answered."""
    other = {a.question: a for a in standing(theirs)}
    judged = agree = cant_tell = other_cant_tell = 0
    for answer in standing(mine):
        match = other.get(answer.question)
        if match is None:
            continue
        if answer.answer == 0:
            cant_tell += 1
        elif match.answer == 0:
            other_cant_tell += 1
        else:
            judged += 1
            agree += int(answer.answer == match.answer)
    return Agreement(judged, agree, cant_tell, other_cant_tell)
