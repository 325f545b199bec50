"""Tabular QiRL on the office-corridor robot (Dong et al. 2012, Sec. V-B, Figs. 8 and 9).

The MT-R-like robot starts at the west end of the corridor and must enter the 4th room on the
north side (reward -1 per step, +100 in the room, -100 on collision, time limit 400 steps). The six
fused sensor readings (bins < 0.5 m, 0.5-1.5 m, >= 1.5 m) and eight odometry goal-bearing sectors
give 3^6 x 8 = 5832 states. QiRL "paper" and "matched" and the TD baseline (Q-learning,
epsilon-greedy: TDControl needs an MDP model) each train B learners; the script saves learning
curves (docs/img/nav_fig9_curves.png: steps per episode and success rate) and the trajectories of
the most probable action of the best QiRL learner (docs/img/nav_fig9_corridor.png).

Run from the repository root: ``python examples/corridor.py [--quick] [--out docs/img]``.
"""

import argparse
import math
import os
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from qirl_envs import Corridor, CorridorEnv, RangeDiscretizer, save_trajectories_png  # noqa: E402
from qirl_torch import Hyperparameters, QLearning  # noqa: E402
from qirl_torch.configs import make_qirl  # noqa: E402
from qirl_torch.env_runner import EnvRunner  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="small run (about a minute)")
parser.add_argument("--out", default="docs/img", help="folder for the PNGs")
parser.add_argument("--learners", type=int, default=None, help="learners per algorithm (default 32, quick 16)")
parser.add_argument("--steps", type=int, default=None, help="lockstep env steps per run (default 4000, quick 600)")
args = parser.parse_args()
torch.set_num_threads(1)
os.makedirs(args.out, exist_ok=True)
B = args.learners or (16 if args.quick else 32)
T = args.steps or (600 if args.quick else 4000)
ETA, GAMMA, EPSILON = 0.1, 0.99, 0.1
angles = [math.radians(a) for a in (0.0, 45.0, 90.0, 180.0, -90.0, -45.0)]  # corridor.SENSOR_ANGLES_DEG
disc = RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=8, sensor_angles=angles)
print(f"Corridor: {B} learners x {T} steps per algorithm, {disc.num_states} states")

results = {}
for name in ("paper", "matched", "q-learning"):
    env = CorridorEnv(B, seed=0)
    alg = QLearning(torch.ones(disc.num_states, env.core.num_actions, dtype=torch.bool)) if name == "q-learning" else make_qirl(name)
    hp = Hyperparameters.create(B, eta=ETA, gamma=GAMMA, epsilon=EPSILON, seed=list(range(B)))
    runner = EnvRunner(env, alg, hp, num_episodes=10_000, discretizer=disc)
    t0 = time.perf_counter()
    res = runner.run(max_steps=T)
    e = int(res.episodes_done.min())
    succ = res.success.to(torch.float64)
    results[name] = (runner, res)
    print(f"  {name:10s} episodes/learner {float(res.episodes_done.float().mean()):6.1f}  success rate "
          f"{float(succ.sum() / res.episodes_done.sum()):.3f}  collisions {int(res.terminated.sum() - res.success.sum())}"
          f"  steps/episode first {float(res.steps[:, 0].float().mean()):.1f}, episode {e}: "
          f"{float(res.steps[:, e - 1].float().mean()) if e else float('nan'):.1f}  ({time.perf_counter() - t0:.0f} s)")

fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
for name, (_, res) in results.items():
    e = int(res.episodes_done.min())
    axes[0].plot(range(1, e + 1), res.steps[:, :e].to(torch.float64).mean(0), label=name)
    axes[1].plot(range(1, e + 1), res.success[:, :e].to(torch.float64).mean(0), label=name)
axes[0].set_ylabel("steps per episode")
axes[1].set_ylabel("success rate")
for ax in axes:
    ax.set_xlabel("episode")
    ax.legend(fontsize=8)
fig.suptitle(f"Office corridor, {B} learners each (means)", fontsize=9)
fig.tight_layout()
fig.savefig(os.path.join(args.out, "nav_fig9_curves.png"))
plt.close(fig)

# Trajectories of the most probable action of the QiRL ("matched") learner with the most successes.
runner, res = results["matched"]
best = int(res.success.sum(1).argmax())
greedy = runner.greedy_actions()[best]
core = Corridor()
gen = torch.Generator().manual_seed(7)
state, obs = core.reset(4, gen)
paths, alive, ends, reached = [state.pose[:, :2].clone()], torch.ones(4, dtype=torch.bool), torch.full((4,), 400), torch.zeros(4, dtype=torch.bool)
for t in range(400):
    state, obs2, reward, term, trunc = core.step(state, greedy[disc(obs)], gen)
    obs = torch.where(alive[:, None], obs2, obs)
    reached |= alive & term & (reward > 0)
    ends = torch.where(alive & (term | trunc), t + 1, ends)
    alive &= ~(term | trunc)
    paths.append(state.pose[:, :2].clone())
    if not bool(alive.any()):
        break
traj = torch.stack(paths, 1)
path = os.path.join(args.out, "nav_fig9_corridor.png")
save_trajectories_png(path, core, [traj[i, : int(ends[i]) + 1] for i in range(4)],
                      title=f"QiRL (matched), learner {best}: most probable action, {int(reached.sum())}/4 reached the room")
print(f"  greedy QiRL trajectories: {int(reached.sum())}/4 reached the target room -> {path}")
