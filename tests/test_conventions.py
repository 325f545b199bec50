"""TorchRL and Gymnasium conventions (issue 15): transforms on TabularEnv, the policy's exploration
default, TabularUpdate's loss entries, loggers through TorchRL's, Gymnasium seeding and time
limits, checkpoint read errors, ``__version__``."""

from __future__ import annotations

import pytest
import torch

from qirl_envs import load_markov58

torchrl = pytest.importorskip("torchrl")
from torchrl.envs import ActionMask, Compose, RewardSum, StepCounter, TransformedEnv  # noqa: E402
from torchrl.envs.utils import RandomPolicy, check_env_specs  # noqa: E402

from qirl_envs.torchrl_env import StateMaskCategorical, StateMaskOneHot, TabularEnv  # noqa: E402


@pytest.fixture(scope="module")
def chain():
    return load_markov58()


# -- 1. transforms on TabularEnv ------------------------------------------------------------------

TRANSFORMS = {
    "StepCounter": lambda: [StepCounter(20)],
    "RewardSum": lambda: [RewardSum()],
    "ActionMask": lambda: [ActionMask()],
    "ActionMask+StepCounter": lambda: [ActionMask(), StepCounter(20)],
    "StepCounter+ActionMask": lambda: [StepCounter(20), ActionMask()],
    "RewardSum+ActionMask+StepCounter": lambda: [RewardSum(), ActionMask(), StepCounter(20)],
    "StepCounter+RewardSum": lambda: [StepCounter(20), RewardSum()],
}


def _env(chain, transforms, action_encoding="index", B=8):
    base = TabularEnv(chain, batch_size=B, start_states=torch.arange(B) * 3, action_encoding=action_encoding, seed=1)
    return TransformedEnv(base, Compose(*transforms))


def test_the_issue_snippet_runs(chain):
    td = TransformedEnv(TabularEnv(chain), StepCounter(50)).rollout(3)
    assert td.shape == (1, 3)


@pytest.mark.parametrize("action_encoding", ["index", "one_hot"])
@pytest.mark.parametrize("name", list(TRANSFORMS))
def test_rollout_through_transforms_takes_valid_actions(chain, name, action_encoding):
    torch.manual_seed(0)
    env = _env(chain, TRANSFORMS[name](), action_encoding)
    check_env_specs(env)
    td = env.rollout(300, break_when_any_done=False)  # many episodes, with partial resets
    action = td["action"] if action_encoding == "index" else td["action"].argmax(-1)
    assert chain.action_mask[td["observation"], action].all()
    assert td["next", "terminated"].any()
    if "StepCounter" in name:
        assert int(td["next", "step_count"].max()) == 20
        assert td["next", "truncated"].any()
        assert (td["next", "step_count"][td["next", "truncated"]] == 20).all()
    if "RewardSum" in name:
        assert "episode_reward" in td["next"].keys()


def test_action_spec_clones_follow_the_state(chain):
    env = TabularEnv(chain, batch_size=4, start_states=torch.tensor([0, 3, 6, 9]))
    assert isinstance(env.action_spec, StateMaskCategorical)
    clone = env.action_spec.clone()
    assert clone == env.action_spec
    env.rand_step(env.reset())
    assert torch.equal(clone.mask, env.action_spec.mask)
    assert torch.equal(env.action_spec.mask, chain.action_mask[env.state])
    assert isinstance(TabularEnv(chain, action_encoding="one_hot").action_spec, StateMaskOneHot)


def test_terminal_rows_of_the_spec_mask_allow_every_action(chain):
    env = TransformedEnv(TabularEnv(chain, batch_size=2, start_states=0), ActionMask())
    spec = env.action_spec
    spec.update_mask(torch.tensor([[False] * chain.num_actions, [True] + [False] * (chain.num_actions - 1)]))
    assert spec.mask[0].all() and spec.mask[1].tolist() == [True] + [False] * (chain.num_actions - 1)
    assert spec.rand().shape == (2,)


def test_random_policy_and_collector_through_a_transform(chain):
    from torchrl.collectors import Collector

    env = _env(chain, [StepCounter(20), RewardSum()])
    torch.manual_seed(0)
    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=8 * 40, total_frames=8 * 80,
                          auto_register_policy_transforms=False)
    try:
        batches = list(collector)
    finally:
        collector.shutdown()
    assert len(batches) == 2
    for b in batches:
        assert chain.action_mask[b["observation"], b["action"]].all()


# -- 3. TabularUpdate: TorchRL's loss_* convention ------------------------------------------------

@pytest.mark.parametrize("algo_name", ["qirl", "q", "td"])
def test_tabular_update_returns_a_detached_loss_td(algo_name):
    from conftest import random_mdp
    from test_torchrl_modules import _random_batch

    from qirl_torch import Hyperparameters, QiRL, QLearning, TDControl
    from qirl_torch.torchrl import LearnerTables, TabularUpdate
    from torchrl.objectives import LossModule

    mdp = random_mdp(seed=11)
    algo = {"qirl": QiRL(), "q": QLearning(mdp.action_mask), "td": TDControl(mdp)}[algo_name]
    L = 5
    hp = Hyperparameters.create(L, eta=0.3, k=0.05, seed=torch.arange(L))
    update = TabularUpdate(LearnerTables(algo, mdp.action_mask, num_learners=L), hp)
    assert isinstance(update, LossModule)
    batch = _random_batch(mdp, (L, 1), torch.Generator().manual_seed(2))  # one step each: no repeats
    out = update(batch)
    losses = [v for k, v in out.items() if k.startswith("loss")]
    assert [k for k in out.keys() if k.startswith("loss")] == ["loss_td"]
    total = sum(losses)
    assert total.ndim == 0 and torch.isfinite(total) and not total.requires_grad
    # the TD error of each transition, on the pre-update table, is the estimator's advantage
    torch.testing.assert_close(out["loss_td"], 0.5 * batch["advantage"].double().square().mean().float(),
                               rtol=1e-5, atol=1e-6)
    assert float(out["loss_td"]) > 0
    # all steps masked (padding): nothing applied, loss 0
    batch2 = _random_batch(mdp, (L, 2), torch.Generator().manual_seed(3))
    batch2["collector", "mask"] = torch.zeros(L, 2, dtype=torch.bool)
    assert float(update(batch2)["loss_td"]) == 0.0


# -- 4. loggers through torchrl.record.loggers.get_logger -----------------------------------------

def test_make_logger_goes_through_get_logger(tmp_path, monkeypatch):
    import torchrl.record.loggers as loggers
    from torchrl.record.loggers import CSVLogger

    from qirl_torch.torchrl import log_metrics, make_logger

    calls = []
    real = loggers.get_logger

    def spy(*args, **kwargs):
        calls.append((args, kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(loggers, "get_logger", spy)
    logger = make_logger("exp", str(tmp_path), backend="csv")
    assert isinstance(logger, CSVLogger)
    assert calls == [(("csv",), {"logger_name": str(tmp_path), "experiment_name": "exp"})]
    log_metrics(logger, {"td_error": torch.tensor(0.25), "frames": 8}, step=2)
    assert (tmp_path / "exp" / "scalars" / "td_error.csv").exists()
    with pytest.raises(ValueError, match="shape"):
        log_metrics(logger, {"v": torch.zeros(3)}, step=0)


@pytest.mark.parametrize("backend, package", [("tensorboard", "tensorboard"), ("wandb", "wandb"), ("mlflow", "mlflow")])
def test_make_logger_names_the_missing_package(tmp_path, monkeypatch, backend, package):
    from qirl_torch.torchrl import logging as qlog

    monkeypatch.setattr(qlog, "_installed", lambda name: False)
    with pytest.raises(ImportError, match=f"pip install {package}"):
        qlog.make_logger("exp", str(tmp_path), backend=backend)
    assert qlog.resolve_backend("auto") == "csv"
    monkeypatch.setattr(qlog, "_installed", lambda name: True)
    assert qlog.resolve_backend("auto") == "tensorboard"
    with pytest.raises(ValueError, match="'TensorBoard'"):
        qlog.make_logger("exp", str(tmp_path), backend="TensorBoard")


@pytest.mark.parametrize("backend", ["tensorboard", "wandb", "mlflow"])
def test_make_logger_optional_backends_when_installed(tmp_path, backend):
    import importlib.util

    from qirl_torch.torchrl import log_metrics, make_logger

    if importlib.util.find_spec(backend) is None:
        pytest.skip(f"{backend} is not installed")
    kwargs = {"wandb_kwargs": {"mode": "offline"}} if backend == "wandb" else {}
    logger = make_logger("exp", str(tmp_path), backend=backend, **kwargs)
    log_metrics(logger, {"td_error": 0.5}, step=1)


# -- 5. Gymnasium conventions of the qirl/... ids -------------------------------------------------

GYM_IDS = ["qirl/GridNav-v0", "qirl/GridNavClustered-v0", "qirl/GridWander-v0", "qirl/Corridor-v0"]


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_gymnasium_env_checker_passes(env_id):
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import qirl_envs  # noqa: F401  (registers the ids)

    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker reports problems as warnings
        check_env(env.unwrapped)


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_gymnasium_seeding_through_np_random(env_id):
    import gymnasium as gym
    import numpy as np

    import qirl_envs  # noqa: F401

    first = [gym.make(env_id).reset()[0] for _ in range(2)]
    assert not np.array_equal(*first), "two fresh unseeded resets must differ"
    a, b = gym.make(env_id), gym.make(env_id)
    oa, ob = a.reset(seed=7)[0], b.reset(seed=7)[0]
    assert np.array_equal(oa, ob)
    for _ in range(5):
        ra, rb = a.step(1), b.step(1)
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]
    assert not np.array_equal(a.reset(seed=8)[0], gym.make(env_id).reset(seed=7)[0])
    # the next unseeded reset continues the seeded stream: reproducible, and a new episode
    a.reset(seed=7), b.reset(seed=7)
    na, nb = a.reset()[0], b.reset()[0]
    assert np.array_equal(na, nb) and not np.array_equal(na, oa)


@pytest.mark.parametrize("env_id, limit", [("qirl/GridNav-v0", 1000), ("qirl/GridWander-v0", 1000),
                                           ("qirl/Corridor-v0", 400)])
def test_gymnasium_max_episode_steps_registered_and_consistent(env_id, limit):
    import gymnasium as gym

    import qirl_envs  # noqa: F401

    env = gym.make(env_id)
    assert env.spec.max_episode_steps == limit == env.unwrapped.core.params.max_steps
    # both limits changed together: the episode is truncated at N by the env and the TimeLimit at once
    env = gym.make(env_id, max_steps=6, max_episode_steps=6)
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(0)
        steps += 1
    assert steps <= 6 and (terminated or steps == 6)


def test_gymnasium_module_prefixed_id_needs_no_import():
    """``gym.make("qirl_envs:qirl/GridNav-v0")`` imports qirl_envs itself (Gymnasium 1.x has no plugin
    entry points, so the bare id needs ``import qirl_envs`` first: docs/envs.md)."""
    import subprocess
    import sys

    code = ("import gymnasium as gym, sys; assert 'qirl_envs' not in sys.modules; "
            "env = gym.make('qirl_envs:qirl/GridNav-v0'); env.reset(seed=0); print(env.spec.max_episode_steps)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "1000"


# -- 6. checkpoint read errors --------------------------------------------------------------------

def _learner_loader(tmp_path):
    from qirl_torch import Hyperparameters, TabularLearner, make_qirl

    lr = TabularLearner(load_markov58(), make_qirl(), Hyperparameters.create(2), num_episodes=2)
    path = str(tmp_path / "learner.pt")
    lr.save_checkpoint(path)
    return path, lr.load_checkpoint


def _runner_loader(tmp_path):
    from conftest import small_chain

    from qirl_torch import Hyperparameters, QiRL
    from qirl_torch.env_runner import EnvRunner

    mdp = small_chain()
    env = TabularEnv(mdp, 2, start_states=torch.zeros(2, dtype=torch.long), max_episode_steps=20, seed=0)
    runner = EnvRunner(env, QiRL(), Hyperparameters.create(2), 3, state_key="observation", action_mask=mdp.action_mask)
    path = str(tmp_path / "runner.pt")
    runner.save_checkpoint(path)
    return path, runner.load_checkpoint


def _torchrl_loader(tmp_path):
    from qirl_torch import QiRL
    from qirl_torch.torchrl import LearnerTables, load_checkpoint, save_checkpoint

    tables = LearnerTables(QiRL(), load_markov58().action_mask, num_learners=2)
    path = str(tmp_path / "modules.pt")
    save_checkpoint(path, {"tables": tables})
    return path, lambda p: load_checkpoint(p, {"tables": tables})


@pytest.mark.parametrize("damage", ["truncated", "random", "empty"])
@pytest.mark.parametrize("make", [_learner_loader, _runner_loader, _torchrl_loader], ids=["learner", "env_runner", "torchrl"])
def test_unreadable_checkpoints_say_truncated_or_not_a_checkpoint(tmp_path, make, damage):
    import os
    import re

    from qirl_torch import CheckpointError

    path, load = make(tmp_path)
    data = open(path, "rb").read()
    with open(path, "wb") as fh:
        fh.write({"truncated": data[: len(data) // 2], "random": os.urandom(4096), "empty": b""}[damage])
    with pytest.raises(CheckpointError, match=re.escape(repr(path)) + " is truncated or not a qirl-torch checkpoint") as err:
        load(path)
    message = str(err.value)
    assert "weights_only=False" not in message and "Errno" not in message.split("(")[0]
    assert len(message) < 400, message


# -- 7. __version__ -------------------------------------------------------------------------------

def test_version_is_the_distributions_and_import_stays_light():
    import importlib.metadata
    import subprocess
    import sys
    import tomllib
    from pathlib import Path

    import qirl_torch

    assert qirl_torch.__version__ == importlib.metadata.version("qirl-torch")
    pyproject = Path(qirl_torch.__file__).resolve().parents[1] / "pyproject.toml"
    if pyproject.exists():
        assert qirl_torch.__version__ == tomllib.loads(pyproject.read_text())["project"]["version"]
    code = "import sys, qirl_torch; print(qirl_torch.__version__, 'torchrl' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == [qirl_torch.__version__, "False"]


def test_version_fallback_in_an_uninstalled_source_tree(monkeypatch):
    import importlib.metadata

    import qirl_torch

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", missing)
    assert qirl_torch._version() in (importlib.metadata.distribution("qirl-torch").version + "+source", "0+unknown")
