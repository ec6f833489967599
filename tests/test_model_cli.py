"""``prefevo model --xml``: the MJCF for MuJoCo's viewer simulates like prefevo."""

import mujoco
import numpy as np
import pytest

from prefevo.analysis.explain.show import population_at
from prefevo.cli import main
from prefevo.cli.model import keyframe_interval
from prefevo.config import trial_config
from prefevo.robot.evaluate import _recorded_controls, evaluate
from prefevo.robot.model import build_model
from prefevo.robot.parameters import LEG_NAMES
from prefevo.robot.reference import reference_genome
from prefevo.run.driver import register_single_trial
from prefevo.store import Store
from prefevo.task import load_task, paper_task
from prefevo.world import load_world, world_named
from stored_trials import make_stored_trial


def torso_path_of_file(path, controls):
    """Step the file's model with plain mj_step, as MuJoCo's viewer does, under the
    motor targets ``controls`` ``(T, 4)``; the torso's position after each step."""
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    torso = model.body("torso").id
    mujoco.mj_forward(model, data)
    path_ = [data.xpos[torso].copy()]
    for ctrl in controls:
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data)
        path_.append(data.xpos[torso].copy())  # computed at the step's start, as prefevo's
    return np.array(path_)


def test_model_file_simulates_like_prefevo(tmp_path, capsys):
    out = tmp_path / "world.xml"
    assert main(["model", "--world", "v1", "--xml", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"python -m mujoco.viewer --mjcf {out}" in printed and "world v1" in printed
    world = world_named("v1")
    behaviors, controls = _recorded_controls(reference_genome(), world.task, world.robot)
    poses = evaluate(reference_genome(), world.task, world.robot, pose_every=1).poses
    path = torso_path_of_file(out, controls[0])
    # the reference controller's walk, bit for bit, on the file's model and plain MjData
    assert np.array_equal(path, poses[0, :, 0, :3])
    assert np.array_equal(path[-1, :2], behaviors.position_end[0])
    from_file = mujoco.MjModel.from_xml_path(str(out))
    simulated = build_model(world.task, world.robot)
    assert from_file.nkey == 0 and from_file.opt.timestep == simulated.opt.timestep
    assert np.array_equal(from_file.body_mass, simulated.body_mass)


def test_a_world_with_rays_is_written_with_mujocos_rangefinders(tmp_path, capsys):
    world_file = tmp_path / "rays.toml"
    world_file.write_text(
        'name = "rays"\nbase = "v2"\n\n[robot]\n'
        "rangefinder_angles_deg = [25.0, -25.0, 90.0]\nrangefinder_range = 4.0\n"
    )
    out = tmp_path / "rays.xml"
    assert main(["model", "--world-file", str(world_file), "--xml", str(out)]) == 0
    assert "MuJoCo's rangefinder on each of its 3 rays" in capsys.readouterr().out
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nsensor == 4 + 3
    names = [model.sensor(i).name for i in range(model.nsensor)]
    assert names == [f"{leg}_touch" for leg in LEG_NAMES] + ["ray_0", "ray_1", "ray_2"]
    assert (model.sensor_type[4:] == mujoco.mjtSensor.mjSENS_RANGEFINDER).all()
    assert (model.sensor_cutoff[4:] == 4.0).all()
    # the walk on the file's model is the simulated one, bit for bit
    world = load_world(world_file)
    genome = np.concatenate([reference_genome().reshape(4, 10), np.zeros((4, 3))], axis=1)
    _, controls = _recorded_controls(genome.ravel(), world.task, world.robot)
    poses = evaluate(genome.ravel(), world.task, world.robot, pose_every=1).poses
    assert np.array_equal(torso_path_of_file(out, controls[0]), poses[0, :, 0, :3])
    plain = tmp_path / "plain.xml"  # a world without rays: no rangefinder
    assert main(["model", "--world", "v2", "--xml", str(plain)]) == 0
    assert mujoco.MjModel.from_xml_path(str(plain)).nsensor == 4


def test_model_of_another_task(tmp_path):
    task_file = tmp_path / "task.toml"
    task_file.write_text("target = [2.0, 7.0]\nsteps = 100\n")
    out = tmp_path / "task.xml"
    assert main(["model", "--task", str(task_file), "--xml", str(out)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.geom("light").pos[:2].tolist() == [2.0, 7.0]
    task = load_task(task_file)
    _, controls = _recorded_controls(reference_genome(), task)
    poses = evaluate(reference_genome(), task, pose_every=1).poses
    assert np.array_equal(torso_path_of_file(out, controls[0]), poses[0, :, 0, :3])
    default = mujoco.MjModel.from_xml_path(str(_write_default(tmp_path)))
    assert default.geom("light").pos[:2].tolist() == list(paper_task().target)


def _write_default(tmp_path):
    out = tmp_path / "default.xml"
    assert main(["model", "--xml", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "r.db"
    with Store(path) as store:
        done = make_stored_trial(store, "fs-ppl", generations=4, population=6, steps=60)
        running = register_single_trial(
            store, trial_config(dict(variant="fs", seed=1, generations=4, task={"steps": 60}))
        )
        store.mark_running(running)
    return path, done, running


@pytest.mark.parametrize("generation", [None, 2])
def test_stored_trial_best_robot_as_keyframes(stored, tmp_path, capsys, generation):
    db, trial_id, _ = stored
    out = tmp_path / "trial.xml"
    argv = ["model", "--results", str(db), "--trial", str(trial_id), "--xml", str(out)]
    assert main(argv + ([] if generation is None else ["--generation", str(generation)])) == 0
    assert "keyframes" in capsys.readouterr().out
    with Store(db, readonly=True) as store:
        population = population_at(store, trial_id, generation)
    task, robot = population.config.task, population.config.robot
    behaviors = evaluate(population.genomes, task, robot, pose_every=1)
    best = int(np.argmin(behaviors.d_end))
    model = mujoco.MjModel.from_xml_path(str(out))
    every = keyframe_interval(task.steps)
    assert model.nkey == task.steps // every + 1
    data = mujoco.MjData(model)
    torso = model.body("torso").id
    for key in range(model.nkey):
        step = key * every
        assert model.key(key).name == f"step {step}"
        mujoco.mj_resetDataKeyframe(model, data, key)
        mujoco.mj_forward(model, data)
        # the state after `step` steps is what prefevo's readings after step + 1 see
        recorded = behaviors.poses[best, min(step + 1, task.steps), 0, :3]
        if step < task.steps:
            assert np.array_equal(data.xpos[torso], recorded), step
    assert data.time == pytest.approx(task.steps * robot.timestep * robot.substeps)
    # the best robot's end, read from the last key, is its dEnd
    end = np.hypot(*(data.qpos[:2] - np.array(task.target)))
    assert end == pytest.approx(behaviors.d_end[best], abs=0.05)


def test_bad_inputs_are_one_line_and_write_nothing(stored, tmp_path, capsys):
    db, trial_id, running = stored
    out = tmp_path / "out.xml"
    bad_task = tmp_path / "bad.toml"
    bad_task.write_text("steps = 3\ntarget = [0.0]\n")
    cases = [
        (["--world", "v0"], "invalid choice: 'v0'"),
        (["--task", str(tmp_path / "missing.toml")], "does not exist"),
        (["--task", str(bad_task)], "steps"),
        (["--trial", "1"], "need --results"),
        (["--results", str(db)], "needs --trial"),
        (["--results", str(db), "--trial", str(trial_id), "--world", "v1"], "leave out"),
        (["--results", str(tmp_path / "none.db"), "--trial", "1"], "does not exist"),
        (["--results", str(db), "--trial", "999"], "no trial 999"),
        (["--results", str(db), "--trial", str(running)], "not finished"),
        (["--results", str(db), "--trial", str(trial_id), "--generation", "3"], "generations"),
    ]
    for extra, message in cases:
        assert exit_code(["model", *extra, "--xml", str(out)]) == 2, extra
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (extra, err)
        assert err.count("\n") == (2 if extra == ["--task", str(bad_task)] else 1), err
        assert not out.exists()
    (tmp_path / "file").write_text("")
    for where, message in ((tmp_path / "file" / "x.xml", "is a file"), (tmp_path, "folder")):
        assert exit_code(["model", "--xml", str(where)]) == 2
        assert message in capsys.readouterr().err
    nested = tmp_path / "new" / "folder" / "world.xml"  # missing folders are made
    assert exit_code(["model", "--xml", str(nested)]) == 0 and nested.is_file()


def exit_code(argv):
    """The command's exit code, whether it returns it or argparse exits with it."""
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code
