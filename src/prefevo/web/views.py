"""What the HTTP endpoints read of a session: the live panel, the pair on screen, the
best robot so far and the answers, as JSON-ready dicts.

Each view takes the session's lock only to copy what it reads, and simulates the
replays it needs (:class:`~prefevo.web.replay.ReplayCache`) after letting it go.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from prefevo.web.session import Session


def state(session: Session, member: int | None = None) -> dict[str, Any]:
    """The live panel: answers given, generation, best distance, its history. For a
    crowd's ``member`` (prefevo.web.study.crowd): their own answers, and ``waiting`` while
    the pair they answered waits for the others'."""
    with session.cond:
        live = session.live
        records = list(session.records)
        pending = session.pending
        waiting = session.waiting_for_others(member)
        if session.error is not None:
            status = "error"
        elif waiting:
            status = "waiting"
            pending = None  # not theirs to answer again
        elif pending is not None:
            status = "answer"
        elif live is not None and live.finished:
            status = "finished"
        elif live is not None and live.trial.user is not None and not live.trial.user_answering:
            status = "done-asking"
        else:
            status = "evolving"
        answers = session.db.count_answers(member=member)
    best_so_far = min((r["best_d_end"] for r in records), default=None)
    return {
        "variant": session.config.variant,
        "status": status,
        "error": session.error,
        "question": None if pending is None else pending.question,
        # with the question, tells the page when the pair was offered anew (a
        # restart, an undo elsewhere): it then reloads it and restarts its clock
        "prepared_at": None if pending is None else pending.prepared_at,
        "preferences": answers,
        "generation": len(records),
        "generations": session.config.generations,
        "best_d_end": best_so_far,
        "history": [[r["generation"], r["best_d_end"]] for r in records],
        "can_undo": answers > 0 and member is None,
    }


def pair(session: Session, member: int | None = None) -> dict[str, Any] | None:
    """The pair on screen with both replays, left and right as shown; None if none
    (or if the crowd's ``member`` has answered it)."""
    with session.cond:
        pending = None if session.waiting_for_others(member) else session.pending
    if pending is None:
        return None
    left, right = pending.left, pending.right
    replays = session.replays.ensure(
        [left.key, right.key], [left.genome, right.genome], [left.start_hips, right.start_hips]
    )
    return {
        "question": pending.question,
        "generation": pending.asked.generation,
        "prepared_at": pending.prepared_at,
        "left": {"key": left.key, "replay": replays[0]},
        "right": {"key": right.key, "replay": replays[1]},
    }


def best(session: Session) -> dict[str, Any] | None:
    """The robot of the current population that ends nearest the target (eq. 7)."""
    with session.cond:
        robot = session.best_robot
    if robot is None:
        return None
    (replay,) = session.replays.ensure([robot.key], [robot.genome])
    return {
        "key": robot.key,
        "d_end": robot.d_end,
        "generation": robot.generation,
        "replay": replay,
    }


def answers(
    session: Session, include_undone: bool = True, member: int | None = None
) -> list[dict[str, Any]]:
    """The stored answers (the undone ones too, unless ``include_undone`` is False); a
    crowd's ``member``'s own only (a crowd's answers are never undone)."""
    if member is not None:
        return [a.as_dict() for a in session.db.member_answers(member)]
    return [a.as_dict() for a in session.db.answers(include_undone=include_undone)]
