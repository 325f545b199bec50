"""The 58-state Markovian state-transition example of Sec. IV-B (Fig. 2), as a documented reconstruction.

The paper's Fig. 2 graph is not in its text. ``data/markov58_edges.csv`` holds a reconstruction
with the properties the text states (58 states, deterministic transitions, start states S1, S15,
S19, S24, goal S38, some states unreachable from a start) plus those a learning benchmark needs
(1..4 actions per state, the goal reachable from every state reachable from a start, start
distances of different lengths, paths of many lengths). It was drawn once by
:func:`qirl_envs.random_graphs.random_chain_edges` with seed :data:`MARKOV58_SEED`; the file, not
the generator, is the reference (see docs/markov58-graph.md).

States S1..S58 have indices 0..57 (index = number - 1). Rewards (Sec. IV-B): -1 per transition,
+100 on entering S38 (instead of the -1); S38 is terminal and has no actions.

Edge-list files (:func:`load_edge_list`): ``#`` comment lines, a header ``source,action,target``,
then one integer row per edge; the actions of a state are 0..n_s - 1.

``python -m qirl_envs.markov58 --write-csv PATH`` regenerates the file; ``--draw PNG`` draws it.
"""

from __future__ import annotations

import csv
import os
from importlib import resources
from pathlib import Path

import torch

from .random_graphs import chain_mdp_from_edges, random_chain_edges
from .tabular import TabularMDP

MARKOV58_NUM_STATES = 58
#: Start states S1, S15, S19, S24 (0-based indices).
MARKOV58_STARTS = (0, 14, 18, 23)
#: Goal state S38 (0-based index).
MARKOV58_GOAL = 37
#: Seed given to :func:`random_chain_edges` to draw the stored reconstruction.
MARKOV58_SEED = 2012

EDGE_HEADER = ("source", "action", "target")


def markov58_path() -> Path:
    """Path of the packaged edge list ``data/markov58_edges.csv``."""
    return Path(str(resources.files("qirl_envs").joinpath("data", "markov58_edges.csv")))


def load_edge_list(path, one_based: bool = False) -> list[tuple[int, int, int]]:
    """Read an edge-list CSV file: ``[(source, action, target), ...]`` as 0-based state indices.

    Args:
        path: the file. ``#`` lines and blank lines are skipped; the first other line must be the
            header ``source,action,target``; every following line holds three integers.
        one_based: the file numbers states from 1 (as S1..S58 in the paper); they are shifted to 0.

    Raises:
        FileNotFoundError naming the file; ValueError naming the file and line for a bad header,
        a row without exactly three integers, a state or action out of range, or a repeated
        (source, action) pair.
    """
    path = Path(os.fspath(path))
    if not path.is_file():
        raise FileNotFoundError(f"edge-list file not found: {path}")
    lowest = 1 if one_based else 0
    edges: list[tuple[int, int, int]] = []
    seen: dict[tuple[int, int], int] = {}
    header_seen = False
    with path.open(newline="") as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            fields = [x.strip() for x in next(csv.reader([text]))]
            if not header_seen:
                if tuple(fields) != EDGE_HEADER:
                    raise ValueError(f"{path}:{lineno}: expected the header 'source,action,target', got {text!r}")
                header_seen = True
                continue
            if len(fields) != 3:
                raise ValueError(f"{path}:{lineno}: expected 3 fields (source,action,target), got {len(fields)}: {text!r}")
            try:
                s, a, t = (int(x) for x in fields)
            except ValueError:
                raise ValueError(f"{path}:{lineno}: fields must be integers, got {text!r}") from None
            if s < lowest or t < lowest:
                raise ValueError(f"{path}:{lineno}: state numbers must be >= {lowest}, got {text!r}")
            if a < 0:
                raise ValueError(f"{path}:{lineno}: actions must be >= 0, got {text!r}")
            s, t = s - lowest, t - lowest
            if (s, a) in seen:
                raise ValueError(f"{path}:{lineno}: repeats (source, action) = {fields[0]},{a} of line {seen[(s, a)]}")
            seen[(s, a)] = lineno
            edges.append((s, a, t))
    if not header_seen:
        raise ValueError(f"{path}: no header 'source,action,target' (empty file?)")
    return edges


def load_markov58(device=None, dtype: torch.dtype = torch.float32) -> TabularMDP:
    """The reconstructed 58-state graph of Sec. IV-B as a deterministic :class:`TabularMDP`.

    Shapes: ``next_state [58, 4, 1]``, ``action_mask [58, 4]`` (n_s valid actions in state s),
    ``terminal [58]`` (only S38). Rewards -1 per transition, +100 on entering S38.
    """
    edges = load_edge_list(markov58_path(), one_based=True)
    return chain_mdp_from_edges(MARKOV58_NUM_STATES, edges, MARKOV58_GOAL, device=device, dtype=dtype)


def generate_markov58_edges() -> list[tuple[int, int, int]]:
    """Re-draw the reconstruction from its seed (the stored file is the reference)."""
    return random_chain_edges(MARKOV58_NUM_STATES, MARKOV58_SEED, MARKOV58_STARTS, MARKOV58_GOAL)


def write_markov58_csv(path) -> None:
    """Write :func:`generate_markov58_edges` with its provenance header (1-based state numbers)."""
    from .tabular import shortest_path_lengths

    edges = generate_markov58_edges()
    mdp = chain_mdp_from_edges(MARKOV58_NUM_STATES, edges, MARKOV58_GOAL)
    lengths = shortest_path_lengths(mdp, list(MARKOV58_STARTS)).tolist()
    header = [
        "Reconstruction of the 58-state Markovian state-transition graph of Dong, Chen, Chu, Tarn,",
        "IEEE/ASME Trans. Mechatronics 2012, Sec. IV-B, Fig. 2. The figure's graph is not in the",
        "paper's text: this is NOT the original graph, only one with the properties the text states.",
        "Built by qirl_envs.random_graphs.random_chain_edges(num_states=58, seed=2012,",
        "starts=(0, 14, 18, 23), goal=37) with its default constraints (qirl-torch 0.1.0); see",
        "docs/markov58-graph.md. This file is the reference; the generator may change.",
        "States are numbered 1..58 as in the paper (S1..S58; index = number - 1). Actions of a state",
        "are 0..n_s-1. Deterministic. Goal S38: terminal, no actions. Rewards (not stored): -1 per",
        "transition, +100 on entering S38 instead of the -1.",
        "shortest_path_lengths: " + ", ".join(f"S{s + 1}={d}" for s, d in zip(MARKOV58_STARTS, lengths)),
    ]
    with Path(path).open("w", newline="") as f:
        for line in header:
            f.write(f"# {line}\n")
        f.write(",".join(EDGE_HEADER) + "\n")
        for s, a, t in edges:
            f.write(f"{s + 1},{a},{t + 1}\n")


def draw_markov58(path, mdp: TabularMDP | None = None) -> None:
    """Draw the graph with matplotlib (columns = distance to the goal; shortest paths highlighted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch

    from .tabular import deterministic_successors, greedy_policy, greedy_path, reachable_states, shortest_path_lengths, value_iteration

    mdp = load_markov58() if mdp is None else mdp
    S = mdp.num_states
    dist = shortest_path_lengths(mdp).tolist()
    succ = deterministic_successors(mdp).tolist()
    from_any = torch.zeros(S, dtype=torch.bool)
    for s0 in MARKOV58_STARTS:
        from_any |= reachable_states(mdp, s0).cpu()
    levels: dict[int, list[int]] = {}
    for s in range(S):
        levels.setdefault(dist[s], []).append(s)
    top = max(levels)
    pos = {}
    for d, members in levels.items():
        members.sort(key=lambda s: (not from_any[s], s))
        for i, s in enumerate(members):
            pos[s] = (top - d, (len(members) - 1) / 2 - i)
    _, Q = value_iteration(mdp, 0.99)
    policy = greedy_policy(Q)
    on_path = set()
    for s0 in MARKOV58_STARTS:
        states, _ = greedy_path(mdp, policy, s0, S)
        states = states.tolist()
        on_path |= set(zip(states[:-1], states[1:]))

    fig, ax = plt.subplots(figsize=(17, 8.5))
    for s in range(S):
        for t in succ[s]:
            if t < 0:
                continue
            best = (s, t) in on_path
            (x0, y0), (x1, y1) = pos[s], pos[t]
            rad = 0.25 if x1 <= x0 else 0.08
            ax.add_patch(FancyArrowPatch(
                (x0, y0), (x1, y1), arrowstyle="-|>", mutation_scale=9 if not best else 12,
                connectionstyle=f"arc3,rad={rad}", shrinkA=11, shrinkB=11,
                color="#c0392b" if best else ("#7f8c8d" if from_any[s] else "#d5d8dc"),
                lw=2.0 if best else 0.7, alpha=1.0 if best else 0.8, zorder=3 if best else 1,
            ))
    for s in range(S):
        if s == MARKOV58_GOAL:
            color = "#f1c40f"
        elif s in MARKOV58_STARTS:
            color = "#2ecc71"
        elif from_any[s]:
            color = "#aed6f1"
        else:
            color = "#e5e7e9"
        x, y = pos[s]
        ax.scatter([x], [y], s=520, c=color, edgecolors="black", linewidths=0.8, zorder=4)
        ax.text(x, y, f"S{s + 1}", ha="center", va="center", fontsize=8, zorder=5)
    ax.set_xticks(range(top + 1), [str(top - i) for i in range(top + 1)])
    ax.set_xlabel("shortest distance to the goal S38 (transitions)")
    ax.set_yticks([])
    for side in ("left", "right", "top"):
        ax.spines[side].set_visible(False)
    ax.set_title(
        "Reconstructed 58-state graph (Sec. IV-B): starts S1, S15, S19, S24 (green), goal S38 (yellow), "
        "states no start reaches (grey); red: optimal paths", fontsize=11,
    )
    ax.set_xlim(-0.6, top + 0.6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":  # pragma: no cover
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write-csv", metavar="PATH")
    parser.add_argument("--draw", metavar="PNG")
    args = parser.parse_args()
    if args.write_csv:
        write_markov58_csv(args.write_csv)
    if args.draw:
        draw_markov58(args.draw)
