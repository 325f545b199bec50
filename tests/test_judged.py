"""JudgedQiRL (qirl_torch/judged.py): Q-learning judges, amplitudes choose, the greedy set is amplified.

Checked against a plain per-learner loop (Q-learning on the recorded actions, dense probability
arithmetic for the target), for the invariances that motivate it, and on a task where the paper's
evidence r + V(s') never amplifies (every reward negative)."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from conftest import random_mdp, small_chain
from oracles import assert_tables_close
from qirl_torch import Hyperparameters, QLearning, TabularLearner, probabilities
from qirl_torch.configs import make_qirl
from qirl_torch.judged import JudgedQiRL


def test_one_update_reaches_the_target_and_keeps_relative_amplitudes():
    algo = JudgedQiRL(kappa=0.3, dtype=torch.complex128)
    mask = torch.tensor([[True, True, True, False]])
    tables = algo.init_tables(mask, 1, torch.float64)
    amp = torch.tensor([[0.6, 0.3j, math.sqrt(1 - 0.36 - 0.09), 0.0]], dtype=torch.complex128)
    tables["amplitudes"][0] = amp
    tables["q"][0, 0] = torch.tensor([1.0, 5.0, 2.0, 9.0])  # action 3 is masked: not greedy
    hp = Hyperparameters.create(1, eta=0.5, gamma=0.9, epsilon=0.15)
    # action 0 self-loop, r = -2: Q(0, 0) = 1 + 0.5 (-2 + 0.9 * 5 - 1) = 1.75; greedy set {1}
    info = algo.update(tables, hp, torch.tensor([0]), torch.tensor([0]), torch.tensor([-2.0], dtype=torch.float64),
                       torch.tensor([0]), torch.tensor([False]))
    assert tables["q"][0, 0, 0].item() == pytest.approx(1.75)
    T = (1 - 0.15) + 0.15 * 1 / 3
    g = 0.09
    p = probabilities(tables["amplitudes"][0, 0])
    assert p[1].item() == pytest.approx(g + 0.3 * (T - g), abs=1e-12)
    assert info["target"].item() == pytest.approx(g + 0.3 * (T - g), abs=1e-12)
    assert p[3].item() == 0.0
    # the complement {0, 2} keeps its relative probabilities
    assert (p[0] / p[2]).item() == pytest.approx(0.36 / (1 - 0.36 - 0.09), rel=1e-10)


def _loop_oracle(mdp, hp_row, actions, kappa, E, M, moved="set"):
    """Q-learning on the given action sequence and the target probabilities, in plain Python."""
    S, A = mdp.num_states, mdp.num_actions
    mask = mdp.action_mask.numpy()
    Q = np.zeros((S, A))
    P = np.where(mask, 1.0 / mask.sum(-1, keepdims=True).clip(1), 0.0)
    s, t, targets = int(hp_row["start_state"]), 0, []
    nxt, rew, term = mdp.next_state.numpy()[..., 0], mdp.reward.numpy()[..., 0], mdp.terminal.numpy()
    episodes = steps = 0
    for a in actions:
        s2, r = int(nxt[s, a]), float(rew[s, a])
        q_next = 0.0 if term[s2] else max(Q[s2, x] for x in range(A) if mask[s2, x])
        Q[s, a] += hp_row["eta"] * (r + hp_row["gamma"] * q_next - Q[s, a])
        valid = [x for x in range(A) if mask[s, x]]
        best = max(Q[s, x] for x in valid)
        G = [x for x in valid if Q[s, x] >= best]
        eps = hp_row["epsilon"]
        if moved == "action":  # the chosen action alone, to its epsilon-greedy probability
            T = (1 - eps) / len(G) * (a in G) + eps / len(valid)
            G = [a]
        elif moved == "boltzmann":  # the chosen action alone, to its softmax(Q / tau) probability
            T = math.exp(Q[s, a] / hp_row["temperature"]) / sum(math.exp(Q[s, x] / hp_row["temperature"]) for x in valid)
            G = [a]
        else:
            T = (1 - eps) + eps * len(G) / len(valid)
        g = sum(P[s, x] for x in G)
        target = g + kappa * (T - g)
        for x in valid:  # phase matching moves the set's probability and keeps ratios inside each part
            P[s, x] *= (target / g) if x in G else ((1 - target) / (1 - g) if g < 1 else 1.0)
        targets.append(target)
        steps += 1
        if term[s2] or steps >= M:
            s, steps, episodes = int(hp_row["start_state"]), 0, episodes + 1
        else:
            s = s2
    return Q, P


@pytest.mark.parametrize("target", ["set", "action", "boltzmann"])
@pytest.mark.parametrize("kappa", [0.2, 1.0])
def test_learner_equals_a_plain_loop(kappa, target):
    mdp = small_chain()
    hp = Hyperparameters.create(1, eta=0.3, gamma=0.9, epsilon=0.2, temperature=0.7, seed=3)
    lr = TabularLearner(mdp, JudgedQiRL(kappa, dtype=torch.complex128, target=target), hp, 6, 15,
                        value_dtype=torch.float64)
    assert lr.backend == "readable"  # complex128: neither fast path knows it
    actions = []
    while not bool(lr.state["finished"].all()):
        actions.append(int(lr.step()["action"][0]))
    row = dict(eta=0.3, gamma=0.9, epsilon=0.2, temperature=0.7, start_state=0)
    Q, P = _loop_oracle(mdp, row, actions, kappa, 6, 15, target)
    np.testing.assert_allclose(lr.tables["q"][0].numpy(), Q, atol=1e-12)
    np.testing.assert_allclose(probabilities(lr.tables["amplitudes"][0]).numpy()[:-1], P[:-1], atol=1e-9)


def test_scaling_the_rewards_changes_nothing():
    """Q scales with the rewards (Q starts at 0), rankings and targets do not: a power-of-two
    scale is exact in floating point, so the runs are identical."""
    mdp = random_mdp(seed=3)
    hp = Hyperparameters.create(8, eta=0.2, seed=torch.arange(8), epsilon=0.1)
    runs = [TabularLearner(dataclasses.replace(mdp, reward=mdp.reward * c), make_qirl("judged"), hp, 30, 30).run()
            for c in (1.0, 4.0, 0.25)]
    for other in runs[1:]:
        assert torch.equal(other.steps, runs[0].steps)
        assert torch.equal(other.tables["amplitudes"], runs[0].tables["amplitudes"])


def test_learns_where_every_reward_is_negative():
    """-1 on every transition, the goal included: r + V(s') < 0 always, so the paper's evidence
    never amplifies and matched+shrink only shrinks; the judged rule learns the shortest path."""
    mdp = dataclasses.replace(small_chain(8), reward=torch.full((8, 3, 1), -1.0))
    hp = Hyperparameters.create(16, eta=0.3, seed=torch.arange(16), epsilon=0.1)
    judged = TabularLearner(mdp, make_qirl("judged"), hp, 150, 60)
    judged.run()
    default = TabularLearner(mdp, make_qirl("matched+shrink"), hp, 150, 60)
    default.run()
    forward = lambda lr: (lr.greedy_actions()[:, :-1] == 0).all(-1).float().mean().item()  # noqa: E731
    assert forward(judged) == 1.0
    assert forward(default) < 0.5
    p = probabilities(judged.tables["amplitudes"])[:, 1:-1]  # states with 3 actions, forward greedy
    outside = p[..., 1:].sum(-1)  # the complement of the greedy set keeps epsilon (1 - 1/3) once visited enough
    assert float((outside - 0.1 * 2 / 3).abs().max()) < 0.02 and float(p.min()) > 0


def test_bad_arguments():
    with pytest.raises(ValueError, match="kappa must lie in"):
        JudgedQiRL(0.0)
    with pytest.raises(TypeError, match="action_mask"):
        JudgedQiRL(0.5, torch.ones(3))
    algo = JudgedQiRL(0.5, torch.ones(2, 2, dtype=torch.bool))
    with pytest.raises(ValueError, match="differs"):
        algo.init_tables(torch.tensor([[True, False], [True, True]]), 1)
    mdp = small_chain()
    wider = torch.ones_like(mdp.action_mask)
    with pytest.raises(ValueError, match=r"JudgedQiRL.action_mask\[0, 2\] is True but the MDP has no action 2"):
        TabularLearner(mdp, JudgedQiRL(0.5, wider), Hyperparameters.create(1), 3)


def test_runs_in_the_torchrl_collector_path_as_the_learner_does():
    """LearnerTables builds amplitudes and q for it; one-step batches give the learner's tables."""
    from qirl_envs import TabularEnv
    from qirl_torch.torchrl import LearnerTables, TabularUpdate, make_collector, qirl_policy

    mdp, B, steps = small_chain(), 4, 40
    hp = Hyperparameters.create(B, seed=torch.arange(B), eta=0.3, epsilon=0.2)
    env = TabularEnv(mdp, B, start_states=hp.start_state, max_episode_steps=15)
    tables = LearnerTables(make_qirl("judged"), env.mdp.action_mask, num_learners=B)
    policy, update = qirl_policy(tables, hp, env=env), TabularUpdate(tables, hp)
    learner = TabularLearner(mdp, make_qirl("judged"), hp, num_episodes=10**4, max_episode_steps=15)
    for batch in make_collector(env, policy, frames_per_batch=B, total_frames=B * steps):
        info = learner.step()
        assert torch.equal(batch["action"][:, 0], info["action"])
        update(batch)
    for key, value in learner.tables.items():
        assert torch.equal(tables.core_tables()[key], value), key


@pytest.mark.parametrize("name", ["judged", "judged-fast", "judged-action", "judged-action-fast", "judged-boltzmann"])
@pytest.mark.parametrize("make_mdp", [small_chain, lambda: random_mdp(seed=2), lambda: random_mdp(10, 4, 3, seed=7)])
def test_native_kernel_matches_the_readable_path(name, make_mdp):
    """The C kernel's reinforce_judged against the readable JudgedQiRL: same records, tables to 1e-6;
    "auto" takes the kernel."""
    mdp = make_mdp()
    hp = Hyperparameters.create(16, seed=torch.arange(16), eta=torch.linspace(0.05, 0.5, 16), epsilon=0.1,
                                gamma=0.95, temperature=torch.linspace(0.1, 2.0, 16))
    a = TabularLearner(mdp, make_qirl(name), hp, 8, 30, backend="readable").run()
    native = TabularLearner(mdp, make_qirl(name), hp, 8, 30)
    assert native.backend == "native"
    b = native.run()
    for key in ("steps", "returns", "success", "episodes_done"):
        assert torch.equal(getattr(a, key), getattr(b, key)), key
    assert_tables_close(b.tables, a.tables, atol=1e-6, prob_atol=1e-4)


def test_the_no_lag_oracle_of_examples_judged_lag_measures_epsilon_greedy_q():
    """The diagnostic of examples/judged_lag.py: after each update the visited row's probabilities
    are Q's epsilon-greedy policy there, and its Q table is Q-learning's on the same transitions."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "examples"))
    from judged_lag import NoLagOracle
    from qirl_torch.baselines import selection_probabilities

    mdp = small_chain()
    hp = Hyperparameters.create(4, eta=0.3, epsilon=[0.1, 0.2, 0.3, 0.5], seed=range(4))
    oracle, ql = NoLagOracle(1.0, target="action"), QLearning(mdp.action_mask)
    t_o, t_q = oracle.init_tables(mdp.action_mask, 4), ql.init_tables(mdp.action_mask, 4)
    gen = torch.Generator().manual_seed(0)
    S, A = mdp.action_mask.shape
    for _ in range(200):
        obs = torch.randint(0, S - 1, (4,), generator=gen)
        action = torch.multinomial(mdp.action_mask[obs].double(), 1, generator=gen).squeeze(-1)
        nxt = torch.randint(0, S, (4,), generator=gen)
        reward = torch.randn(4, generator=gen)
        done = nxt == S - 1
        oracle.update(t_o, hp, obs, action, reward, nxt, done)
        ql.update(t_q, hp, obs, action, reward, nxt, done)
        rows = torch.arange(4)
        want = selection_probabilities(t_o["q"][rows, obs], mdp.action_mask[obs], "epsilon_greedy", hp)
        torch.testing.assert_close(probabilities(t_o["amplitudes"][rows, obs]).double(), want, atol=1e-6, rtol=0)
    torch.testing.assert_close(t_o["q"], t_q["q"])


@pytest.mark.parametrize("target", ["set", "action"])
def test_the_most_probable_action_follows_a_changed_ranking_after_a_few_visits(target):
    """The lag the module docstring states (kappa 0.2, both targets): after Q's ranking changes, the old
    greedy action (0.99) stays the most probable through the first three visits (the one that changed
    the ranking, then two that choose the old action), and the new one leads from the 4th on. The first
    is checked against the dense rule g' = g + kappa (T - g)."""
    algo = JudgedQiRL(kappa=0.2, target=target, dtype=torch.complex128)
    tables = algo.init_tables(torch.ones(2, 4, dtype=torch.bool), 1, torch.float64)
    hp = Hyperparameters.create(1, eta=0.5, gamma=0.0, epsilon=0.01)
    s, s2, done = torch.tensor([0]), torch.tensor([1]), torch.tensor([True])

    def visit(action, reward):
        algo.update(tables, hp, s, torch.tensor([action]), torch.tensor([reward], dtype=torch.float64), s2, done)
        return probabilities(tables["amplitudes"][0, 0])

    for _ in range(40):  # action 0 greedy and amplified: 0.99 of the row
        p = visit(0, 1.0)
    assert p[0] > 0.99 - 1e-3
    p_before = p[1].item()
    p = visit(1, 10.0)  # Q(0, 1) = 5 > Q(0, 0) = 1: the ranking changes
    assert int(tables["q"][0, 0].argmax()) == 1
    # one step of the dense rule for the chosen action 1, now greedy: T = 1 - eps + eps / 4 (either target)
    assert p[1].item() == pytest.approx(p_before + 0.2 * (1 - 0.01 + 0.01 / 4 - p_before), abs=1e-9)
    leaders = []
    for _ in range(3):  # visits 2-4 choose action 0, the most probable (as a measurement mostly would)
        leaders.append(int(visit(0, 1.0).argmax()))
    assert int(p.argmax()) == 0 and leaders == [0, 0, 1]
    assert int(tables["q"][0, 0].argmax()) == 1
