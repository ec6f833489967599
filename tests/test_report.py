"""The Markdown and HTML report: figures, per-condition tables, tests, trial counts."""

import json
import math
import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from prefevo.analysis.report import document, experiment_data
from prefevo.analysis.report import write as report
from prefevo.analysis.report.experiment_data import Cell
from prefevo.cli import main
from prefevo.cli import report as report_cli
from prefevo.run.driver import run_experiment
from prefevo.run.experiment import experiment_from_dict
from prefevo.store import Store, TrialRow
from stored_trials import small_experiment
from test_stats import HAND_ORACLE, fill_store  # the hand-made stores of the analysis tests

SMALL = small_experiment("t", trials=2)


@pytest.fixture(scope="module")
def real_db(tmp_path_factory):
    """A small real experiment: 2 replicates of every variant and condition."""
    path = tmp_path_factory.mktemp("report") / "r.db"
    with Store(path) as store:
        progress = run_experiment(experiment_from_dict(SMALL), store, workers=1)
    assert progress.done == 14
    return path


@pytest.fixture(scope="module")
def hand_db(tmp_path_factory):
    path = tmp_path_factory.mktemp("report-hand") / "hand.db"
    fill_store(path).close()
    return path


@pytest.fixture(scope="module")
def oracle_db(tmp_path_factory):
    path = tmp_path_factory.mktemp("report-oracle") / "oracle.db"
    fill_store(path, "orc", HAND_ORACLE).close()
    return path


@pytest.fixture
def fake_show(monkeypatch):
    """A stand-in prefevo.analysis.explain.show that records which trials it drew."""
    drawn = []

    def save_paths_figure(store, trial_id, path, generation=None):
        drawn.append(trial_id)
        Path(path).write_bytes(b"\x89PNG\r\n\x1a\nfake")
        return Path(path)

    module = types.ModuleType("prefevo.analysis.explain.show")
    module.save_paths_figure = save_paths_figure
    monkeypatch.setitem(sys.modules, "prefevo.analysis.explain.show", module)
    return drawn


def _images(text):
    return re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)


def test_report_of_a_real_experiment(real_db, tmp_path):
    out = tmp_path / "rep"
    with Store(real_db, readonly=True) as store:
        files = report.write_report(store, out)
    md = files.markdown.read_text()
    page = files.html.read_text()
    for condition in ("mlp", "linear", "no-compass"):
        assert f"### {condition}: " in md
        assert f"figures/fig3-t-{condition}.png" in md
        assert f'src="figures/fig3-t-{condition}.png"' in page
    assert md.count("| variant | finished trials | held-out dEnd, mean ± s.e.m. |") == 3
    assert md.count("Tests on the held-out outcome (mean dEnd from the held-out starts):") == 3
    assert md.count("The same tests from the exact start only") == 3
    assert md.count("| FS vs PPL | 2 vs 2 |") == 6  # held-out, and from the exact start
    assert md.count("| FS vs FS-PPL | 2 vs 2 |") == 6
    assert "small n (2 vs 2): the smallest p these sizes allow is 0.333" in md
    assert "| all |  | 0 | 0 | 14 | 0 | 14 |" in md  # trial counts by status
    assert '"generations": 4' in md  # the experiment's configuration
    assert "mujoco" in md and "| 14 |" in md  # versions and machine of the 14 trials
    # the same tables in both: three conditions' three each, statuses, engines, versions
    assert page.count("<table>") == md.count("\n|---|") == 12
    assert md.count("| reached robustly |") == 3 and "Every trial that ran was made under" in md
    for image in _images(md):  # every picture is where the report says, relative
        assert (out / image).is_file(), image
    if files.pictures_unavailable is None:  # prefevo.analysis.explain.show is installed
        assert len(files.pictures) == 7  # FS once, PPL and FS-PPL per condition
        assert all(p.path is not None and p.path.stat().st_size > 0 for p in files.pictures)
        assert "the one with the median final distance" in md
    else:
        assert "Pictures of robot paths are unavailable" in md


def fake_held_out(db, values):
    """Store held-out outcomes by hand: ``values`` maps a cell (variant, user model) to
    the held-out mean dEnd of its done trials, in their order (each start ends there)."""
    from prefevo.engine import current_engine, deciding_for

    engine = {k: current_engine()[k] for k in deciding_for(False)}
    with Store(db) as store:
        rows, seen = [], {}
        for trial in store.trials():
            key = (trial.variant, trial.user_model if trial.variant != "fs" else None)
            if trial.status != "done" or key not in values:
                continue
            value = values[key][seen.setdefault(key, 0)]
            seen[key] += 1
            d_ends = np.full(20, value)
            rows.append(
                {
                    "trial_id": trial.id, "generation": trial.generations_done, "starts": 20,
                    "degrees": 0.5, "mean_d_end": value, "share": float(np.mean(d_ends < 1)),
                    "d_ends": d_ends, "engine": engine, "computed": 0.0,
                }
            )  # fmt: skip
        store.save_held_out(rows)


HAND_HELD_OUT = {
    ("fs", None): [4.0, 2.0],
    ("ppl", "mlp"): [6.0, 5.0],
    ("ppl", "linear"): [1.5],
    ("fs-ppl", "mlp"): [0.5, 0.25],
}


def test_numbers_in_the_table_by_hand(hand_db, tmp_path, fake_show):
    db = tmp_path / "hand.db"
    db.write_bytes(hand_db.read_bytes())
    fake_held_out(db, HAND_HELD_OUT)
    with Store(db, readonly=True) as store:
        files = report.write_report(store, tmp_path / "rep", reached_below=2.5)
    md = files.markdown.read_text()
    # held-out FS (4, 2), PPL (6, 5), FS-PPL (0.5, 0.25); from the exact start FS (3, 1),
    # PPL (2, 6), FS-PPL (0.5, 0.25): means, s.e.m., shares below 2.5; (FS asks no
    # answers; each hand-made preference trial asked one, 3 s)
    assert (
        "| FS | 2 | 3.000 ± 1.000 | 3.000 | 0% | 0/2 | 2.000 ± 1.000 | 2.000 | 1.000 "
        "| 1/2 (50%) | - | - | 1 |"
    ) in md
    assert (
        "| PPL | 2 | 5.500 ± 0.500 | 5.500 | 0% | 0/2 | 4.000 ± 2.000 | 4.000 | 2.000 "
        "| 1/2 (50%) | 1 | 0.1 | 1 |"
    ) in md
    assert (
        "| FS-PPL | 2 | 0.375 ± 0.125 | 0.375 | 100% | 2/2 | 0.375 ± 0.125 | 0.375 | 0.250 "
        "| 2/2 (100%) | 1 | 0.1 | 1 |"
    ) in md
    assert "reached from the exact start (dEnd \\< 2.5)" in md
    mlp = md.split("### mlp: ")[1].split("### linear: ")[0]
    held_out, exact = mlp.split("Tests on the held-out outcome")[1].split(
        "from the exact start only"
    )
    # on the held-out outcome FS ends nearer than PPL; from the exact start, farther
    assert "| FS vs PPL | 2 vs 2 | 0 | 0.333 | -1.00 (large) |" in held_out
    assert "| FS vs FS-PPL | 2 vs 2 | 4 | 0.333 | +1.00 (large) |" in held_out
    assert "| FS vs PPL | 2 vs 2 | 1 | 0.667 | -0.50 (large) |" in exact
    assert "| FS vs FS-PPL | 2 vs 2 | 4 | 0.333 | +1.00 (large) |" in exact
    # a single finished trial has no s.e.m.
    assert "| PPL | 1 | 1.500 (s.e.m. n/a, n = 1) | 1.500 | 0% | 0/1 | 5.000 (s.e.m. n/a" in md
    assert "not complete (1 running, 1 pending)" in md
    assert "| FS-PPL | mlp | 0 | 0 | 2 | 1 | 3 |" in md
    assert "Failed trials (1)" in md and "RuntimeError: simulated | failure" in md
    assert "second line" in files.html.read_text()
    assert "oracle" not in md  # no oracle trials, no oracle rows, tests or words


def test_without_the_held_out_outcome_the_tests_say_they_are_from_the_exact_start(
    hand_db, tmp_path, fake_show
):
    with Store(hand_db, readonly=True) as store:
        files = report.write_report(store, tmp_path / "rep", robust=False)
    md = files.markdown.read_text()
    assert "The held-out outcome was not computed (--no-robust)." in md
    assert "Tests on the exact start's final dEnd" in md
    assert "| FS | 2 | n/a | n/a | n/a | n/a | 2.000 ± 1.000 |" in md


def test_oracle_rows_and_tests_by_hand(oracle_db, tmp_path, fake_show):
    """The oracle's rows and pairs, tested on the exact start's numbers (the held-out
    outcome left out: test_numbers_in_the_table_by_hand tests it by hand)."""
    with Store(oracle_db, readonly=True) as store:
        files = report.write_report(store, tmp_path / "rep", robust=False)
    md = files.markdown.read_text()
    mlp, linear = md.split("### mlp: ")[1].split("### linear: ")
    linear = linear.split("## Robot paths")[0]
    # each oracle row under its variant's, in both conditions: PPL (oracle) finals
    # (1.5, 0.5), FS-PPL (oracle) (0.2, 0.1, 0.3) and one pending; reached: below 1
    ppl_oracle = (
        "| PPL (oracle) | 2 | n/a | n/a | n/a | n/a | 1.000 ± 0.500 | 1.000 | 0.500 | 1/2 (50%) "
        "| 1 | 0.1 | 0 |"
    )
    fs_ppl_oracle = (
        "| FS-PPL (oracle) | 3 | n/a | n/a | n/a | n/a | 0.200 ± 0.058 | 0.200 | 0.100 "
        "| 3/3 (100%) | 1 | 0.1 | 1 |"
    )
    rows = [line for line in mlp.splitlines() if line.startswith("| FS") or "| PPL" in line]
    assert [r.split(" | ")[0] for r in rows[:5]] == [
        "| FS",
        "| PPL",
        "| PPL (oracle)",
        "| FS-PPL",
        "| FS-PPL (oracle)",
    ]
    assert rows[2] == ppl_oracle and rows[4] == fs_ppl_oracle
    assert ppl_oracle in linear and fs_ppl_oracle in linear
    # the learning gap and the premise; the exact p of 3 vs 2 separated values is 2/10
    gap = scipy.stats.mannwhitneyu([0.5, 0.25], [0.2, 0.1, 0.3], alternative="two-sided")
    assert f"| FS-PPL vs FS-PPL (oracle) | 2 vs 3 | 5 | {gap.pvalue:.3g} | +0.67 (large) |" in mlp
    assert "| FS-PPL (oracle) vs FS | 3 vs 2 | 0 | 0.2 | -1.00 (large) |" in mlp
    assert "| FS-PPL (oracle) vs FS | 3 vs 2 | 0 | 0.2 | -1.00 (large) |" in linear
    assert "FS-PPL vs FS-PPL (oracle)" not in linear  # linear ran no FS-PPL
    assert "PPL (oracle) n = 2" in mlp and "FS-PPL (oracle) n = 3" in mlp  # the caption
    assert "the upper bound of what learning can give" in md
    assert "| PPL (oracle) | oracle | 0 | 0 | 2 | 0 | 2 |" in md  # trial counts
    assert "| FS-PPL (oracle) | oracle | 1 | 0 | 3 | 0 | 4 |" in md
    assert "### oracle" not in md  # no section of its own
    assert len(fake_show) == 6  # a picture per cell, the two oracle cells included
    assert "PPL (oracle): trial" in md and "PPL (oracle) (" not in md


def _json_report(db, capsys, *args):
    assert main(["report", str(db), "--json", *args]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    return json.loads(captured.out)


def test_report_json_by_hand(oracle_db, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    numbers = _json_report(oracle_db, capsys)
    assert list(tmp_path.iterdir()) == []  # --json writes no files
    assert numbers["experiment"] == "orc"
    assert numbers["reached_below"] == experiment_data.DEFAULT_REACHED_BELOW
    assert [c["condition"] for c in numbers["conditions"]] == ["mlp", "linear"]
    mlp, linear = numbers["conditions"]
    assert list(mlp["variants"]) == ["fs", "ppl", "ppl-oracle", "fs-ppl", "fs-ppl-oracle"]
    assert list(linear["variants"]) == ["fs", "ppl", "ppl-oracle", "fs-ppl-oracle"]
    by_hand = {  # finals: FS (3, 1), PPL (2, 6), FS-PPL (0.5, 0.25), and the oracle's
        "fs": (2, 2.0, 1.0, 0.0),
        "ppl": (2, 4.0, 2.0, 0.0),
        "ppl-oracle": (2, 1.0, 0.5, 0.5),
        "fs-ppl": (2, 0.375, 0.125, 1.0),
        "fs-ppl-oracle": (3, 0.2, math.sqrt(0.01 / 3), 1.0),
    }
    for key, (n, mean, sem, reached) in by_hand.items():
        got = mlp["variants"][key]
        assert set(got) == {
            "n", "mean", "sem", "reached", "reached_robustly", "answers_median",
            "person_minutes_median", "held_out_mean", "held_out_median", "held_out_sem",
            "held_out_share",
        }  # fmt: skip
        # the hand-made robots have zero weights: from every held-out start they stand
        # 6 m from v1's light
        assert got["held_out_median"] == pytest.approx(6.0, abs=1e-3)
        assert got["held_out_share"] == 0.0 and got["reached_robustly"] == 0.0
        assert got["n"] == n
        assert got["mean"] == pytest.approx(mean)
        assert got["sem"] == pytest.approx(sem)
        assert got["reached"] == pytest.approx(reached)
    # one finished trial: its s.e.m. does not exist
    single = linear["variants"]["ppl"]
    assert single.pop("held_out_sem") is None
    assert (
        single.pop("held_out_mean") == single.pop("held_out_median") == pytest.approx(6, abs=1e-3)
    )
    assert single.pop("held_out_share") == 0.0
    assert single == {
        "n": 1,
        "mean": 5.0,
        "sem": None,
        "reached": 0.0,
        "reached_robustly": 0.0,
        "answers_median": 1.0,  # each hand-made trial asked one answer: 3 s
        "person_minutes_median": 0.05,
    }
    # the tests are on the held-out outcome (here all ties: every robot stands still);
    # the exact start's are beside them
    assert mlp["outcome"] == "held-out"
    assert all(t["p"] == 1.0 for t in mlp["tests"])
    assert [(t["a"], t["b"]) for t in mlp["tests"]] == [
        (t["a"], t["b"]) for t in mlp["tests_exact_start"]
    ]
    tests = {(t["a"], t["b"]): t for t in mlp["tests_exact_start"]}
    assert list(tests) == [
        ("fs", "ppl"),
        ("fs", "fs-ppl"),
        ("ppl", "fs-ppl"),
        ("fs-ppl", "fs-ppl-oracle"),
        ("fs-ppl-oracle", "fs"),
    ]
    gap = tests[("fs-ppl", "fs-ppl-oracle")]
    reference = scipy.stats.mannwhitneyu([0.5, 0.25], [0.2, 0.1, 0.3], alternative="two-sided")
    assert gap["p"] == pytest.approx(reference.pvalue)
    assert gap["delta"] == pytest.approx(0.375 - 0.2)
    assert gap["cliffs_delta"] == pytest.approx(4 / 6)
    premise = tests[("fs-ppl-oracle", "fs")]
    assert premise["p"] == pytest.approx(0.2) and premise["delta"] == pytest.approx(0.2 - 2.0)
    assert tests[("fs", "ppl")]["p"] == pytest.approx(2 / 3)
    assert tests[("fs", "ppl")]["delta"] == pytest.approx(-2.0)
    assert [(t["a"], t["b"]) for t in linear["tests"]] == [("fs", "ppl"), ("fs-ppl-oracle", "fs")]
    # the threshold moves "reached"
    looser = _json_report(oracle_db, capsys, "--reached-below", "2.5")
    assert looser["reached_below"] == 2.5
    assert looser["conditions"][0]["variants"]["fs"]["reached"] == pytest.approx(0.5)
    assert looser["conditions"][0]["variants"]["ppl-oracle"]["reached"] == 1.0


def test_report_json_without_the_oracle_has_no_oracle_keys(hand_db, capsys):
    numbers = _json_report(hand_db, capsys, "--experiment", "hand")
    assert "oracle" not in json.dumps(numbers)
    mlp, linear = numbers["conditions"]
    assert list(mlp["variants"]) == ["fs", "ppl", "fs-ppl"]
    assert list(linear["variants"]) == ["fs", "ppl"]
    assert [(t["a"], t["b"]) for t in mlp["tests"]] == [
        ("fs", "ppl"),
        ("fs", "fs-ppl"),
        ("ppl", "fs-ppl"),
    ]
    assert mlp["variants"]["fs-ppl"]["mean"] == pytest.approx(0.375)


def test_report_json_of_an_fs_only_experiment(tmp_path, capsys):
    fill_store(tmp_path / "r.db", "solo", [("fs", None, [3.0, 0.5])]).close()
    numbers = _json_report(tmp_path / "r.db", capsys, "--no-robust")
    assert numbers["conditions"] == [
        {
            "condition": None,
            "variants": {
                "fs": {
                    "n": 1,
                    "mean": 0.5,
                    "sem": None,
                    "reached": 1.0,
                    "reached_robustly": None,
                    "answers_median": None,
                    "person_minutes_median": None,
                    "held_out_mean": None,
                    "held_out_median": None,
                    "held_out_sem": None,
                    "held_out_share": None,
                }  # fmt: skip
            },
            "outcome": "exact start",
            "tests": [],
            "tests_exact_start": [],
        }
    ]


def test_report_json_numbers_equal_the_tables(oracle_db):
    with Store(oracle_db, readonly=True) as store:
        data = experiment_data.load(store)
    numbers = experiment_data.report_numbers(data, 2.5)
    for condition, entry in zip(data.conditions, numbers["conditions"], strict=True):
        table = experiment_data.condition_table(data, condition, 2.5)
        assert [r.key for r in table.rows] == list(entry["variants"])
        assert [c.p for c in table.comparisons] == [t["p"] for t in entry["tests"]]


def test_report_cli_default_threshold_is_the_reports():
    assert report_cli.DEFAULT_REACHED_BELOW == experiment_data.DEFAULT_REACHED_BELOW


@pytest.mark.parametrize(
    "args, message",
    [
        (["--out", "x"], "--json writes no files: --out cannot be used with it"),
        (["--paths-trial", "best"], "--paths-trial cannot be used with it"),
        (["--reached-below", "0"], "--reached-below must be a positive number"),
        (["--experiment", "zz"], "no experiment 'zz'"),
        ([], "holds several experiments (hand, two); choose one with --experiment"),
    ],
)
def test_report_json_bad_inputs(tmp_path, capsys, args, message):
    path = tmp_path / "r.db"
    fill_store(path).close()
    fill_store(path, "two", [("fs", None, [1.0])]).close()
    assert main(["report", str(path), "--json", *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err
    assert err.count("\n") == 1 and err.startswith("prefevo report: error: ") and message in err
    assert not (tmp_path / "x").exists()


def test_report_json_help_documents_the_shape(capsys):
    with pytest.raises(SystemExit):
        main(["report", "--help"])
    out = capsys.readouterr().out
    assert '"fs-ppl-oracle"' in out and "delta = mean(a) - mean(b)" in out


ORACLE_SMALL = {
    **SMALL,
    "name": "o",
    "trials": 1,
    "generations": 3,
    "user_models": ["mlp", "oracle"],
}


def test_report_of_a_real_experiment_with_the_oracle(tmp_path, capsys, fake_show):
    path = tmp_path / "o.db"
    with Store(path) as store:
        progress = run_experiment(experiment_from_dict(ORACLE_SMALL), store, workers=1)
    assert progress.done == 5  # FS, and PPL and FS-PPL with mlp and the oracle
    with Store(path, readonly=True) as store:
        files = report.write_report(store, tmp_path / "rep")
    md = files.markdown.read_text()
    assert "### mlp: " in md and "### oracle" not in md
    assert "| PPL (oracle) | 1 |" in md and "| FS-PPL (oracle) | 1 |" in md
    assert "| FS-PPL vs FS-PPL (oracle) | 1 vs 1 |" in md
    assert "| FS-PPL (oracle) vs FS | 1 vs 1 |" in md
    assert [f.condition for f in files.figures] == ["mlp"]
    assert files.figures[0].counts == {
        "FS": 1,
        "PPL": 1,
        "PPL (oracle)": 1,
        "FS-PPL": 1,
        "FS-PPL (oracle)": 1,
    }
    numbers = _json_report(path, capsys)
    (mlp,) = numbers["conditions"]
    assert list(mlp["variants"]) == ["fs", "ppl", "ppl-oracle", "fs-ppl", "fs-ppl-oracle"]
    with Store(path, readonly=True) as store:
        finals = {(r.variant, r.user_model): r.best_d_end for r in store.trials("o")}
    assert mlp["variants"]["fs-ppl-oracle"]["mean"] == pytest.approx(finals[("fs-ppl", "oracle")])
    premise = mlp["tests_exact_start"][-1]
    assert (premise["a"], premise["b"]) == ("fs-ppl-oracle", "fs")
    assert premise["delta"] == pytest.approx(finals[("fs-ppl", "oracle")] - finals[("fs", None)])
    # the report's own test is on the held-out outcomes, which the report stored
    with Store(path, readonly=True) as store:
        held = {(r["trial_id"]): r["mean_d_end"] for r in store.held_out_rows()}
        ids = {(r.variant, r.user_model): r.id for r in store.trials("o")}
    premise = mlp["tests"][-1]
    assert mlp["outcome"] == "held-out" and (premise["a"], premise["b"]) == ("fs-ppl-oracle", "fs")
    assert premise["delta"] == pytest.approx(
        held[ids[("fs-ppl", "oracle")]] - held[ids[("fs", None)]]
    )


def test_pictures_of_the_median_or_best_trial(hand_db, tmp_path, fake_show):
    with Store(hand_db, readonly=True) as store:
        ids = {(r.variant, r.user_model, r.best_d_end): r.id for r in store.trials("hand")}
        median = report.write_report(store, tmp_path / "m")
        assert median.pictures_unavailable is None
        drawn_median = list(fake_show)
        fake_show.clear()
        report.write_report(store, tmp_path / "b", pick="best")
    # cells: FS, PPL mlp, PPL linear, FS-PPL mlp; lower median of two is the smaller
    assert drawn_median == [
        ids[("fs", None, 1.0)],
        ids[("ppl", "mlp", 2.0)],
        ids[("ppl", "linear", 5.0)],
        ids[("fs-ppl", "mlp", 0.25)],
    ]
    assert fake_show == drawn_median
    md = median.markdown.read_text()
    assert f"paths/paths-fs-all-trial{ids[('fs', None, 1.0)]}.png" in md
    assert "FS-PPL (mlp): trial" in md and "(median of 2)" in md


def test_a_rewritten_report_keeps_only_the_pictures_it_shows(hand_db, tmp_path, fake_show):
    """A report written over an earlier one whose median trials were others (the store
    since extended) drops the earlier pictures, and leaves files it did not write alone."""
    paths = tmp_path / "rep" / "paths"
    paths.mkdir(parents=True)
    earlier = paths / "paths-fs-all-trial999.png"
    earlier.write_bytes(b"\x89PNG\r\n\x1a\nan earlier report's")
    mine = paths / "notes.png"
    mine.write_bytes(b"a person's own file")
    with Store(hand_db, readonly=True) as store:
        written = report.write_report(store, tmp_path / "rep")
    shown = {p.split("/")[-1] for p in _images(written.markdown.read_text()) if "paths/" in p}
    assert len(shown) == 4
    assert {p.name for p in paths.glob("paths-*.png")} == shown
    assert not earlier.exists() and mine.exists()


def test_pick_trial_median_of_three():
    finals = [5.0, 1.0, 3.0]
    rows = [
        TrialRow(i, "x", i, "fs", None, 0, 0, "{}", "done", None, 3, d, None)
        for i, d in enumerate(finals)
    ]
    cell = Cell("fs", None, rows, [np.zeros(1)] * 3, rows, np.array(finals))
    assert report.pick_trial(cell, "median") == (rows[2], 3.0)
    assert report.pick_trial(cell, "best") == (rows[1], 1.0)
    with pytest.raises(ValueError, match="pick must be one of"):
        report.pick_trial(cell, "worst")


def test_pictures_unavailable_without_the_show_module(hand_db, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "prefevo.analysis.explain.show", None)  # import fails
    with Store(hand_db, readonly=True) as store:
        files = report.write_report(store, tmp_path / "rep")
    assert files.pictures == [] and files.pictures_unavailable
    assert "Pictures of robot paths are unavailable" in files.markdown.read_text()


def test_a_failing_picture_does_not_lose_the_report(hand_db, tmp_path, monkeypatch):
    module = types.ModuleType("prefevo.analysis.explain.show")

    def broken(store, trial_id, path, generation=None):
        raise RuntimeError("no renderer")

    module.save_paths_figure = broken
    monkeypatch.setitem(sys.modules, "prefevo.analysis.explain.show", module)
    with Store(hand_db, readonly=True) as store:
        files = report.write_report(store, tmp_path / "rep")
    assert "picture failed (RuntimeError: no renderer)" in files.markdown.read_text()


def test_document_escapes_markdown_and_html():
    doc = document.Document("a_b")
    doc.table(["x|y"], [["<b>*"]])
    doc.code("has ``` inside")
    md = doc.markdown()
    assert "# a\\_b" in md
    assert "| x\\|y |" in md and "| \\<b\\>\\* |" in md
    assert "````\nhas ``` inside\n````" in md
    page = doc.html()
    assert "<td>&lt;b&gt;*</td>" in page and "<th>x|y</th>" in page


def test_report_command(hand_db, tmp_path, capsys, fake_show):
    out = tmp_path / "r"
    assert main(["report", str(hand_db), "--out", str(out), "--paths-trial", "best"]) == 0
    assert "report.md" in capsys.readouterr().out
    assert (out / "report.html").is_file() and (out / "figures" / "fig3-hand-mlp.pdf").is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--reached-below", "-1"], "--reached-below must be a positive number"),
        (["--reached-below", "nan"], "--reached-below must be a positive number"),
        (["--experiment", "zz"], "no experiment 'zz'"),
    ],
)
def test_report_bad_inputs(hand_db, tmp_path, capsys, args, message):
    assert main(["report", str(hand_db), "--out", str(tmp_path / "r"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("prefevo report: error: ") and message in err


def test_report_of_a_missing_database(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none.db"), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err
    assert not (tmp_path / "none.db").exists()  # read-only: nothing was created


def test_report_json_without_the_robust_count(tmp_path, capsys):
    fill_store(tmp_path / "r.db", "solo", [("fs", None, [3.0, 0.5])]).close()
    assert main(["report", str(tmp_path / "r.db"), "--json", "--no-robust"]) == 0
    (condition,) = json.loads(capsys.readouterr().out)["conditions"]
    assert condition["variants"]["fs"]["reached_robustly"] is None


def test_a_trials_answers_are_a_persons_minutes(real_db, tmp_path, capsys):
    """Each cell's median answers are its trials' stored preferences, and a person's
    minutes at 3 s an answer; once a person has answered on the web page in the store,
    at their own median time."""
    with Store(real_db, readonly=True) as store:
        data = experiment_data.load(store)
        counts = {row.id: len(store.preferences(row.id)) for row in data.rows}
    numbers = _json_report(real_db, capsys)
    assert numbers["seconds_per_answer"] == 3.0 and numbers["timed_answers"] == 0
    mlp = numbers["conditions"][0]
    for cell in data.cells_of(mlp["condition"]):
        got = mlp["variants"][cell.key]
        if cell.variant == "fs":
            assert got["answers_median"] is None and got["person_minutes_median"] is None
            continue
        expected = float(np.median([counts[row.id] for row in cell.done]))
        assert expected > 0 and got["answers_median"] == expected
        assert got["person_minutes_median"] == pytest.approx(expected * 3 / 60)
    timed = tmp_path / "timed.db"
    timed.write_bytes(Path(real_db).read_bytes())
    with Store(timed) as store:
        trial = store.trials()[0].id
        with store._db:  # a person's answers, 4 s to 6 s each, one of them undone
            for i in range(25):
                store._db.execute(
                    "INSERT INTO web_answers (trial_id, request_id, question, generation, "
                    "first_key, second_key, left_key, right_key, choice, answer, shown_at, "
                    "answered_at, undone_at) VALUES (?, ?, ?, 0, 0, 1, 0, 1, 'left', 1, ?, ?, ?)",
                    (trial, f"r{i}", i, 100.0 * i, 100.0 * i + 4 + (i % 3), None if i else 1.0),
                )
    numbers = _json_report(timed, capsys)
    assert numbers["timed_answers"] == 24 and numbers["seconds_per_answer"] == 5.0
    ppl = numbers["conditions"][0]["variants"]["ppl"]
    assert ppl["person_minutes_median"] == pytest.approx(ppl["answers_median"] * 5 / 60)
    text = (report.write_report(Store(timed, readonly=True), tmp_path / "rep").markdown).read_text()
    assert "5.0 s an answer, the median of the 24 answers a person gave" in text


ROOT = Path(__file__).resolve().parents[1]

#: The committed reports' numbers and the compact stores they were written from.
COMMITTED_REPORTS = [
    ("docs/replication/v2/report.json", "results/replication.db", "replication-v2"),
    ("docs/replication/v2-learned/report.json", "results/replication-learned.db",
     "replication-v2-learned"),
]  # fmt: skip


@pytest.mark.parametrize(("numbers", "db", "experiment"), COMMITTED_REPORTS)
def test_the_committed_reports_are_the_committed_stores(numbers, db, experiment):
    """The docs quote these JSON files; a store re-run or extended without its report
    rewritten would leave them stale. Everything is read from the store alone, the
    held-out outcomes and the robust count included (stored in it when the report was
    written, with the engine they were computed under), so it must agree exactly."""
    with Store(ROOT / db, readonly=True) as store:
        data = experiment_data.load(store, experiment, robust=True, compute=False)
        assert all(cell.held_out_known.size == len(cell.done) for cell in data.cells.values())
    fresh = json.loads(json.dumps(experiment_data.report_numbers(data)))  # as --json prints it
    committed = json.loads((ROOT / numbers).read_text())
    assert fresh == committed
