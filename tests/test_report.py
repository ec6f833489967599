"""The Markdown and HTML report: figures, per-condition tables, tests, trial counts."""

import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from prefevo.analysis import report
from prefevo.analysis.stats import Cell
from prefevo.cli import main
from prefevo.experiment import experiment_from_dict, run_experiment
from prefevo.store import Store, TrialRow
from test_stats import fill_store  # the hand-made store shared by the analysis tests

SMALL = {
    "name": "t",
    "trials": 2,
    "generations": 4,
    "chunk": 2,
    "task": {"steps": 60},
    "trial": {"population": 6, "latency": 5, "train_after_round": 5, "query_interval": 2},
}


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


@pytest.fixture
def fake_show(monkeypatch):
    """A stand-in prefevo.analysis.show that records which trials it drew."""
    drawn = []

    def save_paths_figure(store, trial_id, path, generation=None):
        drawn.append(trial_id)
        Path(path).write_bytes(b"\x89PNG\r\n\x1a\nfake")
        return Path(path)

    module = types.ModuleType("prefevo.analysis.show")
    module.save_paths_figure = save_paths_figure
    monkeypatch.setitem(sys.modules, "prefevo.analysis.show", module)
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
    assert md.count("| variant | finished trials | final dEnd, mean ± s.e.m. |") == 3
    assert md.count("| FS vs PPL | 2 vs 2 |") == 3
    assert md.count("| FS vs FS-PPL | 2 vs 2 |") == 3
    assert "small n (2 vs 2): the smallest p these sizes allow is 0.333" in md
    assert "| all |  | 0 | 0 | 14 | 0 | 14 |" in md  # trial counts by status
    assert '"generations": 4' in md  # the experiment's configuration
    assert "mujoco" in md and "| 14 |" in md  # versions and machine of the 14 trials
    assert page.count("<table>") == md.count("\n|---|") == 8  # the same tables in both
    for image in _images(md):  # every picture is where the report says, relative
        assert (out / image).is_file(), image
    if files.pictures_unavailable is None:  # prefevo.analysis.show is installed
        assert len(files.pictures) == 7  # FS once, PPL and FS-PPL per condition
        assert all(p.path is not None and p.path.stat().st_size > 0 for p in files.pictures)
        assert "the one with the median final distance" in md
    else:
        assert "Pictures of robot paths are unavailable" in md


def test_numbers_in_the_table_by_hand(hand_db, tmp_path, fake_show):
    with Store(hand_db, readonly=True) as store:
        files = report.write_report(store, tmp_path / "rep", reached_below=2.5)
    md = files.markdown.read_text()
    # FS (3, 1), PPL (2, 6), FS-PPL (0.5, 0.25): means, s.e.m., shares below 2.5
    assert "| FS | 2 | 2.000 ± 1.000 | 2.000 | 1.000 | 1/2 (50%) | 1 |" in md
    assert "| PPL | 2 | 4.000 ± 2.000 | 4.000 | 2.000 | 1/2 (50%) | 1 |" in md
    assert "| FS-PPL | 2 | 0.375 ± 0.125 | 0.375 | 0.250 | 2/2 (100%) | 1 |" in md
    assert "reached target (dEnd \\< 2.5)" in md
    assert "| FS vs PPL | 2 vs 2 | 1 | 0.667 | -0.50 (large) |" in md
    assert "| FS vs FS-PPL | 2 vs 2 | 4 | 0.333 | +1.00 (large) |" in md
    # a single finished trial has no s.e.m.
    assert "| PPL | 1 | 5.000 (s.e.m. n/a, n = 1) |" in md
    assert "not complete (1 running, 1 pending)" in md
    assert "| FS-PPL | mlp | 0 | 0 | 2 | 1 | 3 |" in md
    assert "Failed trials (1)" in md and "RuntimeError: simulated | failure" in md
    assert "second line" in files.html.read_text()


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
    monkeypatch.setitem(sys.modules, "prefevo.analysis.show", None)  # import fails
    with Store(hand_db, readonly=True) as store:
        files = report.write_report(store, tmp_path / "rep")
    assert files.pictures == [] and files.pictures_unavailable
    assert "Pictures of robot paths are unavailable" in files.markdown.read_text()


def test_a_failing_picture_does_not_lose_the_report(hand_db, tmp_path, monkeypatch):
    module = types.ModuleType("prefevo.analysis.show")

    def broken(store, trial_id, path, generation=None):
        raise RuntimeError("no renderer")

    module.save_paths_figure = broken
    monkeypatch.setitem(sys.modules, "prefevo.analysis.show", module)
    with Store(hand_db, readonly=True) as store:
        files = report.write_report(store, tmp_path / "rep")
    assert "picture failed (RuntimeError: no renderer)" in files.markdown.read_text()


def test_document_escapes_markdown_and_html():
    doc = report.Document("a_b")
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
