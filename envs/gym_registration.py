"""Gymnasium ids of the navigation envs (Sec. V); registered when ``qirl_envs`` is imported.

=========================== ==========================================================
``qirl/GridNav-v0``          grid world, navigation, sparse map (Fig. 7(a))
``qirl/GridNavClustered-v0`` grid world, navigation, clustered map (Fig. 7(b))
``qirl/GridWander-v0``       grid world, obstacle avoidance (wander), sparse map (Fig. 6)
``qirl/Corridor-v0``         office corridor robot, default floor plan (Figs. 8-9)
=========================== ==========================================================
"""

from __future__ import annotations

import gymnasium as gym

GYM_IDS = {
    "qirl/GridNav-v0": ("qirl_envs.nav_envs:GridNavGymEnv", {"maps": "sparse", "task": "navigation"}),
    "qirl/GridNavClustered-v0": ("qirl_envs.nav_envs:GridNavGymEnv", {"maps": "clustered", "task": "navigation"}),
    "qirl/GridWander-v0": ("qirl_envs.nav_envs:GridNavGymEnv", {"maps": "sparse", "task": "wander"}),
    "qirl/Corridor-v0": ("qirl_envs.nav_envs:CorridorGymEnv", {}),
}


def register_envs() -> None:
    """Register :data:`GYM_IDS` (idempotent). ``max_steps`` truncation is inside the envs."""
    for env_id, (entry, kwargs) in GYM_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, kwargs=dict(kwargs))


register_envs()
