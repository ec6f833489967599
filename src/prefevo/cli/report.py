"""The ``plot``, ``report`` and ``export`` commands (registered by :mod:`prefevo.cli`).

Each opens the results database read-only, so it may run while ``prefevo
experiment`` writes to it. A missing or foreign database, an unknown experiment,
an experiment with no finished trials or a missing optional dependency is one
line on stderr and exit code 2. ``report --json`` prints the report's numbers as
JSON instead of writing files (the shape: JSON_SHAPE, docs/analysis.md).
"""

from __future__ import annotations

import argparse
import json
import math
import sqlite3
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from prefevo.cli.argtypes import positive_int
from prefevo.errors import UsageError
from prefevo.store.files import require_output_folder

DEFAULT_REACHED_BELOW = 1.0
"""prefevo.analysis.report.experiment_data.DEFAULT_REACHED_BELOW, repeated so that building
the command line imports none of the analysis modules (test_report checks that the two
agree)."""

JSON_SHAPE = """\
--json prints (null where a value does not exist, e.g. the s.e.m. of one trial):
  {"experiment": NAME, "reached_below": 1.0, "seconds_per_answer": 3.0, "timed_answers": 0,
   "engines": [{"engine": "MuJoCo 4.0.1, numpy 2.4.6, ...", "trials": ..}, ..],
   "mixed_engines": null, "held_out": {"starts": 20, "degrees": 0.5, "computed_under": [..]},
   "conditions": [{"condition": "mlp",
     "variants": {"fs": {"n": .., "mean": .., "sem": .., "reached": ..,
                         "reached_robustly": .., "answers_median": ..,
                         "person_minutes_median": .., "held_out_mean": ..,
                         "held_out_median": .., "held_out_sem": .., "held_out_share": ..},
                  "ppl": {..}, "fs-ppl": {..}, "ppl-oracle": {..}, "fs-ppl-oracle": {..}},
     "outcome": "held-out",
     "tests": [{"a": "fs", "b": "ppl", "p": .., "delta": .., "cliffs_delta": ..}, ..],
     "tests_exact_start": [..]},
    ..]}
n: finished trials; mean, sem: their final best dEnd from the exact start; reached: the
share of them below --reached-below. The held-out outcome: each trial's final best robot
from 20 held-out starts (hips within 0.5 degrees, a seed no search uses): held_out_mean,
_median, _sem of its mean dEnd over them, held_out_share the mean share that ends within
1 m; reached_robustly: the share of trials at the light from 80% of them. Computed once
and stored in the database (--recompute: anew). answers_median: the median answers a
trial asked of its user (null for FS); person_minutes_median: them at seconds_per_answer,
a person's own median over timed_answers web answers of the store, or 3 s where there
are fewer than 20. engines: the engines that made the trials (prefevo engine);
mixed_engines: the line saying they were several, else null. tests: two-sided
Mann-Whitney U of a against b on the held-out outcome (outcome says "exact start" where
it is not computed), with delta = mean(a) - mean(b); tests_exact_start: the same from
the exact start. The oracle's keys appear only where it ran.

A study's store (prefevo study) gets the study's report, and --json prints:
  {"study": NAME, "reached_below": 1.0, "seconds_per_answer": .., "timed_answers": ..,
   "engines": [..], "mixed_engines": null, "held_out": {..},
   "participants": [{"pseudonym": "p-..", "platform_id": .., "condition": .., "trial_id": ..,
     "member": null, "state": "done", "answers": .., "undone": .., "minutes_answering": ..,
     "generations": .., "generations_budget": .., "final_best_d_end": .., "held_out_d_end": ..,
     "rule": "edge_and_end", "rule_agreement": {"judged": .., "agree": .., "share": ..,
       "cant_tell": .., "rule_cant_tell": .., "unknown": ..},
     "crowd_agreement": [{"with": "p-..", "judged": .., "agree": .., "share": ..,
       "cant_tell": .., "other_cant_tell": ..}]}, ..],
   "conditions": [{"condition": .., "variant": .., "user_model": .., "crowd": null,
     "places": .., "participants": .., "states": {"answering": .., "done": .., "left": ..},
     "trials": .., "rule_agreement": {..}, "n": .., "mean": .., ..as a variant above}, ..],
   "outcome": "held-out", "tests": [{"a": CONDITION, "b": CONDITION, ..}],
   "tests_exact_start": [..]}
rule_agreement: the standing answers against the surrogate's rule on the same pairs (eq. 5
for PPL, eq. 8 for FS-PPL): share = agree / judged; can't tell, the rule's ties and pairs no
checkpoint holds (unknown) left out and counted. crowd_agreement: with each other member of
a crowd, on the pairs both answered with a preference (docs/analysis.md)."""


@contextmanager
def open_read_only(path: str, out: str | None = None) -> Iterator[Any]:
    """The store at ``path``, read-only, once the output folder ``out`` (if any) is
    known to be usable; every problem with either becomes a UsageError."""
    if out is not None:
        require_output_folder(out)
    from prefevo.extras import MissingExtraError
    from prefevo.store import Store, StoreError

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
    from prefevo.analysis.report.plots import save_figures

    with open_read_only(args.database, args.out) as store:
        written = save_figures(store, args.out, args.experiment)
    for files in written:
        counts = ", ".join(f"{k} n={v}" for k, v in files.counts.items())
        shown = " and ".join(str(p) for p in files.paths.values())
        extra = f"; {files.unfinished} unfinished not shown" if files.unfinished else ""
        print(f"wrote {shown} ({counts}{extra})")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    if not math.isfinite(args.reached_below) or args.reached_below <= 0:
        raise UsageError(f"--reached-below must be a positive number, got {args.reached_below}")
    if args.json:
        given = [
            option
            for option, value in (("--out", args.out), ("--paths-trial", args.paths_trial))
            if value is not None
        ]
        if given:
            raise UsageError(
                f"--json writes no files: {' and '.join(given)} cannot be used with it"
            )
        return _report_json(args)
    from prefevo.analysis.report.write import write_report

    # the saver first: it writes what was computed once the reader has closed
    with (
        held_out_saver(args) as (options, saver),
        open_read_only(args.database, args.out or "report") as store,
        robust_count_bar() as bar,
    ):
        if is_study_report(args, store):
            from prefevo.analysis.study.report import write_study_report

            markdown, page = write_study_report(
                store,
                args.out or "report",
                args.experiment,
                reached_below=args.reached_below,
                robust=not args.no_robust,
                on_robust_progress=bar,
                held_out={"recompute": args.recompute, "save": saver},
            )
            print(f"wrote {markdown} and {page}")
            _say_saved(saver)
            return 0
        files = write_report(
            store,
            args.out or "report",
            args.experiment,
            reached_below=args.reached_below,
            pick=args.paths_trial or "median",
            robust=not args.no_robust,
            on_robust_progress=bar,
            held_out=options,
        )
    print(f"wrote {files.markdown} and {files.html}")
    _say_saved(saver)
    if files.pictures_unavailable:
        print(f"robot path pictures unavailable: {files.pictures_unavailable}")
    return 0


@contextmanager
def held_out_saver(args: argparse.Namespace) -> Iterator[tuple[dict[str, Any], Any]]:
    """The held-out outcome's options for ``load`` from ``--recompute`` and ``--every``,
    with a saver that keeps what is computed in the store (:class:`StoreSaver`)."""
    from prefevo.analysis.report.held_out import StoreSaver

    with StoreSaver(args.database) as saver:
        yield {"recompute": args.recompute, "every": args.every, "save": saver}, saver


def _say_saved(saver: Any) -> None:
    if saver.problem is not None:
        print(
            f"held-out outcomes computed but not stored ({saver.problem}): the next "
            "report computes them again"
        )
    elif saver.saved:
        print(f"stored {saver.saved} held-out runs in {saver.path}")


@contextmanager
def robust_count_bar() -> Iterator[Callable[[int, int], None]]:
    """A progress bar on stderr for the held-out outcome's re-simulation."""
    from tqdm import tqdm

    bar: Any = None

    def update(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, unit="robot", desc="held-out starts", leave=False, disable=None)
        bar.n = done
        bar.refresh()

    try:
        yield update
    finally:
        if bar is not None:
            bar.close()


def is_study_report(args: argparse.Namespace, store: Any) -> bool:
    """Whether the report is a study's: the experiment is one (``prefevo study``), or
    ``--study`` asks for it (a UsageError where it is not one); a study's report takes
    neither ``--paths-trial`` nor ``--every``."""
    from prefevo.analysis.report.experiment_data import resolve_experiment
    from prefevo.analysis.study.data import stored_study

    name = resolve_experiment(store, args.experiment)
    if stored_study(store, name) is None:
        if args.study:
            raise UsageError(
                f"--study: experiment {name!r} of {args.database!r} is no study (prefevo "
                "study makes one); leave --study out for its report"
            )
        return False
    given = [
        option
        for option, value in (("--paths-trial", args.paths_trial), ("--every", args.every))
        if value is not None
    ]
    if given:
        raise UsageError(
            f"{' and '.join(given)}: a study's report draws no robot paths and no "
            "held-out curve; leave them out"
        )
    return True


def _report_json(args: argparse.Namespace) -> int:
    """``prefevo report --json``: the report's numbers on stdout, no files."""
    from prefevo.analysis.report.experiment_data import load, report_numbers

    with (
        held_out_saver(args) as (options, saver),
        open_read_only(args.database) as store,
        robust_count_bar() as bar,
    ):
        if is_study_report(args, store):
            from prefevo.analysis.study.as_json import study_numbers
            from prefevo.analysis.study.results import load_study

            study = load_study(
                store,
                args.experiment,
                robust=not args.no_robust,
                on_robust_progress=bar,
                recompute=args.recompute,
                save=saver,
            )
            numbers = study_numbers(study, args.reached_below)
        else:
            data = load(
                store,
                args.experiment,
                robust=not args.no_robust,
                on_robust_progress=bar,
                **options,
            )
            numbers = report_numbers(data, args.reached_below)
    print(json.dumps(numbers, indent=2, allow_nan=False))
    if saver.problem is not None:  # stdout is the JSON: the warning goes to stderr
        sys.stderr.write(f"prefevo report: held-out outcomes not stored ({saver.problem})\n")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from prefevo.analysis.report.experiment_data import resolve_experiment
    from prefevo.analysis.report.export import export_tables
    from prefevo.analysis.report.trial_engines import engine_counts, engines_sentence

    with open_read_only(args.database, args.out) as store:
        written = export_tables(store, args.out, args.format, args.experiment)
        name = None if args.experiment is None else resolve_experiment(store, args.experiment)
        engines = engine_counts(store, store.trials(name))
    unit = "trials" if args.format == "store" else "rows"
    for path, count in written.values():
        print(f"wrote {path} ({count} {unit})")
    print(engines_sentence(engines))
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
        "report",
        help="Markdown and HTML report: figures, tables, tests, failed trials",
        description=(
            "Write report.md, report.html, figures/ and paths/ under --out; or, with "
            "--json, print the tables' numbers as one JSON object and write nothing."
        ),
        epilog=JSON_SHAPE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    report.add_argument("database", metavar="RESULTS.db", help="results database")
    report.add_argument("--experiment", metavar="NAME", help="default: the database's only one")
    report.add_argument("--out", metavar="DIR", help="default: ./report")
    report.add_argument(
        "--reached-below",
        type=float,
        default=DEFAULT_REACHED_BELOW,
        metavar="DISTANCE",
        help="a trial reached the target if its final best dEnd is below this "
        f"(default {DEFAULT_REACHED_BELOW})",
    )
    report.add_argument(
        "--paths-trial",
        choices=["median", "best"],
        help="which finished trial per variant to picture (default: median final dEnd)",
    )
    report.add_argument(
        "--no-robust",
        action="store_true",
        help="leave out the held-out outcome and the robust count (computing them "
        "re-simulates each trial's final best robot from 20 held-out starts, about a "
        "second per 20 trials on two cores, once: they are stored in the database)",
    )
    report.add_argument(
        "--recompute",
        action="store_true",
        help="compute the held-out outcomes anew under this engine, replacing the stored ones",
    )
    report.add_argument(
        "--every",
        type=positive_int,
        metavar="N",
        help="also the held-out Fig. 3 curve: the best robot of every N-th generation "
        "from the held-out starts (needs the population snapshots of a full store, "
        "every 5 generations; a compact store keeps the curve computed before)",
    )
    report.add_argument(
        "--json",
        action="store_true",
        help="print the numbers of the report's tables as JSON on stdout (shape below)",
    )
    report.add_argument(
        "--study",
        action="store_true",
        help="the study's report (prefevo study): per participant and per condition. "
        "A study's experiment gets it without --study; with it, any other is refused",
    )
    report.set_defaults(handler=cmd_report)

    export = commands.add_parser(
        "export",
        help="trials, generations and preferences as CSV or Parquet tables, or a compact store",
    )
    export.add_argument("database", metavar="RESULTS.db", help="results database")
    export.add_argument(
        "--format",
        choices=["csv", "parquet", "store"],
        default="csv",
        help="store: a compact copy of the results store (DIR/NAME.db), without "
        "checkpoints, snapshots or pickled models",
    )
    export.add_argument("--experiment", metavar="NAME", help="default: every experiment")
    export.add_argument("--out", metavar="DIR", default="export", help="default: ./export")
    export.set_defaults(handler=cmd_export)
