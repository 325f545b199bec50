"""Gymnasium ids of the navigation envs (Sec. V); registered when ``qirl_envs`` is imported.

=========================== ==========================================================
``qirl/GridNav-v0``          grid world, navigation, sparse map (Fig. 7(a))
``qirl/GridNavClustered-v0`` grid world, navigation, clustered map (Fig. 7(b))
``qirl/GridWander-v0``       grid world, obstacle avoidance (wander), sparse map (Fig. 6)
``qirl/Corridor-v0``         office corridor robot, default floor plan (Figs. 8-9)
=========================== ==========================================================

Each id is registered with ``max_episode_steps`` = its params' ``max_steps`` (1000 for the grid
world, 400 for the corridor), so ``env.spec.max_episode_steps`` is set and ``gym.make``'s
``TimeLimit`` truncates at the same step as the env itself.

Gymnasium 1.x has no plugin (entry-point) mechanism: an id is known once the module that registers
it is imported. Either ``import qirl_envs`` first, or name the module in the id, which Gymnasium
imports for you: ``gym.make("qirl_envs:qirl/GridNav-v0")`` (docs/envs.md).
"""

from __future__ import annotations

import gymnasium as gym

from .corridor import CorridorParams
from .grid_world import GridParams

GYM_IDS = {
    "qirl/GridNav-v0": ("qirl_envs.nav_envs:GridNavGymEnv", {"maps": "sparse", "task": "navigation"}),
    "qirl/GridNavClustered-v0": ("qirl_envs.nav_envs:GridNavGymEnv", {"maps": "clustered", "task": "navigation"}),
    "qirl/GridWander-v0": ("qirl_envs.nav_envs:GridNavGymEnv", {"maps": "sparse", "task": "wander"}),
    "qirl/Corridor-v0": ("qirl_envs.nav_envs:CorridorGymEnv", {}),
}


#: ``max_episode_steps`` of each id: the default ``max_steps`` of its env's params.
MAX_EPISODE_STEPS = {
    env_id: (CorridorParams() if "Corridor" in entry else GridParams()).max_steps
    for env_id, (entry, _) in GYM_IDS.items()
}


def register_envs() -> None:
    """Register :data:`GYM_IDS` with :data:`MAX_EPISODE_STEPS` (idempotent)."""
    for env_id, (entry, kwargs) in GYM_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, kwargs=dict(kwargs),
                         max_episode_steps=MAX_EPISODE_STEPS[env_id])


register_envs()
