"""Tables (Markdown) and learning curves (PNG) from ``benchmarks/neural_study.py``'s results file.

Writes ``<results dir>/tables.md`` and ``<results dir>/cartpole_curves.png`` and says so.
"""

from __future__ import annotations

import os

import numpy as np

from qirl_torch.evaluation import iqm_ci, mean_ci

SOLVED = 475.0


def _fmt(ci: tuple[float, float, float], digits: int = 1) -> str:
    return f"{ci[0]:.{digits}f} [{ci[1]:.{digits}f}, {ci[2]:.{digits}f}]"


def _setting(s: dict) -> str:
    return ", ".join(f"{k} {v:g}" for k, v in s.items())


def _group(rows, stage):
    groups: dict = {}
    for r in rows:
        if r["stage"] == stage:
            groups.setdefault((r["method"], _setting(r["setting"]), r["lr_scale"]), []).append(r)
    return groups


def table(rows, stage: str) -> str:
    lines = ["| method | setting | lr x | seeds | mean return | IQM return | seeds >= 475 | frames to 475 (median, solved seeds) | train s/run |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (method, setting, scale), rs in sorted(_group(rows, stage).items()):
        ret = np.array([r["final_return"] for r in rs])
        solved = [r["solved_at_frames"] for r in rs if r["solved_at_frames"] is not None]
        frames = f"{int(np.median(solved))} (n={len(solved)})" if solved else "-"
        lines.append(f"| {method} | {setting} | {scale:g} | {len(rs)} | {_fmt(mean_ci(ret))} | {_fmt(iqm_ci(ret))} | "
                     f"{int((ret >= SOLVED).sum())}/{len(rs)} | {frames} | {np.mean([r['train_s'] for r in rs]):.0f} |")
    return "\n".join(lines)


def curves(rows, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for (method, setting, scale), rs in sorted(_group(rows, "final").items()):
        frames = [c["frames"] for c in rs[0]["curve"]]
        n = min(len(r["curve"]) for r in rs)
        y = np.array([[c["eval_return"] for c in r["curve"][:n]] for r in rs])
        lo, hi = np.percentile(y, [25, 75], axis=0)
        ax.plot(frames[:n], y.mean(0), label=f"{method} ({setting}; {len(rs)} seeds)")
        ax.fill_between(frames[:n], lo, hi, alpha=0.2)
    ax.axhline(SOLVED, color="k", lw=0.8, ls="--", label="475")
    ax.set_xlabel("frames")
    ax.set_ylabel("greedy return (20 episodes)")
    ax.set_title("CartPole-v1: mean over seeds, band = interquartile range")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(rows: list[dict], results_path: str) -> None:
    out_dir = os.path.dirname(results_path) or "."
    parts = []
    for stage in ("search", "final", "robust"):
        if any(r["stage"] == stage for r in rows):
            parts.append(f"### {stage}\n\n{table(rows, stage)}\n")
    md = os.path.join(out_dir, "tables.md")
    with open(md, "w") as f:
        f.write("\n".join(parts))
    written = [md]
    if any(r["stage"] == "final" for r in rows):
        png = os.path.join(out_dir, "cartpole_curves.png")
        curves(rows, png)
        written.append(png)
    print("\n".join(parts))
    print("wrote " + ", ".join(written))
