"""The robustness instrument: perturbed starts in evaluate, the measures, the CLI."""

import json

import numpy as np
import pytest

from prefevo.cli import main
from prefevo.robot.controller import N_WEIGHTS, motor_outputs, random_genomes
from prefevo.robot.episodes import Episodes
from prefevo.robot.evaluate import evaluate
from prefevo.robot.reference import reference_genome
from prefevo.run.robustness import (
    REACHED_WITHIN,
    ROBUST_STARTS,
    closest_approach,
    measure,
    reached_robustly,
    robust_shares,
    start_angles,
    summary,
    weight_factors,
)
from prefevo.vocabulary import DEFAULT_WORLD
from prefevo.world import world_named

V1 = world_named("v1")


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_a_perturbed_start_in_evaluate_is_the_episodes_start_bit_for_bit(short_task):
    genomes = random_genomes(np.random.default_rng(3), 3)
    hips = start_angles(3, 2.0)
    behaviors = evaluate(genomes, short_task, threads=1, hip_angles=hips)
    episodes = Episodes(short_task, n=3)
    inputs = episodes.reset(hips)
    weights = genomes.reshape(3, 4, -1)
    while not episodes.done:
        inputs = episodes.inputs
        episodes.step(motor_outputs(weights, inputs))
    assert episodes.d_end().tobytes() == behaviors.d_end.tobytes()
    assert episodes.fitness().tobytes() == behaviors.fitness.tobytes()
    # split over threads, the same bits; a zero turn is the rest pose's start
    assert evaluate(genomes, short_task, threads=2, hip_angles=hips).d_end.tobytes() == (
        behaviors.d_end.tobytes()
    )
    plain = evaluate(genomes, short_task, threads=1)
    rest = evaluate(genomes, short_task, threads=1, hip_angles=np.zeros((3, 4)))
    assert rest.d_end.tobytes() == plain.d_end.tobytes()
    assert not np.array_equal(behaviors.d_end, plain.d_end)


def test_bad_hip_angles_are_refused(short_task):
    with pytest.raises(ValueError, match="hip_angles must be finite"):
        evaluate(np.zeros((2, N_WEIGHTS)), short_task, hip_angles=np.zeros((3, 4)))


def test_the_draws_are_fixed_bounded_and_common():
    a, b = start_angles(20, 0.5), start_angles(20, 0.5)
    assert np.array_equal(a, b) and np.abs(a).max() <= np.radians(0.5)
    assert not np.array_equal(start_angles(20, 2.0) / 4, a)
    factors = weight_factors(8, 1e-6, N_WEIGHTS)
    assert np.array_equal(factors, weight_factors(8, 1e-6, N_WEIGHTS))
    assert 0 < np.abs(factors - 1).max() < 1e-5


def test_a_controller_that_stands_still_is_perfectly_robust(short_task):
    (still,) = measure(np.zeros((1, N_WEIGHTS)), ["still"], short_task, V1.robot, draws=2, starts=3)
    # zero weights times anything are zero weights: the same run, bit for bit
    assert all(spread == 0.0 for spread in still.weight_spread.values())
    assert still.divergence_step is None
    # a turned hip settles back under its servo: the end moves by millimetres at most,
    # and less for a smaller turn (the map from start to end is continuous)
    spreads = [still.start_spread[k] for k in ("0.1", "0.5", "2")]
    assert spreads == sorted(spreads) and spreads[-1] < 5e-3
    assert still.displacement < 0.05 and not still.robust
    assert still.contact_switches_per_s < 0.5  # the feet settle once, then stay down
    # it stays at the start, 2.9 m from the barrier's near side (y = 3 - 0.1)
    assert still.barrier_clearance == pytest.approx(2.9, abs=0.02)
    (open_field,) = measure(
        np.zeros((1, N_WEIGHTS)),
        ["still"],
        short_task.model_copy(update={"obstacles": ()}),
        V1.robot,
        draws=1,
        starts=2,
    )
    assert (
        open_field.barrier_clearance is None and summary([open_field])["barrier_clearance"] is None
    )


def test_measuring_in_chunks_changes_nothing(short_task, monkeypatch):
    import prefevo.run.robustness as robustness

    genomes = random_genomes(np.random.default_rng(8), 3)
    labels = ["a", "b", "c"]
    whole = measure(genomes, labels, short_task, V1.robot, draws=1, starts=2)
    monkeypatch.setattr(robustness, "MEASURE_CHUNK", 2)
    chunked = measure(genomes, labels, short_task, V1.robot, draws=1, starts=2)
    assert [r.as_dict() for r in chunked] == [r.as_dict() for r in whole]
    assert [r.label for r in chunked] == labels


def test_the_closest_approach_is_to_the_boxes_side_and_corner(short_task):
    (barrier,) = short_task.obstacles  # centre (0, 3), half sizes (4.5, 0.1)
    poses = np.zeros((3, 2, 5, 7))
    poses[0, :, 0, :2] = [(0.0, 0.0), (0.0, 2.5)]  # below the barrier: 0.4 from its side
    poses[1, :, 0, :2] = [(7.5, 7.2), (7.5, 7.1)]  # beyond its corner (4.5, 3.1): a 3-4-5
    poses[2, :, 0, :2] = [(1.0, 3.0), (9.0, 9.0)]  # inside it
    assert closest_approach(poses, [barrier]) == pytest.approx([0.4, 5.0, 0.0])


def test_the_v1_reference_is_chaotic(task):
    """The world question's finding, as the instrument reports it: a 1e-9 change of
    the v1 reference's weights moves its end by metres, and so does a start 0.5 deg
    off; the two runs part by 1 cm within the walk."""
    (reference,) = measure(reference_genome()[None], ["reference"], task, V1.robot, draws=3)
    assert reference.weight_spread["1e-09"] > 1.0
    assert reference.start_spread["0.5"] > 1.0
    assert reference.divergence_step is not None and reference.divergence_step < task.steps
    assert not reference.robust
    assert summary([reference])["diverged"] == 1
    # its feet switch contact about ten times a second (10.65 under MuJoCo 4.0.1): a
    # relay's buzz at the control rate, not a gait's rhythm
    assert 5 < reference.contact_switches_per_s < 25


def test_robust_shares_count_starts_near_the_light(short_task):
    genomes = random_genomes(np.random.default_rng(5), 2)
    shares = robust_shares(genomes, short_task, V1.robot, starts=4)
    repeated = np.repeat(genomes, 4, axis=0)
    behaviors = evaluate(repeated, short_task, hip_angles=np.tile(start_angles(4, 0.5), (2, 1)))
    expected = (behaviors.d_end.reshape(2, 4) < REACHED_WITHIN).mean(axis=1)
    assert np.array_equal(shares, expected)
    assert reached_robustly(0.8) and not reached_robustly(0.75)
    assert ROBUST_STARTS == 20


def test_robustness_command_json_and_table(capsys):
    code, out, _ = run(capsys, "robustness", "--random", "1", "--draws", "1", "--starts", "2",
                       "--json")  # fmt: skip
    assert code == 0
    found = json.loads(out)
    assert found["world"] == DEFAULT_WORLD and found["engine"]["mujoco"]
    (controller,) = found["controllers"]
    assert controller["label"] == "random 0" and "reached_robustly" in controller
    assert set(controller["light_share"]) == {"0.1", "0.5", "2"}
    code, out, _ = run(capsys, "robustness", "--random", "1", "--draws", "1", "--starts", "2")
    assert code == 0 and "parts at step" in out and "reach the light robustly" in out
    code, out, _ = run(capsys, "robustness", "--reference", "--draws", "1", "--starts", "1",
                       "--json")  # fmt: skip
    labels = [c["label"] for c in json.loads(out)["controllers"]]
    assert labels == ["reference", "barrier"]  # the shipped ones only, as asked


def test_robustness_reads_a_stores_final_best_robots(tmp_path, capsys):
    from prefevo.store import Store
    from stored_trials import make_stored_trial

    db = tmp_path / "r.db"
    with Store(db) as store:
        trial_id = make_stored_trial(store, "fs", generations=2)
    code, out, _ = run(capsys, "robustness", "--results", db, "--draws", "1", "--starts", "2",
                       "--json")  # fmt: skip
    assert code == 0
    (controller,) = json.loads(out)["controllers"]
    with Store(db, readonly=True) as store:
        stored = store.result(trial_id)["final_d_end"].min()
    assert controller["label"] == f"trial {trial_id} fs"
    assert controller["d_end"] == stored  # the trial's own world, the same bits


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--experiment", "x"], "need --results RESULTS.db"),
        (["--reached-below", "1"], "need --results RESULTS.db"),
        (["--results", "missing.db"], "does not exist"),
        (["--starts", "0"], "must be at least 1"),
        (["--world", "v9"], "invalid choice"),
    ],
)
def test_bad_robustness_input_is_one_line(capsys, tmp_path, monkeypatch, argv, says):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        code = main(["robustness", *argv])
        raise SystemExit(code)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and says in err and len(err.strip().splitlines()) == 1


def test_noise_in_evaluation_is_the_mean_of_the_tasks_starts(short_task):
    noisy = short_task.model_copy(update={"evaluation_starts": 3, "start_noise_deg": 0.5})
    noisy = type(short_task).model_validate(noisy.model_dump())  # validated as a file is
    angles = noisy.start_angles()
    assert angles.shape == (3, 4) and np.abs(angles).max() <= np.radians(0.5)
    assert np.array_equal(angles, noisy.start_angles())  # fixed by the task
    genomes = random_genomes(np.random.default_rng(8), 2)
    averaged = evaluate(genomes, noisy, threads=2)
    runs = evaluate(np.repeat(genomes, 3, axis=0), noisy, hip_angles=np.tile(angles, (2, 1)))
    assert averaged.d_end.tobytes() == runs.d_end.reshape(2, 3).mean(axis=1).tobytes()
    assert averaged.fitness.tobytes() == runs.fitness.reshape(2, 3).mean(axis=1).tobytes()
    assert averaged.sensors_half.shape == (2, 6)
    # a noiseless task keeps its stored form; a noisy one round-trips through TOML
    assert "start_noise_deg" not in short_task.model_dump()
    assert noisy.model_dump()["evaluation_starts"] == 3
    assert type(short_task).model_validate(noisy.model_dump()) == noisy


def test_several_starts_need_noise(tmp_path):
    from prefevo.errors import ConfigError
    from prefevo.task import load_task, task_to_toml

    file = tmp_path / "t.toml"
    file.write_text("evaluation_starts = 3\n")
    with pytest.raises(ConfigError, match="needs start_noise_deg > 0"):
        load_task(file)
    file.write_text("evaluation_starts = 3\nstart_noise_deg = 0.5\nstart_noise_seed = 4\n")
    task = load_task(file)
    again = tmp_path / "again.toml"
    again.write_text(task_to_toml(task))
    assert load_task(again) == task and task.noisy


def test_the_reference_under_another_python(capsys):
    """--other-python runs the reference in another environment; this one's own Python
    is the same engine, so the difference is zero."""
    import sys

    code, out, _ = run(capsys, "robustness", "--random", "0", "--reference", "--draws", "1",
                       "--starts", "1", "--json", "--other-python", sys.executable)  # fmt: skip
    assert code == 0
    other = json.loads(out)["other_engine"]
    assert other["difference"] == 0.0 and other["engine"]["mujoco"]
    code, _, err = run(capsys, "robustness", "--reference", "--other-python", "/nonexistent/py")
    assert code == 2 and "cannot run" in err and len(err.strip().splitlines()) == 1


def test_robustness_of_a_candidate_world_with_a_clock(tmp_path, capsys):
    """A world file with a clock: its random controllers have 48 weights, and a 1e-9
    change of them moves the end by far less than a millimetre (the clock entrains
    the gait); the shipped controllers, of the paper's network, are refused."""
    world = tmp_path / "w.toml"
    world.write_text(
        'name = "clocked"\nbase = "v2"\n[robot]\nclock_hz = 1.0\n[task]\nsteps = 300\n'
    )
    code, out, _ = run(capsys, "robustness", "--world-file", world, "--random", "2",
                       "--draws", "2", "--starts", "2", "--json")  # fmt: skip
    assert code == 0
    found = json.loads(out)
    assert found["world"] == "clocked"
    assert all(c["weight_spread"]["1e-09"] < 1e-4 for c in found["controllers"])
    code, _, err = run(capsys, "robustness", "--world-file", world, "--reference")
    assert code == 2 and "48" in err and len(err.strip().splitlines()) == 1


def test_robustness_of_saved_weights(tmp_path, capsys):
    """--weights measures the controllers a search saved: a zero controller stands
    still (perfectly robust to weight noise), and a file of the wrong shape, or not a
    .npy file, is one line and exit code 2."""
    still = tmp_path / "still.npy"
    np.save(still, np.zeros(40))
    pair = tmp_path / "pair.npy"
    np.save(pair, np.zeros((2, 40)))
    code, out, _ = run(capsys, "robustness", "--weights", still, "--weights", pair,
                       "--draws", "1", "--starts", "2", "--json")  # fmt: skip
    assert code == 0
    controllers = json.loads(out)["controllers"]
    assert [c["label"] for c in controllers] == ["still", "pair 0", "pair 1"]
    assert all(c["weight_spread"]["1e-09"] == 0.0 for c in controllers)
    wrong = tmp_path / "wrong.npy"
    np.save(wrong, np.zeros(48))
    text = tmp_path / "text.npy"
    text.write_text("not numpy")
    for path, says in [(wrong, "(48,)"), (text, "not a readable .npy"), (tmp_path / "no.npy",
                       "not a readable")]:  # fmt: skip
        code, _, err = run(capsys, "robustness", "--weights", path)
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1
