"""Which member of the final population is the trial's final robot.

The paper's choice, and the default: the member with the least stored dEnd (eq. 7),
from the exact start, or under fresh starts the mean over the starts it was last run
from. Beyond the paper, ``TrialConfig.final_choice_starts = K``: every member is run
again from K validation starts and the one with the least mean dEnd is taken.
docs/measurements/peers.md found why: a quality-diversity archive under fresh starts
keeps each elite at its luckiest draw, so the stored dEnd chooses the luckiest, not
the best; a choice by starts of its own reads what the project calls a behaviour.

The validation starts are the held-out starts' kind (hips turned uniformly within
:data:`~prefevo.run.robustness.ROBUST_DEGREES`), drawn from a seed of their own,
:data:`VALIDATION_SEED`: no search draws from it and none of them is a held-out
start, so a trial judged from the held-out starts was never chosen on them. They are
the same for every trial, as the held-out starts are, so that a choice repeats bit
for bit and trials are chosen on common draws.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from prefevo.run.robustness import ROBUSTNESS_SEED, held_out_d_ends

if TYPE_CHECKING:
    from prefevo.robot.parameters import RobotParameters
    from prefevo.task import Task

VALIDATION_SEED = ROBUSTNESS_SEED + 1
"""The validation starts' seed (the held-out starts': ``ROBUSTNESS_SEED``)."""


def validation_d_ends(
    genomes: np.ndarray,
    task: Task,
    robot: RobotParameters,
    count: int,
    *,
    threads: int | None = None,
) -> np.ndarray:
    """``(n, count)``: each genome's dEnd (eq. 7) from the ``count`` validation starts."""
    return held_out_d_ends(
        genomes, task, robot, starts=count, threads=threads, seed=VALIDATION_SEED
    )


def final_robot_index(summary: dict[str, Any], final_d_end: np.ndarray) -> int:
    """The final robot's place in a stored final population: the validated choice
    where the trial made one (its summary's ``final_choice``), else the least dEnd."""
    chosen = summary.get("final_choice")
    return int(np.argmin(final_d_end)) if chosen is None else int(chosen)


__all__ = ["VALIDATION_SEED", "final_robot_index", "validation_d_ends"]
