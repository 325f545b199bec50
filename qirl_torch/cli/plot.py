"""``qirl plot``: learning curves from saved metrics, several runs overlaid."""

from __future__ import annotations

import argparse
import json
import os
import time

from .common import UsageError

DESCRIPTION = """\
Draw the metrics that `qirl train` and `qirl sweep` logged (RUN_DIR/metrics, TorchRL CSV files):
one panel per metric, one line per run (and per configuration of a sweep), with a legend.

Examples:
  qirl plot outputs/markov58-judged-action-20261217-010203
  qirl plot outputs/markov58-*/ --metrics return,greedy_optimal --out outputs/compare.png
"""

#: metrics drawn by default, in this order, where present
DEFAULT_METRICS = ("return", "success", "episode_steps", "greedy_value", "greedy_optimal", "collision_rate")
LABELS = {"return": "episode return (last 10 episodes)", "success": "success (last 10 episodes)",
          "episode_steps": "steps per episode (last 10)", "greedy_value": "greedy value at the start (exact)",
          "greedy_optimal": "fraction of learners with an optimal greedy policy", "episodes": "episodes done",
          "collision_rate": "collisions per episode", "finished": "fraction of learners finished"}


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="figures from saved metrics, several runs overlaid",
                       description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run directories written by qirl train or qirl sweep")
    p.add_argument("--metrics", default=None, metavar="M[,M...]",
                   help=f"metrics to draw (default those of {', '.join(DEFAULT_METRICS)} that the runs have; "
                        f"also: episodes, finished)")
    p.add_argument("--out", default=None, metavar="PNG",
                   help="where to save (default: RUN_DIR/figures/curves.png for one run, "
                        "outputs/plots/overlay-<timestamp>.png for several)")
    p.add_argument("--labels", default=None, metavar="L[,L...]", help="legend labels, one per run (default: run names)")
    p.set_defaults(func=main)


def _label(path: str) -> str:
    try:
        with open(os.path.join(path, "config.json")) as fh:
            cfg = json.load(fh)["config"]
        name = os.path.basename(os.path.normpath(path))
        return f"{cfg.get('config', cfg.get('configs', ''))} on {cfg.get('env', '?')} ({name})"
    except (OSError, ValueError, KeyError):
        return os.path.basename(os.path.normpath(path))


def _kind(path: str) -> str:
    try:
        with open(os.path.join(path, "config.json")) as fh:
            return json.load(fh)["config"].get("kind", "tabular")
    except (OSError, ValueError, KeyError):
        return "tabular"


def plot_runs(paths, out: str, metrics=None, labels=None) -> str:
    """Draw the runs' CSV metrics into ``out`` (PNG); returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..run_dir import read_scalars

    data = []
    for i, path in enumerate(paths):
        if not os.path.isdir(path):
            raise UsageError(f"run directory {path!r} does not exist")
        scalars = read_scalars(path)
        if not scalars:
            raise UsageError(f"{path!r} has no CSV metrics under metrics/ (a `qirl reproduce` run keeps its "
                             "figures in figures/ already)")
        label = labels[i] if labels else _label(path)
        for exp, series in scalars.items():
            data.append((label if len(scalars) == 1 else f"{label}: {exp}", series))
    present = {m for _, s in data for m in s}
    if metrics is None:
        metrics = [m for m in DEFAULT_METRICS if m in present] or sorted(present)
    missing = [m for m in metrics if m not in present]
    if missing:
        raise UsageError(f"--metrics: {', '.join(missing)} not logged by these runs; they have {', '.join(sorted(present))}")
    kinds = {_kind(p) for p in paths}
    xlabel = " / ".join(sorted({"nav": "robot-steps per learner", "sweep": "episode"}.get(k, "lockstep steps")
                                for k in kinds))
    n = len(metrics)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False)
    for ax, m in zip(axes.flat, metrics):
        for label, series in data:
            if m in series:
                ax.plot(*series[m], label=label, lw=1.4)
        ax.set(xlabel=xlabel, ylabel=LABELS.get(m, m), title=m)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(args) -> int:
    metrics = [m.strip() for m in args.metrics.split(",")] if args.metrics else None
    labels = [m.strip() for m in args.labels.split(",")] if args.labels else None
    if labels and len(labels) != len(args.runs):
        raise UsageError(f"--labels: {len(labels)} labels for {len(args.runs)} runs")
    out = args.out
    if out is None:
        out = (os.path.join(args.runs[0], "figures", "curves.png") if len(args.runs) == 1
               else os.path.join("outputs", "plots", f"overlay-{time.strftime('%Y%m%d-%H%M%S')}.png"))
    path = plot_runs(args.runs, out, metrics, labels)
    print(f"wrote {os.path.normpath(path)}")
    return 0
