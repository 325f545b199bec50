"""The validation boundary of TabularLearner: each case was a crash, a silent wrap or a silent NaN
on some backend (issue 11), and is now the same clear error on every backend, before anything runs
or changes. The randomised version of these cases, in subprocesses, is tests/test_fuzz_boundary.py."""

import dataclasses
import os

import pytest
import torch

from conftest import random_mdp, small_chain
from qirl_torch import CheckpointError, Hyperparameters, QiRL, QLearning, TabularLearner, TDControl
from qirl_torch.configs import make_qirl

BACKENDS = ("readable", "fused", "native")


def with_entry(mdp, field, index, value):
    t = getattr(mdp, field).clone()
    t[index] = value
    return dataclasses.replace(mdp, **{field: t})


def learner(mdp=None, algorithm=None, backend="readable", B=4, E=3, **kw):
    mdp = small_chain() if mdp is None else mdp
    return TabularLearner(mdp, QiRL() if algorithm is None else algorithm,
                          Hyperparameters.create(B, seed=torch.arange(B)), E, 20, backend=backend, **kw)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("bad", [10**7, -3, 6])
def test_successor_out_of_range_is_refused_by_name(backend, bad):
    mdp = with_entry(small_chain(), "next_state", (1, 0, 0), bad)
    with pytest.raises(ValueError, match=rf"mdp.next_state must lie in \[0, 6\), got {bad} at .* \(1, 0, 0\)"):
        learner(mdp, backend=backend)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("field,value", [("reward", float("nan")), ("reward", float("inf")), ("probs", float("nan"))])
def test_non_finite_rewards_and_probabilities_are_refused(backend, field, value):
    mdp = with_entry(random_mdp(seed=1), field, (2, 0, 1), value)
    with pytest.raises(ValueError, match=rf"mdp.{field} contains a non-finite value {value}"):
        learner(mdp, backend=backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_outcomes_of_zero_probability_are_refused(backend):
    """K = 2 with no probability on a valid action's outcomes: the kernel read outcome -1."""
    mdp = random_mdp(seed=1)
    mdp = with_entry(mdp, "probs", (2, 0), torch.zeros(2))
    with pytest.raises(ValueError, match=r"mdp.probs of a valid action must sum to 1.*\(2, 0\) sums to 0"):
        learner(mdp, backend=backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_states_without_an_action_are_refused_for_every_algorithm(backend):
    mdp = small_chain()
    stuck = with_entry(mdp, "action_mask", 2, torch.zeros(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="state 2 is not terminal but has no valid action"):
        learner(stuck, backend=backend)
    mask = mdp.action_mask.clone()
    mask[0] = False  # QLearning's own action set is empty at the start state: it read Q[-1]
    with pytest.raises(ValueError, match=r"state 0 is reachable .* has no action there"):
        learner(mdp, QLearning(mask), backend=backend)
    mask = mdp.action_mask.clone()
    mask[3] = False  # reachable from 0 through 1, 2
    with pytest.raises(ValueError, match=r"state 3 is reachable"):
        learner(mdp, QLearning(mask), backend=backend)
    wider = torch.ones_like(mdp.action_mask)  # an action the MDP does not have
    with pytest.raises(ValueError, match=r"QLearning.action_mask\[0, 2\] is True but the MDP has no action 2"):
        learner(mdp, QLearning(wider), backend=backend)
    model = with_entry(mdp, "next_state", (0, 0, 0), -1)
    with pytest.raises(ValueError, match="mdp.next_state must lie in"):
        learner(mdp, TDControl(model), backend=backend)


def test_an_unreachable_state_without_actions_is_allowed():
    """Only reachable states need an action: QLearning here never leaves 0 -> 1 (terminal)."""
    from qirl_envs import TabularMDP

    nxt = torch.tensor([[1, 2], [1, 1], [1, 3], [1, 1]]).unsqueeze(-1)
    mdp = TabularMDP(nxt, torch.ones(4, 2, 1), torch.ones(4, 2, 1), torch.ones(4, 2, dtype=torch.bool),
                     torch.tensor([False, True, False, False]))
    mask = torch.tensor([[True, False], [False, False], [False, False], [True, True]])
    for backend in BACKENDS:
        res = learner(mdp, QLearning(mask), backend=backend).run()
        assert bool(res.success.all()) and bool((res.steps == 1).all())


@pytest.mark.parametrize("value", [2**63, 2**64 + 1, 0, -1])
def test_sizes_outside_the_int64_range_are_refused(value):
    with pytest.raises(ValueError, match=rf"max_episode_steps must lie in \[1, 2\*\*62\], got {value}"):
        TabularLearner(small_chain(), QiRL(), Hyperparameters.create(2), 3, value)
    with pytest.raises(ValueError, match=rf"num_episodes must lie in \[1, 2\*\*62\], got {value}"):
        TabularLearner(small_chain(), QiRL(), Hyperparameters.create(2), value)
    with pytest.raises(TypeError, match="max_episode_steps must be an int"):
        TabularLearner(small_chain(), QiRL(), Hyperparameters.create(2), 3, 10.0)
    lr = learner()
    with pytest.raises((ValueError, TypeError), match="max_steps"):
        lr.run(max_steps=-5 if value <= 0 else value)


@pytest.mark.parametrize("backend", BACKENDS)
def test_replaced_tables_are_checked_at_every_run(backend):
    """A table of the wrong shape corrupted the heap (native) or was broadcast to every learner
    (readable); NaN, unnormalised rows and weight on masked actions ran silently."""
    lr = learner(backend=backend, B=64)
    lr.run(max_steps=3)
    good = {k: v.clone() for k, v in lr.tables.items()}
    cases = [
        ("values", torch.zeros(1, 6), ValueError, r"learner.tables\['values'\] has shape \(1, 6\), expected \(64, 6\)"),
        ("values", torch.zeros(64, 6, dtype=torch.float64), TypeError, "has dtype torch.float64, expected torch.float32"),
        ("values", torch.zeros(6, 64).t(), ValueError, "must be contiguous"),
        ("values", torch.full((64, 6), float("nan")), ValueError, r"values'\] contains a non-finite value nan"),
        ("amplitudes", good["amplitudes"] * 2, ValueError, r"rows must be normalised.*has sum \|alpha\|\^2 = (4|3\.9999\d*)\b"),
        ("amplitudes", torch.full_like(good["amplitudes"], 0.5), ValueError, r"must be 0 on actions outside A\(s\)"),
    ]
    for key, bad, exc, message in cases:
        lr.tables[key] = bad
        with pytest.raises(exc, match=message):
            lr.run(max_steps=3)
        lr.tables[key] = good[key].clone()
    lr.run(max_steps=2)  # in-place edits of a table that passed are seen (its version counter moved)
    lr.tables["values"][7, 2] = float("inf")
    with pytest.raises(ValueError, match=r"values'\] contains a non-finite value inf at index \(7, 2\)"):
        lr.run(max_steps=3)
    lr.tables["values"][7, 2] = 0.0
    torch.view_as_real(lr.tables["amplitudes"])[1, 0, 0, 0] = 3.0  # through a view
    with pytest.raises(ValueError, match="rows must be normalised"):
        lr.run(max_steps=3)
    lr.tables["amplitudes"] = good["amplitudes"].clone()
    del lr.tables["values"]
    with pytest.raises(ValueError, match=r"has entries \['amplitudes'\], expected \['amplitudes', 'values'\]"):
        lr.run()
    lr.tables["values"] = good["values"].clone()
    lr.state["obs"][5] = -3  # the readable path wrapped it to state 3
    with pytest.raises(ValueError, match=r"state\['obs'\] must lie in \[0, 5\], got -3 at index \(5,\)"):
        lr.run()
    with pytest.raises(ValueError, match=r"state\['obs'\] must lie"):
        lr.step()
    lr.state["obs"][5] = 0
    lr.hp.eta[3] = float("nan")  # hyperparameters are mutable tensors too
    with pytest.raises(ValueError, match="eta"):
        lr.run()


def _checkpoint(tmp_path, backend="readable"):
    lr = learner(random_mdp(seed=2), make_qirl("matched+shrink"), backend=backend, B=8, E=4)
    lr.run(max_steps=7)
    path = str(tmp_path / "ckpt.pt")
    lr.save_checkpoint(path)
    return lr, path


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("group,key,value,message", [
    ("state", "obs", 10**8, r"checkpoint.state\['obs'\] must lie in \[0, 7\], got 100000000"),
    ("state", "obs", 7, "is the terminal state 7"),
    ("state", "episode", -10**8, r"checkpoint.state\['episode'\] must lie in \[0, 4\], got -100000000"),
    ("state", "episode_steps", -1, r"state\['episode_steps'\] must lie in \[0, 19\], got -1"),
    ("state", "converged_episode", 9, r"converged_episode'\] must lie in \[-1, 3\], got 9"),
    ("state", "counter", -5, r"counter'\] must lie in \[0, 4611686018427387904\], got -5"),
    ("tables", "amplitudes", float("nan"), r"checkpoint.tables\['amplitudes'\] contains a non-finite value"),
    ("tables", "values", float("inf"), r"checkpoint.tables\['values'\] contains a non-finite value inf"),
])
def test_crafted_checkpoint_values_are_refused_before_anything_changes(tmp_path, backend, group, key, value, message):
    lr, path = _checkpoint(tmp_path, backend)
    sd = torch.load(path, weights_only=True)
    t = sd[group][key]
    if t.ndim == 0:
        t.fill_(value)
    else:
        t.view(-1)[0] = value
    torch.save(sd, path)
    other = learner(random_mdp(seed=2), make_qirl("matched+shrink"), backend=backend, B=8, E=4)
    before = {g: {k: v.clone() for k, v in getattr(other, g).items()} for g in ("tables", "state")}
    with pytest.raises(ValueError, match=message):
        other.load_checkpoint(path)
    for g in ("tables", "state"):
        for k, v in getattr(other, g).items():
            assert torch.equal(v, before[g][k]), (g, k)
    res = other.run()  # still runs from the untouched state
    assert int(res.episodes_done.min()) == 4


def test_checkpoint_files_that_are_not_checkpoints(tmp_path):
    lr, path = _checkpoint(tmp_path)
    torch.save([1, 2], path)
    with pytest.raises(CheckpointError, match=r"is not a TabularLearner checkpoint \(it holds a list, not a dict\)"):
        lr.load_checkpoint(path)
    torch.save({"version": 1}, path)
    with pytest.raises(CheckpointError, match="no 'algorithm' entry"):
        lr.load_checkpoint(path)
    with open(path, "wb") as fh:
        fh.write(b"garbage")
    with pytest.raises(CheckpointError, match=rf"{path}.* is truncated or not a qirl-torch checkpoint"):
        lr.load_checkpoint(path)
    with pytest.raises(FileNotFoundError, match="folder .* does not exist"):
        lr.save_checkpoint(str(tmp_path / "missing" / "ckpt.pt"))


def test_learner_checkpoint_write_is_durable_and_leaves_no_temporary(tmp_path, monkeypatch):
    import qirl_torch.checkpoint_io as io
    lr, path = _checkpoint(tmp_path)
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(io.os, "fsync", lambda fd: synced.append(fd) or real_fsync(fd))
    lr.save_checkpoint(path)
    assert len(synced) >= 2  # the file and its folder
    assert os.listdir(tmp_path) == ["ckpt.pt"]


def test_a_run_that_overflows_raises_instead_of_returning_inf():
    mdp = dataclasses.replace(small_chain(), reward=torch.full((6, 3, 1), 3e38))
    lr = TabularLearner(mdp, QLearning(mdp.action_mask), Hyperparameters.create(2, gamma=1.0, eta=1.0), 5, 20)
    with pytest.raises(FloatingPointError, match=r"non-finite .* rescale the rewards"):
        lr.run()


def test_env_runner_checkpoint_round_trip_and_refusals(tmp_path):
    from qirl_envs import TabularEnv
    from qirl_torch.env_runner import EnvRunner

    mdp = small_chain()
    B = 4
    hp = Hyperparameters.create(B, seed=torch.arange(B), eta=0.2)

    def make():
        env = TabularEnv(mdp, B, start_states=torch.zeros(B, dtype=torch.long), max_episode_steps=20, seed=0)
        return EnvRunner(env, QiRL(), hp, 5, state_key="observation", action_mask=mdp.action_mask)

    runner = make()
    runner.run(max_steps=30)
    path = str(tmp_path / "runner.pt")
    runner.save_checkpoint(path)
    other = make()
    other.load_checkpoint(path)
    assert torch.equal(other.tables["amplitudes"], runner.tables["amplitudes"])
    assert other.counter == runner.counter
    sd = torch.load(path, weights_only=True)
    sd["state"]["episode"][0] = -2
    torch.save(sd, path)
    fresh = make()
    with pytest.raises(ValueError, match=r"checkpoint.state\['episode'\] must lie in \[0, 5\], got -2"):
        fresh.load_checkpoint(path)
    assert int(fresh.state["counter"]) == 0
