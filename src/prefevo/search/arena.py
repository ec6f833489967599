"""The arena as a grid of cells over the torso's final (x, y): the map of MAP-Elites
and the yardstick of coverage (how much of the arena a search's robots reached).

Pure numpy: the bounds are given (prefevo.task.Task.arena gives a task's), a point
outside them falls in the nearest border cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Bounds = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class ArenaGrid:
    """``cells[0] x cells[1]`` equal cells over ``bounds`` ((x_low, x_high), (y_low, y_high))."""

    bounds: Bounds
    cells: tuple[int, int] = (20, 20)

    def __post_init__(self) -> None:
        for name, (low, high) in zip("xy", self.bounds, strict=True):
            if not (np.isfinite(low) and np.isfinite(high) and low < high):
                raise ValueError(f"the arena's {name} bounds must be finite with low < high")
        if any(not isinstance(n, int) or n < 1 for n in self.cells):
            raise ValueError(f"cells must be two integers >= 1, got {self.cells!r}")

    @property
    def size(self) -> int:
        return self.cells[0] * self.cells[1]

    def cell_of(self, points: np.ndarray) -> np.ndarray:
        """The flat cell index of each (x, y) of ``points`` ``(n, 2)``, row-major over x."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        index = []
        for axis in range(2):
            low, high = self.bounds[axis]
            n = self.cells[axis]
            scaled = np.floor((points[:, axis] - low) / (high - low) * n)
            index.append(np.clip(np.nan_to_num(scaled, nan=0.0), 0, n - 1).astype(np.int64))
        return index[0] * self.cells[1] + index[1]


class Coverage:
    """The cells any evaluation's final (x, y) reached, accumulated over a trial."""

    def __init__(self, grid: ArenaGrid) -> None:
        self.grid = grid
        self.reached = np.zeros(grid.size, dtype=bool)

    def add(self, end_positions: np.ndarray) -> None:
        self.reached[self.grid.cell_of(end_positions)] = True

    @property
    def cells(self) -> list[int]:
        """The flat indices of the cells reached, in order."""
        return [int(i) for i in np.flatnonzero(self.reached)]
