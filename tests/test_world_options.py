"""Every command that runs a robot in a world takes the same world options (``--world
NAME``, ``--world-file FILE.toml``): trial, serve, simulate and model, as calibrate and
robustness do. The configs are built without running trials, but for one tiny trial
that checks that a stored trial carries a candidate world's parameters."""

from __future__ import annotations

import json

import pytest

from prefevo.cli import main
from prefevo.cli.main import build_parser
from prefevo.errors import UsageError
from prefevo.task import load_task
from prefevo.world import world_named

V2 = world_named("v2")


def parse(*argv: str):
    return build_parser().parse_args(list(argv))


@pytest.fixture
def candidate(tmp_path):
    """A candidate world on v2 with another light falloff (and a short walk)."""
    path = tmp_path / "cand.toml"
    path.write_text('name = "cand"\nbase = "v2"\n\n[task]\nlight_falloff = 5.0\nsteps = 40\n')
    return path


def exits(capsys, *argv: str) -> tuple[int, list[str]]:
    """The exit code of ``prefevo argv`` (argparse's SystemExit included) and stderr's lines."""
    try:
        code = main(list(argv))
    except SystemExit as stop:
        code = int(stop.code or 0)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err.strip().splitlines()


# --- trial ------------------------------------------------------------------------------


def trial_config(*options: str):
    from prefevo.cli.run import _trial_config_from_args

    return _trial_config_from_args(parse("trial", "--variant", "fs", "--seed", "1", *options))


def test_trial_in_a_named_world_takes_its_robot_and_task():
    config = trial_config("--world", "v2")
    assert config.world == "v2" and config.task == V2.task and config.robot == V2.robot


def test_trial_in_a_candidate_world_carries_its_parameters(candidate):
    config = trial_config("--world-file", str(candidate))
    assert config.world == "v2" and config.robot == V2.robot
    assert config.task.light_falloff == 5.0 and config.task.steps == 40
    assert config.task.target == V2.task.target  # the rest is the base's
    assert config.task != V2.task


def test_trial_task_file_still_takes_the_task_s_place(tmp_path, candidate):
    task = tmp_path / "short.toml"
    task.write_text("steps = 60\n")
    for world in (["--world", "v2"], ["--world-file", str(candidate)]):
        config = trial_config(*world, "--task", str(task))
        assert config.world == "v2" and config.robot == V2.robot
        assert config.task == load_task(task)


def test_trial_without_world_options_is_configured_as_before():
    from prefevo.config import trial_config as validate

    before = validate({"variant": "fs", "seed": 1, "generations": 300, "world": "v1"})
    assert trial_config().model_dump_json() == before.model_dump_json()
    assert trial_config().world == "v1"


def test_a_stored_trial_in_a_candidate_world_keeps_its_parameters(tmp_path, candidate, capsys):
    from prefevo.store import Store

    db = tmp_path / "r.db"
    code = main(
        [
            "trial",
            "--variant",
            "fs",
            "--seed",
            "1",
            "--generations",
            "1",
            "--population",
            "4",
            "--world-file",
            str(candidate),
            "--out",
            str(db),
            "--json",
        ]
    )
    assert code == 0 and json.loads(capsys.readouterr().out)["generations"] == 1
    with Store(db) as store:
        (row,) = store.trials("single")
        stored = json.loads(row.config_json)
    assert stored["world"] == "v2" and stored["task"]["light_falloff"] == 5.0
    assert stored["robot"]["photo_directional"] is True


# --- serve ------------------------------------------------------------------------------


def serve_config(db, *options: str):
    from prefevo.cli.serve import _flags, _requested, session_config

    args = parse("serve", "--db", str(db), *options)
    return session_config(db, _requested(args), args.session, _flags(args))


def test_serve_takes_the_world_options_as_trial_does(tmp_path, candidate):
    named = serve_config(tmp_path / "a.db", "--world", "v2")
    assert named.world == "v2" and named.task == V2.task and named.robot == V2.robot
    assert named.variant == "fs-ppl"
    from prefevo.config import trial_config as validate

    # the world's robot and task, compared with a stored session's, change nothing stored
    plainly = validate({"variant": "fs-ppl", "world": "v2"})
    assert named.model_dump_json() == plainly.model_dump_json()
    chosen = serve_config(tmp_path / "b.db", "--world-file", str(candidate))
    assert chosen.world == "v2" and chosen.robot == V2.robot
    assert chosen.task.light_falloff == 5.0 and chosen.task.steps == 40
    task = tmp_path / "short.toml"
    task.write_text("steps = 60\n")
    both = serve_config(tmp_path / "c.db", "--world-file", str(candidate), "--task", str(task))
    assert both.world == "v2" and both.task == load_task(task)
    plain = serve_config(tmp_path / "d.db")
    assert plain.world == "v1" and plain.task == world_named("v1").task


def test_serve_resumes_a_session_in_its_world_and_refuses_another(tmp_path, candidate):
    from prefevo.web.session import Session

    db = tmp_path / "s.db"
    config = serve_config(db, "--world-file", str(candidate), "--population", "4")
    Session(config, db).close()
    assert serve_config(db) == config  # the stored session, world and all
    assert serve_config(db, "--world-file", str(candidate)) == config
    with pytest.raises(UsageError, match="world 'v2'; leave --world out"):
        serve_config(db, "--world", "v1")
    with pytest.raises(UsageError, match="another task than --world gives"):
        serve_config(db, "--world", "v2")  # v2's own task, not the candidate's
    other = tmp_path / "other.toml"
    other.write_text('name = "other"\nbase = "v2"\n\n[robot]\nphoto_directional = false\n')
    with pytest.raises(UsageError, match="another robot than --world-file gives"):
        serve_config(db, "--world-file", str(other))


def test_a_session_replays_its_world_s_robot():
    """The page shows the walk the search evaluated: in v2, with its directional
    photosensors, not v1's robot."""
    from prefevo.config import trial_config as validate
    from prefevo.robot.reference import reference_genome
    from prefevo.web.replay import ReplayCache, simulate

    config = validate({"variant": "ppl", "seed": 1, "world": "v2", "task": {"steps": 40}})
    genome = reference_genome()
    shown = ReplayCache(config.task, config.robot).ensure([1], [genome])[0]
    assert shown == simulate(genome[None, :], config.task, config.robot)[0]
    assert shown["poses"] != ReplayCache(config.task).ensure([1], [genome])[0]["poses"]


def test_a_session_keeps_its_robot_for_the_page(tmp_path, candidate):
    from prefevo.web.session import Session

    db = tmp_path / "s.db"
    session = Session(serve_config(db, "--world-file", str(candidate), "--population", "4"), db)
    try:
        assert session.replays.robot == V2.robot and session.replays.task.light_falloff == 5.0
        assert session.scene["target"] == list(V2.task.target)
    finally:
        session.close()


def test_serve_convert_takes_no_world_options(tmp_path, capsys, candidate):
    code, lines = exits(
        capsys, "serve", "--convert", str(tmp_path / "old.db"), "--world-file", str(candidate)
    )
    assert code == 2 and len(lines) == 1 and "leave out --world-file" in lines[0]


# --- simulate and model -----------------------------------------------------------------


def test_simulate_in_a_candidate_world(candidate, capsys):
    from prefevo.robot.evaluate import evaluate
    from prefevo.robot.reference import reference_genome
    from prefevo.world import load_world

    code = main(["simulate", "--reference", "--world-file", str(candidate), "--json"])
    world = load_world(candidate)
    expected = evaluate(reference_genome()[None, :], world.task, world.robot)
    result = json.loads(capsys.readouterr().out)
    assert code == 0 and result["steps"] == 40
    assert result["d_end"] == float(expected.d_end[0])


def test_model_of_a_candidate_world(tmp_path, candidate, capsys):
    from prefevo.cli.model import viewer_mjcf
    from prefevo.world import load_world

    xml = tmp_path / "w.xml"
    assert main(["model", "--world-file", str(candidate), "--xml", str(xml)]) == 0
    assert "world cand (on v2)" in capsys.readouterr().out
    world = load_world(candidate)
    assert xml.read_text() == viewer_mjcf(world.task, world.robot)
    code, lines = exits(
        capsys, "model", "--world-file", str(candidate), "--results", "r.db", "--xml", str(xml)
    )
    assert code == 2 and len(lines) == 1 and "leave out --world" in lines[0]


# --- bad input --------------------------------------------------------------------------

COMMANDS = {
    "trial": ["trial", "--variant", "fs", "--seed", "1", "--generations", "1"],
    "serve": ["serve", "--port", "0"],
    "simulate": ["simulate", "--reference"],
    "model": ["model", "--xml", "w.xml"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_missing_world_file_is_one_line(command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, lines = exits(capsys, *COMMANDS[command], "--world-file", "missing.toml")
    assert code == 2 and len(lines) == 1
    assert lines[0].startswith(f"prefevo {command}: error:") and "does not exist" in lines[0]
    assert not (tmp_path / "prefevo-session.db").exists() and not (tmp_path / "w.xml").exists()


@pytest.mark.parametrize("command", list(COMMANDS))
def test_an_invalid_world_file_is_one_line_per_problem(command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nbase = "v2"\n\n[task]\nlight_falloff = -1.0\nnonsense = 1\n')
    code, lines = exits(capsys, *COMMANDS[command], "--world-file", str(bad))
    assert code == 2 and len(lines) == 2
    assert all(line.startswith(f"prefevo {command}: error:") for line in lines)
    assert any("light_falloff" in line for line in lines)
    assert any("nonsense" in line for line in lines)


@pytest.mark.parametrize("command", list(COMMANDS))
def test_world_and_world_file_together_are_refused(command, candidate, capsys):
    code, lines = exits(capsys, *COMMANDS[command], "--world", "v2", "--world-file", str(candidate))
    assert code == 2 and len(lines) == 1 and "not allowed with argument" in lines[0]
