"""``qirl sweep``: configurations x hyperparameters on a tabular env, batched, optionally as Ray tasks."""

from __future__ import annotations

import argparse
import json
import os

from . import common
from .common import UsageError

DESCRIPTION = """\
Run several configurations over a hyperparameter grid on one tabular env. Each configuration's
learners (every combination of the comma-separated values x --seeds) run as ONE TabularLearner
batch on this machine, or, with --ray, split into chunks of --chunk-size learners run as Ray tasks
(qirl_torch.distributed.run_study: the merged result equals the one-batch run, learner for learner).

ENV is a tabular env: markov58, random-graph:SEED, or a Gymnasium toy_text id (FrozenLake-v1,
FrozenLake8x8-v1, Taxi-v4, CliffWalking-v1, CliffWalkingSlippery-v1).

Writes <out>/<name>-<timestamp>/: config.json, metrics/<config>/scalars/*.csv (per-episode means
over the learners, x = episode), metrics/sweep.json (per learner: hyperparameters, exact greedy
value, whether optimal), figures/curves.png; prints a table per configuration and grid point.

Examples:
  qirl sweep markov58 --configs judged-action,paper,q-learning --eta 0.01,0.05,0.1 --seeds 20 --episodes 500
  qirl sweep Taxi-v4 --configs judged-action,td0 --seeds 64 --ray local
  qirl sweep markov58 --configs judged-action --seeds 1000 --ray auto --chunk-size 256   # an existing cluster
"""


def add_parser(sub) -> None:
    from ..configs import DEFAULT_CONFIGURATION
    from ..hyperparameters import Hyperparameters

    p = sub.add_parser("sweep", help="configurations x hyperparameter grid, batched (or as Ray tasks)",
                       description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("env", metavar="ENV", help="a tabular env (see above)")
    p.add_argument("--configs", default=f"{DEFAULT_CONFIGURATION},q-epsilon", metavar="NAME[,NAME...]",
                   help=f"comma-separated (default {DEFAULT_CONFIGURATION},q-epsilon). " + common.method_help())
    p.add_argument("--episodes", type=common.positive_int, default=1000, help="episodes per learner (default 1000)")
    p.add_argument("--max-episode-steps", type=common.positive_int, default=None,
                   help="episode time limit (default as qirl train)")
    p.add_argument("--env-kwarg", action="append", default=[], metavar="KEY=VALUE", help="keyword for gymnasium.make")
    p.add_argument("--start-state", default=None, metavar="S[,S...]",
                   help="start states (a grid axis); default as qirl train")
    p.add_argument("--env-seed", type=int, default=0, help="seed of the start-state draws of Gymnasium envs (default 0)")
    common.add_hparam_flags(p, Hyperparameters.DEFAULTS)
    g = p.add_argument_group("execution and output")
    g.add_argument("--backend", default="auto", choices=("auto", "readable", "fused", "compiled", "native"),
                   help="stepping backend (default auto)")
    g.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run chunks as Ray tasks: 'local' starts a local Ray instance, anything else is passed to "
                        "ray.init(address=...) (e.g. auto, ray://host:10001); needs pip install 'qirl-torch[ray]'")
    g.add_argument("--chunk-size", type=common.positive_int, default=16384,
                   help="learners per Ray task (rounded up to a multiple of 64; default 16384)")
    g.add_argument("--name", default=None, help="run name (default sweep-ENV)")
    g.add_argument("--out", default="outputs", help="parent folder of the run directory (default outputs)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def _start_ray(address: str):
    try:
        import ray
    except ImportError:
        raise UsageError("--ray needs Ray: pip install 'qirl-torch[ray]'") from None
    if address == "local":
        ray.init(num_cpus=os.cpu_count() or 1, include_dashboard=False, ignore_reinit_error=True,
                 log_to_driver=False)
    else:
        try:
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        except ConnectionError as exc:
            raise UsageError(f"--ray {address}: cannot connect ({exc})") from None
    return ray


def curves(result, episodes: int, points: int = 50) -> dict:
    """Per-episode means over the learners at up to ``points`` episodes: {metric: (x, y)}."""
    import torch

    idx = torch.unique(torch.linspace(0, episodes - 1, min(points, episodes)).round().long())
    done = result.episodes_done[:, None] > idx[None, :]
    out = {}
    for name, rec in (("return", result.returns), ("success", result.success), ("episode_steps", result.steps)):
        vals = rec[:, idx].double()
        n = done.sum(0).clamp_min(1)
        out[name] = ((idx + 1).tolist(), ((vals * done).sum(0) / n).tolist())
    return out


def main(args) -> int:
    import torch

    from ..distributed import run_study
    from ..hyperparameters import Hyperparameters
    from ..learner import train
    from ..run_dir import RunDir, progress
    from ..torchrl.logging import log_metrics
    from .plot import plot_runs
    from .train import greedy_values_of

    methods = [common.canonical_method(m) for m in args.configs.split(",")]
    env_kwargs = common.parse_env_kwargs(args.env_kwarg)
    task = common.load_env(args.env, env_kwargs, args.max_episode_steps)
    if task.kind != "tabular":
        raise UsageError(f"qirl sweep runs tabular envs; {args.env} is a navigation env: use qirl train per configuration")
    base_axes = common.hparam_axes(args, Hyperparameters.DEFAULTS)
    if args.start_state is not None:
        base_axes = {"start_state": common.parse_list(args.start_state, int, "--start-state"), **base_axes}
    B = 1
    for v in base_axes.values():
        B *= len(v)
    starts = None if (args.start_state is not None or task.starts is not None) else common.draw_starts(task, B, args.env_seed)
    hps = {}
    for m in methods:
        axes = dict(base_axes)
        for k, v in common.method_hyperparameters(m).items():  # a configuration's fixed values unless swept
            if getattr(args, k, None) is None:
                axes[k] = [v]
        hps[m] = common.build_hparams(axes, starts)
    for m in methods:  # every algorithm can be built before anything runs
        common.make_algorithm(m, task.mdp)
    cfg = {"kind": "sweep", "env": args.env, "env_kwargs": env_kwargs, "configs": methods, "episodes": args.episodes,
           "max_episode_steps": task.max_episode_steps, "env_seed": args.env_seed, "axes": base_axes, "starts": starts,
           "learners_per_config": B, "backend": args.backend, "ray": args.ray, "chunk_size": args.chunk_size}
    run = RunDir.create(args.name or f"sweep-{args.env.replace('/', '-').replace(':', '')}", args.out)
    run.write_config(cfg)
    ray = _start_ray(args.ray) if args.ray else None
    goal = common.goal_states(task.mdp)
    table, per_learner = [], {}
    print(f"{len(methods)} configurations x {B} learners x {args.episodes} episodes on {args.env}"
          + (f", Ray tasks of {args.chunk_size} learners" if ray else ", one batch per configuration"))
    try:
        for m in progress(methods, desc="configurations", quiet=args.quiet, unit="config"):
            hp = hps[m]
            kw = dict(max_episode_steps=task.max_episode_steps, goal_states=goal, backend=args.backend)
            algorithm = common.make_algorithm(m, task.mdp)
            try:
                if ray:
                    res = run_study(task.mdp, algorithm, hp, args.episodes, chunk_size=args.chunk_size, executor="ray", **kw)
                else:
                    res = train(task.mdp, algorithm, hp, args.episodes, **kw)
            except ValueError as exc:
                raise UsageError(f"{m}: {exc}") from None
            logger = run.logger(m)
            for name, (xs, ys) in curves(res, args.episodes).items():
                for x, y in zip(xs, ys):
                    log_metrics(logger, {name: y}, step=x)
            greedy = algorithm.greedy_actions(res.tables, hp)
            v, v_star = greedy_values_of(task.mdp, greedy, hp)
            optimal = (v_star - v) <= 1e-6 * v_star.abs().clamp_min(1e-9)
            per_learner[m] = {"greedy_value": v.tolist(), "optimal_value": v_star.tolist(), "optimal": optimal.tolist(),
                              **{k: t.tolist() for k, t in hp.state_dict().items()}}
            # one row per grid point (all axes but the seed)
            keys = [k for k in base_axes if k != "seed" and len(base_axes[k]) > 1]
            point = torch.stack([getattr(hp, k).double() for k in keys], 1) if keys else torch.zeros(hp.batch_size, 1)
            for row in torch.unique(point, dim=0):
                sel = (point == row).all(1)
                label = ", ".join(f"{k} {x:g}" for k, x in zip(keys, row.tolist())) or "all"
                table.append((m, label, int(sel.sum()), float(optimal[sel].double().mean()), float(v[sel].mean())))
    finally:
        if ray and args.ray == "local":
            ray.shutdown()
    with open(run.file("metrics", "sweep.json"), "w") as fh:
        json.dump({"per_learner": per_learner,
                   "table": [dict(config=m, point=p, learners=n, fraction_optimal=f, greedy_value=g)
                             for m, p, n, f, g in table]}, fh)
    plot_runs([run.path], run.file("figures", "curves.png"))
    print(f"\n{'config':20s} {'grid point':28s} {'learners':>8s} {'optimal':>8s} {'greedy value':>13s}")
    for m, p, n, f, g in table:
        print(f"{m:20s} {p:28s} {n:8d} {f:8.3f} {g:13.4g}")
    run.announce()
    return 0
