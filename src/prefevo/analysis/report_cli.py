"""The ``plot``, ``report`` and ``export`` commands (registered by :mod:`prefevo.cli`).

Each opens the results database read-only, so it may run while ``prefevo
experiment`` writes to it. A missing or foreign database, an unknown experiment,
an experiment with no finished trials or a missing optional dependency is one
line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from prefevo.errors import UsageError


@contextmanager
def _open_store(path: str) -> Iterator[Any]:
    """The store at ``path``, read-only; every problem with it becomes a UsageError."""
    from prefevo.analysis.stats import MissingExtraError
    from prefevo.store import Store, StoreError

    if Path(path).is_dir():
        raise UsageError(f"{path!r} is a folder, not a results database")
    try:
        store = Store(path, readonly=True)
    except (StoreError, sqlite3.Error) as error:
        raise UsageError(str(error)) from None
    try:
        yield store
    except (StoreError, MissingExtraError) as error:
        raise UsageError(str(error)) from None
    except sqlite3.Error as error:
        raise UsageError(f"cannot read {path!r}: {error}") from None
    except OSError as error:  # an --out folder that cannot be made or written
        raise UsageError(f"cannot write: {error}") from None
    finally:
        store.close()


def cmd_plot(args: argparse.Namespace) -> int:
    from prefevo.analysis.plots import save_figures

    with _open_store(args.database) as store:
        written = save_figures(store, args.out, args.experiment)
    for files in written:
        counts = ", ".join(f"{k} n={v}" for k, v in files.counts.items())
        shown = " and ".join(str(p) for p in files.paths.values())
        extra = f"; {files.unfinished} unfinished not shown" if files.unfinished else ""
        print(f"wrote {shown} ({counts}{extra})")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from prefevo.analysis.report import write_report

    if not math.isfinite(args.reached_below) or args.reached_below <= 0:
        raise UsageError(f"--reached-below must be a positive number, got {args.reached_below}")
    with _open_store(args.database) as store:
        files = write_report(
            store,
            args.out,
            args.experiment,
            reached_below=args.reached_below,
            pick=args.paths_trial,
        )
    print(f"wrote {files.markdown} and {files.html}")
    if files.pictures_unavailable:
        print(f"robot path pictures unavailable: {files.pictures_unavailable}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from prefevo.analysis.export import export_tables

    with _open_store(args.database) as store:
        written = export_tables(store, args.out, args.format, args.experiment)
    for path, count in written.values():
        print(f"wrote {path} ({count} rows)")
    return 0


def register(commands: Any) -> None:
    """Add ``plot``, ``report`` and ``export`` to the ``prefevo`` subcommands."""
    plot = commands.add_parser(
        "plot", help="Fig. 3-style figures (PNG and PDF), one per user-model condition"
    )
    plot.add_argument("database", metavar="RESULTS.db", help="results database")
    plot.add_argument("--experiment", metavar="NAME", help="default: the database's only one")
    plot.add_argument("--out", metavar="DIR", default="figures", help="default: ./figures")
    plot.set_defaults(handler=cmd_plot)

    report = commands.add_parser(
        "report", help="Markdown and HTML report: figures, tables, tests, failed trials"
    )
    report.add_argument("database", metavar="RESULTS.db", help="results database")
    report.add_argument("--experiment", metavar="NAME", help="default: the database's only one")
    report.add_argument("--out", metavar="DIR", default="report", help="default: ./report")
    report.add_argument(
        "--reached-below",
        type=float,
        default=1.0,
        metavar="DISTANCE",
        help="a trial reached the target if its final best dEnd is below this (default 1.0)",
    )
    report.add_argument(
        "--paths-trial",
        choices=["median", "best"],
        default="median",
        help="which finished trial per variant to picture (default: median final dEnd)",
    )
    report.set_defaults(handler=cmd_report)

    export = commands.add_parser(
        "export", help="trials, generations and preferences as CSV or Parquet tables"
    )
    export.add_argument("database", metavar="RESULTS.db", help="results database")
    export.add_argument("--format", choices=["csv", "parquet"], default="csv")
    export.add_argument("--experiment", metavar="NAME", help="default: every experiment")
    export.add_argument("--out", metavar="DIR", default="export", help="default: ./export")
    export.set_defaults(handler=cmd_export)
