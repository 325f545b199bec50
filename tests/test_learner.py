"""The batched tabular learner against the plain per-step loop, batch independence, records, checkpoints."""

import math

import numpy as np
import pytest
import torch

from conftest import random_mdp, small_chain
from oracles import loop_learner, paper_schedule
from qirl_torch import Hyperparameters, QiRL, QLearning, TabularLearner, TDControl
from qirl_torch.checkpoint_io import CheckpointError
from qirl_torch.configs import make_qirl
from qirl_torch.schedules import PaperSchedule

ALGORITHMS = ["qirl", "td_epsilon_greedy", "td_boltzmann", "q_epsilon_greedy", "q_boltzmann"]


def make_algorithm(name, mdp):
    if name == "qirl":
        return QiRL(PaperSchedule(), dtype=torch.complex128)
    if name in ("paper", "matched+shrink"):
        return make_qirl(name)
    selection = name.split("_", 1)[1]
    return TDControl(mdp, selection) if name.startswith("td") else QLearning(mdp.action_mask, selection)


HP = dict(eta=0.3, gamma=0.9, k=0.05, phi1=2.0, phi2=1.2, epsilon=0.2, temperature=2.0, start_state=0, seed=7)


@pytest.mark.parametrize("name", ALGORITHMS)
@pytest.mark.parametrize("mdp_kind", ["chain", "stochastic"])
def test_batch_of_one_matches_loop_oracle(name, mdp_kind):
    mdp = small_chain() if mdp_kind == "chain" else random_mdp(seed=3)
    hp = dict(HP)
    if mdp_kind == "chain":
        hp.update(phi1=math.pi, phi2=math.pi, k=0.01)
    learner = TabularLearner(mdp, make_algorithm(name, mdp), Hyperparameters.create(1, **hp), num_episodes=25,
                             max_episode_steps=40, value_dtype=torch.float64)
    res = learner.run()
    steps, returns, amps, V, Q = loop_learner(mdp, name, hp, 25, 40, schedule=paper_schedule)
    assert res.steps[0].tolist() == steps
    np.testing.assert_allclose(res.returns[0].numpy(), returns, atol=1e-4)
    if name == "qirl":
        np.testing.assert_allclose(res.tables["amplitudes"][0].numpy(), amps, atol=1e-6)
    if name.startswith("q_"):
        np.testing.assert_allclose(res.tables["q"][0].numpy(), Q, atol=1e-6)
    else:
        np.testing.assert_allclose(res.tables["values"][0].numpy(), V, atol=1e-6)


BACKENDS = ("readable", "fused", "native")
#: (algorithm, backend) pairs: every backend, every algorithm it runs (native: complex64 tables)
#: (algorithm, backend) pairs: every backend, every algorithm it runs. Batch independence is exact
#: for complex128 tables on the batched backends and for the native kernel (learner-major); at
#: complex64 the batched backends' vectorised kernels round some rows differently at other batch
#: sizes, and the paper's rule can turn a last-bit difference into another action (measured here:
#: records of the paper and matched+shrink rules differ at B = 4 vs B = 1), so those pairs are
#: compared on the native backend only.
PAIRS = [(n, b) for n in ALGORITHMS + ["paper", "matched+shrink"] for b in BACKENDS
         if (n, b) != ("qirl", "native") and not (n in ("paper", "matched+shrink") and b != "native")]


def assert_same_records(a, b, exact_tables=True, atol=1e-6):
    """Records equal; tables equal (or within ``atol`` where kernels may round differently)."""
    for key in ("steps", "returns", "success", "episodes_done", "converged_episode"):
        assert torch.equal(getattr(a, key), getattr(b, key)), key
    for key in a.tables:
        if exact_tables:
            assert torch.equal(a.tables[key], b.tables[key]), key
        else:
            torch.testing.assert_close(a.tables[key], b.tables[key], atol=atol, rtol=0, msg=key)


@pytest.mark.parametrize("name,backend", PAIRS)
def test_batch_equals_separate_runs(name, backend):
    mdp = random_mdp(seed=5)
    hp = Hyperparameters.create(eta=[0.1, 0.3, 0.5, 0.2], seed=[1, 2, 3, 4], start_state=[0, 1, 2, 0],
                                phi1=[math.pi, 1.0, 2.0, 3.0], temperature=[1.0, 2.0, 0.5, 1.0])
    batched = TabularLearner(mdp, make_algorithm(name, mdp), hp, num_episodes=15, max_episode_steps=30,
                             backend=backend).run()
    assert int(batched.success.sum()) > 0  # the records compared below are not trivially empty
    for b in range(4):
        alone = TabularLearner(mdp, make_algorithm(name, mdp), hp.select(slice(b, b + 1)), num_episodes=15,
                               max_episode_steps=30, backend=backend).run()
        for key in ("steps", "returns", "success", "episodes_done", "converged_episode"):
            assert torch.equal(getattr(batched, key)[b], getattr(alone, key)[0]), key
        for key in batched.tables:  # vectorised kernels may round differently at other batch sizes
            torch.testing.assert_close(batched.tables[key][b], alone.tables[key][0], atol=1e-6, rtol=0, msg=key)


def test_same_seed_same_result_and_different_seed_differs():
    mdp = small_chain()
    run = lambda seed: TabularLearner(mdp, QiRL(), Hyperparameters.create(8, seed=seed + torch.arange(8)), 10, 20).run()
    a, b, c = run(0), run(0), run(100)
    assert torch.equal(a.steps, b.steps) and torch.equal(a.tables["amplitudes"], b.tables["amplitudes"])
    assert not torch.equal(a.steps, c.steps)


def test_records_truncation_and_success():
    mdp = small_chain()
    res = TabularLearner(mdp, TDControl(mdp), Hyperparameters.create(4, eta=0.5, seed=torch.arange(4)), 30, 3).run()
    # a 3-step limit can never reach the goal 5 steps away from state 0
    assert (res.steps == 3).all() and not res.success.any()
    assert (res.episodes_done == 30).all()
    res = TabularLearner(mdp, TDControl(mdp), Hyperparameters.create(4, eta=0.5, seed=torch.arange(4)), 200, 50).run()
    assert res.success[:, -10:].all() and (res.steps[:, -10:] >= 5).all()
    torch.testing.assert_close(res.returns[:, -1], 100.0 - (res.steps[:, -1] - 1).float())


def test_stopping_rule():
    mdp = small_chain()
    hp = Hyperparameters.create(4, eta=0.5, seed=torch.arange(4), epsilon=0.0)
    learner = TabularLearner(mdp, TDControl(mdp), hp, num_episodes=500, max_episode_steps=50, stop_tolerance=1e-3)
    res = learner.run()
    assert (res.converged_episode >= 0).all()
    assert (res.episodes_done == res.converged_episode + 1).all()
    assert (res.episodes_done < 500).all()


@pytest.mark.parametrize("name,backend", [(n, b) for n in ("qirl", "paper", "matched+shrink", "td_boltzmann", "q_epsilon_greedy")
                                         for b in BACKENDS if (n, b) != ("qirl", "native")])
def test_checkpoint_resume_equals_uninterrupted(tmp_path, name, backend):
    mdp = random_mdp(seed=1)
    hp = Hyperparameters.create(6, eta=0.2, seed=torch.arange(6), phi1=1.5)
    make = lambda: TabularLearner(mdp, make_algorithm(name, mdp), hp, 40, 25, backend=backend)  # noqa: E731
    full = make().run()
    path = str(tmp_path / "ckpt.pt")
    first = make()
    first.run(max_steps=61, checkpoint_path=path, checkpoint_every=25)
    sd = torch.load(path, weights_only=True)  # loadable with weights_only
    assert int(sd["state"]["counter"]) == 61
    resumed = make()
    resumed.load_checkpoint(path)
    res = resumed.run()
    assert_same_records(res, full)
    assert res.total_steps == full.total_steps  # the end check is aligned to the counter, not to the resume
    assert int(full.success.sum()) > 0 and full.total_steps > 61


def test_checkpoint_errors(tmp_path):
    mdp = small_chain()
    learner = TabularLearner(mdp, QiRL(), Hyperparameters.create(2), 5, 10)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        learner.load_checkpoint(str(tmp_path / "missing.pt"))
    path = tmp_path / "ckpt.pt"
    learner.save_checkpoint(str(path))
    other = TabularLearner(mdp, QiRL(), Hyperparameters.create(3), 5, 10)
    with pytest.raises(ValueError, match="expected"):
        other.load_checkpoint(str(path))
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="is truncated or not a qirl-torch checkpoint"):
        learner.load_checkpoint(str(path))


def test_bad_learner_arguments():
    mdp = small_chain()
    with pytest.raises(ValueError, match="start_state must lie in"):
        TabularLearner(mdp, QiRL(), Hyperparameters.create(1, start_state=17), 5)
    with pytest.raises(ValueError, match="terminal"):
        TabularLearner(mdp, QiRL(), Hyperparameters.create(1, start_state=5), 5)
    with pytest.raises(ValueError, match="num_episodes"):
        TabularLearner(mdp, QiRL(), Hyperparameters.create(1), 0)


def test_hyperparameter_validation_names_values():
    with pytest.raises(ValueError, match=r"eta must lie in \(0, 1\], got 0"):
        Hyperparameters.create(2, eta=0.0)
    with pytest.raises(ValueError, match=r"gamma must lie in \[0, 1\], got 1.5"):
        Hyperparameters.create(2, gamma=1.5)
    with pytest.raises(ValueError, match="phi1 must lie in"):
        Hyperparameters.create(2, phi1=4.0)
    with pytest.raises(ValueError, match="non-finite"):
        Hyperparameters.create(2, eta=float("nan"))
    with pytest.raises(ValueError, match="unknown hyperparameter"):
        Hyperparameters.create(2, learning_rate=0.1)
    with pytest.raises(ValueError, match="integer-valued"):
        Hyperparameters.create(2, seed=1.5)


def test_grid_is_the_cartesian_product():
    hp = Hyperparameters.grid(eta=[0.01, 0.02, 0.03], start_state=[0, 14], seed=range(5))
    assert hp.batch_size == 30
    assert hp.eta.reshape(3, 2, 5)[:, 0, 0].tolist() == pytest.approx([0.01, 0.02, 0.03])
    assert hp.seed.reshape(3, 2, 5)[1, 1].tolist() == [0, 1, 2, 3, 4]


def test_grid_takes_single_values_as_axes_of_length_one():
    hp = Hyperparameters.grid(eta=0.05, gamma=torch.tensor(0.9), seed=range(3))
    assert hp.batch_size == 3 and hp.eta.tolist() == pytest.approx([0.05] * 3) and hp.gamma.tolist() == pytest.approx([0.9] * 3)
    with pytest.raises(TypeError, match="'eta'"):
        Hyperparameters.grid(eta="0.05")
    with pytest.raises(ValueError, match="at least one value"):
        Hyperparameters.grid(eta=[])


def test_checkpoint_of_another_configuration_of_the_same_family_is_refused(tmp_path):
    """judged-action and judged-boltzmann share the family name "qirl_judged": the options tell them apart."""
    from qirl_envs import TabularEnv
    from qirl_torch.env_runner import EnvRunner

    mdp = small_chain()
    hp = Hyperparameters.create(2, seed=torch.arange(2), eta=0.2)
    path = str(tmp_path / "ckpt.pt")
    TabularLearner(mdp, make_qirl("judged-boltzmann"), hp, 5, 10).save_checkpoint(path)
    with pytest.raises(CheckpointError, match=r"is for JudgedQiRL\(.*target='boltzmann'.*runs JudgedQiRL\(.*target='action'"):
        TabularLearner(mdp, make_qirl("judged-action"), hp, 5, 10).load_checkpoint(path)
    TabularLearner(mdp, make_qirl("judged-boltzmann"), hp, 5, 10).load_checkpoint(path)  # the same one loads
    sd = torch.load(path, weights_only=True)
    del sd["algorithm_repr"]  # a file from before the entry: the family name is checked as before
    TabularLearner(mdp, make_qirl("judged-action"), hp, 5, 10).load_state_dict(sd)

    def runner(name):
        env = TabularEnv(mdp, 2, start_states=torch.zeros(2, dtype=torch.long), max_episode_steps=20, seed=0)
        return EnvRunner(env, make_qirl(name), hp, 5, state_key="observation", action_mask=mdp.action_mask)

    runner("judged-action-fast").save_checkpoint(path)
    with pytest.raises(CheckpointError, match=r"kappa=0.5.*this runner runs JudgedQiRL\(kappa=0.2"):
        runner("judged-action").load_checkpoint(path)
