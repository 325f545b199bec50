"""QiRL in a TorchRL training loop on the 58-state chain of Sec. IV-B (Dong et al. 2012).

Run: python examples/torchrl_collector.py [--frames 80000] [--learners 16]

Logs TD error, amplification count and greedy probability through TorchRL's CSV logger under
--log-dir (default outputs/torchrl_collector) and lists the files at the end.
"""

import argparse
import os

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from qirl_envs import MARKOV58_GOAL, MARKOV58_STARTS, TabularEnv, load_markov58
from qirl_torch import Hyperparameters
from qirl_torch.configs import make_qirl
from qirl_torch.torchrl import LearnerTables, TabularUpdate, log_metrics, make_collector, make_logger, qirl_policy
from qirl_torch.cli.common import positive_int

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--learners", type=positive_int, default=16, help="independent learners (env batch size B)")
parser.add_argument("--frames", type=positive_int, default=80_000, help="total transitions over all learners")
parser.add_argument("--log-dir", default=os.path.join("outputs", "torchrl_collector"),
                    help="folder of the CSV logs (default outputs/torchrl_collector)")
args = parser.parse_args()
torch.set_num_threads(1)
B = args.learners

# 1. The environment: B learners on the chain, from the four start states of the paper.
mdp = load_markov58()
starts = torch.tensor(MARKOV58_STARTS).repeat(B // 4 + 1)[:B]
env = TabularEnv(mdp, B, start_states=starts, max_episode_steps=200)

# 2. Hyperparameters (the paper's gamma = 0.99, k = 0.01; eta = 0.1), one seed per learner.
hp = Hyperparameters.create(B, eta=0.1, gamma=0.99, k=0.01, seed=torch.arange(B))

# 3. The modules: tables (buffers), the policy (measurement, eq. 7), the update (eq. 13, then
#    amplification). "matched" is phase-matched amplification (see docs/algorithm.md);
#    make_qirl("paper") is the paper's exact rule, which does not learn this chain (docs/results-markov58.md).
tables = LearnerTables(make_qirl("matched"), mdp.action_mask, num_learners=B)
policy = qirl_policy(tables, hp, env=env)
update = TabularUpdate(tables, hp)

# 4. Collect one step per learner per batch (frames_per_batch = B), update in place, log.
collector = make_collector(env, policy, frames_per_batch=B, total_frames=args.frames)
logger = make_logger("qirl_markov58", args.log_dir)
for i, batch in enumerate(collector):
    metrics = update(batch)
    if i % 250 == 0:
        log_metrics(logger, metrics, step=i)
        print(f"batch {i:5d}  td_error {float(metrics['td_error']):+8.3f}  mean L {float(metrics['iterations']):.3f}  "
              f"greedy prob {float(metrics['greedy_prob']):.3f}")

# 5. Evaluate the greedy (most probable) action of every learner from its start state.
with set_exploration_type(ExplorationType.DETERMINISTIC):
    rollout = env.rollout(100, policy, break_when_any_done=False)
reached = (rollout["next", "observation"] == MARKOV58_GOAL).any(-1)
steps = (rollout["next", "observation"] == MARKOV58_GOAL).int().argmax(-1) + 1
print(f"greedy policy reaches S38 for {int(reached.sum())}/{B} learners; "
      f"steps (start S1/S15/S19/S24 ...): {torch.where(reached, steps, -1).tolist()}")
written = sorted(os.path.join(root, f) for root, _, files in os.walk(args.log_dir)
                 for f in files)
print("wrote:\n" + "\n".join("  " + p for p in written))
