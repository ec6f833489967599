"""``prefevo/BarrierQuadruped-v0``: the paper's task as one Gymnasium environment.

The quadruped of section 2.1 must walk around a barrier to a light. Fitness alone
(eq. 1) is deceptive here: it rewards nearness to the light, and the nearest a
robot gets by walking straight is against the barrier (the paper's Fig. 1), which
is what makes the task a benchmark for preference learning.

- Observation ``(10,)`` float64 in [0, 1]: the controller's inputs, exactly as the
  evolved controllers see them (touch x4, photosensors s1..s5, compass); in a world
  whose robot has a clock or rangefinders, their inputs follow (``(10 + 2 + r,)``).
- Action ``(4,)`` in [-1, 1]: what the controller's tanh outputs are, one per leg
  (front left, front right, back right, back left); each sets its servo's target to
  ``action * 45 deg`` (the world's motor range). Values outside are clipped.
- Episode: T control steps of the chosen world (``world=``, :mod:`prefevo.world`),
  then ``truncated`` (a time limit: the observation does not show the time).
- Reward: eq. 1's per-step term, ``-sum_i |s_i^(t) - s_i^(r)| / 5T``. The return of
  an episode is ``R = -(sum_t sum_i |s_i^(t) - s_i^(r)|) / 5T``, an affine function of
  eq. 1's mean photosensor error, and so ``f = 1 / (1 - R)``: ranking policies by
  return ranks them by the paper's fitness. The fitness itself, bit for bit what
  prefevo's search computes, is in the last step's ``info["fitness"]``. In a world
  whose eq. 1 runs over its last K steps (``Task.fitness_steps``), the reward is 0
  before them and ``-sum_i |s_i^(t) - s_i^(r)| / 5K`` in them.
- ``info``: ``step``; ``torso_position`` (x, y, z); from step T/2 on ``d_edge``
  (eq. 6, the surrogate users' T/2 term); at step T ``d_end`` (eq. 7) and ``fitness``.

The start is the paper's fixed pose, so an episode is deterministic; ``reset_noise_deg``
turns each hip by a uniform angle in [-noise, +noise] degrees at reset, drawn from the
environment's ``np_random`` (seeded by ``reset(seed=...)``, Gymnasium's convention).
In a world that places its obstacles anew at each start (``Task.placement_x_m``) each
reset draws the episode's shift from ``np_random`` too, after the hips, and ``info``
carries it (``obstacle_shift``); the vector env, one model for all its environments,
refuses such a world.
"""

from __future__ import annotations

import copy
import math
from typing import Any, SupportsFloat

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from prefevo.robot import sensors
from prefevo.robot.controller import N_MOTORS
from prefevo.robot.episodes import Episodes
from prefevo.robot.parameters import DEFAULT_ROBOT, RobotParameters
from prefevo.world import DEFAULT_WORLD, World, world_named

RENDER_SIZE = 480
"""Default width and height of rendered frames, in pixels (Gymnasium's MuJoCo envs')."""


def resolve_world(world: str | World) -> World:
    """A world by name (prefevo.world) or as given; ValueError naming the choices."""
    if isinstance(world, World):
        return world
    return world_named(world)


def observation_space(robot: RobotParameters = DEFAULT_ROBOT) -> spaces.Box:
    """The controller's 10 inputs: binary touch, photosensors in (0, 1], compass in
    [0, 1); a clock's two, in +/- its amplitude, where the robot has one; then its
    rangefinders, in [0, 1]."""
    low, high = np.zeros(robot.n_inputs), np.ones(robot.n_inputs)
    clock = robot.clock_columns
    low[clock], high[clock] = -robot.clock_amplitude, robot.clock_amplitude
    return spaces.Box(low=low, high=high, dtype=np.float64)


def action_space() -> spaces.Box:
    """One command per motor in [-1, 1]: the controller's tanh outputs."""
    return spaces.Box(low=-1.0, high=1.0, shape=(N_MOTORS,), dtype=np.float64)


def validate_actions(actions: object, n: int) -> np.ndarray:
    """``actions`` as a float64 ``(n, 4)`` array (``(4,)`` for n = 1 is fine too); a
    ValueError for another shape or a non-finite command, which MuJoCo would take."""
    array = np.asarray(actions, dtype=np.float64)
    if n == 1 and array.shape == (N_MOTORS,):
        array = array[None, :]
    if array.shape != (n, N_MOTORS):
        expected = f"({N_MOTORS},)" if n == 1 else f"({n}, {N_MOTORS})"
        raise ValueError(f"actions must have shape {expected}, got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"actions must be finite, got {array.tolist()}")
    return array


def validate_noise(reset_noise_deg: float) -> float:
    if not isinstance(reset_noise_deg, int | float) or not 0 <= reset_noise_deg <= 45:
        raise ValueError(f"reset_noise_deg must be in [0, 45] degrees, got {reset_noise_deg!r}")
    return float(reset_noise_deg)


def hip_noise(rng: np.random.Generator, reset_noise_deg: float) -> np.ndarray | None:
    """Start angles of the four hips ``(4,)`` in radians, or None for the rest pose."""
    if reset_noise_deg == 0:
        return None  # draws nothing: a noiseless episode is the paper's, bit for bit
    bound = math.radians(reset_noise_deg)
    return rng.uniform(-bound, bound, size=N_MOTORS)


def reward_of(deviation: np.ndarray, steps: int) -> np.ndarray:
    """Eq. 1's per-step term as a reward, ``-sum_i |s_i^(t) - s_i^(r)| / 5T``, ``(n,)``;
    ``steps`` is the number eq. 1 averages over (``Task.fitness_count``)."""
    return -deviation / (sensors.N_PHOTO * steps)


def step_infos(episodes: Episodes) -> dict[str, np.ndarray]:
    """What :attr:`BarrierQuadrupedEnv.step`'s info holds, for every simulation ``(n, ...)``."""
    info: dict[str, np.ndarray] = {
        "step": np.full(episodes.n, episodes.steps_done),
        "torso_position": episodes.torso_position(),
    }
    if episodes.d_edge is not None:
        info["d_edge"] = episodes.d_edge.copy()
    if episodes.done:
        info["d_end"] = episodes.d_end()
        info["fitness"] = episodes.fitness()
    return info


class Frames:
    """MuJoCo's offscreen renderer on a copy of the world's model (MUJOCO_GL picks
    its OpenGL backend: egl or osmesa where there is no display)."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
            raise ValueError(f"render size must be positive pixels, got {width!r}x{height!r}")
        self.model = copy.copy(model)  # the compiled world is shared: do not change it
        self.model.vis.global_.offwidth = max(width, self.model.vis.global_.offwidth)
        self.model.vis.global_.offheight = max(height, self.model.vis.global_.offheight)
        # the world has no lamp of its own: a brighter headlight shows it in daylight
        self.model.vis.headlight.ambient[:] = 0.45
        self.model.vis.headlight.diffuse[:] = 0.6
        self.width, self.height = width, height
        self._renderer: mujoco.Renderer | None = None
        self._data = mujoco.MjData(self.model)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self._camera.trackbodyid = self.model.body("torso").id
        self._camera.distance = 6.0
        self._camera.elevation = -35.0
        self._camera.azimuth = 90.0  # looking along +y, the way to the light

    def frame(self, episodes: Episodes, sim: int) -> np.ndarray:
        """Simulation ``sim``'s current state as an ``(height, width, 3)`` uint8 image."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
        episodes.batch.get_data(sim, self._data)
        mujoco.mj_forward(self.model, self._data)  # a copy: the simulation is untouched
        self._renderer.update_scene(self._data, camera=self._camera)
        return np.asarray(self._renderer.render())

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class BarrierQuadrupedEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """The paper's quadruped and task as a Gymnasium environment; see the module docstring.

    Args:
        world: a world's name (``"v1"``) or a :class:`prefevo.world.World`.
        render_mode: None or ``"rgb_array"`` (MuJoCo's offscreen renderer).
        reset_noise_deg: hip angles at reset, uniform in +/- this many degrees (0:
            the paper's fixed start).
        width, height: rendered frame size in pixels.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        world: str | World = DEFAULT_WORLD,
        render_mode: str | None = None,
        reset_noise_deg: float = 0.0,
        width: int = RENDER_SIZE,
        height: int = RENDER_SIZE,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.world = resolve_world(world)
        self.reset_noise_deg = validate_noise(reset_noise_deg)
        self.render_mode = render_mode
        self.observation_space = observation_space(self.world.robot)
        self.action_space = action_space()
        self.episodes = Episodes(self.world.task, self.world.robot, n=1)
        control_step = self.world.robot.timestep * self.world.robot.substeps
        self.metadata = {**self.metadata, "render_fps": round(1.0 / control_step)}
        self._frames = Frames(self.episodes.model, width, height) if render_mode else None
        self._size = (width, height)
        self._shift = 0.0
        self._started = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        hips = hip_noise(self.np_random, self.reset_noise_deg)
        task = self.world.task
        if task.places_obstacles:  # each episode its own barrier (Task.placement_x_m)
            self._shift = float(self.np_random.uniform(-task.placement_x_m, task.placement_x_m))
            self.episodes = Episodes(task.placed(self._shift), self.world.robot, n=1)
            if self._frames is not None:
                self._frames.close()
                self._frames = Frames(self.episodes.model, *self._size)
        observation = self.episodes.reset(None if hips is None else hips[None, :])
        self._started = True
        return observation[0].copy(), self._info()

    def _info(self) -> dict[str, Any]:
        info = _first(step_infos(self.episodes))
        if self.world.task.places_obstacles:
            info["obstacle_shift"] = self._shift
        return info

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self.episodes.done:
            raise RuntimeError(
                f"the episode ended after its T = {self.world.task.steps} steps; call reset()"
            )
        deviation = self.episodes.step(validate_actions(action, 1))
        reward = float(reward_of(deviation, self.world.task.fitness_count)[0])
        info = self._info()
        observation = self.episodes.inputs[0].copy()
        return observation, reward, False, self.episodes.done, info

    def render(self) -> np.ndarray | None:
        if self._frames is None:
            return None
        return self._frames.frame(self.episodes, 0)

    def close(self) -> None:
        if self._frames is not None:
            self._frames.close()


def _first(infos: dict[str, np.ndarray]) -> dict[str, Any]:
    """One simulation's info: plain numbers, and the torso's position as an array."""
    return {
        key: value[0].copy() if value.ndim > 1 else value[0].item() for key, value in infos.items()
    }
