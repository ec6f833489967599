"""The engine record: every trial keeps the versions that decided its bits, a resume
or an extension under another engine is refused in one line unless asked for, and the
readers say which engine made the results."""

import json
import os
import sqlite3
import subprocess
import sys

import pytest

from engine_fixtures import (
    CHECKED_ENGINES,
    FIXTURE_ENGINE,
    engine_key,
    expected_digest,
    matching,
    no_fixture_sentence,
)
from prefevo.cli import main
from prefevo.config import trial_config
from prefevo.engine import (
    DECIDING,
    NOT_RECORDED,
    SHOWN_ONLY,
    SIMD_OFF,
    current_engine,
    emulating,
    engine_differences,
    engine_line,
    mismatch_message,
)
from prefevo.run.driver import run_experiment
from prefevo.run.experiment import experiment_from_dict
from prefevo.store import EngineMismatch, Store
from stored_trials import interrupted_trial, make_stored_trial, small_experiment

OLD_MUJOCO = "3.0.0"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def fake_recorded(db, trial_id, **versions):
    """Make the store say the trial was made under other versions (what a store from
    another machine, or from before an upgrade, says)."""
    with sqlite3.connect(db) as raw:
        (text,) = raw.execute("SELECT engine_json FROM trials WHERE id = ?", (trial_id,)).fetchone()
        engine = {**json.loads(text), **versions}
        raw.execute(
            "UPDATE trials SET engine_json = ? WHERE id = ?", (json.dumps(engine), trial_id)
        )


def test_the_engine_names_every_deciding_version():
    engine = current_engine()
    assert set(engine) == {*DECIDING, *SHOWN_ONLY}
    import mujoco
    import numpy

    assert engine["mujoco"] == mujoco.__version__ and engine["numpy"] == numpy.__version__
    assert engine["control_step"] in ("compiled", "numpy")
    line = engine_line(engine)
    assert line.startswith(f"MuJoCo {mujoco.__version__}, numpy {numpy.__version__}, numpy SIMD ")
    assert "not recorded" not in line
    assert engine_line({}) == NOT_RECORDED
    partial = engine_line({"mujoco": "4.0.1", "numpy": "2.4.6"})
    assert partial == (
        "MuJoCo 4.0.1, numpy 2.4.6 (numpy SIMD, numba, scikit-learn, Python, BLAS not recorded)"
    )


def test_differences_compare_only_what_both_recorded():
    now = current_engine()
    assert engine_differences(now, now) == []
    assert engine_differences({"mujoco": OLD_MUJOCO}, now) == [f"MuJoCo 3.0.0 -> {now['mujoco']}"]
    # the control step and the code's commit are shown, not compared (prefevo.engine)
    assert engine_differences({**now, "control_step": "x", "prefevo": "y"}, now) == []


def test_a_stored_trial_records_its_engine(tmp_path):
    with Store(tmp_path / "r.db") as store:
        trial_id = make_stored_trial(store, "fs", generations=2)
        assert store.engine_of(trial_id) == current_engine()
        assert store.engine_changes_of(trial_id) == []


def test_a_resume_under_another_mujoco_is_refused_in_one_line(tmp_path, capsys):
    db = tmp_path / "r.db"
    raw = dict(variant="fs", seed=4, generations=12, population=6)
    with Store(db) as store:
        trial_id = interrupted_trial(store, trial_config(raw))
    fake_recorded(db, trial_id, mujoco=OLD_MUJOCO)
    argv = ["trial", "--variant", "fs", "--seed", "4", "--generations", "12"]
    argv += ["--population", "6", "--json", "--out", db]
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert f"MuJoCo {OLD_MUJOCO} -> {current_engine()['mujoco']}" in err
    assert "--allow-engine-change" in err and "Traceback" not in err
    with Store(db, readonly=True) as store:
        assert store.trial(trial_id).generations_done == 10  # nothing ran
        assert store.engine_changes_of(trial_id) == []

    # asked for, it goes on, and the store says so
    code, out, _ = run(capsys, *argv, "--allow-engine-change")
    assert code == 0 and json.loads(out)["trial_id"] == trial_id
    with Store(db, readonly=True) as store:
        assert store.trial(trial_id).status == "done"
        assert store.engine_of(trial_id)["mujoco"] == OLD_MUJOCO  # what made its start
        (change,) = store.engine_changes_of(trial_id)
        assert change["engine"] == current_engine() and "MuJoCo" in change["changes"][0]
    code, out, _ = run(capsys, "report", db, "--json")
    engines = {e["engine"]: e["trials"] for e in json.loads(out)["engines"]}
    assert any(line.startswith("changed: MuJoCo 3.0.0 -> ") for line in engines)
    assert any(line.startswith(f"MuJoCo {OLD_MUJOCO}, ") for line in engines)
    # once changed by request, the trial goes on under its new engine without the flag
    with Store(db) as store:
        store.mark_running(trial_id)
        assert len(store.engine_changes_of(trial_id)) == 1


def test_extending_an_experiment_under_another_engine_is_refused(tmp_path):
    db = tmp_path / "r.db"
    raw = small_experiment("ext", seed=5, variants=["fs"], generations=2)
    with Store(db) as store:
        run_experiment(experiment_from_dict(raw), store, workers=1)
        (row,) = store.trials("ext")
    fake_recorded(db, row.id, numpy="1.0.0")
    more = experiment_from_dict({**raw, "trials": 2})
    with Store(db) as store, pytest.raises(EngineMismatch) as refused:
        run_experiment(more, store, workers=1)
    assert "numpy 1.0.0 -> " in str(refused.value) and "experiment 'ext'" in str(refused.value)
    with Store(db, readonly=True) as store:
        assert len(store.trials("ext")) == 1  # nothing was added
    with Store(db) as store:  # the same experiment, nothing left to run: left alone
        run_experiment(experiment_from_dict(raw), store, workers=1)
    with Store(db, allow_engine_change=True) as store:
        run_experiment(more, store, workers=1)
        rows = store.trials("ext")
        assert [r.status for r in rows] == ["done", "done"]
        assert store.engine_of(rows[1].id) == current_engine()


def test_a_refusal_for_a_lower_simd_level_names_the_setting_that_reaches_it():
    """A store made at a lower numpy SIMD level than this processor's is one setting
    away, and the refusal names it; a higher level, or another version as well, is not
    (the environment that made it is the way on)."""
    here = current_engine()
    lower = {**here, "simd": "X86_V3"}
    on_v4 = {**here, "simd": "X86_V4"}
    setting = 'NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR"'
    assert emulating(lower, on_v4) == setting
    assert setting in mismatch_message("trial 1", lower, on_v4)
    assert "environment that made it" not in mismatch_message("trial 1", lower, on_v4)
    assert emulating(on_v4, lower) == ""  # numpy switches levels off, never on
    assert "environment that made it" in mismatch_message("trial 1", on_v4, lower)
    other_mujoco = {**lower, "mujoco": OLD_MUJOCO}
    assert "environment that made it" in mismatch_message("trial 1", other_mujoco, on_v4)


def test_the_named_setting_holds_numpy_at_the_level_it_names():
    """The setting a refusal names, run: numpy reports the lower level (on this
    processor, one level below its own)."""
    level = current_engine()["simd"]
    below = [name for name in SIMD_OFF if name < level]
    if level not in SIMD_OFF or not below:
        pytest.skip(f"numpy SIMD {level}: no x86-64 level below it to switch down to")
    recorded = {"simd": max(below)}
    name, _, value = emulating(recorded, {"simd": level}).partition("=")
    env = {**os.environ, name: value.strip('"')}
    probe = "from prefevo.engine import numpy_simd; print(numpy_simd())"
    done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True)
    assert done.stdout.strip() == max(below), done.stderr


def test_a_store_from_before_the_record_says_so_and_is_migrated(tmp_path, capsys):
    db = tmp_path / "old.db"
    with Store(db) as store:
        done = make_stored_trial(store, "fs", generations=2)
    with sqlite3.connect(db) as raw:  # a schema version 2 store: no engine columns
        raw.execute("ALTER TABLE trials DROP COLUMN engine_json")
        raw.execute("ALTER TABLE trials DROP COLUMN engine_changes_json")
        raw.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
        raw.execute("UPDATE trials SET numpy_version = NULL, mujoco_version = '4.0.1'")
    with Store(db, readonly=True) as store:
        assert store.engine_of(done) == {
            "mujoco": "4.0.1",
            "prefevo": store.environment_of(done)["prefevo_version"],
        }
        assert "not recorded" in engine_line(store.engine_of(done))
    code, out, _ = run(capsys, "report", db, "--json")
    assert code == 0
    (engine,) = json.loads(out)["engines"]
    assert engine["engine"] == (
        "MuJoCo 4.0.1 (numpy, numpy SIMD, numba, scikit-learn, Python, BLAS not recorded)"
    )
    with sqlite3.connect(db) as raw:
        raw.execute("UPDATE trials SET mujoco_version = NULL, prefevo_version = NULL")
    code, out, _ = run(capsys, "report", db, "--json")
    assert json.loads(out)["engines"] == [{"engine": NOT_RECORDED, "trials": 1}]
    with Store(db) as store:  # a writer migrates it: the columns come, the rows stay
        assert store.engine_of(done) == {}
        columns = {r[1] for r in store.query("PRAGMA table_info(trials)")}
        assert {"engine_json", "engine_changes_json"} <= columns


def test_report_export_and_show_say_which_engine_made_the_results(tmp_path, capsys):
    db = tmp_path / "r.db"
    with Store(db) as store:
        trial_id = make_stored_trial(store, "fs", generations=2)
    line = engine_line(current_engine())
    code, out, _ = run(capsys, "report", db, "--out", tmp_path / "report")
    assert code == 0
    report = (tmp_path / "report" / "report.md").read_text().replace("\\_", "_")
    assert f"Every trial that ran was made under {line}." in report
    code, out, _ = run(capsys, "export", db, "--format", "csv", "--out", tmp_path / "csv")
    assert code == 0 and f"made under {line}" in out
    assert line in (tmp_path / "csv" / "trials.csv").read_text()
    code, out, err = run(capsys, "show", db, "--trial", trial_id, "--out", tmp_path)
    assert code == 0 and f"trial {trial_id} was made under {line}" in out and err == ""
    fake_recorded(db, trial_id, mujoco=OLD_MUJOCO)
    code, out, err = run(capsys, "show", db, "--trial", trial_id, "--out", tmp_path)
    assert code == 0 and "re-simulated under another engine (MuJoCo 3.0.0 -> " in err


def test_a_missing_fixture_is_one_sentence_naming_both_engines():
    running = {**FIXTURE_ENGINE, "blas": "OpenBLAS 1 Zen (numpy)", "mujoco": "9.9.9"}
    fixtures = [CHECKED_ENGINES[0]["engine"], {**CHECKED_ENGINES[0]["engine"], "simd": "X"}]
    sentence = no_fixture_sentence(fixtures, running, learning=True)
    assert sentence.count(". ") == 0 and sentence.startswith("no fixture for this engine (")
    assert "MuJoCo 9.9.9" in sentence and "BLAS OpenBLAS 1 Zen (numpy)" in sentence
    assert f"MuJoCo {FIXTURE_ENGINE['mujoco']} -> 9.9.9" in sentence
    assert "numpy SIMD X -> " in sentence and "make record-engine" in sentence
    # a result that trains no model is keyed without the BLAS kernel
    assert "BLAS" not in no_fixture_sentence(fixtures, running, learning=False)


def test_digests_are_keyed_by_the_deciding_engine():
    engine = {**FIXTURE_ENGINE, "blas": "OpenBLAS 1 SkylakeX (numpy)"}
    digests = [{"engine": {**engine, "blas": "OpenBLAS 1 Haswell (numpy)"}, "sha256": "a"}]
    assert matching(digests, engine, learning=True) is None
    assert matching(digests, engine, learning=False) == digests[0]
    assert matching(digests, {**engine, "simd": "X86_V2"}, learning=False) is None


def test_engine_bound_tests_run_where_checked_and_are_skipped_elsewhere(pytester, monkeypatch):
    import engine_fixtures

    pytester.makeconftest("from engine_fixtures import pytest_configure, pytest_runtest_setup")
    pytester.makepyfile(
        """
        import pytest

        @pytest.mark.engine_bound
        def test_walk():
            assert "digest-a" == "digest-b"

        @pytest.mark.engine_bound(learning=True)
        def test_learned_bits():
            assert True

        def test_plain():
            assert "digest-a" == "digest-b"
        """
    )
    here = {"engine": engine_key(current_engine(), learning=True)}
    monkeypatch.delenv(engine_fixtures.RECORD_ENV, raising=False)
    # under a checked engine a failure is a regression, shown as it is
    monkeypatch.setattr(engine_fixtures, "CHECKED_ENGINES", [here])
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "-rs")
    result.assert_outcomes(failed=2, passed=1)
    assert result.stdout.str().count("digest-a") >= 2
    # only the BLAS kernel differs: the walk still runs, the learned bits are skipped
    other_kernel = {"engine": {**here["engine"], "blas": "OpenBLAS 0 Sandybridge (numpy)"}}
    monkeypatch.setattr(engine_fixtures, "CHECKED_ENGINES", [other_kernel])
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "-rs")
    result.assert_outcomes(failed=2, skipped=1)
    assert "no fixture for this engine" in result.stdout.str()
    # no checked engine is this one: both skipped, each with the sentence, counted
    elsewhere = {"engine": {**here["engine"], "mujoco": "0.1"}}
    monkeypatch.setattr(engine_fixtures, "CHECKED_ENGINES", [elsewhere])
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "-rs")
    result.assert_outcomes(failed=1, skipped=2)
    assert f"MuJoCo 0.1 -> {current_engine()['mujoco']}" in result.stdout.str()


def test_a_digest_is_recorded_only_under_make_record_engine(tmp_path, monkeypatch):
    import engine_fixtures

    monkeypatch.delenv(engine_fixtures.RECORD_ENV, raising=False)
    elsewhere = [{"engine": {**current_engine(), "numba": "0.0"}, "sha256": "old"}]
    with pytest.raises(pytest.skip.Exception, match="numba 0.0 -> "):
        expected_digest("t", elsewhere, "new", learning=False)
    here = [{"engine": current_engine(), "sha256": "stored"}]
    assert expected_digest("t", here, "new", learning=True) == "stored"  # compared, not recorded
    record = tmp_path / "digests.json"
    monkeypatch.setenv(engine_fixtures.RECORD_ENV, str(record))
    assert expected_digest("t", elsewhere, "new", learning=False) == "new"
    assert json.loads(record.read_text())["t"] == {
        "engine": engine_key(current_engine(), learning=False),
        "sha256": "new",
    }


def test_the_fixtures_engine_is_the_locks_mujoco():
    from pathlib import Path

    pins = (Path(__file__).parents[1] / "lock" / "pins.txt").read_text()
    assert f"mujoco=={FIXTURE_ENGINE['mujoco']}" in pins.splitlines()


@pytest.mark.parametrize(("variant", "refused"), [("fs-ppl", True), ("fs", False)])
def test_a_resume_under_another_blas_kernel_is_refused_only_where_it_decides(
    tmp_path, capsys, variant, refused
):
    """The kernel decides a trial that trains a user model (the 6-3-1 network here), not
    one that learns nothing: FS's resume goes on, FS-PPL's is refused in one line."""
    db = tmp_path / "r.db"
    raw = dict(variant=variant, seed=4, generations=12, population=6, latency=5)
    raw.update(train_after_round=5, query_interval=2, task={"steps": 60})
    with Store(db) as store:
        trial_id = interrupted_trial(store, trial_config(raw))
    other = "OpenBLAS 0.3.30 Sandybridge (numpy) + OpenBLAS 0.3.30 Sandybridge (scipy)"
    assert other != current_engine()["blas"]
    fake_recorded(db, trial_id, blas=other)
    if refused:
        with Store(db) as store, pytest.raises(EngineMismatch) as refusal:
            store.mark_running(trial_id)
        message = str(refusal.value)
        assert f"BLAS {other} -> {current_engine()['blas']}" in message
        assert len(message.splitlines()) == 1 and "--allow-engine-change" in message
        with Store(db, readonly=True) as store:
            assert store.engine_changes_of(trial_id) == []
    else:
        with Store(db) as store:
            store.mark_running(trial_id)
            assert store.engine_changes_of(trial_id) == []
            assert store.engine_of(trial_id)["blas"] == other  # the record stays its own
        assert (
            engine_differences(
                {**current_engine(), "blas": other}, current_engine(), learning=False
            )
            == []
        )
