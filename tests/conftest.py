import os
import sys

import pytest
import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
sys.path.insert(0, os.path.dirname(__file__))

from qirl_envs import TabularMDP  # noqa: E402


def small_chain(num_states: int = 6) -> TabularMDP:
    """A corridor 0 -> S-1: action 0 forward, 1 back, 2 stay (state 0 has no 'stay');
    -1 per step, +100 on entering the terminal goal S-1."""
    S, A = num_states, 3
    nxt = torch.zeros(S, A, 1, dtype=torch.long)
    rew = torch.full((S, A, 1), -1.0)
    for s in range(S):
        nxt[s, 0, 0], nxt[s, 1, 0], nxt[s, 2, 0] = min(s + 1, S - 1), max(s - 1, 0), s
        if s + 1 == S - 1:
            rew[s, 0, 0] = 100.0
    mask = torch.ones(S, A, dtype=torch.bool)
    mask[0, 2] = False
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[S - 1] = True
    return TabularMDP(nxt, torch.ones(S, A, 1), rew, mask, terminal)


def random_mdp(num_states=8, num_actions=4, num_outcomes=2, seed=0) -> TabularMDP:
    """A random stochastic MDP with ragged action sets and one terminal state (the last)."""
    g = torch.Generator().manual_seed(seed)
    S, A, K = num_states, num_actions, num_outcomes
    nxt = torch.randint(0, S, (S, A, K), generator=g)
    probs = torch.rand(S, A, K, generator=g) + 0.1
    probs = probs / probs.sum(-1, keepdim=True)
    rew = torch.randn(S, A, K, generator=g)
    mask = torch.rand(S, A, generator=g) < 0.7
    mask[:, 0] = True
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[S - 1] = True
    nxt[:, :, 0] = torch.where(torch.rand(S, A, generator=g) < 0.2, S - 1, nxt[:, :, 0])
    rew[:, :, 0] = torch.where(nxt[:, :, 0] == S - 1, 10.0, rew[:, :, 0])
    return TabularMDP(nxt, probs, rew, mask, terminal)


@pytest.fixture
def chain():
    return small_chain()
