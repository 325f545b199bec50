"""Chunked studies merge exactly into the one-run result (locally, and as Ray tasks when ray is installed)."""

import importlib.util

import pytest
import torch

from conftest import random_mdp
from qirl_torch import Hyperparameters, QiRL, QLearning, TDControl
from qirl_torch.distributed import run_study, split
from qirl_torch.learner import train


def study():
    return Hyperparameters.grid(eta=[0.1, 0.3], start_state=[0, 1], seed=range(40), phi1=[1.0, 3.0])


def assert_same(a, b):
    for key in ("steps", "returns", "success", "episodes_done", "converged_episode"):
        assert torch.equal(getattr(a, key), getattr(b, key)), key
    assert a.total_steps == b.total_steps
    for key in a.tables:
        assert torch.equal(a.tables[key], b.tables[key]), key


MAKERS = {"qirl": lambda m: QiRL(), "qirl-complex128": lambda m: QiRL(dtype=torch.complex128),
          "td": lambda m: TDControl(m), "q": lambda m: QLearning(m.action_mask, "boltzmann")}
#: every backend; complex64 QiRL on the native backend only, since the batched ones' vectorised
#: complex64 kernels may round differently at another batch size (tests/test_learner.py)
CASES = [("qirl", "native"), ("qirl-complex128", "readable"), ("qirl-complex128", "fused")] + \
        [(n, b) for n in ("td", "q") for b in ("readable", "fused", "native")]


@pytest.mark.parametrize("name,backend", CASES)
def test_local_chunks_merge_into_one_run(name, backend):
    mdp = random_mdp(seed=4)
    hp = study()
    make = MAKERS[name]
    one = train(mdp, make(mdp), hp, 12, max_episode_steps=30, backend=backend)
    assert int(one.success.sum()) > 0 and float(one.returns.abs().sum()) > 0
    merged = run_study(mdp, make(mdp), hp, 12, chunk_size=64, executor="local", max_episode_steps=30, backend=backend)
    assert_same(merged, one)


def test_split_sizes_and_errors():
    assert [c.batch_size for c in split(study(), 7)] == [64, 64, 64, 64, 64]
    assert [c.batch_size for c in split(study(), 65)] == [128, 128, 64]
    with pytest.raises(ValueError, match="chunk_size"):
        split(study(), 0)
    with pytest.raises(ValueError, match="executor"):
        run_study(random_mdp(), QiRL(), study(), 2, executor="dask")


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (optional extra 'ray')")
def test_ray_tasks_merge_into_one_run():
    import ray

    mdp = random_mdp(seed=4)
    hp = study()
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True)
    try:
        got = run_study(mdp, QiRL(), hp, 12, chunk_size=64, max_episode_steps=30)
    finally:
        ray.shutdown()
    assert_same(got, train(mdp, QiRL(), hp, 12, max_episode_steps=30))
