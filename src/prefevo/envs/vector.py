"""The environment vectorised on ``mujoco.batch``: many robots, one MuJoCo call a step.

:class:`BarrierQuadrupedVectorEnv` runs ``num_envs`` copies of
:class:`~prefevo.envs.quadruped.BarrierQuadrupedEnv` as the simulations of one
:class:`mujoco.batch.Batch` (the installed MuJoCo's batched simulator, the one
prefevo's search evaluates populations on): a step sets every robot's motor targets,
and one call steps them all on MuJoCo's threads, without the GIL. Each simulation is
bit-identical to the single environment given the same actions and reset (the batch
guarantees that a simulation does not depend on the others or on the thread count;
tests/test_envs.py checks it against the single environment).

Seeding follows Gymnasium's vector environments: ``reset(seed=s)`` seeds sub-environment
``i`` with ``s + i`` (or ``seed[i]`` for a list), so that with reset noise, sub-environment
``i`` equals a single environment reset with ``seed=s + i``. Every episode lasts T steps,
so the sub-environments end together; the step after they are truncated resets them
(Gymnasium's default next-step autoreset), ignoring its actions, with reward 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from prefevo.envs.quadruped import (
    RENDER_SIZE,
    Frames,
    action_space,
    hip_noise,
    observation_space,
    resolve_world,
    reward_of,
    step_infos,
    validate_actions,
    validate_noise,
)
from prefevo.robot.episodes import Episodes
from prefevo.world import DEFAULT_WORLD, World


class BarrierQuadrupedVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` robots of one world in one ``mujoco.batch.Batch``; see the module.

    Args:
        num_envs: sub-environments (simulations of the batch).
        world, render_mode, reset_noise_deg, width, height: as
            :class:`~prefevo.envs.quadruped.BarrierQuadrupedEnv`.
        threads: MuJoCo threads stepping the batch (default 1); results do not
            depend on them.

    ``infos`` hold the single environment's keys as arrays over the sub-environments,
    each with its ``_key`` mask (Gymnasium's convention).
    """

    metadata: dict[str, Any] = {
        "render_modes": ["rgb_array"],
        "render_fps": 50,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        world: str | World = DEFAULT_WORLD,
        render_mode: str | None = None,
        reset_noise_deg: float = 0.0,
        threads: int = 1,
        width: int = RENDER_SIZE,
        height: int = RENDER_SIZE,
    ) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.num_envs = num_envs
        self.world = resolve_world(world)
        if self.world.task.places_obstacles:
            raise ValueError(
                f"world {self.world.name!r} places its obstacles anew at each start, and the "
                "vector env steps all its environments in one model: use "
                "prefevo/BarrierQuadruped-v0, one environment a placement"
            )
        self.reset_noise_deg = validate_noise(reset_noise_deg)
        self.render_mode = render_mode
        self.single_observation_space = observation_space(self.world.robot)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.episodes = Episodes(self.world.task, self.world.robot, n=num_envs, threads=threads)
        control_step = self.world.robot.timestep * self.world.robot.substeps
        self.metadata = {**self.metadata, "render_fps": round(1.0 / control_step)}
        self._frames = Frames(self.episodes.model, width, height) if render_mode else None
        self._rngs: list[np.random.Generator] | None = None
        self._started = False
        self._autoreset = False

    def reset(
        self,
        *,
        seed: int | Sequence[int] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None:
            if self._rngs is None:
                self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]
        else:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
            seeds = list(seeds)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be one int or {self.num_envs} of them, got {seed!r}")
            super().reset(seed=seeds[0])
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        return self._reset_all()

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        no = np.zeros(self.num_envs, dtype=np.bool_)
        if self._autoreset:  # next-step autoreset: this step only starts new episodes
            observations, infos = self._reset_all()
            return observations, np.zeros(self.num_envs), no, no.copy(), infos
        deviation = self.episodes.step(validate_actions(actions, self.num_envs))
        rewards = reward_of(deviation, self.world.task.fitness_count)
        truncated = np.full(self.num_envs, self.episodes.done)
        self._autoreset = self.episodes.done
        infos = _with_masks(step_infos(self.episodes))
        return self.episodes.inputs.copy(), rewards, no, truncated, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self._frames is None:
            return None
        return tuple(self._frames.frame(self.episodes, i) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        if self._frames is not None:
            self._frames.close()

    def _reset_all(self) -> tuple[np.ndarray, dict[str, Any]]:
        assert self._rngs is not None
        hips = [hip_noise(rng, self.reset_noise_deg) for rng in self._rngs]
        angles = None if hips[0] is None else np.stack([h for h in hips if h is not None])
        observations = self.episodes.reset(angles).copy()
        self._started, self._autoreset = True, False
        return observations, _with_masks(step_infos(self.episodes))


def _with_masks(infos: dict[str, np.ndarray]) -> dict[str, Any]:
    """Gymnasium's vector infos: each key's values and a ``_key`` mask of who has one."""
    out: dict[str, Any] = {}
    for key, values in infos.items():
        out[key] = values
        out[f"_{key}"] = np.ones(values.shape[0], dtype=np.bool_)
    return out
