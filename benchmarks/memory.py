"""Peak memory of the learner vs B on the 58-state chain (bytes per learner; linear in B?).

Peak resident memory is measured in a fresh subprocess per B (ru_maxrss), minus the same process
with B = 1 (fixed overhead: Python, torch, the MDP). The tables of one QiRL learner: amplitudes
S * A * 8 bytes (complex64) + values S * 4 + per-episode records E * (8 + 4 + 1) + per-learner state.

    python benchmarks/memory.py [--batches 1024 4096 16384 65536] [--episodes 100] [--json out.json]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(__file__))
from _common import add_row, finish, load  # noqa: E402

CHILD = r"""
import resource, sys, torch
from qirl_envs import load_markov58
from qirl_torch import Hyperparameters, QiRL, TabularLearner
B, E, backend = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
mdp = load_markov58()
learner = TabularLearner(mdp, QiRL(), Hyperparameters.create(B, seed=torch.arange(B)), E, 1000, backend=backend)
learner.run(max_steps=10)
tables = sum(t.numel() * t.element_size() for t in learner.tables.values())
state = sum(t.numel() * t.element_size() for t in learner.state.values())
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, tables, state)
"""


def measure(batch, episodes, backend):
    out = subprocess.run([sys.executable, "-c", CHILD, str(batch), str(episodes), backend], capture_output=True,
                         text=True, check=True).stdout.split()
    return tuple(int(x) for x in out)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1024, 4096, 16384, 65536])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--backend", default="fused")
    p.add_argument("--json")
    args = p.parse_args(argv)
    base, _, _ = measure(1, args.episodes, args.backend)
    rows = []
    for b in args.batches:
        peak, tables, state = measure(b, args.episodes, args.backend)
        extra = peak - base
        add_row(rows, {"B": b, "peak MiB": f"{peak / 2**20:.0f}", "above B=1 MiB": f"{extra / 2**20:.1f}",
                       "bytes/learner": f"{extra / b:.0f}", "tables+records bytes/learner": f"{(tables + state) / b:.0f}",
                       "ratio": f"{extra / (tables + state):.2f}", "load": load()})
    print(f"\nfixed overhead (B = 1 process): {base / 2**20:.0f} MiB")
    finish(rows, args.json, fixed_bytes=base)


if __name__ == "__main__":
    main()
