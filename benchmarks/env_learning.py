"""Learner-steps/s of tabular learning on the navigation envs: ``NavRunner`` (the fast path, C) vs
``EnvRunner`` (the readable oracle, TorchRL + torch), timed in the same run.

For each env (grid world "wander" and "navigation" on the sparse map, office corridor), algorithm
and batch size B: learner-steps/s = B x steps / seconds (one robot per learner: a learner-step is
one env step and one table update), for EnvRunner and NavRunner on fresh runners with the same
seeds, after a few warm-up steps; and the ratio. ``--robots R`` adds NavRunner rows with R robots
per learner (B / R learners; the rate counts robot-steps, each one table update).

Run: ``OMP_NUM_THREADS=2 python benchmarks/env_learning.py [--threads 2] [--batch 1024 4096]
[--steps 200] [--oracle-steps 20] [--n-steps 4 32] [--update-frames 4096] [--json out.json]``.
``--n-steps``: NavRunner rows with n-step returns (``n_step``; judged-action and Q-learning), learner-steps/s.

``--update-frames``: also TorchRL's ``TabularUpdate`` on one shared table, ``backend="readable"``
(one core call per transition) vs ``"native"`` (the batch in one C call), frames/s.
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
parser.add_argument("--n-steps", type=int, nargs="*", default=[4, 32],
                    help="also NavRunner with n-step returns (n_step) for the algorithms with a Q table")
parser.add_argument("--robots", type=int, default=64, help="also NavRunner with this many robots per learner (0: no)")
parser.add_argument("--update-frames", type=int, default=4096,
                    help="also time TorchRL's TabularUpdate on one shared table, readable vs native, on a batch "
                         "of this many frames (0: no)")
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
            for n in args.n_steps if alg in ("judged-action", "q") else ():
                new_n = nav_rate(NavRunner(make_env(env_name, B), algorithm(alg, disc.num_states, A), hp(B), E, disc,
                                           n_step=n), B, args.steps)
                rows.append({"env": env_name, "algorithm": alg, "B": B, "robots_per_learner": 1, "n_step": n,
                             "threads": args.threads, "navrunner_steps_per_s": new_n})
                print(f"{env_name:10s} {alg:15s} B={B:5d} R=1   n_step={n:<3d} NavRunner {new_n:9.3g}/s", flush=True)
            R = args.robots
            if R > 1 and B % R == 0:
                new_r = nav_rate(NavRunner(make_env(env_name, B), algorithm(alg, disc.num_states, A), hp(B // R), E * R,
                                           disc, robots_per_learner=R), B, args.steps)
                rows.append({"env": env_name, "algorithm": alg, "B": B, "robots_per_learner": R, "threads": args.threads,
                             "navrunner_steps_per_s": new_r})
                print(f"{env_name:10s} {alg:15s} B={B:5d} R={R:<3d} NavRunner {new_r:9.3g} robot-steps/s "
                      f"({B // R} learners)", flush=True)
if args.update_frames:
    # TorchRL's TabularUpdate on one shared table (256 states, 8 actions, matched+shrink): a [64, T]
    # batch of random transitions (frames = 64 T), readable (one core call per transition) vs native
    # (one C call), frames/s; compare with NavRunner's R = 64 rows above (one table per 64 robots).
    from tensordict import TensorDict

    from qirl_torch.torchrl import LearnerTables, TabularUpdate

    S, A, N = 256, 8, 64
    T = max(1, args.update_frames // N)
    g = torch.Generator().manual_seed(0)
    nxt = lambda: TensorDict({"observation": torch.randint(0, S, (N, T), generator=g),  # noqa: E731
                              "reward": torch.where(torch.rand(N, T, 1, generator=g) < 0.05, -100.0, 1.0),
                              "terminated": torch.rand(N, T, 1, generator=g) < 0.05}, batch_size=[N, T])
    batch = TensorDict({"observation": torch.randint(0, S, (N, T), generator=g),
                        "action": torch.randint(0, A, (N, T), generator=g), "next": nxt()}, batch_size=[N, T])
    batch["next", "done"] = batch["next", "terminated"]
    mask = torch.ones(S, A, dtype=torch.bool)
    hp1 = Hyperparameters.create(1, eta=0.1, gamma=0.99, epsilon=0.1)
    for backend in ("readable", "native"):
        update = TabularUpdate(LearnerTables(make_qirl("matched+shrink"), mask), hp1, compute_advantage=False,
                               backend=backend)
        update(batch.clone())  # warm-up
        reps = 1 if backend == "readable" else 20
        t0 = time.perf_counter()
        for _ in range(reps):
            update(batch.clone())
        fps = N * T * reps / (time.perf_counter() - t0)
        rows.append({"case": "TabularUpdate shared table", "backend": backend, "frames": N * T, "threads": args.threads,
                     "frames_per_s": fps})
        print(f"TabularUpdate, shared table, matched+shrink, {N}x{T} frames, {backend:8s}: {fps:9.3g} frames/s", flush=True)
    # the fast path at the same frames: NavRunner, one table fed by N robots (grid wander), T steps
    one = NavRunner(GridNavEnv(N, task="wander", seed=0), make_qirl("matched+shrink"),
                    Hyperparameters.create(1, eta=0.1, gamma=0.99, epsilon=0.1), 10 * N * T, DISC["wander"],
                    robots_per_learner=N)
    fps = nav_rate(one, N, T)
    rows.append({"case": "NavRunner one table", "robots": N, "frames": N * T, "threads": args.threads, "frames_per_s": fps})
    print(f"NavRunner, one table, {N} robots (grid wander, env steps included), {N}x{T} frames: {fps:9.3g} frames/s",
          flush=True)
if args.json:
    with open(args.json, "w") as fh:
        json.dump({"nproc": os.cpu_count(), "torch": torch.__version__, "machine": platform.processor() or platform.machine(),
                   "threads": args.threads, "rows": rows}, fh, indent=1)
