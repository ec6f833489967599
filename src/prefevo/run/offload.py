"""Where a trial's heavy work runs: the simulation of its robots and the fits of its
user model, in the caller's thread or handed to worker processes.

A trial hands each of them to its :class:`Work` (:attr:`prefevo.run.trial.Trial.work`):
a generation's simulation (:func:`simulate_generation`, from ``Trial.step``) and each
burst of training (:func:`train_models`, from ``TrialUser._train``); a page's replays
go the same way (:class:`prefevo.web.replay.ReplayCache`). :data:`IN_PROCESS` runs the
call at once in the caller's thread, as trials always have. A :class:`WorkerPool`
hands it to worker processes made once (a study's server: many trials share them),
so that the fits and simulations never hold the caller's interpreter lock: the
server's requests do not wait on them. The workers run at a lower priority (niced),
so that the server's own threads get the processor first when both want it.

The same call gives the same bits wherever it runs (on the same engine, which spawned
workers share: they inherit the environment): each is a module function of its
arguments alone. A fit trains copies of the models in the worker and sends them back;
:func:`adopt` copies their state into the caller's own objects, so that whoever holds
the model sees it trained, as after a fit in place.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from typing import TYPE_CHECKING, Any, ParamSpec, Protocol, TypeVar

import numpy as np

if TYPE_CHECKING:
    from prefevo.robot.evaluate import Behaviors
    from prefevo.robot.parameters import RobotParameters
    from prefevo.task import Task

P = ParamSpec("P")
R = TypeVar("R")

WORKER_NICE = 10
"""How much lower the workers' priority is than the server's (``os.nice``)."""


class Work(Protocol):
    """Runs a call somewhere and gives its result (what it raised, raised here)."""

    def run(self, fn: Callable[P, R], *args: P.args, **kwargs: P.kwargs) -> R: ...


class InProcess:
    """The call at once, in the caller's thread."""

    def run(self, fn: Callable[P, R], *args: P.args, **kwargs: P.kwargs) -> R:
        return fn(*args, **kwargs)


IN_PROCESS = InProcess()


class WorkerPool:
    """``workers`` worker processes (default: the cores this process may use), spawned
    clean when first needed, niced by ``nice``, ending with this process (even when it
    is killed: each polls for it every second). A call waits for its result without
    the interpreter lock. A pool whose worker died (a crash in a simulation) is made
    anew, and the call tried once more: each call is a function of its arguments, so
    trying it again changes nothing."""

    def __init__(self, workers: int | None = None, nice: int = WORKER_NICE) -> None:
        from prefevo.robot.evaluate import default_threads

        self.workers = default_threads() if workers is None else workers
        if self.workers < 1:
            raise ValueError(f"a pool needs at least one worker, got {self.workers!r}")
        self.nice = nice
        self._lock = threading.Lock()
        self._executor = self._new_executor()

    def _new_executor(self) -> cf.ProcessPoolExecutor:
        # one simulation thread or BLAS thread per worker: the workers are the parallelism
        for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(variable, "1")
        return cf.ProcessPoolExecutor(
            max_workers=self.workers,
            # spawn: workers start clean, without the server's threads or open store
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(os.getpid(), self.nice),
        )

    def run(self, fn: Callable[P, R], *args: P.args, **kwargs: P.kwargs) -> R:
        executor = self._executor
        try:
            return executor.submit(fn, *args, **kwargs).result()
        except BrokenProcessPool:
            with self._lock:
                if self._executor is executor:
                    self._executor = self._new_executor()
                executor = self._executor
            return executor.submit(fn, *args, **kwargs).result()

    def close(self) -> None:
        """Stop the workers (calls not started yet are dropped)."""
        self._executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _init_worker(parent: int, nice: int) -> None:
    die_with_parent(parent, by_signal=False)  # spawned from a line's thread, which ends
    if nice:
        with contextlib.suppress(OSError):  # not allowed here: the same priority, then
            os.nice(nice)


def die_with_parent(parent: int, by_signal: bool = True) -> None:
    """Worker initializer: end this worker when the process that made it ends, even by
    SIGKILL (an experiment's driver, a study's server).

    Otherwise a killed driver leaves its workers finishing their chunks for nobody,
    holding the cores the resumed run needs. ``by_signal``: on Linux the kernel's signal
    too, which it sends when the *thread* that spawned the worker ends: only for a pool
    that spawns its workers from a thread that lasts as long as it (the driver's);
    without it the worker polls for its parent (a :class:`WorkerPool` spawns from
    whichever thread hands it work first).
    """
    if by_signal:
        try:  # Linux: the kernel signals us when the parent dies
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


# --- what runs there --------------------------------------------------------------------


def simulate_generation(
    genomes: np.ndarray,
    task: Task,
    robot: RobotParameters,
    threads: int,
    hip_angles: np.ndarray | None,
) -> tuple[Behaviors, float, float]:
    """A generation's robots simulated (:func:`prefevo.robot.evaluate.evaluate`), and
    the CPU and wall seconds it took where it ran."""
    from prefevo.robot.evaluate import evaluate

    cpu, wall = time.process_time(), time.perf_counter()
    behaviors = evaluate(genomes, task, robot, threads=threads, hip_angles=hip_angles)
    return behaviors, time.process_time() - cpu, time.perf_counter() - wall


def train_models(
    model: Any, committee: Any, inputs: np.ndarray, scores: np.ndarray, iterations: int
) -> tuple[Any, Any]:
    """``iterations`` epochs of the user model (and of its committee, if any) on
    ``(inputs, scores)``; the models, trained."""
    model.train(inputs, scores, iterations)
    if committee is not None:
        committee.train(inputs, scores, iterations)
    return model, committee


def adopt(mine: Any, theirs: Any) -> None:
    """Give ``mine`` the state of ``theirs`` (a copy of it trained elsewhere); nothing
    to do where they are the same object (the call ran in place)."""
    if mine is not theirs:
        state = vars(mine)
        state.clear()
        state.update(vars(theirs))


__all__ = [
    "IN_PROCESS",
    "WORKER_NICE",
    "InProcess",
    "Work",
    "WorkerPool",
    "adopt",
    "die_with_parent",
    "simulate_generation",
    "train_models",
]
