"""The CartPole probe tables of docs/neural_record.md ("The tied settings on seeds 1000-1009, and amplitude-PPO's rate
between 4e-4 and 7e-4"), from the committed rows of examples/neural_cartpole.py under docs/results/.

Per (method, rate, entropy) on the chosen seeds: the mean and IQM of the final 100-episode greedy return with 95 %
bootstrap CIs over seeds, seeds >= 475, the mean of each run's last 10 curve points (the last 10^5 frames) with its CI,
the seeds whose 20-episode curve ever reached 475, the median frames of the first curve point >= 475 and the training
seconds per run. Usage: ``python benchmarks/neural_cartpole_probes.py`` (reads only; prints markdown rows).
"""
import os
import sys

import numpy as np

from qirl_torch.evaluation import iqm_ci, mean_ci

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "examples"))
from neural_cartpole import FINAL_SEEDS, ROBUST_SEEDS, SOLVED, _fmt, load as load_runs  # noqa: E402

RESULTS = os.path.join(ROOT, "docs", "results")
FILES = ("neural_study_cartpole_3e5.jsonl", "neural_study_cartpole_3e5_robust.jsonl",
         "neural_study_cartpole_3e5_search.jsonl", "neural_study_cartpole_3e5_tied.jsonl",
         "neural_study_cartpole_3e5_amp_lr_sweep.jsonl")


def load() -> list[dict]:
    """The rows of every file of FILES (the example's reader: a line that is not JSON is refused by number)."""
    return [r for name in FILES for r in load_runs(os.path.join(RESULTS, name))]


def select(rows, method: str, lr: float, ent: float, seeds) -> list[dict]:
    """One run per seed of ``method`` at the effective rate ``lr`` (setting lr x lr scale) and entropy ``ent``."""
    out = {}
    for r in rows:
        if (r["method"] == method and r["frames"] == 300_000 and r["seed"] in seeds and r["stage"] != "search"
                and abs(r["setting"]["lr"] * r["lr_scale"] - lr) < 1e-12 and r["setting"].get("ent") == ent):
            out.setdefault(r["seed"], r)  # the first row of a seed (a rerun check repeats seed 1000)
    return [out[s] for s in sorted(out)]


def row(label: str, runs: list[dict]) -> str:
    final = [r["final_return"] for r in runs]
    last10 = [float(np.mean([c["eval_return"] for c in r["curve"][-10:]])) for r in runs]
    ever = sum(max(c["eval_return"] for c in r["curve"]) >= SOLVED for r in runs)
    solved = [r["solved_at_frames"] for r in runs if r["solved_at_frames"] is not None]
    m, i, last = mean_ci(final), iqm_ci(final), mean_ci(last10)
    train = [r["train_s"] for r in runs]
    return (f"| {label} | {runs[0]['seed']}-{runs[-1]['seed']} | {_fmt(m)} | {_fmt(i)} | "
            f"{sum(x >= SOLVED for x in final)}/{len(runs)} | {_fmt(last)} | {ever}/{len(runs)} | "
            f"{int(np.median(solved)) if solved else 'never'} (n={len(solved)}) | {min(train):.0f}-{max(train):.0f} |"
            f"  per seed: {', '.join(f'{x:.1f}' for x in final)}")


def main() -> None:
    rows = load()
    print("| method, lr, entropy | seeds | mean return | IQM | seeds >= 475 | last 10 curve points | reached 475 "
          "| first >= 475 (median frames) | train s/run |")
    print("the tied settings and the choices, seeds 1000-1009:")
    for method, lr, ent in [("amp-ppo", 2e-3, 0.0), ("amp-ppo", 5e-4, 0.0), ("amp-ppo", 2e-3, 0.01),
                            ("amp-ppo", 5e-4, 0.01), ("ppo", 2e-3, 0.01), ("ppo", 5e-4, 0.01), ("ppo", 2e-3, 0.0),
                            ("ppo", 5e-4, 0.0)]:
        runs = select(rows, method, lr, ent, FINAL_SEEDS)
        if runs:
            print(row(f"{method}, {lr:g}, {ent:g}", runs))
    print("amplitude-PPO by rate, seeds 1000-1004:")
    for ent, rates in [(0.01, (1.5e-4, 4e-4, 5e-4, 5.5e-4, 6e-4, 7e-4, 1.5e-3, 2e-3)), (0.0, (5e-4, 6e-4, 2e-3, 6e-3))]:
        for lr in rates:
            runs = select(rows, "amp-ppo", lr, ent, ROBUST_SEEDS)
            if runs:
                print(row(f"amp-ppo, {lr:g}, {ent:g}", runs))


if __name__ == "__main__":
    main()
