"""Native learner throughput on the 58-state chain: learner-steps/s vs the plain per-step loop.

One learner-step = one env step, TD update and amplification of one learner. The plain loop is
tests/oracles.py's loop_learner (one learner, Python floats, dense operator), measured in the same run.

    python benchmarks/learner.py [--batches 1 64 1024 16384 65536] [--backends readable fused compiled native]
                                 [--config paper] [--steps 50] [--json out.json]

``--config`` is a name of ``qirl_torch.configs.make_qirl`` ("paper": the paper's rule at phases pi;
"matched+shrink": the library's default configuration; "matched"). ``--compiled-batches`` restricts the compiled
backend to some batch sizes (each compiles once, 20-65 s on 2 cores). ``--readable-max`` skips the
readable backend above a batch size. The native backend (whole learners in C) times
``--native-steps`` steps per learner (it has no per-step dispatch to amortise).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
sys.path.insert(0, os.path.dirname(__file__))

from _common import add_row, finish, load, time_learner  # noqa: E402
from oracles import loop_learner, paper_schedule  # noqa: E402
from qirl_envs import MARKOV58_STARTS, load_markov58  # noqa: E402
from qirl_torch import Hyperparameters, TabularLearner  # noqa: E402
from qirl_torch.configs import make_qirl  # noqa: E402


def loop_rate(mdp, episodes: int = 3) -> float:
    """Learner-steps/s of the plain per-step Python loop (one QiRL learner)."""
    hp = dict(eta=0.05, gamma=0.99, k=0.01, phi1=3.141592653589793, phi2=3.141592653589793, epsilon=0.1,
              temperature=1.0, start_state=0, seed=0)
    t = time.perf_counter()
    steps = loop_learner(mdp, "qirl", hp, episodes, 1000, schedule=paper_schedule)[0]
    return sum(steps) / (time.perf_counter() - t)


def learner_rate(mdp, batch: int, backend: str, steps: int, config: str = "paper") -> tuple[float, float]:
    """(learner-steps/s, seconds of the first (warm-up/compile) 5 steps) of a QiRL TabularLearner."""
    starts = torch.tensor(MARKOV58_STARTS).repeat(batch // 4 + 1)[:batch]
    hp = Hyperparameters.create(batch, eta=0.05, seed=torch.arange(batch), start_state=starts)
    learner = TabularLearner(mdp, make_qirl(config), hp, num_episodes=3000, max_episode_steps=1000, backend=backend)
    return time_learner(learner, steps)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 16384, 65536])
    p.add_argument("--backends", nargs="+", default=["readable", "fused", "compiled"])
    p.add_argument("--steps", type=int, default=50, help="timed lockstep steps per measurement")
    p.add_argument("--native-steps", type=int, default=1000, help="timed steps per learner for the native backend")
    p.add_argument("--config", default="paper", help="configs.make_qirl name")
    p.add_argument("--compiled-batches", type=int, nargs="+", help="batch sizes for the compiled backend (default all)")
    p.add_argument("--readable-max", type=int, default=16384, help="largest batch size for the readable backend")
    p.add_argument("--json")
    args = p.parse_args(argv)
    mdp = load_markov58()
    loop = loop_rate(mdp)
    print(f"plain per-step loop (tests/oracles.py loop_learner): {loop:.3g} learner-steps/s  [load {load()}]")
    rows = []
    for backend in args.backends:
        for batch in args.batches:
            if backend == "compiled" and args.compiled_batches and batch not in args.compiled_batches:
                continue
            if backend == "readable" and batch > args.readable_max:
                continue
            steps = args.steps if backend != "readable" or batch <= 1024 else max(5, args.steps // 5)
            if backend == "native":  # no per-step dispatch: time many more steps per learner
                steps = args.native_steps
            rate, warm = learner_rate(mdp, batch, backend, steps, args.config)
            add_row(rows, {"config": args.config, "backend": backend, "B": batch, "learner-steps/s": f"{rate:.3g}",
                           "x loop": f"{rate / loop:.0f}", "us/lockstep": f"{batch / rate * 1e6:.0f}",
                           "warm-up s": f"{warm:.1f}", "load": load()})
    finish(rows, args.json, loop_steps_per_s=loop)


if __name__ == "__main__":
    main()
