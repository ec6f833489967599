"""What ``prefevo explain`` writes: a Table 1-style table, CSVs and Fig. 4-style figures.

:func:`save_explanation` writes the front, the regression's data and its progress
as CSVs, and the front (cf. Fig. 4b) and the progress (cf. Fig. 4a) as figures;
:func:`describe` and :func:`format_table` are the text on stdout. matplotlib is an
optional extra (``prefevo[plot]``), imported where a figure is drawn.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from prefevo.analysis.explain.procedure import HALF_NAMES, SENSOR_MEANINGS, Explanation
from prefevo.analysis.explain.regression import FrontModel, ProgressPoint
from prefevo.errors import UsageError


def format_r2(value: float) -> str:
    """r^2 as Table 1 prints it: three digits, tiny values in e-notation, more digits near 1."""
    if 0.999 <= value < 1.0:
        return f"{value:.6f}"
    return f"{value:.3g}" if abs(value) >= 1e-3 or value == 0 else f"{value:.2e}"


def format_table(front: Sequence[FrontModel]) -> str:
    """The front as a text table like Table 1: size, r^2, user model."""
    lines = [f"{'size':>4}  {'r^2':>9}  user model"]
    for model in front:
        lines.append(f"{model.size:>4}  {format_r2(model.r2):>9}  {model.equation}")
    return "\n".join(lines)


def describe(explanation: Explanation) -> str:
    """A heading for the table: which trial, data and search produced it."""
    e = explanation
    reg = e.regression
    kind = e.variant.upper() + (f" ({e.user_model})" if e.user_model else "")
    first, last = e.generation_range
    names = ", ".join(f"{n} {SENSOR_MEANINGS[n]}" for n in HALF_NAMES)
    lines = [
        f"User model of trial {e.trial_id}, {kind}: {e.policies} policies from generations "
        f"{first}..{last}, re-run; o = the model's output.",
        f"Symbolic regression with + - * / ({reg.engine}), {reg.generations} generations, "
        f"{reg.seconds:.0f} s, {'deterministic' if reg.deterministic else 'wall-clock capped'}.",
        f"Inputs at T/2: {names}."
        + (" s7..s12: the same sensors at T." if len(e.names) > 6 else ""),
    ]
    lines.extend(f"Note: {note}." for note in e.notes)
    return "\n".join(lines)


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[object]]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def save_front_csv(front: Sequence[FrontModel], path: Path) -> Path:
    rows = ([m.size, repr(m.r2), m.expression, m.exact] for m in front)
    return _write_csv(path, ["size", "r2", "expression", "exact"], rows)


def save_data_csv(explanation: Explanation, path: Path) -> Path:
    """The regression's data: one row per policy, the inputs s1.. and the output o."""
    rows = (
        [*(repr(float(v)) for v in row), repr(float(o))]
        for row, o in zip(explanation.inputs, explanation.outputs, strict=True)
    )
    return _write_csv(path, [*explanation.names, "o"], rows)


def save_progress_csv(progress: Sequence[ProgressPoint], path: Path) -> Path:
    rows = ([p.generation, f"{p.seconds:.3f}", repr(p.best_r2), p.front_size] for p in progress)
    return _write_csv(path, ["generation", "seconds", "best_r2", "front_size"], rows)


FIGURE_INCHES = (7.0, 5.0)
FIGURE_DPI = 100
FIGURE_PIXELS = (700, 500)
"""(width, height) of the front and progress figures."""


def _figure() -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise UsageError("figures need matplotlib: pip install 'prefevo[plot]'") from None
    return Figure(figsize=FIGURE_INCHES, dpi=FIGURE_DPI)


def _save_png(figure: Any, path: Path) -> Path:
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png", dpi=FIGURE_DPI)
    return path


def save_front_figure(front: Sequence[FrontModel], path: Path, title: str = "") -> Path:
    """Fig. 4b-style: the final front, r^2 against size."""
    figure = _figure()
    ax = figure.add_subplot()
    sizes = [m.size for m in front]
    r2 = [m.r2 for m in front]
    ax.step(sizes, r2, where="post", color="tab:blue", alpha=0.5, label="front (staircase)")
    ax.plot(sizes, r2, "o", color="tab:blue", markeredgecolor="k", label="non-dominated model")
    ax.set_xlabel("size (operators and operands)")
    ax.set_ylabel("r$^2$ (variation of o explained)")
    ax.set_ylim(min(0.0, min(r2, default=0.0)) - 0.02, 1.02)
    ax.grid(True, color="0.9")
    ax.legend(loc="lower right")
    ax.set_title(title or "Pareto front of the symbolic regression (cf. Fig. 4b)", fontsize=10)
    return _save_png(figure, path)


def save_progress_figure(progress: Sequence[ProgressPoint], path: Path, title: str = "") -> Path:
    """Fig. 4a-style: how the most accurate model improved over the search."""
    figure = _figure()
    ax = figure.add_subplot()
    generations = [p.generation for p in progress]
    error = [max(1.0 - p.best_r2, 1e-16) for p in progress]
    ax.semilogy(
        generations, error, "-o", color="tab:red", ms=3, label="1 - r$^2$ of the best model"
    )
    ax.set_xlabel("generation of the symbolic regression")
    ax.set_ylabel("1 - r$^2$ (unexplained variation)")
    ax.grid(True, color="0.9", which="both")
    twin = ax.twinx()
    twin.plot(
        generations,
        [p.front_size for p in progress],
        "--",
        color="tab:gray",
        label="models on the front",
    )
    twin.set_ylabel("models on the front")
    from matplotlib.ticker import MaxNLocator

    twin.yaxis.set_major_locator(MaxNLocator(integer=True))
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="upper right")
    ax.set_title(title or "Progress of the symbolic regression (cf. Fig. 4a)", fontsize=10)
    return _save_png(figure, path)


def save_explanation(explanation: Explanation, directory: Path) -> dict[str, Path]:
    """Write front CSV, data CSV, progress CSV, front and progress figures into ``directory``."""
    directory = Path(directory)
    stem = f"trial-{explanation.trial_id}"
    reg = explanation.regression
    title = f"trial {explanation.trial_id} ({explanation.variant.upper()})"
    return {
        "front_csv": save_front_csv(reg.front, directory / f"{stem}-front.csv"),
        "data_csv": save_data_csv(explanation, directory / f"{stem}-data.csv"),
        "progress_csv": save_progress_csv(reg.progress, directory / f"{stem}-progress.csv"),
        "front_png": save_front_figure(
            reg.front, directory / f"{stem}-front.png", f"Pareto front, {title} (cf. Fig. 4b)"
        ),
        "progress_png": save_progress_figure(
            reg.progress,
            directory / f"{stem}-progress.png",
            f"Symbolic regression progress, {title} (cf. Fig. 4a)",
        ),
    }
