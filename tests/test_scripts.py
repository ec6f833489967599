"""The scripts whose numbers docs/measurements/v1-grid.md quotes run on a real store.

They need a full store (population snapshots and pickled user models), and they
refuse a compact one with one line.
"""

import subprocess
import sys
from pathlib import Path

import pytest

from prefevo.run.driver import run_experiment
from prefevo.run.experiment import experiment_from_dict
from prefevo.store import Store
from stored_trials import small_experiment

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.fixture(scope="module")
def full_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("scripts") / "t.db"
    with Store(path) as store:
        run_experiment(experiment_from_dict(small_experiment("t", generations=6, chunk=3)), store)
    return path


def run(name, *args, env=None):
    return subprocess.run(
        [sys.executable, str(SCRIPTS / name), *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
    )


def test_learnability_reports_each_model(full_store):
    done = run(
        "learnability.py", full_store, "--experiment", "t", "--policies", "60", "--iterations", "50"
    )
    assert done.returncode == 0, done.stderr
    assert "60 distinct policies from t" in done.stdout
    for condition in ("mlp", "linear", "no-compass", "gp", "ensemble"):
        assert any(line.split()[:1] == [condition] for line in done.stdout.splitlines())


def test_learnability_measures_what_m_shown_policies_teach(full_store):
    done = run(
        "learnability.py", full_store, "--experiment", "t", "--policies", "60",
        "--iterations", "50", "--shown", "10", "20", "--hidden", "3", "8",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[1].split() == ["condition", "hidden", "m=10", "m=20"]
    rows = [line.split() for line in lines[2:]]
    assert [row[:2] for row in rows] == [
        ["mlp", "3"], ["mlp", "8"], ["linear", "-"], ["no-compass", "3"], ["no-compass", "8"],
        ["gp", "-"], ["ensemble", "-"],
    ]  # fmt: skip
    assert all(-1.0 <= float(value) <= 1.0 for row in rows for value in row[2:])
    # --comparisons: each shown policy meets two earlier ones, and the table says so
    fewer = run(
        "learnability.py", full_store, "--experiment", "t", "--policies", "60",
        "--iterations", "50", "--shown", "10", "--hidden", "3", "--comparisons", "2",
    )  # fmt: skip
    assert fewer.returncode == 0, fewer.stderr
    assert "2 comparisons a policy" in fewer.stdout.splitlines()[0]
    full_m10 = {tuple(row[:2]): row[2] for row in rows}
    few_m10 = {tuple(row.split()[:2]): row.split()[2] for row in fewer.stdout.splitlines()[2:]}
    assert set(few_m10) <= set(full_m10)
    assert any(few_m10[key] != full_m10[key] for key in few_m10)  # other answers, other fits


def test_model_agreement_reports_each_learned_cell(full_store):
    done = run("model_agreement.py", full_store, "--experiment", "t")
    assert done.returncode == 0, done.stderr
    cells = {tuple(line.split()[:2]) for line in done.stdout.splitlines()}
    assert {("ppl", "mlp"), ("fs-ppl", "mlp"), ("ppl", "linear")} <= cells


def test_a_compact_store_is_refused_in_one_line(full_store, tmp_path):
    from prefevo.analysis.report.export import export_compact_store

    with Store(full_store, readonly=True) as store:
        export_compact_store(store, tmp_path / "compact.db")
    for name in ("learnability.py", "model_agreement.py"):
        done = run(name, tmp_path / "compact.db", "--experiment", "t")
        assert done.returncode == 1
        assert "compact store" in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_second_half_follows_each_trials_best_robot(full_store):
    done = run("second_half.py", full_store, "t")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "t" and lines[1].split()[:3] == ["trial", "variant", "user_model"]
    with Store(full_store, readonly=True) as store:
        stored = {row.id: row for row in store.trials("t")}
    rows = [line.split() for line in lines[2:-1]]
    assert sorted(int(row[0]) for row in rows) == sorted(stored)
    for row in rows:  # the re-simulated final population's best is the stored one
        assert float(row[-1]) == pytest.approx(stored[int(row[0])].best_d_end, abs=0.006)
    assert lines[-1].startswith("median walked towards the light in the 2nd half:")


def test_native_rangefinders_counts_every_ray_step_of_the_engines_walks(full_store, tmp_path):
    """scripts/native_rangefinders.py: the stored final robots and a given genome walk
    as the engine walks them, and every ray-step is counted once by what MuJoCo's
    sensor hits, its ray cast as the sensor casts it."""
    import json

    import numpy as np

    from prefevo.robot.reference import reference_genome

    np.save(tmp_path / "reference.npy", reference_genome())
    out = tmp_path / "native.json"
    done = run(
        "native_rangefinders.py", full_store, "--robots", "2", "--starts", "2",
        "--steps", "60", "--genome", tmp_path / "reference.npy", "--json", out,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    assert result["angles_deg"] == [18.0, -18.0, 54.0, -54.0, 90.0, -90.0]
    assert result["range_m"] == 4.0 and result["steps"] == 60
    groups = result["groups"]
    assert [group["walks"] for group in groups.values()] == [4, 2]
    for group in groups.values():
        assert group["walks_as_the_engine"] == group["walks"]
        assert group["ray_cast_unlike_the_sensor"] == 0
        by = group["by_what_the_native_ray_hits"]
        assert group["ray_steps"] == group["walks"] * 60 * 6
        assert sum(row["ray_steps"] for row in by.values()) == group["ray_steps"]
        bins = group["barrier_readings_differ_by_at_most"]
        assert sum(bins.values()) == by["barrier"]["ray_steps"] > 0  # 2.9 m ahead
        assert group["not_the_barrier"] == sum(
            by[cause]["ray_steps"] for cause in ("floor", "legs", "light")
        )
    assert "walks as the engine's, bit for bit: 4 of 4" in done.stdout
    refused = run("native_rangefinders.py", tmp_path / "none.db")
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
    assert "Traceback" not in refused.stderr


def test_the_native_rangefinders_page_quotes_its_counts():
    """docs/measurements/rangefinders.md's table is what its JSON of counts holds."""
    import json

    root = SCRIPTS.parent
    result = json.loads((root / "docs/measurements/rangefinders/native.json").read_text())
    page = (root / "docs/measurements/rangefinders.md").read_text()
    assert result["angles_deg"] == [18.0, -18.0, 54.0, -54.0, 90.0, -90.0]
    assert result["starts"] == 21 and result["steps"] == 1000 and result["range_m"] == 4.0
    robots, reference = result["groups"].values()
    assert robots["trials"] == list(range(1, 21)) and robots["walks"] == 420
    for group in (robots, reference):
        assert group["walks_as_the_engine"] == group["walks"]
        assert group["ray_cast_unlike_the_sensor"] == 0
        by, total = group["by_what_the_native_ray_hits"], group["ray_steps"]
        assert by["legs"]["ray_steps"] == 0
        for cause in ("barrier", "floor", "nothing"):
            assert f"{100 * by[cause]['ray_steps'] / total:.2f} %" in page, cause
        assert f"{100 * group['not_the_barrier'] / total:.2f} %" in page
        floor = group["walks_meeting"]["floor"]
        assert f"{floor} of {group['walks']}" in page
    assert (
        f"{100 * reference['by_what_the_native_ray_hits']['light']['ray_steps'] / 126000:.2f} %"
        in page
    )
    seen = robots["by_what_the_native_ray_hits"]["floor"][
        "where_the_analytic_ray_reads_the_barrier"
    ]
    assert f"{seen:,}" in page and f"{robots['ray_steps']:,}" in page


def test_learnability_gives_the_noisy_oracles_accuracy(full_store):
    done = run(
        "learnability.py", full_store, "--experiment", "t", "--policies", "60",
        "--iterations", "10", "--oracle-noise", "0", "100",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    rho = {
        float(line.split()[1].rstrip(":")): float(line.split()[-1])
        for line in done.stdout.splitlines()
        if line.startswith("oracle_noise")
    }
    assert rho[0.0] == 1.0  # the exact oracle ranks as dEdge does
    assert abs(rho[100.0]) < 0.5  # an error far wider than dEdge's spread ranks at random


def test_learnability_trains_on_the_distances_themselves_as_a_what_if(full_store):
    args = ["--experiment", "t", "--policies", "60", "--iterations", "50", "--shown", "20"]
    eq4 = run("learnability.py", full_store, *args)
    truth = run("learnability.py", full_store, *args, "--target", "d-edge")
    assert eq4.returncode == truth.returncode == 0, eq4.stderr + truth.stderr
    assert "trained on eq. 4's scores" in eq4.stdout.splitlines()[0]
    assert "trained on -dEdge itself" in truth.stdout.splitlines()[0]
    # same policies, same draws, another target: the models differ
    assert eq4.stdout.splitlines()[2:] != truth.stdout.splitlines()[2:]


def crowd_rows(done):
    """learnability.py --crowd's table: {(condition, hidden, teacher): [rho per m]}, and
    its lines about the crowd's answers."""
    lines = done.stdout.splitlines()
    table = {
        tuple(line.split()[:3]): [float(v) for v in line.split()[3:]]
        for line in lines[3:]
        if not line.startswith("crowd's")
    }
    about = dict(line.split(" (shown): ") for line in lines if line.startswith("crowd's"))
    return table, {what: values.split() for what, values in about.items()}


def test_learnability_crowd_of_plain_members_is_the_one_surrogate(full_store, tmp_path):
    # five noiseless members answering every pair: one surrogate answering it five times
    (tmp_path / "plain.toml").write_text("crowd = [{}, {}, {}, {}, {}]\n")
    args = ["--experiment", "t", "--policies", "60", "--iterations", "20", "--shown", "10"]
    done = run("learnability.py", full_store, *args, "--crowd", tmp_path / "plain.toml")
    assert done.returncode == 0, done.stderr
    assert "every member answers each pair" in done.stdout.splitlines()[1]
    table, about = crowd_rows(done)
    assert about["crowd's answers a pair"] == ["5.00"]
    assert about["crowd's scores' Spearman with -dEdge"] == ["1.00"]
    for condition, hidden in [("mlp", "3"), ("linear", "-"), ("gp", "-"), ("ensemble", "-")]:
        assert table[(condition, hidden, "crowd")] == table[(condition, hidden, "one")]


def test_learnability_crowd_answering_at_random_teaches_nothing(full_store, tmp_path):
    (tmp_path / "random.toml").write_text("crowd = [{noise = 0.5}, {noise = 0.5}, {noise = 0.5}]")
    args = ["--experiment", "t", "--policies", "60", "--iterations", "20", "--shown", "10", "20"]
    done = run(
        "learnability.py", full_store, *args, "--crowd", tmp_path / "random.toml",
        "--crowd-answers", "1",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "the quickest 1 answer each pair" in done.stdout.splitlines()[1]
    table, about = crowd_rows(done)
    assert about["crowd's answers a pair"] == ["1.00", "1.00"]  # as many as the one surrogate
    assert all(abs(float(v)) < 0.25 for v in about["crowd's scores' Spearman with -dEdge"])
    crowd = [v for key, rhos in table.items() if key[2] == "crowd" for v in rhos]
    one = [v for key, rhos in table.items() if key[2] == "one" for v in rhos]
    assert abs(sum(crowd) / len(crowd)) < 0.15 < sum(one) / len(one)


def test_learnability_refuses_a_bad_crowd_in_one_line(full_store, tmp_path):
    (tmp_path / "typo.toml").write_text("crowd = [{nosie = 0.2}]\n")
    (tmp_path / "more.toml").write_text("crowd = [{}]\ncrowd_answers = 2\n")
    shown = ["--shown", "10"]
    for args in (
        ["--crowd", tmp_path / "typo.toml", *shown],
        ["--crowd", tmp_path / "more.toml", *shown],
        ["--crowd", tmp_path / "missing.toml", *shown],
        ["--crowd", "b-pref"],  # without --shown
    ):
        done = run("learnability.py", full_store, "--experiment", "t", *args)
        assert done.returncode == 2, (args, done.stdout, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1 and "error:" in done.stderr, args


def test_model_agreement_simulates_each_trial_in_its_own_world(tmp_path):
    # v2's robot is not v1's: re-simulated with the wrong one, the final population's
    # best robot would not be the stored best. The oracle's rows are reported too.
    path = tmp_path / "v2.db"
    experiment = small_experiment(
        "w", generations=4, world="v2", variants=["fs-ppl"], user_models=["mlp", "oracle"]
    )
    with Store(path) as store:
        run_experiment(experiment_from_dict(experiment), store)
        stored = {row.user_model: row.best_d_end for row in store.trials("w")}
    done = run("model_agreement.py", path, "--experiment", "w")
    assert done.returncode == 0, done.stderr
    rows = {line.split()[1]: line.split() for line in done.stdout.splitlines()[1:]}
    assert set(rows) == {"mlp", "oracle"}
    for model, row in rows.items():
        assert float(row[-1]) == pytest.approx(stored[model], abs=0.006)


def test_find_reference_searches_a_candidate_worlds_robot(tmp_path):
    """--world-file: a clock robot's 48 weights, and the robust count at the end."""
    import numpy as np

    world = tmp_path / "w.toml"
    world.write_text('name = "c"\nbase = "v2"\n[robot]\nclock_hz = 1.0\n[task]\nsteps = 40\n')
    out = tmp_path / "found.npy"
    done = run("find_reference.py", "--world-file", world, "--generations", "2",
               "--popsize", "4", "--out", out)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert np.load(out).shape == (48,)
    assert "of 20 starts at 0.5 deg" in done.stdout


def test_find_reference_with_fresh_starts_saves_the_mean_as_it_goes(tmp_path):
    """--resample-starts (the upper bound): each check prints the robust count of
    CMA-ES's mean and saves it; the staged objective runs too."""
    import numpy as np

    world = tmp_path / "w.toml"
    world.write_text('name = "s"\nbase = "v2"\n[task]\nsteps = 40\n')
    out = tmp_path / "mean.npy"
    done = run("find_reference.py", "--world-file", world, "--generations", "2",
               "--popsize", "4", "--resample-starts", "2", "--check-every", "1",
               "--objective", "staged", "--out", out)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("mean at the light from") == 2
    assert np.load(out).shape == (40,)


def test_find_reference_worst_of_the_starts_scores_no_better_than_their_mean(tmp_path):
    """--statistic worst: the same first generation, from the same starts, scored by
    each candidate's worst run, can only score worse than by the runs' mean."""
    world = tmp_path / "w.toml"
    world.write_text('name = "s"\nbase = "v2"\n[task]\nsteps = 40\n')

    def first_loss(statistic: str) -> float:
        done = run("find_reference.py", "--world-file", world, "--generations", "1",
                   "--popsize", "4", "--resample-starts", "3", "--start-degrees", "5",
                   "--statistic", statistic, "--out", tmp_path / f"{statistic}.npy")  # fmt: skip
        assert done.returncode == 0, done.stderr
        (line,) = [line for line in done.stdout.splitlines() if line.startswith("gen    0")][:1]
        return float(line.split("loss ")[1].split()[0])

    assert first_loss("worst") > first_loss("mean")


def test_find_reference_hands_over_to_fitness_and_records_the_mean(tmp_path):
    """--handover-at: the objective is dEdge + dEnd before it, eq. 1's fitness from it
    (its losses are -fitness: negative); --record keeps the mean's held-out outcome at
    every check and at the end; --handover-sigma alone is refused in one line."""
    import json

    world = tmp_path / "w.toml"
    world.write_text('name = "s"\nbase = "v2"\n[task]\nsteps = 40\n')
    for restart in ([], ["--handover-sigma", "0.5"]):
        record = tmp_path / "probe.json"
        done = run("find_reference.py", "--world-file", world, "--generations", "3",
                   "--popsize", "4", "--resample-starts", "2", "--check-every", "1",
                   "--handover-at", "2", *restart, "--record", record,
                   "--out", tmp_path / "mean.npy")  # fmt: skip
        assert done.returncode == 0, done.stderr
        checks = json.loads(record.read_text())["checks"]
        assert [c["objective"] for c in checks] == ["around", "around", "fitness"]
        assert all(0 <= c["at_light"] <= 20 and c["mean_d_end"] > 0 for c in checks)
        final = json.loads(record.read_text())["final"]
        assert final["mean_d_end"] == checks[-1]["mean_d_end"]  # the final mean, as checked
        after = [line for line in done.stdout.splitlines() if "hands over" in line]
        assert after == ["gen    2 hands over to fitness"]
        losses = [line.split("loss ")[1].split()[0] for line in done.stdout.splitlines()
                  if line.startswith("gen    2") and "loss" in line]  # fmt: skip
        assert all(float(loss) < 0 for loss in losses)
    done = run("find_reference.py", "--handover-sigma", "0.5", "--out", tmp_path / "x.npy")
    assert done.returncode == 2
    assert "--handover-sigma needs --handover-at" in done.stderr
    assert "Traceback" not in done.stderr


def test_find_reference_with_a_trials_draws_repeats_that_trials_search(tmp_path):
    """--draws-of-trial: the probe's CMA-ES mean is the CMA-ES trial's of that seed bit
    for bit (the trial's search stream and fresh starts): under fitness alone, and under
    the relay of perfect information handing over at a fixed generation, as the probes'
    --handover-at does (one generation later is another search); the probe
    without the trial's draws is another search. Misuse is refused in one line."""
    import numpy as np

    from prefevo.config import trial_config
    from prefevo.run.lockstep import run_trial

    task_file = tmp_path / "t.toml"
    task_file.write_text("steps = 40\n")
    fresh = {"steps": 40, "evaluation_starts": 2, "start_noise_deg": 2.0,
             "fresh_starts": True, "fresh_score": "estimate"}  # fmt: skip

    def trial_mean(**settings) -> np.ndarray:
        """CMA-ES's mean after 4 generations told: slot 0 of the 5th's population."""
        config = {"variant": "fs", "search": "cma-es", "seed": 5, "generations": 5,
                  "population": 9, "task": fresh, **settings}  # fmt: skip
        return run_trial(trial_config(config)).final_genomes[0]

    def probe_mean(*args) -> np.ndarray:
        out = tmp_path / "mean.npy"
        done = run("find_reference.py", "--task", task_file, "--generations", "4",
                   "--popsize", "8", "--resample-starts", "2", "--start-degrees", "2",
                   "--check-every", "100", "--out", out, *args)  # fmt: skip
        assert done.returncode == 0, done.stderr
        return np.load(out)

    trial = ["--draws-of-trial", "5"]
    fs = trial_mean()
    assert np.array_equal(probe_mean("--objective", "fitness", *trial), fs)
    assert not np.array_equal(probe_mean("--objective", "fitness", "--seed", "5"), fs)
    relay = trial_mean(variant="fs-ppl", user_model="oracle", combine="relay",
                       fs_ppl_prefers="edge_and_end", oracle_reads="criterion",
                       stop_after_passes=1000000, stop_at_generation=2, latency=5,
                       train_after_round=5, query_interval=2)  # fmt: skip
    around = ("--objective", "around", *trial)
    assert np.array_equal(probe_mean(*around, "--handover-at", "2"), relay)
    assert not np.array_equal(probe_mean(*around, "--handover-at", "3"), relay)
    for misuse, says in (
        ([], "--draws-of-trial needs --resample-starts"),
        (["--resample-starts", "2", "--handover-at", "2", "--handover-sigma", "1"],
         "a trial never restarts CMA-ES"),
        (["--resample-starts", "2", "--statistic", "worst"], "scores by the runs' mean"),
    ):  # fmt: skip
        done = run("find_reference.py", *trial, *misuse, "--out", tmp_path / "x.npy")
        assert done.returncode == 2 and says in done.stderr and "Traceback" not in done.stderr


def test_open_loop_body_drives_a_knee_body_by_its_clock(tmp_path):
    """scripts/open_loop_body.py: the knee body has eight motors, the clock alone drives
    them, and the instrument's shares come out; a bad --solref is refused in one line."""
    import importlib.util

    import numpy as np

    spec = importlib.util.spec_from_file_location("open_loop_body", SCRIPTS / "open_loop_body.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    from prefevo.world import world_named

    world = world_named("v2")
    task = world.task.model_copy(update={"obstacles": (), "steps": 60})
    knee = module.OpenLoopBody(task, world.robot, "knee", None)
    paper = module.OpenLoopBody(task, world.robot, "paper", "0.1 3")
    assert knee.model.nu == 8 and knee.n_weights == 16 and paper.model.nu == 4
    assert (paper.end(np.zeros(8)) == paper.end(np.zeros(8))).all()  # deterministic
    # with zero weights every target is 0: the robot stands, wherever its hips started
    turned = paper.end(np.zeros(8), np.radians([0.5, -0.5, 0.5, -0.5]))
    assert np.linalg.norm(turned - paper.start) < 0.05
    done = run("open_loop_body.py", "--body", "knee", "--generations", "1", "--popsize", "4")
    assert done.returncode == 0, done.stderr
    assert "v2, knee body, solref default, seed 1, farthest: walks" in done.stdout
    assert "start 0.5 deg" in done.stdout and "w 1e-9" in done.stdout
    refused = run("open_loop_body.py", "--solref", "soft")
    assert refused.returncode == 2 and "--solref must be two numbers" in refused.stderr


def test_switch_controllers_is_the_plain_walk_when_both_are_the_same(tmp_path):
    """scripts/switch_controllers.py: one controller twice walks evaluate's walk bit for
    bit; after the switch the second controller walks on; bad input is refused."""
    import importlib.util

    import numpy as np

    from prefevo.robot.evaluate import evaluate
    from prefevo.run.robustness import start_angles
    from prefevo.world import world_named

    spec = importlib.util.spec_from_file_location("switch", SCRIPTS / "switch_controllers.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    world = world_named("v2")
    task = world.task.model_copy(update={"steps": 60})
    first, second = np.random.default_rng(4).uniform(-1, 1, size=(2, 40))
    hips = start_angles(3, 0.5)
    same = module.switched_walk(first, first, 30, task, world.robot, hips, {30, 60})
    switched = module.switched_walk(first, second, 30, task, world.robot, hips, {30, 60})
    plain = evaluate(np.repeat(first[None], 3, axis=0), task, world.robot, hip_angles=hips)
    assert same[60].tobytes() == plain.position_end.tobytes()
    assert switched[30].tobytes() == same[30].tobytes()
    assert not np.array_equal(switched[60], same[60])
    np.save(tmp_path / "a.npy", first)
    weights = tmp_path / "a.npy"
    done = run("switch_controllers.py", weights, weights, "--world", "v2",
               "--switch", "20", "--steps", "40", "--report-every", "10")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "at the switch (step 20)" in done.stdout and done.stdout.count("of the light from") == 2
    refused = run("switch_controllers.py", weights, tmp_path / "none.npy",
                  "--switch", "50", "--steps", "40")  # fmt: skip
    assert refused.returncode == 2
    assert "--switch 50 must be below --steps 40" in refused.stderr
    assert "none.npy" in refused.stderr and "Traceback" not in refused.stderr


def test_controller_bound_lays_out_a_hidden_layer_and_searches(tmp_path):
    """scripts/controller_bound.py --controller hidden: the weights' layout (a recurrent network's
    matrices in order), a network of zero weights stands still from a turned start, a
    tiny search prints its robust count and saves the mean."""
    import importlib.util

    import numpy as np

    from prefevo.world import world_named

    spec = importlib.util.spec_from_file_location("bound", SCRIPTS / "controller_bound.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    network = module.HiddenLayerNetwork(10, 3, recurrent=True)
    assert network.n_weights == 3 * 10 + 3 * 3 + 4 * 3
    first, recurrence, second = network.matrices(np.arange(51.0)[None])
    assert first[0, 0, 1] == 1 and recurrence[0, 0, 0] == 30 and second[0, 3, 2] == 50
    world = world_named("v2")
    task = world.task.model_copy(update={"steps": 40})
    still = module.HiddenLayerNetwork(10, 3, recurrent=False)
    hips = np.radians([[0.5, -0.5, 0.5, -0.5]])
    d_edge, d_end = module.walk(still, np.zeros((1, still.n_weights)), task, world.robot, hips)
    assert abs(d_end[0] - np.hypot(*task.target)) < 0.05  # it stays at the start
    # a world that places its obstacles: each run in its own placement's world
    placing = task.model_copy(
        update={"evaluation_starts": 2, "start_noise_deg": 2.0, "placement_x_m": 1.0}
    )
    genomes = np.random.default_rng(0).uniform(-1, 1, (2, still.n_weights))
    rows = np.array([[0.01, 0, 0, 0, 0.5], [0, 0.01, 0, 0, -0.5]])
    edges, ends = module.walk(still, genomes, placing, world.robot, rows)
    for k in range(2):
        alone = module.walk(
            still, genomes[k : k + 1], placing.placed(rows[k, 4]), world.robot, rows[k : k + 1, :4]
        )
        assert (alone[0][0], alone[1][0]) == (edges[k], ends[k])
    out = tmp_path / "mean.npy"
    done = run("controller_bound.py", "--world-file", tmp_path / "w.toml")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    (tmp_path / "w.toml").write_text('name = "s"\nbase = "v2"\n[task]\nsteps = 40\n')
    done = run("controller_bound.py", "--world-file", tmp_path / "w.toml", "--hidden", "2",
               "--recurrent", "--generations", "1", "--popsize", "4", "--starts", "2",
               "--check-every", "1", "--out", out)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "recurrent, 2 hidden units, 32 weights" in done.stdout
    assert "mean at the light from" in done.stdout and np.load(out).shape == (32,)


def _controller_bound():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bound", SCRIPTS / "controller_bound.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_steered_gait_keeps_the_gait_and_steers_by_the_rays(tmp_path):
    """scripts/controller_bound.py --controller steer: the rays never touch the gait's
    weights; with nothing in range (or the steer blinded) the commands are the gait's;
    with a ray reading, --steer sides raises one side's stride gain by what it lowers
    the other's; and the gait-only start, the held gait and the bad inputs."""
    import json

    import numpy as np

    from prefevo.robot.parameters import RobotParameters

    module = _controller_bound()
    robot = RobotParameters(rangefinder_angles_deg=(18.0, -18.0), rangefinder_range=4.0)
    rays = np.arange(12)[robot.rangefinder_columns]
    sides = module.SteeredGait(12, rays, "sides")
    legs = module.SteeredGait(12, rays, "legs")
    assert (sides.n_gait, sides.n_steer, legs.n_steer) == (40, 2, 8)
    assert list(sides.gait_columns) == list(range(10))  # the rays are columns 10, 11
    rng = np.random.default_rng(0)
    genome = rng.uniform(-1, 1, (1, sides.n_weights))
    inputs = rng.uniform(0, 1, (1, robot.n_inputs))
    gait = np.tanh(genome[:, :40].reshape(4, 10) @ inputs[0, :10])
    blind = inputs.copy()
    blind[:, 10:] = 0.0  # nothing in range
    alone = sides.policy(genome)(blind)[0]  # the gain is exactly 1: the gait's commands
    assert np.array_equal(alone, sides.policy(sides.blinded(genome[0])[None])(inputs)[0])
    assert np.allclose(alone, gait) and not np.allclose(sides.policy(genome)(inputs)[0], gait)
    steer = sides.steer_matrix(genome)[0]
    left, right = module.LEFT_SIDE > 0, module.LEFT_SIDE < 0
    assert list(module.LEFT_SIDE) == [1.0, -1.0, -1.0, 1.0]  # front_left .. back_left
    assert np.array_equal(steer[left], -steer[right][[1, 0]])  # the sides against each other
    gain = 1 + np.tanh(steer @ inputs[0, 10:])
    assert np.allclose(gain[left] + gain[right][[1, 0]], 2.0)
    assert np.allclose(sides.policy(genome)(inputs)[0], np.clip(gait * gain, -1, 1))
    start = module.first_genome(legs, np.arange(40.0))
    assert start.shape == (48,) and np.array_equal(start[40:], np.zeros(8))
    # the paper's network told its placement: a gait of 40 reads neither ray nor shift
    paper = module.PaperNetwork(13, np.append(rays, 12))
    start = module.first_genome(paper, np.arange(40.0)).reshape(4, 13)
    assert np.array_equal(start[:, :10].ravel(), np.arange(40.0)) and not start[:, 10:].any()
    assert np.array_equal(paper.blinded(np.ones(52)).reshape(4, 13)[:, 10:], np.zeros((4, 3)))
    world = tmp_path / "w.toml"
    world.write_text(
        'name = "s"\nbase = "v2"\n[robot]\nrangefinder_angles_deg = [18.0, -18.0]\n'
        "rangefinder_range = 4.0\n[task]\nsteps = 40\nstart_noise_deg = 2.0\n"
        "placement_x_m = 1.0\n"
    )
    gait_file = tmp_path / "gait.npy"
    np.save(gait_file, rng.uniform(-1, 1, 40))
    out, record = tmp_path / "mean.npy", tmp_path / "record.json"
    done = run("controller_bound.py", "--world-file", world, "--controller", "steer",
               "--steer-only", "--x0", gait_file, "--generations", "1", "--popsize", "4",
               "--starts", "2", "--check-every", "1", "--out", out, "--record", record)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "a steered gait (sides), 40 + 2 weights, the gait held" in done.stdout
    mean = np.load(out)
    assert np.array_equal(mean[:40], np.load(gait_file)) and mean.shape == (42,)
    done = run("controller_bound.py", "--world-file", world, "--controller", "paper",
               "--sense", "placement", "--x0", gait_file, "--generations", "1", "--popsize",
               "4", "--starts", "2", "--check-every", "1", "--out", out)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "the paper's network, 52 weights, told its placement" in done.stdout
    summary = json.loads(record.read_text())
    assert summary["checks"][0]["generation"] == 1
    assert set(summary["final"]) == {
        "generation", "seeing at 0.5 degrees", "blinded at 0.5 degrees",
        "seeing at 2.0 degrees", "blinded at 2.0 degrees",
    }  # fmt: skip
    # told its placement: each run's last input is its shift over placement_x_m (1 m)
    from prefevo.world import load_world

    placing, seen = load_world(world), []

    class Recorder(module.PaperNetwork):
        def policy(self, genomes):
            def commands(inputs):
                seen.append(inputs[:, -1].copy())
                return np.zeros((len(inputs), 4))

            return commands

    rows = np.array([[0.01, 0, 0, 0, 0.5], [0, 0.01, 0, 0, -0.25], [0, 0, 0, 0, 0.5]])
    told = Recorder(13, np.array([10, 11, 12]))
    module.walk(told, np.zeros((3, 52)), placing.task, placing.robot, rows)
    assert sorted({float(v) for each in seen for v in each}) == [-0.25, 0.5]
    steer = ["--controller", "steer", "--world-file", world]
    for bad, says in (
        (["--controller", "steer", "--world", "v2"], "needs a robot with rangefinders"),
        ([*steer, "--steer-only"], "needs --controller steer and --x0"),
        ([*steer, "--x0", tmp_path / "none.npy"], "--x0"),
        ([*steer, "--x0", record], "--x0"),
        ([*steer, "--x0", out, "--steer", "legs"], "this controller takes 48 or a gait's 40"),
        (["--world", "v2", "--sense", "placement"], "needs a world with placement_x_m > 0"),
    ):
        refused = run("controller_bound.py", *bad, "--generations", "1")
        assert refused.returncode == 2 and says in refused.stderr, refused.stderr
        assert "Traceback" not in refused.stderr


def test_compare_calibrations_tests_each_arm(tmp_path):
    import json

    def table(finals):
        cell = {"reached": 0.5, "final_d_end": finals, "reached_robustly": 0.0}
        return {"search": {"fs": {"300": cell}}}

    first, second = tmp_path / "a.json", tmp_path / "b.json"
    first.write_text(json.dumps(table([0.5, 2.0, 0.7, 3.0])))
    second.write_text(json.dumps(table([2.5, 3.0, 2.7, 3.5])))
    done = run("compare_calibrations.py", first, second, "--labels", "A", "B")
    assert done.returncode == 0, done.stderr
    (line,) = [line for line in done.stdout.splitlines() if line.startswith("fs ")]
    assert "2/4, 0 robustly" in line and line.split()[-1] == "0.146"  # scipy, exact U
    (tmp_path / "bad.json").write_text("{")
    assert run("compare_calibrations.py", first, tmp_path / "bad.json").returncode == 2


def test_calibrate_script_measures_the_barrier_as_a_local_optimum():
    """scripts/calibrate.py (is the barrier a real local optimum of eq. 1?) prints the
    shipped controllers' numbers, as `prefevo simulate` gives them, and its tables."""
    done = run("calibrate.py", "--samples", "3")
    assert done.returncode == 0, done.stderr
    from prefevo.robot.evaluate import evaluate
    from prefevo.robot.reference import reference_genome
    from prefevo.task import paper_task

    reference = evaluate(reference_genome(), paper_task())
    assert f"reference  fitness {reference.fitness[0]:.4f}  dEnd {reference.d_end[0]:.2f}" in (
        done.stdout
    )
    assert done.stdout.count("\n 0.") + done.stdout.count("\n 1.") == 4  # four step sizes
    assert "random controllers: past barrier" in done.stdout


def test_fastest_gait_measures_the_fastest_controller_it_met(tmp_path):
    """scripts/fastest_gait.py: CMA-ES on displacement, then the instrument on the
    fastest; with --no-touch the touch inputs' weights are zero."""
    import json

    import numpy as np

    world = tmp_path / "w.toml"
    world.write_text('name = "short"\nbase = "v2"\n[task]\nsteps = 40\n')
    out = tmp_path / "fast.json"
    args = ["--world-file", world, "--generations", "2", "--popsize", "4", "--draws", "1",
            "--starts", "2", "--json", out]  # fmt: skip
    done = run("fastest_gait.py", *args, "--no-touch")
    assert done.returncode == 0, done.stderr
    assert "short without touch: the fastest of 2 generations walks" in done.stdout
    found = json.loads(out.read_text())
    genome = np.array(found["genome"]).reshape(4, 10)
    assert (genome[:, :4] == 0).all() and (genome[:, 4:] != 0).any()
    assert found["robustness"]["displacement"] == pytest.approx(found["distance"])
    assert set(found["robustness"]["start_spread"]) == {"0.1", "0.5", "2"}
    assert run("fastest_gait.py", "--world", "v9").returncode == 2
    # --open-loop: only a clock's weights evolve, and a world without one is refused
    clocked = tmp_path / "c.toml"
    clocked.write_text('name = "c"\nbase = "v2"\n[robot]\nclock_hz = 1.0\n[task]\nsteps = 40\n')
    args[1] = clocked
    done = run("fastest_gait.py", *args, "--open-loop")
    assert done.returncode == 0, done.stderr
    assert "c open-loop: the fastest" in done.stdout
    genome = np.array(json.loads(out.read_text())["genome"]).reshape(4, 12)
    assert (genome[:, :10] == 0).all() and (genome[:, 10:] != 0).all()
    refused = run("fastest_gait.py", "--world", "v2", "--open-loop")
    assert refused.returncode == 2 and "needs a world with a clock" in refused.stderr


RESULTS = Path(__file__).resolve().parents[1] / "results"


def search_rows(tmp_path, stores, *args):
    """search_rows.py --json on copies of committed stores (``results/``-relative names;
    the script writes held-out outcomes it computes): the table, and the copies."""
    import json
    import shutil

    copies = []
    for name in stores:
        copies.append(tmp_path / name.replace("/", "-"))
        shutil.copy(RESULTS / name, copies[-1])
    done = run("search_rows.py", *copies, *args, "--json")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), copies


#: search.md's sections on four fresh starts were measured against FS's first ten seeds
FS_AS_MEASURED = ("--first", "search-v2-half27-cmaes-k4-fs/fs=10")


def held_out_medians(table):
    """Each arm's held-out median, to the 2 decimals docs/measurements/search.md quotes."""
    return {key: round(entry["held_out_median"], 2) for key, entry in table.items()}


def test_search_rows_gives_each_arm_its_held_out_outcome_and_test(tmp_path):
    table, (store,) = search_rows(
        tmp_path, ["search.db"], "--experiment", "search-v2-half27-afpo-k1"
    )
    fs, oracle = (
        table["search-v2-half27-afpo-k1/fs"],
        table["search-v2-half27-afpo-k1/fs-ppl-oracle"],
    )
    # what docs/measurements/search.md quotes, read from the held-out outcomes stored
    assert round(fs["held_out_median"], 2) == 3.72
    assert round(oracle["held_out_median"], 2) == 3.52
    assert (fs["robust"], oracle["robust"]) == (0, 0)
    assert [t["user_stopped_at"] for t in oracle["trials"]] == [30, 30, 40, 100, 10]
    assert round(oracle["against"]["p"], 2) == 0.42
    assert "against" not in fs
    refused = run("search_rows.py", store, "--against", "nothing/fs")
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1


def test_search_rows_takes_probes_run_outside_the_trial_as_an_arm(tmp_path):
    """--probe NAME FILE...: find_reference.py's records (what a shell glob gives) are
    the arm probe/NAME, by seed, tested against a stored arm; a file that is not a
    record, or a name without files, is refused in one line."""
    import json

    records = []
    for seed, (d_end, at_light) in enumerate([(0.5, 18), (2.0, 3), (1.0, 16)], start=1):
        final = {"generation": 300, "objective": "fitness", "mean_d_end": d_end,
                 "at_light": at_light}  # fmt: skip
        records.append(tmp_path / f"seed-{seed}.json")
        records[-1].write_text(json.dumps({"seed": seed, "checks": [final], "final": final}))
    table, (store,) = search_rows(
        tmp_path, ["search-k4/fs.db"], "--against", "search-v2-half27-cmaes-k4-fs/fs",
        *FS_AS_MEASURED,
        "--probe", "handover", records[2], records[0], records[1],
    )  # fmt: skip
    probe = table["probe/handover"]
    assert [t["seed"] for t in probe["trials"]] == [1, 2, 3]
    assert [t["held_out_at_light"] for t in probe["trials"]] == [18, 3, 16]
    assert (probe["n"], probe["robust"], probe["held_out_median"]) == (3, 2, 1.0)
    assert probe["exact_start_median"] is None
    # every probe nearer than every FS trial: 3 against 10 gives p = 2 / C(13, 3)
    assert probe["against"]["p"] == pytest.approx(2 / 286)
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    refused = run("search_rows.py", store, "--probe", "x", bad)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "not a find_reference.py --record file" in refused.stderr
    refused = run("search_rows.py", store, "--probe", "x")
    assert refused.returncode == 2
    assert "give the arm's name, then its record files" in refused.stderr


def test_search_rows_judges_an_arm_by_its_first_replicates_when_asked(tmp_path):
    """--first ARM=N: the arm as it stood at N seeds (its first N replicates), in the
    arm's own row and as the baseline of the others; bad forms refused in one line."""
    fs = "search-v2-half27-cmaes-k4-fs/fs"
    whole, (store, _) = search_rows(tmp_path, ["search-k4/fs.db", "search-relay/relay.db"])
    cut, _ = search_rows(
        tmp_path, ["search-k4/fs.db", "search-relay/relay.db"], "--first", f"{fs}=3",
        "--against", fs,
    )  # fmt: skip
    assert cut[fs]["n"] == 3 and cut[fs]["trials"] == whole[fs]["trials"][:3]
    relay = "search-v2-half27-cmaes-k4-relay/fs-ppl-oracle"
    assert cut[relay]["trials"] == whole[relay]["trials"]  # the other arms whole
    from prefevo.analysis.report.stats import compare

    expected = compare(
        "fs", [t["held_out_mean_d_end"] for t in whole[fs]["trials"][:3]],
        "relay", [t["held_out_mean_d_end"] for t in whole[relay]["trials"]],
    )  # fmt: skip
    assert cut[relay]["against"]["p"] == expected.p
    for bad, says in [
        (f"{fs}=0", "whole number >= 1"),
        (f"{fs}", "whole number >= 1"),
        ("nothing/fs=3", "no finished arm nothing/fs there"),
    ]:
        refused = run("search_rows.py", store, "--first", bad)
        assert refused.returncode == 2 and says in refused.stderr, bad
        assert [line for line in refused.stderr.splitlines() if "error:" in line] == [
            refused.stderr.splitlines()[-1]]  # argparse's usage, then the one line  # fmt: skip


def test_cmaes_means_judges_each_cma_es_trials_mean_from_the_held_out_starts(tmp_path):
    """scripts/cmaes_means.py: slot 0 of each CMA-ES trial's snapshot (its mean) at
    the generations asked, from the 20 held-out starts; AFPO's trials are left out;
    bad input is refused in one line."""
    import json

    import numpy as np

    from prefevo.config import stored_trial_config
    from prefevo.run.robustness import held_out_d_ends

    path = tmp_path / "cma.db"
    mapping = small_experiment("c", generations=5, chunk=5, variants=["fs"])
    afpo = small_experiment("a", generations=5, chunk=5, variants=["fs"])
    mapping["trial"] = {**mapping["trial"], "search": "cma-es", "population": 4}
    with Store(path) as store:
        run_experiment(experiment_from_dict(mapping), store)
        run_experiment(experiment_from_dict(afpo), store)
    done = run("cmaes_means.py", path, "--at", "5,7", "--json")
    assert done.returncode == 0, done.stderr
    (entry,) = json.loads(done.stdout)
    assert entry["experiment"] == "c" and set(entry["means"]) == {"5"}  # no snapshot at 7
    with Store(path, readonly=True) as store:
        (row,) = store.trials("c")
        genomes = {s["generation"]: s["genomes"] for s in store.snapshots(row.id)}[5]
        config = stored_trial_config(row.config_json)
    d_ends = held_out_d_ends(genomes[:1], config.task, config.robot)[0]
    assert entry["means"]["5"]["mean_d_end"] == float(np.mean(d_ends))
    assert entry["means"]["5"]["at_light"] == int((d_ends < 1.0).sum())
    refused = run("cmaes_means.py", path, "--at", "x")  # argparse: its usage, then the line
    assert refused.returncode == 2 and "give generations as 150,300" in refused.stderr
    refused = run("cmaes_means.py", path, "--at", "5", "--experiment", "nothing")
    assert (
        refused.returncode == 2 and refused.stderr == "cmaes_means: error: no experiment nothing\n"
    )
    assert run("cmaes_means.py", tmp_path / "none.db", "--at", "5").returncode == 2


def test_the_probes_handover_table_is_what_its_records_give(tmp_path):
    """docs/measurements/search.md, "The probes' handover at ten seeds": the records
    in results/probes/handover, against FS's ten stored trials, and beside the relay's
    CMA-ES means (results/probes/means)."""
    import json

    import numpy as np

    from prefevo.analysis.report.stats import compare

    records = [RESULTS / "probes" / "handover" / f"seed-{s}.json" for s in range(1, 11)]
    later = [RESULTS / "probes" / "handover" / f"seed-{s}.json" for s in range(11, 15)]
    table, _ = search_rows(
        tmp_path, ["search-k4/fs.db"], "--against", "search-v2-half27-cmaes-k4-fs/fs",
        *FS_AS_MEASURED,
        "--probe", "handover", *records, "--probe", "fourteen", *records, *later,
    )  # fmt: skip
    fourteen = table["probe/fourteen"]
    assert [round(t["held_out_mean_d_end"], 2) for t in fourteen["trials"][10:]] == [
        2.34, 3.02, 2.61, 3.74]  # fmt: skip
    assert (round(fourteen["held_out_median"], 2), fourteen["robust"]) == (2.25, 1)
    assert round(fourteen["against"]["p"], 5) == 0.00094
    probe = table["probe/handover"]
    assert [t["seed"] for t in probe["trials"]] == list(range(1, 11))
    assert [t["held_out_at_light"] for t in probe["trials"]] == [18, 12, 13, 1, 10, 4, 2, 3, 2, 3]
    assert (round(probe["held_out_median"], 2), probe["robust"]) == (2.10, 1)
    assert round(probe["against"]["p"], 5) == 0.00018
    assert probe["against"]["cliffs_delta"] == 1.0  # every probe nearer than every FS
    handover = {}
    for record in records:
        loaded = json.loads(record.read_text())
        (check,) = [c for c in loaded["checks"] if c["generation"] == 150]
        assert check["objective"] == "around" and loaded["args"]["handover_at"] == 150
        handover[loaded["seed"]] = check["mean_d_end"]
    means = json.loads((RESULTS / "probes" / "means" / "relay-criterion-streak15.json").read_text())
    relay_at_150 = [m["means"]["150"]["mean_d_end"] for m in means]
    relay_final = [t["held_out_mean_d_end"] for t in search_rows(
        tmp_path, ["search-relay/relay-criterion-streak15.db"])[0][
        "search-v2-half27-cmaes-k4-relay-criterion-streak15/fs-ppl-oracle"]["trials"]]  # fmt: skip
    at_150 = compare("relay", relay_at_150, "probe", [handover[s] for s in range(1, 11)])
    final = compare(
        "relay", relay_final, "probe", [t["held_out_mean_d_end"] for t in probe["trials"]]
    )
    assert (round(float(np.median(relay_at_150)), 2), round(at_150.p, 2)) == (2.91, 0.12)
    assert round(final.p, 3) == 0.026
    # the trial with the probes' handover, its CMA-ES means (results/probes/means)
    fixed = json.loads((RESULTS / "probes" / "means" / "relay-criterion-at150.json").read_text())
    fixed = fixed[:10]  # the first ten replicates (the file has twenty)
    assert [m["means"]["150"] for m in fixed] == [m["means"]["150"] for m in means]  # bit for bit
    at_300 = [m["means"]["300"]["mean_d_end"] for m in fixed]
    assert round(float(np.median(at_300)), 2) == 2.81
    assert [m["means"]["300"]["at_light"] for m in fixed] == [2, 0, 15, 0, 3, 0, 0, 0, 0, 9]
    pulled_back = sorted(range(10), key=lambda i: relay_at_150[i])[5:]
    assert sorted(pulled_back) == [3, 5, 6, 7, 8]  # the five farthest at the handover


def test_the_one_fresh_start_table_is_what_its_store_gives(tmp_path):
    table, _ = search_rows(tmp_path, ["search-k1.db"], "--against", "search-v2-half27-cmaes-k1/fs")
    medians = held_out_medians(table)
    # docs/measurements/search.md, "Is it the stop rule?"
    assert medians == {
        "search-v2-half27-cmaes-k1/fs": 3.12,
        "search-v2-half27-cmaes-k1/fs-ppl-oracle": 3.34,
        "search-v2-half27-cmaes-k1-streak3/fs-ppl-oracle": 3.31,
        "search-v2-half27-cmaes-k1-answers-to-end/ppl-oracle": 3.47,
        "search-v2-half27-cmaes-k1-answers-to-end/fs-ppl-oracle": 3.47,
    }
    assert all(entry["robust"] == 0 for entry in table.values())
    streak = table["search-v2-half27-cmaes-k1-streak3/fs-ppl-oracle"]
    assert [t["user_stopped_at"] for t in streak["trials"]] == [100, 110, 70, 40, 50]


def test_the_four_fresh_starts_table_is_what_its_stores_give(tmp_path):
    stores = [
        "search.db",
        *sorted(f"search-k4/{p.name}" for p in (RESULTS / "search-k4").glob("*.db")),
    ]
    names = ["search-v2-half27-cmaes-k4" + tag for tag in ("", "-streak3", "-answers-to-end")]
    experiments = [arg for name in names for arg in ("--experiment", name)]
    table, _ = search_rows(
        tmp_path, stores, *experiments, "--against", "search-v2-half27-cmaes-k4/fs"
    )
    # docs/measurements/search.md, "Four fresh starts: a later stop is worse"
    medians = held_out_medians(table)
    assert medians == {
        "search-v2-half27-cmaes-k4/fs": 3.01,
        "search-v2-half27-cmaes-k4/fs-ppl-oracle": 3.0,
        "search-v2-half27-cmaes-k4-streak3/fs-ppl-oracle": 3.84,
        "search-v2-half27-cmaes-k4-answers-to-end/fs-ppl-oracle": 3.81,
    }
    never = table["search-v2-half27-cmaes-k4-answers-to-end/fs-ppl-oracle"]["against"]
    assert round(never["p"], 4) == 0.0079 and never["cliffs_delta"] == -1.0


def test_the_perfect_information_rows_are_what_their_store_gives(tmp_path):
    table, _ = search_rows(tmp_path, ["search-criterion.db"])
    # docs/measurements/search.md: the perfect-information rows at K = 1 and K = 4
    medians = held_out_medians(table)
    assert medians == {
        "search-v2-half27-cmaes-k1-criterion/ppl-oracle": 3.66,
        "search-v2-half27-cmaes-k1-criterion/fs-ppl-oracle": 3.27,
        "search-v2-half27-cmaes-k4-criterion/ppl-oracle": 3.11,
        "search-v2-half27-cmaes-k4-criterion/fs-ppl-oracle": 3.51,
    }
    assert all(entry["robust"] == 0 for entry in table.values())


def test_the_estimate_rows_begun_are_what_their_store_gives(tmp_path):
    table, _ = search_rows(tmp_path, ["search-estimate.db"])
    # docs/measurements/search.md, "The estimate scored, begun: 2 seeds"
    per_trial = {
        key: [round(t["held_out_mean_d_end"], 2) for t in entry["trials"]]
        for key, entry in table.items()
    }
    assert per_trial == {
        "search-v2-half27-cmaes-k4-criterion-estimate/ppl-oracle": [3.72, 1.67],
        "search-v2-half27-cmaes-k4-criterion-estimate/fs-ppl-oracle": [3.65, 2.48],
    }


def test_the_relay_rows_and_their_curves_are_what_their_stores_give(tmp_path):
    import sqlite3

    import numpy as np

    from prefevo.analysis.report.stats import compare

    relay = sorted(f"search-relay/{p.name}" for p in (RESULTS / "search-relay").glob("*.db"))
    table, copies = search_rows(
        tmp_path,
        ["search-k4/fs.db", *relay],
        "--against",
        "search-v2-half27-cmaes-k4-fs/fs",
        *FS_AS_MEASURED,
    )
    # docs/measurements/search.md, "The relay"
    at_light = {key: [t["held_out_at_light"] for t in e["trials"]] for key, e in table.items()}
    medians = held_out_medians(table)
    against = {key: round(e["against"]["p"], 4) for key, e in table.items() if "against" in e}
    arm = "search-v2-half27-cmaes-k4-{}/fs-ppl-oracle".format
    assert medians == {
        "search-v2-half27-cmaes-k4-fs/fs": 3.05,
        arm("relay"): 3.10,
        arm("relay-criterion"): 2.43,
        arm("relay-streak15"): 2.67,
        arm("relay-criterion-streak15"): 2.84,
        arm("relay-criterion-at150"): 2.95,  # twenty seeds (its first ten: below)
        arm("relay-at150"): 3.11,  # twenty seeds (its first ten: below)
    }
    assert at_light["search-v2-half27-cmaes-k4-fs/fs"] == [0] * 10
    assert at_light[arm("relay")] == [0, 0, 0, 0, 1]
    assert at_light[arm("relay-criterion")] == [0, 0, 13, 0, 7]
    assert at_light[arm("relay-streak15")] == [0, 1, 3, 1, 4]
    # ten seeds: the first five beat FS (every one nearer), the next five did not
    assert at_light[arm("relay-criterion-streak15")] == [2, 1, 17, 0, 5, 0, 0, 1, 0, 13]
    later = table[arm("relay-criterion-streak15")]["trials"]
    assert [t["user_stopped_at"] for t in later[5:]] == [None, None, None, 230, 150]
    # the probes' fixed handover inside the trial: every user stopped at 150, level with FS
    fixed = table[arm("relay-criterion-at150")]
    assert [t["user_stopped_at"] for t in fixed["trials"]] == [150] * 20
    assert at_light[arm("relay-criterion-at150")][:10] == [2, 1, 10, 0, 5, 0, 0, 0, 0, 13]
    first_ten = fixed["trials"][:10]
    assert not any(t["robust"] for t in first_ten)
    exact = float(np.median([t["exact_start_d_end"] for t in first_ten]))
    assert round(exact, 2) == 2.29
    fs = [t["held_out_mean_d_end"] for t in table["search-v2-half27-cmaes-k4-fs/fs"]["trials"]]
    held_out = [t["held_out_mean_d_end"] for t in first_ten]
    assert round(float(np.median(held_out)), 2) == 2.84
    assert round(compare("at150", held_out, "fs", fs).p, 3) == 0.162
    assert against == {
        arm("relay"): 0.4396,
        arm("relay-criterion"): 0.0193,
        arm("relay-streak15"): 0.4396,
        arm("relay-criterion-streak15"): 0.4727,
        arm("relay-criterion-at150"): 0.0903,
        arm("relay-at150"): 0.6129,
    }
    stopped = table[arm("relay-criterion")]["trials"]
    assert [t["user_stopped_at"] for t in stopped] == [60, 50, 60, 60, 60]
    # the held-out curves stored with the perfect-information trials (report --every 50)
    curves = {}
    for copy in copies[1:]:
        with sqlite3.connect(copy) as db:
            rows = db.execute("SELECT trial_id, generation, share FROM held_out").fetchall()
        curves[copy.name] = {(t, g): round(share * 20) for t, g, share in rows}
    streak5, streak15 = (
        curves[f"search-relay-relay-criterion{tag}.db"] for tag in ("", "-streak15")
    )
    assert [streak5[3, g] for g in range(50, 301, 50)] == [3, 10, 9, 17, 12, 13]
    assert [streak15[t, 150] for t in range(1, 6)] == [1, 0, 16, 0, 0]
    # the fixed handover: where half the walks were pulled back to the barrier
    (fixed_copy,) = [c for c in copies if c.name.endswith("relay-criterion-at150.db")]
    with sqlite3.connect(fixed_copy) as db:
        ends = db.execute(
            "SELECT t.replicate, g.generation, g.best_d_edge, g.highest_y FROM generations g "
            "JOIN trials t ON t.id = g.trial_id WHERE g.generation IN (149, 299)"
        ).fetchall()
    edge = {(r, g): (d, y) for r, g, d, y in ends}
    back = [r for r in range(10) if edge[r, 299][1] < 2.4]
    assert back == [3, 5, 6, 7, 8]
    assert all(edge[r, 149][0] < 0.85 and edge[r, 299][0] > 1.6 for r in back)
    assert all(edge[r, 299][1] > 5.4 for r in range(10) if r not in back)
    # eq. 4's oracle with the same handover: level, and split the same way
    assert at_light[arm("relay-at150")][:10] == [0, 0, 3, 0, 3, 0, 3, 0, 2, 0]
    assert table[arm("relay-at150")]["robust"] == 0  # in none of twenty
    oracle_ten = [t["held_out_mean_d_end"] for t in table[arm("relay-at150")]["trials"][:10]]
    assert round(float(np.median(oracle_ten)), 2) == 3.02
    assert round(compare("oracle", oracle_ten, "fs", fs).p, 2) == 0.21
    (oracle_copy,) = [c for c in copies if c.name.endswith("-relay-at150.db")]
    with sqlite3.connect(oracle_copy) as db:
        highest = dict(
            db.execute(
                "SELECT t.replicate, g.highest_y FROM generations g "
                "JOIN trials t ON t.id = g.trial_id WHERE g.generation = 299"
            ).fetchall()
        )
        answers = db.execute("SELECT count(*) FROM preferences").fetchone()[0]
    assert [r for r in range(10) if highest[r] < 2.4] == [0, 1, 3, 5, 9]
    assert answers == 20 * 120


def test_the_what_it_takes_table_is_what_the_stores_give(tmp_path):
    """docs/measurements/what-it-takes.md: every row of its table (seeds, the held-out
    median and range, the robust count, p against its group's FS row, the exact-start
    median, CPU a trial) from the committed stores and probe records."""
    import re

    rows = _table_rows("what-it-takes.md", 9, "`")
    folders = [RESULTS / "search-k4", RESULTS / "search-relay"]
    grouped = [str(p.relative_to(RESULTS)) for f in folders for p in sorted(f.glob("*.db"))]
    stores = ["search.db", "search-k1.db", "search-criterion.db", "search-estimate.db", *grouped]
    probes = sorted((RESULTS / "probes" / "handover").glob("seed-*.json"))
    tables: dict[str, dict] = {}
    baseline = None
    assert len(rows) == 25 and rows[-1][-1].startswith("`probe/handover`")
    for cells in rows:
        key = re.search(r"`([^`]+)`", cells[-1]).group(1)
        if key.endswith("/fs"):
            baseline = key
        if baseline not in tables:
            tables[baseline], _ = search_rows(
                tmp_path, stores, "--against", baseline, "--probe", "handover", *probes
            )
        entry = tables[baseline][key]
        d_ends = [t["held_out_mean_d_end"] for t in entry["trials"]]
        seeds, median_range, robust, p, exact, cpu = cells[2:8]
        assert int(seeds) == entry["n"], key
        low, high = min(d_ends), max(d_ends)
        assert median_range == f"{entry['held_out_median']:.2f} ({low:.2f} - {high:.2f})", key
        assert int(robust) == entry["robust"], key
        if key == baseline:
            assert p == "", key
        else:
            assert float(p.split()[0]) == float(f"{entry['against']['p']:.2g}"), key
        if exact:
            assert exact == f"{entry['exact_start_median']:.2f} m", key
        if not key.startswith("probe/"):
            assert cpu.startswith(f"{entry['cpu_seconds_median']:.0f} s"), key


def test_twenty_seeds_of_the_probes_and_the_trial_are_one_search(tmp_path):
    """docs/measurements/search.md, "Twenty seeds of each": the second ten of each arm,
    the probes against the trial by CMA-ES's means, and the forty draws pooled."""
    import json

    import numpy as np

    from prefevo.analysis.report.stats import compare

    records = sorted((RESULTS / "probes" / "handover").glob("seed-*.json"))
    table, _ = search_rows(
        tmp_path, ["search-k4/fs.db", "search-relay/relay-criterion-at150.db",
                   "search-relay/relay-at150.db"],
        "--against", "search-v2-half27-cmaes-k4-fs/fs", *FS_AS_MEASURED,
        "--probe", "handover", *records,
    )  # fmt: skip
    fs = [t["held_out_mean_d_end"] for t in table["search-v2-half27-cmaes-k4-fs/fs"]["trials"]]
    probes = table["probe/handover"]["trials"]
    trial = table["search-v2-half27-cmaes-k4-relay-criterion-at150/fs-ppl-oracle"]["trials"]
    assert [t["seed"] for t in probes] == list(range(1, 21)) and len(trial) == 20

    def second_ten(trials: list) -> tuple[float, float]:
        values = [t["held_out_mean_d_end"] for t in trials[10:]]
        return round(float(np.median(values)), 2), round(compare("a", values, "fs", fs).p, 2)

    assert second_ten(probes) == (3.03, 0.31)
    assert second_ten(trial) == (2.95, 0.14)
    oracle = table["search-v2-half27-cmaes-k4-relay-at150/fs-ppl-oracle"]
    assert second_ten(oracle["trials"]) == (3.14, 0.73)
    assert (round(oracle["held_out_median"], 2), oracle["robust"]) == (3.11, 0)
    assert round(oracle["against"]["p"], 2) == 0.61

    def nearer_than_every_fs(trials: list) -> int:
        return sum(t["held_out_mean_d_end"] < min(fs) for t in trials)

    assert nearer_than_every_fs(probes[10:]) == 4
    assert [nearer_than_every_fs(trial[:10]), nearer_than_every_fs(trial[10:])] == [5, 5]

    def means(name: str) -> list[dict]:
        return json.loads((RESULTS / "probes" / "means" / f"{name}.json").read_text())

    trial_means = means("relay-criterion-at150")
    at_300 = [m["means"]["300"]["mean_d_end"] for m in trial_means]
    fs_300 = [m["means"]["300"]["mean_d_end"] for m in means("fs")]
    assert round(float(np.median(fs_300)), 2) == 3.04
    assert round(float(np.median(at_300)), 2) == 2.81
    assert round(compare("t", at_300, "fs", fs_300).p, 3) == 0.062
    probe_finals = [t["held_out_mean_d_end"] for t in probes]
    assert round(compare("probes", probe_finals, "trial", at_300).p, 2) == 0.39
    at_handover = []
    for record in records:
        checks = {c["generation"]: c for c in json.loads(record.read_text())["checks"]}
        if 150 in checks:
            at_handover.append(checks[150]["mean_d_end"])
    assert len(at_handover) == 17  # seeds 15 - 17 were checked every 100 generations
    trial_150 = [m["means"]["150"]["mean_d_end"] for m in trial_means]
    assert round(compare("probes", at_handover, "trial", trial_150).p, 2) == 0.46
    pooled = probe_finals + at_300
    assert round(float(np.median(pooled)), 2) == 2.59
    assert round(compare("pooled", pooled, "fs", fs_300).p, 3) == 0.014
    robust = [t["seed"] for t in probes if t["robust"]] + [
        m["replicate"] for m in trial_means if m["means"]["300"]["at_light"] >= 16]  # fmt: skip
    assert robust == [1, 19]


def test_blind_rays_compares_a_controller_seeing_and_blinded(tmp_path):
    """scripts/blind_rays.py: the held-out outcome with the rays and with their weights 0;
    a world without rays and a genome of another robot are refused in one line."""
    import json

    import numpy as np

    world = tmp_path / "rays.toml"
    world.write_text(
        'name = "rays"\nbase = "v2"\n\n[robot]\nrangefinder_angles_deg = [25.0, -25.0]\n'
        "rangefinder_range = 4.0\n\n[task]\nsteps = 60\n"
    )
    genome = np.random.default_rng(1).uniform(-1, 1, 4 * 12)
    np.save(tmp_path / "g.npy", genome)
    done = run(
        "blind_rays.py", "--world-file", world, tmp_path / "g.npy", "--json", tmp_path / "o.json"
    )
    assert done.returncode == 0, done.stderr
    (row,) = json.loads((tmp_path / "o.json").read_text())
    for key in ("seeing_0.5deg", "blinded_0.5deg", "seeing_2deg", "blinded_2deg"):
        assert 0 <= row[key]["at_the_light"] <= 20 and row[key]["mean_d_end"] > 0
    assert row["seeing_0.5deg"]["mean_d_end"] != row["blinded_0.5deg"]["mean_d_end"]
    plain = tmp_path / "plain.toml"
    plain.write_text('name = "plain"\nbase = "v2"\n')
    for refused in (
        run("blind_rays.py", "--world-file", plain, tmp_path / "g.npy"),
        run("blind_rays.py", "--world-file", world, tmp_path / "o.json"),
    ):
        assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1


def test_barrier_shift_moves_the_barrier_and_nothing_else(tmp_path):
    """scripts/barrier_shift.py: a walk too short to reach the barrier ends where it ends
    wherever the barrier is, unless it reads the barrier with rays; a shift beyond 5 m
    and a genome of another robot are refused in one line."""
    import json

    import numpy as np

    rays = tmp_path / "rays.toml"
    rays.write_text(
        'name = "rays"\nbase = "v2"\n\n[robot]\nrangefinder_angles_deg = [25.0, -25.0]\n'
        "rangefinder_range = 4.0\n\n[task]\nsteps = 60\n"
    )
    blind = tmp_path / "blind.toml"
    blind.write_text('name = "blind"\nbase = "v2"\n\n[task]\nsteps = 60\n')
    rng = np.random.default_rng(1)
    np.save(tmp_path / "rays.npy", rng.uniform(-1, 1, 4 * 12))
    np.save(tmp_path / "blind.npy", rng.uniform(-1, 1, 4 * 10))
    ends = {}
    for name in ("rays", "blind"):
        out = tmp_path / f"{name}.json"
        done = run(
            "barrier_shift.py", "--world-file", tmp_path / f"{name}.toml",
            tmp_path / f"{name}.npy", "--lateral", "0", "1", "--forward", "-0.5", "--json", out,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        (row,) = json.loads(out.read_text())
        assert [(s["lateral"], s["forward"]) for s in row["shifts"]] == [(0, 0), (1, 0), (0, -0.5)]
        ends[name] = [s["mean_d_end"] for s in row["shifts"]]
    assert len(set(ends["blind"])) == 1  # 60 steps never reach the barrier
    assert len(set(ends["rays"])) == 3  # but the rays read where it is
    for refused in (
        run("barrier_shift.py", "--world-file", blind, tmp_path / "blind.npy", "--lateral", "9"),
        run("barrier_shift.py", "--world-file", blind, tmp_path / "rays.npy"),
    ):
        assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1


def test_the_barrier_moved_table_is_what_its_records_give():
    """sensing.md, "Does a walk round the barrier find the barrier, or a place?":
    each row's counts from its barrier_shift.py record, the rows citing a record in its
    order, and each record's walk in place as blind_rays.py's record has it."""
    import json
    import re

    root = Path(__file__).resolve().parents[1]
    rows = _table_rows("sensing.md", 16, "-barrier-moved.json`")
    assert len(rows) == 4
    seen: dict[str, int] = {}
    for cells in rows:
        path = re.search(r"`([^`]+)`", cells[-1]).group(1)
        record = json.loads((root / path).read_text())[seen.get(path, 0)]
        seen[path] = seen.get(path, 0) + 1
        shifts = record["shifts"]
        assert [(s["lateral"], s["forward"]) for s in shifts] == [
            (dx, 0.0) for dx in (-1.0, -0.5, -0.25, -0.1, 0.0, 0.1, 0.25, 0.5, 1.0)
        ] + [(0.0, dy) for dy in (-0.5, -0.25, 0.25, 0.5)]
        assert cells[2:15] == [str(s["at_the_light"]) for s in shifts], path
    blinded = {
        Path(row["weights"]).name: row["seeing_0.5deg"]["at_the_light"]
        for row in json.loads((root / "docs/robustness/v2-half27-rays-blinded.json").read_text())
    }
    for record in json.loads(
        (root / "docs/robustness/v2-half27-rays6-range4-barrier-moved.json").read_text()
    ):
        in_place = next(s for s in record["shifts"] if s["lateral"] == s["forward"] == 0.0)
        assert in_place["at_the_light"] == blinded[Path(record["weights"]).name]


def _table_rows(page_name: str, cells_per_row: int, marker: str) -> list[list[str]]:
    """The rows of the tables on ``docs/measurements/PAGE_NAME`` with ``cells_per_row``
    cells whose last cell holds ``marker``."""
    page = (Path(__file__).resolve().parents[1] / "docs/measurements" / page_name).read_text()
    table = [[cell.strip() for cell in line.strip("|").split("|")]
             for line in page.splitlines() if line.startswith("| ")]  # fmt: skip
    return [cells for cells in table if len(cells) == cells_per_row and marker in cells[-1]]


def test_the_rays_short_arms_are_what_their_stores_give(tmp_path):
    """sensing.md, "The short arms": the short arms' table is the
    one scripts/rays_table.py prints from the compact stores in results/rays/ (seeds,
    held-out median and range, robust count, p against the same robot's FS arm, exact
    start, CPU), every row of it, in its order."""
    import shutil

    copies = []
    for store in sorted((RESULTS / "rays").glob("*.db")):
        copies.append(tmp_path / store.name)
        shutil.copy(store, copies[-1])
    longer = [path for path in copies if path.name.startswith("v2-")]  # v2's barrier
    assert len(copies) - len(longer) >= 11
    done = run("rays_table.py", *copies, "--figure", tmp_path / "arms.png")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "arms.png").read_bytes().startswith(b"\x89PNG")
    printed = done.stdout.splitlines()[2:]
    page = (Path(__file__).resolve().parents[1] / "docs/measurements/sensing.md").read_text()
    on_the_page = [
        line
        for line in page.splitlines()
        if "`search-v2-half27-rays" in line and "-placed" not in line  # the placed: below
    ]
    assert len(printed) == 2 * (len(copies) - len(longer))
    assert on_the_page == printed
    # v2's longer barrier: its own table, every row of it on the page, in its order
    printed = run("rays_table.py", "--barrier", "3.6", *copies).stdout.splitlines()[2:]
    on_the_page = [line for line in page.splitlines() if "| `search-v2-rays" in line]
    assert len(longer) >= 1 and len(printed) == 2 * len(longer)
    assert on_the_page == printed


def test_the_placed_short_arms_are_what_their_stores_give(tmp_path):
    """placed.md, "A barrier placed anew at each start": the arms' table is the one
    ``rays_table.py --placed`` prints from results/placed/ (the robot without rays
    among them), and the default table leaves those stores out."""
    import shutil

    copies = []
    for store in sorted((RESULTS / "placed").glob("*.db")):
        copies.append(tmp_path / store.name)
        shutil.copy(store, copies[-1])
    assert len(copies) >= 2
    done = run("rays_table.py", "--placed", *copies)
    assert done.returncode == 0, done.stderr
    printed = done.stdout.splitlines()[2:]
    page = (Path(__file__).resolve().parents[1] / "docs/measurements/placed.md").read_text()
    on_the_page = [  # the short arms' rows (the yardstick's and the by-placement rows: below)
        line
        for line in page.splitlines()
        if "-placed15/" in line
        and "| `search-" in line
        and not line.startswith(("| `", "| v2-half27, barrier placed anew"))
    ]
    assert len(printed) == 2 * len(copies)
    assert on_the_page == printed
    assert any(line.startswith("| none |") for line in printed)
    assert run("rays_table.py", *copies).stdout.splitlines()[2:] == []


def placing_stores() -> list[Path]:
    """The committed stores of the worlds that place the barrier anew at each start: the
    short arms' (results/placed/) and the best candidate's yardstick (results/peers/placed-*)."""
    return [*sorted((RESULTS / "placed").glob("*.db")), *sorted(RESULTS.glob("peers/placed-*.db"))]


def test_where_the_placed_arms_get_round_is_what_their_stores_give(tmp_path):
    """placed.md, by placement: the table of each arm's held-out starts reached, binned by
    the barrier's right end, is the one scripts/placement_outcomes.py prints from the
    placing worlds' stores, every row in its order; a world that keeps its barrier in
    place is refused in one line."""
    import shutil

    copies = []
    for store in placing_stores():
        copies.append(tmp_path / f"{store.parent.name}-{store.name}")
        shutil.copy(store, copies[-1])
    done = run("placement_outcomes.py", *copies)
    assert done.returncode == 0, done.stderr
    printed = [line for line in done.stdout.splitlines() if line.startswith("| `")]
    page = (Path(__file__).resolve().parents[1] / "docs/measurements/placed.md").read_text()
    on_the_page = [line for line in page.splitlines() if line.startswith("| `search-v2-half27-")]
    assert len(printed) >= 4 and on_the_page == printed
    for line in printed:  # each row's bins add up to its whole
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        reached = [tuple(map(int, cell.split(" / "))) for cell in cells[2:]]
        whole = tuple(map(sum, zip(*reached[:-1], strict=True)))
        assert whole == reached[-1] and whole[1] == 20 * int(cells[1])
    fixed = tmp_path / "fixed.db"
    shutil.copy(RESULTS / "search-k4" / "fs.db", fixed)
    refused = run("placement_outcomes.py", fixed)
    assert refused.returncode == 2
    assert refused.stderr.strip().endswith("keeps its barrier in place")
    assert len(refused.stderr.strip().splitlines()) == 1


def test_the_rays_table_names_a_missing_store(tmp_path):
    done = run("rays_table.py", tmp_path / "absent.db")
    assert done.returncode == 2
    absent = tmp_path / "absent.db"
    assert done.stderr.strip() == f"rays_table: error: {absent}: no such results store"


def _row_record(root: Path, cells: list[str], first: int) -> tuple[str, dict]:
    """The record a table row of a search's checks names in its last cell, after checking
    the row's seed, generations and checks (``cells[first : first + 3]``) against it."""
    import json
    import re

    record_path = re.search(r"`([^`]+\.json)`", cells[-1]).group(1)
    record = json.loads((root / record_path).read_text())
    seed, generations, checks = cells[first : first + 3]
    assert int(seed) == record["args"]["seed"], record_path
    assert int(generations) == record["args"]["generations"], record_path
    assert checks == ", ".join(str(c["at_light"]) for c in record["checks"]), record_path
    return record_path, record


def test_the_rays_upper_bounds_are_what_their_records_give():
    """sensing.md and placed.md, the upper bounds with rays: each row's checks and end
    from its find_reference.py record, and the blinded outcome from blind_rays.py's record."""
    import json

    root = Path(__file__).resolve().parents[1]
    blinded = {
        Path(row["weights"]).name: row
        for record in sorted((root / "docs/robustness").glob("v2-half27-*blinded.json"))
        for row in json.loads(record.read_text())
    }
    rows = [
        *_table_rows("sensing.md", 8, "`docs/robustness/v2-half27-"),
        *_table_rows("placed.md", 8, "`docs/robustness/v2-half27-"),
    ]
    assert len(rows) >= 12
    for cells in rows:
        record_path, record = _row_record(root, cells, 2)
        end, blind = cells[5:7]
        final = record["final"]
        assert end == f"{final['at_light']} ({final['mean_d_end']:.2f} m)", record_path
        if blind == "no rays":  # nothing to blind: the robot has none
            from prefevo.world import load_world

            world = load_world(root / record["args"]["world_file"])
            assert not world.robot.rangefinder_angles_deg, record_path
            continue
        row = blinded[Path(record["args"]["out"]).name]
        expected = (
            f"{row['seeing_0.5deg']['at_the_light']} / {row['blinded_0.5deg']['at_the_light']}; "
            f"{row['seeing_2deg']['at_the_light']} / {row['blinded_2deg']['at_the_light']}"
        )
        assert row["seeing_0.5deg"]["at_the_light"] == final["at_light"], record_path
        assert blind == expected, record_path


def test_the_sense_controller_and_world_instruments_are_what_their_records_give():
    """placed.md, "Is it the sense, the controller, or the world?": each row's seed,
    generations, checks, end and seeing / blinded cells from its record (a
    controller_bound.py record, or find_reference.py's for a specialist)."""

    root = Path(__file__).resolve().parents[1]
    rows = _table_rows("placed.md", 9, "`docs/robustness/v2-half27-")
    assert len(rows) >= 9
    for cells in rows:
        record_path, record = _row_record(root, cells, 3)
        end, blind = cells[6:8]
        assert (root / record["args"]["out"]).is_file(), record_path
        final = record["final"]
        if blind == "nothing to blind":  # a specialist: the paper's robot, no sense
            assert end == f"{final['at_light']} ({final['mean_d_end']:.2f} m)", record_path
            continue
        seeing = final["seeing at 0.5 degrees"]
        assert end == f"{seeing['at_light']} ({seeing['mean_d_end']:.2f} m)", record_path
        counts = [
            final[f"{sight} at {degrees} degrees"]["at_light"]
            for degrees in ("0.5", "2.0")
            for sight in ("seeing", "blinded")
        ]
        assert blind == "{} / {}; {} / {}".format(*counts), record_path


def test_the_nsga2_row_quoted_in_peers_is_what_its_store_gives(tmp_path):
    """docs/measurements/peers.md, NSGA-II's novelty with fitness: its held-out median and
    range, p against FS and against the AFPO row, the starts at the light, its nearest
    trial, stored dEnd and CPU, as the stores give them."""
    import re
    import statistics

    page = (Path(__file__).resolve().parents[1] / "docs/measurements/peers.md").read_text()
    text = " ".join(page.split())
    stores = [
        "peers/v2-half27-k4-nsga2-novelty-fitness.db",
        "search-k4/fs.db",
        "peers/v2-half27-k4-novelty-fitness.db",
    ]
    against_fs, _ = search_rows(tmp_path, stores, "--against", "search-v2-half27-cmaes-k4-fs/fs")
    against_afpo, _ = search_rows(
        tmp_path, stores, "--against", "peers-v2-half27-k4-novelty-fitness/fs"
    )
    arm = "peers-v2-half27-k4-nsga2-novelty-fitness/fs"
    entry, afpo = against_fs[arm], against_afpo[arm]
    d_ends = [t["held_out_mean_d_end"] for t in entry["trials"]]
    reached = [t["held_out_at_light"] for t in entry["trials"]]
    nearest = min(entry["trials"], key=lambda t: t["held_out_mean_d_end"])
    assert entry["n"] == 20 and entry["robust"] == 0
    assert (
        f"Held-out it ends at {entry['held_out_median']:.2f} m "
        f"({min(d_ends):.2f} - {max(d_ends):.2f}, 20 seeds)"
    ) in text
    assert f"at p {entry['against']['p']:.2g} and than the AFPO row" in text
    quoted = re.search(r"age \(3\.44 m\) at p ([0-9.]+)", text)
    assert quoted and float(quoted.group(1)) == float(f"{afpo['against']['p']:.1g}")
    at_some = sum(r > 0 for r in reached)
    words = {19: "Nineteen", 20: "Twenty", 18: "Eighteen"}
    assert f"{words[at_some]} of its twenty final robots reach the light" in text
    median = statistics.median(reached)
    assert f"(from {min(reached)} - {max(reached)} of the 20, median {median:g})" in text
    assert (
        f"the nearest, {nearest['held_out_mean_d_end']:.2f} m, from {nearest['held_out_at_light']}"
    ) in text
    assert f"is {entry['exact_start_median']:.2f} m against" in text
    assert f"({entry['cpu_seconds_median']:.0f} s a trial" in text


def test_the_cma_mae_walks_on_the_placed_world_are_their_stores_and_read_their_rays():
    """placed.md, row (d): the ten CMA-MAE final robots in docs/robustness/ are the
    committed store's final best robots, and their record (blind_rays.py --json) says
    what the page does: 59 of 200 held-out runs at the light seeing, 5 blinded, the
    best robot 15 of 20 and none blinded."""
    import json

    import numpy as np

    from prefevo.analysis.report.held_out import final_robot_index
    from prefevo.store import Store

    docs = Path(__file__).resolve().parents[1] / "docs" / "robustness"
    weights = np.load(docs / "v2-half27-rays6-range4-placed15-cma-mae-final.npy")
    with Store(RESULTS / "peers" / "placed-rays6-cma-mae.db", readonly=True) as store:
        (name,) = store.experiments()
        rows = sorted(
            (r for r in store.trials(name) if r.status == "done"), key=lambda r: r.replicate
        )[: len(weights)]
        for row, genome in zip(rows, weights, strict=True):
            result = store.result(row.id)
            best = result["final_genomes"][
                final_robot_index(result["summary"], result["final_d_end"])
            ]
            assert np.array_equal(best, genome), row.replicate
    record = json.loads((docs / "v2-half27-rays6-range4-placed15-cma-mae-blinded.json").read_text())
    seeing = [r["seeing_0.5deg"]["at_the_light"] for r in record]
    blinded = [r["blinded_0.5deg"]["at_the_light"] for r in record]
    assert len(record) == 10 and sum(seeing) == 59 and sum(blinded) == 5
    best = int(np.argmax(seeing))
    assert (seeing[best], blinded[best]) == (15, 0)
