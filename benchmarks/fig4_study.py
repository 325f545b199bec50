"""Time to result of the paper's Fig. 4 learning-rate study: 12 eta x 4 starts x 100 seeds = 4800
learners, 3000 episodes each, QiRL and TD(0), on the 58-state chain, in one batched run per algorithm.

``--episodes`` runs a fraction of the study (the first N episodes of every learner) and extrapolates
linearly to 3000 episodes: steps per episode fall as the learners improve, so the extrapolation is an
upper bound, and it is labelled as one. ``--episodes 3000`` is the full study.

    python benchmarks/fig4_study.py [--episodes 3000] [--seeds 100] [--backend auto] [--algorithms qirl td]
                                    [--json out.json]

``qirl`` is the paper's rule (``make_qirl("paper")``), ``matched`` the library's default
configuration ("matched+shrink"), ``td`` TD(0) control with epsilon-greedy exploration. ``auto``
runs the native backend here (whole learners in C, one thread per torch thread: set
``OMP_NUM_THREADS``); wall time includes the one-off compilation when the backend compiles
(reported separately as "first-steps s").
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(__file__))
from _common import add_row, finish, load  # noqa: E402
from qirl_envs import MARKOV58_STARTS, load_markov58  # noqa: E402
from qirl_torch import Hyperparameters, TabularLearner, TDControl  # noqa: E402
from qirl_torch.configs import make_qirl  # noqa: E402

FULL_EPISODES = 3000


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=FULL_EPISODES)
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--max-episode-steps", type=int, default=1000)
    p.add_argument("--backend", default="auto")
    p.add_argument("--algorithms", nargs="+", default=["qirl", "td"], choices=["qirl", "matched", "td"])
    p.add_argument("--json")
    args = p.parse_args(argv)
    mdp = load_markov58()
    etas = [round(0.01 * i, 2) for i in range(1, 13)]
    hp = Hyperparameters.grid(eta=etas, start_state=MARKOV58_STARTS, seed=range(args.seeds))
    rows = []
    algorithms = {"qirl": ("QiRL (paper)", lambda: make_qirl("paper")), "matched": ("QiRL (matched+shrink)", make_qirl),
                  "td": ("TD(0)", lambda: TDControl(mdp, "epsilon_greedy"))}
    for key in args.algorithms:
        name, make = algorithms[key]
        learner = TabularLearner(mdp, make(), hp, args.episodes, args.max_episode_steps, backend=args.backend)
        t = time.perf_counter()
        learner.run(max_steps=5)  # includes the compilation, if any
        first = time.perf_counter() - t
        res = learner.run()
        wall = time.perf_counter() - t
        full = first + (wall - first) * FULL_EPISODES / args.episodes  # the compilation counted once
        add_row(rows, {"algorithm": name, "learners": hp.batch_size, "episodes": args.episodes,
                       "backend": learner.backend, "lockstep steps": res.total_steps,
                       "learner-steps": int(res.steps.sum()), "wall s": f"{wall:.1f}", "first-steps s": f"{first:.1f}",
                       "3000-episode s": f"{full:.0f}" + ("" if args.episodes == FULL_EPISODES else " (extrapolated)"),
                       "threads": torch.get_num_threads(), "load": load()})
    finish(rows, args.json)


if __name__ == "__main__":
    main()
