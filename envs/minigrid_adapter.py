"""MiniGrid (Farama ``minigrid``) for tabular QiRL: a discrete, fully observed state through TorchRL's GymEnv.

MiniGrid's own observation is an egocentric 7 x 7 view (partially observed). Tabular QiRL needs a
state index, so :class:`DiscreteAgentState` replaces the observation by the agent's full state in
the static MiniGrid tasks (e.g. ``MiniGrid-Empty-8x8-v0``): position and direction,

    s = (y * width + x) * 4 + direction,   S = width * height * 4  (256 for Empty-8x8),

a ``gymnasium.spaces.Discrete(S)`` observation. Options: ``num_actions`` keeps the first actions
of MiniGrid's seven (default 3: turn left, turn right, forward; the others do nothing in the
navigation tasks), ``reward_scale`` multiplies MiniGrid's goal reward ``1 - 0.9 t / max_steps``
(default 100, the paper's +100 goal reward, so that QiRL's k = 0.01 sees the magnitudes of
Sec. V-A).

:func:`make_minigrid_env` returns ``torchrl.envs.GymEnv("qirl/MiniGridDiscrete-v0", ...)``: the
id is registered with Gymnasium when this module is imported, so GymEnv builds the wrapped env by
name and sees a Discrete observation (``"observation"`` int64 ``[]``, Categorical spec) and a
categorical action. Learn on it with :class:`qirl_torch.env_runner.EnvRunner` (``state_key=
"observation"``). Requires ``pip install minigrid`` (optional extra).
"""

from __future__ import annotations

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid-* ids)

GYM_ID = "qirl/MiniGridDiscrete-v0"


class DiscreteAgentState(gym.ObservationWrapper):
    """MiniGrid observation -> ``(y * width + x) * 4 + direction`` (Discrete ``width * height * 4``)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = env.unwrapped
        if not hasattr(base, "agent_pos") or not hasattr(base, "width"):
            raise TypeError(f"DiscreteAgentState needs a MiniGrid env, got {type(base).__name__}")
        self.width, self.height = int(base.width), int(base.height)
        self.observation_space = gym.spaces.Discrete(self.width * self.height * 4)

    def observation(self, observation):
        base = self.env.unwrapped
        x, y = (int(v) for v in base.agent_pos)
        return (y * self.width + x) * 4 + int(base.agent_dir)


class FirstActions(gym.ActionWrapper):
    """Keep the first ``n`` actions of a Discrete action space."""

    def __init__(self, env: gym.Env, n: int):
        super().__init__(env)
        total = env.action_space.n
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= total:
            raise ValueError(f"num_actions must be an int in [1, {total}], got {n!r}")
        self.action_space = gym.spaces.Discrete(n)

    def action(self, action):
        return int(action)


def make_discrete_minigrid(env_id: str = "MiniGrid-Empty-8x8-v0", num_actions: int = 3, reward_scale: float = 100.0,
                           **kwargs) -> gym.Env:
    """The Gymnasium env behind :data:`GYM_ID`: ``gym.make(env_id, **kwargs)`` with a discrete
    agent-state observation, the first ``num_actions`` actions and rewards times ``reward_scale``."""
    if not reward_scale > 0:
        raise ValueError(f"reward_scale must be > 0, got {reward_scale!r}")
    env = gym.make(env_id, **kwargs)
    env = DiscreteAgentState(env)
    env = FirstActions(env, num_actions)
    if reward_scale != 1.0:
        env = gym.wrappers.TransformReward(env, lambda r: reward_scale * r)
    return env


if GYM_ID not in gym.registry:
    gym.register(id=GYM_ID, entry_point=make_discrete_minigrid)


def make_minigrid_env(env_id: str = "MiniGrid-Empty-8x8-v0", num_actions: int = 3, reward_scale: float = 100.0,
                      seed: int | None = 0, **kwargs):
    """``torchrl.envs.GymEnv`` over :func:`make_discrete_minigrid` (batch size ``[]``, one robot)."""
    from torchrl.envs import GymEnv

    env = GymEnv(GYM_ID, env_id=env_id, num_actions=num_actions, reward_scale=reward_scale,
                 categorical_action_encoding=True, **kwargs)
    if seed is not None:
        env.set_seed(seed)
    return env
