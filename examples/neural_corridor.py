"""Neural QiRL on the office-corridor robot (paper Sec. V-B), from continuous sensor readings.

    OMP_NUM_THREADS=1 RL_LOGGING_LEVEL=WARNING .venv/bin/python examples/neural_corridor.py --quick

Reads top to bottom: make the env, build the amplitude actor and the value network, build the
loss, train with TorchRL's Collector and Adam, evaluate greedily, draw trajectories on the floor
plan. ``--quick`` (4096 frames, under a minute on one CPU thread) only shows that everything runs;
the default budget is the one of benchmarks/neural_comparison.py (12288 frames).
"""

import argparse
import json
import os
import warnings

import torch

warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=FutureWarning)
warnings.filterwarnings("ignore", message=".*wasn't part of the annotations")  # TorchRL LossModule attribute notes

from qirl_envs import CorridorEnv, office_floor_plan, save_trajectories_png  # noqa: E402
from qirl_torch.cli.common import positive_int  # noqa: E402
from qirl_torch.neural import (  # noqa: E402
    NeuralQiRLLoss,
    ValueNetwork,
    amplitude_actor,
    evaluate_policy,
    train_neural_qirl,
    value_operator,
)


def main(argv=None) -> list[str]:
    """Train, evaluate, draw; returns the paths written."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="4096 frames (under a minute on one thread)")
    parser.add_argument("--frames", type=positive_int, default=12_288, help="training frames (default 12288)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the weights and the env (default 0)")
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 1e-3)")
    parser.add_argument("--out", default="outputs", help="folder for neural_corridor.json (default outputs)")
    parser.add_argument("--figures", default=None,
                        help="folder for neural_corridor_traj.png (default: --out; --figures docs/img: the docs' figure)")
    args = parser.parse_args(argv)
    frames = 4096 if args.quick else args.frames
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)  # decides the initial weights

    # 1. The env: 16 robots, target room north 0 (its door is 1 m east of the start), 100 steps max.
    plan = office_floor_plan(target_room=("north", 0))
    env = CorridorEnv(16, plan=plan, max_steps=100, seed=args.seed)

    # 2. The policy: observation [9] (six fused ranges, goal bearing cos/sin, distance) -> 5 amplitudes.
    #    Initialised near the uniform superposition; actions are sampled by measurement (eq. 7).
    actor = amplitude_actor(env, hidden=(32, 32), seed=args.seed)
    value = value_operator(ValueNetwork.from_spec(env.observation_spec["observation"], hidden=(32, 32)))

    # 3. The loss: TD(0) for V (TorchRL's TD0Estimator) + infidelity to the amplified own amplitudes.
    loss = NeuralQiRLLoss(actor, value, gamma=0.99, rule="target_prob", evidence="advantage", k=0.02, kappa_max=0.5,
                          shrink=True)
    optimizer = torch.optim.Adam(loss.parameters(), lr=args.lr)


    # 4. Train on-policy from collector batches of 256 frames, 4 optimiser steps per batch.
    def log(step, batch, losses):
        if step % 8 == 0:
            done = batch["next", "done"].sum().item()
            goal = (batch["next", "terminated"] & (batch["next", "reward"] > 0)).sum().item()
            print(f"batch {step:3d}: episodes {done:3d}, reached the room {goal:3d}, "
                  f"loss_value {losses['loss_value'].item():8.2f}, loss_amplitude {losses['loss_amplitude'].item():.4f}, "
                  f"chosen prob {losses['chosen_prob'].item():.3f}")


    train_neural_qirl(env, actor, loss, optimizer, total_frames=frames, frames_per_batch=256, updates_per_batch=4,
                      callback=log)

    # 5. Evaluate: 32 fresh robots, most probable action (ExplorationType.DETERMINISTIC), first episode.
    eval_env = CorridorEnv(32, plan=plan, max_steps=100, seed=10_000 + args.seed)
    poses = []
    result = evaluate_policy(eval_env, actor, record=lambda e: poses.append(e.state.pose[:, :2].clone()))
    ok = result["success"]
    print(f"greedy evaluation: success {ok.float().mean():.2f}, collisions {result['collision'].float().mean():.2f}, "
          f"steps to the room {result['steps'][ok].float().mean() if ok.any() else float('nan'):.1f}")

    # 6. Trajectories of the first 8 robots on the floor plan, up to the pose before their last step.
    path = torch.stack(poses)  # [T + 1, 32, 2]
    trajs = [path[: int(result["steps"][b]), b] for b in range(8)]  # the pose after the last step is a reset pose
    figures = args.figures or args.out
    os.makedirs(figures, exist_ok=True)
    out_path = os.path.join(figures, "neural_corridor_traj.png")
    save_trajectories_png(out_path, eval_env.core, trajs,
                          title=f"neural QiRL, {frames} frames, seed {args.seed}: {int(ok[:8].sum())}/8 reach the room")
    os.makedirs(args.out, exist_ok=True)
    json_path = os.path.join(args.out, "neural_corridor.json")
    with open(json_path, "w") as fh:
        json.dump({"args": vars(args), "frames": frames, "success": float(ok.float().mean()),
                   "collision": float(result["collision"].float().mean()),
                   "steps_to_room": float(result["steps"][ok].float().mean()) if ok.any() else None}, fh, indent=1)
    return [os.path.normpath(out_path), os.path.normpath(json_path)]


if __name__ == "__main__":
    print("wrote:\n" + "\n".join("  " + p for p in main()))
