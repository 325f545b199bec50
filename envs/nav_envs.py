"""TorchRL (batched) and Gymnasium (single robot) interfaces to the navigation envs of Sec. V.

Both wrap one *core* (:class:`grid_world.GridWorld` or :class:`corridor.Corridor`) whose pure
``reset``/``step`` do all the work, so a TorchRL env with ``batch_size [1]`` and a Gymnasium env
seeded alike produce identical trajectories (tested). Randomness: one ``torch.Generator`` per env.
The TorchRL env seeds it with ``set_seed`` (``seed=0`` by default). The Gymnasium env follows
Gymnasium's convention: ``reset(seed=s)`` seeds ``self.np_random`` (``super().reset(seed=s)``) and
the core's ``torch.Generator`` is seeded from a draw of ``self.np_random``; later resets without a
seed continue both streams, and a fresh env reset without a seed draws its seed from the OS
(two such envs differ). Time limit: the Gymnasium ids are registered with
``max_episode_steps`` = the params' ``max_steps`` (``GridParams`` 1000, ``CorridorParams`` 400), so
``gym.make``'s ``TimeLimit`` and the env's own truncation fire at the same step. To change the
limit pass both, ``gym.make(id, max_steps=N, max_episode_steps=N)`` (the env cannot see the
``TimeLimit`` wrapped around it; with only one of them the episode ends at the smaller limit and
``env.spec.max_episode_steps`` may not be it).

TorchRL keys: ``"observation"`` float32 ``[B, obs_dim]``, ``"action"`` int64 ``[B]`` (categorical),
``"reward"`` float32 ``[B, 1]``, ``"done"``/``"terminated"``/``"truncated"`` bool ``[B, 1]``.
Terminated (collision, goal) and truncated (``max_steps``) are kept apart.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .corridor import Corridor, CorridorParams, FloorPlan
from .grid_world import GridParams, GridWorld


class _NavTorchEnv(EnvBase):
    """A batched TorchRL env over a navigation core (see the module docstring)."""

    core: GridWorld | Corridor

    def __init__(self, core, batch_size: int, seed: int | None = 0):
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
        super().__init__(device=core.device, batch_size=torch.Size([batch_size]))
        self.core = core
        B = batch_size
        self.generator = torch.Generator(device=core.device)
        self.state = None
        self.observation_spec = Composite(
            observation=Bounded(
                low=core.obs_low.expand(B, -1), high=core.obs_high.expand(B, -1),
                shape=(B, core.obs_dim), dtype=torch.float32, device=core.device,
            ),
            shape=(B,),
        )
        self.action_spec = Categorical(core.num_actions, shape=(B,), dtype=torch.int64, device=core.device)
        self.reward_spec = Unbounded(shape=(B, 1), dtype=torch.float32, device=core.device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(B, 1), dtype=torch.bool, device=core.device),
            terminated=Categorical(2, shape=(B, 1), dtype=torch.bool, device=core.device),
            truncated=Categorical(2, shape=(B, 1), dtype=torch.bool, device=core.device),
            shape=(B,),
        )
        self._set_seed(0 if seed is None else seed)

    def _set_seed(self, seed: int | None):
        self.generator.manual_seed(int(seed) if seed is not None else int(torch.seed() % 2**63))
        return seed

    def _core_reset(self, B, mask):
        return self.core.reset(B, self.generator, state=self.state, mask=mask)

    def _reset(self, tensordict=None, **kwargs):
        B = self.batch_size[0]
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys() and self.state is not None:
            mask = tensordict.get("_reset").reshape(B)
        self.state, obs = self._core_reset(B, mask)
        if mask is not None:
            obs = torch.where(mask[:, None], obs, self._last_obs)
        self._last_obs = obs
        z = torch.zeros(B, 1, dtype=torch.bool, device=self.device)
        return TensorDict(
            {"observation": obs, "done": z, "terminated": z.clone(), "truncated": z.clone()},
            batch_size=self.batch_size, device=self.device,
        )

    def _core_step(self, action):
        return self.core.step(self.state, action)

    def _step(self, tensordict):
        action = tensordict.get("action").reshape(-1).to(torch.int64)
        self.state, obs, reward, term, trunc = self._core_step(action)
        self._last_obs = obs
        return TensorDict(
            {
                "observation": obs,
                "reward": reward[:, None],
                "done": (term | trunc)[:, None],
                "terminated": term[:, None],
                "truncated": trunc[:, None],
            },
            batch_size=self.batch_size, device=self.device,
        )

    def render(self):
        """RGB array ``uint8 [H, W, 3]`` of all robots (see ``render.py``)."""
        from .render import render

        return render(self.core, self.state)


class GridNavEnv(_NavTorchEnv):
    """The Sec. V-A grid world as a batched TorchRL env.

    Args: ``batch_size`` robots, ``maps`` (see :class:`grid_world.GridWorld`), ``params``
    (:class:`grid_world.GridParams`, or keyword overrides via ``**params``), ``device``, ``seed``.
    """

    def __init__(self, batch_size: int = 1, maps="sparse", params: GridParams | None = None, device=None, seed=0, **overrides):
        params = GridParams(**overrides) if params is None else params
        super().__init__(GridWorld(maps, params, device), batch_size, seed)

    def _core_reset(self, B, mask):
        # Partial resets observe only the masked robots; the others keep their last observation.
        prev = self._last_obs if mask is not None else None
        return self.core.reset(B, self.generator, state=self.state, mask=mask, prev_obs=prev)


class CorridorEnv(_NavTorchEnv):
    """The Sec. V-B office corridor robot as a batched TorchRL env (sensor noise from ``seed``)."""

    def __init__(self, batch_size: int = 1, plan: FloorPlan | None = None, params: CorridorParams | None = None, device=None, seed=0, **overrides):
        params = CorridorParams(**overrides) if params is None else params
        super().__init__(Corridor(plan, params, device), batch_size, seed)

    def _core_step(self, action):
        return self.core.step(self.state, action, self.generator)


class _NavGymEnv(gym.Env):
    """One robot of a navigation core as a ``gymnasium.Env`` (float32 Box obs, Discrete actions).

    ``torch_seed``: the seed of the core's ``torch.Generator``, drawn from ``self.np_random`` at the
    last seeding reset; a TorchRL env given ``set_seed(env.torch_seed)`` follows the same trajectory."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, core, render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.core = core
        self.render_mode = render_mode
        self.generator = torch.Generator(device=core.device)
        self._generator_seeded = False
        self.torch_seed: int | None = None  # the core generator's seed, drawn from np_random at seeding
        self.observation_space = gym.spaces.Box(
            low=core.obs_low.cpu().numpy(), high=core.obs_high.cpu().numpy(), dtype=np.float32
        )
        self.action_space = gym.spaces.Discrete(core.num_actions)
        self.state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # seeds self.np_random (from the OS on the first reset without a seed)
        if seed is not None or not self._generator_seeded:
            self.torch_seed = int(self.np_random.integers(0, 2**63 - 1))
            self.generator.manual_seed(self.torch_seed)
            self._generator_seeded = True
        self.state, obs = self.core.reset(1, self.generator, **(options or {}))
        return obs[0].cpu().numpy(), {}

    def _core_step(self, action):
        return self.core.step(self.state, action)

    def step(self, action):
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(int(action)):
            raise ValueError(f"action must be in 0..{self.core.num_actions - 1}, got {action!r}")
        a = torch.tensor([int(action)], dtype=torch.int64, device=self.core.device)
        self.state, obs, reward, term, trunc = self._core_step(a)
        return obs[0].cpu().numpy(), float(reward[0]), bool(term[0]), bool(trunc[0]), {}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render

        return render(self.core, self.state)


class GridNavGymEnv(_NavGymEnv):
    """The Sec. V-A grid world, one robot (``gymnasium.Env``). ``reset(options=...)`` may set
    ``start``/``goal`` int64 [1, 2] and ``map_id`` int64 [1]."""

    def __init__(self, maps="sparse", params: GridParams | None = None, render_mode=None, device=None, **overrides):
        params = GridParams(**overrides) if params is None else params
        super().__init__(GridWorld(maps, params, device), render_mode)


class CorridorGymEnv(_NavGymEnv):
    """The Sec. V-B corridor robot, one robot (``gymnasium.Env``)."""

    def __init__(self, plan: FloorPlan | None = None, params: CorridorParams | None = None, render_mode=None, device=None, **overrides):
        params = CorridorParams(**overrides) if params is None else params
        super().__init__(Corridor(plan, params, device), render_mode)

    def _core_step(self, action):
        return self.core.step(self.state, action, self.generator)
