"""The robot's sensors as named functions of simulator state (section 2.1.1).

All functions are vectorised over robots: arrays have a leading ``n`` axis.
Their results are the controller's inputs and the user model's features, so they
are elementwise numpy expressions whose value for one robot does not depend on
the other robots in the batch (bit-identical results whatever the batch size).
"""

from __future__ import annotations

import numpy as np

N_TOUCH = 4
N_PHOTO = 5
N_INPUTS = N_TOUCH + N_PHOTO + 1  # + compass: the controller's 10 inputs
TOUCH_THRESHOLD = 1e-6
"""Normal force (N) above which a foot's binary tactile sensor reads 1."""


def touch(contact_force: np.ndarray) -> np.ndarray:
    """Binary tactile sensor per foot: 1.0 in contact, else 0.0. ``(n, 4) -> (n, 4)``."""
    return (contact_force > TOUCH_THRESHOLD).astype(np.float64)


def photo(body_xy: np.ndarray, light_xy: tuple[float, float], falloff: float) -> np.ndarray:
    """Photosensor per body: ``1 / (1 + (d / falloff)^2)``, ``(n, 5, 2) -> (n, 5)``.

    ``d`` is the horizontal distance from the body's centre to the light. The value
    is 1 on the light, 0.5 at ``falloff`` and tends to 0 (darkness) far away, as the
    paper's [0, 1] photosensors. An inverse-square law keeps a usable gradient
    across the whole arena (the five sensors differ by a few hundredths at 6 m),
    which lets a reactive controller steer by comparing them.
    """
    dx = body_xy[..., 0] - light_xy[0]
    dy = body_xy[..., 1] - light_xy[1]
    ratio_sq = (dx * dx + dy * dy) / (falloff * falloff)
    return 1.0 / (1.0 + ratio_sq)


def compass(forward_xy: np.ndarray) -> np.ndarray:
    """Compass in [0, 1): 0 facing +y, 0.25 left (-x), 0.5 backward, 0.75 right (+x).

    ``forward_xy`` is the torso's forward axis (its local +y) in the world, ``(n, 2)``;
    the heading is measured counter-clockwise from +y, as the paper's compass
    (0 forward, 0.5 backward, 0.75 facing right). Returns ``(n,)``.
    """
    angle = np.arctan2(-forward_xy[:, 0], forward_xy[:, 1])  # counter-clockwise from +y
    value = angle / (2.0 * np.pi)
    value = np.where(value < 0.0, value + 1.0, value)
    # -0.0 + 1.0 and rounding can give exactly 1.0; the range is half-open.
    return np.where(value >= 1.0, 0.0, value) + 0.0  # + 0.0 turns -0.0 into 0.0
