"""Tests of envs/tabular.py: validation, step, constructors, value iteration, graph queries."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import deque

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import stats

from qirl_envs.random_graphs import random_chain_graph
from qirl_envs.tabular import (
    PROB_TOLERANCE,
    TabularMDP,
    deterministic_successors,
    greedy_path,
    greedy_policy,
    mdp_from_edges,
    mdp_from_gymnasium,
    reachable_states,
    shortest_path_lengths,
    step,
    validate_mdp,
    value_iteration,
)


def small_stochastic(dtype=torch.float64) -> TabularMDP:
    """3 states, 2 actions, 2 outcomes; state 2 terminal; state 1 has one valid action."""
    next_state = torch.tensor([[[1, 2], [0, 2]], [[2, 0], [1, 1]], [[2, 2], [2, 2]]])
    probs = torch.tensor([[[0.25, 0.75], [1.0, 0.0]], [[0.5, 0.5], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]], dtype=dtype)
    reward = torch.tensor([[[-1.0, 5.0], [0.0, 0.0]], [[3.0, -2.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]], dtype=dtype)
    action_mask = torch.tensor([[True, True], [True, False], [False, False]])
    terminal = torch.tensor([False, False, True])
    return TabularMDP(next_state, probs, reward, action_mask, terminal)


def replace(mdp, **kw):
    return dataclasses.replace(mdp, **kw)


# ---------------------------------------------------------------------------------------------
# validate_mdp
# ---------------------------------------------------------------------------------------------


def test_validate_accepts_valid_mdp():
    mdp = small_stochastic()
    assert validate_mdp(mdp) is mdp


def test_validate_rejects_non_mdp_and_non_tensor():
    with pytest.raises(TypeError, match="TabularMDP, got dict"):
        validate_mdp({})
    with pytest.raises(TypeError, match=r"mdp.reward must be a torch.Tensor, got list"):
        validate_mdp(replace(small_stochastic(), reward=[1.0]))


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("next_state", lambda m: m.next_state.to(torch.int32), r"next_state must be int64, got dtype torch.int32"),
        ("probs", lambda m: m.probs.to(torch.int64), r"probs must be a real floating dtype, got dtype torch.int64"),
        ("reward", lambda m: m.reward.to(torch.complex64), r"reward must be a real floating dtype, got dtype torch.complex64"),
        ("action_mask", lambda m: m.action_mask.to(torch.uint8), r"action_mask must be bool, got dtype torch.uint8"),
        ("terminal", lambda m: m.terminal.to(torch.int64), r"terminal must be bool, got dtype torch.int64"),
    ],
)
def test_validate_dtypes(field, value, message):
    mdp = small_stochastic()
    with pytest.raises(TypeError, match=message):
        validate_mdp(replace(mdp, **{field: value(mdp)}))


def test_validate_shapes():
    mdp = small_stochastic()
    with pytest.raises(ValueError, match=r"reward must have shape \(3, 2, 2\).*got \(3, 2, 1\)"):
        validate_mdp(replace(mdp, reward=mdp.reward[..., :1]))
    with pytest.raises(ValueError, match=r"action_mask must have shape \(3, 2\).*got \(3, 3\)"):
        validate_mdp(replace(mdp, action_mask=torch.ones(3, 3, dtype=torch.bool)))
    with pytest.raises(ValueError, match=r"terminal must have shape \(3,\).*got \(4,\)"):
        validate_mdp(replace(mdp, terminal=torch.zeros(4, dtype=torch.bool)))
    with pytest.raises(ValueError, match=r"next_state must have shape \[S, A, K\].*got \(3, 2\)"):
        validate_mdp(replace(mdp, next_state=mdp.next_state[..., 0]))


def test_validate_devices():
    mdp = small_stochastic()
    with pytest.raises(ValueError, match=r"mdp.terminal is on meta but mdp.next_state is on cpu"):
        validate_mdp(replace(mdp, terminal=mdp.terminal.to("meta")))


def test_validate_successor_range():
    mdp = small_stochastic()
    ns = mdp.next_state.clone()
    ns[1, 0, 1] = 7
    with pytest.raises(ValueError, match=r"next_state must lie in \[0, 3\), got 7 at \(state, action, outcome\) \(1, 0, 1\)"):
        validate_mdp(replace(mdp, next_state=ns))
    ns[1, 0, 1] = -1
    with pytest.raises(ValueError, match=r"got -1"):
        validate_mdp(replace(mdp, next_state=ns))


@pytest.mark.parametrize("field, bad", [("reward", math.nan), ("reward", math.inf), ("probs", math.nan), ("probs", -math.inf)])
def test_validate_non_finite(field, bad):
    mdp = small_stochastic()
    x = getattr(mdp, field).clone()
    x[0, 1, 1] = bad
    with pytest.raises(ValueError, match=rf"mdp.{field} contains a non-finite value {bad} at \(state, action, outcome\) \(0, 1, 1\)"):
        validate_mdp(replace(mdp, **{field: x}))


def test_validate_negative_probability():
    mdp = small_stochastic()
    p = mdp.probs.clone()
    p[0, 0] = torch.tensor([1.25, -0.25], dtype=p.dtype)
    with pytest.raises(ValueError, match=r"probs must be >= 0, got -0.25 at \(state, action, outcome\) \(0, 0, 1\)"):
        validate_mdp(replace(mdp, probs=p))


def test_validate_probabilities_sum_to_one_with_stated_tolerance():
    for dtype in (torch.float32, torch.float64):
        mdp = small_stochastic(dtype)
        tol = PROB_TOLERANCE[dtype]
        p = mdp.probs.clone()
        p[1, 0] = torch.tensor([0.5, 0.5 + tol / 4], dtype=torch.float64).to(dtype)
        validate_mdp(replace(mdp, probs=p))  # inside the tolerance
        p[1, 0] = torch.tensor([0.5, 0.4], dtype=dtype)
        with pytest.raises(ValueError, match=rf"within {tol}\); \(state, action\) \(1, 0\) sums to 0.9"):
            validate_mdp(replace(mdp, probs=p))
    # a masked action may have any (finite, non-negative) probabilities
    mdp = small_stochastic()
    p = mdp.probs.clone()
    p[1, 1] = torch.tensor([0.3, 0.3], dtype=p.dtype)
    validate_mdp(replace(mdp, probs=p))


def test_validate_non_terminal_without_actions():
    mdp = small_stochastic()
    mask = mdp.action_mask.clone()
    mask[1] = False
    with pytest.raises(ValueError, match=r"state 1 is not terminal but has no valid action"):
        validate_mdp(replace(mdp, action_mask=mask))


# ---------------------------------------------------------------------------------------------
# mdp_from_edges
# ---------------------------------------------------------------------------------------------


def test_mdp_from_edges_layout():
    edges = [(0, 0, 1), (0, 1, 2), (1, 0, 2)]
    mdp = mdp_from_edges(3, edges, terminal=[2], rewards=[1.0, 2.0, 3.0], dtype=torch.float64)
    assert mdp.next_state.shape == (3, 2, 1) and mdp.deterministic
    assert mdp.action_mask.tolist() == [[True, True], [True, False], [False, False]]
    assert mdp.terminal.tolist() == [False, False, True]
    for i, (s, a, t) in enumerate(edges):
        assert mdp.next_state[s, a, 0] == t and mdp.probs[s, a, 0] == 1 and mdp.reward[s, a, 0] == [1.0, 2.0, 3.0][i]
    assert mdp.next_state[1, 1, 0] == 1 and mdp.probs[1, 1, 0] == 0  # masked: self, p = 0
    reward_of = {(0, 0): 1.0, (0, 1): 2.0, (1, 0): 3.0}
    same = mdp_from_edges(3, torch.tensor(edges), terminal=torch.tensor([False, False, True]),
                          reward_fn=lambda s, a, t: reward_of[(s, a)], dtype=torch.float64)
    assert torch.equal(same.reward, mdp.reward) and torch.equal(same.next_state, mdp.next_state)
    wide = mdp_from_edges(3, edges, terminal=[2], rewards=[0, 0, 0], num_actions=4)
    assert wide.num_actions == 4 and not wide.action_mask[:, 2:].any()


@pytest.mark.parametrize(
    "edges, message",
    [
        ([(0, 1, 1)], r"actions of state 0 must be 0..0 \(contiguous\), got \[1\]"),
        ([(0, 0, 1), (0, 0, 2)], r"edge 1 \(0, 0, 2\): state 0 already has action 0"),
        ([(0, 0, 5)], r"edge 0 \(0, 0, 5\): target 5 outside \[0, 3\)"),
        ([(-1, 0, 1)], r"source -1 outside"),
        ([(0, -1, 1)], r"action -1 is negative"),
        ([(0, 0)], r"edge 0 must be \(source, action, target\), got \(0, 0\)"),
    ],
)
def test_mdp_from_edges_errors(edges, message):
    with pytest.raises(ValueError, match=message):
        mdp_from_edges(3, edges, terminal=[2], reward_fn=lambda s, a, t: -1.0)


def test_mdp_from_edges_argument_errors():
    with pytest.raises(ValueError, match="exactly one of rewards"):
        mdp_from_edges(2, [(0, 0, 1)], terminal=[1])
    with pytest.raises(ValueError, match=r"one value per edge \(1\), got 2"):
        mdp_from_edges(2, [(0, 0, 1)], terminal=[1], rewards=[1, 2])
    with pytest.raises(TypeError, match=r"edge 0 must hold integers.*0.5"):
        mdp_from_edges(2, [(0, 0, 0.5)], terminal=[1], rewards=[1])
    with pytest.raises(TypeError, match=r"terminal must be state indices or a bool tensor \[2\], got a list of bools"):
        mdp_from_edges(2, [(0, 0, 1)], terminal=[False, True], rewards=[1])
    with pytest.raises(ValueError, match=r"terminal state 9 outside \[0, 2\)"):
        mdp_from_edges(2, [(0, 0, 1)], terminal=[9], rewards=[1])
    with pytest.raises(ValueError, match=r"state 1 is not terminal but has no valid action"):
        mdp_from_edges(2, [(0, 0, 1)], terminal=[], rewards=[1])


# ---------------------------------------------------------------------------------------------
# step against a plain loop
# ---------------------------------------------------------------------------------------------


def loop_step(mdp, states, actions, us):
    """One transition per learner, written with Python lists (inverse CDF over outcomes)."""
    out = []
    for s, a, u in zip(states, actions, us):
        p = mdp.probs[s, a].tolist()
        total, acc, k = sum(p), 0.0, None
        for j, pj in enumerate(p):
            acc += pj
            if pj > 0 and u * total < acc:
                k = j
                break
        if k is None:  # round-off at the top of the CDF: the last positive outcome
            k = max(j for j, pj in enumerate(p) if pj > 0)
        t = int(mdp.next_state[s, a, k])
        out.append((t, float(mdp.reward[s, a, k]), bool(mdp.terminal[t])))
    return out


def random_valid_pairs(mdp, n, gen):
    live = (~mdp.terminal).nonzero().flatten()
    states = live[torch.randint(len(live), (n,), generator=gen)]
    counts = mdp.action_mask[states].sum(-1)
    actions = (torch.rand(n, generator=gen) * counts).long()  # valid actions are 0..n_s-1 here
    return states, actions


def test_step_matches_loop_deterministic():
    gen = torch.Generator().manual_seed(0)
    mdp = random_chain_graph(seed=3)
    states, actions = random_valid_pairs(mdp, 500, gen)
    ns, r, term = step(mdp, states, actions)
    expected = loop_step(mdp, states.tolist(), actions.tolist(), [0.0] * 500)
    assert list(zip(ns.tolist(), r.tolist(), term.tolist())) == expected


def test_step_matches_loop_stochastic():
    gen = torch.Generator().manual_seed(1)
    P = gym.make("FrozenLake-v1").unwrapped.P
    mdp = mdp_from_gymnasium(P, 16, 4, dtype=torch.float64)
    states = torch.randint(16, (2000,), generator=gen)
    states = states[~mdp.terminal[states]]
    actions = torch.randint(4, states.shape, generator=gen)
    u = torch.rand(states.shape, generator=gen, dtype=torch.float64)
    ns, r, term = step(mdp, states, actions, u)
    expected = loop_step(mdp, states.tolist(), actions.tolist(), u.tolist())
    assert list(zip(ns.tolist(), r.tolist(), term.tolist())) == expected


def test_step_outcome_frequencies_chi_square():
    # one pair with outcome probabilities (0.2, 0, 0.5, 0.3): a zero-probability outcome in the middle
    mdp = TabularMDP(
        next_state=torch.tensor([[[1, 2, 3, 4]], [[0, 0, 0, 0]], [[0, 0, 0, 0]], [[0, 0, 0, 0]], [[0, 0, 0, 0]]]),
        probs=torch.tensor([[[0.2, 0.0, 0.5, 0.3]]] + [[[1.0, 0.0, 0.0, 0.0]]] * 4),
        reward=torch.zeros(5, 1, 4),
        action_mask=torch.ones(5, 1, dtype=torch.bool),
        terminal=torch.zeros(5, dtype=torch.bool),
    )
    validate_mdp(mdp)
    n = 20000
    gen = torch.Generator().manual_seed(1234)
    u = torch.rand(n, generator=gen)
    ns, _, _ = step(mdp, torch.zeros(n, dtype=torch.int64), torch.zeros(n, dtype=torch.int64), u)
    counts = torch.bincount(ns, minlength=5).tolist()
    assert counts[0] == 0 and counts[2] == 0  # never the zero-probability outcome
    observed = [counts[1], counts[3], counts[4]]
    test = stats.chisquare(observed, f_exp=[0.2 * n, 0.5 * n, 0.3 * n])
    assert test.pvalue > 1e-3, (observed, test)
    # u at the top of [0, 1) must not land on a zero-probability padding outcome
    top = torch.tensor([1.0 - 2**-24, 0.9999999])
    ns, _, _ = step(mdp, torch.zeros(2, dtype=torch.int64), torch.zeros(2, dtype=torch.int64), top)
    assert ns.tolist() == [4, 4]


# ---------------------------------------------------------------------------------------------
# value iteration
# ---------------------------------------------------------------------------------------------


def hand_mdp():
    """0 -a0-> 2 (r 1); 0 -a1-> 1 (r 0); 0 -a2-> {2 (r 4), 0 (r 0)} w.p. 1/2; 1 -a0-> 2 (r 10); 2 terminal."""
    next_state = torch.tensor([[[2, 2], [1, 1], [2, 0]], [[2, 2], [1, 1], [1, 1]], [[2, 2], [2, 2], [2, 2]]])
    probs = torch.tensor([[[1, 0], [1, 0], [0.5, 0.5]], [[1, 0], [0, 0], [0, 0]], [[0, 0], [0, 0], [0, 0]]], dtype=torch.float64)
    reward = torch.tensor([[[1, 0], [0, 0], [4, 0]], [[10, 0], [0, 0], [0, 0]], [[0, 0], [0, 0], [0, 0]]], dtype=torch.float64)
    mask = torch.tensor([[True, True, True], [True, False, False], [False, False, False]])
    return validate_mdp(TabularMDP(next_state, probs, reward, mask, torch.tensor([False, False, True])))


def test_value_iteration_hand_solved():
    V, Q = value_iteration(hand_mdp(), gamma=0.9)
    # V(1) = 10; Q(0,0) = 1; Q(0,1) = 0.9 * 10 = 9; Q(0,2) = 0.5 * 4 + 0.5 * 0.9 * V(0) = 2 + 0.45 * 9
    assert V.tolist() == pytest.approx([9.0, 10.0, 0.0], abs=1e-9)
    assert Q[0].tolist() == pytest.approx([1.0, 9.0, 2 + 0.45 * 9], abs=1e-9)
    assert Q[1, 0].item() == pytest.approx(10.0) and torch.isneginf(Q[1, 1:]).all() and torch.isneginf(Q[2]).all()
    assert greedy_policy(Q).tolist() == [1, 0, -1]


def random_stochastic_mdp(S, A, K, gen):
    next_state = torch.randint(S, (S, A, K), generator=gen)
    probs = torch.rand(S, A, K, generator=gen, dtype=torch.float64)
    probs = probs / probs.sum(-1, keepdim=True)
    reward = torch.randn(S, A, K, generator=gen, dtype=torch.float64)
    mask = torch.rand(S, A, generator=gen) < 0.7
    mask[:, 0] = True
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[S - 1] = True
    return validate_mdp(TabularMDP(next_state, probs, reward, mask, terminal))


def brute_force_values(mdp, gamma):
    """max over all deterministic policies of their exact values (linear solves, plain numpy)."""
    S = mdp.num_states
    p, r, ns = mdp.probs.numpy(), mdp.reward.numpy(), mdp.next_state.numpy()
    mask, term = mdp.action_mask.numpy(), mdp.terminal.numpy()
    choices = [[a for a in range(mdp.num_actions) if mask[s, a]] if not term[s] else [None] for s in range(S)]
    best = np.full(S, -np.inf)
    for policy in itertools.product(*choices):
        T, R = np.zeros((S, S)), np.zeros(S)
        for s, a in enumerate(policy):
            if a is None:
                continue
            for k in range(mdp.num_outcomes):
                T[s, ns[s, a, k]] += p[s, a, k]
                R[s] += p[s, a, k] * r[s, a, k]
        T[:, term] = 0.0  # V(terminal) = 0
        v = np.linalg.solve(np.eye(S) - gamma * T, R)
        best = np.maximum(best, v)
    return best


def test_value_iteration_against_brute_force():
    gen = torch.Generator().manual_seed(7)
    for _ in range(3):
        mdp = random_stochastic_mdp(5, 3, 2, gen)
        V, Q = value_iteration(mdp, gamma=0.8, tol=1e-12)
        np.testing.assert_allclose(V.numpy(), brute_force_values(mdp, 0.8), atol=1e-8)
        # Bellman consistency of Q written as a loop
        for s in range(5):
            for a in range(3):
                if not mdp.action_mask[s, a]:
                    assert Q[s, a] == -math.inf
                elif mdp.terminal[s]:
                    assert Q[s, a] == 0.0  # nothing steps from a terminal state
                else:
                    q = sum(float(mdp.probs[s, a, k]) * (float(mdp.reward[s, a, k]) + 0.8 * float(V[mdp.next_state[s, a, k]])) for k in range(2))
                    assert Q[s, a].item() == pytest.approx(q, abs=1e-9)


def test_value_iteration_errors():
    with pytest.raises(ValueError, match=r"gamma must lie in \(0, 1\], got 1.5"):
        value_iteration(hand_mdp(), 1.5)
    loop = mdp_from_edges(2, [(0, 0, 0), (0, 1, 1)], terminal=[1], rewards=[1.0, 0.0])  # reward 1 forever
    with pytest.raises(RuntimeError, match="did not converge in 50 sweeps"):
        value_iteration(loop, 1.0, max_iters=50)


def test_greedy_policy_follows_shortest_paths_on_chain_graphs():
    # -1 per step, +100 at the goal: the optimal policy takes a shortest path
    for seed in range(3):
        mdp = random_chain_graph(seed=seed, dtype=torch.float64)
        _, Q = value_iteration(mdp, 0.99)
        policy = greedy_policy(Q)
        d = shortest_path_lengths(mdp)
        for s in (0, 14, 18, 23):
            states, reached = greedy_path(mdp, policy, s, 100)
            assert reached and len(states) - 1 == d[s]


# ---------------------------------------------------------------------------------------------
# shortest paths, greedy paths, reachability
# ---------------------------------------------------------------------------------------------


def plain_bfs(succ, terminal, start):
    """Fewest transitions from start to any terminal state, over lists; -1 if none."""
    dist = {start: 0}
    queue = deque([start])
    while queue:
        s = queue.popleft()
        if terminal[s]:
            return dist[s]
        for t in succ[s]:
            if t not in dist:
                dist[t] = dist[s] + 1
                queue.append(t)
    return -1


def successor_lists(mdp):
    return [[int(mdp.next_state[s, a, 0]) for a in range(mdp.num_actions) if mdp.action_mask[s, a]] for s in range(mdp.num_states)]


def test_shortest_paths_match_plain_bfs():
    graphs = [random_chain_graph(seed=s) for s in range(3)]
    graphs.append(mdp_from_gymnasium(gym.make("CliffWalking-v1").unwrapped.P, 48, 4))
    # a graph with a trap: 3 <-> 4 never reach the terminal state 2
    graphs.append(mdp_from_edges(5, [(0, 0, 1), (0, 1, 3), (1, 0, 2), (3, 0, 4), (4, 0, 3)], terminal=[2], rewards=[0] * 5))
    for mdp in graphs:
        succ, term = successor_lists(mdp), mdp.terminal.tolist()
        expected = [plain_bfs(succ, term, s) for s in range(mdp.num_states)]
        assert shortest_path_lengths(mdp).tolist() == expected
        assert shortest_path_lengths(mdp, [0, 1]).tolist() == expected[:2]
        assert shortest_path_lengths(mdp, 1).item() == expected[1]
    assert shortest_path_lengths(graphs[-1]).tolist() == [2, 1, 0, -1, -1]


def test_shortest_paths_reject_stochastic_mdps():
    with pytest.raises(ValueError, match=r"stochastic: \(state, action\) \(0, 0\) has 2 outcomes"):
        shortest_path_lengths(small_stochastic())
    # K > 1 but a single positive outcome per pair counts as deterministic
    det = mdp_from_gymnasium(gym.make("FrozenLake-v1", is_slippery=False).unwrapped.P, 16, 4)
    assert deterministic_successors(det).shape == (16, 4)


def test_greedy_path():
    mdp = mdp_from_edges(4, [(0, 0, 1), (0, 1, 3), (1, 0, 2), (1, 1, 0), (2, 0, 3)], terminal=[3], rewards=[0] * 5)
    states, reached = greedy_path(mdp, torch.tensor([0, 0, 0, -1]), 0, 10)
    assert states.tolist() == [0, 1, 2, 3] and reached
    states, reached = greedy_path(mdp, torch.tensor([0, 1, 0, -1]), 0, 5)  # 0 <-> 1 forever
    assert states.tolist() == [0, 1, 0, 1, 0, 1] and not reached
    with pytest.raises(ValueError, match=r"action_per_state\[2\] = 1 is not a valid action of state 2"):
        greedy_path(mdp, torch.tensor([0, 0, 1, 0]), 0, 10)
    with pytest.raises(ValueError, match=r"start must lie in \[0, 4\), got 4"):
        greedy_path(mdp, torch.tensor([0, 0, 0, 0]), 4, 10)


def test_reachable_states_match_plain_search():
    mdps = [random_chain_graph(seed=s) for s in range(3)]
    mdps.append(mdp_from_gymnasium(gym.make("FrozenLake-v1").unwrapped.P, 16, 4))  # stochastic support
    for mdp in mdps:
        succ = [
            sorted({int(mdp.next_state[s, a, k]) for a in range(mdp.num_actions) for k in range(mdp.num_outcomes)
                    if mdp.action_mask[s, a] and mdp.probs[s, a, k] > 0})
            for s in range(mdp.num_states)
        ]
        for start in (0, 5):
            seen, stack = {start}, [start]
            while stack:
                s = stack.pop()
                if mdp.terminal[s]:
                    continue
                for t in succ[s]:
                    if t not in seen:
                        seen.add(t)
                        stack.append(t)
            got = reachable_states(mdp, start)
            assert got.dtype == torch.bool and set(got.nonzero().flatten().tolist()) == seen
    assert reachable_states(mdps[0], [0, 5]).equal(reachable_states(mdps[0], 0) | reachable_states(mdps[0], 5))
    with pytest.raises(ValueError, match=r"start must lie in \[0, 58\), got 99"):
        reachable_states(mdps[0], 99)


# ---------------------------------------------------------------------------------------------
# Gymnasium toy_text conversion, checked against the Gymnasium envs themselves
# ---------------------------------------------------------------------------------------------


def gym_step(env, s, a):
    env.s = s
    obs, r, terminated, _, _ = env.step(a)
    return int(obs), float(r), bool(terminated)


@pytest.mark.parametrize("make", [lambda: gym.make("FrozenLake-v1", is_slippery=False), lambda: gym.make("CliffWalking-v1"),
                                  lambda: gym.make("FrozenLake8x8-v1", is_slippery=False)])
def test_gymnasium_deterministic_conversion_matches_env(make):
    env = make().unwrapped
    env.reset(seed=0)
    S, A = env.observation_space.n, env.action_space.n
    mdp = mdp_from_gymnasium(env.P, S, A)
    assert mdp.deterministic
    for s in range(S):
        if mdp.terminal[s]:
            continue
        for a in range(A):
            ns, r, term = step(mdp, torch.tensor([s]), torch.tensor([a]))
            assert (int(ns), float(r), bool(term)) == gym_step(env, s, a), (s, a)


def test_cliffwalking_goal_is_terminal_and_cliff_is_not():
    mdp = mdp_from_gymnasium(gym.make("CliffWalking-v1").unwrapped.P, 48, 4)
    assert mdp.terminal.nonzero().flatten().tolist() == [47]
    ns, r, term = step(mdp, torch.tensor([36]), torch.tensor([1]))  # step into the cliff
    assert (int(ns), float(r), bool(term)) == (36, -100.0, False)


def test_frozenlake_slippery_conversion_matches_env_statistics():
    env = gym.make("FrozenLake-v1").unwrapped
    env.reset(seed=123)
    mdp = mdp_from_gymnasium(env.P, 16, 4, dtype=torch.float64)
    assert mdp.num_outcomes == 3
    # P[0][0] lists state 0 twice (1/3 + 1/3) and state 4 once
    support = {(int(mdp.next_state[0, 0, k]), round(float(mdp.probs[0, 0, k]), 9)) for k in range(3) if mdp.probs[0, 0, k] > 0}
    assert support == {(0, round(2 / 3, 9)), (4, round(1 / 3, 9))}
    n = 300
    for s in range(16):
        if mdp.terminal[s]:
            continue
        for a in range(4):
            counts: dict[tuple, int] = {}
            for _ in range(n):
                key = gym_step(env, s, a)
                counts[key] = counts.get(key, 0) + 1
            expected = {}
            for k in range(3):
                p = float(mdp.probs[s, a, k])
                if p > 0:
                    t = int(mdp.next_state[s, a, k])
                    key = (t, float(mdp.reward[s, a, k]), bool(mdp.terminal[t]))
                    expected[key] = expected.get(key, 0.0) + p
            assert set(counts) == set(expected), (s, a)
            keys = sorted(expected)
            if len(keys) > 1:
                test = stats.chisquare([counts[k] for k in keys], f_exp=[expected[k] * n for k in keys])
                assert test.pvalue > 1e-4, (s, a, counts, expected)


def test_mdp_from_gymnasium_errors():
    with pytest.raises(ValueError, match="P has no entry for state 1"):
        mdp_from_gymnasium({0: {0: [(1.0, 0, 0.0, False)]}}, 2, 1)
    # state 1 entered both with terminated=True and terminated=False: the transition form (it used to be refused)
    P = {0: {0: [(1.0, 1, 0.0, True)], 1: [(1.0, 1, 0.0, False)]}, 1: {0: [(1.0, 1, 0.0, True)]}}
    both = mdp_from_gymnasium(P, 2, 2)
    assert both.per_transition and both.terminated[:, :, 0].tolist() == [[True, False], [True, False]]
    assert both.terminal.tolist() == [False, False]  # no state is entered only terminally
    with pytest.raises(ValueError, match=r"P\[0\]\[0\]\[0\] has next_state 5 outside \[0, 1\)"):
        mdp_from_gymnasium({0: {0: [(1.0, 5, 0.0, False)]}}, 1, 1)
    with pytest.raises(ValueError, match=r"P\[0\] has action 3 outside \[0, 1\)"):
        mdp_from_gymnasium({0: {3: [(1.0, 0, 0.0, False)]}}, 1, 1)
    with pytest.raises(ValueError, match=r"\(state, action\) \(0, 0\) sums to 0.5"):
        mdp_from_gymnasium({0: {0: [(0.5, 0, 0.0, False)]}}, 1, 1)
