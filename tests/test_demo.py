"""``prefevo demo``'s page: the committed results first (the paper's study, which method
to use, what a study with people produces), then a live run; as Markdown, and as the
HTML a reader opens, in Debian's Chromium (tests/test_web_browser.py's, skipped with the
reason where it is missing, except in CI).

The page is made once for the module, with a tiny live run (the demo preset shrunk) and
a tiny stored study in place of the grid; the peers' table and the study of simulated
participants are read from the committed stores in ``results/``, which the demo leaves
as they are."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest

from prefevo.cli import main

RESULTS = Path(__file__).resolve().parents[1] / "results"
TINY = {
    "name": "demo",
    "trials": 1,
    "user_models": ["mlp"],
    "generations": 4,
    "chunk": 2,
    "task": {"steps": 60},
    "trial": {"population": 6, "latency": 5, "train_after_round": 5, "query_interval": 2},
}
PARTS = (
    "Part 1. The committed study",
    "Part 2. Which method to use: the peers, held-out",
    "Part 3. What a study with people produces",
    "Part 4. A live run on this machine",
)
VALIDATED = "CMA-MAE, its final robot chosen from 60 validation starts"
NSGA2 = "novelty with fitness as Mouret and Doncieux ran it: NSGA-II, no age"


def committed_bytes() -> dict[Path, str]:
    """Every committed store the demo reads, by its digest: it must write none."""
    from prefevo.analysis.report.peers import committed_stores

    stores = [*committed_stores(RESULTS), RESULTS / "study" / "simulated.db"]
    return {path: hashlib.sha256(path.read_bytes()).hexdigest() for path in stores}


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo's page in a folder, and what it printed."""
    import contextlib
    import io

    import prefevo.run.experiment as experiment
    from prefevo.store import Store
    from stored_trials import make_stored_trial

    folder = tmp_path_factory.mktemp("demo")
    study = folder / "study.db"
    with Store(study) as store:
        for variant in ("fs", "fs-ppl"):
            make_stored_trial(store, variant, generations=2)
    before = committed_bytes()
    out = io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(out):
        patch.setattr(experiment, "preset", lambda name: experiment.experiment_from_dict(TINY))
        code = main(
            [
                "demo",
                "--out",
                str(folder / "demo"),
                "--study",
                str(study),
                "--results",
                str(RESULTS),
            ]
        )
    assert code == 0
    assert committed_bytes() == before
    return {"folder": folder / "demo", "out": out.getvalue(), "root": folder}


def sections(page: str) -> dict[str, str]:
    """The page's parts by their heading's start (PARTS), each up to the next part."""
    places = [page.index(f"## {heading}") for heading in PARTS]
    assert places == sorted(places), "the parts are out of order"
    ends = [*places[1:], len(page)]
    return {h: page[a:b] for h, a, b in zip(PARTS, places, ends, strict=True)}


def test_demo_shows_the_committed_study_then_a_live_run(demo):
    """One page: the committed study, the peers, the study of simulated participants,
    then the live run, labelled; every picture there; the terminal's summary."""
    page = (demo["folder"] / "report.md").read_text()
    parts = sections(page)
    study, peers, people, live = (parts[h] for h in PARTS)
    assert "p (two-sided)" in study  # the study keeps its tests
    assert "p (two-sided)" not in live and "not a finding" in live
    for image in re.findall(r"\]\(([^)]+\.png)\)", page):  # every picture is there
        assert (demo["folder"] / image).is_file(), image
    assert (demo["folder"] / "report.html").stat().st_size > 0
    lines = demo["out"].strip().splitlines()
    assert lines[-7].startswith("demo: report ")
    assert lines[-6].startswith("the committed study") and "reached the light FS" in lines[-6]
    assert lines[-4].startswith("the peers (") and VALIDATED in lines[-4]
    assert lines[-3].startswith("the study of simulated participants: 7 participants")
    assert lines[-2].startswith("a live run") and "not an effect" in lines[-1]
    for part in range(1, 5):  # each part says how long it took
        assert f"demo, part {part}: done in " in demo["out"]


def test_the_peers_part_is_the_peers_table_from_the_committed_stores(demo):
    """Which method to use: the table of docs/measurements/peers.md, row for row, its
    picture, and the answer it gives: NSGA-II's novelty with fitness and the validated
    final choice nearer than FS."""
    from test_peers_table import page_rows

    peers = sections((demo["folder"] / "report.md").read_text())[PARTS[1]]
    assert "![Every trial of the table" in peers and "(peers/peers.png)" in peers
    assert (demo["folder"] / "peers" / "peers.png").read_bytes().startswith(b"\x89PNG")
    shown = [line for line in peers.splitlines() if line.startswith("| v2")]
    # the page's rows, their arms without the backticks (the demo's Markdown escapes them)
    expected = [
        "| " + " | ".join([*cells[:-1], cells[-1].strip("`")]) + " |" for cells in page_rows()
    ]
    assert [line.replace("\\", "") for line in shown] == expected
    (answer,) = [line for line in peers.splitlines() if line.startswith("- v2-half27, 4 ")]
    assert f"nearer the light: {NSGA2} (2.37 m" in answer and f"; {VALIDATED} (2.27 m" in answer
    (v2,) = [line for line in peers.splitlines() if line.startswith("- v2, against")]
    assert "no row nearer the light" in v2
    assert "Robust at the light" in peers and " 0 of " in peers


def test_the_study_part_is_the_committed_studys_report(demo):
    """What a study with people produces: the report of the committed study of simulated
    participants, its participants, its crowd's agreement and its conditions."""
    people = sections((demo["folder"] / "report.md").read_text())[PARTS[2]]
    for heading in ("Participants", "Agreement within crowds", "Results per condition"):
        assert f"### {heading}" in people, heading
    pseudonyms = set(re.findall(r"\| (p-[0-9a-f]{8}) \|", people))
    assert len(pseudonyms) == 7
    for condition in ("ppl-mlp", "fs-ppl-mlp", "crowd-fs-ppl-mlp"):
        assert f"| {condition} |" in people, condition
    assert "SIMULATED" not in people  # the completion code stays in the store


def test_without_the_committed_results_the_page_is_the_live_run(demo, capsys):
    """No committed stores (another folder): the page holds the live run, and says what
    it leaves out."""
    out, nowhere = demo["root"] / "alone", demo["root"] / "nowhere"
    with pytest.MonkeyPatch.context() as patch:
        import prefevo.run.experiment as experiment

        patch.setattr(experiment, "preset", lambda name: experiment.experiment_from_dict(TINY))
        code = main(
            [
                "demo",
                "--out",
                str(out),
                "--study",
                str(nowhere / "no.db"),
                "--results",
                str(nowhere),
            ]
        )
    printed = capsys.readouterr().out
    assert code == 0 and "no committed study" in printed
    assert "no peers' stores" in printed and "no committed study of simulated" in printed
    page = (out / "report.md").read_text()
    assert "## Part 1. A live run" in page and "## Part 2." not in page
    assert "the page leaves out which method to use" in page


# --- in Chromium ---------------------------------------------------------------------------

CELLS_OF_PART = """(part) => {
    const start = [...document.querySelectorAll('h2')].find(h => h.textContent.startsWith(part));
    const cells = [];
    for (let e = start.nextElementSibling; e && e.tagName !== 'H2'; e = e.nextElementSibling) {
        e.querySelectorAll('td').forEach(td => cells.push(td.textContent));
    }
    return cells;
}"""
"""The text of every table cell of a part of the page, up to the next part."""


def test_the_demo_page_in_chromium(demo, tmp_path):
    """The page as a reader opens it: its four parts in order, the peers' table and
    picture, the study's participants, every image drawn, no script error."""
    from test_web_browser import CHROMIUM, CHROMIUM_ARGS, IN_CI, SCREENSHOT, _missing

    reason = _missing()
    if reason is not None:
        if IN_CI:
            pytest.fail(f"CI must run the browser test, but {reason}")
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 900})
            page.on("pageerror", lambda error: errors.append(str(error)))
            page.goto((demo["folder"] / "report.html").as_uri())
            page.wait_for_load_state("load")
            headings = page.locator("h2").all_inner_texts()
            found = [next(h for h in headings if h.startswith(part)) for part in PARTS]
            assert [headings.index(h) for h in found] == sorted(headings.index(h) for h in found)
            images = page.evaluate(
                "[...document.images].map(i => [i.getAttribute('src'), i.complete, i.naturalWidth])"
            )
            assert images and all(done and width > 0 for _, done, width in images), images
            assert "peers/peers.png" in [src for src, _, _ in images]
            peers = page.evaluate(CELLS_OF_PART, PARTS[1])
            assert VALIDATED in peers and "peers-v2-half27-k4-cma-mae-validated/fs" in peers
            people = page.evaluate(CELLS_OF_PART, PARTS[2])
            assert len({c for c in people if re.fullmatch(r"p-[0-9a-f]{8}", c)}) == 7
            assert "crowd-fs-ppl-mlp" in people
            shot = tmp_path / "demo-page.png"
            page.screenshot(path=str(shot), full_page=True)
            if SCREENSHOT:
                page.screenshot(path=SCREENSHOT, full_page=True)
        finally:
            browser.close()
    assert errors == []
