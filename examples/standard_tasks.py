"""Standard tabular tasks: every QiRL configuration against TD(0) and Q-learning.

Gymnasium's toy_text tasks, converted to ``TabularMDP`` (``mdp_from_gymnasium``; Taxi needs the
per-transition termination form): Taxi-v4, CliffWalking-v1, FrozenLake-v1 4x4 and 8x8, slippery
and not. For each task, method and learning rate, ``--seeds`` learners run as one batch, each from
a start state drawn from the task's initial distribution. Every ``--segment`` lockstep steps the
greedy (most probable / argmax) policy of each learner is evaluated *exactly* on the model
(``evaluate_policy``: a linear solve, not sampled returns) at its own start state and compared with
the optimum (``value_iteration``). Reported per task, method and eta:

* optimal: the fraction of learners whose greedy value is the optimum (to 1e-6 relative);
* within 10 %: the fraction with |V - V*| <= 0.1 |V*|;
* a learning curve of "within 10 %" against episodes.
Proportions come with 95 % Wilson intervals over the learners (seeds).

    python examples/standard_tasks.py --quick                     # a smoke run, about 25 s on 2 cores
    python examples/standard_tasks.py --tasks cliff taxi --seeds 30

Writes results.json and tables.md to --out, curves_<task>.png to --figures (default both
outputs/standard_tasks) and lists them; ``qirl reproduce standard-tasks`` runs it into a run directory.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from qirl_envs.tabular import evaluate_policy, mdp_from_gymnasium, value_iteration  # noqa: E402
from qirl_torch import Hyperparameters, QLearning, TabularLearner, TDControl  # noqa: E402
from qirl_torch.configs import CONFIGURATIONS, config_hyperparameters, make_qirl  # noqa: E402
from qirl_torch.evaluation import mean_ci, proportion_ci  # noqa: E402
from qirl_torch.cli.common import positive_int  # noqa: E402

#: (gymnasium id, make kwargs, episodes per learner, max episode steps)
TASKS = {
    "cliff": ("CliffWalking-v1", {}, 2000, 200),
    "taxi": ("Taxi-v4", {}, 5000, 200),
    "fl4": ("FrozenLake-v1", {"is_slippery": False}, 2000, 100),
    "fl4s": ("FrozenLake-v1", {"is_slippery": True}, 5000, 100),
    "fl8": ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": False}, 3000, 200),
    "fl8s": ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": True}, 10000, 200),
}
BASELINES = ("td-epsilon", "td-boltzmann", "q-epsilon", "q-boltzmann")
ETAS = (0.01, 0.05, 0.1, 0.2, 0.5)
GAMMA = 0.99


def load_task(name: str):
    """(mdp, initial-state probabilities numpy [S], episodes, max episode steps)."""
    gym_id, kwargs, episodes, max_steps = TASKS[name]
    env = gym.make(gym_id, **kwargs).unwrapped
    mdp = mdp_from_gymnasium(env.P, env.observation_space.n, env.action_space.n)
    return mdp, np.asarray(env.initial_state_distrib, dtype=np.float64), episodes, max_steps


def make_method(name: str, mdp):
    if name in BASELINES:
        kind, selection = name.split("-")
        selection = "epsilon_greedy" if selection == "epsilon" else "boltzmann"
        return TDControl(mdp, selection) if kind == "td" else QLearning(mdp.action_mask, selection)
    return make_qirl(name)


def run_method(mdp, starts_p, method: str, etas, seeds: int, episodes: int, max_steps: int, segment: int, seed: int,
               epsilon: float = 0.1):
    """Train len(etas) x seeds learners; return per-learner final values and the curve."""
    rng = np.random.default_rng(seed)
    B = len(etas) * seeds
    starts = torch.from_numpy(rng.choice(len(starts_p), size=B, p=starts_p)).to(torch.int64)
    eta = torch.tensor(etas, dtype=torch.float64).repeat_interleave(seeds)
    extra = config_hyperparameters(method) if method in CONFIGURATIONS else {}
    hp = Hyperparameters.create(B, eta=eta, gamma=GAMMA, seed=torch.arange(B) + 1000 * seed, start_state=starts,
                                **{**extra, "epsilon": epsilon, "temperature": 1.0})
    learner = TabularLearner(mdp, make_method(method, mdp), hp, episodes, max_steps)
    v_star = value_iteration(mdp, GAMMA)[0][starts]
    curve, curve_values = [], []  # (mean episode, fraction within 10 %, mean value); per-learner values

    def evaluate():
        v = evaluate_policy(mdp, learner.greedy_actions(), GAMMA)[torch.arange(B), starts]
        close = ((v - v_star).abs() <= 0.1 * v_star.abs() + 1e-9)
        optimal = ((v_star - v) <= 1e-6 * v_star.abs().clamp_min(1e-9))
        return v, close, optimal

    t0 = time.perf_counter()
    while not bool(learner.state["finished"].all()):
        learner.run(max_steps=segment)
        v, close, _ = evaluate()
        curve.append((float(learner.state["episode"].float().mean()), float(close.double().mean()),
                      float(v.double().mean())))
        curve_values.append(v.tolist())
    v, close, optimal = evaluate()
    return dict(eta=eta.tolist(), value=v.tolist(), v_star=v_star.tolist(), close=close.tolist(),
                optimal=optimal.tolist(), curve=curve, curve_values=curve_values, backend=learner.backend, seconds=time.perf_counter() - t0)


def summarise(runs: dict, etas) -> list[dict]:
    rows = []
    for method, r in runs.items():
        eta = np.array(r["eta"])
        for e in list(etas) + ["all"]:
            sel = np.ones_like(eta, dtype=bool) if e == "all" else np.isclose(eta, e)
            n = int(sel.sum())
            for metric in ("optimal", "close"):  # proportions: Wilson intervals (exact-ish at 0 and 1)
                k = int(np.array(r[metric])[sel].sum())
                p, lo, hi = proportion_ci(k, n)
                rows.append(dict(method=method, eta=e, metric=metric, p=p, lo=lo, hi=hi, n=n))
            # the greedy policy's value as a fraction of the optimum: bootstrap CI of the mean
            ratio = np.array(r["value"])[sel] / np.abs(np.array(r["v_star"])[sel]).clip(1e-12)
            p, lo, hi = mean_ci(ratio)
            rows.append(dict(method=method, eta=e, metric="value/|V*|", p=p, lo=lo, hi=hi, n=n))
    return rows


def plot_curves(task: str, runs: dict, out: str) -> str:
    """Learning curves of one task against episodes, all etas pooled: the fraction of learners
    within 10 % of V* (band: 95 % normal interval) and the greedy policy's value at the start over
    abs(V*) (median, band: interquartile range over the learners). Returns the path written."""
    fig, (ax, ax_v) = plt.subplots(1, 2, figsize=(12, 4.2))
    colours = plt.get_cmap("tab20").colors
    for i, (method, r) in enumerate(runs.items()):
        if not r["curve"]:
            continue
        x = np.array([c[0] for c in r["curve"]])
        values = np.array(r["curve_values"])  # [T, B]
        v_star = np.array(r["v_star"])
        close = np.abs(values - v_star) <= 0.1 * np.abs(v_star) + 1e-9
        style = dict(color=colours[i % 20], ls="--" if method in BASELINES else "-", lw=1.3, label=method)
        y = close.astype(np.float64)
        mean, half = y.mean(1), 1.96 * y.std(1, ddof=1) / np.sqrt(y.shape[1])
        ax.plot(x, mean, **style)
        ax.fill_between(x, mean - half, mean + half, color=style["color"], alpha=0.15, lw=0)
        low, mid, high = np.percentile(values / np.abs(v_star).clip(1e-12), [25, 50, 75], axis=1)
        ax_v.plot(x, mid, **style)
        ax_v.fill_between(x, low, high, color=style["color"], alpha=0.12, lw=0)
    ax.set(xlabel="episodes (mean over learners)", ylabel="fraction within 10 % of V*", title=task, ylim=(-0.02, 1.02))
    sign = float(np.sign(np.mean(runs[next(iter(runs))]["v_star"])))
    ax_v.axhline(sign, color="k", ls=":", lw=1, label="optimal")
    low = -3.0 if sign < 0 else -0.02  # the cliff's worst learners (thousands below) would flatten the rest
    ax_v.set(xlabel="episodes (mean over learners)", ylabel="greedy value / abs(V*) (median, IQR; cut at -3)"
             if sign < 0 else "greedy value / V* (median, IQR)", title=task, ylim=(low, 1.05 if sign > 0 else -0.9))
    ax_v.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = os.path.join(out, f"curves_{task}.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _cell(row) -> str:
    return f"{row['p']:.2f} [{row['lo']:.2f}, {row['hi']:.2f}]"


def markdown_tables(results: dict) -> str:
    """One table per task: per method, the three metrics over all etas (95 % CIs) and "within 10 %"
    per eta, the best eta's in bold."""
    out = []
    for task, res in results.items():
        summary = res["summary"]
        etas = sorted({r["eta"] for r in summary if r["eta"] != "all"})
        methods = list(dict.fromkeys(r["method"] for r in summary))
        gym_id, kwargs, _, _ = TASKS[task]
        out.append(f"### {task}: {gym_id} {kwargs or ''} ({res['episodes']} episodes, time limit {res['max_steps']})\n")
        out.append("| method | optimal, all etas | within 10 %, all etas | value / abs(V*) (mean) | "
                   + " | ".join(f"within 10 % at eta {e:g}" for e in etas) + " | seconds |")
        out.append("|" + "---|" * (5 + len(etas)))
        for m in methods:
            get = {(r["eta"], r["metric"]): r for r in summary if r["method"] == m}
            per_eta = [get[(e, "close")]["p"] for e in etas]
            best = max(per_eta)
            cells = [f"**{p:.2f}**" if p == best else f"{p:.2f}" for p in per_eta]
            out.append(f"| {m} | {_cell(get[('all', 'optimal')])} | {_cell(get[('all', 'close')])} | "
                       f"{_cell(get[('all', 'value/|V*|')])} | " + " | ".join(cells)
                       + f" | {res['runs'][m]['seconds']:.0f} |")
        out.append("")
    return "\n".join(out)


def main(argv=None) -> list[str]:
    """Run the study (or ``--report``); returns the paths written."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS),
                    help="any of " + ", ".join(f"{k} ({v[0]} {v[1] or ''})".replace(" )", ")") for k, v in TASKS.items())
                    + " (default all)")
    ap.add_argument("--methods", nargs="+", default=list(CONFIGURATIONS) + list(BASELINES),
                    choices=list(CONFIGURATIONS) + list(BASELINES), metavar="METHOD",
                    help="any of " + ", ".join(list(CONFIGURATIONS) + list(BASELINES)) + " (default all)")
    ap.add_argument("--etas", nargs="+", type=float, default=list(ETAS),
                    help="learning rates (default " + " ".join(map(str, ETAS)) + ")")
    ap.add_argument("--seeds", type=positive_int, default=30, help="learners per task, method and eta (default 30)")
    ap.add_argument("--episodes-scale", type=float, default=1.0, help="multiply every task's episode budget")
    ap.add_argument("--segment", type=positive_int, default=2000, help="lockstep steps between curve evaluations")
    ap.add_argument("--epsilon", type=float, default=0.1,
                    help="epsilon of every method that has one (epsilon-greedy selection; the judged configurations' "
                         "exploration floor; default 0.1)")
    ap.add_argument("--quick", action="store_true", help="two tasks, three methods, 4 seeds, 10 %% of the episodes")
    ap.add_argument("--out", default=os.path.join("outputs", "standard_tasks"),
                    help="folder for results.json and tables.md (default outputs/standard_tasks)")
    ap.add_argument("--figures", default=None, help="folder for the PNGs (default: --out)")
    ap.add_argument("--report", metavar="RESULTS_JSON",
                    help="only redraw the curves and rewrite tables.md from an earlier results.json (next to it)")
    args = ap.parse_args(argv)
    written = []
    if args.report:
        with open(args.report) as fh:
            results = json.load(fh)["results"]
        folder = os.path.dirname(args.report)
        for task, res in results.items():
            written.append(plot_curves(task, res["runs"], args.figures or folder))
        path = os.path.join(folder, "tables.md")
        with open(path, "w") as fh:
            fh.write(markdown_tables(results))
        return written + [path]
    if args.quick:
        args.tasks, args.methods, args.seeds, args.etas, args.episodes_scale = (
            ["cliff", "fl4"], ["matched+shrink", "judged", "q-epsilon"], 4, [0.1, 0.5], 0.1)
    figures = args.figures or args.out
    os.makedirs(args.out, exist_ok=True)
    os.makedirs(figures, exist_ok=True)
    results = {}
    for task in args.tasks:
        mdp, starts_p, episodes, max_steps = load_task(task)
        episodes = max(1, int(episodes * args.episodes_scale))
        runs = {}
        for method in args.methods:
            r = run_method(mdp, starts_p, method, args.etas, args.seeds, episodes, max_steps, args.segment, seed=0,
                           epsilon=args.epsilon)
            runs[method] = r
            print(f"{task:6s} {method:15s} optimal {np.mean(r['optimal']):.3f} within10% {np.mean(r['close']):.3f} "
                  f"({r['backend']}, {r['seconds']:.1f} s)", flush=True)
        results[task] = dict(episodes=episodes, max_steps=max_steps, runs=runs, summary=summarise(runs, args.etas))
        written.append(plot_curves(task, runs, figures))
    path = os.path.join(args.out, "results.json")
    with open(path, "w") as fh:
        json.dump(dict(args=vars(args), gamma=GAMMA, results=results), fh)
    written.append(path)
    path = os.path.join(args.out, "tables.md")
    with open(path, "w") as fh:
        fh.write(markdown_tables(results))
    return written + [path]


if __name__ == "__main__":
    print("wrote:\n" + "\n".join("  " + p for p in main()))
