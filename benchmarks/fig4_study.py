"""Time to result of the paper's Fig. 4 learning-rate study: 12 eta x 4 starts x 100 seeds = 4800
learners, 3000 episodes each, QiRL and TD(0), on the 58-state chain, in one batched run per algorithm.

``--episodes`` runs a fraction of the study (the first N episodes of every learner) and extrapolates
linearly to 3000 episodes: steps per episode fall as the learners improve, so the extrapolation is an
upper bound, and it is labelled as one. ``--episodes 3000`` is the full study.

    python benchmarks/fig4_study.py [--episodes 3000] [--seeds 100] [--backend auto] [--json out.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(__file__))
from _common import load, print_table, write_json  # noqa: E402
from qirl_envs import MARKOV58_STARTS, load_markov58  # noqa: E402
from qirl_torch import Hyperparameters, QiRL, TabularLearner, TDControl  # noqa: E402

FULL_EPISODES = 3000


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=FULL_EPISODES)
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--max-episode-steps", type=int, default=1000)
    p.add_argument("--backend", default="auto")
    p.add_argument("--json")
    args = p.parse_args(argv)
    mdp = load_markov58()
    etas = [round(0.01 * i, 2) for i in range(1, 13)]
    hp = Hyperparameters.grid(eta=etas, start_state=MARKOV58_STARTS, seed=range(args.seeds))
    rows = []
    for name, alg in (("QiRL", QiRL()), ("TD(0)", TDControl(mdp, "epsilon_greedy"))):
        learner = TabularLearner(mdp, alg, hp, args.episodes, args.max_episode_steps, backend=args.backend)
        t = time.perf_counter()
        res = learner.run()
        wall = time.perf_counter() - t
        full = wall * FULL_EPISODES / args.episodes
        rows.append({"algorithm": name, "learners": hp.batch_size, "episodes": args.episodes,
                     "backend": learner.backend, "lockstep steps": res.total_steps,
                     "learner-steps": int(res.steps.sum()), "wall s": f"{wall:.1f}",
                     "3000-episode s": f"{full:.0f}" + ("" if args.episodes == FULL_EPISODES else " (extrapolated)"),
                     "load": load()})
        print(" | ".join(str(v) for v in rows[-1].values()), flush=True)
    print()
    print_table(rows, list(rows[0]))
    write_json(args.json, {"rows": rows})


if __name__ == "__main__":
    main()
