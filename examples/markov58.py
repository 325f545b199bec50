"""QiRL vs TD(0) vs Q-learning on the 58-state chain (Dong et al. 2012, Sec. IV-B, Figs. 3-4).

Every method trains all its learners in ONE batched run: learning rates x start states x seeds.
Prints a table (episode at which the greedy path settles on the shortest path, fraction settled)
and saves a plot: steps per episode vs episode from each start (Fig. 3 analogue) and the fraction
of learners whose greedy path is the shortest vs the learning rate (Fig. 4 analogue).

    python examples/markov58.py --quick          # about 8 s on 2 CPU cores (native backend)
    python examples/markov58.py                  # the paper's scale: 12 rates x 4 starts x 100 seeds (~150 s)

Writes markov58.json to --out and markov58.png to --figures (default: both outputs/markov58) and
lists them; ``qirl reproduce fig3`` / ``fig4`` runs this script into a run directory.

Definitions (greedy path, settled, ...) are in qirl_torch/evaluation.py; results and their reading
are in docs/results-markov58.md.
"""

from __future__ import annotations

import argparse
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from qirl_envs import MARKOV58_STARTS, load_markov58  # noqa: E402
from qirl_torch import Hyperparameters, QLearning, TDControl  # noqa: E402
from qirl_torch.configs import make_qirl  # noqa: E402
from qirl_torch.study import run_study  # noqa: E402
from qirl_torch.cli.common import positive_int  # noqa: E402

START_NAMES = {s: f"S{s + 1}" for s in MARKOV58_STARTS}
METHODS = ("qirl-paper", "qirl-matched", "td", "q")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="3 learning rates x 4 starts x 10 seeds, 600 episodes")
    p.add_argument("--episodes", type=positive_int, default=None, help="episodes per learner (default 3000; quick 600)")
    p.add_argument("--seeds", type=positive_int, default=None, help="seeds per setting (default 100; quick 10)")
    p.add_argument("--methods", default=",".join(METHODS),
                   help="comma-separated subset of qirl-paper (the paper's rule), qirl-matched (phase-matched), "
                        "td (TD(0) control, epsilon-greedy), q (Q-learning, epsilon-greedy); default all")
    p.add_argument("--out", default="outputs/markov58", help="folder for the JSON (default outputs/markov58)")
    p.add_argument("--figures", default=None, help="folder for the PNG (default: --out)")
    p.add_argument("--threads", type=positive_int, default=max(1, torch.get_num_threads()),
                   help="torch threads (default: torch's default here)")
    p.add_argument("--max-episode-steps", type=positive_int, default=100,
                   help="time limit per episode (truncation); the shortest paths are 8-15 steps")
    args = p.parse_args(argv)
    bad = [m for m in args.methods.split(",") if m not in METHODS]
    if bad:
        p.error(f"--methods: unknown {', '.join(bad)}; choose from {', '.join(METHODS)}")
    return args


def make_algorithm(name, mdp):
    if name == "qirl-paper":
        return make_qirl("paper")
    if name == "qirl-matched":
        return make_qirl("matched")
    if name == "td":
        return TDControl(mdp, "epsilon_greedy")
    if name == "q":
        return QLearning(mdp.action_mask, "epsilon_greedy")
    raise ValueError(f"unknown method {name!r}")


def main(argv=None) -> list[str]:
    """Run the study; returns the paths written."""
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    episodes = args.episodes or (600 if args.quick else 3000)
    seeds = args.seeds or (10 if args.quick else 100)
    etas = [0.01, 0.05, 0.12] if args.quick else [round(0.01 * i, 2) for i in range(1, 13)]
    methods = args.methods.split(",")
    figures = args.figures or args.out
    os.makedirs(args.out, exist_ok=True)
    os.makedirs(figures, exist_ok=True)

    mdp = load_markov58()
    # One batch per method: eta x start x seed (last axis fastest). gamma = 0.99, V = 0 (paper).
    hp = Hyperparameters.grid(eta=etas, start_state=list(MARKOV58_STARTS), seed=range(seeds),
                              gamma=[0.99], k=[0.01], epsilon=[0.1])
    shape = (len(etas), len(MARKOV58_STARTS), seeds)
    print(f"{hp.batch_size} learners per method, {episodes} episodes each")

    results = {}
    for name in methods:
        # backend "auto": the C kernel (qirl_torch.native) for paper-sized runs, the fused step for short ones
        res = run_study(mdp, make_algorithm(name, mdp), hp, episodes, max_episode_steps=args.max_episode_steps,
                        eval_every=100)
        results[name] = res
        print(f"  {name:13s} {res.seconds:7.1f} s, {res.total_steps} lockstep steps", flush=True)

    # ---- table -------------------------------------------------------------------------------
    summary = {}
    print("\nfraction of learners whose greedy path is the shortest after training "
          "(and median episode at which it settled, among those that did)")
    header = "method         " + "".join(f"{START_NAMES[s]:>16s}" for s in MARKOV58_STARTS)
    for e_i, eta in enumerate(etas):
        print(f"\neta = {eta}\n{header}")
        for name, res in results.items():
            optimal = res.final_optimal.reshape(shape)[e_i]
            settled = res.settled_episode.reshape(shape)[e_i]
            cells = []
            for s_i, s in enumerate(MARKOV58_STARTS):
                ok = settled[s_i] >= 0
                med = int(settled[s_i][ok].median()) if ok.any() else -1
                frac = float(optimal[s_i].float().mean())
                cells.append(f"{frac:6.2f} (ep {med:5d})" if med >= 0 else f"{frac:6.2f} (never)")
                summary.setdefault(name, {}).setdefault(str(eta), {})[START_NAMES[s]] = {
                    "fraction_optimal": frac, "median_settle_episode": med,
                    "fraction_settled": float(ok.float().mean()),
                    "mean_steps_last_100": float(res.steps.reshape(*shape, -1)[e_i, s_i, :, -100:].float().mean())}
            print(f"{name:15s}" + "".join(f"{c:>16s}" for c in cells))

    # ---- plot --------------------------------------------------------------------------------
    fig, axes = plt.subplots(1, len(MARKOV58_STARTS) + 1, figsize=(5 * (len(MARKOV58_STARTS) + 1), 4))
    window = max(1, episodes // 60)
    kernel = np.ones(window) / window
    for s_i, s in enumerate(MARKOV58_STARTS):
        ax = axes[s_i]
        for name, res in results.items():
            curve = res.steps.reshape(*shape, -1)[0, s_i].float().mean(0).numpy()  # smallest eta
            ax.plot(np.convolve(curve, kernel, mode="valid"), label=name)
        short = int(results[methods[0]].shortest.reshape(shape)[0, s_i, 0])
        ax.axhline(short, color="k", ls=":", lw=1, label=f"shortest = {short}")
        ax.set(title=f"from {START_NAMES[s]} (eta = {etas[0]})", xlabel="episode", ylabel="steps per episode",
               yscale="log")
        ax.legend(fontsize=7)
    ax = axes[-1]
    for name, res in results.items():
        frac = res.final_optimal.reshape(shape)[:, 0].float().mean(-1).numpy()  # from S1 (Fig. 4)
        ax.plot(etas, frac, marker="o", label=name)
    ax.set(title=f"from S1 after {episodes} episodes", xlabel="learning rate eta",
           ylabel="fraction with shortest greedy path", ylim=(-0.05, 1.05))
    ax.legend(fontsize=7)
    fig.tight_layout()
    png = os.path.join(figures, "markov58.png")
    fig.savefig(png, dpi=110)
    plt.close(fig)
    path = os.path.join(args.out, "markov58.json")
    with open(path, "w") as fh:
        json.dump({"args": vars(args), "episodes": episodes, "seeds": seeds, "etas": etas, "summary": summary,
                   "seconds": {n: r.seconds for n, r in results.items()}}, fh, indent=1)
    return [png, path]


if __name__ == "__main__":
    print("\nwrote:\n" + "\n".join("  " + p for p in main()))
