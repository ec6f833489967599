"""What runs on a worker: a group of trials continued in lockstep for one chunk.

:func:`run_group` restores each trial of a group from its checkpoint, steps them
together (one simulation call takes every trial's new robots,
:func:`prefevo.run.lockstep.run_in_lockstep`) and returns each trial's new records,
checkpoint and snapshots for the driver to store. :func:`executor` gives the driver
its workers: local processes (spawned clean, ending with the driver, reporting
their progress between chunks) or a Dask distributed cluster.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from prefevo.config import stored_trial_config
from prefevo.errors import ConfigError
from prefevo.run.offload import die_with_parent

SNAPSHOT_EVERY = 5
"""Generations between two stored population snapshots (what ``prefevo explain`` samples)."""


def run_group(
    items: list[tuple[str, bytes | None]],
    generations: int,
    threads: int = 1,
    on_generation: Callable[[int, Any], None] | None = None,
    ticket: int | None = None,
    unit: str = "gen",
) -> list[dict[str, Any]]:
    """Continue a group of trials in lockstep for up to ``generations`` generations
    (runs on a worker). ``items``: each trial's config JSON and checkpoint (None: new).

    Returns, per trial, its new generation records, all its preferences so far, its
    new checkpoint, population snapshots every :data:`SNAPSHOT_EVERY` generations and
    at the chunk's end, and its final result once it is done; or, for a trial that
    raised, ``{"error": message}`` (the others go on). ``on_generation`` (in-process
    only): called with the trial's index in ``items`` and each new record. ``ticket``:
    in a local worker, the generations computed are sent to the driver under this
    number every :data:`LIVE_EVERY` seconds (they are stored only with the chunk), in
    ``unit``: generations, or simulated runs up to each trial's budget
    (prefevo.run.driver.Progress).
    """
    # the engine (MuJoCo, scikit-learn) loads in the workers only, not in the driver
    from prefevo.run.lockstep import run_in_lockstep
    from prefevo.run.trial import Trial

    trials = []
    for config_json, checkpoint in items:
        config = stored_trial_config(config_json)
        trial = Trial(config) if checkpoint is None else Trial.restore(checkpoint, config)
        trial.threads = threads
        trials.append(trial)
    starts = [t.generation for t in trials]
    snapshots: dict[int, list] = {id(t): [] for t in trials}
    errors: dict[int, str] = {}
    index = {id(t): i for i, t in enumerate(trials)}

    live = _LiveReport(ticket)

    def done_work(trial: Trial) -> int:
        return work_of(trial.config, unit, trial.generation, trial.evaluations)

    counted = {id(t): done_work(t) for t in trials}

    def after(trial: Trial, record: Any) -> None:
        now = done_work(trial)
        live.add(now - counted[id(trial)])
        counted[id(trial)] = now
        chunk_ends = trial.done or trial.generation == starts[index[id(trial)]] + generations
        if trial.generation % SNAPSHOT_EVERY == 0 or chunk_ends:
            search = trial.search
            snapshots[id(trial)].append(
                (trial.generation, search.genomes.copy(), search.ids.copy(), search.ages.copy())
            )
        if on_generation is not None:
            on_generation(index[id(trial)], record)

    def failed(trial: Trial, error: Exception) -> None:
        errors[id(trial)] = "".join(traceback.format_exception_only(type(error), error)).strip()

    run_in_lockstep(
        trials, threads=threads, generations=generations, on_generation=after, on_error=failed
    )
    live.flush()
    out: list[dict[str, Any]] = []
    for trial, start in zip(trials, starts, strict=True):
        if id(trial) in errors:
            out.append({"error": errors[id(trial)]})
            continue
        result = trial.result()
        out.append(
            {
                "records": [r.as_dict() for r in result.records[start:]],
                "preferences": result.preferences,
                "checkpoint": (trial.generation, trial.checkpoint()),
                "snapshots": snapshots[id(trial)],
                "result": result if trial.done else None,
            }
        )
    return out


def work_of(config: Any, unit: str, generations: int, evaluations: int) -> int:
    """A trial's work after ``generations`` generations and ``evaluations`` runs, in
    ``unit`` (prefevo.run.driver.Progress): a trial's last generation runs past its
    budget, which the count leaves out."""
    if unit == "gen":
        return generations
    assert config.evaluations is not None
    return int(min(evaluations, config.evaluations))


class _LiveReport:
    """A worker's count of computed generations, sent to the driver now and then."""

    def __init__(self, ticket: int | None) -> None:
        self.ticket = ticket
        self.pending = 0
        self.sent_at = -math.inf  # the first generation is reported at once

    def add(self, generations: int) -> None:
        self.pending += generations
        if time.monotonic() - self.sent_at >= LIVE_EVERY:
            self.flush()

    def flush(self) -> None:
        if _LIVE is None or self.ticket is None or not self.pending:
            return
        _LIVE.put((self.ticket, self.pending))
        self.pending = 0
        self.sent_at = time.monotonic()


def run_chunk(config_json: str, checkpoint: bytes | None, generations: int) -> dict[str, Any]:
    """One trial's chunk (:func:`run_group` of one); raises what the trial raised."""
    (chunk,) = run_group([(config_json, checkpoint)], generations)
    if "error" in chunk:
        raise RuntimeError(chunk["error"])
    return chunk


#: In a local worker process: where :func:`run_group` reports the generations it has
#: computed, so the driver's bar moves between chunks (None elsewhere, e.g. on Dask).
_LIVE: Any = None

#: Seconds between a worker's reports of live progress.
LIVE_EVERY = 0.5


def _init_local_worker(parent: int, live: Any) -> None:
    """Worker initializer of the local pool: die with the driver, report progress."""
    global _LIVE
    _LIVE = live
    die_with_parent(parent)


@dataclass
class Pool:
    executor: cf.Executor
    live: Any = None
    """The queue local workers report live progress on (None on Dask)."""


@contextmanager
def executor(workers: int, scheduler: str | None, timeout: float = 30.0) -> Iterator[Pool]:
    """The driver's workers: ``workers`` local processes, or the Dask cluster whose
    scheduler is at ``scheduler``."""
    if scheduler is None:
        # One trial per core: keep BLAS (the user model's training) from spawning
        # threads of its own in every worker. Workers inherit this environment.
        for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(variable, "1")

        # spawn: workers start clean, without the driver's threads or open database
        context = multiprocessing.get_context("spawn")
        live = context.Queue()
        with cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=_init_local_worker,
            initargs=(os.getpid(), live),
        ) as pool:
            yield Pool(pool, live)
        live.close()
        return
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError(
            ["--scheduler needs Dask distributed: pip install 'prefevo[cluster]'"]
        ) from None
    try:
        client = Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError) as error:
        raise ConfigError([f"cannot reach the Dask scheduler at {scheduler!r}: {error}"]) from None
    try:
        yield Pool(client.get_executor(pure=False))
    finally:
        client.close()
