"""NavRunner checkpoints: a resumed run goes on exactly as the uninterrupted one; bad files are
refused with the value named and nothing changed."""

import os

import pytest
import torch

from qirl_envs import CorridorEnv, GridNavEnv, RangeDiscretizer
from qirl_torch.checkpoint_io import CheckpointError
from qirl_torch.configs import make_qirl
from qirl_torch.baselines import QLearning
from qirl_torch.hyperparameters import Hyperparameters
from qirl_torch.nav_runner import NavRunner

pytestmark = pytest.mark.skipif(not __import__("qirl_torch.backends.native", fromlist=["available"]).available(),
                                reason="no C compiler for the native kernel")

NAV = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, distance_edges=(100.0, 200.0))
CORRIDOR = RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=8,
                            sensor_angles=[0.0, 0.785, 1.571, 3.142, -1.571, -0.785])

SETUPS = {  # name -> (env factory, discretiser, robots per learner)
    "grid": (lambda B: GridNavEnv(B, task="navigation", max_steps=30, min_goal_distance=0.0, goal_radius=60.0,
                                  seed=4), NAV, 1),
    "grid-robots": (lambda B: GridNavEnv(B, task="navigation", max_steps=30, min_goal_distance=0.0,
                                         goal_radius=60.0, seed=4), NAV, 2),
    "corridor": (lambda B: CorridorEnv(B, max_steps=40, odometry_noise=0.05, seed=4), CORRIDOR, 2),
    # the nearest flag: the env's best distance and flag are robot state a resume needs
    "grid-nearest": (lambda B: GridNavEnv(B, task="navigation", max_steps=30, min_goal_distance=0.0, goal_radius=60.0,
                                          last_move=True, nearest_flag=True, seed=4),
                     RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, move_column=19, nearest_column=20), 1),
}


def make(name, alg="judged-boltzmann", B=4, n_step=1):
    make_env, disc, R = SETUPS[name]
    L = B // R
    hp = Hyperparameters.create(L, eta=0.2, gamma=0.99, epsilon=0.2, seed=[3 * i + 2 for i in range(L)])
    env = make_env(B)
    algorithm = QLearning(torch.ones(disc.num_states, env.core.num_actions, dtype=torch.bool)) if alg == "q" \
        else make_qirl(alg)
    return NavRunner(env, algorithm, hp, 30, disc, robots_per_learner=R, n_step=n_step)


def assert_same_runner(a, b):
    assert a.counter == b.counter
    for group in ("tables", "state", "env_state"):
        for key, t in getattr(a, group).items():
            assert torch.equal(t, getattr(b, group)[key]), f"{group}[{key!r}] differs"
    assert torch.equal(a.env.generator.get_state(), b.env.generator.get_state())


@pytest.mark.parametrize("name,alg,n", [("grid", "judged-boltzmann", 1), ("grid-robots", "q", 1),
                                        ("corridor", "judged-action", 1), ("grid-nearest", "judged-action", 1),
                                        ("grid", "judged-action", 8), ("corridor", "q", 5)])
def test_resume_goes_on_exactly(tmp_path, name, alg, n):
    """n > 1: the pending n-step transitions are saved and restored with the rest."""
    path = os.path.join(tmp_path, "nav.pt")
    whole = make(name, alg, n_step=n)
    whole.run(max_steps=120)
    first = make(name, alg, n_step=n)
    first.run(max_steps=50, checkpoint_path=path, checkpoint_every=20)
    if n > 1:  # transitions were pending at the checkpoint
        assert int(first.state["pending_count"].sum()) > 0
    resumed = make(name, alg, n_step=n)
    resumed.load_checkpoint(path)  # the fresh runner's env has its own generator: set from the file
    assert_same_runner(first, resumed)
    resumed.run(max_steps=70)
    assert int(whole.state["episode"].sum()) > 4  # episodes ended and robots were reset in between
    assert_same_runner(whole, resumed)
    loaded = torch.load(path, weights_only=True)
    assert loaded["counter"] == 50 and loaded["kind"] == "NavRunner"


def test_checkpoint_before_the_first_step(tmp_path):
    path = os.path.join(tmp_path, "nav.pt")
    a = make("grid")
    a.save_checkpoint(path)
    b = make("grid")
    b.load_checkpoint(path)
    a.run(max_steps=40)
    b.run(max_steps=40)
    assert_same_runner(a, b)


def corrupted(sd, group, key, index, value):
    sd = {**sd, group: {k: v.clone() for k, v in sd[group].items()}}
    sd[group][key].view(-1)[index] = value
    return sd


@pytest.mark.parametrize("group,key,index,value,match", [
    ("state", "state", 1, 10**6, r"state\['state'\] must lie in \[0, 6143\], got 1000000"),
    ("state", "action", 0, 8, r"\['action'\] must lie in \[0, 7\], got 8"),
    ("state", "finished", 0, 1, r"\['finished'\] of learner 0 is 1 with"),
    ("state", "status", 2, 3, r"\['status'\] \(a runner that stopped on an error\) must lie in \[0, 0\], got 3"),
    ("state", "returns", 5, float("nan"), r"\['returns'\] contains a non-finite value nan"),
    ("env_state", "map_id", 0, 1, r"\['map_id'\] must lie in \[0, 0\], got 1"),
    ("env_state", "xy", 0, -5, r"\['xy'\] \[-5, .*\] is outside the 600 x 400 map"),
    ("env_state", "xy", 0, 0, r"\['xy'\] \[0, .*\] is in collision"),
    ("env_state", "t", 3, 31, r"\['t'\] must lie in \[0, 30\], got 31"),
    ("tables", "amplitudes", 0, float("nan"), r"non-finite|normalised"),
    ("tables", "q", 9, float("inf"), r"non-finite value inf"),
])
def test_bad_checkpoint_is_refused_and_nothing_changes(group, key, index, value, match):
    src = make("grid")
    src.run(max_steps=25)
    sd = src.state_dict()
    target = make("grid")
    target.run(max_steps=5)
    before = {g: {k: t.clone() for k, t in getattr(target, g).items()} for g in ("tables", "state", "env_state")}
    gen = target.env.generator.get_state()
    with pytest.raises(ValueError, match=match):
        target.load_state_dict(corrupted(sd, group, key, index, value))
    for g, group_before in before.items():
        for k, t in group_before.items():
            assert torch.equal(getattr(target, g)[k], t), f"{g}[{k!r}] was changed by a refused load"
    assert torch.equal(target.env.generator.get_state(), gen) and target.counter == 5
    target.run(max_steps=5)  # still runs


def test_other_setups_and_files_are_refused(tmp_path):
    sd = make("grid").state_dict()
    with pytest.raises(CheckpointError, match="setup 'algorithm' is .*target='boltzmann'.*target='action'"):
        make("grid", "judged-action").load_state_dict(sd)
    with pytest.raises(CheckpointError, match="setup 'robots_per_learner' is 1, this runner's is 2"):
        make("grid-robots", "judged-boltzmann").load_state_dict(sd)
    other_map = make("grid")
    other_map.env.core.grids = other_map.env.core.grids.flip(-1)
    with pytest.raises(CheckpointError, match="setup 'world'"):
        other_map.load_state_dict(sd)
    with pytest.raises(CheckpointError, match="hyperparameter 'eta' differs"):
        r = make("grid")
        r.hp.eta.fill_(0.3)
        r.load_state_dict(sd)
    with pytest.raises(ValueError, match=r"\['generator'\] is not a torch.Generator state"):
        make("grid").load_state_dict({**sd, "generator": torch.zeros(3, dtype=torch.uint8)})
    with pytest.raises(ValueError, match=r"\['counter'\] must lie in \[0, 2\^32\), got -1"):
        make("grid").load_state_dict({**sd, "counter": -1})
    with pytest.raises(CheckpointError, match="not a NavRunner checkpoint"):
        make("grid").load_state_dict({**sd, "kind": "EnvRunner"})
    with pytest.raises(FileNotFoundError):
        make("grid").load_checkpoint(os.path.join(tmp_path, "missing.pt"))
    bad = os.path.join(tmp_path, "bad.pt")
    with open(bad, "wb") as fh:
        fh.write(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="truncated or not a qirl-torch checkpoint"):
        make("grid").load_checkpoint(bad)


@pytest.mark.parametrize("key,value,match", [
    ("best_d2", -1, r"\['best_d2'\] must lie in \[0, 520000\], got -1"),
    ("nearest", 2, r"\['nearest'\] must lie in \[0, 1\], got 2"),
])
def test_bad_nearest_state_is_refused(key, value, match):
    src = make("grid-nearest")
    src.run(max_steps=25)
    target = make("grid-nearest")
    target.run(max_steps=5)
    before = {k: t.clone() for k, t in target.env_state.items()}
    with pytest.raises(ValueError, match=match):
        target.load_state_dict(corrupted(src.state_dict(), "env_state", key, 0, value))
    assert all(torch.equal(target.env_state[k], t) for k, t in before.items())


@pytest.mark.parametrize("key,index,value,match", [
    ("pending_state", 3, 6144, r"\['pending_state'\] must lie in \[0, 6143\], got 6144"),
    ("pending_action", 0, -1, r"\['pending_action'\] must lie in \[0, 7\], got -1"),
    ("pending_count", 1, 4, r"\['pending_count'\] must lie in \[0, 3\], got 4"),
    ("pending_reward", 2, float("nan"), r"\['pending_reward'\] contains a non-finite value nan"),
])
def test_bad_pending_transitions_are_refused(key, index, value, match):
    src = make("grid", n_step=4)
    src.run(max_steps=25)
    target = make("grid", n_step=4)
    target.run(max_steps=5)
    before = {k: t.clone() for k, t in target.state.items()}
    with pytest.raises(ValueError, match=match):
        target.load_state_dict(corrupted(src.state_dict(), "state", key, index, value))
    assert all(torch.equal(target.state[k], t) for k, t in before.items())


def test_n_step_setups_are_not_mixed():
    one, four = make("grid", n_step=1).state_dict(), make("grid", n_step=4).state_dict()
    with pytest.raises(CheckpointError, match="setup 'n_step' is None, this runner's is 4"):
        make("grid", n_step=4).load_state_dict(one)
    with pytest.raises(CheckpointError, match="setup 'n_step' is 4, this runner has none"):
        make("grid", n_step=1).load_state_dict(four)
    with pytest.raises(CheckpointError, match="setup 'n_step' is 4, this runner's is 2"):
        make("grid", n_step=2).load_state_dict(four)


def test_kernel_refuses_bad_pending_transitions():
    """What the kernel would index with, corrupted between steps (past the Python checks): refused
    with the value; the process lives on."""
    for key, value, shown in (("pending_state", 10**6, 10**6), ("pending_count", 9, 9), ("pending_action", 8, 8)):
        r = make("grid", alg="q", n_step=4)
        r.run(max_steps=3)  # three transitions pending per robot, none updated yet
        r.state[key][0] = value  # robot 0's (every pending entry of it, or its count)
        with pytest.raises(ValueError, match=rf"ERR_PENDING: value {shown}"):
            r.run(max_steps=1)
