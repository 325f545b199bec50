"""benchmarks/neural_corridor_pilot.py's n-step DQN batches against a plain loop over each robot's steps."""

import os
import sys

import pytest
import torch
from tensordict import TensorDict

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
import neural_corridor_pilot as pilot  # noqa: E402


def random_batch(B: int, T: int, seed: int) -> TensorDict:
    """A collector-shaped batch ``[B, T]`` with terminations and truncations at random steps."""
    g = torch.Generator().manual_seed(seed)
    terminated = torch.rand(B, T, 1, generator=g) < 0.15
    truncated = (torch.rand(B, T, 1, generator=g) < 0.1) & ~terminated
    obs = torch.randn(B, T, 3, generator=g)
    return TensorDict({"observation": obs, "action": torch.randint(0, 4, (B, T), generator=g),
                       "next": {"observation": obs + 1.0, "reward": torch.randn(B, T, 1, generator=g),
                                "terminated": terminated, "truncated": truncated, "done": terminated | truncated}},
                      batch_size=[B, T])


@pytest.mark.parametrize("n", [2, 4, 8])
def test_n_step_batch_matches_a_loop(n):
    gamma, B, T = 0.9, 12, 8
    batch = random_batch(B, T, seed=n)
    out = pilot.n_step_batch(batch, n, gamma)
    r, done = batch["next", "reward"].squeeze(-1), batch["next", "done"].squeeze(-1)
    ends = 0
    for b in range(B):
        for t in range(T):
            ret, m = 0.0, 0
            for k in range(min(n, T - t)):  # the window stops at the episode's end and at the batch's end
                ret += gamma ** k * float(r[b, t + k])
                m += 1
                if done[b, t + k]:
                    break
            last = t + m - 1
            assert float(out["next", "reward"][b, t]) == pytest.approx(ret, abs=1e-5)
            assert int(out["steps_to_next_obs"].reshape(B, T)[b, t]) == m
            assert torch.equal(out["next", "observation"][b, t], batch["next", "observation"][b, last])
            for key in ("terminated", "truncated", "done"):
                assert bool(out["next", key][b, t]) == bool(batch["next", key][b, last]), (key, b, t)
            ends += bool(batch["next", "terminated"][b, last]) and m > 1
    assert ends > 0  # some windows end in a terminal step after their first one: the case MultiStep leaves


def test_n_step_is_dqn_only():
    with pytest.raises(ValueError, match="n_step applies to dqn only"):
        pilot.run("qirl", 0, 10, n_step=4)
    with pytest.raises(ValueError, match="got n_step 9"):
        pilot.run("dqn", 0, 10, n_step=9)
    with pytest.raises(ValueError, match="tau applies to dqn only"):
        pilot.run("ppo", 0, 10, tau=0.1)
