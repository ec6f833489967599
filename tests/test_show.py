"""Pictures of behaviour: the top-down figure (Fig. 1) and the video."""

import subprocess

import mujoco
import numpy as np
import pytest

from prefevo.analysis.explain import show, video
from prefevo.analysis.explain.population import population_at, simulate_population
from prefevo.analysis.explain.stored import read_trial
from prefevo.analysis.explain.video_render import NO_GL
from prefevo.cli import main
from prefevo.config import stored_trial_config, trial_config
from prefevo.errors import UsageError
from prefevo.robot.evaluate import evaluate
from prefevo.robot.model import build_mjcf, build_model, leg_axis
from prefevo.robot.parameters import DEFAULT_ROBOT, LEG_CORNERS, PHOTO_BODIES
from prefevo.run.driver import register_single_trial
from prefevo.store import Store, StoreError
from stored_trials import make_stored_trial

Image = pytest.importorskip("PIL.Image")
pytest.importorskip("matplotlib")


def _make_trial(store, variant):
    return make_stored_trial(store, variant, generations=4, population=6, steps=60)


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    path = tmp_path_factory.mktemp("show") / "r.db"
    with Store(path) as store:
        ids = {v: _make_trial(store, v) for v in ("fs", "ppl", "fs-ppl")}
        config = trial_config(dict(variant="fs", seed=1, generations=4, task={"steps": 60}))
        running = register_single_trial(store, config)
        store.mark_running(running)
    return path, ids, running


@pytest.fixture(scope="module")
def own_robot(tmp_path_factory):
    """A trial on a robot of its own (longer legs than world v1's): one snapshot stored."""
    path = tmp_path_factory.mktemp("robot") / "r.db"
    raw = dict(variant="fs", seed=2, generations=4, task={"steps": 60}, robot={"leg_length": 0.6})
    config = trial_config(raw)
    genomes = np.random.default_rng(5).uniform(-1, 1, (4, 40))
    with Store(path) as store:
        trial_id = register_single_trial(store, config)
        store.mark_running(trial_id)
        snapshot = (2, genomes, np.arange(4), np.zeros(4, dtype=np.int64))
        store.save_chunk(trial_id, [], [], None, [snapshot])
    return path, trial_id, config, genomes


def assert_png(path, size):
    assert path.exists() and path.stat().st_size > 0
    with Image.open(path) as image:
        assert image.format == "PNG"
        assert image.size == size
        pixels = np.asarray(image.convert("L"))
    assert pixels.std() > 5  # a drawing, not a blank page


@pytest.mark.parametrize("variant", ["fs", "ppl", "fs-ppl"])
def test_paths_figure_for_every_variant(stored, tmp_path, variant):
    path, ids, _ = stored
    with Store(path, readonly=True) as store:
        out = show.save_paths_figure(store, ids[variant], tmp_path / "sub" / f"{variant}.png")
    assert out == tmp_path / "sub" / f"{variant}.png"
    assert_png(out, show.PATHS_FIGURE_PIXELS)


def test_paths_figure_of_a_snapshot_and_its_errors(stored, tmp_path):
    path, ids, running = stored
    with Store(path, readonly=True) as store:
        out = show.save_paths_figure(store, ids["fs-ppl"], tmp_path / "g2.png", generation=2)
        assert_png(out, show.PATHS_FIGURE_PIXELS)
        with pytest.raises(StoreError, match=r"stored generations: 2, 4"):
            show.save_paths_figure(store, ids["fs"], tmp_path / "x.png", generation=3)
        with pytest.raises(StoreError, match="not finished"):
            show.save_paths_figure(store, running, tmp_path / "x.png")
        with pytest.raises(StoreError, match="no trial 999"):
            show.save_paths_figure(store, 999, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_final_population_reproduces_the_stored_distances(stored):
    path, ids, _ = stored
    with Store(path, readonly=True) as store:
        population = population_at(store, ids["fs-ppl"])
        stored_d_end = store.result(ids["fs-ppl"])["final_d_end"]
    behaviors = simulate_population(population)
    np.testing.assert_array_equal(behaviors.d_end, stored_d_end)
    # T/2 and T are recorded frames, so the marks sit on the drawn paths
    half = population.config.task.half_step // behaviors.pose_every
    np.testing.assert_array_equal(behaviors.poses[:, half, 0, :2], behaviors.position_half)
    np.testing.assert_array_equal(behaviors.poses[:, -1, 0, :2], behaviors.position_end)


def test_a_trial_is_re_simulated_on_its_own_robot(own_robot):
    path, trial_id, config, genomes = own_robot
    assert config.robot != DEFAULT_ROBOT
    with Store(path, readonly=True) as store:
        population = population_at(store, trial_id, generation=2)
    behaviors = simulate_population(population)
    np.testing.assert_array_equal(
        behaviors.d_end, evaluate(genomes, config.task, config.robot).d_end
    )
    assert not np.array_equal(behaviors.d_end, evaluate(genomes, config.task).d_end)


def test_video_films_the_trials_own_robot(own_robot, tmp_path, monkeypatch):
    pytest.importorskip("imageio_ffmpeg")
    path, trial_id, config, _ = own_robot
    scenes = []

    def render(command, **kwargs):  # the render process, reading only its job
        scenes.append(str(np.load(command[-2])["xml"]))
        return subprocess.CompletedProcess(command, 0, "", "")

    monkeypatch.setattr(video.subprocess, "run", render)
    with Store(path, readonly=True) as store:
        video.save_video(store, trial_id, tmp_path / "v.mp4", generation=2, backend="egl")
    assert scenes == [build_mjcf(config.task, config.robot)]


def test_read_trial_types_what_the_store_keeps(stored):
    path, ids, running = stored
    with Store(path, readonly=True) as store:
        trial = read_trial(store, ids["ppl"])
        unfinished = read_trial(store, running)
        raw = store.result(ids["ppl"])
        stored_snapshots = [s["generation"] for s in store.snapshots(ids["ppl"])]
        assert [s.generation for s in trial.snapshots] == stored_snapshots
        with pytest.raises(StoreError, match="no trial 999"):
            read_trial(store, 999)
    assert trial.id == ids["ppl"] and trial.config == stored_trial_config(trial.row.config_json)
    assert [r.generation for r in trial.generations] == [0, 1, 2, 3]
    assert all(isinstance(r.user_active, bool) for r in trial.generations)
    assert trial.result is not None
    np.testing.assert_array_equal(trial.result.genomes, raw["final_genomes"])
    np.testing.assert_array_equal(trial.result.d_end, raw["final_d_end"])
    assert raw["user_model"] is not None and trial.result.user_model_pickle == raw["user_model"]
    assert unfinished.result is None and unfinished.generations == ()
    with pytest.raises(StoreError, match="not finished"):
        unfinished.require_result()


def test_qpos_from_poses_reproduces_the_bodies(short_task, rng):
    genomes = rng.uniform(-1, 1, (2, 40))
    behaviors = evaluate(genomes, short_task, pose_every=5, threads=1)
    axes = np.array([leg_axis(corner) for corner in LEG_CORNERS])
    model = build_model(short_task)
    data = mujoco.MjData(model)
    ids = [model.body(name).id for name in PHOTO_BODIES]
    for robot in range(2):
        qpos = video.qpos_from_poses(behaviors.poses[robot], axes)
        for frame in range(0, qpos.shape[0], 7):
            data.qpos[:] = qpos[frame]
            mujoco.mj_forward(model, data)
            recorded = behaviors.poses[robot, frame]
            np.testing.assert_allclose(data.xpos[ids], recorded[:, :3], atol=1e-9)
            dots = np.abs(np.sum(data.xquat[ids] * recorded[:, 3:], axis=1))
            np.testing.assert_allclose(dots, 1.0, atol=1e-9)  # same rotation (q ~ -q)


@pytest.fixture(scope="module")
def gl_backend():
    backend = video.available_gl_backend()
    if backend is None:
        pytest.skip(
            "no OpenGL backend for MuJoCo's offscreen renderer here "
            "(install libegl1 for EGL or libosmesa6 for OSMesa)"
        )
    return backend


def test_video_of_the_best_policy(stored, tmp_path, gl_backend):
    iio = pytest.importorskip("imageio.v3")
    pytest.importorskip("imageio_ffmpeg")
    path, ids, _ = stored
    with Store(path, readonly=True) as store:
        out = video.save_video(
            store, ids["fs-ppl"], tmp_path / "best.mp4", width=96, height=64, backend=gl_backend
        )
    assert out.stat().st_size > 0
    frames = iio.imread(out)
    assert frames.shape == (60 // 2 + 1, 64, 96, 3)  # one frame every second control step
    assert frames.std() > 1


def test_video_without_gl_says_which_package_to_install(stored, tmp_path, monkeypatch):
    pytest.importorskip("imageio_ffmpeg")
    path, ids, _ = stored

    def no_gl(command, **kwargs):
        assert kwargs["env"]["MUJOCO_GL"] in video.GL_BACKENDS
        return subprocess.CompletedProcess(command, NO_GL, "", "ImportError: no libEGL\n")

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(video.subprocess, "run", no_gl)
    with Store(path, readonly=True) as store, pytest.raises(UsageError) as error:
        video.save_video(store, ids["fs"], tmp_path / "v.mp4")
    message = str(error.value)
    assert "libegl1" in message and "libosmesa6" in message and "no libEGL" in message


def test_show_command(stored, tmp_path, capsys):
    path, ids, _ = stored
    assert main(["show", str(path), "--trial", str(ids["ppl"]), "--out", str(tmp_path)]) == 0
    written = tmp_path / f"trial-{ids['ppl']}-paths.png"
    assert str(written) in capsys.readouterr().out
    assert_png(written, show.PATHS_FIGURE_PIXELS)
    assert main(["show", str(path), "--trial", "999", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no trial 999" in err[0]
