"""Tests of envs/torchrl_env.py (TabularEnv) against plain loops over the MDP tables."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch
from scipy import stats
from torchrl.envs.utils import check_env_specs, step_mdp

from qirl_envs.markov58 import MARKOV58_GOAL, MARKOV58_STARTS, load_markov58
from qirl_envs.tabular import mdp_from_edges, mdp_from_gymnasium
from qirl_envs.torchrl_env import MaskedRandomPolicy, TabularEnv


@pytest.fixture(scope="module")
def chain():
    return load_markov58()


@pytest.fixture(scope="module")
def frozen():
    return mdp_from_gymnasium(gym.make("FrozenLake-v1").unwrapped.P, 16, 4)


def starts4(B):
    return torch.tensor(MARKOV58_STARTS).repeat(B // 4)


@pytest.mark.parametrize("obs_encoding", ["index", "one_hot"])
@pytest.mark.parametrize("action_encoding", ["index", "one_hot"])
def test_check_env_specs(chain, frozen, obs_encoding, action_encoding):
    for mdp, starts in ((chain, starts4(8)), (frozen, 0)):
        env = TabularEnv(mdp, 8, starts, max_episode_steps=4, obs_encoding=obs_encoding, action_encoding=action_encoding, seed=0)
        check_env_specs(env, break_when_any_done="both")
        td = env.reset()
        S = mdp.num_states
        assert td["observation"].shape == ((8,) if obs_encoding == "index" else (8, S))
        assert td["action_mask"].dtype == torch.bool and td["action_mask"].shape == (8, mdp.num_actions)


def to_index(x, encoding):
    return x if encoding == "index" else x.argmax(-1)


@pytest.mark.parametrize("mdp_name, obs_encoding", [("chain", "index"), ("frozen", "one_hot")])
def test_rollout_matches_plain_loop(request, mdp_name, obs_encoding):
    """Replay a random rollout transition by transition with Python lists over the tables."""
    mdp = request.getfixturevalue(mdp_name)
    B, T, horizon = 8, 60, 12
    starts = starts4(B) if mdp_name == "chain" else torch.zeros(B, dtype=torch.int64)
    env = TabularEnv(mdp, B, starts, max_episode_steps=horizon, obs_encoding=obs_encoding, seed=5)
    torch.manual_seed(0)
    r = env.rollout(T, break_when_any_done=False)
    assert r.batch_size == (B, T)
    obs, nxt = to_index(r["observation"], obs_encoding), to_index(r["next", "observation"], obs_encoding)
    mask_table = mdp.action_mask.tolist()
    for b in range(B):
        count = 0
        for t in range(T):
            s, a, s2 = int(obs[b, t]), int(r["action"][b, t]), int(nxt[b, t])
            assert mask_table[s][a], "rand_action sampled a masked action"
            assert r["action_mask"][b, t].tolist() == mask_table[s]
            assert r["step_count"][b, t, 0] == count
            outcomes = [k for k in range(mdp.num_outcomes) if mdp.probs[s, a, k] > 0 and mdp.next_state[s, a, k] == s2]
            assert outcomes, f"({s}, {a}) cannot lead to {s2}"
            assert float(r["next", "reward"][b, t, 0]) in {float(mdp.reward[s, a, k]) for k in outcomes}
            term = bool(mdp.terminal[s2])
            count += 1
            trunc = not term and count >= horizon
            assert bool(r["next", "terminated"][b, t, 0]) == term
            assert bool(r["next", "truncated"][b, t, 0]) == trunc
            assert bool(r["next", "done"][b, t, 0]) == (term or trunc)
            if t + 1 < T:
                if term or trunc:  # partial reset: the learner restarts, the others go on
                    assert int(obs[b, t + 1]) == int(starts[b]) and r["step_count"][b, t + 1, 0] == 0
                    count = 0
                else:
                    assert int(obs[b, t + 1]) == s2


def test_stochastic_transitions_are_seeded(frozen):
    def run(seed):
        env = TabularEnv(frozen, 16, 0, max_episode_steps=20, seed=seed)
        actions = torch.Generator().manual_seed(3)
        td = env.reset()
        states = []
        for _ in range(40):
            td["action"] = torch.randint(4, (16,), generator=actions)
            td = env.step_and_maybe_reset(td)[1]
            states.append(td["observation"].clone())
        return torch.stack(states)

    a, b, c = run(1), run(1), run(2)
    assert torch.equal(a, b) and not torch.equal(a, c)
    env = TabularEnv(frozen, 16, 0, seed=1)
    env.set_seed(9)
    g1 = torch.rand(5, generator=env._rng)
    env.set_seed(9)
    assert torch.equal(g1, torch.rand(5, generator=env._rng))


def test_partial_reset(chain):
    env = TabularEnv(chain, 4, starts4(4), seed=0)
    td = env.reset()
    td["action"] = torch.zeros(4, dtype=torch.int64)
    td = step_mdp(env.step(td))
    moved = td["observation"].clone()
    assert not torch.equal(moved, starts4(4))
    reset = torch.tensor([[True], [False], [True], [False]])
    td["_reset"] = reset  # torchrl's partial reset: the current data plus the mask
    out = env.reset(td)
    expected = torch.where(reset.squeeze(-1), starts4(4), moved)
    assert torch.equal(out["observation"], expected) and torch.equal(env.state, expected)
    assert out["step_count"].squeeze(-1).tolist() == [0, 1, 0, 1]
    assert torch.equal(out["action_mask"], chain.action_mask[expected])


def test_truncation_is_not_termination():
    # 0 -> 1 -> 2 (terminal): from 0 the goal is entered at step 2, from 1 at step 1; horizon 2
    mdp = mdp_from_edges(4, [(0, 0, 1), (1, 0, 2), (3, 0, 0)], terminal=[2], rewards=[-1.0, 100.0, -1.0])
    env = TabularEnv(mdp, 3, torch.tensor([0, 3, 1]), max_episode_steps=2, seed=0)
    td = env.reset()
    td["action"] = torch.zeros(3, dtype=torch.int64)
    td = env.step(td)
    assert td["next", "terminated"].flatten().tolist() == [False, False, True]
    assert td["next", "truncated"].flatten().tolist() == [False, False, False]
    assert td["next", "reward"].flatten().tolist() == [-1.0, -1.0, 100.0]
    td = step_mdp(td)
    td["_reset"] = torch.tensor([[False], [False], [True]])
    td = env.reset(td)
    td["action"] = torch.zeros(3, dtype=torch.int64)
    td = env.step(td)
    # learner 0 enters the goal at step 2 (terminated, not truncated); learner 1 is cut at step 2;
    # learner 2 (reset) enters the goal again at its step 1
    assert td["next", "terminated"].flatten().tolist() == [True, False, True]
    assert td["next", "truncated"].flatten().tolist() == [False, True, False]
    assert td["next", "done"].flatten().tolist() == [True, True, True]
    assert td["next", "observation"].tolist() == [2, 1, 2]  # the real last state, not a reset one
    assert td["next", "step_count"].flatten().tolist() == [2, 2, 1]


def test_invalid_actions_raise(chain):
    env = TabularEnv(chain, 4, starts4(4), seed=0)
    td = env.reset()
    n = chain.action_mask[starts4(4)].sum(-1)
    b = int(n.argmin())
    action = torch.zeros(4, dtype=torch.int64)
    action[b] = int(n[b])  # the first masked action of learner b's state
    td["action"] = action
    with pytest.raises(ValueError, match=rf"invalid action {int(n[b])} for learner {b} in state {int(starts4(4)[b])}"):
        env.step(td)
    td["action"] = torch.tensor([0, 0, 7, 0])
    with pytest.raises(ValueError, match=r"invalid action 7 for learner 2: actions lie in \[0, 4\)"):
        env.step(td)
    td["action"] = torch.tensor([0, -1, 0, 0])
    with pytest.raises(ValueError, match=r"invalid action -1 for learner 1"):
        env.step(td)
    hot = TabularEnv(chain, 2, 0, action_encoding="one_hot", seed=0)
    td = hot.reset()
    td["action"] = torch.tensor([[1, 0, 0, 0], [1, 1, 0, 0]])
    with pytest.raises(ValueError, match=r"one-hot action of learner 1 is not one-hot: \[1, 1, 0, 0\]"):
        hot.step(td)


def test_stepping_a_terminal_learner_raises():
    mdp = mdp_from_edges(2, [(0, 0, 1)], terminal=[1], rewards=[1.0])
    env = TabularEnv(mdp, 2, 0, seed=0)
    td = env.reset()
    td["action"] = torch.zeros(2, dtype=torch.int64)
    td = step_mdp(env.step(td))
    assert td["action_mask"].tolist() == [[False], [False]]
    env.rand_action(td)  # still samples (the spec mask allows everything in terminal states)
    with pytest.raises(ValueError, match=r"learner 0 is in terminal state 1: reset it before stepping"):
        env.step(td)


def test_rand_action_respects_the_mask(chain):
    B = 400
    env = TabularEnv(chain, B, starts4(B), seed=0)
    td = env.reset()
    torch.manual_seed(0)
    for t in range(5):
        td = env.rand_action(td)
        valid = chain.action_mask[env.state, td["action"]]
        assert valid.all()
        if t == 0:  # 100 learners per start state: every valid action of each start shows up
            for s in MARKOV58_STARTS:
                got = set(td["action"][env.state == s].tolist())
                assert got == set(chain.action_mask[s].nonzero().flatten().tolist())
        td = env.step_and_maybe_reset(td)[1]


def test_constructor_errors(chain):
    with pytest.raises(ValueError, match=rf"start state {MARKOV58_GOAL} is terminal"):
        TabularEnv(chain, 2, MARKOV58_GOAL)
    with pytest.raises(ValueError, match=r"start_states must have shape \(3,\), got \(2,\)"):
        TabularEnv(chain, 3, torch.tensor([0, 1]))
    with pytest.raises(ValueError, match=r"start_states must lie in \[0, 58\), got 58"):
        TabularEnv(chain, 1, 58)
    with pytest.raises(TypeError, match=r"start_states must be an int or an int64 tensor"):
        TabularEnv(chain, 1, torch.tensor([0.0]))
    with pytest.raises(ValueError, match=r"obs_encoding must be one of \('index', 'one_hot'\), got 'onehot'"):
        TabularEnv(chain, 1, 0, obs_encoding="onehot")
    with pytest.raises(ValueError, match=r"max_episode_steps must be >= 1 or None, got 0"):
        TabularEnv(chain, 1, 0, max_episode_steps=0)


def test_env_exposes_the_mdp(chain):
    env = TabularEnv(chain, 2, 0)
    assert env.mdp.next_state.shape == (58, 4, 1) and torch.equal(env.mdp.next_state, chain.next_state)
    assert torch.equal(env.start_states, torch.zeros(2, dtype=torch.int64))


@pytest.mark.filterwarnings("ignore:Creating .* which inherits from WeightUpdaterBase is deprecated")
@pytest.mark.parametrize("action_encoding", ["index", "one_hot"])
def test_masked_random_policy_in_a_collector(chain, action_encoding):
    from torchrl.collectors import Collector

    env = TabularEnv(chain, 8, starts4(8), max_episode_steps=50, action_encoding=action_encoding, seed=0)
    policy = MaskedRandomPolicy(action_encoding, generator=torch.Generator().manual_seed(0))
    collector = Collector(env, policy, frames_per_batch=400, total_frames=800, auto_register_policy_transforms=False)
    counts = torch.zeros(58, 4)
    for batch in collector:
        assert batch.batch_size == (8, 50)
        obs, act = batch["observation"].flatten(), to_index(batch["action"], action_encoding).flatten()
        assert chain.action_mask[obs, act].all()
        counts.index_put_((obs, act), torch.ones_like(obs, dtype=torch.float32), accumulate=True)
    collector.shutdown()
    # uniform over A(s): chi-square over the (state, action) counts of well-visited states
    n_s = chain.action_mask.sum(-1)
    visits = counts.sum(-1)
    well = (visits >= 10 * n_s) & (n_s > 1)
    assert well.sum() >= 5
    observed = counts[well][chain.action_mask[well]]
    expected = (visits / n_s)[well].repeat_interleave(n_s[well])
    test = stats.chisquare(observed.numpy(), expected.numpy(), ddof=0)
    assert test.pvalue > 1e-3, test
