"""The driver: runs an experiment's trials into the results store, resumably.

The driver (:func:`run_experiment`) is the store's only writer. Trials run in
lockstep groups, in chunks of ``chunk`` generations: a worker continues a group of
trials from their checkpoints (:func:`prefevo.run.workers.run_group`) and returns each
trial's new records and checkpoint, which the driver writes in one transaction per
trial. A trial's results do not depend on the group it ran in, so killing the
driver loses at most the chunks in flight, and running the same command again
resumes every trial from its last checkpoint and ends with exactly the results of
an uninterrupted run.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import queue as queue_module
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from prefevo.config import TrialConfig, stored_trial_config
from prefevo.run.experiment import ExperimentConfig, grid
from prefevo.run.workers import LIVE_EVERY, executor, run_group, work_of
from prefevo.store import EngineMismatch, Store
from prefevo.vocabulary import PERSON_USER

MAX_LOCKSTEP = 16
"""Most trials a worker steps together by default: enough robots per simulation call
(16 trials x ~16 new robots) to run near MuJoCo's own speed, few enough that a
chunk of a group stays short."""


def lockstep_groups(rows: list[Any], workers: int, lockstep: int | None) -> list[list[Any]]:
    """The trials split into groups a worker steps together.

    ``lockstep`` trials per group, or by default as many as keep every worker busy
    (a multiple of ``workers`` groups) with at most :data:`MAX_LOCKSTEP` each.
    """
    if not rows:
        return []
    if lockstep is None:
        count = -(-len(rows) // MAX_LOCKSTEP)
        count = -(-count // workers) * workers
        lockstep = -(-len(rows) // min(count, len(rows)))
    return [rows[i : i + lockstep] for i in range(0, len(rows), lockstep)]


class ExperimentInterrupted(RuntimeError):
    """The run stopped before its end; the same command resumes it."""


@dataclass
class Progress:
    """An experiment's progress in units of work: generations, or simulated runs where
    every trial's budget is runs (``[trial] evaluations``: such a trial stops at the
    first generation past its budget, long before its cap of generations, so a count of
    generations would jump at each trial's end and its estimate would mislead)."""

    total_trials: int
    done: int = 0
    running: int = 0
    failed: int = 0
    unit: str = "gen"
    """``"gen"`` or ``"run"`` (see :func:`progress_unit`)."""
    work_done: int = 0
    """Work stored (of finished trials and in checkpoints)."""
    work_total: int = 0
    work_live: int = 0
    """Work computed by the workers since their chunk began, not yet stored."""
    work_at_start: int = 0
    """Work already stored when this run began (a resumed run's head start)."""


def progress_unit(configs: Sequence[TrialConfig]) -> str:
    """``"run"`` where every trial's budget is simulated runs, else ``"gen"``."""
    budgeted = configs and all(c.evaluations is not None for c in configs)
    return "run" if budgeted else "gen"


def planned_work(config: TrialConfig, unit: str, generations: int) -> int:
    """A whole trial's work in ``unit`` (``generations``: the experiment's cap)."""
    return generations if unit == "gen" else int(config.evaluations or 0)


def register_single_trial(store: Store, config: TrialConfig, *, resume: bool = False) -> int:
    """Add one stand-alone trial (``prefevo trial --out``) to the store; returns its id.

    ``resume``: an unfinished stand-alone trial of the same config is returned
    instead, to be continued from its last checkpoint.
    """
    store.ensure_experiment("single", {"kind": "single trials, one row each"})
    config_json = config.model_dump_json()
    rows = store.trials("single")
    for row in rows if resume else []:
        # a person's session (prefevo serve) of the same config is not the surrogate's
        if (
            row.config_json == config_json
            and row.status != "done"
            and row.user_model != PERSON_USER
        ):
            return row.id
    grid_index = max((row.grid_index for row in rows), default=-1) + 1
    store.add_trials(
        "single",
        [
            {
                "grid_index": grid_index,
                "variant": config.variant,
                "user_model": None if config.variant == "fs" else config.user_model,
                "replicate": 0,
                "seed": config.seed,
                "config_json": config_json,
            }
        ],
    )
    (added,) = [row for row in store.trials("single") if row.grid_index == grid_index]
    return added.id


def run_stored_trial(
    store: Store,
    trial_id: int,
    *,
    threads: int = 1,
    on_generation: Callable[[Any], None] | None = None,
) -> dict[str, Any]:
    """Run a stored trial to its end in this process, with the experiments' chunks,
    checkpoints and snapshots (so that an interrupted run resumes); returns its summary."""
    row = store.trial(trial_id)
    config = stored_trial_config(row.config_json)
    store.mark_running(trial_id)
    while True:
        saved = store.checkpoint(trial_id)
        (part,) = run_group(
            [(row.config_json, None if saved is None else saved[1])],
            config.checkpoint_every,
            threads=threads,
            on_generation=None if on_generation is None else lambda _, r: on_generation(r),
        )
        if "error" in part:
            store.fail(trial_id, part["error"])
            raise RuntimeError(part["error"])
        store.save_chunk(
            trial_id, part["records"], part["preferences"], part["checkpoint"], part["snapshots"]
        )
        if part["result"] is not None:
            store.finish(trial_id, part["result"])
            return dict(part["result"].summary())


def run_experiment(
    config: ExperimentConfig,
    store: Store,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    on_progress: Callable[[Progress], None] | None = None,
    retry_failed: bool = True,
    scheduler_timeout: float = 30.0,
    lockstep: int | None = None,
) -> Progress:
    """Run (or resume) every unfinished trial of the experiment; see the module docstring.

    ``lockstep``: trials per worker group (default: see :func:`lockstep_groups`); the
    results do not depend on it.
    """
    identity = config.identity()
    legacy = config.legacy_identity()
    if legacy is not None and config.name in store.experiments():
        stored = store.experiment_config(config.name)
        if "world" not in stored:
            identity = legacy  # stored before worlds had names: it is v1's
    plan = grid(config)
    _check_engine(store, config.name, len(plan))
    store.ensure_experiment(config.name, identity)
    store.add_trials(
        config.name,
        [
            {
                "grid_index": t.grid_index,
                "variant": t.variant,
                "user_model": t.user_model,
                "replicate": t.replicate,
                "seed": t.config.seed,
                "config_json": t.config.model_dump_json(),
            }
            for t in plan
        ],
    )
    if retry_failed:
        store.reset_failed(config.name)
    rows = {row.grid_index: row for row in store.trials(config.name)}
    progress = Progress(total_trials=len(plan), unit=progress_unit([t.config for t in plan]))
    todo = []
    for t in plan:
        row = rows[t.grid_index]
        planned = planned_work(t.config, progress.unit, config.generations)
        progress.work_total += planned
        if row.status == "done":
            progress.done += 1
            progress.work_done += planned
        else:
            todo.append(row)
            progress.work_done += _stored_work(store, row, t.config, progress.unit)
    progress.work_at_start = progress.work_done
    if on_progress is not None:
        on_progress(progress)
    if not todo:
        return progress
    with executor(workers, scheduler, scheduler_timeout) as pool:
        drive(
            store,
            todo,
            pool.executor,
            workers,
            config.chunk,
            progress,
            on_progress,
            lockstep,
            live=pool.live,
        )
    return progress


def drive(
    store: Store,
    rows: list[Any],
    pool: cf.Executor,
    workers: int,
    chunk: int,
    progress: Progress,
    on_progress: Callable[[Progress], None] | None = None,
    lockstep: int | None = None,
    live: Any = None,
) -> None:
    """Run stored trials to their end on ``pool``, in lockstep groups, chunk by chunk,
    writing each chunk to the store as it comes back (the store's only writer).

    ``live``: the queue on which local workers report the generations they have
    computed (see :func:`run_group`), so that progress moves between chunks.
    """
    futures: dict[cf.Future, list[Any]] = {}
    tickets: dict[cf.Future, int] = {}
    computed: dict[int, int] = {}  # live work per running chunk, by ticket
    numbers = itertools.count()
    configs = {row.id: stored_trial_config(row.config_json) for row in rows}
    stored = {row.id: _stored_work(store, row, configs[row.id], progress.unit) for row in rows}

    def report() -> None:
        progress.running = sum(len(group) for group in futures.values())
        progress.work_live = sum(computed.values())
        if on_progress is not None:
            on_progress(progress)

    def take_live() -> None:
        """Add what the workers have reported since the last round."""
        while live is not None:
            try:
                ticket, generations = live.get_nowait()
            except queue_module.Empty:
                break
            if ticket in computed:  # not a late report of a chunk already stored
                computed[ticket] += generations

    def submit(group: list[Any]) -> None:
        items = []
        for row in group:
            saved = store.checkpoint(row.id)
            items.append((row.config_json, None if saved is None else saved[1]))
        ticket = next(numbers)
        try:
            future = pool.submit(run_group, items, chunk, ticket=ticket, unit=progress.unit)
        except cf.BrokenExecutor:
            raise ExperimentInterrupted(
                "the worker pool broke (a worker was killed, or ran out of memory); "
                "run the same command again to resume from the last checkpoints"
            ) from None
        futures[future] = group
        tickets[future] = ticket
        computed[ticket] = 0

    waiting = lockstep_groups(rows, workers, lockstep)
    while waiting and len(futures) < max(1, workers):
        group = waiting.pop(0)
        for row in group:
            store.mark_running(row.id)
        submit(group)
    report()
    while futures:
        wait = None if live is None else LIVE_EVERY
        finished, _ = cf.wait(list(futures), timeout=wait, return_when=cf.FIRST_COMPLETED)
        take_live()  # reported with the rest at the end of this round
        for future in finished:
            group = futures.pop(future)
            computed.pop(tickets.pop(future))
            try:
                chunks = future.result()
            except cf.BrokenExecutor:
                raise ExperimentInterrupted(
                    "the worker pool broke (a worker was killed, or ran out of memory); "
                    "run the same command again to resume from the last checkpoints"
                ) from None
            except Exception as error:  # the whole group failed (not one trial of it)
                message = "".join(traceback.format_exception_only(type(error), error)).strip()
                chunks = [{"error": message}] * len(group)
            going_on = []
            for row, part in zip(group, chunks, strict=True):
                if "error" in part:
                    store.fail(row.id, part["error"])
                    progress.failed += 1
                    continue
                store.save_chunk(
                    row.id,
                    part["records"],
                    part["preferences"],
                    part["checkpoint"],
                    part["snapshots"],
                )
                if part["records"]:
                    last = part["records"][-1]
                    now = work_of(
                        configs[row.id], progress.unit, last["generation"] + 1, last["evaluations"]
                    )
                    progress.work_done += now - stored[row.id]
                    stored[row.id] = now
                if part["result"] is not None:
                    store.finish(row.id, part["result"])
                    progress.done += 1
                else:
                    going_on.append(row)  # goes on from its new checkpoint
            if going_on:
                submit(going_on)
            elif waiting:
                nxt = waiting.pop(0)
                for row in nxt:
                    store.mark_running(row.id)
                submit(nxt)
        report()


def _stored_work(store: Store, row: Any, config: TrialConfig, unit: str) -> int:
    """The work an unfinished trial's checkpoint holds (its records up to it)."""
    if unit == "gen" or row.generations_done == 0:
        return int(row.generations_done)
    kept = [r for r in store.generations(row.id) if r["generation"] < row.generations_done]
    return work_of(config, unit, row.generations_done, kept[-1]["evaluations"] if kept else 0)


def _check_engine(store: Store, name: str, planned: int) -> None:
    """Refuse, before anything is written, to resume or extend an experiment whose
    trials ran under another engine; one with nothing left to run is left alone."""
    if name not in store.experiments():
        return
    stored = store.trials(name)
    if len(stored) >= planned and all(row.status == "done" for row in stored):
        return
    problem = store.engine_problem(name)
    if problem is not None:
        raise EngineMismatch(problem)


def experiment_summary(store: Store, name: str) -> dict[str, Any]:
    rows = store.trials(name)
    by_status: dict[str, int] = {}
    for row in rows:
        by_status[row.status] = by_status.get(row.status, 0) + 1
    return {"experiment": name, "trials": len(rows), **by_status}
