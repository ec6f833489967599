"""Pictures of robot paths for the report: one finished trial per cell (issue 6).

Which trial stands for a cell is chosen by its final distance (the median, or the
best) and ties by trial id, so that a report written again pictures the same trials.
Drawing needs :mod:`prefevo.analysis.explain.show` (MuJoCo and matplotlib); where it cannot
be imported, or one picture fails, the report says so instead of failing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from prefevo.analysis.report.experiment_cells import Cell, ExperimentData
from prefevo.store import TrialRow

if TYPE_CHECKING:
    from prefevo.store import Store

PICKS = ("median", "best")


# --- pictures of robot paths (issue 6) -------------------------------------------------


def pick_trial(cell: Cell, pick: str = "median") -> tuple[TrialRow, float] | None:
    """The finished trial of a cell to picture: the median (lower median) or the best.

    Ties in final distance go to the lower trial id, so the choice is repeatable.
    """
    if pick not in PICKS:
        raise ValueError(f"pick must be one of {PICKS}, got {pick!r}")
    if not cell.done:
        return None
    order = sorted(range(len(cell.done)), key=lambda i: (cell.finals[i], cell.done[i].id))
    index = order[0] if pick == "best" else order[(len(order) - 1) // 2]
    return cell.done[index], float(cell.finals[index])


@dataclass(frozen=True)
class Picture:
    cell: Cell
    trial: TrialRow
    final: float
    path: Path | None
    problem: str | None


def path_pictures(
    store: Store, data: ExperimentData, out_dir: Path, pick: str
) -> tuple[list[Picture], str | None]:
    """Draw one trial's robot paths per cell; returns them, or why they are unavailable."""
    try:
        from prefevo.analysis.explain.show import save_paths_figure
    except ImportError as error:
        return [], f"prefevo.analysis.explain.show cannot be imported ({error})"
    pictures = []
    for cell in data.all_cells():
        chosen = pick_trial(cell, pick)
        if chosen is None:
            continue
        row, final = chosen
        target = out_dir / f"paths-{cell.variant}-{cell.condition or 'all'}-trial{row.id}.png"
        try:
            path: Path | None = Path(save_paths_figure(store, row.id, target))
            problem = None
        except Exception as error:  # another module's failure must not lose the report
            path, problem = None, f"{type(error).__name__}: {error}"
        pictures.append(Picture(cell, row, final, path, problem))
    drawn = {picture.path.name for picture in pictures if picture.path is not None}
    for earlier in out_dir.glob("paths-*-trial*.png"):
        if earlier.name not in drawn:  # an earlier report's median trial: the page shows it no more
            earlier.unlink()
    return pictures, None
