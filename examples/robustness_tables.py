"""Tables and a figure from one or more robustness-study results files (examples/robustness_study.py).

Runs of the study with the same graphs, rates, starts, seeds and episodes can be merged: a method
present in several files is taken from the last one. The study is reproducible across invocations
(same seeds, same graph -> the same runs), so a new configuration can be run alone and merged with
an earlier full run instead of re-running every method.

    python examples/robustness_tables.py docs/results/robustness_full.json outputs/robustness_full/results.json \\
        --json docs/results/robustness_full.json --figure docs/img/results_robustness_judged.png

Writes the merged JSON (``--json``), the markdown tables (``--out``, default
outputs/robustness_tables.md) and P(optimal) against eta for every method (``--figure``), and says so.
"""

from __future__ import annotations

import argparse
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

NAMES = {"paper": "QiRL `paper`", "paper+cap": "QiRL `paper+cap`", "matched": "QiRL `matched`",
         "matched+shrink": "QiRL `matched+shrink`", "matched-soft": "QiRL `matched-soft`", "judged": "QiRL `judged`",
         "judged-fast": "QiRL `judged-fast`", "judged-action": "QiRL `judged-action`",
         "judged-action-fast": "QiRL `judged-action-fast`", "td-egreedy": "TD(0) epsilon-greedy",
         "td-boltzmann": "TD(0) Boltzmann", "q-egreedy": "Q-learning epsilon-greedy", "q-boltzmann": "Q-learning Boltzmann"}
SAME = ("graphs", "seeds", "episodes", "etas", "starts", "epsilon", "temperature", "max_episode_steps")


def merge(paths: list[str]) -> dict:
    """The methods of every file (later files win), each tagged with the file it came from."""
    merged = None
    for path in paths:
        with open(path) as fh:
            res = json.load(fh)
        if merged is None:
            merged = {"config": {k: res["config"][k] for k in SAME}, "seconds": {}, "methods": {}}
        for k in SAME:
            if res["config"][k] != merged["config"][k]:
                raise ValueError(f"{path}: config[{k!r}] = {res['config'][k]!r} differs from the first file's "
                                 f"{merged['config'][k]!r}; only runs of the same study can be merged")
        seconds = res["config"].get("seconds", res.get("seconds"))
        merged["seconds"].update(seconds if isinstance(seconds, dict) else {path: seconds})
        for m, entry in res["methods"].items():
            merged["methods"][m] = dict(entry, source=entry.get("source", path))
    order = [m for m in NAMES if m in merged["methods"]] + [m for m in merged["methods"] if m not in NAMES]
    merged["methods"] = {m: merged["methods"][m] for m in order}
    return merged


def tables(merged: dict) -> str:
    methods, etas = merged["methods"], merged["config"]["etas"]
    name = lambda m: NAMES.get(m, m)  # noqa: E731
    ci = lambda d: f"{d['p_optimal']:.3f} [{d['p_optimal_ci'][0]:.3f}, {d['p_optimal_ci'][1]:.3f}]"  # noqa: E731
    out = ["| method | P(optimal) [95 % CI] | settle IQM [95 % CI] | never | P(optimal) on markov58 | early/short | late/short |",
           "|---|---|---|---|---|---|---|"]
    for m, e in methods.items():
        o = e["overall"]
        out.append(f"| {name(m)} | {ci(o)} | {o['settle_iqm']:.0f} [{o['settle_iqm_ci'][0]:.0f}, {o['settle_iqm_ci'][1]:.0f}] | "
                   f"{o['never_settle']:.3f} | {o['p_optimal_markov58']:.3f} | {e['early_steps_ratio']:.2f} | "
                   f"{e['late_steps_ratio']:.2f} |")
    out += ["", "| method | " + " | ".join(f"{e:g}" for e in etas) + " | lowest [95 % CI] |",
            "|---|" + "---|" * (len(etas) + 1)]
    for m, e in methods.items():
        by = e["by_eta"]
        worst = min(etas, key=lambda x: by[str(x)]["p_optimal"])
        out.append(f"| {name(m)} | " + " | ".join(f"{by[str(x)]['p_optimal']:.3f}" for x in etas)
                   + f" | {ci(by[str(worst)])} at {worst:g} |")
    starts = list(next(iter(methods.values()))["by_start"])
    out += ["", "| method | " + " | ".join(starts) + " |", "|---|" + "---|" * len(starts)]
    for m, e in methods.items():
        out.append(f"| {name(m)} | " + " | ".join(f"{e['by_start'][s]['p_optimal']:.3f}" for s in starts) + " |")
    return "\n".join(out) + "\n"


def figure(merged: dict, path: str) -> None:
    etas = merged["config"]["etas"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    colours = plt.get_cmap("tab20").colors
    for i, (m, e) in enumerate(merged["methods"].items()):
        p = [e["by_eta"][str(x)]["p_optimal"] for x in etas]
        lo = [e["by_eta"][str(x)]["p_optimal_ci"][0] for x in etas]
        hi = [e["by_eta"][str(x)]["p_optimal_ci"][1] for x in etas]
        style = dict(color=colours[i % 20], ls="-" if m[:2] not in ("td", "q-") else "--", marker="o", ms=3, label=m)
        for ax in axes:
            ax.plot(etas, p, **style)
            ax.fill_between(etas, lo, hi, color=style["color"], alpha=0.2, lw=0)
    axes[0].set(xlabel="learning rate eta", ylabel="P(greedy path is shortest) after the last episode", ylim=(-0.02, 1.02),
                title="all methods")
    axes[1].set(xlabel="learning rate eta", ylim=(0.85, 1.002), title="zoom: 0.85-1 (bands: Wilson 95 %)")
    axes[1].legend(fontsize=7, ncol=2, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", nargs="+", help="results.json files of examples/robustness_study.py, merged in order")
    ap.add_argument("--out", default=os.path.join("outputs", "robustness_tables.md"),
                    help="the markdown tables (default outputs/robustness_tables.md)")
    ap.add_argument("--json", metavar="PATH", help="also write the merged results here")
    ap.add_argument("--figure", metavar="PNG", help="also draw P(optimal) against eta here")
    args = ap.parse_args()
    merged = merge(args.results)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as fh:
        fh.write(tables(merged))
    print(f"wrote {args.out}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(merged, fh, indent=1)
        print(f"wrote {args.json}")
    if args.figure:
        figure(merged, args.figure)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
