"""Fig. 3-style figures: one per condition, PNG and PDF, finished trials only."""

import re
import struct
import sys

import numpy as np
import pytest

from prefevo.analysis.report import experiment_data, plots
from prefevo.cli import main
from prefevo.store import Store
from test_stats import (  # the hand-made stores shared by the analysis tests
    HAND_ORACLE,
    fake_result,
    fill_store,
)


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])  # IHDR width, height


@pytest.fixture(scope="module")
def hand_db(tmp_path_factory):
    path = tmp_path_factory.mktemp("plots") / "hand.db"
    fill_store(path).close()
    return path


def test_one_figure_per_condition_as_png_and_pdf(hand_db, tmp_path):
    with Store(hand_db, readonly=True) as store:
        written = plots.save_figures(store, tmp_path / "figs")
    assert [f.condition for f in written] == ["mlp", "linear"]
    for files in written:
        assert set(files.paths) == {"png", "pdf"}
        png, pdf = files.paths["png"], files.paths["pdf"]
        assert png.name == f"fig3-hand-{files.condition}.png"
        assert png_size(png) == (960, 600)  # FIGSIZE at DPI
        head = pdf.read_bytes()
        assert head.startswith(b"%PDF") and len(head) > 2000
        box = re.search(rb"/MediaBox \[ 0 0 ([\d.]+) ([\d.]+) \]", head)
        assert box is not None and (float(box[1]), float(box[2])) == (460.8, 288.0)
    # FS is in every condition's figure; the running, pending, failed trials are not
    assert written[0].counts == {"FS": 2, "PPL": 2, "FS-PPL": 2}
    assert written[0].unfinished == 3
    assert written[1].counts == {"FS": 2, "PPL": 1}
    assert written[1].unfinished == 1


def test_lines_are_the_mean_and_sem_with_the_captions_styles(hand_db):
    with Store(hand_db, readonly=True) as store:
        data = experiment_data.load(store)
    figure, _ = plots.condition_figure(data, "mlp")
    axes = figure.axes[0]
    by_label = {line.get_label(): line for line in axes.get_lines()}
    fs = by_label["FS, dashed (n = 2)"]
    np.testing.assert_allclose(fs.get_ydata(), [5.5, 4.5, 2.0])  # (5,4,3) and (6,5,1)
    assert fs.get_linestyle() == "--"
    fs_ppl = by_label["FS-PPL, dotted (n = 2, 1 ended early)"]
    np.testing.assert_allclose(fs_ppl.get_ydata(), [4.0, 1.25, 0.375])  # 0.5 held
    assert fs_ppl.get_linestyle() == ":"
    assert by_label["PPL, solid (n = 2)"].get_linestyle() == "-"
    # two thin lines per variant at mean -/+ s.e.m.: FS's first generation 5.5 -/+ 0.5
    thin = [ln for ln in axes.get_lines() if ln.get_linewidth() < 1 and len(ln.get_ydata())]
    assert len(thin) == 6
    assert any(np.allclose(ln.get_ydata()[0], 5.0) for ln in thin)
    assert any(np.allclose(ln.get_ydata()[0], 6.0) for ln in thin)
    assert axes.get_xlabel() == "generation"
    assert "dEnd" in axes.get_ylabel()
    legend = [t.get_text() for t in axes.get_legend().get_texts()]
    assert "thin lines: mean \u00b1 1 s.e.m." in legend
    assert not any("oracle" in text for text in legend)  # a store without oracle trials
    notes = [t.get_text() for t in figure.texts]
    assert any("3 pending, running or failed not shown" in t for t in notes)


@pytest.fixture(scope="module")
def oracle_db(tmp_path_factory):
    path = tmp_path_factory.mktemp("plots-oracle") / "oracle.db"
    fill_store(path, "orc", HAND_ORACLE).close()
    return path


def test_oracle_curves_in_every_conditions_figure(oracle_db, tmp_path):
    with Store(oracle_db, readonly=True) as store:
        data = experiment_data.load(store)
        written = plots.save_figures(store, tmp_path / "figs", formats=("png",))
    assert [f.condition for f in written] == ["mlp", "linear"]  # no figure of its own
    assert written[0].counts == {
        "FS": 2,
        "PPL": 2,
        "PPL (oracle)": 2,
        "FS-PPL": 2,
        "FS-PPL (oracle)": 3,
    }
    assert written[0].unfinished == 4  # HAND's three and a pending FS-PPL (oracle)
    assert written[1].counts == {"FS": 2, "PPL": 1, "PPL (oracle)": 2, "FS-PPL (oracle)": 3}
    assert written[1].unfinished == 2
    for condition in ("mlp", "linear"):
        figure, _ = plots.condition_figure(data, condition)
        by_label = {line.get_label(): line for line in figure.axes[0].get_lines()}
        ppl = by_label["PPL (oracle), dash-dot (n = 2)"]
        np.testing.assert_allclose(ppl.get_ydata(), [2.5, 1.0])  # (3, 1.5) and (2, 0.5)
        fs_ppl = by_label["FS-PPL (oracle), dash-dot (n = 3)"]
        np.testing.assert_allclose(fs_ppl.get_ydata(), [1.2, 0.2])  # (2, 1, 0.6), (.2, .1, .3)
        for line, variant in ((ppl, "ppl"), (fs_ppl, "fs-ppl")):
            assert line.get_linestyle() == "-."  # none of the caption's three styles
            assert line.get_color() == plots.STYLES[variant]["color"]
        thin = [
            ln
            for ln in figure.axes[0].get_lines()
            if ln.get_linewidth() < 1 and ln.get_linestyle() == "-."
        ]
        assert len(thin) == 4  # +/- one s.e.m. of each oracle curve
        # FS-PPL (oracle)'s last generation: 0.2 +/- 0.1 / sqrt(3)
        assert any(np.isclose(ln.get_ydata()[-1], 0.2 + 0.1 / np.sqrt(3)) for ln in thin)


def test_plot_command_counts_the_oracle(oracle_db, tmp_path, capsys):
    assert main(["plot", str(oracle_db), "--out", str(tmp_path / "f")]) == 0
    out = capsys.readouterr().out
    assert "FS n=2, PPL n=2, PPL (oracle) n=2, FS-PPL n=2, FS-PPL (oracle) n=3" in out
    assert "fig3-orc-oracle" not in out


def test_same_data_same_files(hand_db, tmp_path):
    with Store(hand_db, readonly=True) as store:
        first = plots.save_figures(store, tmp_path / "a")
        second = plots.save_figures(store, tmp_path / "b")
    for a, b in zip(first, second, strict=True):
        for fmt in ("png", "pdf"):
            assert a.paths[fmt].read_bytes() == b.paths[fmt].read_bytes()


def test_fs_only_experiment_gives_one_figure(tmp_path):
    fill_store(tmp_path / "r.db", "solo", [("fs", None, [3.0, 2.0, 2.0])]).close()
    with Store(tmp_path / "r.db", readonly=True) as store:
        written = plots.save_figures(store, tmp_path / "out", formats=("png",))
    assert len(written) == 1 and written[0].condition is None
    assert written[0].paths["png"].name == "fig3-solo-fs.png"
    assert written[0].counts == {"FS": 1}


def test_plot_command(hand_db, tmp_path, capsys):
    assert main(["plot", str(hand_db), "--out", str(tmp_path / "f")]) == 0
    out = capsys.readouterr().out
    assert "fig3-hand-mlp.png" in out and "FS n=2, PPL n=2, FS-PPL n=2" in out
    assert "3 unfinished not shown" in out
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == [
        "fig3-hand-linear.pdf",
        "fig3-hand-linear.png",
        "fig3-hand-mlp.pdf",
        "fig3-hand-mlp.png",
    ]


@pytest.mark.parametrize(
    "make, args, message",
    [
        (None, [], "does not exist"),
        (b"not a database at all", [], "not a prefevo results store"),
        (b"", [], "not a prefevo results store"),
        ("hand", ["--experiment", "nope"], "no experiment 'nope'"),
        ("waiting", [], "no finished trials yet (1 running, 1 pending, 0 failed)"),
    ],
)
def test_plot_bad_inputs_are_one_line_and_exit_2(make, args, message, tmp_path, capsys):
    path = tmp_path / "r.db"
    if isinstance(make, bytes):
        path.write_bytes(make)
    elif make == "hand":
        fill_store(path).close()
    elif make == "waiting":
        fill_store(path, "w", [("fs", None, "pending"), ("ppl", "mlp", "running")]).close()
    assert main(["plot", str(path), *args, "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("prefevo plot: error: ")
    assert message in err
    assert not (tmp_path / "f").exists() or not any((tmp_path / "f").iterdir())


def test_plot_of_a_folder_is_one_line(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a folder" in err


def test_plot_while_the_writer_runs(tmp_path, capsys):
    """A reader sees the finished trials so far, and more once the writer finishes one."""
    spec = [("fs", None, [4.0, 3.0]), ("fs", None, "running"), ("ppl", "mlp", [5.0, 4.0])]
    writer = fill_store(tmp_path / "r.db", "live", spec)  # kept open, as the driver does
    try:
        assert main(["plot", str(tmp_path / "r.db"), "--out", str(tmp_path / "a")]) == 0
        assert "FS n=1, PPL n=1; 1 unfinished not shown" in capsys.readouterr().out
        running = [t for t in writer.trials("live") if t.status == "running"][0]
        writer.finish(running.id, fake_result("fs", None, [2.0, 1.0], 7))
        assert main(["plot", str(tmp_path / "r.db"), "--out", str(tmp_path / "b")]) == 0
        out = capsys.readouterr().out
        assert "FS n=2, PPL n=1)" in out and "unfinished" not in out
    finally:
        writer.close()


def test_plot_without_matplotlib_names_the_extra(hand_db, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # the import fails
    assert main(["plot", str(hand_db), "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'prefevo[plot]'" in err
