"""A stored population of one trial, and its re-simulation on the trial's own world.

Simulations are deterministic, so re-running a trial's final population on the
trial's task and robot gives exactly the behaviours its stored ``final_d_end`` came
from; ``show`` draws and films them, ``explain`` reads its user model on them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from prefevo.analysis.explain.stored import read_trial
from prefevo.config import TrialConfig
from prefevo.robot.evaluate import Behaviors, evaluate
from prefevo.store import Store, StoreError


@dataclass(frozen=True)
class Population:
    """A stored population of one trial, ready to re-simulate."""

    trial_id: int
    variant: str
    user_model: str | None
    config: TrialConfig
    generation: int
    """Generations completed when this population existed."""
    genomes: np.ndarray
    """``(n, 40)``."""
    ids: np.ndarray
    """``(n,)`` genome ids (unique within the trial)."""
    final: bool
    """Whether this is the trial's final population."""

    @property
    def label(self) -> str:
        kind = self.variant.upper()
        if self.user_model is not None and self.variant != "fs":
            kind += f" ({self.user_model})"
        when = "final population" if self.final else "population"
        return f"trial {self.trial_id}: {kind}, {when} at generation {self.generation}"


def population_at(store: Store, trial_id: int, generation: int | None = None) -> Population:
    """The trial's final population (``generation`` None) or its snapshot at ``generation``.

    The final population needs a finished trial; a snapshot can come from a trial
    still running. Raises StoreError naming the generations that are stored.
    """
    trial = read_trial(store, trial_id)
    row = trial.row

    def population(generation: int, genomes: np.ndarray, ids: np.ndarray) -> Population:
        return Population(
            trial_id=trial_id,
            variant=row.variant,
            user_model=row.user_model,
            config=trial.config,
            generation=generation,
            genomes=genomes,
            ids=ids,
            final=row.status == "done" and generation == row.generations_done,
        )

    if generation is None:
        if trial.result is None:
            # a person's session still in progress, say: show the snapshots it has
            stored = ", ".join(str(s.generation) for s in trial.snapshots) or "none yet"
            raise StoreError(
                f"trial {trial_id} is {row.status}, not finished: it has no final population "
                f"(pass --generation of one of its snapshots: {stored})"
            )
        return population(row.generations_done, trial.result.genomes, trial.result.ids)
    for snapshot in trial.snapshots:
        if snapshot.generation == generation:
            return population(generation, snapshot.genomes, snapshot.ids)
    stored = ", ".join(str(s.generation) for s in trial.snapshots) or "none"
    raise StoreError(
        f"trial {trial_id} has no population snapshot at generation {generation} "
        f"(stored generations: {stored})"
    )


def resimulate(
    config: TrialConfig,
    genomes: np.ndarray,
    *,
    threads: int | None = None,
    pose_every: int | None = None,
) -> Behaviors:
    """Run ``genomes`` again as the trial with ``config`` ran them: on its task and robot."""
    return evaluate(genomes, config.task, config.robot, threads=threads, pose_every=pose_every)


def pose_interval(task_steps: int, at_most: int = 10) -> int:
    """Record poses every k steps, k <= ``at_most`` dividing T/2 (so T/2 and T are frames)."""
    return math.gcd(task_steps // 2, at_most)


def simulate_population(
    population: Population, threads: int | None = None, at_most: int = 10
) -> Behaviors:
    """Re-run every genome of ``population`` on its trial's task and robot, recording poses.

    Poses are kept every :func:`pose_interval` (``at_most``) control steps.
    """
    every = pose_interval(population.config.task.steps, at_most)
    return resimulate(population.config, population.genomes, threads=threads, pose_every=every)
