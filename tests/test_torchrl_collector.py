"""qirl_torch.torchrl inside TorchRL collectors: agreement with the native learner, multi-process,
Gymnasium envs, checkpoints, logging."""

import os

import pytest

from qirl_torch.configs import make_qirl
import torch
from torchrl.envs import GymEnv

from qirl_envs import MARKOV58_STARTS, TabularEnv, load_markov58
from qirl_torch import Hyperparameters, QiRL, QLearning, TabularLearner, TDControl
from qirl_torch.torchrl import (
    CheckpointError,
    LearnerTables,
    TabularUpdate,
    load_checkpoint,
    log_metrics,
    make_collector,
    make_logger,
    qirl_policy,
    save_checkpoint,
)
from qirl_torch.torchrl.checkpoint import restore_tabular_env_state, tabular_env_state

B, M = 8, 40


def _hp(**kw):
    kw.setdefault("start_state", torch.tensor(MARKOV58_STARTS).repeat(2))
    return Hyperparameters.create(B, seed=torch.arange(B) + 3, eta=0.1, k=0.05, epsilon=0.2, **kw)


def _setup(algo_fn, mdp, hp, **env_kw):
    env = TabularEnv(mdp, B, start_states=hp.start_state, max_episode_steps=M, **env_kw)
    tables = LearnerTables(algo_fn(env.mdp), env.mdp.action_mask, num_learners=B)
    return env, tables, qirl_policy(tables, hp, env=env), TabularUpdate(tables, hp)


ALGOS = {"qirl": lambda mdp: QiRL(), "q_eps": lambda mdp: QLearning(mdp.action_mask),
         "td_boltzmann": lambda mdp: TDControl(mdp, "boltzmann")}


@pytest.mark.parametrize("name", sorted(ALGOS))
def test_collector_one_step_batches_equal_native_learner(name):
    """frames_per_batch = B: same actions, same tables as TabularLearner, step for step (episodes
    ending by termination and by truncation at M steps both occur in 150 steps)."""
    mdp, hp, steps = load_markov58(), _hp(), 150
    env, tables, policy, update = _setup(ALGOS[name], mdp, hp)
    native = TabularLearner(mdp, ALGOS[name](mdp), hp, num_episodes=10**6, max_episode_steps=M)
    saw_trunc = saw_term = False
    for batch in make_collector(env, policy, frames_per_batch=B, total_frames=B * steps):
        info = native.step()
        assert torch.equal(batch["action"][:, 0], info["action"])
        update(batch)
        saw_trunc |= bool(info["truncated"].any())
        saw_term |= bool(info["terminated"].any())
    for key, value in native.tables.items():
        assert torch.equal(tables.core_tables()[key], value), key
    assert int(policy.counter) == native.counter == steps
    assert saw_trunc and (saw_term or name != "qirl")


def test_collector_multi_step_batches_equal_replayed_loop():
    """frames_per_batch = B * T: the update of each [B, T] batch equals the core loop over t."""
    mdp, hp, T = load_markov58(), _hp(), 7
    env, tables, policy, update = _setup(ALGOS["qirl"], mdp, hp)
    oracle = QiRL().init_tables(mdp.action_mask, B)
    algo = QiRL()
    for batch in make_collector(env, policy, frames_per_batch=B * T, total_frames=B * T * 6):
        assert batch.batch_size == (B, T)
        for t in range(T):
            s = batch[:, t]
            algo.update(oracle, hp, s["observation"], s["action"], s["next", "reward"][:, 0], s["next", "observation"],
                        s["next", "terminated"][:, 0])
        update(batch)
        for key in oracle:
            assert torch.equal(tables.core_tables()[key], oracle[key])


def _make_env():
    mdp = load_markov58()
    return TabularEnv(mdp, 2, start_states=torch.tensor([0, 14]), max_episode_steps=M)


@pytest.fixture
def fork_start_method():
    """Workers by fork (seconds faster to start than spawn); the previous start method is restored."""
    import multiprocessing as mp
    previous = mp.get_start_method(allow_none=True)
    mp.set_start_method("fork", force=True)
    yield
    mp.set_start_method(previous, force=True)


def test_multisync_collector_two_workers_share_the_table(fork_start_method):
    """Two worker processes, one shared table updated in place by the main process: every batch
    after the first was measured on the table exactly as the previous update left it."""
    mdp = load_markov58()
    hp = Hyperparameters.create(1, seed=[0], eta=0.2, k=0.05)
    # the default configuration moves the chosen action's row on every update (the paper's rule
    # leaves rows unchanged until a return is positive, which 60 frames may not reach)
    tables = LearnerTables(make_qirl(), mdp.action_mask)  # shared by both workers' envs
    policy = qirl_policy(tables, hp, env=_make_env())
    update = TabularUpdate(tables, hp)
    collector = make_collector(_make_env, policy, frames_per_batch=2 * 2 * 5, total_frames=2 * 2 * 5 * 3, num_workers=2)
    collector.set_seed(11)
    try:
        for i, batch in enumerate(collector):
            assert batch.batch_size == (2, 2, 5)  # [worker, env, time]
            if i > 0:
                obs = batch["observation"][..., 0]
                expect = tables.core_tables()["amplitudes"][0][obs]
                assert torch.equal(batch["amplitudes"][..., 0, :], expect)
            update(batch)
            collector.update_policy_weights_()
    finally:
        collector.shutdown()
    assert not torch.equal(tables.core_tables()["amplitudes"], make_qirl().init_tables(mdp.action_mask, 1)["amplitudes"])
    # the two workers drew from different streams
    assert not torch.equal(batch["action"][0], batch["action"][1]) or not torch.equal(batch["observation"][0],
                                                                                        batch["observation"][1])


GYM_CASES = [
    ("FrozenLake-v1", dict(is_slippery=False), 16, True),
    ("FrozenLake-v1", dict(is_slippery=True), 16, False),
    ("FrozenLake8x8-v1", dict(is_slippery=False), 64, False),
    ("FrozenLake8x8-v1", dict(is_slippery=True), 64, True),
    ("CliffWalking-v1", dict(), 48, True),
]


@pytest.mark.parametrize("env_id,kw,S,categorical", GYM_CASES)
def test_gym_env_through_collector(env_id, kw, S, categorical):
    env = GymEnv(env_id, categorical_action_encoding=categorical, **kw)
    env.set_seed(0)
    mask = torch.ones(S, 4, dtype=torch.bool)
    for algo in (QiRL(), QLearning(mask)):
        tables = LearnerTables(algo, mask)  # one shared table, unbatched env
        hp = Hyperparameters.create(1, seed=[5], eta=0.5, k=0.5)
        policy = qirl_policy(tables, hp, env=env)
        assert policy.observation_encoding == ("index" if categorical else "one_hot")
        assert policy.action_encoding == ("index" if categorical else "one_hot")
        update = TabularUpdate(tables, hp, observation_encoding=policy.observation_encoding)
        for batch in make_collector(env, policy, frames_per_batch=20, total_frames=60):
            update(batch)
        assert batch.batch_size == (20,)
        assert int(update.updates) == 60
        if env_id.startswith("CliffWalking"):  # -1 per step: V (or Q) moves at once (L = 0: r + V < 0)
            key = "values" if "values" in tables.core_tables() else "q"
            assert not torch.equal(tables.core_tables()[key], algo.init_tables(mask, 1)[key])


def test_gym_frozenlake_q_learning_learns_deterministic_4x4():
    env = GymEnv("FrozenLake-v1", is_slippery=False, categorical_action_encoding=True)
    env.set_seed(0)
    mask = torch.ones(16, 4, dtype=torch.bool)
    tables = LearnerTables(QLearning(mask), mask)
    hp = Hyperparameters.create(1, seed=[1], eta=1.0, epsilon=0.5, gamma=0.9)
    policy = qirl_policy(tables, hp, env=env)
    update = TabularUpdate(tables, hp)
    for batch in make_collector(env, policy, frames_per_batch=200, total_frames=800):
        update(batch)
    from torchrl.envs.utils import ExplorationType, set_exploration_type
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        r = env.rollout(20, policy)
    assert float(r["next", "reward"].sum()) == 1.0  # the greedy policy reaches the goal


def test_non_discrete_observation_spec_points_to_neural_policies():
    env = GymEnv("CartPole-v1")
    mask = torch.ones(4, 2, dtype=torch.bool)
    with pytest.raises(TypeError, match="neural policy"):
        qirl_policy(LearnerTables(QiRL(), mask), None, env=env)


def test_action_count_mismatch():
    env = GymEnv("FrozenLake-v1", categorical_action_encoding=True)
    with pytest.raises(ValueError, match="4 actions but the table has 3"):
        qirl_policy(LearnerTables(QiRL(), torch.ones(16, 3, dtype=torch.bool)), None, env=env)


# -------------------------------------------------------------------------------------------------
# checkpoints
# -------------------------------------------------------------------------------------------------

def _run(env, policy, update, batches, T=3):
    out = []
    for batch in make_collector(env, policy, frames_per_batch=B * T, total_frames=B * T * batches, reset_at_each_iter=True):
        out.append(batch["action"].clone())
        update(batch)
    return out


def test_checkpoint_resumes_to_the_same_continuation(tmp_path):
    mdp = random_mdp_stochastic()
    hp = _hp(start_state=0)
    env, tables, policy, update = _setup(ALGOS["qirl"], mdp, hp, seed=4)
    _run(env, policy, update, 3)
    path = str(tmp_path / "ckpt.pt")
    extra, gens = tabular_env_state(env)
    save_checkpoint(path, {"tables": tables, "policy": policy, "update": update}, gens, extra)
    reference = _run(env, policy, update, 3)
    final = {k: v.clone() for k, v in tables.core_tables().items()}

    env2, tables2, policy2, update2 = _setup(ALGOS["qirl"], mdp, hp, seed=999)
    extra2 = load_checkpoint(path, {"tables": tables2, "policy": policy2, "update": update2}, {"env": env2._rng})
    restore_tabular_env_state(env2, extra2)
    resumed = _run(env2, policy2, update2, 3)
    assert all(torch.equal(a, b) for a, b in zip(reference, resumed))
    for k, v in final.items():
        assert torch.equal(tables2.core_tables()[k], v)
    raw = torch.load(path, weights_only=True)
    assert raw["modules"]["policy"]["counter"] == 9


def random_mdp_stochastic():
    from conftest import random_mdp
    mdp = random_mdp(num_states=10, num_actions=4, num_outcomes=2, seed=3)
    return mdp


def test_checkpoint_errors_keep_previous(tmp_path):
    mdp = load_markov58()
    hp = _hp()
    env, tables, policy, update = _setup(ALGOS["qirl"], mdp, hp)
    path = str(tmp_path / "ckpt.pt")
    mods = {"tables": tables, "policy": policy}
    save_checkpoint(path, mods)
    _run(env, policy, update, 1)
    save_checkpoint(path, mods)
    assert os.path.exists(path + ".prev")
    size = os.path.getsize(path)
    with open(path, "r+b") as fh:  # truncate the newest
        fh.truncate(size // 2)
    before = {k: v.clone() for k, v in tables.core_tables().items()}
    with pytest.raises(CheckpointError, match=r"is truncated or not a qirl-torch checkpoint.*previous checkpoint"):
        load_checkpoint(path, mods)
    with open(path, "wb") as fh:
        fh.write(b"not a checkpoint at all")
    with pytest.raises(CheckpointError):
        load_checkpoint(path, mods)
    load_checkpoint(path + ".prev", mods)  # the previous one is intact
    assert int(policy.counter) == 0
    # the paper's rule may leave the amplitudes of 3 steps alone (L = 0); V always moves
    assert any(not torch.equal(v, before[k]) for k, v in tables.core_tables().items())
    # a different table shape: ValueError, nothing changed
    other = LearnerTables(QiRL(), mdp.action_mask, num_learners=B - 1)
    snapshot = other.core_tables()["values"].clone()
    with pytest.raises(ValueError, match="shape"):
        load_checkpoint(path + ".prev", {"tables": other})
    assert torch.equal(other.core_tables()["values"], snapshot)
    # an interrupted save leaves the previous file and no temporary
    class Boom(torch.nn.Module):
        def state_dict(self, *a, **k):
            raise RuntimeError("disk full")
    good = open(path + ".prev", "rb").read()
    with pytest.raises(RuntimeError):
        save_checkpoint(path + ".prev", {"tables": tables, "boom": Boom()})
    assert open(path + ".prev", "rb").read() == good
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]


def test_save_interrupted_after_the_temporary_is_written(tmp_path, monkeypatch):
    """The failure comes after the new checkpoint is fully written to its temporary file (at the
    rename): the previous checkpoint is untouched, the temporary is removed, and with
    keep_previous PATH exists at every rename."""
    import qirl_torch.checkpoint_io as io
    mdp = load_markov58()
    env, tables, policy, update = _setup(ALGOS["qirl"], mdp, _hp())
    path = str(tmp_path / "ckpt.pt")
    mods = {"tables": tables, "policy": policy}
    save_checkpoint(path, mods)
    good = open(path, "rb").read()
    _run(env, policy, update, 1)
    real_replace, seen = os.replace, []

    def replace(src, dst):
        seen.append((os.path.basename(src), os.path.getsize(src), os.path.exists(path)))
        if dst == path:
            raise OSError(28, "No space left on device")
        real_replace(src, dst)

    monkeypatch.setattr(io.os, "replace", replace)
    with pytest.raises(OSError, match="No space"):
        save_checkpoint(path, mods)
    assert seen and seen[-1][1] > 0  # the temporary had been written in full when the rename failed
    assert open(path, "rb").read() == good
    assert sorted(os.listdir(tmp_path)) == ["ckpt.pt", "ckpt.pt.prev"]
    assert all(exists for _, _, exists in seen)  # keep_previous never removed PATH
    monkeypatch.setattr(io.os, "replace", real_replace)
    save_checkpoint(path, mods)
    load_checkpoint(path, mods)


def test_load_is_all_or_nothing_and_malformed_files_are_checkpoint_errors(tmp_path):
    mdp = load_markov58()
    env, tables, policy, update = _setup(ALGOS["qirl"], mdp, _hp())
    path = str(tmp_path / "ckpt.pt")
    save_checkpoint(path, {"tables": tables, "policy": policy}, generators={"env": env._rng})
    _run(env, policy, update, 1)
    before = {k: v.clone() for k, v in tables.core_tables().items()}
    counter, rng_state = policy.counter.clone(), env._rng.get_state()
    state = torch.load(path, weights_only=True)
    state["generators"]["env"] = torch.zeros(3, dtype=torch.uint8)  # corrupted generator state
    torch.save(state, path)
    with pytest.raises(CheckpointError, match="generator 'env'"):
        load_checkpoint(path, {"tables": tables, "policy": policy}, generators={"env": env._rng})
    assert all(torch.equal(v, before[k]) for k, v in tables.core_tables().items())
    assert torch.equal(policy.counter, counter) and torch.equal(env._rng.get_state(), rng_state)
    for entry, bad, message in (("table", float("nan"), r"non-finite value \(nan\+0j\)"), ("table", 2.0, "must be normalised")):
        crafted = torch.load(path, weights_only=True)
        amp = crafted["modules"]["tables"]["amplitude_table.table"]
        amp.view(-1)[0] = bad
        crafted["generators"]["env"] = rng_state
        torch.save(crafted, path)
        with pytest.raises(ValueError, match=message):
            load_checkpoint(path, {"policy": policy, "tables": tables})  # policy loads first, then is put back
        assert all(torch.equal(v, before[k]) for k, v in tables.core_tables().items())
        assert torch.equal(policy.counter, counter)
    crafted = torch.load(path, weights_only=True)
    crafted["modules"]["policy"]["counter"].fill_(-7)
    torch.save(crafted, path)
    with pytest.raises(ValueError, match="counter must be >= 0, got -7"):
        load_checkpoint(path, {"policy": policy})
    del state["modules"]
    torch.save(state, path)
    with pytest.raises(CheckpointError, match="no 'modules' entry"):
        load_checkpoint(path, {"tables": tables})
    torch.save([1, 2, 3], path)
    with pytest.raises(CheckpointError, match="not a dict"):
        load_checkpoint(path, {"tables": tables})


def test_csv_logger(tmp_path):
    logger = make_logger("run", str(tmp_path))
    log_metrics(logger, {"td_error": torch.tensor(0.5)}, step=3)
    files = [os.path.join(d, f) for d, _, fs in os.walk(tmp_path) for f in fs]
    assert any("td_error" in f for f in files)
    with pytest.raises(ValueError, match="'nope'"):
        make_logger("run", str(tmp_path), backend="nope")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_collector_on_cuda_equals_cpu():
    mdp = load_markov58()
    hp = _hp()
    results = []
    for dev in ("cpu", "cuda"):
        env = TabularEnv(mdp.to(dev), B, start_states=hp.start_state.to(dev), max_episode_steps=M, device=dev)
        h = hp.to(dev)
        tables = LearnerTables(QiRL(), env.mdp.action_mask, num_learners=B)
        policy, update = qirl_policy(tables, h, env=env), TabularUpdate(tables, h)
        for batch in make_collector(env, policy, frames_per_batch=B, total_frames=B * 60):
            update(batch)
        results.append(tables.core_tables()["values"].cpu())
    assert torch.allclose(results[0], results[1], atol=1e-5)


@pytest.mark.parametrize("kwargs, error, message", [
    ({"total_frames": -5}, ValueError, r"total_frames \(or -1 to collect without end\) must lie in \[1, 2\*\*62\], got -5"),
    ({"total_frames": 0}, ValueError, r"must lie in \[1, 2\*\*62\], got 0"),
    ({"total_frames": 80.0}, TypeError, "total_frames .* must be an int, got float 80.0"),
    ({"frames_per_batch": 0}, ValueError, r"frames_per_batch must lie in \[1, 2\*\*62\], got 0"),
])
def test_make_collector_refuses_frame_counts_torchrl_would_run_forever_on(kwargs, error, message):
    """TorchRL reads any total_frames < 0 as 'without end': -5 must not start an endless collection."""
    mdp, hp = load_markov58(), _hp()
    env, tables, policy, update = _setup(ALGOS["qirl"], mdp, hp)
    with pytest.raises(error, match=message):
        make_collector(env, policy, **{"frames_per_batch": B, "total_frames": B * 3, **kwargs})


def test_make_collector_keeps_minus_one_as_without_end():
    mdp, hp = load_markov58(), _hp()
    env, tables, policy, update = _setup(ALGOS["qirl"], mdp, hp)
    collector = make_collector(env, policy, frames_per_batch=B)
    for i, batch in enumerate(collector):
        if i == 4:
            break
    collector.shutdown()
    assert i == 4 and batch.numel() == B
