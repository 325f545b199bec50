"""MiniGrid (optional extra) through torchrl.envs.GymEnv: tabular QiRL learns to reach the goal of
MiniGrid-Empty-8x8-v0 from the discrete agent state (position, direction)."""

import pytest
import torch

pytest.importorskip("minigrid")

from qirl_envs.minigrid_adapter import make_minigrid_env  # noqa: E402
from qirl_torch import Hyperparameters  # noqa: E402
from qirl_torch.configs import make_qirl  # noqa: E402
from qirl_torch.env_runner import EnvRunner  # noqa: E402


def greedy_episode_length(env, greedy: torch.Tensor, limit: int = 100) -> int:
    """Steps the most-probable-action policy ``greedy`` int64 [S] needs to reach the goal (limit if never)."""
    td = env.reset()
    for t in range(1, limit + 1):
        td["action"] = greedy[td["observation"]]
        td = env.step(td)["next"]
        if bool(td["terminated"].any()):
            return t if float(td["reward"]) > 0 else limit
        if bool(td["truncated"].any()):
            return limit
    return limit


def test_discrete_state_spec():
    env = make_minigrid_env("MiniGrid-Empty-8x8-v0")
    assert env.observation_spec["observation"].space.n == 8 * 8 * 4
    assert env.action_spec.space.n == 3
    td = env.reset()
    assert td["observation"].dtype == torch.int64 and int(td["observation"]) == (1 * 8 + 1) * 4 + 0  # (1, 1) facing east


def test_qirl_learns_to_reach_the_goal():
    # The 5x5 room keeps the test within seconds (GymEnv steps one env at a time).
    env = make_minigrid_env("MiniGrid-Empty-5x5-v0", seed=0)
    hp = Hyperparameters.create(1, eta=0.1, gamma=0.99, seed=[0])
    res = EnvRunner(env, make_qirl("matched"), hp, 20, state_key="observation").run()
    steps = res.steps[0].to(torch.float64)
    assert int(res.success[0, -10:].sum()) >= 7, res.success
    assert float(steps[-10:].mean()) < float(steps[:10].mean()), steps.tolist()
    # The learned most probable action reaches the goal; a shortest path takes 5 steps (forward,
    # forward, turn, forward, forward); the untrained table's most probable action (ties: the first,
    # turn left) never gets there.
    greedy = make_qirl("matched").greedy_actions(res.tables)[0]
    n = greedy_episode_length(env, greedy)
    print("greedy episode length", n, "steps per episode", steps.tolist())
    assert n <= 8
    mask = torch.ones(res.tables["amplitudes"].shape[1:], dtype=torch.bool)
    untrained = make_qirl("matched").greedy_actions(make_qirl("matched").init_tables(mask, 1))[0]
    assert greedy_episode_length(env, untrained) == 100
