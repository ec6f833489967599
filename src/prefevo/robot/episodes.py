"""Robots stepped one control step at a time, the caller choosing the motor commands.

:func:`prefevo.robot.evaluate.evaluate` runs whole evaluations of genomes; a
reinforcement-learning agent, a viewer or a replay instead decides each step's motor
commands itself. :class:`Episodes` is evaluate's numpy loop turned inside out: the
same compiled model, the same :class:`mujoco.batch.Batch`, the same sensor read-out
and the same sums, one control step per call. Commanding the motors with
``tanh(W x)`` of the returned inputs therefore reproduces :func:`evaluate` bit for
bit (tests/test_envs.py checks it on the shipped reference controller), and each
simulation's values do not depend on the batch it runs in.

Nothing here imports Gymnasium: :mod:`prefevo.envs` wraps this class in the
environment API, and ``prefevo model --results`` replays a stored robot with it.
"""

from __future__ import annotations

import mujoco
import mujoco.batch
import numpy as np

from prefevo.robot.controller import N_MOTORS
from prefevo.robot.evaluate import hip_addresses
from prefevo.robot.measures import (
    distance,
    end_state_photo,
    fitness_from_photo_error,
    photo_deviation,
)
from prefevo.robot.model import DEFAULT_ROBOT, RobotParameters, build_model
from prefevo.robot.readout import InputRow, Readout, rhythm_products
from prefevo.task import Task


class Episodes:
    """``n`` simulations of one task and robot, advanced one control step per call.

    Args:
        task: the world's geometry and T (``task.steps`` control steps per episode).
        robot: the robot's physical parameters.
        n: simulations stepped together.
        threads: MuJoCo's threads for the batch; results do not depend on them.

    One fixed world: in a task that places its obstacles at each start
    (``Task.placement_x_m``) they stay where the task puts them, as in its rest start;
    ``task.placed(shift)`` gives the world of another placement.

    After :meth:`reset` and after every :meth:`step`, :attr:`inputs` holds the
    controller's 10 inputs per simulation ``(n, 10)`` (touch x4, photo x5, compass),
    read as :func:`evaluate` reads them: readings after step t are s^(t) of eq. 1.
    """

    def __init__(
        self, task: Task, robot: RobotParameters = DEFAULT_ROBOT, n: int = 1, threads: int = 1
    ) -> None:
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        self.task, self.robot, self.n = task, robot, n
        self.model = build_model(task, robot)
        self.batch = mujoco.batch.Batch(self.model, nsim=n, nthread=threads)
        # bind before any call: the batch fills bound outputs on calls
        self._readout = Readout(self.model, self.batch, task, robot)
        self._ctrl = self.batch.bind("ctrl")
        self.qpos = self.batch.bind("qpos")
        """The simulations' state ``(n, nq)``: the torso's free joint, then the four hips."""
        self.qvel = self.batch.bind("qvel")
        self._hips = hip_addresses(self.model)
        self._target_photo = end_state_photo(task, robot)
        self._motor_range = np.radians(robot.motor_range_deg)
        self._commands = np.empty((n, N_MOTORS))
        self.inputs = np.empty((n, robot.n_inputs))
        """The controller's inputs after the last call, ``(n, robot.n_inputs)``: the
        paper's 10, a clock's two, the rangefinders (overwritten by the next)."""
        self._row = InputRow.of(self.inputs, robot)
        self.steps_done = 0
        """Control steps taken since the last reset."""
        self.photo_error = np.zeros(n)
        """Eq. 1's double sum so far, ``sum_t sum_i |s_i^(t) - s_i^(r)|``, ``(n,)``."""
        self.position_half: np.ndarray | None = None
        """Torso (x, y) at T/2 ``(n, 2)``, once the episode has reached it."""
        self.d_edge: np.ndarray | None = None
        """Eq. 6: distance at T/2 to the task's edge point ``(n,)``, once reached."""

    @property
    def done(self) -> bool:
        """Whether the episode has run its T control steps."""
        return self.steps_done >= self.task.steps

    def reset(self, hip_angles: np.ndarray | None = None) -> np.ndarray:
        """Start every simulation anew; returns the inputs at t = 0, :attr:`inputs`.

        ``hip_angles`` ``(n, 4)``, in radians, if given, turn the legs away from their
        rest pose before the first step (a Gymnasium reset's noise); None starts from
        the model's rest pose, as :func:`evaluate` does.
        """
        if hip_angles is None:
            self.batch.reset()  # runs mj_forward: the readings at t = 0
        else:
            hip_angles = np.asarray(hip_angles, dtype=np.float64)
            if hip_angles.shape != (self.n, N_MOTORS) or not np.isfinite(hip_angles).all():
                raise ValueError(
                    f"hip_angles must be finite, shape ({self.n}, {N_MOTORS}), "
                    f"got shape {hip_angles.shape}"
                )
            self.batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
            self.qpos[:, self._hips] = hip_angles
            self.batch.forward()
        self._readout.read_into(self._row)
        if self.robot.has_clock:
            self.inputs[:, self.robot.clock_columns] = self.robot.clock(0)
            rhythm_products(self._row, self.robot, self.robot.clock(0))
        self.steps_done = 0
        self.photo_error = np.zeros(self.n)
        self.position_half = self.d_edge = None
        return self.inputs

    def step(self, commands: np.ndarray) -> np.ndarray:
        """Advance one control step; returns eq. 1's inner sum of the new readings, ``(n,)``
        (zeros for a step before eq. 1's window, when the task sets ``fitness_steps``).

        ``commands`` ``(n, 4)`` in [-1, 1] (clipped to it) are what the controller's
        tanh outputs are: each sets its servo's target to ``command * motor_range``
        (45 deg in v1), as :func:`evaluate` does. The physics then advances
        ``robot.substeps`` steps and :attr:`inputs` holds the readings s^(t).
        """
        if self.done:
            raise RuntimeError(f"the episode has run its {self.task.steps} steps; reset first")
        np.clip(commands, -1.0, 1.0, out=self._commands)  # a no-op on tanh outputs
        np.multiply(self._commands, self._motor_range, out=self._ctrl)
        self.batch.step(nstep=self.robot.substeps)
        self._readout.read_into(self._row)
        if self.robot.has_clock:
            clock = self.robot.clock(self.steps_done + 1)
            self.inputs[:, self.robot.clock_columns] = clock
            rhythm_products(self._row, self.robot, clock)
        # eq. 1: adding each step's term in turn is the order evaluate's sum runs in
        deviation = photo_deviation(self._row.photo, self._target_photo)
        self.steps_done += 1
        if self.steps_done <= self.task.fitness_start:
            deviation = np.zeros(self.n)  # not in eq. 1's window; adding 0.0 is exact
        self.photo_error = self.photo_error + deviation
        if self.steps_done == self.task.half_step:
            self.position_half = self.torso_xy()
            self.d_edge = distance(self.position_half, self.task.edge_point)  # eq. 6
        return deviation

    def torso_position(self) -> np.ndarray:
        """The torso's (x, y, z) ``(n, 3)``, as MuJoCo computed it with the last readings."""
        return self._readout.xpos[:, self._readout.torso, :].copy()

    def torso_xy(self) -> np.ndarray:
        """The torso's (x, y) ``(n, 2)``, the positions of :class:`Behaviors`."""
        return self._readout.torso_xy.copy()

    def d_end(self) -> np.ndarray:
        """Eq. 7: the torso's distance to the target now, ``(n,)`` (dEnd at step T)."""
        return distance(self._readout.torso_xy, self.task.target)

    def fitness(self) -> np.ndarray:
        """Eq. 1 of the finished episode, ``(n,)``; equal to :attr:`Behaviors.fitness`."""
        if not self.done:
            raise RuntimeError(
                f"eq. 1 needs all T = {self.task.steps} steps; {self.steps_done} are done"
            )
        return fitness_from_photo_error(self.photo_error, self.task.fitness_count)
