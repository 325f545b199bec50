"""Named configurations, the evaluation helpers and the batched study."""

import math

import numpy as np
import pytest
import torch

from conftest import small_chain
from qirl_envs import deterministic_successors, greedy_policy, load_markov58, shortest_path_lengths, value_iteration
from qirl_torch import Hyperparameters, TabularLearner, probabilities
from qirl_torch.configs import CONFIGURATIONS, MatchedQiRL, config_hyperparameters, make_qirl
from qirl_torch.evaluation import SettleTracker, greedy_path_lengths, iqm, iqm_ci, mean_ci, proportion_ci
from qirl_torch.phase_matching import amplify_to
from qirl_torch.study import run_study


def test_every_configuration_builds_and_runs():
    mdp = small_chain()
    for name in CONFIGURATIONS:
        hp = Hyperparameters.create(3, seed=torch.arange(3), **config_hyperparameters(name))
        res = TabularLearner(mdp, make_qirl(name), hp, 5, 30).run()
        assert torch.isfinite(torch.view_as_real(res.tables["amplitudes"])).all()
        norms = probabilities(res.tables["amplitudes"]).sum(-1)[:, :-1]
        torch.testing.assert_close(norms, torch.ones_like(norms), atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="unknown QiRL configuration 'nope'"):
        make_qirl("nope")


def test_config_hyperparameters_fix_the_defaults_epsilon_and_explicit_values_win():
    from qirl_torch.configs import DEFAULT_CONFIGURATION, DEFAULT_EPSILON

    assert config_hyperparameters()["epsilon"] == DEFAULT_EPSILON[DEFAULT_CONFIGURATION] == 0.3
    assert "epsilon" not in config_hyperparameters("judged")  # the others read Hyperparameters' default 0.1
    hp = Hyperparameters.create(2, **{**config_hyperparameters(), "epsilon": 0.1})
    assert hp.epsilon.tolist() == [0.1, 0.1]


def test_configuration_of_names_every_configuration_and_modules_default_to_its_epsilon():
    from qirl_torch import QLearning
    from qirl_torch.configs import configuration_of, default_exploration
    from qirl_torch.judged import JudgedQiRL
    from qirl_torch.torchrl import LearnerTables, TabularPolicy, TabularUpdate

    for name in CONFIGURATIONS:
        for dtype in (torch.complex64, torch.complex128):
            assert configuration_of(make_qirl(name, dtype=dtype)) == name
    mask = torch.ones(4, 3, dtype=torch.bool)
    assert configuration_of(QLearning(mask)) is None
    assert configuration_of(JudgedQiRL(kappa=0.3, target="action")) is None  # not a named configuration
    assert default_exploration(make_qirl("judged-action")) == {"epsilon": 0.3}
    assert default_exploration(make_qirl("matched")) == {}
    # modules built without hyperparameters explore as the configuration was measured
    for alg, eps in ((make_qirl(), 0.3), (make_qirl("matched"), 0.1), (QLearning(mask), 0.1)):
        tables = LearnerTables(alg, mask, num_learners=2)
        assert TabularPolicy(tables).hparams.epsilon.tolist() == [eps, eps], alg
        assert TabularUpdate(tables).hparams.epsilon.tolist() == [eps, eps], alg


def test_matched_update_hits_the_target_probability():
    """One MatchedQiRL update of a row equals amplify_to with g + kappa (1 - g)."""
    algo = make_qirl("matched", dtype=torch.complex128)
    mask = torch.ones(1, 3, dtype=torch.bool)
    tables = algo.init_tables(mask, 1, torch.float64)
    tables["values"][0, 0] = 0.0
    hp = Hyperparameters.create(1, eta=0.5, k=0.01)
    before = tables["amplitudes"][0, 0].clone()
    # r = 40 at a self-loop: V(s) becomes 20 after TD, evidence r + V(s') = 60, kappa = 0.6
    info = algo.update(tables, hp, torch.tensor([0]), torch.tensor([1]), torch.tensor([40.0], dtype=torch.float64),
                       torch.tensor([0]), torch.tensor([False]))
    g = 1 / 3
    expected = amplify_to(before, torch.tensor(1), g + 0.6 * (1 - g))
    torch.testing.assert_close(tables["amplitudes"][0, 0], expected)
    assert abs(float(probabilities(tables["amplitudes"][0, 0])[1]) - (g + 0.6 * (1 - g))) < 1e-12
    assert info["iterations"].tolist() == [1]


def test_matched_target_never_exceeds_one_in_float32():
    algo = make_qirl("matched")  # complex64 table: probabilities may exceed 1 by an ulp
    row = torch.tensor([[1e-4, 0.99999995, 1e-4, 0]], dtype=torch.complex64)
    row = row / row.abs().square().sum().sqrt()
    hp = Hyperparameters.create(1)
    out, _ = algo.reinforce(row, torch.tensor([1]), torch.tensor([-1.0]), torch.tensor([80.0]),
                            torch.tensor([1.0000001]), hp)
    assert torch.isfinite(torch.view_as_real(out)).all()


def test_greedy_path_lengths_against_plain_walk():
    mdp = load_markov58()
    succ = deterministic_successors(mdp)
    g = torch.Generator().manual_seed(0)
    weights = mdp.action_mask.float() + 1e-12  # the action-less goal row picks any action (unused)
    greedy = torch.stack([torch.multinomial(weights, 1, generator=g).squeeze(-1) for _ in range(30)])
    starts = torch.randint(0, 58, (30,), generator=g)
    starts = torch.where(starts == 37, 0, starts)
    lengths = greedy_path_lengths(succ, mdp.terminal, greedy, starts, 60)
    for b in range(30):
        s, n, found = int(starts[b]), 0, -1
        for n in range(1, 61):
            s = int(succ[s, greedy[b, s]])
            if bool(mdp.terminal[s]):
                found = n
                break
        assert int(lengths[b]) == found
    # the value-iteration policy is optimal from every start
    _, Q = value_iteration(mdp, 0.99)
    starts = torch.tensor([0, 14, 18, 23])
    opt = greedy_path_lengths(succ, mdp.terminal, greedy_policy(Q).expand(4, -1), starts, 60)
    assert torch.equal(opt, shortest_path_lengths(mdp, starts.tolist()))


def test_settle_tracker():
    t = SettleTracker.create(3)
    for episode, optimal in [(0, [1, 0, 1]), (5, [1, 1, 0]), (9, [1, 1, 1])]:
        t.update(torch.tensor([episode] * 3), torch.tensor(optimal, dtype=torch.bool))
    assert t.settled_episode.tolist() == [0, 5, 9]
    t.update(torch.tensor([12] * 3), torch.tensor([False, True, True]))
    assert t.settled_episode.tolist() == [-1, 5, 9]


def test_iqm_and_cis():
    x = np.arange(100, dtype=float)
    assert iqm(x) == pytest.approx(np.mean(x[25:75]))
    point, lo, hi = iqm_ci(x, seed=1)
    assert lo < point < hi
    # stratified: two tasks pooled
    p2, lo2, hi2 = iqm_ci([x[:50], x[50:]], seed=1)
    assert p2 == pytest.approx(point) and lo2 < p2 < hi2
    p, lo, hi = proportion_ci(30, 100)
    assert p == 0.3 and lo < 0.3 < hi and 0.2 < lo and hi < 0.41


def test_mean_ci_against_a_plain_bootstrap_loop():
    """The percentile bootstrap of the mean matches a plain resampling loop to Monte-Carlo error."""
    x = np.random.default_rng(0).exponential(size=200)
    point, lo, hi = mean_ci(x, seed=3)
    assert point == pytest.approx(x.mean())
    rng = np.random.default_rng(7)
    means = [rng.choice(x, size=x.size).mean() for _ in range(4000)]
    ref_lo, ref_hi = np.percentile(means, [2.5, 97.5])
    se = x.std(ddof=1) / np.sqrt(x.size)
    assert abs(lo - ref_lo) < 0.15 * se * 4 and abs(hi - ref_hi) < 0.15 * se * 4
    assert mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0, 2.0)  # no spread: the point, not an error


def test_td_study_learns_the_shortest_paths_on_the_chain():
    """TD(0) with epsilon-greedy lookahead at eta = 0.1 settles on the shortest path from each start."""
    mdp = load_markov58()
    from qirl_torch import TDControl

    hp = Hyperparameters.grid(eta=[0.1], start_state=[0, 14, 18, 23], seed=range(3))
    res = run_study(mdp, TDControl(mdp), hp, 150, max_episode_steps=500, eval_every=100)
    assert res.final_optimal.all(), res.final_length
    assert (res.settled_episode >= 0).all()
    assert torch.equal(res.shortest, torch.tensor([15, 15, 15, 8, 8, 8, 9, 9, 9, 11, 11, 11]))


@pytest.mark.parametrize("backend", ["auto", "fused", "native"])
def test_fast_backends_never_substitute_the_paper_rule_for_matched(backend):
    """The fast backends run the matched rule, not the paper's. Compared on |alpha|^2: rows driven
    to g = 1 - 1e-7 make the matched step ill-conditioned in float32 (its u = (t - g) / (4 g b (1 + s))
    cancels), so there the native backend's phases drift from the readable ones by up to 0.05 in
    this run and its tiny probabilities by 2e-9 (b = 1.9e-9 against 3.8e-9), while the steps agree;
    no measurement sees the phases, and Q acts on a row only through g, b and per-subspace factors."""
    mdp = small_chain()
    hp = Hyperparameters.create(4, seed=torch.arange(4), eta=0.3)
    fast = TabularLearner(mdp, make_qirl("matched"), hp, 30, 30, backend=backend)
    readable = TabularLearner(mdp, make_qirl("matched"), hp, 30, 30, backend="readable")
    a, r = fast.run(), readable.run()
    assert torch.equal(a.steps, r.steps)
    torch.testing.assert_close(probabilities(a.tables["amplitudes"]), probabilities(r.tables["amplitudes"]),
                               atol=1e-6, rtol=0)
    paper = TabularLearner(mdp, make_qirl("paper"), hp, 30, 30, backend=backend).run()
    assert not torch.allclose(probabilities(paper.tables["amplitudes"]), probabilities(a.tables["amplitudes"]), atol=1e-3)


@pytest.mark.parametrize("method", ["matched", "q_learning"])
def test_learns_shortest_paths_and_values_on_the_chain(method):
    """A documented QiRL configuration ("matched") and Q-learning on the 58-state chain: the greedy
    (most probable) path becomes a shortest path from every start for at least 3 of 4 seeds (the
    measured failure rate of each configuration is in docs/results-robustness.md: "matched" can
    lock onto a slightly longer path), and the value estimates on the optimal path approach V* (Q*
    for Q-learning): their error shrinks with training and ends below 15 % (25 % for Q-learning). (QiRL's V is TD(0) of
    its own stochastic policy, so it reaches V* only as the policy becomes deterministic.)"""
    from qirl_torch import QLearning

    mdp = load_markov58()
    v_star, q_star = value_iteration(mdp, 0.99)
    algo = make_qirl("matched") if method == "matched" else QLearning(mdp.action_mask)
    hp = Hyperparameters.grid(eta=[0.1], start_state=[0, 14, 18, 23], seed=range(4))
    learner = TabularLearner(mdp, algo, hp, 300, max_episode_steps=100)
    succ = deterministic_successors(mdp)

    def path_error():
        """Mean relative error of V (or Q of the greedy action) on each learner's V*-optimal path."""
        errors = []
        for b in range(hp.batch_size):
            s = int(hp.start_state[b])
            while not bool(mdp.terminal[s]):
                a = int(q_star[s].argmax())
                est = learner.tables["values"][b, s] if method == "matched" else learner.tables["q"][b, s, a]
                target = v_star[s] if method == "matched" else q_star[s, a]
                errors.append(abs(float(est) - float(target)) / abs(float(target)))
                s = int(succ[s, a])
        return sum(errors) / len(errors)

    while int(learner.state["episode"].min()) < 100:
        learner.run(max_steps=100)
    early = path_error()
    learner.run()
    final = path_error()
    lengths = greedy_path_lengths(succ, mdp.terminal, learner.greedy_actions(), hp.start_state, 40)
    shortest = torch.tensor([15, 8, 9, 11]).repeat_interleave(4)
    optimal = (lengths == shortest).reshape(4, 4)
    assert (optimal.sum(-1) >= 3).all(), lengths
    bound = 0.15 if method == "matched" else 0.25  # Q-learning's far states converge more slowly at eta = 0.1
    assert final < early and final < bound, (early, final)
