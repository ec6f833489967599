"""docs/cluster.md, run: `prefevo experiment --scheduler` on clusters started as a user would."""

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from prefevo.run.driver import run_experiment
from prefevo.run.experiment import experiment_from_dict
from prefevo.store import Store
from stored_trials import small_experiment
from test_experiment import snapshot, toml_of

pytest.importorskip("distributed")

DOCS = Path(__file__).resolve().parents[1] / "docs"
# 2 trials (FS and PPL), 2 generations, one chunk each way to the workers
TINY = small_experiment(
    "tiny", seed=5, variants=["fs", "ppl"], user_models=["mlp"], generations=2, chunk=1, steps=40
)


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The tiny experiment on local processes: what every cluster must reproduce."""
    folder = tmp_path_factory.mktemp("cluster")
    (folder / "tiny.toml").write_text(toml_of(TINY))
    with Store(folder / "local.db") as store:
        progress = run_experiment(experiment_from_dict(TINY), store, workers=1)
    assert progress.done == 2
    return folder / "tiny.toml", snapshot(folder / "local.db")


def prefevo(*args, cwd, env=None, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "prefevo.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        check=False,
    )


def test_experiment_on_a_scheduler_in_its_own_process(local_run, tmp_path):
    experiment_file, expected = local_run
    start = textwrap.dedent(
        """
        import sys
        from distributed import LocalCluster
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        print(cluster.scheduler_address, flush=True)
        sys.stdin.read()  # until the test closes our stdin
        cluster.close()
        """
    )
    cluster = subprocess.Popen(
        [sys.executable, "-c", start],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        address = cluster.stdout.readline().strip()
        assert re.fullmatch(r"tcp://[\d.]+:\d+", address), address
        done = prefevo(
            "experiment", str(experiment_file), "--scheduler", address, "--workers", "2",
            "--out", "dask.db", "--quiet", cwd=tmp_path,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        assert "2/2 trials done, 0 failed" in done.stdout
    finally:
        cluster.stdin.close()
        cluster.wait(timeout=60)
    assert snapshot(tmp_path / "dask.db") == expected


FAKE_SBATCH = """#!/bin/bash
# stand-in for Slurm's sbatch: run the job script as a local process group
set -e
id=$$
cp "${@: -1}" "$FAKE_SLURM/$id.sh"
setsid bash "$FAKE_SLURM/$id.sh" > "$FAKE_SLURM/$id.log" 2>&1 < /dev/null &
echo $! > "$FAKE_SLURM/$id.pid"
echo "Submitted batch job $id"
"""

FAKE_SCANCEL = """#!/bin/bash
# stand-in for Slurm's scancel: end the jobs' process groups
for id in "$@"; do
    pid=$(cat "$FAKE_SLURM/$id.pid" 2>/dev/null) || continue
    kill -TERM -- "-$pid" 2>/dev/null || true
    echo "$id" >> "$FAKE_SLURM/cancelled"
done
"""


def _doc_block(name):
    text = (DOCS / "cluster.md").read_text()
    block = re.search(rf"<!-- {re.escape(name)} -->\s*```\w+\n(.*?)```", text, re.S)
    assert block is not None, f"docs/cluster.md lost its {name}"
    return block.group(1)


def _group_alive(pgid):
    """Whether any live process is in process group ``pgid`` (a stand-in job's)."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, _, group = stat.read_text().rsplit(")", 1)[1].split()[:3]
        except (OSError, ValueError):
            continue
        if int(group) == pgid and state != "Z":
            return True
    return False


def test_docs_slurm_recipe_runs_with_a_stand_in_sbatch(local_run, tmp_path):
    pytest.importorskip("dask_jobqueue")
    experiment_file, expected = local_run
    bin_dir, jobs = tmp_path / "bin", tmp_path / "slurm"
    bin_dir.mkdir()
    jobs.mkdir()
    for name, script in (("sbatch", FAKE_SBATCH), ("scancel", FAKE_SCANCEL)):
        (bin_dir / name).write_text(script)
        (bin_dir / name).chmod(0o755)
    (tmp_path / "slurm_cluster.py").write_text(_doc_block("slurm_cluster.py"))
    (tmp_path / "driver.sh").write_text(_doc_block("driver.sh"))
    env = {
        **os.environ,
        "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
        "FAKE_SLURM": str(jobs),
        "PREFEVO_VENV": sys.prefix,
        "JOBS": "2",
    }
    try:
        done = subprocess.run(
            ["bash", "driver.sh", str(experiment_file)],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=240,
            check=False,
        )
        assert done.returncode == 0, done.stderr
        assert "2/2 trials done, 0 failed" in done.stdout
        assert "submitted 2 worker jobs" in done.stdout
        assert snapshot(tmp_path / "results.db") == expected
        scripts = sorted(jobs.glob("*.sh"))
        assert len(scripts) >= 2  # one per worker (adapt may replace a slow starter)
        for script in scripts:  # what dask-jobqueue submitted, from the docs' options
            text = script.read_text()
            assert f"source {sys.prefix}/bin/activate" in text
            assert "OMP_NUM_THREADS=1" in text and "--nthreads 1" in text
            assert "distributed.cli.dask_worker tcp://" in text
        # stopping the driver cancelled every job, and their workers ended
        cancelled = set((jobs / "cancelled").read_text().split())
        pids = {p.stem: int(p.read_text()) for p in jobs.glob("*.pid")}
        assert set(pids) <= cancelled
        deadline = time.monotonic() + 30
        while any(map(_group_alive, pids.values())) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(map(_group_alive, pids.values()))
    finally:  # whatever happened, end the stand-in jobs this test started
        for pid_file in jobs.glob("*.pid"):
            pgid = int(pid_file.read_text())
            if _group_alive(pgid):
                os.killpg(pgid, signal.SIGKILL)
