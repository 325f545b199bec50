"""QiRL and Q-learning on Gymnasium's FrozenLake through torchrl.envs.GymEnv.

Trains each algorithm with a TorchRL Collector, and after every batch computes the exact success
rate of the greedy (most probable) policy from Gymnasium's own transition model ``P``; prints the
final rates, plots the curves and saves the numbers.

    python examples/frozenlake.py                      # 4x4, not slippery, 20000 frames: ~95 s on 2 idle cores (9 min at load 6)
    python examples/frozenlake.py --map 8x8 --slippery --frames 50000

Writes frozenlake_<map>[_slippery].png to --figures and .json to --out (default both
outputs/frozenlake) and lists them.
"""

import argparse
import json
import os
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from torchrl.envs import GymEnv  # noqa: E402

from qirl_envs import mdp_from_gymnasium  # noqa: E402
from qirl_torch import Hyperparameters, QiRL, QLearning  # noqa: E402
from qirl_torch.configs import make_qirl  # noqa: E402
from qirl_torch.run_dir import progress  # noqa: E402
from qirl_torch.torchrl import LearnerTables, TabularUpdate, make_collector, qirl_policy  # noqa: E402
from qirl_torch.cli.common import positive_int  # noqa: E402


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--map", choices=["4x4", "8x8"], default="4x4", help="FrozenLake-v1 (4x4) or FrozenLake8x8-v1")
    parser.add_argument("--slippery", action="store_true", help="Gymnasium's slippery ice (default: not slippery)")
    parser.add_argument("--frames", type=positive_int, default=20_000, help="env steps per algorithm (default 20000)")
    parser.add_argument("--frames-per-batch", type=positive_int, default=500,
                        help="collector batch: frames between table updates and greedy evaluations (default 500)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the env and the learners (default 0)")
    parser.add_argument("--out", default="outputs/frozenlake", help="folder for the JSON (default outputs/frozenlake)")
    parser.add_argument("--figures", default=None, help="folder for the PNG (default: --out)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser.parse_args(argv)


def main(argv=None) -> list[str]:
    """Train and evaluate; returns the paths written."""
    args = parse_args(argv)
    torch.set_num_threads(1)

    env_id = "FrozenLake-v1" if args.map == "4x4" else "FrozenLake8x8-v1"
    env = GymEnv(env_id, is_slippery=args.slippery, categorical_action_encoding=True)
    env.set_seed(args.seed)
    base = env._env.unwrapped
    S, A = base.observation_space.n, base.action_space.n
    mdp = mdp_from_gymnasium(base.P, S, A)  # the exact model, for evaluation only (both learners are model-free)
    goal = torch.zeros(S, dtype=torch.bool)
    goal[S - 1] = True

    def greedy_success(greedy: torch.Tensor, horizon: int = 200) -> float:
        """P(reach the goal within ``horizon`` steps from state 0) under the deterministic policy ``greedy`` [S]."""
        dist = torch.zeros(S, dtype=torch.float64)
        dist[0] = 1.0
        rows = torch.arange(S)
        p = mdp.probs[rows, greedy].double()  # [S, K]
        nxt = mdp.next_state[rows, greedy]  # [S, K]
        reached = 0.0
        for _ in range(horizon):
            new = torch.zeros(S, dtype=torch.float64).index_add_(0, nxt.reshape(-1), (dist.unsqueeze(-1) * p).reshape(-1))
            reached += float(new[goal].sum())
            dist = torch.where(mdp.terminal, 0.0, new)
        return reached

    # FrozenLake pays +1 only at the goal; QiRL's schedule needs k (r + V) >= some positive count, so
    # k = 1 turns the first successes into amplification (the paper's k = 0.01 suits rewards of +100).
    algorithms = {
        "QiRL (paper)": (QiRL(), Hyperparameters.create(1, eta=0.2, gamma=0.95, k=1.0, seed=[args.seed])),
        # phase-matched amplification to g + kappa (1 - g), kappa = clip(k (r + V(s')), 0, 1): docs/algorithm.md
        "QiRL (matched)": (make_qirl("matched"), Hyperparameters.create(1, eta=0.2, gamma=0.95, k=1.0, seed=[args.seed])),
        "Q-learning (eps 0.1)": (QLearning(mdp.action_mask), Hyperparameters.create(1, eta=0.2, gamma=0.95, epsilon=0.1,
                                                                                     seed=[args.seed])),
    }
    curves = {}
    for name, (algo, hp) in algorithms.items():
        t0 = time.perf_counter()
        tables = LearnerTables(algo, mdp.action_mask)  # one shared table, the unbatched Gym env
        policy = qirl_policy(tables, hp, env=env)
        update = TabularUpdate(tables, hp)
        xs, ys = [], []
        collector = make_collector(env, policy, frames_per_batch=args.frames_per_batch, total_frames=args.frames)
        bar = progress(total=args.frames, desc=name, quiet=args.quiet, unit="frame")
        for i, batch in enumerate(collector):
            update(batch)
            xs.append((i + 1) * args.frames_per_batch)
            ys.append(greedy_success(algo.greedy_actions(tables.core_tables(), hp)[0]))
            bar.update(args.frames_per_batch)
        bar.close()
        curves[name] = (xs, ys)
        print(f"{name:22s} greedy success rate after {xs[-1]} frames: {ys[-1]:.3f}  ({time.perf_counter() - t0:.0f} s)",
              flush=True)

    figures = args.figures or args.out
    os.makedirs(args.out, exist_ok=True)
    os.makedirs(figures, exist_ok=True)
    tag = f"frozenlake_{args.map}" + ("_slippery" if args.slippery else "")
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, (xs, ys) in curves.items():
        ax.plot(xs, ys, label=name)
    ax.set(xlabel="frames", ylabel="greedy success rate (exact)", ylim=(-0.02, 1.02),
           title=f"{env_id} ({'slippery' if args.slippery else 'not slippery'})")
    ax.legend()
    fig.tight_layout()
    png = os.path.join(figures, tag + ".png")
    fig.savefig(png, dpi=120)
    plt.close(fig)
    path = os.path.join(args.out, tag + ".json")
    with open(path, "w") as fh:
        json.dump({"args": vars(args), "env": env_id, "curves": curves}, fh, indent=1)
    return [png, path]


if __name__ == "__main__":
    print("wrote:\n" + "\n".join("  " + p for p in main()))
