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


# Each sensor can write into arrays given with ``out`` (and ``scratch``): the
# simulation loop reads every sensor at every step, and allocating fresh arrays
# there costs more than the arithmetic, as does each extra numpy call. Given or
# not, the operations and their order are the same, so the values are the same
# bit for bit (tests compare them with the plain formulas).


def touch(contact_force: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Binary tactile sensor per foot: 1.0 in contact, else 0.0. ``(n, 4) -> (n, 4)``."""
    if out is None:
        return (contact_force > TOUCH_THRESHOLD).astype(np.float64)
    np.greater(contact_force, TOUCH_THRESHOLD, out=out, casting="unsafe")
    return out


def photo(
    body_xy: np.ndarray,
    light_xy: tuple[float, float] | np.ndarray,
    falloff: float,
    out: np.ndarray | None = None,
    scratch: np.ndarray | None = None,
) -> np.ndarray:
    """Photosensor per body: ``1 / (1 + (d / falloff)^2)``, ``(n, 5, 2) -> (n, 5)``.

    ``d`` is the horizontal distance from the body's centre to the light. The value
    is 1 on the light, 0.5 at ``falloff`` and tends to 0 (darkness) far away, as the
    paper's [0, 1] photosensors. An inverse-square law keeps a usable gradient
    across the whole arena (the five sensors differ by a few hundredths at 6 m),
    which lets a reactive controller steer by comparing them. ``scratch``, if given,
    has ``body_xy``'s shape.
    """
    offset = np.subtract(body_xy, light_xy, out=scratch)  # (dx, dy) per body
    np.multiply(offset, offset, out=offset)
    value = np.add(offset[..., 0], offset[..., 1], out=out)  # dx^2 + dy^2
    np.divide(value, falloff * falloff, out=value)  # (d / falloff)^2
    np.add(1.0, value, out=value)
    np.divide(1.0, value, out=value)
    return value


def compass(
    forward_xy: np.ndarray, out: np.ndarray | None = None, scratch: np.ndarray | None = None
) -> np.ndarray:
    """Compass in [0, 1): 0 facing +y, 0.25 left (-x), 0.5 backward, 0.75 right (+x).

    ``forward_xy`` is the torso's forward axis (its local +y) in the world, ``(n, 2)``;
    the heading is measured counter-clockwise from +y, as the paper's compass
    (0 forward, 0.5 backward, 0.75 facing right). Returns ``(n,)``; ``scratch``, if
    given, has that shape too.
    """
    value = np.negative(forward_xy[:, 0], out=out)
    np.arctan2(value, forward_xy[:, 1], out=value)  # counter-clockwise from +y
    np.divide(value, 2.0 * np.pi, out=value)  # in [-0.5, 0.5]
    # Wrap to [0, 1): the remainder adds 1 to negative values (bit for bit v + 1)
    # and turns -0.0 into 0.0; -tiny + 1 can round to exactly 1, which the multiply
    # by (value < 1) sends to 0, the range being half-open.
    np.remainder(value, 1.0, out=value)
    below_one = np.empty(value.shape) if scratch is None else scratch
    np.less(value, 1.0, out=below_one, casting="unsafe")
    np.multiply(value, below_one, out=value)
    return value
