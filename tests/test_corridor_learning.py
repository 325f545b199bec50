"""Short learning tests on the office corridor (Sec. V-B): the default QiRL ("judged-action") on
the fast path (NavRunner) must learn to enter the room next to the start (north 0, its door 1 m
east of the start) within a small budget, and, with shaping on the room distance, room north 1
(door 5 m away) from the paper's start, which it does not learn without. Seconds, no timing; the
full study is examples/corridor.py (docs/results-navigation-corridor.md)."""

import math

import pytest
import torch

from qirl_envs import CorridorEnv, RangeDiscretizer, office_floor_plan
from qirl_torch import Hyperparameters, QLearning
from qirl_torch.configs import config_hyperparameters, make_qirl
from qirl_torch.nav_runner import NavRunner

pytestmark = pytest.mark.skipif(not __import__("qirl_torch.backends.native", fromlist=["available"]).available(),
                                reason="no C compiler for the native kernel")

ANGLES = [math.radians(a) for a in (0.0, 45.0, 90.0, 180.0, -90.0, -45.0)]
DISC = RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=8, sensor_angles=ANGLES)
PLAN = office_floor_plan(target_room=("north", 0))


def greedy_success(greedy: torch.Tensor, episodes: int, seed: int, plan=PLAN, disc=DISC) -> torch.Tensor:
    """Greedy policies int64 ``[L, S]`` -> success fraction per learner ``[L]`` over ``episodes``
    first episodes (a frozen Q-learner: Q one-hot on the greedy action, epsilon 0)."""
    L, S = greedy.shape
    n = L * episodes
    runner = NavRunner(CorridorEnv(n, plan=plan, seed=seed), QLearning(torch.ones(S, 5, dtype=torch.bool)),
                       Hyperparameters.create(n, eta=1e-30, epsilon=0.0, seed=list(range(n))), 1, disc)
    runner.tables["q"].copy_(torch.nn.functional.one_hot(greedy, 5).float().repeat_interleave(episodes, 0))
    return runner.run().success[:, 0].view(L, episodes).float().mean(1)


def test_default_qirl_learns_the_near_room():
    L, R, steps = 4, 32, 900  # 4 learners, 32 robots each, 900 lockstep steps: 28 800 robot-steps per learner
    hp = Hyperparameters.create(L, **{**config_hyperparameters("judged-action"),
                                      **dict(eta=0.1, gamma=0.99, epsilon=0.1, seed=list(range(L)))})
    runner = NavRunner(CorridorEnv(L * R, plan=PLAN, seed=0), make_qirl("judged-action"), hp, 4000, DISC,
                       robots_per_learner=R)
    before = greedy_success(runner.greedy_actions(), 20, 1)
    first = runner.run(max_steps=steps // 3)
    e1, s1 = first.episodes_done.clone(), first.success.sum(1).clone()
    res = runner.run(max_steps=steps - steps // 3)
    e2, s2 = res.episodes_done, res.success.sum(1)
    early = float(s1.sum() / e1.sum())
    late = float((s2 - s1).sum() / (e2 - e1).sum())
    after = greedy_success(runner.greedy_actions(), 20, 2)
    assert late > early + 0.2, (early, late)  # training episodes succeed more often
    assert float(after.mean()) >= 0.6 > float(before.mean()) + 0.3, (before.tolist(), after.tolist())


def test_shaping_lets_the_default_qirl_learn_a_farther_room_from_the_start():
    """Fig. 9's protocol in small (CorridorParams.shaping, docs/results-navigation-corridor.md):
    every training episode from the paper's start, room north 1 (door 5 m east), goal-distance bins.
    Measured when written: with shaping c = 4 per metre the greedy policy enters the room in 0.81,
    0.99 and 1.00 of the episodes (mean of 4 learners; learner and env seeds 0, 100, 200), without
    shaping in 0.00 (all three)."""
    plan = office_floor_plan(target_room=("north", 1))
    disc = RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=8, sensor_angles=ANGLES,
                            distance_edges=(2.0, 4.0, 6.0, 8.0))
    L, R, steps = 4, 32, 10_000  # 3.2e5 robot-steps per learner
    success = {}
    for shaping in (0.0, 4.0):
        hp = Hyperparameters.create(L, **{**config_hyperparameters("judged-action"),
                                          **dict(eta=0.1, gamma=0.99, epsilon=0.1, seed=list(range(L)))})
        runner = NavRunner(CorridorEnv(L * R, plan=plan, shaping=shaping, seed=0), make_qirl("judged-action"), hp,
                           steps * R // 4 + R, disc, robots_per_learner=R)
        runner.run(max_steps=steps)
        success[shaping] = greedy_success(runner.greedy_actions(), 20, 2, plan, disc)
    assert float(success[4.0].mean()) >= 0.6 and float(success[0.0].max()) <= 0.1, success
