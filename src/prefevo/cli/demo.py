"""The ``demo`` command: the committed study's report, then the demo preset run live.

Registered by :mod:`prefevo.cli`; the engines are imported inside the handler, so
that ``prefevo --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from prefevo.cli import main
from prefevo.store.files import require_output_folder

DEMO_HELD_OUT_EVERY = 25
"""Generations between the points of the live run's held-out curve."""


def cmd_demo(args: argparse.Namespace) -> int:
    """The committed study's report (seconds), then the demo preset run live (resumable),
    on one page: the study first, the live run labelled as the machinery at work."""
    import time

    from prefevo.analysis.report.demo_page import (
        DemoPart,
        premise_test,
        summary_lines,
        write_demo_page,
    )
    from prefevo.analysis.report.write import render_report
    from prefevo.cli.report import open_read_only, robust_count_bar

    out = Path(args.out)
    require_output_folder(out)
    study = Path(args.study)
    parts: list[DemoPart] = []
    summaries: list[str] = []
    if study.is_file():
        print(f"demo, part 1: the committed study's report, from {study}", flush=True)
        with open_read_only(str(study)) as store, robust_count_bar() as bar:
            rendered = render_report(store, out / "study", page_dir=out, on_robust_progress=bar)
        part = DemoPart(
            f"the committed study ({study}, experiment {rendered.data.name})",
            "the project's result, 20 trials per cell; see docs/findings.md for what it "
            "means and docs/robustness.md for the robust count.",
            rendered,
        )
        parts.append(part)
        test = premise_test(rendered.data)
        summaries += summary_lines(
            part, "  " + (test + "; " if test else "") + "the result: see docs/findings.md"
        )
    else:
        print(
            f"demo: no committed study at {study} (run from the repository's root, or "
            "give --study RESULTS.db): the page shows the live run only",
            flush=True,
        )
    print("demo, part 2: a live run of the demo preset on this machine", flush=True)
    db = out / "demo.db"
    started = time.monotonic()
    code = main(["experiment", "--preset", "demo", "--out", str(db)])
    if code not in (0, 1):  # 1: some trial failed; the report shows which
        return code
    minutes = (time.monotonic() - started) / 60
    from prefevo.analysis.report.held_out import StoreSaver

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
    part = DemoPart(
        "a live run on this machine",
        f"the machinery at work (progress, the resumable store {db}, the report); "
        "four trials per cell are too few to compare variants, so its tables leave out "
        "the tests.",
        live,
    )
    parts.append(part)
    summaries += summary_lines(
        part,
        f"  {minutes:.1f} minutes here, store {db}; four replicates show the machinery, "
        "not an effect",
    )
    _, page = write_demo_page(parts, out)
    print(f"demo: report {page}")
    for line in summaries:
        print(line)
    return code


def register(commands: Any) -> None:
    demo = commands.add_parser("demo", help="a ten-minute experiment, its figures and report")
    demo.add_argument("--out", default="demo", help="folder for the database and figures")
    demo.add_argument(
        "--study",
        default="results/replication.db",
        metavar="RESULTS.db",
        help="the committed study whose report comes first (default: %(default)s)",
    )
    demo.set_defaults(handler=cmd_demo)
