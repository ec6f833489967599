"""prefevo calibrate: the premise measured on the experiment machinery."""

import dataclasses
import json

import numpy as np
import pytest

from prefevo.analysis.report.calibration import measure
from prefevo.cli import main
from prefevo.errors import ConfigError
from prefevo.robot.evaluate import Behaviors
from prefevo.run.calibrate import CalibrationPlan, held_out_spearman, run_calibration
from prefevo.run.experiment import experiment_from_dict, grid
from prefevo.store import Store
from prefevo.world import load_world, world_from_dict, world_named

SHORT = {"name": "short", "base": "v1", "task": {"steps": 60}}
QUICK_LEARNING = {"learnability_repeats": 1, "learnability_iterations": 100}
"""The learnability measure at a tenth of its training (what it measures is not tested
here, only that it is measured; tests/test_scripts.py runs scripts/learnability.py)."""


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A tiny calibration (2 seeds, budgets 3 and 5), its store and its table: the
    tests below only read it (the scripts' tests copy the store first)."""
    plan = CalibrationPlan(world=world_from_dict(SHORT), seeds=2, budgets=(3, 5), **QUICK_LEARNING)
    db = tmp_path_factory.mktemp("calibration") / "c.db"
    with Store(db) as store:
        run_calibration(plan, store, workers=1)
        table = measure(plan, store)
    return plan, db, table


def test_calibration_table_matches_its_trials(calibrated):
    plan, db, table = calibrated
    with Store(db, readonly=True) as store:
        rows = store.trials(plan.name)
        assert sorted((r.variant, r.user_model) for r in rows) == [
            ("fs", None),
            ("fs", None),
            ("fs-ppl", "oracle"),
            ("fs-ppl", "oracle"),
        ]
        for row in rows:
            config = json.loads(row.config_json)
            assert config["world"] == "v1" and config["task"]["steps"] == 60
        fs = [r for r in rows if r.variant == "fs"]
        finals = sorted(store.generations(r.id)[2]["best_d_end"] for r in fs)
        assert table["search"]["fs"]["3"]["median_d_end"] == pytest.approx(sum(finals) / 2)
        assert table["search"]["fs"]["5"]["n"] == 2
        assert table["search"]["fs"]["3"]["final_d_end"] == [
            store.generations(r.id)[2]["best_d_end"] for r in fs
        ]
        # the robust count at the last budget: 60-step walks reach no light robustly
        assert table["search"]["fs"]["5"]["reached_robustly"] == 0.0
        assert "reached_robustly" not in table["search"]["fs"]["3"]
        learned = {"mlp", "linear", "no-compass", "gp", "ensemble"}
        assert set(table["learnability"]) == {"policies", *learned}
        for value in table["learnability"]["mlp"].values():
            assert -1.0 <= value <= 1.0
        assert table["controllers"]["reference"]["fitness"] > 0
        assert measure(plan, store) == table  # measuring again reads the same trials


@pytest.mark.parametrize(
    ("option", "suffix", "arm"),
    [("bound", "bound", ("ppl", "oracle")), ("learned", "learned", ("fs-ppl", "mlp"))],
)
def test_an_added_arm_runs_alone_and_leaves_the_other_arms_as_they_are(
    tmp_path, option, suffix, arm
):
    short = {"world": world_from_dict(SHORT), "seeds": 1, "budgets": (3,), **QUICK_LEARNING}
    plain = CalibrationPlan(**short)
    more = CalibrationPlan(**short, **{option: True})
    assert more.name == plain.name
    with Store(tmp_path / "c.db") as store:
        run_calibration(plain, store, workers=1)
        table = measure(plain, store)
        before = {r.id: store.generations(r.id) for r in store.trials(plain.name)}
        run_calibration(more, store, workers=1)
        with_arm = measure(more, store)
        # adding the arm runs only its own trials; the others are read as they were
        assert {r.id: store.generations(r.id) for r in store.trials(plain.name)} == before
        extra = store.trials(f"{plain.name}-{suffix}")
        assert [(r.variant, r.user_model, r.status) for r in extra] == [(*arm, "done")]
        # and it is the trial it would be in one grid with the others
        every_arm = {"variants": ["fs", "ppl", "fs-ppl"], "user_models": ["oracle", "mlp"]}
        together = experiment_from_dict({**plain.experiment().model_dump(), **every_arm})
        (same,) = [t for t in grid(together) if (t.variant, t.user_model) == arm]
        assert extra[0].seed == same.config.seed
    assert set(table["search"]) == {"fs", "fs-ppl (oracle)"}
    assert set(with_arm["search"]) == {"fs", "fs-ppl (oracle)", f"{arm[0]} ({arm[1]})"}
    for name in table["search"]:
        assert with_arm["search"][name] == table["search"][name]


def test_world_files_list_every_problem(tmp_path):
    path = tmp_path / "w.toml"
    path.write_text('name = "bad world"\nbase = "v7"\n[robot]\nlegs = 5\n')
    with pytest.raises(ConfigError) as error:
        load_world(path)
    assert any("name" in p for p in error.value.problems)
    path.write_text('name = "w"\n[robot]\nfriction = -1\ntorso_mass = 3\n')
    with pytest.raises(ConfigError, match="friction"):
        load_world(path)
    path.write_text('name = "w"\n[robot]\nphoto_directional = true\n')
    world = load_world(path)
    assert world.robot.photo_directional and world.base == "v1"
    assert world.task == world_named("v1").task


def test_calibrate_cli_bad_input_is_one_line(tmp_path, capsys):
    code = main(["calibrate", "--world-file", str(tmp_path / "missing.toml")])
    err = capsys.readouterr().err
    assert code == 2 and "does not exist" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit) as exit_:
        main(["calibrate", "--budgets", "150,x"])
    assert exit_.value.code == 2
    assert not (tmp_path / "calibration.db").exists()


def test_calibrate_combine_runs_fs_ppl_with_that_quality(tmp_path, capsys, monkeypatch):
    import prefevo.run.calibrate as calibrate

    # the learnability measure, which does not depend on the combine, at a tenth of its
    # training (the CLI has no option for it)
    measured = calibrate.held_out_spearman
    monkeypatch.setattr(
        calibrate,
        "held_out_spearman",
        lambda *args, **options: measured(*args, **{**options, "repeats": 1, "iterations": 100}),
    )
    world = tmp_path / "short.toml"
    world.write_text('name = "short"\nbase = "v1"\n[task]\nsteps = 60\n')
    db = tmp_path / "c.db"
    args = ["calibrate", "--world-file", str(world), "--seeds", "1", "--budgets", "3"]
    assert main([*args, "--combine", "handover", "--out", str(db), "--quiet"]) == 0
    assert "fs-ppl (oracle)" in capsys.readouterr().out
    with Store(db, readonly=True) as store:
        (name,) = store.experiments()
        assert name == "calibrate-short-s2026-g3-combine-handover"
        combines = {json.loads(r.config_json)["combine"] for r in store.trials(name)}
    assert combines == {"handover"}


def test_the_scripts_the_calibration_page_quotes_run_on_a_calibration(calibrated, tmp_path):
    """docs/measurements/ quote the numbers of three scripts: each runs on a real
    (tiny) calibration and gives what the page shows."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    scripts = Path(__file__).resolve().parents[1] / "scripts"
    plan, db, table = calibrated
    shutil.copy(db, tmp_path / "c.db")  # the scripts may keep what they compute
    (tmp_path / "c.json").write_text(json.dumps(table))

    def script(*args):
        done = subprocess.run(
            [sys.executable, str(scripts / args[0]), *args[1:]], capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr
        return done.stdout

    picture = tmp_path / "curves.png"
    assert "wrote" in script(
        "calibration_curves.py", str(tmp_path / "c.db"), plan.name, str(picture)
    )
    assert picture.read_bytes()[:4] == b"\x89PNG"
    # every robot of a 60-step walk ends within 10 m: each arm's line counts them all
    lost = script(
        "lost_at_the_light.py", str(tmp_path / "c.db"), plan.name, "--from", "0", "--near", "10"
    )
    assert lost.count("members within 10 m of the light") == 2
    assert "fs-ppl (oracle):" in lost
    rows = script("calibration_rows.py", str(tmp_path / "c.json"), "--budgets", "3,5")
    fs = table["search"]["fs"]["5"]
    assert "| short | fs | " in rows and f"{fs['median_d_end']:.2f} |" in rows
    # the what-if replays the snapshots (checking its eq. 1 against the evaluation's)
    # and, everyone being within 10 m, the best member is always one of them
    what_if = script(
        "quality_what_if.py", str(tmp_path / "c.db"), plan.name, "--from", "0", "--near", "10"
    )
    assert what_if.count("populations replayed") == 2
    assert what_if.count("is one of them in 100% of populations") == 2 * 5
    # the final populations' qualities, recomputed, are the stored ones (it asserts so)
    final = script("final_quality.py", str(tmp_path / "c.db"), plan.name)
    assert final.count("(oracle, user stopped at") == 2 and "best by quality" in final


def synthetic_behaviors(n: int, seed: int):
    """``n`` robots whose six T/2 sensor values encode dEdge through a smooth curve."""
    rng = np.random.default_rng(seed)
    d_edge = rng.uniform(0.2, 5.0, n)
    sensors = np.column_stack(
        [np.exp(-d_edge / (k + 1)) + 0.01 * rng.normal(size=n) for k in range(5)]
        + [rng.uniform(0, 1, n)]
    )
    xy = np.zeros((n, 2))
    return Behaviors(
        fitness=np.full(n, 0.5), position_half=xy, position_end=xy, d_edge=d_edge,
        d_end=d_edge, max_y=np.zeros(n), sensors_half=sensors, sensors_end=sensors,
    )  # fmt: skip


def test_held_out_spearman_learns_from_eq4_scores_or_from_the_distances():
    behaviors = synthetic_behaviors(120, seed=1)
    for target in ("eq4", "d-edge"):
        rho = held_out_spearman(behaviors, "mlp", 40, repeats=2, iterations=400, target=target)
        assert rho > 0.8, target  # the sensors tell dEdge: either target teaches it
    # sensors shuffled across the robots tell nothing about each one's dEdge
    order = np.random.default_rng(2).permutation(len(behaviors))
    blind = dataclasses.replace(behaviors, sensors_half=behaviors.sensors_half[order])
    assert abs(held_out_spearman(blind, "mlp", 40, repeats=2, iterations=400)) < 0.4
    with pytest.raises(ValueError, match="target"):
        held_out_spearman(behaviors, "mlp", 40, target="ranks")  # type: ignore[arg-type]


def test_held_out_spearman_learns_from_a_few_comparisons_a_policy():
    """comparisons = k: eq. 4 on the incomplete matrix still teaches the model; with k
    at least every earlier policy the tournament is full, and the answer eq. 4's."""
    behaviors = synthetic_behaviors(120, seed=1)
    full = held_out_spearman(behaviors, "mlp", 40, repeats=2, iterations=400)
    few = held_out_spearman(behaviors, "mlp", 40, repeats=2, iterations=400, comparisons=3)
    assert few > 0.6 and few != full
    every = held_out_spearman(behaviors, "mlp", 40, repeats=2, iterations=400, comparisons=40)
    assert every == full


def test_a_world_with_a_clock_has_no_shipped_controllers_to_measure():
    from prefevo.run.calibrate import controller_fitness

    clocked = world_from_dict({"name": "c", "base": "v2", "robot": {"clock_hz": 1.0}})
    assert controller_fitness(clocked) == {}
