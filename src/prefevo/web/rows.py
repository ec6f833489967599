"""The rows a person's session keeps in its store's ``web_*`` tables, as dataclasses
(the tables: :mod:`prefevo.store.schema`; who writes them: :mod:`prefevo.web.db`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class StoredAnswer:
    """One row of ``web_answers``. ``answer`` is relative to the search's pair order:
    +1 the first policy preferred, -1 the second, 0 can't tell."""

    id: int
    request_id: str
    question: int
    generation: int
    first_key: int
    second_key: int
    left_key: int
    right_key: int
    choice: str
    answer: int
    shown_at: float
    """When the page showed the pair to the person: ``answered_at`` minus the viewing
    time the page measured (time.time() of the server's clock, as ``answered_at``)."""
    answered_at: float
    undone_at: float | None
    undo_request_id: str | None
    member: int | None = None
    """The crowd's person who gave it (prefevo.web.study.crowd); None: a session's one person."""

    def as_dict(self) -> dict[str, Any]:
        out = dict(self.__dict__)
        if out["member"] is None:
            del out["member"]  # a session's one person: the answer as it always read
        return out

    def preference(self) -> dict[str, int]:
        """The answer as the trial's preference (the store's ``preferences`` row)."""
        out = {
            "first": self.first_key,
            "second": self.second_key,
            "answer": self.answer,
            "generation": self.generation,
        }
        if self.member is not None:
            out["member"] = self.member
        return out


LEGACY_ANSWER_COLUMNS = (
    "id, request_id, question, generation, first_key, second_key, left_key, right_key, "
    "choice, answer, shown_at, answered_at, undone_at, undo_request_id"
)
"""The columns of an earlier session file's answers (one person, no member)."""
ANSWER_COLUMNS = LEGACY_ANSWER_COLUMNS + ", member"


@dataclass(frozen=True)
class Checkpoint:
    generation: int
    """Generations completed when it was taken (the trial's next step is this one)."""
    answers: int
    """Answers the trial had recorded in P by then."""
    blob: bytes


Snapshot = tuple[int, Any, Any, Any]
"""(generation, genomes, ids, ages) of a population, as the store keeps them."""
