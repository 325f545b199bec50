"""TorchRL and Gymnasium interfaces of the navigation envs: specs, side-by-side identity, resets."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

import qirl_envs  # noqa: F401  (registers the qirl/... ids)
from qirl_envs.discretize import DiscretizeObservation, RangeDiscretizer
from qirl_envs.gym_registration import GYM_IDS
from qirl_envs.maps import generate_map
from qirl_envs.nav_envs import CorridorEnv, CorridorGymEnv, GridNavEnv, GridNavGymEnv

SMALL = dict(maps=generate_map("sparse", 60, 80, seed=2, num_obstacles=6), max_range=20.0, robot_radius=2.0, step_size=3, min_goal_distance=20.0, goal_radius=4.0)


@pytest.mark.parametrize("make", [
    lambda: GridNavEnv(4, **SMALL),
    lambda: GridNavEnv(4, task="wander", **SMALL),
    lambda: CorridorEnv(4),
    lambda: CorridorEnv(3, raw_pairs=True, odometry_noise=0.02),
])
def test_torchrl_specs(make):
    env = make()
    check_env_specs(env)
    td = env.rollout(20, break_when_any_done=False)
    assert td.batch_size[0] == env.batch_size[0]
    spec = env.observation_spec["observation"]
    assert all(spec.is_in(td["next", "observation"][:, t]) for t in range(td.shape[1]))


@pytest.mark.parametrize("env_id", sorted(GYM_IDS))
def test_registered_gym_envs_pass_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.render().dtype == np.uint8


def side_by_side(tenv, genv, steps, seed):
    obs, _ = genv.reset(seed=seed)  # seeds np_random, which seeds the core's torch generator
    tenv.set_seed(genv.torch_seed)
    td = tenv.reset()
    assert np.array_equal(td["observation"][0].numpy(), obs)
    g = torch.Generator().manual_seed(seed)
    n_done = 0
    for _ in range(steps):
        a = int(torch.randint(0, genv.action_space.n, (1,), generator=g))
        td["action"] = torch.tensor([a])
        td = tenv.step(td)
        obs, r, term, trunc, _ = genv.step(a)
        nxt = td["next"]
        assert np.array_equal(nxt["observation"][0].numpy(), obs)
        assert (nxt["reward"].item(), nxt["terminated"].item(), nxt["truncated"].item()) == (r, term, trunc)
        if term or trunc:
            n_done += 1
            td = tenv.reset()
            obs, _ = genv.reset()
            assert np.array_equal(td["observation"][0].numpy(), obs)
        else:
            td = td["next"].exclude("reward", "done", "terminated", "truncated")
    return n_done


def test_grid_torchrl_and_gym_identical():
    kw = dict(SMALL, max_steps=15)
    n = side_by_side(GridNavEnv(1, **kw), GridNavGymEnv(**kw), 80, seed=3)
    assert n >= 2  # episodes ended and restarted on both sides


def test_corridor_torchrl_and_gym_identical():
    n = side_by_side(CorridorEnv(1, max_steps=20), CorridorGymEnv(max_steps=20), 70, seed=5)
    assert n >= 2


def test_seeded_rollouts_are_deterministic_and_seed_dependent():
    def roll(seed):
        env = CorridorEnv(3, max_steps=10)
        env.set_seed(seed)
        torch.manual_seed(0)  # the random policy
        return env.rollout(25, break_when_any_done=False)["next", "observation"]

    assert torch.equal(roll(1), roll(1))
    assert not torch.equal(roll(1), roll(2))


def test_partial_reset_and_terminated_vs_truncated():
    env = GridNavEnv(6, max_steps=4, task="wander", **{k: v for k, v in SMALL.items() if k not in ("min_goal_distance", "goal_radius")})
    td = env.rollout(12, break_when_any_done=False)
    term, trunc = td["next", "terminated"], td["next", "truncated"]
    assert not (term & trunc).any()
    assert torch.equal(td["next", "done"], term | trunc)
    assert trunc.any()  # the 4-step limit
    r = td["next", "reward"]
    assert torch.all(r[term] == -100.0) and torch.all(r[~term] == 1.0)
    # after a done step the env resets only that robot: its step counter restarts
    t = env.state.t
    assert (t <= 4).all()


def test_discretize_transform():
    base = GridNavEnv(3, **SMALL)
    d = RangeDiscretizer(16, sectors=8, edges=(5.0, 12.0), bearing_sectors=4)
    env = TransformedEnv(base, DiscretizeObservation(d))
    check_env_specs(env)
    td = env.rollout(10, break_when_any_done=False)
    assert td["state"].dtype == torch.int64 and td["state"].shape == (3, 10)
    assert torch.equal(td["next", "state"], d(td["next", "observation"]))
    assert env.observation_spec["state"].n == d.num_states == 3**8 * 4


def test_constructor_errors():
    with pytest.raises(ValueError, match="batch_size"):
        GridNavEnv(0, **SMALL)
    with pytest.raises(ValueError, match="render_mode"):
        GridNavGymEnv(render_mode="human", **SMALL)
    env = CorridorGymEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(7)
