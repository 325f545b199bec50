"""Env steps per second of the navigation envs (Sec. V): GridWorld core, GridNavEnv and CorridorEnv.

For each batch size B in (1, 1024, 4096): robot-steps/s (= B x steps / seconds) of
* ``GridWorld.step`` (the pure core, random actions, no resets),
* ``GridWorld.step`` + masked ``reset`` of the robots that are done (what a learning loop does),
* ``GridNavEnv.step_and_maybe_reset`` (TorchRL, wander task) and ``CorridorEnv.step_and_maybe_reset``.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_nav_envs.py [--steps 50] [--json out.json]``.
"""

import argparse
import json
import os
import time

import torch

from qirl_envs import CorridorEnv, GridNavEnv, GridWorld

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--steps", type=int, default=50, help="timed steps per case")
parser.add_argument("--batch", type=int, nargs="+", default=[1, 1024, 4096])
parser.add_argument("--json", default=None, help="also write the table as JSON here")
args = parser.parse_args()
torch.set_num_threads(1)


def timed(fn, steps):
    for _ in range(3):
        fn()
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - t0) / steps


world = GridWorld("sparse")
rows = []
for B in args.batch:
    g = torch.Generator().manual_seed(0)
    state, _ = world.reset(B, g)
    box = {"s": state}

    def core_step():
        box["s"] = world.step(box["s"], torch.randint(0, 8, (B,), generator=g))[0]

    def core_step_reset():
        s, obs, r, term, trunc = world.step(box["s"], torch.randint(0, 8, (B,), generator=g))
        box["s"], _ = world.reset(B, g, state=s, mask=term | trunc, prev_obs=obs)

    cases = {"GridWorld.step": core_step, "GridWorld.step+reset": core_step_reset}
    for label, env in (("GridNavEnv", GridNavEnv(B, task="wander", seed=0)), ("CorridorEnv", CorridorEnv(B, seed=0))):
        td = {"td": env.reset()}

        def env_step(env=env, td=td):
            td["td"]["action"] = env.action_spec.rand()
            _, td["td"] = env.step_and_maybe_reset(td["td"])

        cases[label + ".step_and_maybe_reset"] = env_step
    for label, fn in cases.items():
        steps = args.steps if B > 1 else 10 * args.steps
        sec = timed(fn, steps)
        rows.append({"case": label, "B": B, "ms_per_step": 1e3 * sec, "robot_steps_per_s": B / sec})
        print(f"{label:38s} B={B:5d}  {1e3 * sec:8.3f} ms/step  {B / sec:10.3g} robot-steps/s", flush=True)
if args.json:
    with open(args.json, "w") as fh:
        json.dump({"nproc": os.cpu_count(), "rows": rows}, fh, indent=1)
