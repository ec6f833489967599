"""The robot's sensors as named functions of simulator state (section 2.1.1).

All functions are vectorised over robots: arrays have a leading ``n`` axis.
Their results are the controller's inputs and the user model's features, so they
are elementwise numpy expressions whose value for one robot does not depend on
the other robots in the batch (bit-identical results whatever the batch size).
"""

from __future__ import annotations

import math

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


def photo_facings(
    rotation: np.ndarray,
    corners: np.ndarray,
    out: np.ndarray | None = None,
    scratch: np.ndarray | None = None,
) -> np.ndarray:
    """Where each photosensor faces in the horizontal plane, ``(n, 2, 2) -> (n, 5, 2)``.

    ``rotation`` is the upper-left 2 x 2 block of the torso's rotation matrix
    (``rotation[:, r, c]``: world axis ``r`` of torso axis ``c``; MuJoCo's row-major
    ``xmat`` elements 0, 1, 3, 4). The torso's sensor faces its forward axis (local
    +y, column 1: what the compass reads); leg ``k``'s faces ``corners[k]`` ``(4, 2)``
    (torso x right, y forward; evaluate gives
    :data:`prefevo.robot.model.PHOTO_LEG_FACINGS`, inward along the torso's diagonals)
    rotated into the world. The vectors are the horizontal parts, not normalised
    (:func:`photo_direction` divides by their length). ``scratch``, if given, is
    ``(n, 4, 2)``.
    """
    n = rotation.shape[0]
    facing = np.empty((n, N_PHOTO, 2)) if out is None else out
    np.copyto(facing[:, 0, :], rotation[:, :, 1])
    legs = facing[:, 1:, :]  # [i, k, r] = R[r, 0] * cx_k + R[r, 1] * cy_k
    np.multiply(rotation[:, None, :, 0], corners[None, :, 0, None], out=legs)
    across = np.multiply(rotation[:, None, :, 1], corners[None, :, 1, None], out=scratch)
    np.add(legs, across, out=legs)
    return facing


def photo_direction(
    body_xy: np.ndarray,
    facing_xy: np.ndarray,
    light_xy: tuple[float, float] | np.ndarray,
    out: np.ndarray | None = None,
    scratch: np.ndarray | None = None,
) -> np.ndarray:
    """A directional photosensor's gain ``(1 + cos a) / 2``, ``(n, 5, 2) x 2 -> (n, 5)``.

    ``a`` is the angle in the horizontal plane between a sensor's facing
    (:func:`photo_facings`) and the direction from its body to the light: the gain is
    1 facing the light, 1/2 side on and 0 facing away, and a directional sensor reads
    :func:`photo` times it. On the light itself (distance 0) the gain is 1; a facing
    with no horizontal part (the torso on its end) counts as side on (cos a = 0).
    ``cos a`` is the dot product over the product of the lengths, clipped to [-1, 1]
    against rounding. ``scratch``, if given, is ``(n, 5, 7)``.
    """
    work = np.empty((*body_xy.shape[:-1], 7)) if scratch is None else scratch
    to_light = np.subtract(light_xy, body_xy, out=work[..., 0:2])
    product = np.multiply(facing_xy, to_light, out=work[..., 2:4])
    dot = np.add(product[..., 0], product[..., 1], out=work[..., 4])
    np.multiply(to_light, to_light, out=to_light)
    distance = np.add(to_light[..., 0], to_light[..., 1], out=work[..., 5])
    np.sqrt(distance, out=distance)
    np.multiply(facing_xy, facing_xy, out=product)
    length = np.add(product[..., 0], product[..., 1], out=work[..., 6])
    np.sqrt(length, out=length)
    np.multiply(length, distance, out=length)  # |facing| |to light|
    cos = np.empty(dot.shape) if out is None else out
    cos.fill(0.0)  # where there is no length to divide by
    np.divide(dot, length, out=cos, where=length > 0.0)
    np.clip(cos, -1.0, 1.0, out=cos)
    gain = np.add(1.0, cos, out=cos)
    np.multiply(gain, 0.5, out=gain)
    np.copyto(gain, 1.0, where=distance == 0.0)
    return gain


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


def rangefinder_geometry(
    angles_deg: tuple[float, ...], torso_half_xy: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """The rays of rangefinders at ``angles_deg`` (counter-clockwise from the torso's
    forward axis): their directions in the torso frame ``(r, 2)`` (x right, y forward,
    unit length), and each ray's distance from the torso's centre to its side
    ``(r,)``, which a reading counts from, so that a robot touching an obstacle reads 1.
    Computed once, in Python's ``math``, for both step loops."""
    half_x, half_y = torso_half_xy
    directions = np.empty((len(angles_deg), 2))
    to_side = np.empty(len(angles_deg))
    for k, angle in enumerate(angles_deg):
        radians = math.radians(angle)
        local_x, local_y = -math.sin(radians), math.cos(radians)
        directions[k] = (local_x, local_y)
        across = half_x / abs(local_x) if local_x != 0.0 else math.inf
        along = half_y / abs(local_y) if local_y != 0.0 else math.inf
        to_side[k] = min(across, along)
    return directions, to_side


def obstacle_slabs(boxes: list[tuple[float, float, float, float, float]]) -> np.ndarray:
    """Obstacles as rangefinders see them, ``(b, 5)`` rows of x low, x high, y low, y
    high and top (each box rests on the floor)."""
    return np.array(boxes, dtype=np.float64).reshape(-1, 5)


def _slab(
    origin: np.ndarray, direction: np.ndarray, low: float, high: float
) -> tuple[np.ndarray, np.ndarray]:
    """Where a ray enters and leaves the slab ``low .. high`` of one axis, in its own
    length: the scalar branches of the compiled step as numpy ``where``s. A ray along
    the slab is inside it everywhere or nowhere."""
    with np.errstate(divide="ignore", invalid="ignore"):
        first = np.divide(np.subtract(low, origin), direction)
        second = np.divide(np.subtract(high, origin), direction)
    ascending = first < second
    enter = np.where(ascending, first, second)
    leave = np.where(ascending, second, first)
    along = direction == 0.0
    inside = (low <= origin) & (origin <= high)
    enter = np.where(along, np.where(inside, -np.inf, np.inf), enter)
    leave = np.where(along, np.where(inside, np.inf, -np.inf), leave)
    return enter, leave


def rangefinders(
    torso_xyz: np.ndarray,
    rotation: np.ndarray,
    directions: np.ndarray,
    to_side: np.ndarray,
    slabs: np.ndarray,
    reach: float,
    height: float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Rangefinder readings, ``(n, 3), (n, 2, 2) -> (n, r)``: each ray in the horizontal
    plane through the torso's centre raised by ``height``, its direction the torso
    frame's ``directions`` turned by ``rotation`` (as :func:`photo_facings`) and
    normalised. A ray sees only the obstacles (``slabs``, :func:`obstacle_slabs`) whose
    top is above it: never the floor, the robot's own legs or the light, however the
    torso pitches. With ``d`` the distance from the torso's side (``to_side``) to the
    nearest box along the ray, a reading is ``clip(1 - d / reach, 0, 1)``: 1 at
    contact, 0 where nothing is within ``reach`` (and for a torso on its end, whose
    ray has no horizontal part). Each operation is the compiled step's, in its order.
    """
    world_x = np.add(
        rotation[:, 0, 0, None] * directions[None, :, 0],
        rotation[:, 0, 1, None] * directions[None, :, 1],
    )
    world_y = np.add(
        rotation[:, 1, 0, None] * directions[None, :, 0],
        rotation[:, 1, 1, None] * directions[None, :, 1],
    )
    length = np.sqrt(world_x * world_x + world_y * world_y)
    has_length = length > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        direction_x, direction_y = world_x / length, world_y / length
    origin_x, origin_y = torso_xyz[:, 0, None], torso_xyz[:, 1, None]
    ray_z = torso_xyz[:, 2] + height
    nearest = np.full(world_x.shape, np.inf)
    for low_x, high_x, low_y, high_y, top in slabs:
        enter_x, leave_x = _slab(origin_x, direction_x, low_x, high_x)
        enter_y, leave_y = _slab(origin_y, direction_y, low_y, high_y)
        enter = np.where(enter_x > enter_y, enter_x, enter_y)
        leave = np.where(leave_x < leave_y, leave_x, leave_y)
        below_top = ((ray_z < top) & (ray_z >= 0.0))[:, None]
        seen = (leave >= enter) & (leave >= 0.0) & below_top & has_length
        hit = np.where(enter > 0.0, enter, 0.0)
        nearest = np.where(seen & (hit < nearest), hit, nearest)
    gap = np.subtract(nearest, to_side[None, :])
    gap = np.where(gap < 0.0, 0.0, gap)
    value = np.subtract(1.0, gap / reach)
    value = np.where(value < 0.0, 0.0, value)
    if out is None:
        return value
    np.copyto(out, value)
    return out
