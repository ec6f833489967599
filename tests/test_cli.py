import json

import numpy as np
import pytest

from prefevo.cli import main

SIMULATE_KEYS = {"fitness", "d_edge", "d_end", "max_y", "x_half", "y_half", "x_end", "y_end"}


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.engine_bound
def test_simulate_reference_json(capsys):
    code, out, _ = run(capsys, "simulate", "--reference", "--json")
    assert code == 0
    result = json.loads(out)
    assert set(result) >= SIMULATE_KEYS
    assert result["d_end"] < 1.0


def test_simulate_in_a_named_world(capsys):
    from prefevo.robot.evaluate import evaluate
    from prefevo.robot.reference import reference_genome
    from prefevo.world import world_named

    v1 = json.loads(run(capsys, "simulate", "--reference", "--json")[1])
    code, out, _ = run(capsys, "simulate", "--reference", "--world", "v2", "--json")
    v2 = world_named("v2")
    expected = evaluate(reference_genome()[None, :], v2.task, v2.robot)
    assert code == 0 and json.loads(out)["d_end"] == float(expected.d_end[0]) != v1["d_end"]


def test_simulate_weights_file_and_random(tmp_path, capsys):
    path = tmp_path / "w.npy"
    np.save(path, np.zeros(40))
    code, out, _ = run(capsys, "simulate", "--weights", str(path), "--json")
    assert code == 0 and json.loads(out)["max_y"] < 1.0  # a still robot stays near the start
    code, out, _ = run(capsys, "simulate", "--random", "3", "--json")
    again = run(capsys, "simulate", "--random", "3", "--json")[1]
    assert code == 0 and out == again  # same seed, same controller, same result


@pytest.mark.parametrize(
    "argv, message",
    [
        (["simulate", "--weights", "/nonexistent.npy"], "does not exist"),
        (["simulate", "--reference", "--task", "/nonexistent.toml"], "does not exist"),
        (["simulate"], "one of the arguments"),
        (["trial", "--variant", "gp", "--seed", "1"], "invalid choice"),
        (["experiment", "--preset", "nope"], "unknown preset"),
        (["experiment"], "experiment file or --preset"),
    ],
)
def test_user_mistakes_exit_2_with_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        code = main(argv)
        raise SystemExit(code)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


def test_bad_weights_shape(tmp_path, capsys):
    path = tmp_path / "w.npy"
    np.save(path, np.zeros(39))
    code, _, err = run(capsys, "simulate", "--weights", str(path))
    assert code == 2 and "shape" in err


def test_trial_lists_every_bad_value(capsys):
    code, _, err = run(
        capsys, "trial", "--variant", "fs", "--seed", "-1", "--population", "-3", "--noise", "nan"
    )
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("prefevo trial: error:") for line in lines)


def test_trial_json_and_store(tmp_path, capsys):
    task = tmp_path / "short.toml"
    task.write_text("steps = 60\n")
    db = tmp_path / "r.db"
    code, out, _ = run(
        capsys,
        "trial",
        "--variant",
        "fs-ppl",
        "--seed",
        "4",
        "--generations",
        "3",
        "--population",
        "6",
        "--latency",
        "5",
        "--task",
        str(task),
        "--out",
        str(db),
        "--json",
    )
    assert code == 0
    result = json.loads(out)
    for key in (
        "variant",
        "seed",
        "generations",
        "best_d_end",
        "preferences",
        "user_stopped_at",
        "final_best_genome",
    ):
        assert key in result
    assert result["generations"] == 3 and len(result["final_best_genome"]) == 40
    from prefevo.store import Store

    with Store(db) as store:
        (row,) = store.trials("single")
        assert row.status == "done" and len(store.generations(row.id)) == 3


def test_bench_json_keys(capsys):
    code, out, _ = run(
        capsys, "bench", "--population", "2", "--steps", "10", "--repeats", "1", "--json"
    )
    assert code == 0
    result = json.loads(out)
    for key in (
        "engine_steps_per_s",
        "bare_loop_steps_per_s",
        "naive_loop_steps_per_s",
        "ratio_vs_bare",
        "ratio_vs_naive",
        "ceiling_steps_per_s",
        "ratio_vs_ceiling",
        "engine_steps_per_s_16",
        "ceiling_steps_per_s_16",
        "ratio_vs_ceiling_16",
        "engine_steps_per_s_256",
        "ceiling_steps_per_s_256",
        "ratio_vs_ceiling_256",
        "ratio_vs_ceiling_128_1thread",
        "v2_steps_per_s_256",
        "v2_rangefinders_steps_per_s_256",
        "rangefinder_cost_ratio",
    ):
        assert result[key] > 0


def test_trial_out_stores_snapshots_and_resumes_an_interrupted_trial(tmp_path, capsys):
    from prefevo.config import trial_config
    from prefevo.run.lockstep import run_trial
    from prefevo.run.workers import SNAPSHOT_EVERY
    from prefevo.store import Store
    from stored_trials import interrupted_trial

    argv = ["trial", "--variant", "ppl", "--seed", "9", "--generations", "12"]
    argv += ["--population", "6", "--latency", "5", "--query-interval", "3", "--json"]
    raw = dict(variant="ppl", seed=9, generations=12, population=6, latency=5, query_interval=3)
    config = trial_config(raw)
    alone = run_trial(config)
    # an interrupted `trial --out`: its first chunk (checkpoint_every = 10) is stored
    db = tmp_path / "r.db"
    with Store(db) as store:
        trial_id = interrupted_trial(store, config)
    code, out, _ = run(capsys, *argv, "--out", str(db))
    assert code == 0 and json.loads(out)["trial_id"] == trial_id  # resumed, not begun anew
    with Store(db) as store:
        (row,) = store.trials("single")
        assert row.status == "done"
        assert [g["best_d_end"] for g in store.generations(trial_id)] == [
            r.best_d_end for r in alone.records
        ]
        stored = store.result(trial_id)
        assert bytes(stored["final_genomes"]) == alone.final_genomes.tobytes()
        generations = [s["generation"] for s in store.snapshots(trial_id)]
        assert generations == [*range(SNAPSHOT_EVERY, 12, SNAPSHOT_EVERY), 12]


def test_a_reader_gone_away_ends_the_command_quietly():
    """`prefevo engine | head -1`: the pipe closed before the output is written ends the
    command with the shell's code for it (141), and no traceback."""
    import os
    import subprocess
    import sys

    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        done = subprocess.run(
            [sys.executable, "-m", "prefevo", "engine"],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            check=False,
        )
    finally:
        os.close(write_end)
    assert done.returncode == 141
    assert done.stderr == ""
