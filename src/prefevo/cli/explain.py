"""``prefevo explain`` and ``prefevo show``: what a trial's user model learned, what its robots did.

Registered by :mod:`prefevo.cli`. Optional dependencies (pyoperon, matplotlib,
imageio) are imported inside the handlers, so the rest of the CLI works without them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from prefevo.cli.argtypes import non_negative_int, positive_float, positive_int
from prefevo.errors import UsageError
from prefevo.store.files import require_output_file, require_output_folder


def _open(path: str) -> Any:
    from prefevo.store import Store, StoreError

    try:
        return Store(path, readonly=True)
    except StoreError as error:
        raise UsageError(str(error)) from None


def cmd_explain(args: argparse.Namespace) -> int:
    from prefevo.analysis.explain import output as explain_output
    from prefevo.analysis.explain import procedure as explain
    from prefevo.analysis.explain import regression
    from prefevo.store import StoreError

    try:
        config = regression.RegressionConfig(
            generations=args.generations,
            population_size=args.population,
            progress_every=min(args.progress_every, args.generations),
            seed=args.seed,
            seconds=args.seconds,
        )
    except ValueError as error:
        raise UsageError(str(error)) from None
    regression.require_pyoperon()
    out = Path(args.out) if args.out else Path(f"explain-trial-{args.trial}")
    require_output_folder(out)  # before the regression, not after it
    store = _open(args.results)
    try:
        explain.load_user_model(store, args.trial)  # fail before the bar starts
    except StoreError as error:
        store.close()
        raise UsageError(str(error)) from None
    progress = None
    if not args.json:
        from tqdm import tqdm

        progress = tqdm(total=args.generations, unit="gen", desc="symbolic regression")

    def on_progress(point: Any) -> None:
        if progress is not None:
            progress.update(point.generation - progress.n)
            progress.set_postfix(best_r2=f"{point.best_r2:.4f}", front=point.front_size)

    try:
        result = explain.explain_trial(
            store, args.trial, policies=args.policies, config=config, on_progress=on_progress
        )
    except StoreError as error:
        raise UsageError(str(error)) from None
    finally:
        if progress is not None:
            progress.close()
        store.close()
    try:
        files = explain_output.save_explanation(result, out)
    except OSError as error:
        raise UsageError(f"cannot write the explanation to {str(out)!r}: {error}") from None
    if args.json:
        payload = {
            "trial": result.trial_id,
            "variant": result.variant,
            "user_model": result.user_model,
            "policies": result.policies,
            "generation_range": list(result.generation_range),
            "names": list(result.names),
            "engine": result.regression.engine,
            "generations": result.regression.generations,
            "deterministic": result.regression.deterministic,
            "front": [
                {"size": m.size, "r2": m.r2, "expression": m.expression, "exact": m.exact}
                for m in result.regression.front
            ],
            "files": {k: str(v) for k, v in files.items()},
        }
        print(json.dumps(payload, sort_keys=True))
    else:
        print(explain_output.describe(result))
        print()
        print(explain_output.format_table(result.regression.front))
        print()
        for path in files.values():
            print(f"wrote {path}")
    return 0


def _say_engine(store: Any, trial_id: int) -> None:
    """``show`` re-simulates the trial: which engine made it, and a warning where this
    one is another (the paths then need not be the ones the search saw)."""
    from prefevo.engine import current_engine, engine_differences, engine_line

    recorded, latest = store.engine_of(trial_id), store.latest_engine_of(trial_id)
    print(f"trial {trial_id} was made under {engine_line(recorded)}")
    if latest != recorded:
        print(f"and went on, by request, under {engine_line(latest)}")
    # replaying stored genomes trains no model: the BLAS kernel does not enter
    changes = engine_differences(latest, current_engine(), learning=False)
    if changes:
        sys.stderr.write(
            f"prefevo show: warning: re-simulated under another engine ({'; '.join(changes)}):"
            " the paths need not be the ones the search saw\n"
        )


def _say_held_out(store: Any, trial_id: int) -> None:
    """A finished trial's outcome where selection never looked, beside its exact start
    (:mod:`prefevo.analysis.report.held_out`; the stored one, else computed here)."""
    from prefevo.analysis.report.held_out import trial_outcomes
    from prefevo.run.robustness import ROBUST_DEGREES, ROBUST_STARTS

    row = store.trial(trial_id)
    outcome = trial_outcomes(store, [row]).get(trial_id)
    if outcome is None:
        return
    final = outcome.final
    reached = round(final.share * ROBUST_STARTS)
    print(
        f"trial {trial_id}'s final best robot from {ROBUST_STARTS} held-out starts (hips "
        f"within {ROBUST_DEGREES:g} degrees): mean dEnd {final.mean_d_end:.3f} m, at the light "
        f"from {reached} of {ROBUST_STARTS}{' (robustly)' if final.robust else ''}; from "
        f"the exact start {row.best_d_end:.3f} m"
    )


def cmd_show(args: argparse.Namespace) -> int:
    from prefevo.analysis.explain import show, video
    from prefevo.store import StoreError

    out = Path(args.out) if args.out else Path(".")
    require_output_folder(out)
    if args.video:
        require_output_file(args.video)
    suffix = "" if args.generation is None else f"-gen{args.generation}"
    store = _open(args.results)
    try:
        figure = show.save_paths_figure(
            store,
            args.trial,
            out / f"trial-{args.trial}{suffix}-paths.png",
            generation=args.generation,
            best=args.best,
        )
        print(f"wrote {figure}")
        _say_engine(store, args.trial)
        _say_held_out(store, args.trial)
        if args.video:
            sys.stdout.flush()
            video_path = video.save_video(
                store, args.trial, Path(args.video), generation=args.generation
            )
            print(f"wrote {video_path}")
    except StoreError as error:
        raise UsageError(str(error)) from None
    finally:
        store.close()
    return 0


def register(commands: Any) -> None:
    """Add ``explain`` and ``show`` to the ``prefevo`` subcommands."""
    explain = commands.add_parser(
        "explain",
        help="symbolic regression of a trial's user model (section 4.1, Table 1)",
        description="Re-run policies from a finished PPL or FS-PPL trial's later generations, "
        "read its user model's output for each and explain it with symbolic regression "
        "(+ - * / only): prints a Table 1-style Pareto front and writes CSVs and figures.",
    )
    explain.add_argument("results", metavar="RESULTS.db", help="results database")
    explain.add_argument("--trial", type=positive_int, required=True, metavar="ID")
    explain.add_argument(
        "--policies", type=positive_int, default=200, help="policies to re-run (paper: 200)"
    )
    explain.add_argument(
        "--generations",
        type=positive_int,
        default=200,
        help="generations of the symbolic regression (the deterministic budget)",
    )
    explain.add_argument(
        "--population", type=positive_int, default=1000, help="symbolic regression population"
    )
    explain.add_argument(
        "--progress-every",
        type=positive_int,
        default=10,
        help="generations between progress records (Fig. 4a)",
    )
    explain.add_argument(
        "--seconds",
        type=positive_float,
        help="also stop after this wall-clock time (the result is then not reproducible)",
    )
    explain.add_argument("--seed", type=non_negative_int, default=0)
    explain.add_argument("--out", metavar="DIR", help="output folder (default explain-trial-ID)")
    explain.add_argument("--json", action="store_true", help="print one JSON object, no bar")
    explain.set_defaults(handler=cmd_explain)

    show = commands.add_parser(
        "show",
        help="top-down picture (Fig. 1) and video of a trial's best policies",
        description="Re-simulate a trial's final population (or the snapshot at --generation) "
        "and draw the paths of its best policies from above, like the paper's Fig. 1.",
    )
    show.add_argument("results", metavar="RESULTS.db", help="results database")
    show.add_argument("--trial", type=positive_int, required=True, metavar="ID")
    show.add_argument(
        "--generation",
        type=non_negative_int,
        help="a stored snapshot's generation (default: the final population)",
    )
    show.add_argument("--best", type=positive_int, default=3, help="paths to highlight")
    show.add_argument("--out", metavar="DIR", help="folder for the PNG (default: here)")
    show.add_argument(
        "--video",
        metavar="FILE.mp4",
        help="also render the best policy with MuJoCo (needs EGL or OSMesa, prefevo[video])",
    )
    show.set_defaults(handler=cmd_show)
