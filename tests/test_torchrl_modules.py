"""qirl_torch.torchrl modules: tables, policy, value operator, update; checked against plain core loops."""

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType
from torchrl.data import Bounded, Categorical, OneHot
from torchrl.envs.utils import ExplorationType, set_exploration_type

from conftest import random_mdp, small_chain
from qirl_torch import Hyperparameters, QiRL, QLearning, TDControl, probabilities
from qirl_torch.torchrl import (
    LearnerTables,
    TabularPolicy,
    TabularUpdate,
    decode_observation,
    encoding_from_spec,
    td0_estimator,
)


def _hp(L, **kw):
    kw.setdefault("eta", 0.3)
    kw.setdefault("k", 0.05)
    kw.setdefault("seed", torch.arange(L))
    return Hyperparameters.create(L, **kw)


def _random_batch(mdp, shape, gen, terminated_rate=0.2, truncated_rate=0.1):
    """A [*shape] batch of valid transitions with many repeated states (S is small)."""
    S, A = mdp.num_states, mdp.num_actions
    live = (~mdp.terminal).nonzero().flatten()
    obs = live[torch.randint(0, live.numel(), shape, generator=gen)]
    probs = mdp.action_mask[obs].double()
    action = torch.multinomial(probs.reshape(-1, A), 1, generator=gen).reshape(shape)
    next_obs = torch.randint(0, S, shape, generator=gen)
    reward = torch.randn(shape, generator=gen) * 50
    terminated = torch.rand(shape, generator=gen) < terminated_rate
    truncated = ~terminated & (torch.rand(shape, generator=gen) < truncated_rate)
    one = lambda x: x.unsqueeze(-1)  # noqa: E731
    return TensorDict({
        "observation": obs, "action": action,
        "next": {"observation": next_obs, "reward": one(reward), "terminated": one(terminated),
                 "truncated": one(truncated), "done": one(terminated | truncated)},
    }, batch_size=shape)


def _algorithms(mdp):
    return [QiRL(), QLearning(mdp.action_mask), TDControl(mdp), QLearning(mdp.action_mask, "boltzmann")]


# -------------------------------------------------------------------------------------------------
# tables
# -------------------------------------------------------------------------------------------------

def test_state_dict_round_trip_exact_and_shape_mismatch():
    mdp = random_mdp(seed=1)
    a = LearnerTables(QiRL(), mdp.action_mask, num_learners=3)
    upd = TabularUpdate(a, _hp(3))
    upd(_random_batch(mdp, (3, 6), torch.Generator().manual_seed(0)))
    b = LearnerTables(QiRL(), mdp.action_mask, num_learners=3)
    b.load_state_dict(a.state_dict())
    for k in ("amplitudes", "values"):
        assert torch.equal(a.core_tables()[k], b.core_tables()[k])
    assert not torch.equal(a.core_tables()["amplitudes"], LearnerTables(QiRL(), mdp.action_mask, 3).core_tables()["amplitudes"])
    c = LearnerTables(QiRL(), mdp.action_mask, num_learners=2)
    with pytest.raises(ValueError, match="shape"):
        c.load_state_dict(a.state_dict())


def test_amplitude_table_refuses_real_casts():
    mdp = random_mdp(seed=2)
    t = LearnerTables(QiRL(), mdp.action_mask, num_learners=2)
    t.amplitude_table.table[0, 0, 0] *= 1j  # a genuinely complex entry
    before = t.amplitude_table.table.clone()
    with pytest.raises(TypeError, match="imaginary"):
        t.to(torch.float64)
    with pytest.raises(TypeError, match="imaginary"):
        t.amplitude_table.to(torch.float32)
    assert torch.equal(t.amplitude_table.table, before)
    t.float(), t.double(), t.half()  # only touch floating tensors: the complex table is unchanged
    assert torch.equal(t.amplitude_table.table, before)
    t.to(torch.complex128)
    assert t.amplitude_table.table.dtype == torch.complex128
    with pytest.raises(TypeError, match="complex"):
        t.amplitude_table.table = before.real
    real_sd = {k: (v.real if v.is_complex() else v) for k, v in t.amplitude_table.state_dict().items()}
    with pytest.raises(TypeError, match="dtype"):
        t.amplitude_table.load_state_dict(real_sd)


def test_tensordict_float_swap_is_caught_at_next_use():
    mdp = random_mdp(seed=3)
    t = LearnerTables(QiRL(), mdp.action_mask, num_learners=2)
    params = TensorDict.from_module(t.amplitude_table)
    real = params.float()
    assert not real["table"].is_complex()  # what TensorDict does: the imaginary part is gone
    real.to_module(t.amplitude_table)
    with pytest.raises(TypeError, match="real dtype"):
        t.core_tables()


def test_decode_observation_and_specs():
    assert decode_observation(torch.tensor([0, 3]), 4, "index").tolist() == [0, 3]
    assert decode_observation(torch.eye(4, dtype=torch.int64)[[2, 1]], 4, "one_hot").tolist() == [2, 1]
    with pytest.raises(ValueError, match="outside the table"):
        decode_observation(torch.tensor([0, 4]), 4, "index")
    with pytest.raises(ValueError, match="outside the table"):
        decode_observation(torch.tensor([-1]), 4, "index")
    with pytest.raises(ValueError, match="not one-hot"):
        decode_observation(torch.tensor([[1, 1, 0, 0]]), 4, "one_hot")
    with pytest.raises(TypeError, match="dtype"):
        decode_observation(torch.tensor([0.0]), 4, "index")
    assert encoding_from_spec(Categorical(5), 5) == "index"
    assert encoding_from_spec(OneHot(5), 5) == "one_hot"
    with pytest.raises(TypeError, match="neural policy"):
        encoding_from_spec(Bounded(-1.0, 1.0, shape=(3,)), 5)
    with pytest.raises(ValueError, match="6 states but the table has 5"):
        encoding_from_spec(Categorical(6), 5)


def test_policy_rejects_bad_specs_and_hparams():
    mdp = random_mdp(num_actions=4, seed=4)
    t = LearnerTables(QiRL(), mdp.action_mask, num_learners=2)
    with pytest.raises(ValueError, match="5 actions but the table has 4"):
        TabularPolicy(t, _hp(2), spec=Categorical(5, shape=(2,)))
    with pytest.raises(TypeError, match="neural policy"):
        TabularPolicy(t, _hp(2), observation_spec=Bounded(0.0, 1.0, shape=(2, 3)))
    with pytest.raises(ValueError, match="3 learners but the tables have 2"):
        TabularPolicy(t, _hp(3))
    pol = TabularPolicy(t, _hp(2))
    with pytest.raises(KeyError, match="observation"):
        pol(TensorDict({"obs": torch.zeros(2, dtype=torch.long)}, [2]))
    with pytest.raises(ValueError, match="outside the table"):
        pol(TensorDict({"observation": torch.tensor([0, mdp.num_states])}, [2]))
    with pytest.raises(ValueError, match="batch must be"):
        pol(TensorDict({"observation": torch.zeros(3, dtype=torch.long)}, [3]))


# -------------------------------------------------------------------------------------------------
# policy
# -------------------------------------------------------------------------------------------------

def _skewed_tables(mdp, L, gen):
    t = LearnerTables(QiRL(), mdp.action_mask, num_learners=L)
    amp = torch.randn(L, mdp.num_states, mdp.num_actions, 2, generator=gen)
    amp = torch.view_as_complex(amp) * mdp.action_mask
    t.amplitude_table.table.copy_(amp / amp.abs().square().sum(-1, keepdim=True).sqrt())
    return t


def test_policy_outputs_match_core_and_log_prob():
    mdp = random_mdp(seed=5)
    gen = torch.Generator().manual_seed(0)
    t = _skewed_tables(mdp, 3, gen)
    pol = TabularPolicy(t, _hp(3))
    obs = torch.tensor([1, 1, 5])
    td = pol(TensorDict({"observation": obs}, [3]))
    amp = t.core_tables()["amplitudes"][torch.arange(3), obs]
    assert torch.equal(td["amplitudes"], amp) and td["amplitudes"].is_complex()
    assert torch.allclose(td["probs"], probabilities(amp).float())
    chosen = td["probs"].gather(-1, td["action"].unsqueeze(-1)).squeeze(-1)
    assert torch.allclose(td["action_log_prob"], chosen.log())
    assert bool(mdp.action_mask[obs, td["action"]].all())


def test_policy_sampling_frequencies_and_reproducibility():
    mdp = random_mdp(num_states=4, num_actions=4, seed=6)
    gen = torch.Generator().manual_seed(1)
    t = _skewed_tables(mdp, 1, gen)
    pol = TabularPolicy(t, _hp(1, seed=[7]))
    td = TensorDict({"observation": torch.tensor([2])}, [1])
    n = 1500
    with set_exploration_type(ExplorationType.RANDOM):  # what a collector sets
        actions = torch.stack([pol(td.clone())["action"][0] for _ in range(n)])
    p = probabilities(t.core_tables()["amplitudes"][0, 2]).double()
    freq = torch.bincount(actions, minlength=4).double() / n
    # 5 standard errors of a binomial proportion
    assert bool(((freq - p).abs() <= 5 * (p * (1 - p) / n).sqrt() + 1e-9).all()), (freq, p)
    pol2 = TabularPolicy(t, _hp(1, seed=[7]), default_interaction_type=InteractionType.RANDOM)
    again = torch.stack([pol2(td.clone())["action"][0] for _ in range(50)])
    assert torch.equal(again, actions[:50])
    pol3 = TabularPolicy(t, _hp(1, seed=[8]))
    with set_exploration_type(ExplorationType.RANDOM):
        other = torch.stack([pol3(td.clone())["action"][0] for _ in range(50)])
    assert not torch.equal(other, actions[:50])


def test_deterministic_mode_takes_most_probable_lowest_index_and_one_hot():
    mdp = small_chain()  # state 0: actions {0, 1}; other states {0, 1, 2}; uniform amplitudes tie
    t = LearnerTables(QiRL(), mdp.action_mask)  # shared table
    spec = OneHot(3, shape=(4, 3), dtype=torch.int64)
    pol = TabularPolicy(t, None, spec=spec)
    td = TensorDict({"observation": torch.tensor([0, 1, 2, 3])}, [4])
    for mode in (ExplorationType.DETERMINISTIC, ExplorationType.MODE):
        with set_exploration_type(mode):
            out = pol(td.clone())["action"]
        assert out.shape == (4, 3) and torch.equal(out.sum(-1), torch.ones(4, dtype=torch.int64))
        assert torch.equal(out.argmax(-1), torch.zeros(4, dtype=torch.int64))
    amp = t.amplitude_table.table
    amp[2] = torch.tensor([0.6, 0.8, 0.0], dtype=amp.dtype)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert pol(td.clone())["action"].argmax(-1).tolist() == [0, 0, 1, 0]
    # TorchRL's default outside a collector is deterministic (as ProbabilisticActor's) ...
    assert pol.default_interaction_type == InteractionType.DETERMINISTIC
    assert pol(td.clone())["action"].argmax(-1).tolist() == [0, 0, 1, 0]
    assert int(pol.counter) == 0  # no random draw spent
    # ... and RANDOM (what collectors set) samples: not always the argmax
    with set_exploration_type(ExplorationType.RANDOM):
        draws = torch.stack([pol(td.clone())["action"].argmax(-1)[2] for _ in range(60)])
    assert set(draws.tolist()) == {0, 1}


def test_policy_for_baselines_matches_core_act():
    mdp = random_mdp(seed=7)
    L = 4
    hp = _hp(L, epsilon=0.3)
    for algo in (QLearning(mdp.action_mask), TDControl(mdp, "boltzmann")):
        t = LearnerTables(algo, mdp.action_mask, num_learners=L)
        for tab in t.core_tables().values():
            tab.copy_(torch.randn(tab.shape, generator=torch.Generator().manual_seed(3)))
        pol = TabularPolicy(t, hp)
        assert pol.out_keys == ["action", "probs", "action_log_prob"]
        obs = torch.tensor([0, 2, 2, 5])
        with set_exploration_type(ExplorationType.RANDOM):
            out = pol(TensorDict({"observation": obs}, [L]))
        from qirl_torch import rng
        keys = {s: rng.stream_key(hp.seed, s) for s in (rng.STREAM_EXPLORE, rng.STREAM_EXPLORE_ACTION)}
        expect = algo.act(t.core_tables(), hp, obs, lambda s: rng.uniform(keys[s], 0))
        assert torch.equal(out["action"], expect)
        assert torch.allclose(out["probs"].double(), algo.action_probabilities(t.core_tables(), obs, hp).double(), atol=1e-6)


# -------------------------------------------------------------------------------------------------
# update: duplicate semantics against the step-by-step loop
# -------------------------------------------------------------------------------------------------

def _loop_per_learner(algo, tables, hp, batch):
    """Oracle: the core update one time step at a time, on plain tensors."""
    T = batch.shape[-1]
    for t in range(T):
        s = batch[:, t]
        algo.update(tables, hp, s["observation"], s["action"], s["next", "reward"][:, 0], s["next", "observation"],
                    s["next", "terminated"][:, 0])


def _loop_shared(algo, tables, hp, batch):
    """Oracle: one transition at a time, time-major then env index."""
    N, T = batch.shape
    for t in range(T):
        for n in range(N):
            s = batch[n:n + 1, t]
            algo.update(tables, hp, s["observation"], s["action"], s["next", "reward"][:, 0], s["next", "observation"],
                        s["next", "terminated"][:, 0])


@pytest.mark.parametrize("algo_index", range(4))
def test_update_per_learner_equals_step_loop(algo_index):
    mdp = random_mdp(num_states=5, num_actions=4, seed=8)
    algo = _algorithms(mdp)[algo_index]
    L, T = 3, 12
    hp = _hp(L)
    batch = _random_batch(mdp, (L, T), torch.Generator().manual_seed(algo_index))
    obs = batch["observation"]
    assert any(len(set(obs[b].tolist())) < T for b in range(L))  # repeated states in one batch
    t = LearnerTables(algo, mdp.action_mask, num_learners=L)
    oracle = algo.init_tables(mdp.action_mask, L)
    metrics = TabularUpdate(t, hp)(batch.clone())
    _loop_per_learner(algo, oracle, hp, batch)
    for key, value in oracle.items():
        assert torch.equal(t.core_tables()[key], value), key
    assert math.isfinite(float(metrics["td_error"])) and "greedy_prob" in metrics.keys()
    if isinstance(algo, QiRL):
        assert float(metrics["iterations"]) > 0  # amplification happened


@pytest.mark.parametrize("algo_index", range(4))
def test_update_shared_table_equals_time_major_loop(algo_index):
    mdp = random_mdp(num_states=5, num_actions=4, seed=9)
    algo = _algorithms(mdp)[algo_index]
    N, T = 4, 6
    hp = _hp(1)
    batch = _random_batch(mdp, (N, T), torch.Generator().manual_seed(10 + algo_index))
    t = LearnerTables(algo, mdp.action_mask)  # shared
    oracle = algo.init_tables(mdp.action_mask, 1)
    TabularUpdate(t, hp)(batch.clone())
    _loop_shared(algo, oracle, hp, batch)
    for key, value in oracle.items():
        assert torch.equal(t.core_tables()[key], value), key
    # the order matters: the env-major order gives other tables (so the test can fail)
    other = algo.init_tables(mdp.action_mask, 1)
    for n in range(N):
        _loop_shared(algo, other, hp, batch[n:n + 1])
    assert any(not torch.equal(other[k], oracle[k]) for k in oracle)


def test_update_rejects_bad_batches():
    mdp = random_mdp(num_states=5, num_actions=4, seed=11)
    t = LearnerTables(QiRL(), mdp.action_mask, num_learners=2)
    upd = TabularUpdate(t, _hp(2))
    good = _random_batch(mdp, (2, 3), torch.Generator().manual_seed(0))
    for key in ["observation", "action", ("next", "observation"), ("next", "reward"), ("next", "terminated")]:
        bad = good.clone()
        del bad[key]
        with pytest.raises(KeyError, match="no .* entry"):
            upd(bad)
    with pytest.raises(ValueError, match=r"must be \[2, T\]"):
        upd(_random_batch(mdp, (3, 3), torch.Generator().manual_seed(0)))
    bad = good.clone()
    bad["next", "observation"][0, 0] = 5
    with pytest.raises(ValueError, match="outside the table"):
        upd(bad)
    bad = good.clone()
    bad["action"][0, 0] = 4
    with pytest.raises(ValueError, match="outside the table's actions"):
        upd(bad)
    masked = (~mdp.action_mask).nonzero()
    bad = good.clone()
    bad["observation"][0, 0], bad["action"][0, 0] = masked[0, 0], masked[0, 1]
    with pytest.raises(ValueError, match="not valid in state"):
        upd(bad)


def test_set_keys_renames_inputs():
    mdp = random_mdp(num_states=5, num_actions=4, seed=12)
    batch = _random_batch(mdp, (2, 4), torch.Generator().manual_seed(1))
    renamed = batch.clone()
    renamed.rename_key_("observation", "state")
    renamed.rename_key_(("next", "observation"), ("next", "state"))
    a, b = (LearnerTables(QiRL(), mdp.action_mask, num_learners=2) for _ in range(2))
    TabularUpdate(a, _hp(2))(batch)
    upd = TabularUpdate(b, _hp(2))
    upd.set_keys(observation="state")
    upd(renamed)
    assert torch.equal(a.core_tables()["amplitudes"], b.core_tables()["amplitudes"])
    assert "advantage" in renamed.keys()


def test_terminated_stops_bootstrap_truncated_does_not():
    mdp = small_chain()
    t = LearnerTables(QiRL(), mdp.action_mask, num_learners=2)
    t.value_table.table[:, 2] = 10.0
    hp = _hp(2, eta=0.5, gamma=0.9)
    # learner 0 terminates (1 -> 2), learner 1 is truncated (1 -> 2): V(1) = 0.5 (r + [0 | 0.9 * 10])
    batch = TensorDict({
        "observation": torch.tensor([[1], [1]]), "action": torch.tensor([[0], [0]]),
        "next": {"observation": torch.tensor([[2], [2]]), "reward": torch.tensor([[[-1.0]], [[-1.0]]]),
                 "terminated": torch.tensor([[[True]], [[False]]]), "truncated": torch.tensor([[[False]], [[True]]]),
                 "done": torch.tensor([[[True]], [[True]]])},
    }, batch_size=[2, 1])
    TabularUpdate(t, hp)(batch)
    v = t.core_tables()["values"][:, 1]
    assert torch.allclose(v, torch.tensor([0.5 * -1.0, 0.5 * (-1.0 + 0.9 * 10.0)]))
    assert torch.allclose(batch["advantage"][:, 0, 0], torch.tensor([-1.0, -1.0 + 9.0]))


def test_td0_estimator_gives_the_core_td_error_on_the_pre_update_table():
    mdp = random_mdp(num_states=6, num_actions=4, seed=13)
    L, T = 3, 5
    hp = _hp(L, gamma=[0.9, 0.5, 0.99])
    t = LearnerTables(QiRL(), mdp.action_mask, num_learners=L)
    t.value_table.table.copy_(torch.randn(L, 6, generator=torch.Generator().manual_seed(0)))
    V = t.core_tables()["values"].clone()
    batch = _random_batch(mdp, (L, T), torch.Generator().manual_seed(2))
    est = td0_estimator(t, hp.gamma)
    est(batch)
    rows = torch.arange(L).unsqueeze(-1)
    term = batch["next", "terminated"][..., 0]
    v_next = torch.where(term, 0.0, V[rows, batch["next", "observation"]])
    expect = batch["next", "reward"][..., 0] + hp.gamma.float().unsqueeze(-1) * v_next - V[rows, batch["observation"]]
    assert torch.allclose(batch["advantage"][..., 0], expect, atol=1e-5)
    # at T = 1 the estimator's advantage is the core's td_error
    one = batch[:, :1].clone()
    core = QiRL().update({k: v.clone() for k, v in t.core_tables().items()}, hp, one["observation"][:, 0],
                         one["action"][:, 0], one["next", "reward"][:, 0, 0], one["next", "observation"][:, 0],
                         one["next", "terminated"][:, 0, 0])
    upd = TabularUpdate(t, hp)
    metrics = upd(one)
    assert torch.allclose(one["advantage"][:, 0, 0], core["td_error"], atol=1e-5)
    assert torch.allclose(metrics["td_error"], core["td_error"].mean().float(), atol=1e-5)
