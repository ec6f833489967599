"""Small experiments and stored trials shared by the tests."""

from prefevo.config import trial_config
from prefevo.run.driver import register_single_trial
from prefevo.run.lockstep import run_trial
from prefevo.run.workers import run_chunk, run_group


def make_stored_trial(store, variant, generations, chunk=2, seed=3, population=8, steps=100):
    """Run a small trial chunk by chunk into ``store`` and return its id."""
    config = trial_config(
        dict(
            variant=variant,
            seed=seed,
            generations=generations,
            population=population,
            latency=10,
            train_after_round=10,
            query_interval=2,
            checkpoint_every=chunk,
            task={"steps": steps},
        )
    )
    trial_id = register_single_trial(store, config)
    store.mark_running(trial_id)
    blob = None
    while True:  # what run_experiment's driver does, without a process pool
        out = run_chunk(config.model_dump_json(), blob, chunk)
        store.save_chunk(
            trial_id, out["records"], out["preferences"], out["checkpoint"], out["snapshots"]
        )
        blob = out["checkpoint"][1]
        if out["result"] is not None:
            store.finish(trial_id, out["result"])
            return trial_id


def interrupted_trial(store, config):
    """A `prefevo trial --out` whose first chunk (10 generations) is stored, as a killed
    run leaves it; returns its id."""
    trial_id = register_single_trial(store, config)
    store.mark_running(trial_id)
    (part,) = run_group([(config.model_dump_json(), None)], 10)
    store.save_chunk(
        trial_id, part["records"], part["preferences"], part["checkpoint"], part["snapshots"]
    )
    return trial_id


def small_experiment(name, trials=1, generations=4, chunk=2, steps=60, **more):
    """An experiment file's mapping, small enough for a test: every variant and
    condition unless ``variants``/``user_models`` say otherwise, short trials of a
    small population, a surrogate user that answers fast."""
    return {
        "name": name,
        "trials": trials,
        "generations": generations,
        "chunk": chunk,
        "task": {"steps": steps},
        "trial": {"population": 6, "latency": 5, "train_after_round": 5, "query_interval": 2},
        **more,
    }


def run_and_resume(config, at):
    """The trial of ``config`` run whole, and run again from its checkpoint at
    generation ``at``: the two results."""
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    return whole, run_trial(config, resume_from=checkpoints[at])
