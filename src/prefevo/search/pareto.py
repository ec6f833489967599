"""Pareto dominance for AFPO's two objectives, pure numpy."""

from __future__ import annotations

import numpy as np


def dominates(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether objective vector ``a`` dominates ``b`` (all objectives maximised)."""
    return bool(np.all(a >= b) and np.any(a > b))


def non_dominated(objectives: np.ndarray) -> np.ndarray:
    """Mask of the points no other point dominates; every objective is maximised.

    Args:
        objectives: ``(n, m)`` finite values.

    Returns:
        ``(n,)`` bool; True for members of the first (non-dominated) front.
        Points with equal objective vectors do not dominate each other.
    """
    points = np.asarray(objectives, dtype=np.float64)
    if points.ndim != 2:
        raise ValueError(f"objectives must be (n, m), got shape {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("objectives must be finite")
    # ge[i, j]: point i is >= point j in every objective; gt: > in at least one.
    ge = (points[:, None, :] >= points[None, :, :]).all(axis=2)
    gt = (points[:, None, :] > points[None, :, :]).any(axis=2)
    dominated_by_someone = (ge & gt).any(axis=0)
    return np.asarray(~dominated_by_someone, dtype=bool)


def afpo_objectives(quality: np.ndarray, age: np.ndarray) -> np.ndarray:
    """AFPO's objectives as a maximisation problem: eq. 2 (quality, ``(n,)``, or
    ``(n, m)`` for several quality objectives) and eq. 3 (-age)."""
    return np.column_stack([np.asarray(quality, float), -np.asarray(age, float)])
