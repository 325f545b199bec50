"""Robustness study: QiRL configurations vs TD(0) and Q-learning over graphs, starts, rates and seeds.

The paper's robustness claim (Dong et al. 2012, Sec. IV-B), measured. For each graph (the 58-state reconstruction and random
graphs with the same properties) and each method, ALL settings run as one batched learner:
learning rates x start states x seeds. Metrics (definitions in qirl_torch/evaluation.py):

* P(optimal): the fraction of runs whose greedy (most probable) path from the start is a shortest
  path after E episodes;
* settle episode: the episode from which the greedy path stays optimal until the end (runs that
  never settle are counted as E, i.e. censored, and reported separately as "never");
* steps per episode curves.
Summaries: interquartile mean (IQM) with 95% stratified percentile-bootstrap CIs (scipy), strata =
graphs; proportions with Wilson intervals.

    python examples/robustness_study.py --quick      # about 20 s on 2 CPU cores (native backend)
    python examples/robustness_study.py              # 1 + 20 graphs, 12 rates, 4 starts, 100 seeds

Writes results.json to --out and robustness.png, robustness_by_start.png to --figures (default:
both outputs/robustness) and lists them; docs/results-robustness.md reads them.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from qirl_envs import MARKOV58_GOAL, MARKOV58_STARTS, load_markov58, random_chain_graph  # noqa: E402
from qirl_torch import Hyperparameters, QLearning, TDControl  # noqa: E402
from qirl_torch.configs import CONFIGURATIONS, make_qirl  # noqa: E402
from qirl_torch.evaluation import iqm_ci, proportion_ci  # noqa: E402
from qirl_torch.study import run_study  # noqa: E402
from qirl_torch.cli.common import positive_int  # noqa: E402

QIRL_METHODS = CONFIGURATIONS
BASELINES = ("td-egreedy", "td-boltzmann", "q-egreedy", "q-boltzmann")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="markov58 + 1 random graph, 2 rates, 8 seeds, 400 episodes")
    p.add_argument("--graphs", type=int, default=None, help="random graphs besides markov58 (default 20)")
    p.add_argument("--seeds", type=positive_int, default=None, help="seeds per setting (default 100)")
    p.add_argument("--episodes", type=positive_int, default=None, help="episodes per run (default 2000)")
    p.add_argument("--etas", default=None, help="comma-separated learning rates (default 0.01..0.12)")
    p.add_argument("--methods", default=",".join(QIRL_METHODS + BASELINES),
                   help="comma-separated; QiRL configurations " + ", ".join(QIRL_METHODS) + "; baselines "
                        + ", ".join(BASELINES) + " (default all)")
    p.add_argument("--epsilon", type=float, default=0.1, help="epsilon of the epsilon-greedy baselines and the "
                                                              "judged configurations' floor (default 0.1)")
    p.add_argument("--temperature", type=float, default=1.0, help="Boltzmann temperature (default 1)")
    p.add_argument("--max-episode-steps", type=positive_int, default=100,
                   help="time limit per episode (truncation); shortest paths are 6-15 steps")
    p.add_argument("--out", default="outputs/robustness", help="folder for results.json (default outputs/robustness)")
    p.add_argument("--figures", default=None, help="folder for the PNGs (default: --out)")
    args = p.parse_args(argv)
    bad = [m for m in args.methods.split(",") if m not in QIRL_METHODS + BASELINES]
    if bad:
        p.error(f"--methods: unknown {', '.join(bad)}; choose from {', '.join(QIRL_METHODS + BASELINES)}")
    return args


def make_algorithm(name, mdp):
    if name in QIRL_METHODS:
        return make_qirl(name)
    kind, selection = name.split("-")
    selection = {"egreedy": "epsilon_greedy", "boltzmann": "boltzmann"}[selection]
    return TDControl(mdp, selection) if kind == "td" else QLearning(mdp.action_mask, selection)


def main(argv=None) -> list[str]:
    """Run the study; returns the paths written."""
    args = parse_args(argv)
    torch.set_num_threads(max(1, torch.get_num_threads()))
    n_graphs = args.graphs if args.graphs is not None else (1 if args.quick else 20)
    seeds = args.seeds or (8 if args.quick else 100)
    episodes = args.episodes or (400 if args.quick else 2000)
    etas = [float(e) for e in args.etas.split(",")] if args.etas else \
        ([0.03, 0.12] if args.quick else [round(0.01 * i, 2) for i in range(1, 13)])
    methods = args.methods.split(",")
    figures = args.figures or args.out
    os.makedirs(args.out, exist_ok=True)
    os.makedirs(figures, exist_ok=True)
    graphs = [("markov58", load_markov58())] + [
        (f"random-{g}", random_chain_graph(58, seed=1000 + g, starts=MARKOV58_STARTS, goal=MARKOV58_GOAL))
        for g in range(n_graphs)]
    hp = Hyperparameters.grid(eta=etas, start_state=list(MARKOV58_STARTS), seed=range(seeds), gamma=[0.99], k=[0.01],
                              epsilon=[args.epsilon], temperature=[args.temperature])
    shape = (len(etas), len(MARKOV58_STARTS), seeds)
    print(f"{len(graphs)} graphs x {len(methods)} methods, {hp.batch_size} learners per run, {episodes} episodes")

    raw = {}  # method -> graph -> arrays
    t_start = time.perf_counter()
    for gname, mdp in graphs:
        for m in methods:
            # backend "auto": the C kernel (qirl_torch.native) for long runs, the fused step for short ones
            res = run_study(mdp, make_algorithm(m, mdp), hp, episodes, max_episode_steps=args.max_episode_steps,
                            eval_every=100)
            settled = res.settled_episode.reshape(shape).numpy()
            raw.setdefault(m, {})[gname] = {
                "optimal": res.final_optimal.reshape(shape).numpy(),
                "settle": np.where(settled >= 0, settled, episodes),  # censored at E
                "never": settled < 0,
                "optimal_by_episode": res.optimal_by_episode.reshape(*shape, -1).float().numpy(),
                "steps": res.steps.reshape(*shape, -1).float().numpy(),
                "shortest": res.shortest.reshape(shape).numpy(),
            }
            print(f"  {gname:10s} {m:15s} {res.seconds:7.1f} s  P(optimal) = {res.final_optimal.float().mean():.2f}",
                  flush=True)
    seconds = time.perf_counter() - t_start
    grid = res.episode_grid.numpy()

    # ---- summaries -----------------------------------------------------------------------------
    summary = {"config": {"graphs": [g for g, _ in graphs], "seeds": seeds, "episodes": episodes, "etas": etas,
                          "starts": [f"S{s + 1}" for s in MARKOV58_STARTS], "epsilon": args.epsilon,
                          "temperature": args.temperature, "max_episode_steps": args.max_episode_steps,
                          "seconds": seconds}, "methods": {}}
    for m in methods:
        per_graph = raw[m]
        entry = {"by_eta": {}, "by_start": {}, "overall": {}}

        def summarise(select):
            opt = [select(d["optimal"]).ravel() for d in per_graph.values()]
            settle = [select(d["settle"]).ravel() for d in per_graph.values()]
            never = np.concatenate([select(d["never"]).ravel() for d in per_graph.values()])
            n_opt = int(np.concatenate(opt).sum())
            total = int(np.concatenate(opt).size)
            p, plo, phi = proportion_ci(n_opt, total)
            s, slo, shi = iqm_ci(settle)
            return {"p_optimal": p, "p_optimal_ci": [plo, phi], "settle_iqm": s, "settle_iqm_ci": [slo, shi],
                    "never_settle": float(never.mean()), "runs": total,
                    "p_optimal_markov58": float(select(per_graph["markov58"]["optimal"]).mean())}

        entry["overall"] = summarise(lambda x: x)
        for i, eta in enumerate(etas):
            entry["by_eta"][str(eta)] = summarise(lambda x, i=i: x[i])
        for j, s in enumerate(MARKOV58_STARTS):
            entry["by_start"][f"S{s + 1}"] = summarise(lambda x, j=j: x[:, j])
        # early exploration: mean steps per episode over the first 10% of episodes / the shortest
        early = max(1, episodes // 10)
        entry["early_steps_ratio"] = float(np.mean([(d["steps"][..., :early].mean(-1) / d["shortest"]).mean()
                                                    for d in per_graph.values()]))
        entry["late_steps_ratio"] = float(np.mean([(d["steps"][..., -100:].mean(-1) / d["shortest"]).mean()
                                                   for d in per_graph.values()]))
        summary["methods"][m] = entry

    written = [os.path.join(args.out, "results.json")]
    with open(written[0], "w") as fh:
        json.dump(summary, fh, indent=1)

    # ---- table ---------------------------------------------------------------------------------
    print(f"\n{'method':15s} {'P(optimal) [95% CI]':>24s} {'settle IQM [95% CI]':>26s} {'never':>6s} "
          f"{'markov58':>9s} {'early/short':>11s} {'late/short':>10s}")
    for m in methods:
        o = summary["methods"][m]["overall"]
        print(f"{m:15s} {o['p_optimal']:6.3f} [{o['p_optimal_ci'][0]:.3f}, {o['p_optimal_ci'][1]:.3f}]   "
              f"{o['settle_iqm']:7.0f} [{o['settle_iqm_ci'][0]:5.0f}, {o['settle_iqm_ci'][1]:5.0f}]   "
              f"{o['never_settle']:6.3f} {o['p_optimal_markov58']:9.3f} "
              f"{summary['methods'][m]['early_steps_ratio']:11.2f} {summary['methods'][m]['late_steps_ratio']:10.2f}")
    print("\nP(optimal) by learning rate")
    print(f"{'method':15s}" + "".join(f"{e:>7.2f}" for e in etas))
    for m in methods:
        print(f"{m:15s}" + "".join(f"{summary['methods'][m]['by_eta'][str(e)]['p_optimal']:7.2f}" for e in etas))
    print("\nP(optimal) by start state")
    print(f"{'method':15s}" + "".join(f"{s:>7s}" for s in summary["config"]["starts"]))
    for m in methods:
        print(f"{m:15s}" + "".join(f"{summary['methods'][m]['by_start'][s]['p_optimal']:7.2f}"
                                   for s in summary["config"]["starts"]))
    print(f"\ntotal {seconds:.0f} s")

    # ---- plots ---------------------------------------------------------------------------------
    fig, axes = plt.subplots(1, 3, figsize=(17, 4.5))
    for m in methods:
        by_eta = summary["methods"][m]["by_eta"]
        p = np.array([by_eta[str(e)]["p_optimal"] for e in etas])
        lo = np.array([by_eta[str(e)]["p_optimal_ci"][0] for e in etas])
        hi = np.array([by_eta[str(e)]["p_optimal_ci"][1] for e in etas])
        axes[0].plot(etas, p, marker="o", label=m)
        axes[0].fill_between(etas, lo, hi, alpha=0.15)
        curve = np.concatenate([d["optimal_by_episode"].reshape(-1, grid.size) for d in raw[m].values()])
        mean = curve.mean(0)
        half = 1.96 * np.sqrt(mean * (1 - mean) / curve.shape[0])
        axes[1].plot(grid + 1, mean, label=m)
        axes[1].fill_between(grid + 1, mean - half, mean + half, alpha=0.15)
        steps = np.concatenate([(d["steps"] / d["shortest"][..., None]).reshape(-1, episodes) for d in raw[m].values()])
        q25, q50, q75 = np.percentile(steps, [25, 50, 75], axis=0)
        w = max(1, episodes // 50)
        k = np.ones(w) / w
        x = np.arange(episodes - w + 1) + w // 2
        axes[2].plot(x, np.convolve(q50, k, "valid"), label=m)
        axes[2].fill_between(x, np.convolve(q25, k, "valid"), np.convolve(q75, k, "valid"), alpha=0.12)
    axes[0].set(xlabel="learning rate eta", ylabel="P(greedy path is shortest)", title=f"after {episodes} episodes",
                ylim=(-0.02, 1.02))
    axes[1].set(xlabel="episode", ylabel="P(greedy path is shortest)", title="learning curve (all settings)",
                ylim=(-0.02, 1.02))
    axes[2].set(xlabel="episode", ylabel="steps / shortest length", yscale="log",
                title="steps per episode (median, IQR band)")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    written.append(os.path.join(figures, "robustness.png"))
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(MARKOV58_STARTS), figsize=(18, 4), sharey=True)
    for j, s in enumerate(summary["config"]["starts"]):
        for m in methods:
            p = [np.mean([d["optimal"][i, j].mean() for d in raw[m].values()]) for i in range(len(etas))]
            axes[j].plot(etas, p, marker="o", label=m)
        axes[j].set(title=f"from {s}", xlabel="eta", ylim=(-0.02, 1.02))
    axes[0].set_ylabel("P(greedy path is shortest)")
    axes[-1].legend(fontsize=7)
    fig.tight_layout()
    written.append(os.path.join(figures, "robustness_by_start.png"))
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)
    return written


if __name__ == "__main__":
    print("\nwrote:\n" + "\n".join("  " + p for p in main()))
