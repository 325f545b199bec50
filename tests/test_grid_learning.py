"""Short learning tests: the default QiRL ("judged-action") learns obstacle avoidance on a small grid,
and, with shaping, a fixed-goal navigation task.

8 learners x 20 000 frames on a 160 x 120 generated map (NavRunner, wander task: +1 per step
survived, -100 on a collision), 256 range states. Measured when written: the greedy policy survives
500 steps from 99 % of 160 random starts (the untrained table's greedy action, always "east",
survives from none), and the mean episode length rises from 68 (first 10 episodes) to 110 (last 10).
The thresholds below leave room for other seeds' luck, not for a learner that stopped learning.
"""

import torch

from qirl_envs import GridNavEnv, GridParams, GridWorld, RangeDiscretizer
from qirl_envs.maps import generate_map
from qirl_torch import Hyperparameters
from qirl_torch.configs import make_qirl
from qirl_torch.nav_runner import NavRunner


def follow_greedy(world: GridWorld, greedy: torch.Tensor, disc: RangeDiscretizer, learner: torch.Tensor,
                  state, obs: torch.Tensor, max_steps: int):
    """Robots ``n`` follow their learner's greedy table ``greedy[learner[n]]`` (int64 ``[L, S]``) from
    ``state``/``obs`` for ``max_steps`` steps; a robot stops when its episode terminates. Returns
    ``(alive, reached)``, bool ``[N]``: never terminated, and terminated with a positive reward (the goal)."""
    alive, reached = torch.ones(learner.shape[0], dtype=torch.bool), torch.zeros(learner.shape[0], dtype=torch.bool)
    for _ in range(max_steps):
        state2, obs2, reward, term, _ = world.step(state, greedy[learner, disc(obs)])
        reached |= alive & term & (reward > 0)
        alive &= ~term
        state.xy = torch.where(alive[:, None], state2.xy, state.xy)
        obs = torch.where(alive[:, None], obs2, obs)
    return alive, reached


def greedy_survival(world: GridWorld, greedy: torch.Tensor, disc: RangeDiscretizer, starts_per_learner: int,
                    max_steps: int, seed: int) -> float:
    """Share of robots (``starts_per_learner`` random starts per learner of ``greedy`` int64
    ``[L, S]``) that follow their learner's greedy action for ``max_steps`` steps without colliding."""
    learner = torch.arange(greedy.shape[0]).repeat_interleave(starts_per_learner)
    state, obs = world.reset(learner.shape[0], torch.Generator().manual_seed(seed))
    alive, _ = follow_greedy(world, greedy, disc, learner, state, obs, max_steps)
    return float(alive.double().mean())


def test_default_qirl_learns_obstacle_avoidance_on_a_small_grid():
    torch.set_num_threads(1)
    grid = generate_map("sparse", height=120, width=160, seed=0, num_obstacles=8)
    disc = RangeDiscretizer(16, edges=(10.0,))
    L, frames, limit = 8, 20_000, 500
    hp = Hyperparameters.create(L, eta=0.1, gamma=0.99, epsilon=0.1, seed=list(range(L)))
    runner = NavRunner(GridNavEnv(L, grid, task="wander", max_steps=limit, seed=0), make_qirl(), hp, 20_000, disc)
    res = runner.run(max_steps=frames)
    done = res.episodes_done
    assert bool((done >= 20).all()), done
    steps = res.steps.to(torch.float64)
    first = float(steps[:, :10].mean())
    last = float(torch.stack([steps[l, int(done[l]) - 10:int(done[l])].mean() for l in range(L)]).mean())
    assert last > 1.2 * first, (first, last)
    world = GridWorld(grid, GridParams(task="wander", max_steps=limit))
    trained = greedy_survival(world, runner.greedy_actions(), disc, 20, limit, seed=1)
    untrained = greedy_survival(world, torch.zeros(L, disc.num_states, dtype=torch.int64), disc, 20, limit, seed=1)
    assert untrained < 0.2, untrained
    assert trained >= 0.8, trained


def greedy_reaches_goal(world: GridWorld, greedy: torch.Tensor, disc: RangeDiscretizer, start, goal,
                        max_steps: int) -> float:
    """Share of learners (``greedy`` int64 ``[L, S]``) whose greedy policy reaches ``goal`` from ``start``."""
    L = greedy.shape[0]
    state, obs = world.reset(L, None, start=torch.tensor([start] * L), goal=torch.tensor([goal] * L))
    _, reached = follow_greedy(world, greedy, disc, torch.arange(L), state, obs, max_steps)
    return float(reached.double().mean())


def test_shaping_lets_the_default_qirl_reach_a_fixed_goal_greedily():
    """Fig. 7's setting in small (GridParams.shaping, docs/results-navigation.md): a fixed start and
    goal 136 cells apart on the 160 x 120 map, 8 judged-action learners x 20 000 frames, eta 0.03,
    goal-bearing and distance bins. Measured when written: with shaping 0.25 the greedy policy
    reaches the goal for 8/8 learners (seeds 0-7, env seed 0; 7/8, 7/8, 8/8 for seeds 100-107,
    200-207, 300-307 with env seed 1), without shaping for 0/8 (1/8, 0/8, 0/8)."""
    torch.set_num_threads(1)
    grid = generate_map("sparse", height=120, width=160, seed=0, num_obstacles=8)
    disc = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, distance_edges=(25.0, 50.0, 100.0))
    start, goal, L, frames = (12, 60), (148, 60), 8, 20_000
    reached = {}
    for shaping in (0.0, 0.25):
        params = dict(task="navigation", max_steps=300, start=start, goal=goal, shaping=shaping)
        hp = Hyperparameters.create(L, eta=0.03, gamma=0.99, epsilon=0.1, seed=list(range(L)))
        runner = NavRunner(GridNavEnv(L, grid, seed=0, **params), make_qirl(), hp, frames // 4 + 100, disc)
        runner.run(max_steps=frames)
        reached[shaping] = greedy_reaches_goal(GridWorld(grid, GridParams(**params)), runner.greedy_actions(), disc,
                                               start, goal, 300)
    assert reached[0.25] >= 0.75 and reached[0.0] <= 0.25, reached
