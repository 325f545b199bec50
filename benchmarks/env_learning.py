"""Learner-steps/s of tabular learning on the navigation envs: ``NavRunner`` (the fast path, C) vs
``EnvRunner`` (the readable oracle, TorchRL + torch), timed in the same run.

For each env (grid world "wander" and "navigation" on the sparse map, office corridor), algorithm
and batch size B: learner-steps/s = B x steps / seconds (one robot per learner: a learner-step is
one env step and one table update), for EnvRunner and NavRunner on fresh runners with the same
seeds, after a few warm-up steps; and the ratio. ``--robots R`` adds NavRunner rows with R robots
per learner (B / R learners; the rate counts robot-steps, each one table update).

Run: ``OMP_NUM_THREADS=2 python benchmarks/env_learning.py [--threads 2] [--batch 1024 4096]
[--steps 200] [--oracle-steps 20] [--json out.json]``.
"""

import argparse
import json
import math
import os
import platform
import time

import torch

from qirl_envs import CorridorEnv, GridNavEnv, RangeDiscretizer
from qirl_torch.baselines import QLearning
from qirl_torch.configs import make_qirl
from qirl_torch.env_runner import EnvRunner
from qirl_torch.hyperparameters import Hyperparameters
from qirl_torch.nav_runner import NavRunner

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--threads", type=int, default=2, help="torch threads (NavRunner: kernel threads), both runners")
parser.add_argument("--batch", type=int, nargs="+", default=[1024, 4096])
parser.add_argument("--steps", type=int, default=200, help="timed NavRunner steps")
parser.add_argument("--oracle-steps", type=int, default=20, help="timed EnvRunner steps")
parser.add_argument("--algorithms", nargs="+", default=["matched+shrink", "judged-action", "q"])
parser.add_argument("--envs", nargs="+", default=["wander", "navigation", "corridor"])
parser.add_argument("--robots", type=int, default=64, help="also NavRunner with this many robots per learner (0: no)")
parser.add_argument("--json", default=None)
args = parser.parse_args()
torch.set_num_threads(args.threads)

ANGLES = [math.radians(a) for a in (0.0, 45.0, 90.0, 180.0, -90.0, -45.0)]
DISC = {"wander": RangeDiscretizer(16, edges=(10.0,)),
        "navigation": RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8),
        "corridor": RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=8, sensor_angles=ANGLES)}


def make_env(name, B):
    if name == "corridor":
        return CorridorEnv(B, seed=0)
    return GridNavEnv(B, task=name, seed=0)


def algorithm(name, S, A):
    return QLearning(torch.ones(S, A, dtype=torch.bool)) if name == "q" else make_qirl(name)


def rate(runner, B, steps, warm=3):
    for _ in range(warm):
        runner.step()
    t0 = time.perf_counter()
    for _ in range(steps):
        runner.step()
    return B * steps / (time.perf_counter() - t0)


def nav_rate(runner, B, steps, warm=3):
    runner.run(max_steps=warm)
    t0 = time.perf_counter()
    runner.run(max_steps=steps)
    return B * steps / (time.perf_counter() - t0)


rows = []
for env_name in args.envs:
    disc = DISC[env_name]
    for alg in args.algorithms:
        for B in args.batch:
            hp = lambda n: Hyperparameters.create(n, eta=0.1, gamma=0.99, epsilon=0.1, seed=list(range(n)))  # noqa: E731
            env = make_env(env_name, B)
            A = env.core.num_actions
            E = args.steps + 10  # more episodes than steps: no learner finishes while timed
            old = rate(EnvRunner(env, algorithm(alg, disc.num_states, A), hp(B), E, discretizer=disc), B,
                       args.oracle_steps)
            new = nav_rate(NavRunner(make_env(env_name, B), algorithm(alg, disc.num_states, A), hp(B), E, disc),
                           B, args.steps)
            row = {"env": env_name, "algorithm": alg, "B": B, "robots_per_learner": 1, "threads": args.threads,
                   "envrunner_steps_per_s": old, "navrunner_steps_per_s": new, "ratio": new / old}
            rows.append(row)
            print(f"{env_name:10s} {alg:15s} B={B:5d} R=1   EnvRunner {old:9.3g}/s  NavRunner {new:9.3g}/s  "
                  f"x{new / old:6.1f}", flush=True)
            R = args.robots
            if R > 1 and B % R == 0:
                new_r = nav_rate(NavRunner(make_env(env_name, B), algorithm(alg, disc.num_states, A), hp(B // R), E * R,
                                           disc, robots_per_learner=R), B, args.steps)
                rows.append({"env": env_name, "algorithm": alg, "B": B, "robots_per_learner": R, "threads": args.threads,
                             "navrunner_steps_per_s": new_r})
                print(f"{env_name:10s} {alg:15s} B={B:5d} R={R:<3d} NavRunner {new_r:9.3g} robot-steps/s "
                      f"({B // R} learners)", flush=True)
if args.json:
    with open(args.json, "w") as fh:
        json.dump({"nproc": os.cpu_count(), "torch": torch.__version__, "machine": platform.processor() or platform.machine(),
                   "threads": args.threads, "rows": rows}, fh, indent=1)
