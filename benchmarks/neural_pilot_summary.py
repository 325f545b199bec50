"""Tables and learning curves of benchmarks/neural_corridor_pilot.py's JSON-lines results.

Per (task, frames, method): the greedy success of each seed, its mean and IQM with 95 % bootstrap
CIs over seeds, the seeds at >= ``--target``, the sampled success, the greedy collisions and the
training seconds. Where the runs have a ``curve`` (``--eval-every``): the first checkpoint at which
each seed's greedy success reaches the target, the first at which the mean over seeds does, the
mean greedy success over the checkpoints and the end (area under the curve), and a
plot of the mean greedy success over seeds (bootstrap band) against frames, one line per method
and one panel per task.

    python benchmarks/neural_pilot_summary.py docs/results/neural_corridor_room3_es_scaled_2e6.jsonl \
        outputs/npilot2/room3_2e6_ppo.jsonl --plot outputs/npilot2/room3_2e6_curves.png
"""

from __future__ import annotations

import argparse
import json
import os
from collections import defaultdict

import numpy as np

from qirl_torch.evaluation import iqm_ci, mean_ci


def load(paths: list[str]) -> dict:
    """``{(task, frames, method, setting): [row, ...]}`` sorted by seed (``setting``: the method's
    hyperparameters, the reward scale and, where not 1, the sensor-noise factor, as text); a seed
    seen twice keeps its last row."""
    groups = defaultdict(dict)
    for path in paths:
        if not os.path.isfile(path):
            raise ValueError(f"no results file {path!r}")
        with open(path) as f:
            for n, line in enumerate(f, 1):
                if line.strip():
                    try:
                        row = json.loads(line)
                    except json.JSONDecodeError as e:
                        raise ValueError(f"{path}:{n} is not a JSON row of neural_corridor_pilot.py ({e})") from None
                    missing = [k for k in ("task", "frames", "method", "seed") if k not in row]
                    if missing:
                        raise ValueError(f"{path}:{n} lacks {missing}: not a row of neural_corridor_pilot.py")
                    setting = ", ".join(f"{k} {v:g}" for k, v in sorted(row.get("setting", {}).items()))
                    setting += f", reward x{row.get('reward_scale', 1.0):g}"
                    if row.get("noise", 1.0) != 1.0:  # a robustness row: its own group
                        setting += f", noise x{row['noise']:g}"
                    groups[(row["task"], row["frames"], row["method"], setting)][row["seed"]] = row
    return {key: [rows[s] for s in sorted(rows)] for key, rows in sorted(groups.items())}


def select(groups: dict, tasks: str | None = None, methods: str | None = None,
           setting: str | list[str] | None = None) -> dict:
    """The groups of ``load`` whose task and method are in the comma lists ``tasks`` and ``methods``
    and whose setting text contains ``setting`` (a list: any one of its substrings; each None: no filter).
    Settings are matched by substring, not split on commas, because their text has commas."""
    task_set = None if tasks is None else set(tasks.split(","))
    method_set = None if methods is None else set(methods.split(","))
    wanted = [setting] if isinstance(setting, str) else setting
    return {(task, frames, method, text): rows for (task, frames, method, text), rows in groups.items()
            if (task_set is None or task in task_set) and (method_set is None or method in method_set)
            and (wanted is None or any(w in text for w in wanted))}


def first_at(curve: list, target: float) -> int | None:
    """Frames of the first checkpoint whose greedy success is >= ``target`` (None: never)."""
    return next((frames for frames, success, _ in curve if success >= target), None)


def curve_area(row: dict) -> float:
    """Mean greedy success over a run's checkpoints and its final evaluation (the area under the
    learning curve, per checkpoint): high for a run that learns early and keeps it."""
    return float(np.mean([success for _, success, _ in row["curve"]] + [row["success"]]))


def mean_curve(curves: list) -> tuple[np.ndarray, np.ndarray]:
    """Checkpoint frames ``[n]`` and the greedy success ``[seeds, n]`` of runs with curves (cut to
    the shortest)."""
    n = min(len(c) for c in curves)
    return np.array([row[0] for row in curves[0][:n]]), np.array([[c[i][1] for i in range(n)] for c in curves])


def table(groups: dict, target: float) -> str:
    head = ("| task | frames | method (setting) | seeds | greedy success per seed | mean [95 % CI] | IQM [95 % CI] | "
            f"seeds >= {target} | first checkpoint >= {target}, per seed | mean over seeds first >= {target} | "
            "mean over checkpoints and end | "
            "sampled success | greedy collisions | training s |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for (task, frames, method, setting), rows in groups.items():
        g = np.array([r["success"] for r in rows])
        m, iq = mean_ci(g), iqm_ci(g)
        curves = [r.get("curve") for r in rows]
        first = ", ".join("-" if c is None else (f"{f:.1e}" if (f := first_at(c, target)) else "never")
                          for c in curves) if any(c is not None for c in curves) else "-"
        mean_first = area = "-"
        if all(c is not None for c in curves):
            area = f"{np.mean([curve_area(r) for r in rows]):.2f}"
            x, y = mean_curve(curves)
            hit = np.nonzero(y.mean(0) >= target)[0]
            mean_first = f"{x[hit[0]]:.1e}" if hit.size else "never"
        t = [r["train_s"] for r in rows]
        lines.append(f"| {task} | {frames:.0e} | {method} ({setting}) | {','.join(str(r['seed']) for r in rows)} | "
                     f"{', '.join(f'{x:.2f}' for x in g)} | {m[0]:.2f} [{m[1]:.2f}, {m[2]:.2f}] | "
                     f"{iq[0]:.2f} [{iq[1]:.2f}, {iq[2]:.2f}] | {int((g >= target).sum())}/{len(g)} | {first} | "
                     f"{mean_first} | {area} | "
                     f"{np.mean([r['sampled_success'] for r in rows]):.2f} | {np.mean([r['collision'] for r in rows]):.2f} | "
                     f"{min(t):.0f}-{max(t):.0f} |")
    return "\n".join(lines)


def plot(groups: dict, path: str, target: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({task for task, *_ in groups})
    colours = {}  # one colour per (method, setting) in every panel
    for _, _, method, setting in groups:
        colours.setdefault((method, setting), f"C{len(colours)}")
    fig, axes = plt.subplots(1, len(tasks), figsize=(7 * len(tasks), 5.5), squeeze=False)
    for ax, name in zip(axes[0], tasks):  # one panel per task
        for (task, frames, method, setting), rows in groups.items():
            curves = [r["curve"] for r in rows if r.get("curve")]
            if task != name or not curves:
                continue
            x, y = mean_curve(curves)  # y: [seeds, checkpoints]
            band = np.array([mean_ci(y[:, i])[1:] for i in range(len(x))])
            c = colours[(method, setting)]
            label = f"{method} ({setting}; {frames:.0e} frames; {len(curves)} seeds)"
            ax.plot(x, y.mean(0), color=c, label=label)
            ax.fill_between(x, band[:, 0], band[:, 1], color=c, alpha=0.2)
        ax.axhline(target, color="grey", ls=":", lw=1)
        ax.set_xlabel("training frames")
        ax.set_ylabel("greedy success from the start")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), fontsize=8)  # below the axes
        ax.set_title(f"{name}: mean over seeds, 95 % bootstrap band")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("files", nargs="+", help="JSON-lines files of neural_corridor_pilot.py")
    p.add_argument("--target", type=float, default=0.9, help="greedy success target (default 0.9)")
    p.add_argument("--tasks", default=None, help="comma list: only these tasks (default: all in the files)")
    p.add_argument("--methods", default=None, help="comma list: only these methods (default: all in the files)")
    p.add_argument("--setting", default=None, action="append",
                   help="only the settings whose text contains this, e.g. 'entropy 0.03'; repeat it to keep "
                        "the settings that contain any of them (default: all)")
    p.add_argument("--plot", default=None, help="PNG of the learning curves (runs with --eval-every only)")
    a = p.parse_args(argv)
    try:
        rows = load(a.files)
    except ValueError as e:
        p.error(str(e))
    groups = select(rows, a.tasks, a.methods, a.setting)
    if not groups:
        raise SystemExit(f"no rows in {a.files} match --tasks {a.tasks} --methods {a.methods} --setting {a.setting}")
    print(table(groups, a.target))
    if a.plot:
        plot(groups, a.plot, a.target)


if __name__ == "__main__":
    main()
