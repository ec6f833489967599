"""The robot's sensors, read from a MuJoCo batch's outputs (section 2.1.1).

:class:`Readout` holds views into a :class:`mujoco.batch.Batch`'s bound arrays, made
once, and writes every sensor of every simulation into a row of controller inputs
(:class:`InputRow`) with the formulas of :mod:`prefevo.robot.sensors`. The
evaluation's step loop, the step-by-step episodes and :func:`sense_at` (robots placed
by hand, for tests and figures) all read the sensors through it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import mujoco.batch
import numpy as np

from prefevo.robot import sensors
from prefevo.robot.model import build_model
from prefevo.robot.parameters import (
    DEFAULT_ROBOT,
    LEG_NAMES,
    PHOTO_BODIES,
    PHOTO_LEG_FACINGS,
    RobotParameters,
)
from prefevo.task import Task


class Readout:
    """The sensors of every simulation of a batch, read from its bound outputs.

    The views into MuJoCo's arrays are made once: the batch refreshes the bound
    arrays in place after every call, and slicing them anew at each step would
    only cost time in the simulation loop.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        batch: mujoco.batch.Batch,
        task: Task,
        robot: RobotParameters = DEFAULT_ROBOT,
        poses: bool = False,
    ) -> None:
        self.light_falloff = task.light_falloff
        self.light = np.asarray(task.target, dtype=np.float64)
        self.directional = robot.photo_directional
        xpos, xmat = batch.bind("xpos"), batch.bind("xmat")
        # the batch copies every bound output after each call: orientations only
        # for replays
        self.xquat = batch.bind("xquat") if poses else None
        self.xpos, self.xmat = xpos, xmat
        self.sensordata = batch.bind("sensordata")
        self.photo_bodies = _consecutive([model.body(name).id for name in PHOTO_BODIES])
        self.torso = torso = model.body("torso").id
        self.touch_sensors = touch = _consecutive(
            [model.sensor(f"{name}_touch").adr[0] for name in LEG_NAMES]
        )
        self.photo_xy = xpos[:, self.photo_bodies, :2]
        self.torso_xy = xpos[:, torso, :2]
        self.torso_y = xpos[:, torso, 1]
        # xmat is row-major: elements 1 and 4 are the torso's local +y (forward) axis
        # in world x and y, and elements 0, 1, 3, 4 the horizontal block that turns
        # the legs' photosensor facings into the world.
        self.forward = xmat[:, torso, 1:5:3]
        self.rotation = rotation_xy(xmat[:, torso, :])
        self.contact_force = self.sensordata[:, touch]
        # rangefinders (RobotParameters.rangefinder_angles_deg): their rays in the torso
        # frame and the obstacles they see, fixed for the batch
        self.torso_xyz = xpos[:, torso, :]
        self.n_rays = robot.n_rangefinders
        self.ray_directions, self.ray_to_side = sensors.rangefinder_geometry(
            robot.rangefinder_angles_deg, (robot.torso_half[0], robot.torso_half[1])
        )
        self.obstacle_slabs = sensors.obstacle_slabs(
            [(*box.x_range, *box.y_range, 2.0 * box.half_size[2]) for box in task.obstacles]
        )
        self.ray_reach, self.ray_height = robot.rangefinder_range, robot.rangefinder_height
        n = batch.nsim
        self._photo_scratch = np.empty(self.photo_xy.shape)
        self._compass_scratch = np.empty(n)
        if self.directional:
            self._facing = np.empty((n, sensors.N_PHOTO, 2))
            self._facing_scratch = np.empty((n, sensors.N_TOUCH, 2))
            self._gain = np.empty((n, sensors.N_PHOTO))
            self._gain_scratch = np.empty((n, sensors.N_PHOTO, 7))

    def photo(self) -> np.ndarray:
        return photo_readings(
            self.photo_xy, self.rotation, self.light, self.light_falloff, self.directional
        )

    def compass(self) -> np.ndarray:
        return sensors.compass(self.forward)

    def touch(self) -> np.ndarray:
        return sensors.touch(self.contact_force)

    def ranges(self, out: np.ndarray | None = None) -> np.ndarray:
        return sensors.rangefinders(
            self.torso_xyz,
            self.rotation,
            self.ray_directions,
            self.ray_to_side,
            self.obstacle_slabs,
            self.ray_reach,
            self.ray_height,
            out=out,
        )

    def read_into(self, row: InputRow) -> None:
        """Write every sensor into a controller-input row (the methods' values)."""
        sensors.touch(self.contact_force, out=row.touch)
        sensors.photo(
            self.photo_xy,
            self.light,
            self.light_falloff,
            out=row.photo,
            scratch=self._photo_scratch,
        )
        if self.directional:
            facing = sensors.photo_facings(
                self.rotation, LEG_FACINGS, out=self._facing, scratch=self._facing_scratch
            )
            gain = sensors.photo_direction(
                self.photo_xy, facing, self.light, out=self._gain, scratch=self._gain_scratch
            )
            np.multiply(row.photo, gain, out=row.photo)
        sensors.compass(self.forward, out=row.compass, scratch=self._compass_scratch)
        if self.n_rays:
            self.ranges(out=row.ranges)

    def pose(self) -> np.ndarray:
        assert self.xquat is not None, "made with poses=True"
        return np.concatenate(
            [self.xpos[:, self.photo_bodies, :], self.xquat[:, self.photo_bodies, :]], axis=2
        )


LEG_FACINGS = np.array(PHOTO_LEG_FACINGS, dtype=np.float64)
"""Where the legs' photosensors face in the torso frame, ``(4, 2)`` (inward along the
diagonals: RobotParameters.photo_directional; sensors.photo_facings)."""


def rotation_xy(xmat: np.ndarray) -> np.ndarray:
    """The upper-left 2 x 2 blocks of row-major rotation matrices ``(n, 9)``, as a view
    ``(n, 2, 2)`` (``[:, r, c]``: world axis r of body axis c)."""
    block = xmat[:, :6].reshape(xmat.shape[0], 2, 3)[:, :, :2]
    assert np.shares_memory(block, xmat), "a view, refreshed with the batch's outputs"
    return block


def photo_readings(
    body_xy: np.ndarray,
    rotation: np.ndarray,
    light: tuple[float, float] | np.ndarray,
    falloff: float,
    directional: bool,
) -> np.ndarray:
    """The photosensors ``(n, 5)`` of bodies ``(n, 5, 2)`` on a torso turned by
    ``rotation`` ``(n, 2, 2)``: isotropic, or directional (RobotParameters)."""
    value = sensors.photo(body_xy, light, falloff)
    if directional:
        facing = sensors.photo_facings(rotation, LEG_FACINGS)
        value = value * sensors.photo_direction(body_xy, facing, light)
    return value


def _consecutive(ids: list[int]) -> slice:
    """Consecutive ids as a slice, so that indexing with it gives a view, not a copy."""
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise AssertionError(f"the robot model's ids {ids} must be consecutive")
    return slice(ids[0], ids[0] + len(ids))


class InputRow(NamedTuple):
    """One step's controller inputs ``(n, RobotParameters.n_inputs)`` and views of their
    sensor columns: the paper's 10, then a clock's two (which the step loop writes),
    then the rangefinders (``ranges``, empty without them)."""

    inputs: np.ndarray
    touch: np.ndarray
    photo: np.ndarray
    compass: np.ndarray
    ranges: np.ndarray

    @classmethod
    def of(cls, inputs: np.ndarray, robot: RobotParameters = DEFAULT_ROBOT) -> InputRow:
        return cls(
            inputs,
            inputs[:, : PHOTO_COLUMNS.start],
            inputs[:, PHOTO_COLUMNS],
            inputs[:, COMPASS_COLUMN],
            inputs[:, robot.rangefinder_columns],
        )


def rhythm_products(row: InputRow, robot: RobotParameters, clock: tuple[float, float]) -> None:
    """Write each reading's products with the clock into ``row`` (a robot with
    RobotParameters.rangefinder_clock_products; nothing otherwise): ray k's
    ``r_k sin`` and ``r_k cos`` in turn, as the compiled step writes them."""
    if not robot.rangefinder_clock_products:
        return
    products = row.inputs[:, robot.product_columns]
    np.multiply(row.ranges, clock[0], out=products[:, 0::2])
    np.multiply(row.ranges, clock[1], out=products[:, 1::2])


PHOTO_COLUMNS = slice(sensors.N_TOUCH, sensors.N_TOUCH + sensors.N_PHOTO)
"""The photosensors' columns among the controller's inputs (touch x4, photo x5, compass)."""
COMPASS_COLUMN = PHOTO_COLUMNS.stop
FEATURE_COLUMNS = slice(PHOTO_COLUMNS.start, COMPASS_COLUMN + 1)
"""The photosensors and the compass: the user models' features (s1..s6)."""
CLOCK_COLUMNS = slice(COMPASS_COLUMN + 1, COMPASS_COLUMN + 3)
"""A clock's two inputs (RobotParameters.clock_hz), after the compass."""


@dataclass(frozen=True)
class Readings:
    """Sensor values of ``n`` robots: touch ``(n, 4)``, photo ``(n, 5)``, compass ``(n,)``
    and rangefinders ``(n, r)`` (``r = 0`` for the paper's robot)."""

    touch: np.ndarray
    photo: np.ndarray
    compass: np.ndarray
    ranges: np.ndarray


def sense_at(
    task: Task,
    placements: np.ndarray,
    robot: RobotParameters = DEFAULT_ROBOT,
    settle_steps: int = 0,
) -> Readings:
    """Place robots by hand and read their sensors (for tests and figures).

    Args:
        placements: ``(n, 4)`` rows of torso x, y, height above the standing pose,
            and heading in degrees counter-clockwise from +y.
        settle_steps: physics steps to run first with the motors at 0 (lets the
            robot come to rest on its feet).
    """
    placements = np.atleast_2d(np.asarray(placements, dtype=np.float64))
    if placements.ndim != 2 or placements.shape[1] != 4 or not np.isfinite(placements).all():
        raise ValueError(f"placements must be finite (n, 4) rows, got {placements.shape}")
    model = build_model(task, robot)
    n = placements.shape[0]
    batch = mujoco.batch.Batch(model, nsim=n, nthread=1)
    readout = Readout(model, batch, task, robot)  # bind before any call: outputs fill on calls
    batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
    qpos = batch.bind("qpos")
    base_z = model.body("torso").pos[2]
    for i, (x, y, lift, heading_deg) in enumerate(placements):
        half = np.radians(heading_deg) / 2.0
        qpos[i, :7] = [x, y, base_z + lift, np.cos(half), 0.0, 0.0, np.sin(half)]
    batch.forward()
    if settle_steps:
        batch.step(nstep=settle_steps)
        batch.forward()
    return Readings(
        touch=readout.touch(),
        photo=readout.photo(),
        compass=readout.compass(),
        ranges=readout.ranges(),
    )
