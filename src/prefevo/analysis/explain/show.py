"""The top-down picture of a trial's robots, like the paper's Fig. 1 (``prefevo show``).

:func:`save_paths_figure` re-simulates a stored population (the final one, or a
snapshot) and draws, seen from above, the barrier, the target light, the start, the
edge point of eq. 6 and the torso paths of the best policies (smallest dEnd, eq. 7),
with the robot's position at T/2 and at T marked. The best robot's body is drawn
at both instants with its back-left leg (photosensor s5) darkened, as the paper
circles that leg in Fig. 1b when it reads Table 1 (section 4.1).

Simulations are deterministic, so a figure of the final population shows exactly
the paths the trial's stored ``final_d_end`` came from. The video of ``show
--video`` is :mod:`prefevo.analysis.explain.video`; loading and re-simulating a population
is :mod:`prefevo.analysis.explain.population`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from prefevo.analysis.explain.population import Population, population_at, simulate_population
from prefevo.analysis.explain.video import available_gl_backend
from prefevo.errors import UsageError
from prefevo.robot.evaluate import Behaviors
from prefevo.store import Store

__all__ = [
    "FIGURE_DPI",
    "FIGURE_INCHES",
    "PATHS_FIGURE_PIXELS",
    "available_gl_backend",  # re-exported: prefevo's tests find the backend here
    "draw_paths",
    "population_at",  # re-exported: ``prefevo model --trial`` loads its population here
    "save_paths_figure",
]

#: Size of the paths figure in inches (the legend sits right of the map) and its resolution.
FIGURE_INCHES = (11.0, 8.0)
FIGURE_DPI = 100
PATHS_FIGURE_PIXELS = (int(FIGURE_INCHES[0] * FIGURE_DPI), int(FIGURE_INCHES[1] * FIGURE_DPI))
"""(width, height) in pixels of every figure :func:`save_paths_figure` writes."""

#: Bodies in a pose array (``Behaviors.poses``): torso, then the legs in
#: prefevo.robot.parameters.LEG_NAMES order (front_left, front_right, back_right, back_left).
_BACK_LEFT = 4


def _require_matplotlib() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise UsageError("figures need matplotlib: pip install 'prefevo[plot]'") from None
    return matplotlib


def _body_outline(frame: np.ndarray) -> np.ndarray:
    """The torso as the polygon through its four leg hips, ``(5, 7) -> (4, 2)``."""
    return frame[1:, :2]


def draw_paths(
    ax: Any,
    population: Population,
    behaviors: Behaviors,
    best: int = 3,
) -> None:
    """Draw the Fig. 1-style top-down picture of ``behaviors`` on a matplotlib Axes."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon, Rectangle

    task = population.config.task
    assert behaviors.poses is not None and behaviors.pose_every is not None
    poses = behaviors.poses  # (n, frames, 5, 7)
    order = np.argsort(behaviors.d_end, kind="stable")
    shown = order[: max(1, min(best, len(order)))]
    rest = order[len(shown) :]
    half_frame = task.half_step // behaviors.pose_every

    for i, box in enumerate(task.obstacles):
        (x0, x1), (y0, y1) = box.x_range, box.y_range
        ax.add_patch(
            Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                facecolor="0.55",
                edgecolor="0.3",
                label="barrier" if i == 0 else None,
                zorder=2,
            )
        )
    for j, index in enumerate(rest):
        ax.plot(
            poses[index, :, 0, 0],
            poses[index, :, 0, 1],
            color="0.7",
            linewidth=0.8,
            zorder=1,
            label="other policies of the population" if j == 0 else None,
        )
    colors = ["tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive"]
    for rank, index in enumerate(shown):
        color = colors[rank % len(colors)]
        ax.plot(
            poses[index, :, 0, 0],
            poses[index, :, 0, 1],
            color=color,
            linewidth=2.2 if rank == 0 else 1.5,
            zorder=4,
            label=f"best #{rank + 1}: dEnd {behaviors.d_end[index]:.2f}, "
            f"dEdge {behaviors.d_edge[index]:.2f}",
        )
        hx, hy = behaviors.position_half[index]
        ex, ey = behaviors.position_end[index]
        ax.plot(hx, hy, "o", color=color, markeredgecolor="k", markersize=8, zorder=6)
        ax.plot(ex, ey, "s", color=color, markeredgecolor="k", markersize=8, zorder=6)
    # The best robot's body at T/2 and at T; its back-left leg carries s5 (section 4.1).
    top = shown[0]
    for frame_index in (half_frame, poses.shape[1] - 1):
        frame = poses[top, frame_index]
        ax.add_patch(
            Polygon(
                _body_outline(frame),
                closed=True,
                facecolor="none",
                edgecolor="k",
                linewidth=1.2,
                zorder=7,
            )
        )
        ax.plot(*frame[_BACK_LEFT, :2], "o", color="k", markersize=4, zorder=8)

    sx, sy = task.start
    tx, ty = task.target
    px, py = task.edge_point
    ax.plot(sx, sy, "^", color="tab:green", markeredgecolor="k", markersize=11, zorder=9)
    ax.plot(tx, ty, "*", color="gold", markeredgecolor="k", markersize=18, zorder=9)
    ax.plot(px, py, "X", color="tab:red", markeredgecolor="k", markersize=11, zorder=9)

    handles, labels = ax.get_legend_handles_labels()
    extra = [
        (Line2D([], [], marker="^", ls="", color="tab:green", mec="k", ms=9), "start"),
        (Line2D([], [], marker="*", ls="", color="gold", mec="k", ms=13), "target (light)"),
        (
            Line2D([], [], marker="X", ls="", color="tab:red", mec="k", ms=9),
            "edge point (eq. 6)",
        ),
        (Line2D([], [], marker="o", ls="", color="w", mec="k", ms=8), "position at T/2"),
        (Line2D([], [], marker="s", ls="", color="w", mec="k", ms=8), "position at T"),
        (
            Line2D([], [], marker="o", ls="-", color="k", lw=1.2, ms=4),
            "best robot's body at T/2 and T;\ndot: its back-left leg (s5)",
        ),
    ]
    for handle, label in extra:
        handles.append(handle)
        labels.append(label)
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8.5)

    xs: list[np.ndarray] = [poses[..., 0, 0].ravel(), np.array([sx, tx, px])]
    ys: list[np.ndarray] = [poses[..., 0, 1].ravel(), np.array([sy, ty, py])]
    for box in task.obstacles:
        xs.append(np.array(box.x_range))
        ys.append(np.array(box.y_range))
    all_x, all_y = np.concatenate(xs), np.concatenate(ys)
    cx, cy = (all_x.max() + all_x.min()) / 2, (all_y.max() + all_y.min()) / 2
    half = max(all_x.max() - all_x.min(), all_y.max() - all_y.min()) / 2 + 1.0
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal")
    ax.grid(True, color="0.92", zorder=0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{population.label}\npaths of the best policies seen from above (T = {task.steps})",
        fontsize=10,
    )


def save_paths_figure(
    store: Store,
    trial_id: int,
    path: Path,
    generation: int | None = None,
    *,
    best: int = 3,
    threads: int | None = None,
) -> Path:
    """Write a PNG of the trial's robots seen from above, like the paper's Fig. 1.

    Re-simulates the final population (``generation`` None) or the snapshot at
    ``generation`` and draws the barrier, target, start, edge point and the paths of
    the ``best`` policies with the smallest dEnd (eq. 7), with their positions at
    T/2 and T. Works for FS, PPL and FS-PPL trials alike. The image is
    :data:`PATHS_FIGURE_PIXELS` in size. Returns ``path``.

    Raises StoreError for an unknown trial, an unfinished one (generation None) or a
    generation without a snapshot; UsageError when matplotlib is not installed.
    """
    _require_matplotlib()
    from matplotlib.figure import Figure

    population = population_at(store, trial_id, generation)
    behaviors = simulate_population(population, threads=threads)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # constrained layout keeps the legend right of the map inside the picture
    figure = Figure(figsize=FIGURE_INCHES, dpi=FIGURE_DPI, layout="constrained")
    ax = figure.add_subplot()
    draw_paths(ax, population, behaviors, best=best)
    figure.savefig(path, format="png", dpi=FIGURE_DPI)
    return path
