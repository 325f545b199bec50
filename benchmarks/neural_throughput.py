"""Frames per second of collection + update for each method of ``examples/neural_cartpole.py`` on CartPole-v1.

Each method runs its study loop (the same settings: 8 envs, PPO-style 4 epochs x 4 minibatches per
1024-frame batch for qirl/amp-ppo/ppo; DQN one update per 8 frames) for ``--frames`` frames, after
a warm-up of one batch; the figure is frames / wall seconds of training (evaluation excluded).

    OMP_NUM_THREADS=1 python benchmarks/neural_throughput.py --threads 1 --out outputs/neural_throughput_1thread.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import torch


def main(argv=None) -> None:
    from qirl_examples import neural_cartpole as ns

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=20_480, help="frames per method (default 20480)")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default 1)")
    p.add_argument("--methods", default=",".join(ns.METHODS), help=f"comma list of {ns.METHODS}")
    p.add_argument("--out", default="outputs/neural_throughput.json", help="JSON file to write")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    rows = []
    for m in a.methods.split(","):
        setting = ns.GRID[m][0]
        ns.run(m, setting, 0, frames=2048)  # warm-up (imports, allocator)
        t = time.time()
        res = ns.run(m, setting, 0, frames=a.frames)
        wall = time.time() - t
        rows.append({"method": m, "frames": a.frames, "train_s": res["train_s"], "wall_s": wall,
                     "frames_per_s": a.frames / res["train_s"]})
        print(f"{m}: {a.frames / res['train_s']:.0f} frames/s (training only; {wall:.1f} s with evaluation)", flush=True)
    meta = {"threads": a.threads, "torch": torch.__version__, "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=1)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
