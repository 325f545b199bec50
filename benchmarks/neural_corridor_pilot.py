"""The robot runs of docs/neural_record.md (summed up in docs/neural.md): one method, setting and seed
per run, on a robot task, with its learning curve. It began as the pilot that transferred the CartPole-selected
settings to the robots (the SETTINGS below); the studies set ``--lr``, ``--entropy``, ``--kappa-max``, ``--tau``
and ``--n-step``.
Tasks: ``--task corridor`` the reduced corridor task (room north 0, 16 robots; benchmarks/neural_comparison.py's
make_env), 2e5 frames by default; ``corridor-room3`` the paper's room (north 3, time limit 400); ``corridor-room3-es`` the same with
exploring starts in training (x uniform in 1-14 m, any heading, as examples/corridor.py
``--train-starts corridor``) and the evaluation from the paper's start;
``grid-sparse`` / ``grid-clustered`` the grid world's fixed start and goal of the Fig. 7 runs
(examples/grid_navigation.py's PAIRS, time limit 1000; the network sees the 16 ranges and the goal's
cos b, sin b and distance); ``grid-sparse-es`` / ``grid-clustered-es`` the same with exploring starts in
training (the goal fixed, the start drawn uniformly from the free cells of each episode) and the
evaluation from the fixed start.

Methods: qirl (AmplificationLoss lr 2e-3, k 2), amp-ppo (ClipPPOLoss on the amplitude actor, lr 5e-4,
entropy 0.01), ppo (ClipPPOLoss, Categorical logits, lr 5e-4, entropy 0), ppo-ortho (the same with the
amplitude network's initialisation: orthogonal, output gain 0.01), all with
``qirl_torch.neural.train_on_policy`` (2048-frame batches, 4 x 4 minibatches, GAE 0.99/0.95, lr decay,
clip 0.5); dqn (TorchRL's ``DQNLoss``, double DQN, soft target update tau 0.05, lr 5e-4: CartPole's
search setting and loop of examples/neural_cartpole.py, one update of 128 replayed transitions per 8
frames, epsilon 1 -> 0.05 over the first half, orthogonal init with output gain 1). Greedy success of
32 evaluation robots (env seed 10 000 + seed), first episode; and the success of the sampled policy
(measurement for the amplitude actors), the same robots. ``--tau`` sets dqn's target-update rate (its
search knob), ``--n-step`` its n-step returns (``n_step_batch``); with ``--eval-every`` each row also counts how the training episodes ended (goal,
collision, time-out) between checkpoints.

    OMP_NUM_THREADS=1 python benchmarks/neural_corridor_pilot.py --seeds 0,1 --out outputs/corridor_pilot.jsonl
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import torch

from qirl_torch.cli.common import positive_int

# neural_comparison beside this file; grid_navigation and neural_cartpole in examples/ (once, at import)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples"))
SETTINGS = {"qirl": {"lr": 2e-3, "k": 2.0}, "amp-ppo": {"lr": 5e-4, "ent": 0.01}, "ppo": {"lr": 5e-4, "ent": 0.0},
            "ppo-ortho": {"lr": 5e-4, "ent": 0.0, "out_gain": 0.01}, "dqn": {"lr": 5e-4, "tau": 0.05}}


def orthogonal_init_(mlp: torch.nn.Module, out_gain: float) -> torch.nn.Module:
    """The amplitude network's initialisation on a logits MLP (PPO's usual one): orthogonal weights
    with gain sqrt 2 in the hidden layers and ``out_gain`` in the output layer, zero biases, so the
    first policy is near uniform as the amplitude actor's is."""
    from qirl_torch.neural.networks import _init_linear

    layers = [m for m in mlp.modules() if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for i, layer in enumerate(layers):
            _init_linear(layer, "orthogonal", out_gain if i == len(layers) - 1 else 2 ** 0.5)
    return mlp


def make_task(task: str, batch: int, seed: int, noise: float = 1.0):
    """The env of a ``--task`` name (see the module docstring); ``noise`` scales the corridor's
    sensor noise (``RangeSensorModel.scaled``; the grid world has none)."""
    import neural_comparison as nc
    from qirl_envs import INFRARED, ULTRASONIC, CorridorEnv, GridNavEnv, exploring_starts, office_floor_plan

    if task == "corridor":
        return nc.make_env("corridor", batch, seed, noise)
    sensors = dict(ultrasonic=ULTRASONIC.scaled(noise), infrared=INFRARED.scaled(noise))
    if task in ("corridor-room3", "corridor-room3-es"):
        return CorridorEnv(batch, plan=office_floor_plan(target_room=("north", 3)), max_steps=400, seed=seed, **sensors)
    if task == "corridor-room3-es-train":  # exploring starts (examples/corridor.py --train-starts corridor)
        plan, start_jitter = exploring_starts(office_floor_plan(target_room=("north", 3)))
        return CorridorEnv(batch, plan=plan, max_steps=400, start_jitter=start_jitter, seed=seed, **sensors)
    if noise != 1.0:
        raise ValueError(f"the grid world has no sensor noise; --noise {noise} applies to the corridor tasks only")
    m, _, variant = task.removeprefix("grid-").partition("-")
    if task.startswith("grid-") and m in ("sparse", "clustered") and variant in ("", "es", "es-train"):
        from grid_navigation import PAIRS

        start, goal = PAIRS[m]
        if variant == "es-train":  # exploring starts: any free start cell, the same goal
            start = None
        return GridNavEnv(batch, maps=m, task="navigation", start=start, goal=goal, max_steps=1000, seed=seed)
    raise ValueError(f"unknown task {task!r}")


TASKS = ("corridor", "corridor-room3", "corridor-room3-es", "grid-sparse", "grid-clustered", "grid-sparse-es",
         "grid-clustered-es")


def q_value_actor(env) -> torch.nn.Module:
    """DQN's greedy actor: a logits-shaped MLP read as Q values (orthogonal init, output gain 1)."""
    import neural_comparison as nc
    from torchrl.modules import QValueActor

    net = orthogonal_init_(nc.mlp(env.observation_spec["observation"], env.action_spec.space.n, 64), 1.0)
    return QValueActor(net, in_keys=["observation"], spec=env.action_spec_unbatched)


def n_step_batch(batch, n: int, gamma: float):
    """n-step returns on a collector batch ``[robots, T]``: TorchRL's ``MultiStep`` sums up to ``n``
    discounted rewards (stopping at an episode's end and at the batch's end), moves ``("next",
    "observation")`` to the window's last step and sets ``steps_to_next_obs`` (``DQNLoss`` discounts
    its bootstrap by gamma ** steps_to_next_obs). ``MultiStep`` leaves the ``("next", done)`` flags
    of the first step, so a window that ends in a terminal step would still bootstrap from it; the
    flags of the window's last step are gathered here. Returns a new tensordict."""
    from torchrl.data.postprocs import MultiStep

    out = MultiStep(gamma=gamma, n_steps=n)(batch)
    last = torch.arange(batch.shape[-1]).expand(batch.shape) + out["steps_to_next_obs"].reshape(batch.shape) - 1
    for key in ("done", "terminated", "truncated"):
        flag = batch.get(("next", key))
        out.set(("next", key), flag.gather(1, last.reshape(flag.shape[:2] + (1,) * (flag.dim() - 2)).expand_as(flag)))
    return out


def train_dqn(env, qnet, frames: int, s: dict, callback) -> None:
    """examples/neural_cartpole.py's DQN loop on a robot env: 128-frame collector batches, 16
    updates of 128 replayed transitions each (50 000-transition buffer, learning from 1000),
    gradient clip 10; ``callback(step, batch, None)`` after every batch. ``s["n_step"]`` > 1: n-step
    returns (:func:`n_step_batch`). The callback sees the batch before that rewrite."""
    from tensordict.nn import TensorDictSequential
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.modules import EGreedyModule
    from torchrl.objectives import DQNLoss, SoftUpdate

    from neural_cartpole import dqn_updates

    explore = EGreedyModule(env.action_spec_unbatched, eps_init=1.0, eps_end=0.05, annealing_num_steps=frames // 2)
    loss = DQNLoss(qnet, action_space=env.action_spec_unbatched, delay_value=True, double_dqn=True)
    gamma = 0.99
    loss.make_value_estimator(gamma=gamma)
    target = SoftUpdate(loss, tau=s["tau"])
    opt = torch.optim.Adam(loss.parameters(), lr=s["lr"])
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=128)
    fpb = 128
    collector = Collector(env, TensorDictSequential(qnet, explore), frames_per_batch=fpb,
                          total_frames=frames // fpb * fpb, auto_register_policy_transforms=False)
    n_step = s.get("n_step", 1)
    for i, batch in enumerate(collector):
        callback_batch = batch
        if n_step > 1:
            batch = n_step_batch(batch, n_step, gamma)
        rb.extend(batch.reshape(-1))
        explore.step(batch.numel())
        if len(rb) >= 1000:
            dqn_updates(loss, opt, target, rb, 16)
        callback(i, callback_batch, None)
    collector.shutdown()


def check_dqn_knobs(method: str, tau: float | None, n_step: int) -> None:
    """``tau`` and ``n_step`` are dqn's knobs: refuse them for another method or out of range (ValueError)."""
    if tau is not None and (method != "dqn" or not 0.0 < tau <= 1.0):
        raise ValueError(f"tau applies to dqn only and must be in (0, 1], got tau {tau} for method {method!r}")
    if n_step != 1 and (method != "dqn" or not 1 <= n_step <= 8):
        raise ValueError(f"n_step applies to dqn only and must be in 1..8 (its batches hold 8 steps per robot), "
                         f"got n_step {n_step} for method {method!r}")


def run(method: str, seed: int, frames: int, task: str = "corridor", reward_scale: float = 1.0,
        entropy: float | None = None, eval_every: int = 0, kappa_max: float | None = None,
        lr: float | None = None, noise: float = 1.0, tau: float | None = None, n_step: int = 1) -> dict:
    """One training run and its evaluation. ``reward_scale`` multiplies the training rewards
    (TorchRL's ``RewardScaling``; the evaluation envs are unscaled), ``entropy`` overrides the
    entropy coefficient of every method but dqn (qirl: ``AmplificationLoss(entropy_coef=)``),
    ``kappa_max`` qirl's largest amplification step (default 0.95), ``lr`` the learning rate of any
    method (default: SETTINGS), ``noise`` the corridor's sensor noise factor (training and evaluation),
    ``tau`` dqn's soft target-update rate (default 0.05), ``n_step`` dqn's return length (default 1).
    ``eval_every`` > 0: also the greedy success of the same 32
    evaluation robots each time the frames pass a multiple of it (the learning curve, ``curve``:
    ``[frames, success, collision]`` rows; ``train_ends``: ``[frames, goals, collisions, time-outs]``
    of the training episodes that ended since the previous checkpoint). A greedy evaluation draws no random numbers and uses
    its own env, so the training run is the same with or without it."""
    import neural_comparison as nc
    import qirl_torch.neural as qn
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ProbabilisticActor
    from torchrl.objectives import ClipPPOLoss

    from qirl_torch.env_runner import reward_is_positive

    check_dqn_knobs(method, tau, n_step)
    torch.manual_seed(seed)
    env = make_task(task + "-train" if task.endswith("-es") else task, 16, seed, noise)
    if reward_scale != 1.0:
        from torchrl.envs import RewardScaling, TransformedEnv

        env = TransformedEnv(env, RewardScaling(loc=0.0, scale=reward_scale))
    spec = env.observation_spec["observation"]
    s = dict(SETTINGS[method])
    if entropy is not None and method != "dqn":
        s["ent"] = entropy
    if kappa_max is not None and method == "qirl":
        s["kappa_max"] = kappa_max
    if lr is not None:
        s["lr"] = lr
    if tau is not None:
        s["tau"] = tau
    if n_step != 1:
        s["n_step"] = n_step
    if method == "dqn":
        actor = q_value_actor(env)
    elif method in ("ppo", "ppo-ortho"):
        logits = nc.mlp(spec, env.action_spec.space.n, 64)
        if method == "ppo-ortho":
            orthogonal_init_(logits, s["out_gain"])
        actor = ProbabilisticActor(TensorDictModule(logits, ["observation"], ["logits"]),
                                   in_keys=["logits"], distribution_class=torch.distributions.Categorical,
                                   spec=env.action_spec, return_log_prob=True)
    else:
        actor = qn.amplitude_actor(env, hidden=(64, 64), seed=seed)
    from tensordict.nn import InteractionType

    curve, eval_s = [], 0.0
    train_ends, ends = [], torch.zeros(3, dtype=torch.int64)  # the training episodes' ends: goal, collision, time-out

    def checkpoint(step, batch, losses):  # batches are all of batch.numel() frames
        nonlocal eval_s, ends
        if eval_every <= 0:
            return
        frames_done = (step + 1) * batch.numel()
        nxt = batch.get("next")
        term, trunc = nxt.get("terminated").reshape(-1), nxt.get("truncated").reshape(-1)
        r = nxt.get("reward").reshape(-1)
        goal = reward_is_positive(nxt, r, term)  # the project's success rule; a negative terminal reward: collision
        ends += torch.stack([goal.sum(), (term & (r < 0)).sum(), (trunc & ~term).sum()])
        if frames_done // eval_every > (frames_done - batch.numel()) // eval_every:
            train_ends.append([frames_done, *ends.tolist()])
            ends = torch.zeros(3, dtype=torch.int64)
            t = time.time()
            ev = qn.evaluate_policy(make_task(task, 32, 10_000 + seed, noise), actor)
            curve.append([frames_done, float(ev["success"].float().mean()), float(ev["collision"].float().mean())])
            eval_s += time.time() - t

    t0 = time.time()
    if method == "dqn":
        train_dqn(env, actor, frames, s, checkpoint)
    else:
        critic = qn.value_operator(qn.ValueNetwork.from_spec(spec, hidden=(64, 64)))
        if method == "qirl":
            loss = qn.AmplificationLoss(actor, critic, k=s["k"], kappa_max=s.get("kappa_max", 0.95),
                                          entropy_coef=s.get("ent", 0.0))
        else:
            loss = ClipPPOLoss(actor, critic, entropy_coeff=s["ent"], normalize_advantage=True)
        loss.make_value_estimator(gamma=0.99, lmbda=0.95)
        opt = torch.optim.Adam(loss.parameters(), lr=s["lr"], eps=1e-5)
        qn.train_on_policy(env, actor, loss, opt, total_frames=frames, frames_per_batch=2048,
                           generator=torch.Generator().manual_seed(seed), callback=checkpoint)
    train_s = time.time() - t0 - eval_s

    ev = qn.evaluate_policy(make_task(task, 32, 10_000 + seed, noise), actor)
    ev_s = qn.evaluate_policy(make_task(task, 32, 20_000 + seed, noise), actor, mode=InteractionType.RANDOM)
    return {"task": task, "method": method, "seed": seed, "frames": frames, "setting": s, "reward_scale": reward_scale,
            **({"noise": noise} if noise != 1.0 else {}),
            "train_s": train_s,
            "success": float(ev["success"].float().mean()), "collision": float(ev["collision"].float().mean()),
            "sampled_success": float(ev_s["success"].float().mean()),
            "sampled_collision": float(ev_s["collision"].float().mean()),
            **({"curve": curve, "eval_s": eval_s, "train_ends": train_ends} if eval_every > 0 else {})}


def check_args(p: argparse.ArgumentParser, a: argparse.Namespace) -> tuple[list[str], list[int]]:
    """Refuse bad arguments before any run, naming the value (``p.error`` exits with status 2); return
    (methods, seeds)."""
    import math

    methods = [m for m in a.methods.split(",") if m]
    for m in methods:
        if m not in SETTINGS:
            p.error(f"unknown method {m!r}; valid: {', '.join(SETTINGS)}")
    if not methods:
        p.error(f"--methods names no method, got {a.methods!r}")
    try:
        seeds = [int(x) for x in a.seeds.split(",")]
    except ValueError:
        p.error(f"--seeds must be a comma list of integers, got {a.seeds!r}")
    if a.eval_every < 0:
        p.error(f"--eval-every must be >= 0, got {a.eval_every}")
    for name, v in {"--reward-scale": a.reward_scale, "--lr": a.lr}.items():
        if v is not None and not (math.isfinite(v) and v > 0):
            p.error(f"{name} must be a finite number > 0, got {v}")
    for name, v in {"--noise": a.noise, "--entropy": a.entropy}.items():
        if v is not None and not (math.isfinite(v) and v >= 0):
            p.error(f"{name} must be a finite number >= 0, got {v}")
    if a.kappa_max is not None and not 0 <= a.kappa_max < 1:   # AmplificationLoss's range
        p.error(f"--kappa-max must be in [0, 1), got {a.kappa_max}")
    for m in methods:
        try:
            check_dqn_knobs(m, a.tau, a.n_step)
        except ValueError as e:
            p.error(f"--tau / --n-step: {e}")
    return methods, seeds


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--methods", default=",".join(SETTINGS), help=f"comma list of {', '.join(SETTINGS)}")
    p.add_argument("--seeds", default="0,1", help="comma list of seeds (default 0,1)")
    p.add_argument("--frames", type=positive_int, default=200_000, help="frames per run (default 2e5)")
    p.add_argument("--task", default="corridor", choices=TASKS, help="robot task (default corridor: room north 0)")
    p.add_argument("--out", default="outputs/corridor_pilot.jsonl", help="JSON-lines file (appended)")
    p.add_argument("--reward-scale", type=float, default=1.0, help="training rewards x this (default 1; e.g. 0.01)")
    p.add_argument("--entropy", type=float, default=None,
                   help="entropy coefficient of qirl / ppo / amp-ppo (default: theirs, 0 for qirl and ppo)")
    p.add_argument("--kappa-max", type=float, default=None, help="qirl's kappa_max (default 0.95)")
    p.add_argument("--lr", type=float, default=None, help="learning rate of every method (default: SETTINGS)")
    p.add_argument("--noise", type=float, default=1.0,
                   help="sensor-noise factor of the corridor tasks, training and evaluation (default 1; 0 noiseless)")
    p.add_argument("--tau", type=float, default=None, help="dqn's soft target-update rate (default 0.05)")
    p.add_argument("--n-step", type=int, default=1, help="dqn's n-step return length, 1-8 (default 1)")
    p.add_argument("--eval-every", type=int, default=0,
                   help="greedy evaluation every this many frames, the learning curve (default 0: only at the end)")
    a = p.parse_args(argv)
    methods, seeds = check_args(p, a)
    torch.set_num_threads(1)
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    for seed in seeds:
        for m in methods:
            res = run(m, seed, a.frames, a.task, a.reward_scale, a.entropy, a.eval_every, a.kappa_max, a.lr, a.noise, a.tau, a.n_step)
            with open(a.out, "a") as f:
                f.write(json.dumps(res) + "\n")
            print(json.dumps(res), flush=True)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
