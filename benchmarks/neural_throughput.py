"""Frames per second of collection + update for each neural method, on CartPole-v1 or a robot task.

``--task cartpole`` (default): each method of ``examples/neural_cartpole.py`` runs its study loop (8 envs,
4 epochs x 4 minibatches per 1024-frame batch for qirl/amp-ppo/ppo; DQN one update of 128 per 8 frames) at the
first setting of its grid. A robot task (``corridor-room3-es``, ``grid-sparse-es``, any task of
``benchmarks/neural_corridor_pilot.py``) runs that pilot's loop: 16 robots, 2048-frame batches, 4 x 4 minibatches
for qirl/amp-ppo/ppo-ortho, DQN with 8-step returns (the room's and the sparse map's DQN choice), rewards x0.01.
Each method runs ``--frames`` frames after a warm-up of one batch; the figure is frames / seconds of training
(evaluation excluded). The learning rates and step sizes do not change the work per frame, so every method runs at
its default setting.

    OMP_NUM_THREADS=1 python benchmarks/neural_throughput.py --threads 1 --out outputs/neural_throughput_1thread.json
    OMP_NUM_THREADS=1 python benchmarks/neural_throughput.py --task corridor-room3-es --threads 1 \\
        --out outputs/neural_throughput_room_1thread.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import torch

from qirl_torch.cli.common import positive_int

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # neural_corridor_pilot beside this file


def _runner(task: str):
    """(methods, warm-up frames, run(method, frames) -> seconds of training) of ``task``."""
    if task == "cartpole":
        from qirl_examples import neural_cartpole as ns

        return ns.METHODS, 2048, lambda m, frames: ns.run(m, ns.GRID[m][0], 0, frames=frames)["train_s"]
    import neural_corridor_pilot as pilot

    if task not in pilot.TASKS:
        raise ValueError(f"--task must be cartpole or one of {', '.join(pilot.TASKS)}, got {task!r}")
    methods = ("qirl", "amp-ppo", "ppo-ortho", "dqn")
    return methods, 2048, lambda m, frames: pilot.run(m, 0, frames, task=task, reward_scale=0.01,
                                                      n_step=8 if m == "dqn" else 1)["train_s"]


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="cartpole", help="cartpole (default) or a task of neural_corridor_pilot.py")
    p.add_argument("--frames", type=positive_int, default=20_480, help="frames per method (default 20480)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch.set_num_threads (default 1)")
    p.add_argument("--methods", default=None, help="comma list (default: every method of the task)")
    p.add_argument("--out", default="outputs/neural_throughput.json", help="JSON file to write")
    a = p.parse_args(argv)
    try:
        methods, warm_up, train_s = _runner(a.task)
    except ValueError as e:
        p.error(str(e))
    chosen = methods if a.methods is None else tuple(a.methods.split(","))
    for m in chosen:
        if m not in methods:
            p.error(f"unknown method {m!r} for task {a.task!r}; valid: {', '.join(methods)}")
    torch.set_num_threads(a.threads)
    rows = []
    for m in chosen:
        train_s(m, warm_up)  # warm-up (imports, allocator)
        t = time.time()
        s = train_s(m, a.frames)
        wall = time.time() - t
        rows.append({"method": m, "frames": a.frames, "train_s": s, "wall_s": wall, "frames_per_s": a.frames / s})
        print(f"{m}: {a.frames / s:.0f} frames/s (training only; {wall:.1f} s with evaluation)", flush=True)
    meta = {"task": a.task, "threads": a.threads, "torch": torch.__version__,
            "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "load_avg_1min": os.getloadavg()[0]}
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=1)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
