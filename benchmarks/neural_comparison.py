"""Neural QiRL against TorchRL's DQN and PPO on the corridor robot and the grid world (same frame budget).

Usage (from the repository root; one CPU thread per run):

    OMP_NUM_THREADS=1 RL_LOGGING_LEVEL=WARNING .venv/bin/python benchmarks/neural_comparison.py \
        --out benchmarks/neural_comparison_results.json            # main table + robustness
    .venv/bin/python benchmarks/neural_comparison.py --report benchmarks/neural_comparison_results.json
                                                                    # table (markdown) + docs/img PNGs

Each run: ``torch.manual_seed(seed)``, the env seeded with ``seed``, ``--frames`` frames collected
by TorchRL's ``Collector`` from ``--envs`` robots, then a greedy (DETERMINISTIC) evaluation of
``--eval-robots`` robots on a fresh env seeded ``10_000 + seed`` to the end of their first
episode: success rate, steps to goal (successful episodes), collision rate. 95% CIs over seeds by
``scipy.stats.bootstrap`` (percentile, 2000 resamples, fixed random_state). Learning curves: the
success rate of the episodes that end in each training batch (measured on the training
robots, exploration on).

Methods (same networks: two hidden tanh layers of ``--hidden``, observations standardised by the
spec bounds):
* ``qirl``: :class:`qirl_torch.neural.NeuralQiRLLoss` (target-probability rule, TD-error evidence,
  shrink on, k = 0.02, kappa_max = 0.5), Adam.
* ``qirl-k0.2`` (not in the default ``--methods``): the same with k = 0.2, kappa_max = 0.9, a
  setting chosen *after* seeing the ``qirl`` results (its policy barely left the uniform
  superposition), so it is tuned, not pre-registered.
* ``dqn``: ``QValueActor`` + ``EGreedyModule`` (1 -> 0.05 over half the budget), ``DQNLoss``
  (double DQN off, delay_value with ``SoftUpdate`` eps 0.99), replay buffer of 20k, 8 minibatches
  of 128 per batch, Adam.
* ``ppo``: ``ProbabilisticActor`` (Categorical) + ``ValueOperator``, ``GAE`` (gamma 0.99, lambda
  0.95), ``ClipPPOLoss`` (clip 0.2, entropy 0.01), 4 epochs of 4 minibatches per batch, Adam.
* ``tabular``: tabular QiRL in the configuration that was the library's default when this ran
  (``make_qirl("matched+shrink")``, k = 0.01, gamma 0.99, eta = 0.1 as in docs/envs.md; "lr x" scales eta) on the
  state index written by ``qirl_envs.DiscretizeObservation`` (see :func:`discretizer`), with
  ``qirl_torch.torchrl``'s ``qirl_policy`` / ``TabularUpdate`` / ``make_collector``. **One table
  shared by all robots** (``LearnerTables(..., num_learners=None)``), as the networks are trained
  on the pooled data of all robots; ``TabularUpdate`` applies a batch's transitions one at a time
  in the order (time step, robot), so two robots in the same state update it in turn.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

import torch
from torch import nn

warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=FutureWarning)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "examples"))


# ------------------------------------------------------------------------------------------ envs
def make_env(name: str, batch: int, seed: int, noise: float = 1.0):
    """``corridor``: target room north 0 (door 1 m east of the start), ``max_steps`` 100;
    ``grid``: sparse map, start-goal distance >= 60 cells, ``max_steps`` 150. ``noise`` scales the
    corridor's sensor noise (sigma_abs, sigma_rel, dropout of both sensors; 1 = the defaults)."""

    from qirl_envs import INFRARED, ULTRASONIC, CorridorEnv, GridNavEnv, office_floor_plan

    if name == "corridor":
        return CorridorEnv(batch, plan=office_floor_plan(target_room=("north", 0)), max_steps=100,
                           ultrasonic=ULTRASONIC.scaled(noise), infrared=INFRARED.scaled(noise), seed=seed)
    if name == "grid":
        return GridNavEnv(batch, maps="sparse", min_goal_distance=60.0, max_steps=150, seed=seed)
    raise ValueError(f"unknown env {name!r}")


def discretizer(env):
    """The discretisation of docs/envs.md. Corridor: each of the 6 fused ranges -> 3 bins (edges
    0.5 m, 1.5 m) x 8 bins of the bearing to the target room: 3^6 x 8 = 5832 states. Grid: 16
    ranges -> 8 sectors (minimum range within +-22.5 deg of each move) x 2 bins (edge 10 cells:
    blocked / free) x 8 goal-bearing bins: 2^8 x 8 = 2048 states."""
    import math

    from qirl_envs import CorridorEnv, RangeDiscretizer
    from qirl_envs.corridor import SENSOR_ANGLES_DEG

    if isinstance(env, CorridorEnv):
        return RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=8,
                                sensor_angles=[math.radians(a) for a in SENSOR_ANGLES_DEG])
    return RangeDiscretizer(16, sectors=8, edges=(10.0,), bearing_sectors=8)


class Standardise(nn.Module):
    def __init__(self, spec):
        super().__init__()
        from qirl_torch.neural.networks import _spec_norm

        loc, scale = _spec_norm(spec)
        self.register_buffer("loc", loc)
        self.register_buffer("scale", scale)

    def forward(self, x):
        return (x - self.loc) / self.scale


def mlp(spec, out: int, hidden: int):
    from torchrl.modules import MLP

    return nn.Sequential(Standardise(spec), MLP(in_features=spec.shape[-1], out_features=out, num_cells=[hidden, hidden],
                                                activation_class=nn.Tanh))


def episode_stats(batch) -> tuple[int, int]:
    """(episodes ended, successes) in a collector batch."""
    done = batch.get(("next", "done")).squeeze(-1)
    good = done & batch.get(("next", "terminated")).squeeze(-1) & (batch.get(("next", "reward")).squeeze(-1) > 0)
    return int(done.sum()), int(good.sum())


# ------------------------------------------------------------------------------------------ methods
def train_qirl(env, frames, fpb, lr, hidden, seed, k=0.02, kappa_max=0.5):
    from qirl_torch.neural import NeuralQiRLLoss, ValueNetwork, amplitude_actor, train_neural_qirl, value_operator

    actor = amplitude_actor(env, hidden=(hidden, hidden), seed=seed)
    value = value_operator(ValueNetwork.from_spec(env.observation_spec["observation"], hidden=(hidden, hidden)))
    loss = NeuralQiRLLoss(actor, value, gamma=0.99, rule="target_prob", evidence="advantage", k=k, kappa_max=kappa_max,
                          shrink=True)
    opt = torch.optim.Adam(loss.parameters(), lr=lr)
    curve = []
    train_neural_qirl(env, actor, loss, opt, total_frames=frames, frames_per_batch=fpb, updates_per_batch=4,
                      callback=lambda i, b, l: curve.append(episode_stats(b)))
    return actor, curve


def train_dqn(env, frames, fpb, lr, hidden, seed):
    from tensordict.nn import TensorDictSequential
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.modules import EGreedyModule, QValueActor
    from torchrl.objectives import DQNLoss, SoftUpdate

    from neural_cartpole import dqn_updates

    spec = env.observation_spec["observation"]
    A = env.action_spec.space.n
    qnet = QValueActor(mlp(spec, A, hidden), in_keys=["observation"], spec=env.action_spec_unbatched)
    greedy = EGreedyModule(env.action_spec_unbatched, eps_init=1.0, eps_end=0.05, annealing_num_steps=frames // 2)
    policy = TensorDictSequential(qnet, greedy)
    loss = DQNLoss(qnet, action_space=env.action_spec_unbatched, delay_value=True)
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, eps=0.99)
    opt = torch.optim.Adam(loss.parameters(), lr=lr)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(20_000), batch_size=128,
                                sampler=None)
    coll = Collector(env, policy, frames_per_batch=fpb, total_frames=frames, auto_register_policy_transforms=False)
    curve = []
    for batch in coll:
        curve.append(episode_stats(batch))
        rb.extend(batch.reshape(-1))
        greedy.step(batch.numel())
        if len(rb) >= 512:
            dqn_updates(loss, opt, updater, rb, 8)
    coll.shutdown()
    return qnet, curve


def train_ppo(env, frames, fpb, lr, hidden, seed):
    from tensordict.nn import TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.modules import ProbabilisticActor, ValueOperator
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    spec = env.observation_spec["observation"]
    A = env.action_spec.space.n
    actor = ProbabilisticActor(TensorDictModule(mlp(spec, A, hidden), in_keys=["observation"], out_keys=["logits"]),
                               in_keys=["logits"], distribution_class=torch.distributions.Categorical,
                               return_log_prob=True, spec=env.action_spec)
    critic = ValueOperator(mlp(spec, 1, hidden), in_keys=["observation"])
    adv = GAE(gamma=0.99, lmbda=0.95, value_network=critic)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.01)
    opt = torch.optim.Adam(loss.parameters(), lr=lr)
    coll = Collector(env, actor, frames_per_batch=fpb, total_frames=frames, auto_register_policy_transforms=False)
    g = torch.Generator().manual_seed(seed)
    curve = []
    for batch in coll:
        curve.append(episode_stats(batch))
        with torch.no_grad():
            adv(batch)
        flat = batch.reshape(-1)
        for _ in range(4):
            perm = torch.randperm(flat.numel(), generator=g)
            for idx in perm.chunk(4):
                out = loss(flat[idx])
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                opt.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                opt.step()
    coll.shutdown()
    return actor, curve


def train_tabular(env, frames, fpb, lr, hidden, seed):
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.envs import TransformedEnv

    from qirl_envs import DiscretizeObservation
    from qirl_torch import Hyperparameters
    from qirl_torch.configs import config_hyperparameters, make_qirl
    from qirl_torch.torchrl import LearnerTables, TabularUpdate, make_collector, qirl_policy

    disc = discretizer(env)
    denv = TransformedEnv(env, DiscretizeObservation(disc, out_key="state"))  # keeps "observation"
    mask = torch.ones(disc.num_states, env.action_spec.space.n, dtype=torch.bool)
    tables = LearnerTables(make_qirl("matched+shrink"), mask)  # one table shared by all robots
    hp = Hyperparameters.create(1, eta=lr, gamma=0.99, seed=seed, **config_hyperparameters("matched+shrink"))
    policy = qirl_policy(tables, hp, env=denv, in_keys=["state"])
    update = TabularUpdate(tables, hp)
    update.set_keys(observation="state")
    coll = make_collector(denv, policy, frames_per_batch=fpb, total_frames=frames)
    curve = []
    for batch in coll:
        curve.append(episode_stats(batch))
        update(batch)
    coll.shutdown()
    # evaluated on the raw env: discretise, then the table's most probable action
    return TensorDictSequential(TensorDictModule(disc, in_keys=["observation"], out_keys=["state"]), policy), curve


METHODS = {"qirl": train_qirl, "tabular": train_tabular, "dqn": train_dqn, "ppo": train_ppo,
           # chosen AFTER seeing the qirl results (not pre-registered): 10x k, kappa_max 0.9
           "qirl-k0.2": lambda *a: train_qirl(*a, k=0.2, kappa_max=0.9)}
LR = {"qirl": 1e-3, "tabular": 0.1, "dqn": 1e-3, "ppo": 1e-3, "qirl-k0.2": 1e-3}  # tabular: eta of V (eq. 13)


def run_one(method, env_name, seed, frames, envs, fpb, hidden, eval_robots, lr_scale=1.0, noise=1.0):
    from qirl_torch.neural import evaluate_policy

    torch.manual_seed(seed)
    env = make_env(env_name, envs, seed, noise)
    t0 = time.perf_counter()
    policy, curve = METHODS[method](env, frames, fpb, LR[method] * lr_scale, hidden, seed)
    train_s = time.perf_counter() - t0
    ev = evaluate_policy(make_env(env_name, eval_robots, 10_000 + seed, noise), policy)
    ok = ev["success"]
    return {"method": method, "env": env_name, "seed": seed, "frames": frames, "lr_scale": lr_scale, "noise": noise,
            "success": float(ok.float().mean()), "collision": float(ev["collision"].float().mean()),
            "steps_to_goal": float(ev["steps"][ok].float().mean()) if bool(ok.any()) else None,
            "curve": curve, "train_s": train_s}


# ------------------------------------------------------------------------------------------ report
def ci(values):
    import numpy as np
    from scipy.stats import bootstrap

    x = np.asarray([v for v in values if v is not None], dtype=float)
    if len(x) == 0:
        return float("nan"), float("nan"), float("nan"), 0
    if len(x) < 2 or np.all(x == x[0]):
        return float(x.mean()), float(x.mean()), float(x.mean()), len(x)
    r = bootstrap((x,), np.mean, confidence_level=0.95, n_resamples=2000, method="percentile", random_state=0)
    return float(x.mean()), float(r.confidence_interval.low), float(r.confidence_interval.high), len(x)


def report(path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = []
    for one in path.split(","):
        with open(one) as fh:
            rows += json.load(fh)["runs"]
    groups = {}
    for r in rows:
        groups.setdefault((r["env"], r["noise"], r["lr_scale"], r["method"]), []).append(r)
    print("| env | noise x | lr x | method | seeds | success | steps to goal (successes) | collisions | train s/run |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (env, noise, lr, m), rs in sorted(groups.items()):
        s = ci([r["success"] for r in rs])
        st = ci([r["steps_to_goal"] for r in rs])
        c = ci([r["collision"] for r in rs])
        fmt = lambda t: f"{t[0]:.2f} [{t[1]:.2f}, {t[2]:.2f}]"  # noqa: E731
        stf = f"{st[0]:.1f} [{st[1]:.1f}, {st[2]:.1f}] (n={st[3]})" if st[3] else "-"
        print(f"| {env} | {noise:g} | {lr:g} | {m} | {len(rs)} | {fmt(s)} | {stf} | {fmt(c)} | "
              f"{np.mean([r['train_s'] for r in rs]):.0f} |")
    img = os.path.join(ROOT, "docs", "img")
    for env in sorted({r["env"] for r in rows}):
        if not any((env, 1.0, 1.0, m) in groups for m in METHODS):
            continue  # no noise x1 / lr x1 runs here (a robustness-only file): keep the existing PNG
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for m in METHODS:
            rs = groups.get((env, 1.0, 1.0, m))
            if not rs:
                continue
            curves = []
            for r in rs:
                c = np.array(r["curve"], dtype=float)
                # success fraction of episodes ended in a window of 5 batches
                k = 5
                ends = np.convolve(c[:, 0], np.ones(k), "valid")
                goods = np.convolve(c[:, 1], np.ones(k), "valid")
                curves.append(np.where(ends > 0, goods / np.maximum(ends, 1), 0.0))
            curves = np.array(curves)
            x = (np.arange(curves.shape[1]) + 5) * rs[0]["frames"] / len(rs[0]["curve"])
            mean = curves.mean(0)
            se = curves.std(0, ddof=1) / np.sqrt(len(curves)) if len(curves) > 1 else 0 * mean
            ax.plot(x, mean, label=f"{m} ({len(rs)} seeds)")
            ax.fill_between(x, mean - 1.96 * se, mean + 1.96 * se, alpha=0.2)
        ax.set_xlabel("frames")
        ax.set_ylabel("training success rate")
        ax.set_title(f"{env}: success of training episodes (mean, 95% normal band)")
        ax.set_ylim(-0.02, 1.02)
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(img, f"neural_curves_{env}.png"), dpi=110)
        plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "neural_comparison_results.json"))
    p.add_argument("--report", default=None, help="only print the table and draw the curves from these results files (comma-separated)")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--frames", type=int, default=12_288)
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--frames-per-batch", type=int, default=256)
    p.add_argument("--hidden", type=int, default=32)
    p.add_argument("--eval-robots", type=int, default=32)
    p.add_argument("--methods", default="qirl,tabular,dqn,ppo")
    p.add_argument("--main-envs", default="corridor,grid")
    p.add_argument("--noise", default="0,4", help="extra corridor sensor-noise factors (robustness)")
    p.add_argument("--lr-scales", default="0.3,3", help="extra learning-rate factors (robustness, corridor)")
    args = p.parse_args(argv)
    if args.report:
        report(args.report)
        return
    torch.set_num_threads(1)
    methods = args.methods.split(",")
    configs = [(e, 1.0, 1.0) for e in args.main_envs.split(",") if e]
    configs += [("corridor", float(n), 1.0) for n in args.noise.split(",") if n]
    configs += [("corridor", 1.0, float(s)) for s in args.lr_scales.split(",") if s]
    runs = []
    if os.path.exists(args.out):  # resume
        with open(args.out) as fh:
            runs = json.load(fh)["runs"]
    done = {(r["method"], r["env"], r["seed"], r["noise"], r["lr_scale"]) for r in runs}
    for env_name, noise, lr in configs:
        for seed in range(args.seeds):
            for m in methods:
                if (m, env_name, seed, noise, lr) in done:
                    continue
                r = run_one(m, env_name, seed, args.frames, args.envs, args.frames_per_batch, args.hidden,
                            args.eval_robots, lr, noise)
                runs.append(r)
                print(f"{env_name} noise={noise} lr={lr} {m} seed={seed}: success {r['success']:.2f} "
                      f"collision {r['collision']:.2f} steps {r['steps_to_goal']} ({r['train_s']:.0f} s)", flush=True)
                with open(args.out + ".tmp", "w") as fh:
                    json.dump({"args": vars(args), "runs": runs}, fh)
                os.replace(args.out + ".tmp", args.out)
    report(args.out)


if __name__ == "__main__":
    sys.exit(main())
