"""prefevo's world as Gymnasium environments (the ``gym`` extra; docs/gym.md).

``prefevo/BarrierQuadruped-v0`` is the paper's deceptive navigation task: the
quadruped's 10 sensor inputs in, its 4 motor commands out, eq. 1's per-step term as
the reward. Importing this package registers it (and its vectorised version on
``mujoco.batch``) with Gymnasium::

    import gymnasium
    import prefevo.envs  # registers prefevo/BarrierQuadruped-v0

    env = gymnasium.make("prefevo/BarrierQuadruped-v0", world="v1")
    envs = gymnasium.make_vec("prefevo/BarrierQuadruped-v0", num_envs=8)

or, without the import, ``gymnasium.make("prefevo.envs:prefevo/BarrierQuadruped-v0")``
(Gymnasium imports the module named before the colon). Gymnasium 1.0 removed the
plugin entry points through which a package registered its environments when
Gymnasium was imported, so one of these two is needed.
"""

from __future__ import annotations

try:
    import gymnasium
except ModuleNotFoundError as _error:  # pragma: no cover - exercised in a subprocess
    if _error.name != "gymnasium":
        raise
    raise ModuleNotFoundError(
        "prefevo.envs needs Gymnasium, which is not installed: pip install 'prefevo[gym]'",
        name="gymnasium",
    ) from None

ENV_ID = "prefevo/BarrierQuadruped-v0"
"""The environment's Gymnasium id; v0 is the first version of the environment's API,
whatever world (prefevo.world, a keyword) it runs."""


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (again: a no-op)."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="prefevo.envs.quadruped:BarrierQuadrupedEnv",
        vector_entry_point="prefevo.envs.vector:BarrierQuadrupedVectorEnv",
        # T comes from the world (a keyword), so the environment ends its episodes
        # itself rather than through a TimeLimit fixed here
        max_episode_steps=None,
    )


register()

from prefevo.envs.quadruped import BarrierQuadrupedEnv  # noqa: E402
from prefevo.envs.vector import BarrierQuadrupedVectorEnv  # noqa: E402

__all__ = ["ENV_ID", "BarrierQuadrupedEnv", "BarrierQuadrupedVectorEnv", "register"]
