"""Pareto dominance, non-dominated sorting and crowding (Deb et al. 2002), pure numpy:
AFPO's objectives (quality and age) and NSGA-II's (prefevo.search.nsga2)."""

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


def pareto_ranks(objectives: np.ndarray) -> np.ndarray:
    """NSGA-II's non-dominated sorting (Deb et al. 2002): each point's front, 0 for the
    non-dominated ones, 1 for those non-dominated once front 0 is set aside, and so on;
    every objective is maximised.

    Args:
        objectives: ``(n, m)`` finite values.

    Returns:
        ``(n,)`` ints.
    """
    points = np.asarray(objectives, dtype=np.float64)
    front = non_dominated(points)  # checks the shape and the values
    ranks = np.full(points.shape[0], -1, dtype=np.int64)
    remaining = np.arange(points.shape[0])
    rank = 0
    while remaining.size:  # a finite set always has a non-dominated point: this ends
        ranks[remaining[front]] = rank
        remaining = remaining[~front]
        front = non_dominated(points[remaining])
        rank += 1
    return ranks


def crowding_distance(objectives: np.ndarray) -> np.ndarray:
    """NSGA-II's crowding distance (Deb et al. 2002) of points ``(n, m)`` of one front:
    per objective, the gap between a point's two neighbours in that objective's order
    over the objective's range, summed; each objective's extremes get infinity."""
    points = np.asarray(objectives, dtype=np.float64)
    n, m = points.shape
    distance = np.zeros(n)
    for column in range(m):
        order = np.argsort(points[:, column], kind="stable")
        values = points[order, column]
        span = values[-1] - values[0]
        distance[order[0]] = distance[order[-1]] = np.inf
        if n > 2 and span > 0.0:
            distance[order[1:-1]] += (values[2:] - values[:-2]) / span
    return distance


def front_crowding(objectives: np.ndarray, ranks: np.ndarray) -> np.ndarray:
    """Each point's crowding distance within its own front (``ranks``: pareto_ranks'),
    ``(n,)``: what NSGA-II's survival and its crowded-comparison tournament read."""
    points = np.asarray(objectives, dtype=np.float64)
    distance = np.zeros(points.shape[0])
    for rank in np.unique(ranks):
        members = np.flatnonzero(ranks == rank)
        distance[members] = crowding_distance(points[members])
    return distance
