import copy
import io
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from prefevo.errors import ConfigError
from prefevo.run.driver import Progress, run_experiment
from prefevo.run.experiment import experiment_from_dict, grid, load_experiment, preset, trial_seed
from prefevo.run.workers import run_chunk
from prefevo.store import Store, StoreError
from stored_trials import small_experiment

SMALL = small_experiment(
    "small", seed=11, variants=["fs", "ppl", "fs-ppl"], user_models=["mlp"], generations=6
)


def toml_of(raw):
    lines = []
    tables = {}
    for key, value in raw.items():
        if isinstance(value, dict):
            tables[key] = value
        else:
            lines.append(f"{key} = {json.dumps(value)}")
    for name, table in tables.items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def snapshot(path):
    """Everything a trial produced, without timings: what must not change on resume."""
    db = sqlite3.connect(path)
    out = {
        "trials": db.execute(
            "SELECT grid_index, variant, user_model, seed, status, generations_done, best_d_end,"
            " user_stopped_at FROM trials ORDER BY grid_index"
        ).fetchall(),
        "generations": db.execute(
            "SELECT t.grid_index, g.* FROM generations g JOIN trials t ON t.id = g.trial_id "
            "ORDER BY t.grid_index, g.generation"
        ).fetchall(),
        "preferences": db.execute(
            "SELECT t.grid_index, p.seq, p.first_id, p.second_id, p.answer, p.generation "
            "FROM preferences p JOIN trials t ON t.id = p.trial_id ORDER BY 1, 2"
        ).fetchall(),
        "results": [],
    }
    for grid_index, summary, genomes in db.execute(
        "SELECT t.grid_index, r.summary_json, r.final_genomes FROM results r "
        "JOIN trials t ON t.id = r.trial_id ORDER BY 1"
    ):
        summary = json.loads(summary)
        for timing in ("cpu_seconds", "wall_seconds", "simulation_seconds"):
            summary.pop(timing, None)
        out["results"].append((grid_index, summary, bytes(genomes)))
    db.close()
    # generation rows minus trial ids (ids may differ between databases)
    out["generations"] = [row[:1] + row[2:] for row in out["generations"]]
    return out


def test_grid_and_seeds():
    config = experiment_from_dict({**SMALL, "user_models": ["mlp", "linear"], "trials": 3})
    trials = grid(config)
    assert len(trials) == 3 * (1 + 2 + 2)  # fs once per replicate, ppl and fs-ppl per condition
    assert sum(t.variant == "fs" and t.user_model is None for t in trials) == 3
    seeds = [t.config.seed for t in trials]
    assert len(set(seeds)) == len(seeds)
    # a trial's seed depends on its place only, not on the grid's size
    bigger = grid(experiment_from_dict({**SMALL, "user_models": ["mlp", "linear"], "trials": 9}))
    assert {(t.variant, t.user_model, t.replicate, t.config.seed) for t in trials} <= {
        (t.variant, t.user_model, t.replicate, t.config.seed) for t in bigger
    }
    assert trial_seed(11, "ppl", "mlp", 2) == trial_seed(11, "ppl", "mlp", 2)


def test_bad_experiment_files(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\ntrials = 0\nvariants = ["fs", "gp"]\n[trial]\nnoise = 2.0\n')
    with pytest.raises(ConfigError) as info:
        load_experiment(path)
    assert len(info.value.problems) == 2  # trials and variants (then [trial] is checked)
    path.write_text('name = "x"\n[trial]\nnoise = 2.0\nseed = 1\n')
    with pytest.raises(ConfigError, match="set by the grid"):
        load_experiment(path)
    path.write_text('name = "x"\n[trial]\nnoise = 2.0\n')
    with pytest.raises(ConfigError, match="noise"):
        load_experiment(path)


def test_trial_options_are_checked_for_each_cells_user_model(tmp_path):
    """uncertain-best holds for the models that know their uncertainty: an experiment
    of those loads (FS asks no queries), one with the paper's model is refused in a
    line that names its cell."""
    path = tmp_path / "uncertain.toml"
    head = 'name = "u"\nvariants = ["fs", "fs-ppl"]\n'
    trial = '[trial]\nquery_strategy = "uncertain-best"\n'
    path.write_text(head + 'user_models = ["gp", "ensemble"]\n' + trial)
    assert {t.config.query_strategy for t in grid(load_experiment(path))} == {"uncertain-best"}
    path.write_text(head + 'user_models = ["gp", "mlp"]\n' + trial)
    with pytest.raises(ConfigError) as info:
        load_experiment(path)
    (problem,) = info.value.problems
    assert "(fs-ppl, mlp)" in problem and "uncertain-best needs" in problem


def test_presets_are_valid():
    paper = preset("paper")
    assert paper.trials == 100 and len(grid(paper)) == 100 * 7
    demo = preset("demo")
    assert len(grid(demo)) == 4 * 5  # fs, and ppl and fs-ppl with mlp and the oracle
    assert demo.world == "v2" and demo.trial["combine"] == "handover"  # as v2 was calibrated


def test_experiment_runs_and_refuses_another_config(tmp_path):
    config = experiment_from_dict(SMALL)
    with Store(tmp_path / "r.db") as store:
        progress = run_experiment(config, store, workers=1)
        assert progress.done == 3 and progress.failed == 0
        rows = store.trials("small")
        assert all(r.status == "done" and r.generations_done == 6 for r in rows)
        for row in rows:
            assert len(store.generations(row.id)) == 6
            env = store.environment_of(row.id)
            assert env["mujoco_version"] and env["numpy_version"] and env["machine"]
            assert store.snapshots(row.id)[-1]["genomes"].shape == (6, 40)
        # running again does nothing more
        again = run_experiment(config, store, workers=1)
        assert again.done == 3
        other = experiment_from_dict({**SMALL, "generations": 7})
        with pytest.raises(StoreError, match="another configuration"):
            run_experiment(other, store, workers=1)
        # more replicates of the same experiment extend it; the first ones are kept
        extended = run_experiment(experiment_from_dict({**SMALL, "trials": 2}), store, workers=1)
        assert extended.done == 6 and len(store.trials("small")) == 6


def test_a_failing_trial_is_recorded_and_others_finish(tmp_path, monkeypatch):
    import prefevo.run.driver as driver
    from prefevo.run.trial import Trial

    monkeypatch.setattr(driver, "executor", _inline_executor)
    with Store(tmp_path / "clean.db") as store:
        run_experiment(experiment_from_dict(SMALL), store, workers=1)
    real_tell = Trial.tell

    def flaky(self, behaviors, simulation_seconds=(0.0, 0.0)):
        if self.config.variant == "ppl" and self.generation == 3:
            raise RuntimeError("simulated crash in a trial")
        return real_tell(self, behaviors, simulation_seconds)

    monkeypatch.setattr(Trial, "tell", flaky)
    with Store(tmp_path / "r.db") as store:
        # one worker: the failing trial shares its lockstep group with the other two
        progress = run_experiment(experiment_from_dict(SMALL), store, workers=1)
        assert progress.failed == 1 and progress.done == 2
        failed = [r for r in store.trials("small") if r.status == "failed"]
        assert len(failed) == 1 and "simulated crash" in failed[0].error
    clean, crashed = snapshot(tmp_path / "clean.db"), snapshot(tmp_path / "r.db")
    assert crashed["results"] == clean["results"][:1] + clean["results"][2:]


def _inline_executor(workers, scheduler, timeout=30.0):
    import concurrent.futures as cf
    from contextlib import contextmanager

    from prefevo.run.workers import Pool

    @contextmanager
    def pool():
        with cf.ThreadPoolExecutor(max_workers=workers) as executor:
            yield Pool(executor)

    return pool()


def test_progress_moves_between_chunks_and_a_resumed_run_counts_only_its_work(tmp_path):
    """One chunk of several seconds: the workers' live reports move the progress
    before it is stored; a resumed run's head start is not counted as its speed."""
    from tqdm import tqdm

    from prefevo.cli.run import show_progress

    slow = small_experiment(
        "slow", variants=["fs"], generations=8, chunk=8, steps=800, trial={"population": 24}
    )
    seen = []
    with Store(tmp_path / "r.db") as store:
        run_experiment(
            experiment_from_dict(slow),
            store,
            workers=1,
            on_progress=lambda p: seen.append((p.work_done, p.work_live)),
        )
    assert seen[-1] == (8, 0)
    before_stored = [live for done, live in seen if done == 0]
    assert max(before_stored) > 0, seen  # it moved while the only chunk ran
    assert all(done + live <= 8 for done, live in seen)

    resumed = Progress(total_trials=1, work_done=90, work_at_start=90)
    bar = tqdm(total=100, file=io.StringIO())
    show_progress(bar, resumed)
    assert bar.initial == 90 and bar.n == 90
    resumed.work_live = 5
    show_progress(bar, resumed)
    assert bar.n == 95 and bar.initial == 90  # the rate is (n - initial) / elapsed
    bar.close()


def test_a_budget_of_runs_is_counted_in_runs_up_to_the_budget_resumed_or_not(tmp_path):
    """A trial whose budget is runs stops far before its cap of generations: its
    progress counts simulated runs, each trial's at most its budget, so the bar ends
    full where the work ends, and a resumed run starts from the runs it found stored."""
    budgeted = small_experiment(
        "budgeted",
        trials=2,
        variants=["fs"],
        generations=500,
        chunk=2,
        trial={"population": 6, "evaluations": 60},
    )
    seen = []
    with Store(tmp_path / "r.db") as store:
        with pytest.raises(_Stopped):  # stopped between chunks, as a killed run is
            run_experiment(
                experiment_from_dict(budgeted),
                store,
                workers=1,
                on_progress=lambda p: _stop_after_a_chunk(p, seen),
            )
        first = seen[-1]
        assert first.unit == "run" and first.work_total == 2 * 60
        assert 0 < first.work_done < first.work_total
        seen.clear()
        final = run_experiment(
            experiment_from_dict(budgeted), store, workers=1, on_progress=seen.append
        )
        (row, *_) = store.trials("budgeted")
        ran = store.generations(row.id)[-1]["evaluations"]
    assert seen[0].work_at_start == first.work_done  # the stored runs, not generations
    assert final.work_done == final.work_total == 120 and ran >= 60
    assert all(p.work_done + p.work_live <= 120 for p in seen)


class _Stopped(Exception):
    """Raised from a progress callback to stop a run between chunks."""


def _stop_after_a_chunk(progress, seen):
    seen.append(copy.copy(progress))
    if progress.work_done > 0:
        raise _Stopped


def test_chunks_continue_a_trial_exactly():
    config = grid(experiment_from_dict(SMALL))[1].config
    whole = run_chunk(config.model_dump_json(), None, 6)
    first = run_chunk(config.model_dump_json(), None, 4)
    rest = run_chunk(config.model_dump_json(), first["checkpoint"][1], 6)
    assert first["records"] + rest["records"] == whole["records"]
    assert rest["result"] is not None and whole["result"] is not None
    assert rest["result"].final_genomes.tobytes() == whole["result"].final_genomes.tobytes()


@pytest.mark.bit_exact
def test_sigkill_and_resume_gives_identical_results(tmp_path):
    raw = {**SMALL, "generations": 40, "chunk": 2, "task": {"steps": 100}}
    config_file = tmp_path / "exp.toml"
    config_file.write_text(toml_of(raw))
    reference = tmp_path / "reference.db"
    with Store(reference) as store:
        run_experiment(experiment_from_dict(raw), store, workers=1)

    killed = tmp_path / "killed.db"
    command = [
        sys.executable,
        "-m",
        "prefevo.cli",
        "experiment",
        str(config_file),
        "--out",
        str(killed),
        "--workers",
        "1",
        "--quiet",
    ]
    driver = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    stored = 0
    while time.time() < deadline and driver.poll() is None:
        if killed.exists():
            try:
                db = sqlite3.connect(f"file:{killed}?mode=ro", uri=True)
                stored = db.execute("SELECT COUNT(*) FROM generations").fetchone()[0]
                db.close()
            except sqlite3.OperationalError:
                stored = 0
            if stored >= 10:
                break
        time.sleep(0.02)
    assert driver.poll() is None, "the driver finished before it could be killed"
    workers = _children(driver.pid)
    assert workers, "the driver runs its trials in worker processes"
    os.kill(driver.pid, signal.SIGKILL)
    driver.wait(timeout=30)
    assert driver.returncode == -signal.SIGKILL
    deadline = time.time() + 15
    while time.time() < deadline and any(_alive(pid) for pid in workers):
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers), "workers outlived their killed driver"
    partial = snapshot(killed)
    assert len(partial["generations"]) < 3 * 40  # it really was cut short

    finish = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert finish.returncode == 0, finish.stderr
    resumed = snapshot(killed)
    expected = snapshot(reference)
    assert resumed == expected
    assert len(resumed["generations"]) == 3 * 40  # no generation stored twice or lost


def _children(pid):
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; only its parent's bookkeeping is left


def test_dask_local_cluster_gives_the_same_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    config = experiment_from_dict(SMALL)
    with Store(tmp_path / "local.db") as store:
        run_experiment(config, store, workers=1)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Store(tmp_path / "dask.db") as store,
    ):
        progress = run_experiment(config, store, workers=2, scheduler=cluster.scheduler_address)
        assert progress.done == 3
    assert snapshot(tmp_path / "dask.db") == snapshot(tmp_path / "local.db")


def test_unreachable_scheduler_is_a_clear_error(tmp_path):
    pytest.importorskip("distributed")
    with Store(tmp_path / "r.db") as store, pytest.raises(ConfigError, match="Dask scheduler"):
        run_experiment(
            experiment_from_dict(SMALL),
            store,
            workers=1,
            scheduler="tcp://127.0.0.1:9",
            scheduler_timeout=2.0,
        )


def test_every_committed_experiment_and_world_file_loads():
    """Each experiment file under experiments/ (its folders too: search, peers, crowds),
    each candidate world under experiments/worlds/ and each study file under
    experiments/studies/ is valid: a file the docs cite always runs."""
    from pathlib import Path

    from prefevo.run.experiment import load_experiment
    from prefevo.web.study.file import load_study
    from prefevo.world import load_world

    root = Path(__file__).resolve().parents[1] / "experiments"
    experiments = sorted(
        path for path in root.rglob("*.toml") if path.parent.name not in ("worlds", "studies")
    )
    assert {path.parent.name for path in experiments} >= {"search", "peers", "crowds"}
    worlds = sorted((root / "worlds").glob("*.toml"))
    studies = sorted((root / "studies").glob("*.toml"))
    assert experiments and worlds and studies
    for path in experiments:
        assert load_experiment(path).name, path
    for path in worlds:
        assert load_world(path).name == path.stem, path
    for path in studies:
        assert load_study(path).name == path.stem, path
