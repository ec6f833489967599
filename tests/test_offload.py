"""Work handed to worker processes (prefevo.run.offload) gives the bits it gives in the
caller's thread: a trial's simulations and its user model's fits, a page's replays; a
person's session run on workers resumes where it was; a pool whose worker died goes on."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from prefevo.run.offload import IN_PROCESS, WorkerPool, adopt
from prefevo.run.trial import Trial
from test_trial import digest, small


@pytest.fixture(scope="module")
def pool():
    with WorkerPool(2) as workers:
        yield workers


def run_by_steps(config, work):
    trial = Trial(config)
    trial.work = work
    while not trial.done:
        trial.step()
    return trial


@pytest.mark.bit_exact
@pytest.mark.parametrize("variant", ["ppl", "fs-ppl"])
def test_a_trial_on_workers_gives_the_bits_it_gives_in_process(pool, variant):
    # the surrogate takes 20 iterations to answer: bursts of 5, each a call to the pool
    config = small(variant, generations=7, query_interval=2, train_burst=5)
    here, there = run_by_steps(config, IN_PROCESS), run_by_steps(config, pool)
    assert digest(here.result()) == digest(there.result())
    assert here.model.iterations == there.model.iterations > 0
    for mine, theirs in zip(here.model.network.coefs_, there.model.network.coefs_, strict=True):
        np.testing.assert_array_equal(mine, theirs)
    # the trial's own model was trained (its state adopted), not replaced
    assert "work" not in Trial.restore(there.checkpoint(), config).__dict__


@pytest.mark.bit_exact
def test_a_committees_fits_come_back_too(pool):
    config = small("ppl", generations=5, query_interval=2, query_strategy="committee")
    here, there = run_by_steps(config, IN_PROCESS), run_by_steps(config, pool)
    assert digest(here.result()) == digest(there.result())
    assert here.committee is not None and there.committee is not None
    for a, b in zip(here.committee.members, there.committee.members, strict=True):
        np.testing.assert_array_equal(a.network.coefs_[0], b.network.coefs_[0])


def test_a_checkpoint_leaves_the_workers_out(pool):
    trial = Trial(small("ppl", generations=2))
    trial.work = pool
    trial.step()
    resumed = Trial.restore(trial.checkpoint(), trial.config)
    assert resumed.work is IN_PROCESS


def test_replays_on_workers_are_the_replays_in_process(pool):
    from prefevo.web.replay import ReplayCache

    config = small("ppl")
    genomes = list(np.random.default_rng(3).uniform(-1, 1, (2, 40)))
    here = ReplayCache(config.task, config.robot).ensure([1, 2], genomes)
    there = ReplayCache(config.task, config.robot, work=pool).ensure([1, 2], genomes)
    assert here == there


def test_a_pool_whose_worker_died_makes_a_new_one():
    with WorkerPool(1) as one:
        worker = one.run(os.getpid)
        assert worker != os.getpid()
        os.kill(worker, signal.SIGKILL)
        assert one.run(os.getpid) not in (worker, os.getpid())


def test_the_workers_are_niced():
    with WorkerPool(1, nice=3) as one:
        assert one.run(os.nice, 0) == os.nice(0) + 3


def test_adopt_takes_the_state_of_a_copy():
    class Box:
        def __init__(self, value):
            self.value = value

    mine, theirs = Box(1), Box(2)
    adopt(mine, theirs)
    assert mine.value == 2 and mine is not theirs
    adopt(mine, mine)
    assert mine.value == 2


def test_a_session_on_workers_resumes_where_it_was(pool, tmp_path):
    pytest.importorskip("fastapi")
    from prefevo.web.session import Session
    from test_web_api import wait_pending
    from web_helpers import rid, web_config

    db = tmp_path / "s.db"
    session = Session(web_config(), db, work=pool)
    session.start()
    try:
        for question, choice in enumerate(["left", "right", "cant_tell"]):
            wait_pending(session, question)
            session.answer(question, choice, rid())
        before = wait_pending(session, 3)
        genomes = session.live.trial.search.genomes.copy()
    finally:
        session.close()
    again = Session(web_config(), db)  # in this process now: the same pairs come out
    again.start()
    try:
        after = wait_pending(again, 3)
        assert (after["left"]["key"], after["right"]["key"]) == (
            before["left"]["key"],
            before["right"]["key"],
        )
        assert after["left"]["replay"] == before["left"]["replay"]
        np.testing.assert_array_equal(again.live.trial.search.genomes, genomes)
    finally:
        again.close()


def test_a_worker_outlives_the_thread_that_spawned_it():
    """The pool spawns a worker from whichever thread first hands it work (a line's,
    which ends): the worker lasts as long as the pool, not as that thread."""
    import threading

    with WorkerPool(1) as one:
        found = []
        spawner = threading.Thread(target=lambda: found.append(one.run(os.getpid)))
        spawner.start()
        spawner.join()
        time.sleep(0.5)
        assert one.run(os.getpid) == found[0]
