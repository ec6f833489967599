"""The commands that run trials: ``trial``, ``experiment`` and ``calibrate`` (registered
by :mod:`prefevo.cli`; ``demo`` is :mod:`prefevo.cli.demo`).

One trial alone (:func:`prefevo.run.lockstep.run_trial`) or stored in a results database
(:mod:`prefevo.run.driver`), a grid of them on local workers or Dask, and a calibration
of a world. The engines are imported inside the handlers, so that ``prefevo --help``
stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from prefevo.cli.argtypes import (
    add_engine_change_flag,
    add_world_options,
    chosen_world,
    non_negative_int,
    positive_int,
    world_fields,
)
from prefevo.errors import UsageError
from prefevo.store.files import require_output_file
from prefevo.vocabulary import (
    COMBINES,
    CONDITIONS,
    OBJECTIVES,
    SEARCHES,
    STOP_RULES,
    STRATEGIES,
    VARIANTS,
)

_EXPERIMENT_HELP = """Run every trial of an experiment grid, in parallel, into a SQLite database.
Interrupted runs resume where they stopped when the same command is given again."""


_CALIBRATE_HELP = """Measure whether a world holds the paper's premise: over seeds, the share of
FS and of oracle FS-PPL trials that reach the light at each budget, how well the user
models learn dEdge from the T/2 sensors, and the shipped controllers' fitness.
Resumable: the same command continues an interrupted calibration."""


# --- trial ----------------------------------------------------------------------------


def _trial_config_from_args(args: argparse.Namespace) -> Any:
    from prefevo.config import trial_config
    from prefevo.task import load_task

    raw: dict[str, Any] = {
        "variant": args.variant,
        "user_model": args.user_model,
        "seed": args.seed,
        "generations": args.generations,
        # --world NAME: its robot and task; --world-file: the candidate's, carried
        **world_fields(args),
    }
    for option in (
        "population",
        "noise",
        "latency",
        "fatigue",
        "query_interval",
        "cpu_seconds",
        "search",
        "objectives",
        "evaluations",
        "stop_after_passes",
        "stop_at_generation",
        "final_choice_starts",
        "fs_ppl_prefers",
    ):
        value = getattr(args, option)
        if value is not None:
            raw[option] = value
    if args.query_strategy is not None:
        raw["query_strategy"] = args.query_strategy
    if args.combine is not None:
        raw["combine"] = args.combine
    if args.stop_rule is not None:
        raw["stop_rule"] = args.stop_rule
    if args.task:
        raw["task"] = load_task(args.task).model_dump()
    return trial_config(raw, source="trial options")


def cmd_trial(args: argparse.Namespace) -> int:
    from prefevo.run.trial_setup import require_extras

    config = _trial_config_from_args(args)
    require_extras(config)
    # opened (or refused) before the bar starts, not after the trial ran
    store = _open_results_store(args.out, args.allow_engine_change) if args.out else None
    progress = None
    if not args.json:
        from tqdm import tqdm

        progress = tqdm(
            total=config.generations, unit="gen", desc=f"{config.variant} seed {config.seed}"
        )

    def on_generation(record: Any) -> None:
        if progress is not None:
            progress.update(1)
            progress.set_postfix(
                best_d_end=f"{record.best_d_end:.2f}",
                prefs=record.preferences,
                user="on" if record.user_active else "off",
            )

    try:
        if store is not None:
            with store:
                summary = _stored_trial(store, args, config, on_generation, progress)
        else:
            from prefevo.run.lockstep import run_trial

            summary = run_trial(config, threads=args.threads, on_generation=on_generation).summary()
    finally:
        if progress is not None:
            progress.close()
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    else:
        stopped = summary["user_stopped_at"]
        print(f"best dEnd in the final population  {summary['best_d_end']:.3f}")
        print(f"best fitness                       {summary['best_fitness']:.4f}")
        print(f"preferences given                  {summary['preferences']}")
        print(f"user stopped at generation         {'never' if stopped is None else stopped}")
        print(f"cpu seconds                        {summary['cpu_seconds']:.1f}")
        if "trial_id" in summary:
            print(f"stored as trial {summary['trial_id']} in {args.out}")
    return 0


def _open_results_store(path: str, allow_engine_change: bool = False) -> Any:
    """The results store at ``path`` to write, or the one-line refusal."""
    from prefevo.store import Store, StoreError

    try:
        return Store(path, allow_engine_change=allow_engine_change)
    except StoreError as error:
        raise UsageError(str(error)) from None


def _stored_trial(
    store: Any, args: argparse.Namespace, config: Any, on_generation: Any, bar: Any
) -> Any:
    """``trial --out``: the experiments' driver on one trial, chunk by chunk, with its
    snapshots; the same command resumes an interrupted one from its checkpoint."""
    from prefevo.run.driver import register_single_trial, run_stored_trial

    trial_id = register_single_trial(store, config, resume=True)
    saved = store.checkpoint(trial_id)
    if bar is not None and saved is not None:
        bar.update(saved[0])  # resumed: these generations are stored already
    summary = run_stored_trial(store, trial_id, threads=args.threads, on_generation=on_generation)
    summary["trial_id"] = trial_id
    return summary


# --- experiment, calibrate and demo ----------------------------------------------------


def _experiment_config(args: argparse.Namespace) -> Any:
    from prefevo.run.experiment import load_experiment, override, preset

    if (args.file is None) == (args.preset is None):
        raise UsageError("give an experiment file or --preset NAME (one of them)")
    config = preset(args.preset) if args.preset else load_experiment(args.file)
    return override(config, trials=args.trials, generations=args.generations, name=args.name)


def cmd_experiment(args: argparse.Namespace) -> int:
    from prefevo.run.driver import ExperimentInterrupted, run_experiment
    from prefevo.run.experiment import grid
    from prefevo.run.trial_setup import require_extras
    from prefevo.store import StoreError

    config = _experiment_config(args)
    for trial in grid(config)[:1]:  # the grid's trials share their search
        require_extras(trial.config)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    workers = args.workers or _default_workers()
    store = _open_results_store(args.out, args.allow_engine_change)
    total = len(grid(config))
    with store:
        bar = None

        def on_progress(progress: Any) -> None:
            nonlocal bar
            if args.quiet:
                return
            if bar is None:
                from tqdm import tqdm

                # the unit is known once the plan is: runs where the budget is runs
                bar = tqdm(total=progress.work_total, unit=progress.unit, desc=config.name)
            show_progress(bar, progress)
            bar.set_postfix(
                done=f"{progress.done}/{total}", running=progress.running, failed=progress.failed
            )
            bar.refresh()

        try:
            progress = run_experiment(
                config,
                store,
                workers=workers,
                scheduler=args.scheduler,
                on_progress=on_progress,
                lockstep=args.lockstep,
            )
        except StoreError as error:
            raise UsageError(str(error)) from None
        except ExperimentInterrupted as error:
            sys.stderr.write(f"prefevo experiment: {error}\n")
            return 1
        finally:
            if bar is not None:
                bar.close()
    print(
        f"experiment {config.name!r}: {progress.done}/{total} trials done, "
        f"{progress.failed} failed; results in {args.out}"
    )
    return 1 if progress.failed else 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from prefevo.analysis.report.calibration import format_table, measure
    from prefevo.run.calibrate import CalibrationPlan, run_calibration

    world = chosen_world(args)
    plan = CalibrationPlan(
        world=world,
        seeds=args.seeds,
        budgets=tuple(sorted(set(args.budgets))),
        seed=args.seed,
        learned=args.learned,
        bound=args.bound,
        trial={} if args.combine is None else {"combine": args.combine},
    )
    plan.experiments()  # validates the grids before anything is written
    if args.json_out:
        require_output_file(args.json_out)
    store = _open_results_store(args.out, args.allow_engine_change)
    with store:
        bars: dict[str, Any] = {}  # one bar per experiment (the bound runs second)

        def on_progress(name: str, progress: Any) -> None:
            if args.quiet:
                return
            if name not in bars:
                from tqdm import tqdm

                for done in bars.values():
                    done.close()
                bars[name] = tqdm(unit=progress.unit, desc=name)
            bar = bars[name]
            bar.total = progress.work_total
            show_progress(bar, progress)
            bar.set_postfix(done=f"{progress.done}/{progress.total_trials}")
            bar.refresh()

        try:
            run_calibration(
                plan, store, workers=args.workers or _default_workers(), on_progress=on_progress
            )
        finally:
            for bar in bars.values():
                bar.close()
        table = measure(plan, store)
    print(format_table(table))
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
        print(f"wrote {args.json_out}")
    return 0


def show_progress(bar: Any, progress: Any) -> None:
    """An experiment's progress on a tqdm bar: work stored (generations, or simulated
    runs where the budget is runs) plus what the workers have computed since (so it
    moves between chunks). The rate and the estimate count only this run's work: what
    a resumed run found stored is the bar's ``initial``, which tqdm leaves out of its
    rate."""
    if bar.initial == 0 and progress.work_at_start:
        bar.initial = bar.last_print_n = progress.work_at_start
    bar.n = progress.work_done + progress.work_live


def _budgets(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"budgets must be generations, e.g. 150,300: {text!r}"
        ) from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"budgets must be positive generations: {text!r}")
    return values


def _default_workers() -> int:
    from prefevo.robot.evaluate import default_threads

    return default_threads()


# --- parser ---------------------------------------------------------------------------


def register(commands: Any) -> None:
    trial = commands.add_parser("trial", help="run one trial of a search variant")
    trial.add_argument("--variant", choices=VARIANTS, required=True)
    trial.add_argument(
        "--user-model",
        choices=CONDITIONS,
        default="mlp",
        help="Fig. 3's mlp, linear or no-compass; oracle: the surrogate's own rule (a bound)",
    )
    add_world_options(trial)
    trial.add_argument("--seed", type=int, required=True)
    # Numbers are checked by TrialConfig, which lists every problem together.
    trial.add_argument("--generations", type=int, default=300)
    trial.add_argument("--cpu-seconds", type=float, help="also stop after this CPU time")
    trial.add_argument("--population", type=int)
    trial.add_argument("--query-interval", type=int)
    trial.add_argument("--query-strategy", choices=STRATEGIES)
    trial.add_argument("--combine", choices=COMBINES, help="FS-PPL's quality")
    trial.add_argument("--stop-rule", choices=STOP_RULES, help="FS-PPL user's stop")
    trial.add_argument(
        "--stop-after-passes",
        type=int,
        metavar="N",
        help="FS-PPL user stops after N looks in a row past the barrier (paper: 1)",
    )
    trial.add_argument(
        "--final-choice-starts",
        type=int,
        metavar="K",
        help="choose the final robot by K validation starts (default 0: the least stored dEnd)",
    )
    trial.add_argument(
        "--stop-at-generation",
        type=int,
        metavar="G",
        help="FS-PPL user stops at generation G whatever it saw (an instrument; default: "
        "its stop rule alone)",
    )
    trial.add_argument(
        "--fs-ppl-prefers",
        choices=("edge", "edge_and_end"),
        help="FS-PPL user's criterion: eq. 8's edge (paper) or eq. 5's edge_and_end",
    )
    trial.add_argument("--search", choices=SEARCHES, help="the search (default: the paper's afpo)")
    trial.add_argument(
        "--objectives",
        type=lambda text: text.split(","),
        metavar="A,B",
        help=f"AFPO's objectives beside age (NSGA-II's: two at least), of {', '.join(OBJECTIVES)} "
        "(default: quality)",
    )
    trial.add_argument("--evaluations", type=int, help="also stop after this many runs")
    trial.add_argument("--noise", type=float, help="surrogate: chance of the worse answer")
    trial.add_argument("--latency", type=int, help="surrogate: iterations per answer")
    trial.add_argument("--fatigue", type=float, help="surrogate: extra iterations per answer")
    trial.add_argument("--threads", type=positive_int, default=1, help="simulation threads")
    trial.add_argument("--task", help="task TOML file, in place of the world's task")
    trial.add_argument("--out", metavar="RESULTS.db", help="store the trial in this database")
    trial.add_argument("--json", action="store_true", help="print one JSON object, no bar")
    add_engine_change_flag(trial)
    trial.set_defaults(handler=cmd_trial)

    experiment = commands.add_parser(
        "experiment", help="run (or resume) a grid of trials", description=_EXPERIMENT_HELP
    )
    experiment.add_argument("file", nargs="?", help="experiment TOML file")
    experiment.add_argument("--preset", help="a shipped experiment: paper or demo")
    experiment.add_argument("--trials", type=int, help="replicates per variant and condition")
    experiment.add_argument("--generations", type=int, help="generations per trial")
    experiment.add_argument("--name", help="experiment name in the database")
    experiment.add_argument("--workers", type=int, help="local worker processes (default: cores)")
    experiment.add_argument(
        "--scheduler", metavar="ADDRESS", help="Dask scheduler, tcp://host:8786"
    )
    experiment.add_argument(
        "--lockstep",
        type=positive_int,
        help="trials a worker steps together, their robots simulated in one batch "
        "(default: enough to keep every worker busy, at most 16); results do not depend on it",
    )
    experiment.add_argument("--out", default="results.db", help="results database")
    experiment.add_argument("--quiet", action="store_true", help="no progress bar")
    add_engine_change_flag(experiment)
    experiment.set_defaults(handler=cmd_experiment)

    calibrate = commands.add_parser(
        "calibrate",
        help="does a world hold the paper's premise? FS and oracle FS-PPL over seeds",
        description=_CALIBRATE_HELP,
    )
    add_world_options(calibrate)
    calibrate.add_argument("--seeds", type=positive_int, default=10, help="trials per arm")
    calibrate.add_argument(
        "--budgets", type=_budgets, default=[150, 300], help="generations, e.g. 150,300,1000"
    )
    calibrate.add_argument("--seed", type=non_negative_int, default=2026, help="experiment seed")
    calibrate.add_argument(
        "--learned",
        action="store_true",
        help="also FS-PPL with the paper's learned model (experiment NAME-learned)",
    )
    calibrate.add_argument(
        "--bound",
        action="store_true",
        help="also PPL with the oracle: the search guided by eq. 5 known exactly",
    )
    calibrate.add_argument(
        "--combine", choices=COMBINES, help="FS-PPL's quality (default: the trial's, product)"
    )
    calibrate.add_argument("--workers", type=positive_int, help="local worker processes")
    calibrate.add_argument("--out", default="calibration.db", help="results database")
    calibrate.add_argument("--json", dest="json_out", metavar="FILE", help="write the table")
    calibrate.add_argument("--quiet", action="store_true", help="no progress bar")
    add_engine_change_flag(calibrate)
    calibrate.set_defaults(handler=cmd_calibrate)
