"""Why the default QiRL trails Q-learning on the chain family: the amplitudes lag their judge.

The default "judged-action" learns Q with Watkins' update and moves the *chosen* action's amplitude
a fraction kappa of the way to its epsilon-greedy probability under Q (docs/algorithm.md); the other
actions keep their relative amplitudes (phase matching, eqs. 8-12). So after Q's ranking changes,
the measurement (eq. 7) keeps choosing by the old ranking for a few visits, where epsilon-greedy
Q-learning switches at once. This script measures that cost on the two random graphs where the full
robustness study finds the gap (docs/results-robustness.md), all 12 learning rates, 4 starts:

* judged-action at kappa 0.1 / 0.2 (the default) / 0.5 / 1.0, and the greedy-set target at 0.2 / 1.0;
* a **no-lag oracle** (a diagnostic, not a configuration): the same judge, but the whole amplitude
  row of the visited state is set to sqrt(epsilon-greedy(Q(s, .))) after every update, so the
  measurement *is* epsilon-greedy selection on Q -- Q-learning written as amplitudes;
* Q-learning epsilon-greedy.

    python examples/judged_lag.py                 # random-5 and random-17, 50 seeds, about 10 min on one core
    python examples/judged_lag.py --quick         # random-17, 8 seeds, 500 episodes: about a minute

Writes results.json under --out (default outputs/judged_lag) and says so.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import torch

from qirl_envs import MARKOV58_GOAL, MARKOV58_STARTS, random_chain_graph
from qirl_torch import Hyperparameters, QLearning
from qirl_torch.baselines import q_learning_update_, selection_probabilities
from qirl_torch.evaluation import proportion_ci
from qirl_torch.judged import JudgedQiRL
from qirl_torch.study import run_study
from qirl_torch.cli.common import positive_int


class NoLagOracle(JudgedQiRL):
    """The judged learner without lag: after the Q update the visited row becomes the amplitudes
    sqrt(pi_eps(. | s)) of Q's epsilon-greedy policy (tables as :class:`JudgedQiRL`: ``amplitudes``
    ``[B, S, A]``, ``q`` ``[B, S, A]``). Readable path only (the C kernel does not know it)."""

    def __repr__(self):
        return "NoLagOracle()"

    def update(self, tables, hp, obs, action, reward, next_obs, terminated, active=None):
        q, amps, mask = tables["q"], tables["amplitudes"], self.action_mask
        td_error, delta = q_learning_update_(q, mask, hp, obs, action, reward, next_obs, terminated, active)
        rows = torch.arange(obs.shape[0], device=obs.device)
        policy = selection_probabilities(q[rows, obs], mask[obs], "epsilon_greedy", hp)  # [B, A]
        after = policy.sqrt().to(amps.dtype)
        if active is not None:
            after = torch.where(active.unsqueeze(-1), after, amps[rows, obs])
        amps[rows, obs] = after
        prob = policy.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        return {"td_error": td_error, "delta_v": delta, "prob": prob, "target": prob}


VARIANTS = {
    "judged-action k=0.1": lambda mdp: JudgedQiRL(0.1, target="action"),
    "judged-action k=0.2 (default)": lambda mdp: JudgedQiRL(0.2, target="action"),
    "judged-action k=0.5": lambda mdp: JudgedQiRL(0.5, target="action"),
    "judged-action k=1.0": lambda mdp: JudgedQiRL(1.0, target="action"),
    "judged (set) k=0.2": lambda mdp: JudgedQiRL(0.2, target="set"),
    "judged (set) k=1.0": lambda mdp: JudgedQiRL(1.0, target="set"),
    "no-lag oracle": lambda mdp: NoLagOracle(1.0, target="action"),
    "Q-learning eps-greedy": lambda mdp: QLearning(mdp.action_mask, "epsilon_greedy"),
}


def main(argv=None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--graphs", default="5,17", help="random graph indices (seed 1000 + g), default 5,17")
    p.add_argument("--seeds", type=positive_int, default=50)
    p.add_argument("--episodes", type=positive_int, default=2000)
    p.add_argument("--epsilon", type=float, default=0.3, help="for every method (default 0.3, the default's)")
    p.add_argument("--out", default="outputs/judged_lag")
    p.add_argument("--quick", action="store_true", help="smoke run: random-17, 8 seeds, 500 episodes")
    args = p.parse_args(argv)
    if args.quick:
        args.graphs, args.seeds, args.episodes = "17", 8, 500
    torch.set_num_threads(1)
    etas = [round(0.01 * i, 2) for i in range(1, 13)]
    hp = Hyperparameters.grid(eta=etas, start_state=list(MARKOV58_STARTS), seed=range(args.seeds), gamma=[0.99],
                              k=[0.01], epsilon=[args.epsilon], temperature=[1.0])
    shape = (len(etas), len(MARKOV58_STARTS), args.seeds)
    results = {"config": vars(args) | {"etas": etas}, "graphs": {}}
    for g in [int(x) for x in args.graphs.split(",")]:
        mdp = random_chain_graph(58, seed=1000 + g, starts=MARKOV58_STARTS, goal=MARKOV58_GOAL)
        rows = results["graphs"][f"random-{g}"] = {}
        for name, build in VARIANTS.items():
            t = time.perf_counter()
            res = run_study(mdp, build(mdp), hp, args.episodes, max_episode_steps=100, eval_every=100)
            optimal = res.final_optimal.reshape(shape)
            p_opt, lo, hi = proportion_ci(int(optimal.sum()), optimal.numel())
            by_start = [round(float(x), 4) for x in optimal.float().mean((0, 2))]
            rows[name] = {"p_optimal": p_opt, "ci": [lo, hi], "by_start": by_start, "seconds": time.perf_counter() - t}
            print(f"random-{g} {name:30s} P(optimal) {p_opt:.4f} [{lo:.4f}, {hi:.4f}]  by start {by_start}  "
                  f"{rows[name]['seconds']:.0f} s", flush=True)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "results.json")
    with open(path, "w") as f:
        json.dump(results, f, indent=1)
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    main()
