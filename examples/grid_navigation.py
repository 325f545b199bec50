"""Tabular QiRL on the 600 x 400 range-sensor grid world (Dong et al. 2012, Sec. V-A, Figs. 6 and 7).

1. Obstacle avoidance (Fig. 6): B learners per algorithm wander on the sparse map (reward +1 per
   step survived, -100 on collision); the 16 ranges become one of 2^8 = 256 states (8 sectors,
   "blocked" below 10 cells). Algorithms: QiRL "paper", "matched", "matched+shrink"
   (qirl_torch.configs) and the TD baseline, Q-learning with epsilon-greedy selection (TDControl
   needs an MDP model, which a robot in an unknown map has not). Saves docs/img/nav_fig6_*.png:
   10000/steps and steps per episode, mean over learners.
2. Navigation (Fig. 7): QiRL "matched" and Q-learning learn start -> goal on the sparse and the
   clustered map (random starts and goals, time limit 300, reward -1 per step, +100 at the goal, -100 on
   collision; state = 256 range states x 8 goal-bearing sectors = 2048). The most probable action of
   the trained QiRL table then drives robots from new starts to new goals: docs/img/nav_fig7_*.png.

Run from the repository root: ``python examples/grid_navigation.py [--quick] [--out docs/img]``.
"""

import argparse
import math
import os
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from qirl_envs import GridNavEnv, GridParams, GridWorld, RangeDiscretizer, save_trajectories_png  # noqa: E402
from qirl_torch import Hyperparameters, QLearning  # noqa: E402
from qirl_torch.configs import make_qirl  # noqa: E402
from qirl_torch.env_runner import EnvRunner  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="small run (about a minute)")
parser.add_argument("--out", default="docs/img", help="folder for the PNGs")
parser.add_argument("--learners", type=int, default=None, help="learners per algorithm (default 32, quick 16)")
parser.add_argument("--steps", type=int, default=None, help="lockstep env steps per run (default 3000, quick 800)")
args = parser.parse_args()
torch.set_num_threads(1)
os.makedirs(args.out, exist_ok=True)
B = args.learners or (16 if args.quick else 32)
T = args.steps or (800 if args.quick else 3000)
ETA, GAMMA, EPSILON = 0.1, 0.99, 0.1  # the paper's gamma; eta 0.1 (the paper's 0.01 learns 10x slower here)


def algorithm(name, num_states):
    if name == "q-learning":
        return QLearning(torch.ones(num_states, 8, dtype=torch.bool))
    return make_qirl(name)


def train(env, name, disc):
    hp = Hyperparameters.create(B, eta=ETA, gamma=GAMMA, epsilon=EPSILON, seed=list(range(B)))
    runner = EnvRunner(env, algorithm(name, disc.num_states), hp, num_episodes=10_000, discretizer=disc)
    t0 = time.perf_counter()
    res = runner.run(max_steps=T)
    return runner, res, time.perf_counter() - t0


def curve(res):
    """Mean steps per episode over learners, for the episodes every learner completed: [E_min]."""
    e = int(res.episodes_done.min())
    return res.steps[:, :e].to(torch.float64).mean(0)


def first_last(res, k=5):
    """Per-learner mean steps of the first and of the last k completed episodes (means over learners)."""
    done, steps = res.episodes_done, res.steps.to(torch.float64)
    idx = (done[:, None] - k + torch.arange(k)[None, :]).clamp_min(0)
    return float(steps[:, :k].mean()), float(steps.gather(1, idx).mean())


# ------------------------------------------------------------------ 1. obstacle avoidance (Fig. 6)
wander = RangeDiscretizer(16, edges=(10.0,))
print(f"Obstacle avoidance, sparse map: {B} learners x {T} steps per algorithm, {wander.num_states} states")
curves = {}
for name in ("paper", "matched", "matched+shrink", "q-learning"):
    _, res, dt = train(GridNavEnv(B, "sparse", task="wander", max_steps=1000, seed=0), name, wander)
    curves[name] = curve(res)
    f, last = first_last(res)
    print(f"  {name:15s} episodes/learner {int(res.episodes_done.float().mean()):4d}  steps/episode: first 5 {f:6.1f}"
          f" -> last 5 {last:6.1f}  collisions {res.terminated.sum().item()}  ({dt:.0f} s)")
for metric, fname in (("10000/steps", "nav_fig6_inv_steps.png"), ("steps", "nav_fig6_steps.png")):
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, c in curves.items():
        y = 10000 / c if metric == "10000/steps" else c
        w = max(1, len(y) // 20)  # moving average over ~5 % of the episodes
        y = torch.nn.functional.avg_pool1d(y[None, None].float(), w, 1).flatten() if len(y) >= w else y
        ax.plot(range(1, len(y) + 1), y, label=name)
    ax.set_xlabel("episode")
    ax.set_ylabel(metric + " (mean over learners)")
    ax.set_title(f"Obstacle avoidance, sparse map ({B} learners each)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, fname))
    plt.close(fig)

# ------------------------------------------------------------------ 2. navigation (Fig. 7)
nav = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8)
print(f"Navigation: {B} learners x {T} steps per algorithm and map, {nav.num_states} states")
for map_name in ("sparse", "clustered"):
    for name in ("matched", "q-learning"):
        runner, res, dt = train(GridNavEnv(B, map_name, task="navigation", max_steps=300, seed=0), name, nav)
        e = res.episodes_done
        rate = lambda sl: float(res.success.to(torch.float64)[:, sl].mean())  # noqa: E731
        last = torch.stack([res.success[b, max(0, int(e[b]) - 10):int(e[b])].to(torch.float64).mean() for b in range(B)])
        last = last.nan_to_num(0.0)  # learners without a finished episode count as 0
        print(f"  {map_name:9s} {name:10s} episodes/learner {int(e.float().mean()):4d}  success first 10 "
              f"{rate(slice(0, 10)):.2f} -> last 10 {float(last.mean()):.2f}  ({dt:.0f} s)")
        if name != "matched":
            continue
        # Greedy (most probable action) trajectories of the learner with the best last-10 success rate.
        best = int(last.argmax())
        greedy = runner.greedy_actions()[best]  # [S]
        world = GridWorld(map_name, GridParams(task="navigation", max_steps=1000))
        gen = torch.Generator().manual_seed(123)
        state, obs = world.reset(6, gen)
        paths, alive, reached = [state.xy.clone()], torch.ones(6, dtype=torch.bool), torch.zeros(6, dtype=torch.bool)
        ends = torch.full((6,), 400)
        for t in range(400):
            state, obs2, reward, term, trunc = world.step(state, greedy[nav(obs)])
            state.xy = torch.where(alive[:, None], state.xy, paths[-1])  # freeze robots that are done
            obs = torch.where(alive[:, None], obs2, obs)
            reached |= alive & term & (reward > 0)
            ends = torch.where(alive & (term | trunc), t + 1, ends)
            alive &= ~(term | trunc)
            paths.append(state.xy.clone())
            if not bool(alive.any()):
                break
        traj = torch.stack(paths, 1)  # [6, T, 2]
        trajs = [traj[i, : int(ends[i]) + 1] for i in range(6)]
        path = os.path.join(args.out, f"nav_fig7_{map_name}.png")
        save_trajectories_png(path, world, trajs, goals=state.goal,
                              title=f"QiRL (matched), {map_name} map: greedy policy of learner {best}, "
                                    f"{int(reached.sum())}/6 goals reached")
        print(f"    greedy QiRL trajectories: {int(reached.sum())}/6 goals reached -> {path}")
