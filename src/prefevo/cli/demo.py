"""The ``demo`` command: the committed results, then the demo preset run live.

The committed results come first, each read from the stores in ``results/``: the
paper's study (the Fig. 3 grid), which method to use (the peers' held-out table and its
picture) and what a study with people produces (a study of simulated participants and
its report). Then the demo preset runs live, on one page with them
(:mod:`prefevo.analysis.report.demo_page`). Each part prints how long it took.

Registered by :mod:`prefevo.cli`; the engines are imported inside the handler, so
that ``prefevo --help`` stays fast.
"""

from __future__ import annotations

import argparse
import os
import sqlite3
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from prefevo.cli import main
from prefevo.store.files import require_output_folder

if TYPE_CHECKING:
    from prefevo.analysis.report.demo_page import DemoPart

DEMO_HELD_OUT_EVERY = 25
"""Generations between the points of the live run's held-out curve."""
SIMULATED_STUDY = Path("study") / "simulated.db"
"""The committed study of simulated participants, under ``--results``."""


def cpu_seconds() -> float:
    """The processor time of this process and of its children that have ended (the
    live run's workers), user and system: what a part costs on a busy machine, where
    its wall time says as much about the others."""
    spent = os.times()
    return spent.user + spent.system + spent.children_user + spent.children_system


class Parts:
    """The page's parts so far, the terminal's summary and the committed parts missing."""

    def __init__(self) -> None:
        self.parts: list[DemoPart] = []
        self.summaries: list[str] = []
        self.missing: list[str] = []
        self._started = time.monotonic()
        self._cpu = cpu_seconds()

    def begin(self, what: str) -> None:
        self._started, self._cpu = time.monotonic(), cpu_seconds()
        print(f"demo, part {len(self.parts) + 1}: {what}", flush=True)

    def add(self, part: DemoPart, summary: list[str]) -> None:
        self.parts.append(part)
        self.summaries += summary
        seconds = time.monotonic() - self._started
        cpu = cpu_seconds() - self._cpu
        print(
            f"demo, part {len(self.parts)}: done in {seconds:.0f} s "
            f"({cpu:.0f} s of CPU, its worker processes' too)",
            flush=True,
        )

    def lack(self, line: str) -> None:
        print(f"demo: {line}", flush=True)
        self.missing.append(line)


def cmd_demo(args: argparse.Namespace) -> int:
    """The committed results (seconds), then the demo preset run live (resumable), on
    one page: the committed parts first, the live run labelled as the machinery at work."""
    out = Path(args.out)
    require_output_folder(out)
    parts = Parts()
    paper_study(Path(args.study), out, parts)
    results = Path(args.results)
    peers(results, out, parts)
    simulated_study(results / SIMULATED_STUDY, parts)
    code = live_run(out, parts)
    if code not in (0, 1):  # 1: some trial failed; the report shows which
        return code
    from prefevo.analysis.report.demo_page import write_demo_page

    _, page = write_demo_page(parts.parts, out, parts.missing)
    print(f"demo: report {page}")
    for line in parts.summaries:
        print(line)
    return code


def paper_study(study: Path, out: Path, parts: Parts) -> None:
    """The committed Fig. 3 grid's report, where ``study`` is a file."""
    if not study.is_file():
        parts.lack(
            f"no committed study at {study} (run from the repository's root, or give "
            "--study RESULTS.db): the page leaves out the paper's study"
        )
        return
    from prefevo.analysis.report.demo_page import DemoPart, premise_test, summary_lines
    from prefevo.analysis.report.write import render_report
    from prefevo.cli.report import open_read_only, robust_count_bar

    parts.begin(f"the committed study's report, from {study}")
    with open_read_only(str(study)) as store, robust_count_bar() as bar:
        rendered = render_report(store, out / "study", page_dir=out, on_robust_progress=bar)
    part = DemoPart.of_report(
        f"the committed study ({study}, experiment {rendered.data.name})",
        "the project's result, 20 trials per cell; see docs/findings.md for what it "
        "means and docs/robustness.md for the robust count.",
        rendered,
    )
    test = premise_test(rendered.data)
    parts.add(
        part,
        summary_lines(
            part, "  " + (test + "; " if test else "") + "the result: see docs/findings.md"
        ),
    )


def peers(results: Path, out: Path, parts: Parts) -> None:
    """Which method to use: the peers' held-out table and picture, from the committed
    compact stores under ``results`` (those there are)."""
    from prefevo.analysis.report.demo_page import DemoPart
    from prefevo.analysis.report.peers import (
        committed_stores,
        draw,
        load_arms,
        nearer_line,
        peers_document,
        table_rows,
    )
    from prefevo.errors import UsageError
    from prefevo.store import StoreError

    stores = [path for path in committed_stores(results) if path.is_file()]
    if not stores:
        parts.lack(
            f"no peers' stores under {results} (results/peers/*.db; give --results DIR): "
            "the page leaves out which method to use"
        )
        return
    parts.begin(f"which method to use: the peers' table, from {len(stores)} stores in {results}")
    try:
        rows = table_rows(load_arms(stores))
    except (StoreError, sqlite3.Error) as error:
        raise UsageError(f"the peers' stores under {results}: {error}") from None
    if not rows:
        parts.lack(f"the stores under {results} hold no row of the peers' table")
        return
    folder = out / "peers"
    folder.mkdir(parents=True, exist_ok=True)
    draw(rows, folder / "peers.png")
    part = DemoPart(
        "which method to use: the peers, held-out",
        "the field's answers to deception against fitness alone, from the committed "
        "compact stores (docs/measurements/peers.md).",
        peers_document(rows, "peers/peers.png"),
    )
    trials = sum(r["n"] for r in rows)
    parts.add(part, [f"the peers ({len(rows)} rows, {trials} trials): {nearer_line(rows)}"])


def simulated_study(store_path: Path, parts: Parts) -> None:
    """What a study with people produces: the committed study of simulated
    participants and its report, where ``store_path`` is a file."""
    if not store_path.is_file():
        parts.lack(
            f"no committed study of simulated participants at {store_path} (give "
            "--results DIR): the page leaves out what a study with people produces"
        )
        return
    from prefevo.analysis.report.demo_page import DemoPart
    from prefevo.analysis.study.report import study_document
    from prefevo.analysis.study.results import load_study
    from prefevo.cli.report import open_read_only, robust_count_bar

    parts.begin(f"what a study with people produces: the study in {store_path}")
    with open_read_only(str(store_path)) as store, robust_count_bar() as bar:
        study = load_study(store, on_robust_progress=bar)
        document = study_document(store, study)
    conditions = len(study.study.conditions)
    answers = sum(p.answers for p in study.participants)
    part = DemoPart(
        f"what a study with people produces ({store_path}, study {study.study.name})",
        "a study of simulated participants, a crowd among them, run through prefevo study "
        "as people take part (scripts/simulated_study.py; docs/study.md): its report, "
        "not a finding about people. The store is compact: the agreement with the "
        "surrogate's rule needs the trials' checkpoints, which it does not keep, and "
        "docs/study.md gives it from the full store.",
        document,
    )
    parts.add(
        part,
        [
            f"the study of simulated participants: {len(study.participants)} participants "
            f"in {conditions} conditions, {answers} answers; its report: the page"
        ],
    )


def live_run(out: Path, parts: Parts) -> int:
    """The demo preset, run here (resumable), and its report; the experiment's code."""
    from prefevo.analysis.report.demo_page import DemoPart, summary_lines
    from prefevo.analysis.report.held_out import StoreSaver
    from prefevo.analysis.report.write import render_report
    from prefevo.cli.report import open_read_only, robust_count_bar

    parts.begin("a live run of the demo preset on this machine")
    db = out / "demo.db"
    started = time.monotonic()
    code = main(["experiment", "--preset", "demo", "--out", str(db)])
    if code not in (0, 1):
        return code
    minutes = (time.monotonic() - started) / 60
    print(f"demo: the live run's trials took {minutes:.1f} minutes; now its report", flush=True)
    # the live run keeps its snapshots: its held-out curve, every 25 generations, is drawn
    with StoreSaver(db) as saver, open_read_only(str(db)) as store, robust_count_bar() as bar:
        live = render_report(
            store,
            out / "live",
            page_dir=out,
            on_robust_progress=bar,
            compare_variants=False,
            held_out={"every": DEMO_HELD_OUT_EVERY, "save": saver},
        )
    part = DemoPart.of_report(
        "a live run on this machine",
        f"the machinery at work (progress, the resumable store {db}, the report); "
        "four trials per cell are too few to compare variants, so its tables leave out "
        "the tests.",
        live,
    )
    parts.add(
        part,
        summary_lines(
            part,
            f"  {minutes:.1f} minutes here, store {db}; four replicates show the machinery, "
            "not an effect",
        ),
    )
    return code


def register(commands: Any) -> None:
    demo = commands.add_parser(
        "demo", help="the committed results, then a small experiment run here, on one page"
    )
    demo.add_argument("--out", default="demo", help="folder for the database and figures")
    demo.add_argument(
        "--study",
        default="results/replication.db",
        metavar="RESULTS.db",
        help="the committed study whose report comes first (default: %(default)s)",
    )
    demo.add_argument(
        "--results",
        default="results",
        metavar="DIR",
        help="the committed stores the peers' table (DIR/peers/, DIR/replication.db, "
        "DIR/search-k4/fs.db) and the study of simulated participants "
        f"(DIR/{SIMULATED_STUDY.as_posix()}) are read from (default: %(default)s)",
    )
    demo.set_defaults(handler=cmd_demo)
