"""qirl_torch.env_runner: the batched runner against a plain per-learner loop, and tabular QiRL
learning obstacle avoidance on the sparse grid map through the discretiser (paper Sec. V-A, Fig. 6)."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from qirl_envs import DiscretizeObservation, GridNavEnv, RangeDiscretizer
from qirl_torch import Hyperparameters, QLearning, rng
from qirl_torch.configs import make_qirl
from qirl_torch.env_runner import EnvRunner
from qirl_torch.nav_runner import NavRunner

DISC = RangeDiscretizer(16, edges=(10.0,))  # 2^8 = 256 states


def make_algorithm(name):
    if name == "q":
        return QLearning(torch.ones(DISC.num_states, 8, dtype=torch.bool))
    return make_qirl(name)


def reference_loop(env, algorithm, hp, num_episodes, num_steps):
    """Plain per-learner loop: each learner's act/update on its own [1, ...] table slice, the
    bookkeeping in Python scalars, the env stepped and partially reset by hand."""
    B = hp.batch_size
    mask = torch.ones(DISC.num_states, 8, dtype=torch.bool)
    tables = [algorithm.init_tables(mask, 1) for _ in range(B)]
    hps = [hp.select(slice(b, b + 1)) for b in range(B)]
    keys = [{s: rng.stream_key(h.seed, s) for s in (1, 2, 3, 4)} for h in hps]
    records = [[] for _ in range(B)]  # (steps, return, success, terminated) per finished episode
    ep_steps, ep_return = [0] * B, [0.0] * B
    root = env.reset()
    for t in range(num_steps):
        obs = DISC(root["observation"])
        actions = []
        for b in range(B):
            draw = lambda stream, b=b: rng.uniform(keys[b][stream], t)  # noqa: E731
            actions.append(int(algorithm.act(tables[b], hps[b], obs[b:b + 1], draw)))
        root["action"] = torch.tensor(actions)
        nxt = env.step(root)["next"]
        next_obs = DISC(nxt["observation"])
        for b in range(B):
            if len(records[b]) >= num_episodes:
                continue  # finished: no update, no record
            r, term, trunc = float(nxt["reward"][b, 0]), bool(nxt["terminated"][b, 0]), bool(nxt["truncated"][b, 0])
            algorithm.update(tables[b], hps[b], obs[b:b + 1], torch.tensor([actions[b]]), torch.tensor([r]),
                             next_obs[b:b + 1], torch.tensor([term]), torch.tensor([True]))
            ep_steps[b] += 1
            ep_return[b] += r
            if term or trunc:
                records[b].append((ep_steps[b], ep_return[b], term and r > 0, term))
                ep_steps[b], ep_return[b] = 0, 0.0
        done = nxt["done"].reshape(B)
        root = TensorDict({"observation": nxt["observation"]}, batch_size=[B])
        if bool(done.any()):  # new episodes for the robots that are done, the others go on
            fresh = env.reset(TensorDict({"_reset": done[:, None]}, batch_size=[B]))["observation"]
            root["observation"] = torch.where(done[:, None], fresh, nxt["observation"])
    return tables, records


@pytest.mark.parametrize("name", ["q", "matched", "paper"])
def test_runner_matches_per_learner_loop(name):
    B, E = 8, 3
    hp = Hyperparameters.create(B, eta=0.5, gamma=0.9, epsilon=0.2, seed=list(range(5, 5 + B)))
    # max_steps=40 on the clustered map: both collisions (termination) and time limits (truncation).
    runner = EnvRunner(GridNavEnv(B, maps="clustered", task="wander", max_steps=40, seed=3), make_algorithm(name), hp,
                       E, discretizer=DISC)
    res = runner.run()
    assert bool((res.episodes_done == E).all())
    tables, records = reference_loop(GridNavEnv(B, maps="clustered", task="wander", max_steps=40, seed=3),
                                     make_algorithm(name), hp, E, res.total_steps)
    assert res.terminated.any() and (~res.terminated).any(), "the check needs both terminations and truncations"
    for b in range(B):
        assert len(records[b]) == E
        assert res.steps[b].tolist() == [r[0] for r in records[b]]
        assert res.returns[b].tolist() == pytest.approx([r[1] for r in records[b]])
        assert res.success[b].tolist() == [r[2] for r in records[b]]
        assert res.terminated[b].tolist() == [r[3] for r in records[b]]
        for key, value in res.tables.items():
            torch.testing.assert_close(value[b:b + 1], tables[b][key], rtol=1e-6, atol=1e-6)


def test_state_key_path_equals_discretizer_path():
    B, E = 4, 3
    hp = Hyperparameters.create(B, eta=0.3, seed=[1, 2, 3, 4])
    a = EnvRunner(GridNavEnv(B, task="wander", max_steps=20, seed=1), make_qirl("matched"), hp, E, discretizer=DISC).run()
    env = TransformedEnv(GridNavEnv(B, task="wander", max_steps=20, seed=1), DiscretizeObservation(DISC))
    b = EnvRunner(env, make_qirl("matched"), hp, E).run()
    assert torch.equal(a.steps, b.steps) and torch.equal(a.terminated, b.terminated)
    assert torch.equal(a.tables["amplitudes"], b.tables["amplitudes"])


def test_state_dict_round_trip_and_errors():
    hp = Hyperparameters.create(2, seed=[0, 1])
    r = EnvRunner(GridNavEnv(2, task="wander", max_steps=10, seed=0), make_algorithm("q"), hp, 3, discretizer=DISC)
    r.run(max_steps=25)
    sd = {k: (dict((kk, vv.clone()) for kk, vv in v.items()) if isinstance(v, dict) else v) for k, v in r.state_dict().items()}
    r2 = EnvRunner(r.env, make_algorithm("q"), hp, 3, discretizer=DISC)
    r2.load_state_dict(sd)
    assert torch.equal(r2.tables["q"], r.tables["q"]) and torch.equal(r2.state["steps"], r.state["steps"])
    assert r2.counter == r.counter == 25
    env = GridNavEnv(2, task="wander", max_steps=10, seed=0)
    with pytest.raises(ValueError, match="episodes"):
        EnvRunner(env, make_algorithm("q"), hp, 4, discretizer=DISC).load_state_dict(sd)
    with pytest.raises(ValueError, match="3 learners but the env has batch size 2"):
        EnvRunner(env, make_algorithm("q"), Hyperparameters.create(3), 3, discretizer=DISC)
    with pytest.raises(ValueError, match="action_mask must be bool"):
        EnvRunner(env, make_algorithm("q"), hp, 3, discretizer=DISC,
                  action_mask=torch.ones(256, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="no 'state' observation"):
        EnvRunner(env, make_algorithm("q"), hp, 3)
    with pytest.raises(ValueError, match="num_episodes"):
        EnvRunner(env, make_algorithm("q"), hp, 0, discretizer=DISC)


def test_qirl_learns_obstacle_avoidance_on_sparse_map():
    """Fig. 6 analogue, small: steps per episode of tabular QiRL rise with training.

    Configuration "matched+shrink" (phase-matched amplification that also shrinks the chosen
    action on negative evidence, i.e. after a collision); "paper" and "matched" learn more slowly,
    see docs/envs.md "Learning results". 32 learners (seeds 0..31) on the sparse map, wander task
    (time limit 300), 256-state discretiser, 3000 lockstep steps. Per learner: mean steps of its
    first 5 episodes vs its last 5 completed ones; the paired differences must be positive with a
    t statistic above 4, and the mean must rise by 30 %. It runs on the fast path (NavRunner, the C
    kernel), which tests/test_fast_env_path.py checks step by step against this EnvRunner.
    """
    B, T = 32, 3000
    hp = Hyperparameters.create(B, eta=0.1, gamma=0.99, seed=list(range(B)))
    runner = NavRunner(GridNavEnv(B, task="wander", max_steps=300, seed=0), make_qirl("matched+shrink"), hp, 1000,
                       DISC)
    res = runner.run(max_steps=T)
    done = res.episodes_done
    assert int(done.min()) >= 10, f"every learner needs >= 10 episodes in {T} steps, got {done.tolist()}"
    steps = res.steps.to(torch.float64)
    first = steps[:, :5].mean(1)
    idx = (done[:, None] - 5 + torch.arange(5)[None, :])  # the last 5 completed episodes
    last = steps.gather(1, idx).mean(1)
    diff = last - first
    t_stat = float(diff.mean() / (diff.std() / math.sqrt(B)))
    assert float(last.mean()) > 1.3 * float(first.mean()), (float(first.mean()), float(last.mean()))
    assert t_stat > 4, t_stat
