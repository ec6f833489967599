"""Running trials: many stepped together, their robots simulated in one batch per
world, or one alone to its end (:func:`run_trial`, a lockstep of one).

Each :class:`~prefevo.run.trial.Trial` is ask/tell at the generation level, so a driver
can ask every trial for its genomes, simulate the genomes of all trials of a world
(robot and task) in one :func:`~prefevo.robot.evaluate.evaluate` call, and tell each
trial its share. A robot's behaviour does not depend on the batch it is simulated
in, so a trial's result is bit-identical alone or beside any others.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from prefevo.config import TrialConfig
from prefevo.robot.evaluate import evaluate
from prefevo.run.trial import Trial
from prefevo.run.trial_result import TrialResult
from prefevo.store.records import GenerationRecord

if TYPE_CHECKING:
    from prefevo.robot.parameters import RobotParameters
    from prefevo.task import Task


def step_in_lockstep(
    trials: Sequence[Trial],
    threads: int = 1,
    on_error: Callable[[Trial, Exception], None] | None = None,
) -> list[GenerationRecord | None]:
    """One generation of every trial, their robots simulated together.

    Trials of the same world (robot and task) share one :func:`evaluate` call, so
    the engine steps many robots per call, near MuJoCo's own speed; each trial's
    share of the simulation time is counted into its budget. ``on_error``: called
    with a trial whose own ask or tell raised (its record is then None) instead of
    raising, so that one failing trial does not stop the others.
    """
    records: dict[int, GenerationRecord] = {}

    def failed(trial: Trial, error: Exception) -> None:
        if on_error is None:
            raise error
        trial.forget_ask()
        on_error(trial, error)

    worlds: dict[tuple[Task, RobotParameters], list[Trial]] = {}
    for trial in trials:
        worlds.setdefault((trial.config.task, trial.config.robot), []).append(trial)
    for (task, robot), group in worlds.items():
        asked: list[tuple[Trial, np.ndarray]] = []
        for trial in group:
            try:
                asked.append((trial, trial.ask()))
            except Exception as error:
                failed(trial, error)
        if not asked:
            continue
        genomes = np.concatenate([g for _, g in asked])
        # a world with fresh starts: each trial chose its rows' starts (one world, one way)
        hips = None
        if task.fresh_starts:
            parts = [trial.asked_starts for trial, _ in asked]
            hips = np.concatenate([p for p in parts if p is not None])
        cpu, wall = time.process_time(), time.perf_counter()
        behaviors = evaluate(genomes, task, robot, threads=threads, hip_angles=hips)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        start = 0
        for trial, part in asked:
            stop = start + len(part)
            share = len(part) / len(genomes)
            try:
                records[id(trial)] = trial.tell(
                    behaviors.take(slice(start, stop)), (cpu * share, wall * share)
                )
            except Exception as error:
                failed(trial, error)
            start = stop
    return [records.get(id(t)) for t in trials]


def run_in_lockstep(
    trials: Sequence[Trial],
    *,
    threads: int = 1,
    generations: int | None = None,
    on_generation: Callable[[Trial, GenerationRecord], None] | None = None,
    on_error: Callable[[Trial, Exception], None] | None = None,
) -> None:
    """Step the trials together until each is done or has run ``generations`` more.

    ``on_error``: as :func:`step_in_lockstep`'s; a trial that failed is not stepped again.
    """
    limit = {id(t): np.inf if generations is None else t.generation + generations for t in trials}
    failed: set[int] = set()

    def record_failure(trial: Trial, error: Exception) -> None:
        failed.add(id(trial))
        if on_error is not None:
            on_error(trial, error)

    while True:
        running = [
            t for t in trials if not t.done and id(t) not in failed and t.generation < limit[id(t)]
        ]
        if not running:
            return
        records = step_in_lockstep(running, threads, None if on_error is None else record_failure)
        if on_generation is not None:
            for trial, record in zip(running, records, strict=True):
                if record is not None:
                    on_generation(trial, record)


def run_trial(
    config: TrialConfig,
    *,
    threads: int = 1,
    resume_from: bytes | None = None,
    on_generation: Callable[[GenerationRecord], None] | None = None,
    on_checkpoint: Callable[[int, bytes], None] | None = None,
) -> TrialResult:
    """Run a trial to the end of its budget.

    Args:
        resume_from: a checkpoint to continue from.
        on_generation: called with each generation's record.
        on_checkpoint: called with (generation, checkpoint bytes) every
            ``config.checkpoint_every`` generations.
    """
    trial = (
        Trial(config, threads=threads)
        if resume_from is None
        else Trial.restore(resume_from, config)
    )
    trial.threads = threads

    def after(trial: Trial, record: GenerationRecord) -> None:
        if on_generation is not None:
            on_generation(record)
        if on_checkpoint is not None and trial.generation % config.checkpoint_every == 0:
            on_checkpoint(trial.generation, trial.checkpoint())

    # a lockstep of one: the path an experiment's workers take, alone
    run_in_lockstep([trial], threads=threads, on_generation=after)
    return trial.result()
