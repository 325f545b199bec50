"""Collector path (TorchRL ``Collector`` + ``TabularPolicy`` + ``TabularUpdate``) vs the native learner
on the same work: QiRL (paper settings) on the 58-state chain, B learners, frames (learner-steps) per second.

Native: ``TabularLearner(backend=...)`` stepping B learners. Collector: ``qirl_envs.TabularEnv`` with
B envs, ``make_collector(env, qirl_policy(tables, hp, env=env), frames_per_batch=B * T)`` and
``TabularUpdate(tables, hp)`` applied to every batch (T steps per learner per batch; T = 1 is the
step-for-step equivalent of the native learner, docs/torchrl.md). Both run the same episodes
limit (200 steps) and the same per-learner hyperparameters.

    python benchmarks/collector.py [--batches 1024 16384] [--frames-per-learner 40] [--T 1 10]
                                   [--native-backends fused compiled native] [--json out.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

import torch

sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from _common import add_row, finish, load, time_learner  # noqa: E402
from qirl_envs import MARKOV58_STARTS, TabularEnv, load_markov58  # noqa: E402
from qirl_torch import Hyperparameters, QiRL, TabularLearner  # noqa: E402

MAX_EPISODE_STEPS = 200


def hparams(batch: int) -> Hyperparameters:
    starts = torch.tensor(MARKOV58_STARTS).repeat(batch // 4 + 1)[:batch]
    return Hyperparameters.create(batch, eta=0.05, start_state=starts, seed=torch.arange(batch))


def native_rate(mdp, batch: int, steps: int, backend: str) -> tuple[float, float]:
    """(frames/s, warm-up s) of TabularLearner.run over ``steps`` lockstep steps after a warm-up."""
    # 1000 episodes: never exhausted by the timed steps; records [B, E] stay small (10**6 episodes x
    # B = 16384 would be 200 GB of records)
    learner = TabularLearner(mdp, QiRL(), hparams(batch), num_episodes=1000, max_episode_steps=MAX_EPISODE_STEPS,
                             backend=backend)
    return time_learner(learner, steps * 50 if backend == "native" else steps)  # native: no per-step dispatch


def collector_rate(mdp, batch: int, steps: int, T: int) -> float:
    """Frames/s of Collector + TabularUpdate over ``steps`` frames per learner (after one warm-up batch)."""
    from qirl_torch.torchrl import LearnerTables, TabularUpdate, make_collector, qirl_policy

    hp = hparams(batch)
    env = TabularEnv(mdp, batch, start_states=hp.start_state, max_episode_steps=MAX_EPISODE_STEPS)
    tables = LearnerTables(QiRL(), mdp.action_mask, num_learners=batch)
    policy, update = qirl_policy(tables, hp, env=env), TabularUpdate(tables, hp)
    batches = max(1, steps // T)
    collector = make_collector(env, policy, frames_per_batch=batch * T, total_frames=batch * T * (batches + 1))
    it = iter(collector)
    update(next(it))  # warm-up
    t = time.perf_counter()
    frames = 0
    for data in it:
        update(data)
        frames += data.numel()
    elapsed = time.perf_counter() - t
    collector.shutdown()
    return frames / elapsed


def main(argv=None):
    warnings.filterwarnings("ignore")
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1024, 16384])
    p.add_argument("--frames-per-learner", type=int, default=40, help="timed steps per learner")
    p.add_argument("--T", type=int, nargs="+", default=[1, 10], help="steps per learner per collector batch")
    p.add_argument("--native-backends", nargs="+", default=["fused", "compiled"])
    p.add_argument("--json")
    args = p.parse_args(argv)
    mdp = load_markov58()
    rows = []
    for batch in args.batches:
        native = {}
        for backend in args.native_backends:
            rate, warm = native_rate(mdp, batch, args.frames_per_learner, backend)
            native[backend] = rate
            add_row(rows, {"path": f"native {backend}", "B": batch, "frames/s": f"{rate:.3g}", "vs best native": "",
                           "warm-up s": f"{warm:.1f}", "load": load()})
        best = max(native.values())
        for T in args.T:
            rate = collector_rate(mdp, batch, args.frames_per_learner, T)
            add_row(rows, {"path": f"collector T={T}", "B": batch, "frames/s": f"{rate:.3g}",
                           "vs best native": f"{best / rate:.1f}x slower", "warm-up s": "", "load": load()})
    finish(rows, args.json)


if __name__ == "__main__":
    main()
