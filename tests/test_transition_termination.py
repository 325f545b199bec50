"""Gymnasium's transition-level termination (``TabularMDP.terminated [S, A, K]``) on every consumer.

The hand-made MDP :func:`both_ways` enters state 3 both with and without termination, so the
state form (``terminal [S]``) cannot express it. Checked here: every backend (readable, fused,
native) for QiRL (paper and matched+shrink), TDControl and Q-learning against the readable path
and the readable path against the plain loop of ``tests/oracles.py``; that the state form and an
explicit transition form of the same MDP run bit for bit the same; Taxi-v4 (converted, learned by
native Q-learning); the TorchRL env; value iteration and exact policy evaluation against brute
force; the planning and reachability helpers; and the validation of the new field.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import random_mdp, small_chain
from oracles import loop_learner, paper_schedule
from test_native import assert_every_step_agrees
from tensordict import TensorDict

from qirl_envs import (MaskedRandomPolicy, TabularEnv, TabularMDP, deterministic_successors, deterministic_terminated,
                       evaluate_policy, greedy_path, greedy_policy, mdp_from_gymnasium, reachable_states,
                       shortest_path_lengths, step, validate_mdp, value_iteration)
from qirl_torch import Hyperparameters, QLearning, TabularLearner, TDControl, native
from qirl_torch.configs import make_qirl
from qirl_torch.evaluation import greedy_path_lengths
from qirl_torch.validation import check_reachable_actions
from qirl_torch.validation import reachable_states as learner_reachable_states

BACKENDS = ("readable", "fused") + (("native",) if native.available() else ())
ALGORITHMS = ("paper", "matched+shrink", "td", "td_boltzmann", "q", "q_boltzmann")


def both_ways(dtype=torch.float32, deterministic: bool = False) -> TabularMDP:
    """5 states, 3 actions, 2 outcomes; state 3 is entered with and without termination, 4 is terminal.

    s0: a0 -> 1 (r -1); a1 -> {2 (p .7, r -1), 3 (p .3, r 2, terminates)}
    s1: a0 -> 3 (r 10, terminates); a1 -> 2 (r -1); a2 -> {3 (p .5, r 0), 0 (p .5, r -1)}
    s2: a0 -> 3 (r -1, does not terminate); a1 -> 0 (r -2)
    s3: a0 -> 4 (r 5, terminates; 4 is terminal); a1 -> 1 (r -1); a2 -> 3 (r -0.5)
    s4: terminal, no actions.
    ``deterministic``: K = 1, s0/a1 -> 3 (terminates), s1/a2 -> 3 (does not).
    """
    S, A, K = 5, 3, (1 if deterministic else 2)
    nxt = torch.arange(S).view(S, 1, 1).repeat(1, A, K)
    probs = torch.zeros(S, A, K, dtype=torch.float64)
    rew = torch.zeros(S, A, K, dtype=torch.float64)
    done = torch.zeros(S, A, K, dtype=torch.bool)
    mask = torch.zeros(S, A, dtype=torch.bool)
    spec = {
        (0, 0): [(1.0, 1, -1.0, False)],
        (0, 1): [(0.7, 2, -1.0, False), (0.3, 3, 2.0, True)],
        (1, 0): [(1.0, 3, 10.0, True)],
        (1, 1): [(1.0, 2, -1.0, False)],
        (1, 2): [(0.5, 3, 0.0, False), (0.5, 0, -1.0, False)],
        (2, 0): [(1.0, 3, -1.0, False)],
        (2, 1): [(1.0, 0, -2.0, False)],
        (3, 0): [(1.0, 4, 5.0, True)],
        (3, 1): [(1.0, 1, -1.0, False)],
        (3, 2): [(1.0, 3, -0.5, False)],
    }
    if deterministic:
        spec[(0, 1)], spec[(1, 2)] = [(1.0, 3, 2.0, True)], [(1.0, 3, 0.0, False)]
    for (s, a), outs in spec.items():
        mask[s, a] = True
        for k in range(K):  # padding: zero-probability copies of the first outcome
            p, t, r, d = outs[k] if k < len(outs) else (0.0, *outs[0][1:])
            probs[s, a, k], nxt[s, a, k], rew[s, a, k], done[s, a, k] = p, t, r, d
    terminal = torch.tensor([False, False, False, False, True])
    return validate_mdp(TabularMDP(nxt, probs.to(dtype), rew.to(dtype), mask, terminal, terminated=done))


def transition_form(mdp: TabularMDP) -> TabularMDP:
    """The same MDP with its termination written out per transition."""
    return dataclasses.replace(mdp, terminated=mdp.terminal[mdp.next_state].clone())


def algorithm(name, mdp, dtype=torch.complex64):
    if name in ("paper", "matched+shrink"):
        return make_qirl(name, dtype=dtype)
    selection = "boltzmann" if name.endswith("boltzmann") else "epsilon_greedy"
    return TDControl(mdp, selection) if name.startswith("td") else QLearning(mdp.action_mask, selection)


def hparams(name, B=6):
    phases = dict(phi1=math.pi, phi2=math.pi) if name in ("paper", "matched+shrink") else dict(phi1=2.0, phi2=1.2)
    return Hyperparameters.create(B, eta=[0.1, 0.3, 0.5, 0.2, 0.4, 0.6][:B], gamma=0.9, k=0.05, epsilon=0.2,
                                  temperature=[1.0, 2.0, 0.5, 1.0, 3.0, 1.5][:B], start_state=[0, 1, 2, 0, 3, 1][:B],
                                  seed=list(range(11, 11 + B)), **phases)


def run(mdp, name, backend, B=6, goal_states=None, E=25, T=30):
    return TabularLearner(mdp, algorithm(name, mdp), hparams(name, B), num_episodes=E, max_episode_steps=T,
                          goal_states=goal_states, backend=backend).run()


RECORDS = ("steps", "returns", "success", "episodes_done", "converged_episode")


def assert_same(a, b, exact: bool):
    for key in RECORDS + ("total_steps",):
        x, y = getattr(a, key), getattr(b, key)
        assert (torch.equal(x, y) if isinstance(x, torch.Tensor) else x == y), key
    for key in a.tables:
        if exact:
            assert torch.equal(a.tables[key], b.tables[key]), key
        else:
            torch.testing.assert_close(a.tables[key], b.tables[key], atol=1e-6, rtol=0, msg=key)


# ----------------------------------------------------------------------------------------------
# the MDP itself: step, the helpers, both forms
# ----------------------------------------------------------------------------------------------


def test_step_returns_the_outcomes_own_termination():
    mdp = both_ways()
    ns, r, term = step(mdp, torch.tensor([1, 2, 3, 3]), torch.tensor([0, 0, 0, 2]), torch.full((4,), 0.5))
    assert ns.tolist() == [3, 3, 4, 3] and r.tolist() == [10.0, -1.0, 5.0, -0.5]
    assert term.tolist() == [True, False, True, False]  # state 3 entered both ways
    # the stochastic pair (0, 1): the low uniforms pick outcome 0 (-> 2, on), the high ones outcome 1 (-> 3, ends)
    u = torch.tensor([0.1, 0.69, 0.71, 0.99], dtype=torch.float64)
    ns, r, term = step(mdp, torch.zeros(4, dtype=torch.int64), torch.ones(4, dtype=torch.int64), u)
    assert ns.tolist() == [2, 2, 3, 3] and term.tolist() == [False, False, True, True]


def test_transition_terminated_and_terminating_states_in_both_forms():
    chain = small_chain()
    assert not chain.per_transition and chain.terminated is None
    assert torch.equal(chain.transition_terminated(), chain.terminal[chain.next_state])
    assert chain.terminating_states() is chain.terminal  # the state form's default goal is unchanged
    mdp = both_ways()
    assert mdp.per_transition and mdp.transition_terminated() is mdp.terminated
    assert mdp.terminating_states().tolist() == [False, False, False, True, True]
    moved = mdp.to("meta")
    assert moved.terminated.device.type == "meta" and moved.next_state.device.type == "meta"
    assert mdp.to("cpu").terminated is not None and chain.to("meta").terminated is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        mdp.terminated = None


def test_validate_mdp_refuses_a_bad_terminated_naming_it():
    mdp = both_ways()
    with pytest.raises(TypeError, match=r"mdp.terminated must be bool, got dtype torch.int64"):
        validate_mdp(dataclasses.replace(mdp, terminated=mdp.terminated.to(torch.int64)))
    with pytest.raises(TypeError, match=r"mdp.terminated must be None or a torch.Tensor, got list"):
        validate_mdp(dataclasses.replace(mdp, terminated=mdp.terminated.tolist()))
    with pytest.raises(ValueError, match=r"mdp.terminated must have shape \(5, 3, 2\) \(from next_state \[S, A, K\]\), "
                                         r"got \(5, 3\)"):
        validate_mdp(dataclasses.replace(mdp, terminated=mdp.terminated[..., 0]))
    with pytest.raises(ValueError, match=r"mdp.terminated is on meta but mdp.next_state is on cpu"):
        validate_mdp(dataclasses.replace(mdp, terminated=mdp.terminated.to("meta")))
    # (3, 0) enters the terminal state 4: it must terminate
    bad = mdp.terminated.clone()
    bad[3, 0, 0] = False
    with pytest.raises(ValueError, match=r"mdp.terminated\[3, 0, 0\] is False but that outcome \(p = 1\) enters the "
                                         r"terminal state 4, from which nothing steps"):
        validate_mdp(dataclasses.replace(mdp, terminated=bad))
    # ... but a zero-probability padding entry, or a masked action, may say anything
    ok = mdp.terminated.clone()
    ok[3, 0, 1] = False  # padding (p = 0) of (3, 0)
    ok[4, :, :] = False  # the terminal state's masked actions
    validate_mdp(dataclasses.replace(mdp, terminated=ok))
    # terminating where the state form would not is allowed (that is the point)
    more = mdp.terminated.clone()
    more[2, 1, 0] = True
    validate_mdp(dataclasses.replace(mdp, terminated=more))


def test_state_form_and_transition_form_agree_on_every_helper():
    for mdp in (small_chain(), random_mdp(seed=4), random_mdp(6, 3, 3, seed=9)):
        twin = transition_form(mdp)
        assert twin.per_transition
        states = torch.arange(mdp.num_states).repeat_interleave(mdp.num_actions)
        actions = torch.arange(mdp.num_actions).repeat(mdp.num_states)
        live = mdp.action_mask[states, actions] & ~mdp.terminal[states]
        states, actions = states[live], actions[live]
        u = torch.rand(states.shape[0], dtype=torch.float64, generator=torch.Generator().manual_seed(0))
        for x, y in zip(step(mdp, states, actions, u), step(twin, states, actions, u)):
            assert torch.equal(x, y)
        for x, y in zip(value_iteration(mdp, 0.9), value_iteration(twin, 0.9)):
            assert torch.equal(x, y)
        policy = greedy_policy(value_iteration(mdp, 0.9)[1])
        assert torch.equal(evaluate_policy(mdp, policy, 0.9), evaluate_policy(twin, policy, 0.9))
        assert torch.equal(twin.terminating_states(), mdp.terminal)
        for s in range(mdp.num_states):
            assert torch.equal(reachable_states(mdp, s), reachable_states(twin, s))
        starts = torch.tensor([0, 1])
        assert np.array_equal(learner_reachable_states(mdp, starts, mdp.action_mask),
                              learner_reachable_states(twin, starts, mdp.action_mask))
    chain = small_chain()
    assert torch.equal(shortest_path_lengths(chain), shortest_path_lengths(transition_form(chain)))
    assert torch.equal(deterministic_terminated(chain), deterministic_terminated(transition_form(chain)))


# ----------------------------------------------------------------------------------------------
# every backend against the readable path and the readable path against the plain loop
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", [b for b in BACKENDS if b != "readable"])
@pytest.mark.parametrize("name", ALGORITHMS)
def test_backends_match_readable_on_a_state_entered_both_ways(name, backend):
    mdp = both_ways()
    goal = torch.tensor([False, False, False, False, True])  # entering 3 terminally ends an episode, no success
    for goal_states in (None, goal):
        ref = TabularLearner(mdp, algorithm(name, mdp), hparams(name), 25, 30, goal_states=goal_states,
                             backend="readable")
        other = TabularLearner(mdp, algorithm(name, mdp), hparams(name), 25, 30, goal_states=goal_states,
                               backend=backend)
        if backend == "native" and name in ("paper", "matched+shrink"):
            assert_every_step_agrees(ref, other, 250)  # whole runs drift by rounding (tests/test_native.py)
            res = ref.result()
        else:  # fused: bit for bit; native TD / Q-learning: records equal, tables to 1e-6
            res = ref.run()
            assert_same(other.run(), res, exact=backend == "fused")
        assert bool((res.steps[:, :5] < 30).any())  # episodes ended by termination
        if goal_states is None:
            successes = int(res.success.sum())
            assert successes > 0
        else:
            assert int(res.success.sum()) < successes  # fewer: terminations into 3 do not count


def _matched_reinforce(hp):
    """MatchedQiRL's reinforcement of one complex128 row (the loop oracle's hook)."""
    alg = make_qirl("matched+shrink", dtype=torch.complex128)

    def reinforce(row, a, r, v_next, g):
        out, _ = alg.reinforce(torch.tensor(row).unsqueeze(0), torch.tensor([a]), torch.tensor([r], dtype=torch.float64),
                               torch.tensor([v_next], dtype=torch.float64), torch.tensor([g], dtype=torch.float64), hp)
        return out[0].numpy()

    return reinforce


ORACLE = {"paper": "qirl", "matched+shrink": "qirl", "td": "td_epsilon_greedy", "td_boltzmann": "td_boltzmann",
          "q": "q_epsilon_greedy", "q_boltzmann": "q_boltzmann"}


@pytest.mark.parametrize("goal", [None, (4,)])
@pytest.mark.parametrize("name", ALGORITHMS)
def test_readable_matches_the_loop_oracle(name, goal):
    mdp = both_ways(torch.float64)
    # the paper's schedule at phases (2.0, 1.2): at pi its two-action rows sit on an unstable fixed
    # point, where the dense oracle's rounding and the closed form's drift apart (1e-3 in 150 steps)
    full = hparams("td") if name == "paper" else hparams(name)
    goal_states = None if goal is None else torch.isin(torch.arange(5), torch.tensor(goal))
    for b in range(3):
        hp = full.select(slice(b, b + 1))
        res = TabularLearner(mdp, algorithm(name, mdp, torch.complex128), hp, num_episodes=25, max_episode_steps=30,
                             goal_states=goal_states, value_dtype=torch.float64, backend="readable").run()
        scalars = {k: v[0].item() for k, v in hp.state_dict().items()}
        reinforce = _matched_reinforce(hp) if name == "matched+shrink" else None
        steps, returns, amps, V, Q, success = loop_learner(
            mdp, ORACLE[name], scalars, 25, 30, schedule=paper_schedule, reinforce=reinforce, with_success=True,
            goal=None if goal_states is None else goal_states.tolist())
        assert res.steps[0].tolist() == steps
        assert res.success[0].tolist() == success
        np.testing.assert_allclose(res.returns[0].numpy(), returns, atol=1e-4)
        if name in ("paper", "matched+shrink"):
            np.testing.assert_allclose(res.tables["amplitudes"][0].numpy(), amps, atol=1e-6)
        if name.startswith("q"):
            np.testing.assert_allclose(res.tables["q"][0].numpy(), Q, atol=1e-6)
        else:
            np.testing.assert_allclose(res.tables["values"][0].numpy(), V, atol=1e-6)


def test_a_terminating_transition_ends_the_episode_and_a_plain_one_into_the_same_state_does_not():
    """Uniformly random actions (Q-learning, epsilon 1), readable steps: an episode ends exactly at
    the terminating pairs; state 3 is entered both ways."""
    mdp = both_ways(deterministic=True)
    hp = Hyperparameters.create(1, eta=1.0, gamma=1.0, epsilon=1.0, start_state=2, seed=3)
    lr = TabularLearner(mdp, QLearning(mdp.action_mask), hp, num_episodes=20, max_episode_steps=1000, backend="readable")
    ends = {(0, 1), (1, 0), (3, 0)}  # the terminating pairs
    into_3 = set()
    while not bool(lr.state["finished"].all()):
        obs, episode = int(lr.state["obs"][0]), int(lr.state["episode"][0])
        info = lr.step()
        a, s2, term = int(info["action"][0]), int(info["next_obs"][0]), bool(info["terminated"][0])
        assert term == ((obs, a) in ends)
        assert int(lr.state["episode"][0]) == episode + term  # the episode ends iff the transition terminated
        assert int(lr.state["obs"][0]) == (2 if term else s2)
        if s2 == 3:
            into_3.add(term)
    assert into_3 == {True, False}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", ALGORITHMS)
def test_state_form_and_transition_form_run_bit_identically(name, backend):
    for mdp in (random_mdp(seed=5), small_chain()):
        a, b = run(mdp, name, backend), run(transition_form(mdp), name, backend)
        assert int(a.success.sum()) > 0
        assert_same(a, b, exact=True)


# ----------------------------------------------------------------------------------------------
# planning: value iteration, exact policy evaluation, greedy paths
# ----------------------------------------------------------------------------------------------


def loop_policy_value(mdp, policy, gamma, sweeps=20000):
    """V_pi by plain sweeps over Python lists (to 1e-13), bootstrapping only non-terminating outcomes."""
    S = mdp.num_states
    nxt, p, r = mdp.next_state.tolist(), mdp.probs.double().tolist(), mdp.reward.double().tolist()
    done, terminal = mdp.transition_terminated().tolist(), mdp.terminal.tolist()
    V = [0.0] * S
    for _ in range(sweeps):
        new = [0.0 if terminal[s] else sum(p[s][policy[s]][k] * (r[s][policy[s]][k] + gamma * (0.0 if done[s][policy[s]][k]
                                                                                              else V[nxt[s][policy[s]][k]]))
                                           for k in range(mdp.num_outcomes)) for s in range(S)]
        if max(abs(x - y) for x, y in zip(new, V)) < 1e-13:
            return new
        V = new
    raise AssertionError("the loop did not converge")


def all_policies(mdp):
    choices = [[a for a in range(mdp.num_actions) if mdp.action_mask[s, a]] or [0] for s in range(mdp.num_states)]
    return [list(c) for c in itertools.product(*choices)]


@pytest.mark.parametrize("make", [lambda: both_ways(torch.float64), lambda: both_ways(torch.float64, True),
                                  lambda: random_mdp(5, 3, 2, seed=2)])
def test_evaluate_policy_and_value_iteration_match_brute_force(make):
    mdp = make()
    gamma = 0.9
    policies = all_policies(mdp)
    values = [loop_policy_value(mdp, pi, gamma) for pi in policies]
    batch = evaluate_policy(mdp, torch.tensor(policies), gamma)  # [B, S]
    assert batch.shape == (len(policies), mdp.num_states) and batch.dtype == torch.float64
    np.testing.assert_allclose(batch.numpy(), np.array(values), atol=1e-9, rtol=0)
    for i in (0, len(policies) // 2, len(policies) - 1):  # [S] gives the rows of [B, S]
        assert torch.equal(evaluate_policy(mdp, torch.tensor(policies[i]), gamma), batch[i])
    best = np.array(values).max(0)  # V*: the best deterministic policy in every state at once
    V, Q = value_iteration(mdp, gamma, tol=1e-13)
    np.testing.assert_allclose(V.numpy(), best, atol=1e-9, rtol=0)
    np.testing.assert_allclose(evaluate_policy(mdp, greedy_policy(Q), gamma).numpy(), best, atol=1e-9, rtol=0)


def test_evaluate_policy_without_discount_marks_policies_that_never_end():
    mdp = both_ways(torch.float64, deterministic=True)
    # s3 loops on a2 forever; s2 -> 3 by a0; s1 ends by a0; s0 -> 1
    pi = torch.tensor([0, 0, 0, 2, -1])
    V = evaluate_policy(mdp, pi, 1.0)
    assert V[[2, 3]].isnan().all()
    assert V[[0, 1, 4]].tolist() == [9.0, 10.0, 0.0]
    proper = torch.tensor([0, 0, 0, 0, 0])
    np.testing.assert_allclose(evaluate_policy(mdp, proper, 1.0).numpy(),
                               loop_policy_value(mdp, proper.tolist(), 1.0), atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match=r"policy\[2\] = 2 is not a valid action of the non-terminal state 2"):
        evaluate_policy(mdp, torch.tensor([0, 0, 2, 0, 0]), 0.9)
    with pytest.raises(ValueError, match=r"policy\[1, 0\] = -1 is not a valid action of the non-terminal state 0"):
        evaluate_policy(mdp, torch.tensor([[0, 0, 0, 0, 0], [-1, 0, 0, 0, 0]]), 0.9)
    with pytest.raises(ValueError, match=r"policy must have shape \[5\] or \[B, 5\], got \(4,\)"):
        evaluate_policy(mdp, torch.zeros(4, dtype=torch.int64), 0.9)
    with pytest.raises(TypeError, match=r"policy must be an integer tensor"):
        evaluate_policy(mdp, torch.zeros(5), 0.9)
    with pytest.raises(ValueError, match=r"gamma must be a number in \(0, 1\], got 0"):
        evaluate_policy(mdp, proper, 0)


def plain_shortest(mdp, start):
    """Fewest transitions from start up to a terminating one, by breadth-first search over lists."""
    succ, done = deterministic_successors(mdp).tolist(), deterministic_terminated(mdp).tolist()
    if mdp.terminal[start]:
        return 0
    frontier, seen, depth = [start], {start}, 0
    while frontier:
        depth += 1
        nxt = []
        for s in frontier:
            for a, t in enumerate(succ[s]):
                if t < 0:
                    continue
                if done[s][a]:
                    return depth
                if t not in seen:
                    seen.add(t)
                    nxt.append(t)
        frontier = nxt
    return -1


def test_shortest_paths_greedy_paths_and_reachability_stop_only_at_terminating_transitions():
    mdp = both_ways(deterministic=True)
    assert deterministic_terminated(mdp).tolist() == [[False, True, False], [True, False, False],
                                                      [False, False, False], [True, False, False],
                                                      [False, False, False]]
    d = shortest_path_lengths(mdp)
    assert d.tolist() == [plain_shortest(mdp, s) for s in range(5)] == [1, 1, 2, 1, 0]
    # 2 -a0-> 3 does not end the walk: 3 -a0-> 4 does
    states, reached = greedy_path(mdp, torch.tensor([1, 0, 0, 0, 0]), 2, 10)
    assert states.tolist() == [2, 3, 4] and reached
    states, reached = greedy_path(mdp, torch.tensor([1, 0, 0, 2, 0]), 2, 5)  # loops in 3
    assert states.tolist() == [2, 3, 3, 3, 3, 3] and not reached
    states, reached = greedy_path(mdp, torch.tensor([1, 0, 0, 0, 0]), 1, 10)  # 1 -a0-> 3 ends at once
    assert states.tolist() == [1, 3] and reached
    # the greedy paths of 4 learners: 2-3-4 (ends at 3 -> 4); 2-3-3-... (never ends); 0-3 (ends at once);
    # 0-1-2-0-... (never ends)
    greedy = torch.tensor([[1, 0, 0, 0, 0], [0, 1, 0, 2, 0], [1, 1, 1, 0, 0], [0, 1, 1, 0, 0]])
    starts = torch.tensor([2, 2, 0, 0])
    succ, ends = deterministic_successors(mdp), deterministic_terminated(mdp)
    assert greedy_path_lengths(succ, ends, greedy, starts, 12).tolist() == [2, -1, 1, -1]
    # read as the state form ("entering 3 or 4 ends"), the second walk would stop at 3
    assert greedy_path_lengths(succ, mdp.terminating_states(), greedy, starts, 12).tolist() == [1, 1, 1, -1]
    with pytest.raises(ValueError, match=r"terminal must be bool \[S\] or \[S, A\] = \(5, 3\), got \(5, 2\)"):
        greedy_path_lengths(succ, ends[:, :2], greedy, starts, 12)


def test_run_study_measures_paths_up_to_the_terminating_transition():
    """run_study on the transition form: its shortest lengths are the plain BFS's and its final
    greedy lengths those of greedy_path walked from each learner's final greedy policy."""
    from qirl_torch.study import run_study

    mdp = both_ways(deterministic=True)
    hp = Hyperparameters.create(6, eta=0.5, gamma=0.9, epsilon=0.2, start_state=[0, 1, 2, 3, 0, 2], seed=range(6))
    res = run_study(mdp, QLearning(mdp.action_mask), hp, 40, max_episode_steps=30, eval_every=50, backend="readable")
    assert res.shortest.tolist() == [plain_shortest(mdp, s) for s in (0, 1, 2, 3, 0, 2)] == [1, 1, 2, 1, 1, 2]
    lr = TabularLearner(mdp, QLearning(mdp.action_mask), hp, 40, 30, backend="readable")
    lr.run()  # the same run in one piece
    greedy = lr.greedy_actions()
    for b, start in enumerate(hp.start_state.tolist()):
        states, reached = greedy_path(mdp, greedy[b], start, 10)
        assert res.final_length[b] == (len(states) - 1 if reached else -1)
    assert bool((res.final_length > 0).all())


def test_reachability_goes_on_only_through_transitions_that_do_not_terminate():
    # 0 -a0-> 1 (ends), 0 -a1-> 2; 1 -a0-> 3; 2 -a0-> 0; 3 -a0-> 0: 3 is reachable only through 1, which
    # a learner never occupies unless some transition enters 1 without ending
    nxt = torch.tensor([[1, 2], [3, 3], [0, 0], [0, 0]]).unsqueeze(-1)
    mask = torch.tensor([[True, True], [True, False], [True, False], [True, False]])
    done = torch.zeros(4, 2, 1, dtype=torch.bool)
    done[0, 0, 0] = True
    mdp = validate_mdp(TabularMDP(nxt, torch.ones(4, 2, 1), torch.zeros(4, 2, 1), mask, torch.zeros(4, dtype=torch.bool),
                                  terminated=done))
    assert reachable_states(mdp, 0).tolist() == [True, True, True, False]
    assert learner_reachable_states(mdp, torch.tensor([0]), mask).tolist() == [True, False, True, False]
    # a QLearning mask without actions in 1 is fine (1 is only entered terminally) ...
    qmask = mask.clone()
    qmask[1] = False
    check_reachable_actions(mdp, torch.tensor([0]), qmask, "QLearning")
    TabularLearner(mdp, QLearning(qmask), Hyperparameters.create(1), 3, 10).run()
    # ... until 2 -a1-> 1 enters it without ending
    nxt2, mask2 = nxt.clone(), mask.clone()
    nxt2[2, 1, 0], mask2[2, 1] = 1, True
    mdp2 = validate_mdp(dataclasses.replace(mdp, next_state=nxt2, action_mask=mask2))
    assert reachable_states(mdp2, 0).all()
    qmask2 = mask2.clone()
    qmask2[1] = False
    with pytest.raises(ValueError, match=r"state 1 is reachable from a start state \(by transitions that do not "
                                         r"terminate\) and not terminal, but QLearning.* has no action there"):
        TabularLearner(mdp2, QLearning(qmask2), Hyperparameters.create(1), 3, 10)


# ----------------------------------------------------------------------------------------------
# Gymnasium: Taxi-v4 (transition form), CliffWalking and FrozenLake (state form, unchanged)
# ----------------------------------------------------------------------------------------------


def test_taxi_converts_to_the_transition_form_and_steps_as_the_env():
    env = gym.make("Taxi-v4").unwrapped
    env.reset(seed=0)
    mdp = mdp_from_gymnasium(env.P, 500, 6)
    assert mdp.per_transition and mdp.deterministic and not mdp.terminal.any()
    assert int(mdp.terminating_states().sum()) == 4  # the passenger delivered at each of the 4 destinations
    assert int(mdp.terminated.sum()) == 4  # one drop-off each
    for s in range(500):
        for a in range(6):
            env.s = s
            obs, r, terminated, _, _ = env.step(a)
            ns, rr, tt = step(mdp, torch.tensor([s]), torch.tensor([a]))
            assert (int(ns), float(rr), bool(tt)) == (int(obs), float(r), bool(terminated)), (s, a)
    # a delivered state is also entered without termination (driving with the passenger already there)
    dropped = mdp.next_state[mdp.terminated]
    entered_on = mdp.next_state[~mdp.terminated & mdp.action_mask.unsqueeze(-1)]
    assert torch.isin(dropped, entered_on).all()


@pytest.mark.parametrize("env_id,kwargs", [("CliffWalking-v1", {}), ("FrozenLake-v1", {"is_slippery": True}),
                                           ("FrozenLake-v1", {"is_slippery": False}),
                                           ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": True}),
                                           ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": False})])
def test_other_toy_text_envs_keep_the_state_form(env_id, kwargs):
    env = gym.make(env_id, **kwargs).unwrapped
    mdp = mdp_from_gymnasium(env.P, env.observation_space.n, env.action_space.n)
    assert mdp.terminated is None
    # every outcome's flag in P is the state form's terminal[s']
    for s, acts in env.P.items():
        for a, outs in acts.items():
            for p, t, r, done in outs:
                if p > 0:
                    assert bool(mdp.terminal[t]) == bool(done), (s, a, t)


def test_native_q_learning_learns_taxi_to_the_optimal_value_from_most_start_states():
    """One learner per start state of Taxi's initial distribution (300), 100 episodes each.

    Measured (these seeds, eta 0.5, epsilon 0.1, gamma 0.99, 2 threads): 297 of 300 greedy policies
    are exactly optimal from their start (99.0 %; 1.2e6 learner-steps, 0.05 s native); 50 episodes
    gave 297 too, 200 episodes 298, 500 episodes 300. The test asks for 95 %."""
    if not native.available():
        pytest.skip(native.unavailable_reason())
    env = gym.make("Taxi-v4").unwrapped
    mdp = mdp_from_gymnasium(env.P, 500, 6)
    starts = torch.tensor(np.flatnonzero(env.initial_state_distrib))
    gamma = 0.99
    hp = Hyperparameters.create(len(starts), eta=0.5, gamma=gamma, epsilon=0.1, start_state=starts,
                                seed=torch.arange(len(starts)))
    lr = TabularLearner(mdp, QLearning(mdp.action_mask), hp, num_episodes=100, max_episode_steps=200, backend="native")
    res = lr.run()
    V_star, _ = value_iteration(mdp, gamma)
    rows = torch.arange(len(starts))
    exact = evaluate_policy(mdp, lr.greedy_actions(), gamma)[rows, starts]
    optimal = exact >= V_star[starts] - 1e-6
    assert float(optimal.float().mean()) >= 0.95
    assert (exact <= V_star[starts] + 1e-6).all()  # nothing beats the optimum
    assert float(res.success[:, -10:].float().mean()) > 0.95  # episodes end by the drop-off


# ----------------------------------------------------------------------------------------------
# TorchRL env
# ----------------------------------------------------------------------------------------------


def test_tabular_env_terminates_per_transition():
    mdp = both_ways(deterministic=True)
    env = TabularEnv(mdp, batch_size=3, start_states=torch.tensor([1, 2, 0]))
    td = env.reset()
    td["action"] = torch.tensor([0, 0, 1])  # 1 -> 3 ends; 2 -> 3 does not; 0 -> 3 ends
    out = env.step(td)["next"]
    assert out["observation"].tolist() == [3, 3, 3]
    assert out["terminated"].flatten().tolist() == [True, False, True]
    assert out["done"].flatten().tolist() == [True, False, True]
    assert out["action_mask"][0].tolist() == [True, True, True]  # 3 has actions: it is not a terminal state
    assert env.episode_terminated.tolist() == [True, False, True]
    nxt = TensorDict({"action": torch.tensor([0, 0, 0])}, batch_size=[3])
    with pytest.raises(ValueError, match=r"the episode of learner 0 terminated \(in state 3\): reset it before stepping"):
        env.step(nxt)
    env.reset(TensorDict({"_reset": torch.tensor([[True], [False], [True]])}, batch_size=[3]))
    assert env.state.tolist() == [1, 3, 0] and not env.episode_terminated.any()
    out = env.step(TensorDict({"action": torch.tensor([1, 0, 0])}, batch_size=[3]))["next"]
    assert out["observation"].tolist() == [2, 4, 1] and out["terminated"].flatten().tolist() == [False, True, False]
    # stepping a learner in a terminal state still says so
    with pytest.raises(ValueError, match=r"learner 1 is in terminal state 4: reset it before stepping"):
        env.step(TensorDict({"action": torch.tensor([0, 0, 0])}, batch_size=[3]))


def test_tabular_env_rollout_flags_match_the_mdp():
    mdp = both_ways(deterministic=True)
    env = TabularEnv(mdp, batch_size=4, start_states=torch.tensor([0, 1, 2, 3]), max_episode_steps=6)
    policy = MaskedRandomPolicy(generator=torch.Generator().manual_seed(0))
    roll = env.rollout(200, policy, break_when_any_done=False)
    s, a = roll["observation"], roll["action"]
    done = mdp.terminated[s, a, 0]
    assert torch.equal(roll["next", "terminated"].squeeze(-1), done)
    assert torch.equal(roll["next", "observation"], mdp.next_state[s, a, 0])
    assert int(done.sum()) > 20 and bool((~done & (roll["next", "observation"] == 3)).any())
    # after every done step the env restarted the learner at its start state, otherwise it went on from s'
    ended = roll["next", "done"].squeeze(-1)[:, :-1]
    starts = torch.tensor([0, 1, 2, 3]).unsqueeze(-1).expand_as(s)[:, 1:]
    assert torch.equal(s[:, 1:][ended], starts[ended])
    assert torch.equal(s[:, 1:][~ended], roll["next", "observation"][:, :-1][~ended])
