"""What a finished trial gives: its records, its answers and its final population.

:func:`prefevo.run.lockstep.run_trial` and :meth:`prefevo.run.trial.Trial.result` return it; the
results store keeps it (:meth:`prefevo.store.Store.finish`) and the analysis reads its
summary and final population.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from prefevo.config import TrialConfig
from prefevo.run.final_choice import final_robot_index
from prefevo.store.records import GenerationRecord


@dataclass
class TrialResult:
    config: TrialConfig
    records: list[GenerationRecord]
    preferences: list[dict[str, int]]
    """Every answer: first and second policy ids, answer (+1 first, -1 second, 0), generation."""
    user_stopped_at: int | None
    """Generation at which the user stopped answering for good (None: never)."""
    final_genomes: np.ndarray
    final_ages: np.ndarray
    final_qualities: np.ndarray
    final_ids: np.ndarray
    final_d_end: np.ndarray
    user_model: bytes | None
    """The pickled UserModel (None for FS)."""
    cpu_seconds: float
    wall_seconds: float
    simulation_seconds: float = 0.0
    """Of wall_seconds, the share spent simulating this trial's robots."""
    coverage: list[int] | None = None
    """The arena's cells (prefevo.search.arena, 20 x 20 over Task.arena) any evaluation's
    final (x, y) reached, as flat indices; None where not recorded."""
    archive_size: int | None = None
    """Behaviours in novelty's archive at the end (None: no novelty objective)."""
    final_choice: int | None = None
    """The final robot's place in the final population where validation starts chose
    it (``TrialConfig.final_choice_starts``); None: the least ``final_d_end``."""
    final_choice_d_end: list[float] | None = None
    """Each member's mean dEnd from the validation starts (None: no validation)."""
    final_choice_runs: int = 0
    """The runs the validated choice simulated, beside the search's ``evaluations``."""

    @property
    def final_index(self) -> int:
        """The final robot's place in the final population (prefevo.run.final_choice)."""
        return final_robot_index({"final_choice": self.final_choice}, self.final_d_end)

    @property
    def generations(self) -> int:
        return len(self.records)

    @property
    def best_d_end(self) -> float:
        """The final robot's stored dEnd (the least, unless validation chose)."""
        return float(self.final_d_end[self.final_index])

    @property
    def final_best_genome(self) -> np.ndarray:
        return self.final_genomes[self.final_index]

    def summary(self) -> dict[str, Any]:
        """The JSON summary ``prefevo trial --json`` prints."""
        return {
            "variant": self.config.variant,
            "user_model": None if self.config.variant == "fs" else self.config.user_model,
            "seed": self.config.seed,
            "generations": self.generations,
            "best_d_end": self.best_d_end,
            "best_fitness": self.records[-1].best_fitness,
            "preferences": len(self.preferences),
            "user_stopped_at": self.user_stopped_at,
            "final_best_genome": [float(w) for w in self.final_best_genome],
            "cpu_seconds": self.cpu_seconds,
            "wall_seconds": self.wall_seconds,
            "simulation_seconds": self.simulation_seconds,
            **({} if self.coverage is None else {"coverage_cells": self.coverage}),
            **({} if self.archive_size is None else {"archive_size": self.archive_size}),
            **(
                {}
                if self.final_choice is None
                else {
                    "final_choice": self.final_choice,
                    "final_choice_d_end": self.final_choice_d_end,
                    "final_choice_runs": self.final_choice_runs,
                }
            ),
        }
