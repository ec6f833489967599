"""Many trials on an executor: local processes, or a Dask distributed cluster.

An experiment is a grid (variants x user-model conditions x replicates) with a
budget, a task and per-trial options, read from TOML (:func:`load_experiment`) or a
preset (``paper``, ``demo``). FS does not use a user model, so it runs once per
replicate and its curves serve every condition's figure, as in the paper's Fig. 3.

The driver (:func:`run_experiment`) is the store's only writer. Trials run in
lockstep groups, in chunks of ``chunk`` generations: a worker continues a group of
trials from their checkpoints, stepping them together so that one simulation call
takes every trial's new robots (:func:`prefevo.trial.run_in_lockstep`), and returns
each trial's new records and checkpoint, which the driver writes in one transaction
per trial. A trial's results do not depend on the group it ran in, so killing the
driver loses at most the chunks in flight, and running the same command again
resumes every trial from its last checkpoint and ends with exactly the results of
an uninterrupted run.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import math
import queue as queue_module
import time
import tomllib
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from prefevo.config import TrialConfig, stored_trial_config, trial_config
from prefevo.errors import ConfigError, format_validation_error, read_toml
from prefevo.robot.parameters import RobotParameters
from prefevo.store import Store, StoreError
from prefevo.task import Task, load_task
from prefevo.users.model import CONDITIONS, PAPER_CONDITIONS, Condition
from prefevo.variants import VARIANTS, VariantName
from prefevo.world import DEFAULT_WORLD, LEGACY_WORLD, world_named

PRESETS = ("paper", "demo")
_PER_TRIAL_FORBIDDEN = {
    "variant",
    "user_model",
    "seed",
    "generations",
    "cpu_seconds",
    "world",
    "robot",
    "task",
}
MAX_LOCKSTEP = 16
"""Most trials a worker steps together by default: enough robots per simulation call
(16 trials x ~16 new robots) to run near MuJoCo's own speed, few enough that a
chunk of a group stays short."""


class ExperimentConfig(BaseModel):
    """A grid of trials. Unknown fields are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[\w.-]+$")]
    """The experiment's name in the results database."""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    """Every trial's seed derives from this and the trial's place in the grid."""
    variants: tuple[VariantName, ...] = VARIANTS
    user_models: tuple[Condition, ...] = PAPER_CONDITIONS
    """User-model conditions of ppl and fs-ppl; add "oracle" for the upper bound."""
    trials: Annotated[int, Field(ge=1, le=100_000)] = 20
    """Replicates per variant and condition (paper: 100)."""
    generations: Annotated[int, Field(ge=1, le=1_000_000)] = 300
    cpu_seconds: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None
    """Optional per-trial CPU budget (the paper's: 9 hours)."""
    chunk: Annotated[int, Field(ge=1, le=100_000)] = 25
    """Generations a worker runs before the driver checkpoints the trial."""
    world: str = DEFAULT_WORLD
    """The named world (prefevo.world) of every trial."""
    robot: RobotParameters | None = None
    """The robot's parameters, if not the world's."""
    task: Task | None = None
    """The task, if not the world's."""
    trial: dict[str, Any] = Field(default_factory=dict)
    """Further TrialConfig options for every trial (population, latency, combine, ...)."""

    @model_validator(mode="after")
    def _check(self) -> ExperimentConfig:
        if not self.variants:
            raise ValueError("variants must not be empty")
        if len(set(self.variants)) != len(self.variants):
            raise ValueError("variants must not repeat")
        if not self.user_models and set(self.variants) != {"fs"}:
            raise ValueError("user_models must not be empty when ppl or fs-ppl runs")
        if len(set(self.user_models)) != len(self.user_models):
            raise ValueError("user_models must not repeat")
        clash = _PER_TRIAL_FORBIDDEN & set(self.trial)
        if clash:
            raise ValueError(f"trial options {sorted(clash)} are set by the grid, not [trial]")
        world_named(self.world)
        return self

    @property
    def world_robot(self) -> RobotParameters:
        """The robot every trial simulates."""
        return self.robot or world_named(self.world).robot

    @property
    def world_task(self) -> Task:
        """The task every trial is scored on."""
        return self.task or world_named(self.world).task

    def identity(self) -> dict[str, Any]:
        """What makes the experiment's results: every field but the replicate count (a
        trial's seed depends only on its place, so a later run may add replicates)."""
        raw = self.model_dump(mode="json", exclude={"trials"})
        raw["robot"] = self.world_robot.model_dump(mode="json")
        raw["task"] = self.world_task.model_dump(mode="json")
        return raw

    def legacy_identity(self) -> dict[str, Any] | None:
        """The identity an experiment stored before worlds existed would have, if this
        is one (world v1, its robot): then its task was the only world it named."""
        if self.world != LEGACY_WORLD or self.world_robot != world_named(LEGACY_WORLD).robot:
            return None
        raw = self.identity()
        del raw["world"], raw["robot"]
        return raw


@dataclass(frozen=True)
class GridTrial:
    grid_index: int
    variant: str
    user_model: str | None
    replicate: int
    config: TrialConfig


def trial_seed(experiment_seed: int, variant: str, user_model: str | None, replicate: int) -> int:
    """The seed of the trial at this place in the grid (independent of the grid's size)."""
    place = (
        VARIANTS.index(variant),
        0 if user_model is None else 1 + CONDITIONS.index(user_model),
        replicate,
    )
    sequence = np.random.SeedSequence(experiment_seed, spawn_key=place)
    return int(sequence.generate_state(1, np.uint64)[0] >> np.uint64(1))


def grid(config: ExperimentConfig) -> list[GridTrial]:
    """Every trial of the experiment, in a fixed order."""
    cells: list[tuple[str, str | None]] = []
    name: str
    for name in config.variants:
        if name == "fs":
            cells.append((name, None))
        else:
            cells.extend((name, condition) for condition in config.user_models)
    out: list[GridTrial] = []
    for replicate in range(config.trials):  # replicates outermost: partial grids are balanced
        for name, condition in cells:
            raw = dict(config.trial)
            raw.update(
                variant=name,
                user_model=condition or "mlp",
                seed=trial_seed(config.seed, name, condition, replicate),
                generations=config.generations,
                cpu_seconds=config.cpu_seconds,
                checkpoint_every=config.chunk,
                world=config.world,
                robot=config.world_robot.model_dump(),
                task=config.world_task.model_dump(),
            )
            out.append(
                GridTrial(len(out), name, condition, replicate, trial_config(raw, f"{name} trial"))
            )
    return out


def experiment_from_dict(raw: Any, source: str = "experiment") -> ExperimentConfig:
    try:
        config = ExperimentConfig.model_validate(raw)
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, prefix=source)) from None
    try:  # the per-trial options must be valid TrialConfig fields
        trial_config({**config.trial}, source=f"{source}: [trial]")
    except ConfigError as error:
        raise ConfigError(error.problems) from None
    return config


def load_experiment(path: str | Path) -> ExperimentConfig:
    path = Path(path)
    raw = read_toml(path, "experiment")
    if isinstance(raw.get("task"), str):  # task = "stairs.toml", relative to the file
        raw["task"] = load_task(path.parent / raw["task"]).model_dump()
    return experiment_from_dict(raw, source=str(path))


def preset(name: str) -> ExperimentConfig:
    if name not in PRESETS:
        raise ConfigError([f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}"])
    text = resources.files("prefevo.presets").joinpath(f"{name}.toml").read_text()
    return experiment_from_dict(tomllib.loads(text), source=f"preset {name}")


def override(config: ExperimentConfig, **changes: Any) -> ExperimentConfig:
    """The config with some fields replaced (None leaves a field), validated again."""
    raw = config.model_dump()
    raw.update({k: v for k, v in changes.items() if v is not None})
    return experiment_from_dict(raw, source="experiment options")


# --- workers ---------------------------------------------------------------------------


SNAPSHOT_EVERY = 5
"""Generations between two stored population snapshots (what ``prefevo explain`` samples)."""


def run_group(
    items: list[tuple[str, bytes | None]],
    generations: int,
    threads: int = 1,
    on_generation: Callable[[int, Any], None] | None = None,
    ticket: int | None = None,
) -> list[dict[str, Any]]:
    """Continue a group of trials in lockstep for up to ``generations`` generations
    (runs on a worker). ``items``: each trial's config JSON and checkpoint (None: new).

    Returns, per trial, its new generation records, all its preferences so far, its
    new checkpoint, population snapshots every :data:`SNAPSHOT_EVERY` generations and
    at the chunk's end, and its final result once it is done; or, for a trial that
    raised, ``{"error": message}`` (the others go on). ``on_generation`` (in-process
    only): called with the trial's index in ``items`` and each new record. ``ticket``:
    in a local worker, the generations computed are sent to the driver under this
    number every :data:`LIVE_EVERY` seconds (they are stored only with the chunk).
    """
    from prefevo.trial import Trial, run_in_lockstep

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

    def after(trial: Trial, record: Any) -> None:
        live.add(1)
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


#: In a local worker process: where :func:`run_group` reports the generations it has
#: computed, so the driver's bar moves between chunks (None elsewhere, e.g. on Dask).
_LIVE: Any = None

#: Seconds between a worker's reports of live progress.
LIVE_EVERY = 0.5


def _init_local_worker(parent: int, live: Any) -> None:
    """Worker initializer of the local pool: die with the driver, report progress."""
    global _LIVE
    _LIVE = live
    _die_with_parent(parent)


def _die_with_parent(parent: int) -> None:
    """Worker initializer: end this worker when the driver ends, even by SIGKILL.

    Otherwise a killed driver leaves its workers finishing their chunks for nobody,
    holding the cores the resumed run needs.
    """
    import os
    import signal
    import threading

    try:  # Linux: the kernel signals us when the parent dies
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:  # elsewhere: poll for the parent
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="die-with-parent").start()


@dataclass
class _Pool:
    executor: cf.Executor
    live: Any = None
    """The queue local workers report live progress on (None on Dask)."""


@contextmanager
def _executor(workers: int, scheduler: str | None, timeout: float = 30.0) -> Iterator[_Pool]:
    if scheduler is None:
        import multiprocessing
        import os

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
            yield _Pool(pool, live)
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
        yield _Pool(client.get_executor(pure=False))
    finally:
        client.close()


class ExperimentInterrupted(RuntimeError):
    """The run stopped before its end; the same command resumes it."""


@dataclass
class Progress:
    total_trials: int
    done: int = 0
    running: int = 0
    failed: int = 0
    generations_done: int = 0
    """Generations stored (of finished trials and in checkpoints)."""
    generations_total: int = 0
    generations_live: int = 0
    """Generations computed by the workers since their chunk began, not yet stored."""
    generations_at_start: int = 0
    """Generations already stored when this run began (a resumed run's head start)."""


def register_single_trial(store: Store, config: TrialConfig, *, resume: bool = False) -> int:
    """Add one stand-alone trial (``prefevo trial --out``) to the store; returns its id.

    ``resume``: an unfinished stand-alone trial of the same config is returned
    instead, to be continued from its last checkpoint.
    """
    store.ensure_experiment("single", {"kind": "single trials, one row each"})
    config_json = config.model_dump_json()
    rows = store.trials("single")
    for row in rows if resume else []:
        if row.config_json == config_json and row.status != "done":
            return row.id
    store.add_trials(
        "single",
        [
            {
                "grid_index": len(rows),
                "variant": config.variant,
                "user_model": None if config.variant == "fs" else config.user_model,
                "replicate": 0,
                "seed": config.seed,
                "config_json": config_json,
            }
        ],
    )
    return store.trials("single")[len(rows)].id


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
    store.ensure_experiment(config.name, identity)
    plan = grid(config)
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
    progress = Progress(total_trials=len(plan))
    progress.generations_total = len(plan) * config.generations
    todo = []
    for t in plan:
        row = rows[t.grid_index]
        if row.status == "done":
            progress.done += 1
            progress.generations_done += config.generations
        else:
            todo.append(row)
            progress.generations_done += row.generations_done
    progress.generations_at_start = progress.generations_done
    if on_progress is not None:
        on_progress(progress)
    if not todo:
        return progress
    with _executor(workers, scheduler, scheduler_timeout) as pool:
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
    computed: dict[int, int] = {}  # live generations per running chunk, by ticket
    numbers = itertools.count()

    def report() -> None:
        progress.running = sum(len(group) for group in futures.values())
        progress.generations_live = sum(computed.values())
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
            future = pool.submit(run_group, items, chunk, ticket=ticket)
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
                progress.generations_done += len(part["records"])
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


def experiment_summary(store: Store, name: str) -> dict[str, Any]:
    rows = store.trials(name)
    by_status: dict[str, int] = {}
    for row in rows:
        by_status[row.status] = by_status.get(row.status, 0) + 1
    return {"experiment": name, "trials": len(rows), **by_status}


__all__ = [
    "ExperimentConfig",
    "StoreError",
    "experiment_summary",
    "grid",
    "load_experiment",
    "preset",
    "run_experiment",
]
