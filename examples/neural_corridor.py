"""Neural QiRL on the office-corridor robot (paper Sec. V-B): the pointed room north 3, from continuous sensors.

    OMP_NUM_THREADS=1 RL_LOGGING_LEVEL=WARNING .venv/bin/python examples/neural_corridor.py --quick

Reads top to bottom: make the training env (exploring starts, rewards x0.01) and the evaluation env (the
paper's start), build the amplitude actor and the value network, build ``AmplificationLoss``, train with
``train_on_policy`` (TorchRL's Collector, GAE, Adam), evaluate greedily along the way, draw trajectories on the
floor plan. The setting is neural QiRL's choice from the room's search in docs/neural.md (lr 1.8e-2,
kappa_max 0.5, k 2, 10^6 frames): there it reaches the room greedily from the paper's start on 10/10 seeds
(0.97 [0.96, 0.99] on seeds 120-129). ``--seed 120`` repeats that study's run of seed 120 (benchmarks/
neural_corridor_pilot.py builds the same envs, networks and generator in the same order); it takes about
5 minutes of one CPU thread. ``--quick`` (20 480 frames, about 10 s) only shows that everything runs.
"""

import argparse
import json
import math
import os
import warnings

import torch

warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=FutureWarning)
warnings.filterwarnings("ignore", message=".*wasn't part of the annotations")  # TorchRL LossModule attribute notes

from torchrl.envs import RewardScaling, TransformedEnv  # noqa: E402

from qirl_envs import CorridorEnv, exploring_starts, office_floor_plan, save_trajectories_png  # noqa: E402
from qirl_torch.cli.common import positive_int  # noqa: E402
from qirl_torch.neural import (  # noqa: E402
    AmplificationLoss,
    ValueNetwork,
    amplitude_actor,
    evaluate_policy,
    train_on_policy,
    value_operator,
)


def main(argv=None) -> list[str]:
    """Train, evaluate, draw; returns the paths written."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="20 480 frames (about 10 s; shows that it runs)")
    parser.add_argument("--frames", type=positive_int, default=1_000_000, help="training frames (default 10^6)")
    parser.add_argument("--eval-every", type=positive_int, default=100_000,
                        help="frames between greedy evaluations (default 10^5)")
    parser.add_argument("--seed", type=int, default=120, help="seed of the weights, the envs and the minibatches (default 120)")
    parser.add_argument("--lr", type=float, default=1.8e-2, help="Adam learning rate, decayed to 0 (default 1.8e-2)")
    parser.add_argument("--out", default="outputs", help="folder for neural_corridor.json (default outputs)")
    parser.add_argument("--figures", default=None,
                        help="folder for neural_room3_traj.png (default: --out; --figures docs/img: the docs' figure)")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.lr) and args.lr > 0):
        parser.error(f"argument --lr: need a finite number > 0, got {args.lr}")
    frames = 20_480 if args.quick else args.frames
    eval_every = 10_240 if args.quick else args.eval_every
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)  # decides the value network's initial weights

    # 1. The envs. The target is the paper's room north 3, 400 steps at most. Training robots start anywhere
    #    along the corridor (x uniform in 1-14 m, any heading: exploring starts), 16 at a time; the rewards
    #    (+100 room, -100 collision, -1 a step) are scaled by 0.01 for the networks. The evaluation robots start
    #    at the paper's start and see the unscaled rewards.
    plan = office_floor_plan(target_room=("north", 3))
    train_plan, start_jitter = exploring_starts(plan)   # x in 1-14 m, y 1 +- 0.3 m, any heading
    env = CorridorEnv(16, plan=train_plan, max_steps=400, start_jitter=start_jitter, seed=args.seed)
    env = TransformedEnv(env, RewardScaling(loc=0.0, scale=0.01))

    def make_eval_env():
        return CorridorEnv(32, plan=plan, max_steps=400, seed=10_000 + args.seed)

    # 2. The policy: observation [9] (six fused ranges, goal bearing cos/sin, distance) -> 5 amplitudes,
    #    initialised near the uniform superposition; collectors sample by measurement (eq. 7), evaluation is greedy.
    actor = amplitude_actor(env, hidden=(64, 64), seed=args.seed)
    critic = value_operator(ValueNetwork.from_spec(env.observation_spec["observation"], hidden=(64, 64)))

    # 3. The loss: GAE(0.99, 0.95) advantages, normalised per minibatch, set each collected row's target
    #    probability of the chosen action (kappa = clip(k * advantage) <= kappa_max); the network regresses onto
    #    the amplified rows (docs/neural.md, "Loss: AmplificationLoss").
    loss = AmplificationLoss(actor, critic, k=2.0, kappa_max=0.5)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    optimizer = torch.optim.Adam(loss.parameters(), lr=args.lr, eps=1e-5)

    # 4. Train: batches of 2048 frames, 4 epochs x 4 minibatches each, the learning rate decayed to 0.
    #    Every ``eval_every`` frames, a greedy evaluation of 32 robots from the paper's start (its own env,
    #    no random draws, so the training run is the same with or without it).
    curve = []

    def evaluate_now(step, batch, losses):
        done_frames = (step + 1) * batch.numel()
        if done_frames // eval_every > (done_frames - batch.numel()) // eval_every:
            ev = evaluate_policy(make_eval_env(), actor)
            curve.append([done_frames, float(ev["success"].float().mean()), float(ev["collision"].float().mean())])
            print(f"{done_frames:8d} frames: greedy success {curve[-1][1]:.2f}, collisions {curve[-1][2]:.2f}")

    train_on_policy(env, actor, loss, optimizer, total_frames=frames, frames_per_batch=2048,
                    generator=torch.Generator().manual_seed(args.seed), callback=evaluate_now)

    # 5. The final greedy evaluation, recording the poses for the figure.
    poses = []
    eval_env = make_eval_env()
    result = evaluate_policy(eval_env, actor, record=lambda e: poses.append(e.state.pose[:, :2].clone()))
    ok = result["success"]
    print(f"greedy evaluation: success {ok.float().mean():.2f}, collisions {result['collision'].float().mean():.2f}, "
          f"steps to the room {result['steps'][ok].float().mean() if ok.any() else float('nan'):.1f}")

    # 6. Trajectories of the first 8 robots on the floor plan, up to the pose before their last step.
    path = torch.stack(poses)  # [T + 1, 32, 2]
    trajs = [path[: int(result["steps"][b]), b] for b in range(8)]  # the pose after the last step is a reset pose
    figures = args.figures or args.out
    os.makedirs(figures, exist_ok=True)
    out_path = os.path.join(figures, "neural_room3_traj.png")
    save_trajectories_png(out_path, eval_env.core, trajs,
                          title=f"neural QiRL, room north 3, {frames} frames, seed {args.seed}: "
                                f"{int(ok[:8].sum())}/8 reach the room")
    os.makedirs(args.out, exist_ok=True)
    json_path = os.path.join(args.out, "neural_corridor.json")
    with open(json_path, "w") as fh:
        json.dump({"args": vars(args), "frames": frames, "success": float(ok.float().mean()),
                   "collision": float(result["collision"].float().mean()),
                   "steps_to_room": float(result["steps"][ok].float().mean()) if ok.any() else None,
                   "curve": curve}, fh, indent=1)
    return [os.path.normpath(out_path), os.path.normpath(json_path)]


if __name__ == "__main__":
    print("wrote:\n" + "\n".join("  " + p for p in main()))
