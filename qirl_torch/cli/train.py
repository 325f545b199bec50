"""``qirl train``: train a batch of learners on one env and write a run directory."""

from __future__ import annotations

import argparse
import math
import os
import textwrap

from . import common
from .common import UsageError

DESCRIPTION = """\
Train one configuration on one environment. Every combination of the hyperparameter values you
give (comma lists are grid axes) x --seeds runs in ONE batch (tabular: a TabularLearner; navigation:
a NavRunner, one C call per step).

ENV is one of: {envs}.

Writes <out>/<name>-<timestamp>/ with config.json (resolved configuration, command, versions),
metrics/ (TorchRL CSV logger: one CSV per metric, x = lockstep steps for tabular runs, robot-steps
per learner for navigation runs), checkpoints/ and figures/curves.png, and lists the files at the end.

Examples:
  qirl train markov58 --config judged-action --eta 0.01,0.05 --seeds 20 --episodes 500
  qirl train FrozenLake-v1 --env-kwarg is_slippery=false --config q-learning --eta 0.2 --gamma 0.95
  qirl train qirl/GridWander-v0 --config judged-action --eta 0.1 --seeds 4 --frames 1e5
  qirl train --resume outputs/markov58-judged-action-20261217-010203      # continue exactly
"""

#: metrics over each learner's last WINDOW recorded episodes (a function of the learner state only,
#: so that a resumed run logs what an uninterrupted one does)
WINDOW = 10


def add_parser(sub) -> None:
    from ..configs import DEFAULT_CONFIGURATION
    from ..hyperparameters import Hyperparameters

    p = sub.add_parser("train", help="train a configuration on an environment (writes a run directory)",
                       description=DESCRIPTION.format(envs=textwrap.fill(common.ENV_HELP, 96, subsequent_indent="")),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("env", nargs="?", metavar="ENV", help="the environment (see above); omit with --resume")
    p.add_argument("--config", default=DEFAULT_CONFIGURATION, metavar="NAME", help=common.method_help())
    budget = p.add_argument_group("budget")
    budget.add_argument("--episodes", type=common.positive_int, default=None,
                        help="tabular: episodes per learner (default 1000)")
    budget.add_argument("--frames", type=common.positive_int, default=None,
                        help="navigation: robot-steps per learner, e.g. 1e5 (default 100000)")
    budget.add_argument("--max-episode-steps", type=common.positive_int, default=None,
                        help="episode time limit (truncation); default: markov58/random graphs 100, Gymnasium the "
                             "env's registered limit (200 if none), GridNav 1000, GridWander 10000, Corridor 400")
    budget.add_argument("--max-steps", type=common.positive_int, default=None, metavar="N",
                        help="stop (with a checkpoint) once the run has made N lockstep steps in all; "
                             "--resume continues it")
    env = p.add_argument_group("environment")
    env.add_argument("--env-kwarg", action="append", default=[], metavar="KEY=VALUE",
                     help="keyword for gymnasium.make, repeatable: --env-kwarg is_slippery=false --env-kwarg map_name=8x8")
    env.add_argument("--start-state", default=None, metavar="S[,S...]",
                     help="start states (a grid axis); default: state 0 (S1) on markov58 and random graphs, a draw "
                          "from the env's initial distribution (with --env-seed) per learner on Gymnasium envs")
    env.add_argument("--env-seed", type=int, default=0,
                     help="seed of the start-state draws (Gymnasium) or of the navigation env's generator (default 0)")
    env.add_argument("--robots", type=common.positive_int, default=1,
                     help="navigation: robots per learner, all feeding its one table (default 1, the paper's)")
    common.add_hparam_flags(p, Hyperparameters.DEFAULTS)
    run = p.add_argument_group("execution and output")
    run.add_argument("--backend", default="auto", choices=("auto", "readable", "fused", "compiled", "native"),
                     help="tabular stepping backend (default auto: the C kernel on CPUs where it builds)")
    run.add_argument("--device", default="cpu", help="torch device of tabular runs, e.g. cpu, cuda (default cpu); "
                                                     "navigation runs on the CPU")
    run.add_argument("--log-every", type=common.positive_int, default=1024, metavar="STEPS",
                     help="lockstep steps between metric rows and checkpoints (default 1024)")
    run.add_argument("--logger", default="csv", choices=("csv", "tensorboard", "wandb", "mlflow", "auto"),
                     help="TorchRL logger for metrics/ (qirl_torch.torchrl.logging.make_logger; default csv, which "
                          "qirl plot reads; tensorboard, wandb, mlflow need their package; auto: tensorboard if "
                          "installed, else csv)")
    run.add_argument("--name", default=None, help="run name (default ENV-CONFIG)")
    run.add_argument("--out", default="outputs", help="parent folder of the run directory (default outputs)")
    run.add_argument("--resume", default=None, metavar="RUN_DIR",
                     help="continue a run from its last checkpoint, exactly (tabular runs)")
    run.add_argument("--quiet", action="store_true", help="no progress bar, only the final summary")
    p.set_defaults(func=main)


# ------------------------------------------------------------------ configuration
def resolve(args) -> dict:
    """The resolved configuration (what config.json holds) from the command line."""
    if args.env is None:
        raise UsageError("train: give ENV (e.g. markov58) or --resume RUN_DIR")
    method = common.canonical_method(args.config)
    env_kwargs = common.parse_env_kwargs(args.env_kwarg)
    task = common.load_env(args.env, env_kwargs, args.max_episode_steps)
    from ..hyperparameters import Hyperparameters

    defaults = {**Hyperparameters.DEFAULTS, **common.method_hyperparameters(method)}
    axes = common.hparam_axes(args, defaults)
    cfg = {"kind": task.kind, "env": args.env, "env_kwargs": env_kwargs, "config": method,
           "max_episode_steps": task.max_episode_steps, "env_seed": args.env_seed, "log_every": args.log_every,
           "logger": args.logger, "window": WINDOW}
    starts = None
    if args.start_state is not None:
        if task.kind == "nav":
            raise UsageError("--start-state is for tabular envs (navigation resets draw starts from the env)")
        axes = {"start_state": common.parse_list(args.start_state, int, "--start-state"), **axes}
    elif task.kind == "tabular" and task.starts is None:
        B = math.prod(len(v) for v in axes.values())
        starts = common.draw_starts(task, B, args.env_seed)
    if task.kind == "tabular":
        if args.frames is not None:
            raise UsageError(f"--frames is for navigation envs; {args.env} is tabular: use --episodes")
        cfg.update(episodes=args.episodes or 1000, backend=args.backend, device=args.device)
    else:
        if args.episodes is not None:
            raise UsageError(f"--episodes is for tabular envs; {args.env} is a navigation env: use --frames")
        if args.device != "cpu":
            raise UsageError("navigation runs use the CPU (NavRunner is a C kernel); drop --device")
        if args.backend not in ("auto", "native"):
            raise UsageError("--backend is for tabular runs; navigation runs always use NavRunner's C kernel")
        cfg.update(frames=args.frames or 100_000, robots=args.robots)
    cfg.update(axes=axes, starts=starts)
    hp = common.build_hparams(axes, starts)
    cfg["learners"] = hp.batch_size
    cfg["hyperparameters"] = {k: v.tolist() for k, v in hp.state_dict().items()}
    return cfg


def hparams_of(cfg):
    return common.build_hparams(cfg["axes"], cfg.get("starts"))


# ------------------------------------------------------------------ tabular
def build_tabular(cfg):
    """(task, learner) of a resolved tabular configuration; the same objects on every call."""
    import torch

    from ..learner import TabularLearner

    task = common.load_env(cfg["env"], cfg["env_kwargs"], cfg["max_episode_steps"])
    device = cfg.get("device", "cpu")
    try:
        device = torch.device(device)
    except RuntimeError:
        raise UsageError(f"--device: {device!r} is not a torch device") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"--device {device}: CUDA is not available here")
    mdp = task.mdp.to(device)
    algorithm = common.make_algorithm(cfg["config"], mdp)
    try:
        learner = TabularLearner(mdp, algorithm, hparams_of(cfg), cfg["episodes"], cfg["max_episode_steps"],
                                 goal_states=common.goal_states(mdp), backend=cfg["backend"])
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return task, learner


def greedy_values(learner):
    """(greedy value, optimal value) at each learner's start, float64 ``[B]`` each (exact, on the model)."""
    return greedy_values_of(learner.mdp, learner.greedy_actions(), learner.hp)


def greedy_values_of(mdp, greedy, hp):
    """:func:`greedy_values` for greedy actions ``[B, S]`` and their hyperparameters."""
    import torch

    from qirl_envs.tabular import evaluate_policy, value_iteration

    B = greedy.shape[0]
    v = torch.empty(B, dtype=torch.float64, device=greedy.device)
    v_star = torch.empty_like(v)
    for g in torch.unique(hp.gamma).tolist():
        sel = (hp.gamma == g).nonzero().flatten()
        gamma = min(g, 1.0 - 1e-9)  # gamma = 1 has no value where a policy loops forever
        v[sel] = evaluate_policy(mdp, greedy[sel], gamma)[torch.arange(len(sel)), hp.start_state[sel]].to(v.dtype)
        v_star[sel] = value_iteration(mdp, gamma)[0][hp.start_state[sel]].to(v.dtype)
    return v, v_star


def window_metrics(steps, returns, success, done, window: int = WINDOW) -> dict:
    """Means over learners of each learner's last ``window`` recorded episodes (learners with none
    are left out)."""
    import torch

    E = steps.shape[1]
    idx = torch.arange(E, device=steps.device)[None, :]
    d = done[:, None]
    sel = (idx < d) & (idx >= d - window)
    n = sel.sum(1)
    have = n > 0
    out = {"episodes": float(done.double().mean())}
    if bool(have.any()):
        for name, rec in (("return", returns), ("success", success), ("episode_steps", steps)):
            per = (rec.double() * sel).sum(1)[have] / n[have]
            out[name] = float(per.mean())
    return out


def tabular_metrics(learner) -> dict:
    st = learner.state
    done = st["episode"].clamp_max(learner.num_episodes)
    m = window_metrics(st["steps"], st["returns"], st["success"], done)
    v, v_star = greedy_values(learner)
    m["greedy_value"] = float(v.mean())
    m["greedy_optimal"] = float(((v_star - v) <= 1e-6 * v_star.abs().clamp_min(1e-9)).double().mean())
    m["finished"] = float(st["finished"].double().mean())
    return m


def run_tabular(run, cfg, learner, args, resumed: bool) -> dict:
    from ..torchrl.logging import log_metrics
    from ..run_dir import progress

    ckpt = run.file("checkpoints", "learner.pt")
    logger = run.logger("train", cfg.get("logger", "csv"))
    E, every = learner.num_episodes, cfg["log_every"]
    bar = progress(total=E, desc=f"{cfg['config']} on {cfg['env']}", quiet=args.quiet, unit="episode")
    st = learner.state
    if not resumed:
        log_metrics(logger, tabular_metrics(learner), step=0)
    bar.update(int(st["episode"].clamp_max(E).double().mean()))
    saved = learner.counter
    try:
        while not bool(st["finished"].all()):
            counter = learner.counter
            if args.max_steps is not None and counter >= args.max_steps:
                break
            target = (counter // every + 1) * every
            if args.max_steps is not None:
                target = min(target, args.max_steps)
            learner.run(max_steps=target - counter)
            learner.save_checkpoint(ckpt)
            saved = learner.counter
            metrics = tabular_metrics(learner)
            log_metrics(logger, metrics, step=learner.counter)
            bar.update(int(metrics["episodes"]) - bar.n)  # mean episodes done per learner
            bar.set_postfix(ret=f"{metrics.get('return', float('nan')):.3g}", opt=f"{metrics['greedy_optimal']:.2f}")
    except KeyboardInterrupt:
        bar.close()
        print(f"\ninterrupted; the checkpoint holds lockstep step {saved}: continue exactly with "
              f"qirl train --resume {run.path}")
        raise
    finally:
        bar.close()
    learner.save_checkpoint(ckpt)
    final = tabular_metrics(learner)
    final["lockstep_steps"] = learner.counter
    final["backend"] = learner.backend
    return final


# ------------------------------------------------------------------ navigation
def build_nav(cfg):
    from ..nav_runner import NavRunner

    task = common.load_env(cfg["env"], {}, cfg["max_episode_steps"])
    disc = common.discretizer_for(task)
    hp = hparams_of(cfg)
    L, R = hp.batch_size, cfg["robots"]
    env = common.make_nav_env(task, L * R, cfg["env_seed"])
    algorithm = common.make_algorithm(cfg["config"], None, disc.num_states, env.core.num_actions)
    lock = math.ceil(cfg["frames"] / R)
    episodes = lock * R // 2 + R + 100  # records: a collision ends an episode after >= 1 step (not at reset)
    try:
        runner = NavRunner(env, algorithm, hp, episodes, disc, robots_per_learner=R)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return task, runner, lock


def run_nav(run, cfg, runner, lock, args) -> dict:
    """Train in segments of ``log_every`` lockstep steps; after each, the whole runner goes to
    ``checkpoints/runner.pt`` (:meth:`NavRunner.save_checkpoint`, so ``--resume`` continues
    exactly) and a metric row is logged."""
    from ..checkpoint_io import write_checkpoint
    from ..run_dir import progress
    from ..torchrl.logging import log_metrics

    logger = run.logger("train", cfg.get("logger", "csv"))
    ckpt = run.file("checkpoints", "runner.pt")
    R, every = cfg["robots"], cfg["log_every"]
    stop = lock if args.max_steps is None else min(lock, args.max_steps)
    bar = progress(total=lock * R, desc=f"{cfg['config']} on {cfg['env']}", quiet=args.quiet, unit="frame")
    bar.update(runner.counter * R)

    def metrics():
        st = runner.state
        done = st["episode"].clamp_max(runner.num_episodes)
        m = window_metrics(st["steps"], st["returns"], st["success"], done, window=max(WINDOW, R))
        coll = st["rec_terminated"].bool() & ~st["success"].bool()
        total = done.sum().clamp_min(1)
        m["collision_rate"] = float(coll.sum() / total)
        return m

    saved = runner.counter
    try:
        while runner.counter < stop:
            target = min((runner.counter // every + 1) * every, stop)
            runner.run(max_steps=target - runner.counter)
            runner.save_checkpoint(ckpt)
            saved = runner.counter
            log_metrics(logger, metrics(), step=runner.counter * R)
            bar.update(runner.counter * R - bar.n)
            if bool(runner.state["finished"].bool().all()):
                break
    except KeyboardInterrupt:
        bar.close()
        print(f"\ninterrupted; the checkpoint holds lockstep step {saved}: continue exactly with "
              f"qirl train --resume {run.path}")
        raise
    finally:
        bar.close()
    if bool(runner.state["finished"].bool().any()):
        raise RuntimeError("a learner ran out of episode records (raise --frames' record budget)")
    runner.save_checkpoint(ckpt)
    write_checkpoint({"kind": "nav", "tables": dict(runner.tables), "counter": runner.counter,
                      "hparams": runner.hp.state_dict()}, run.file("checkpoints", "tables.pt"))
    final = metrics()
    final["frames"] = runner.counter * R
    return final


# ------------------------------------------------------------------ entry
def main(args) -> int:
    from ..run_dir import RunDir

    if args.resume:
        if args.env is not None:
            raise UsageError("--resume takes everything from RUN_DIR/config.json; do not give ENV as well")
        run = RunDir.open(args.resume)
        cfg = run.read_config()
        if cfg.get("kind") == "tabular":
            task, learner = build_tabular(cfg)
            learner.load_checkpoint(os.path.join(run.path, "checkpoints", "learner.pt"))
            counter = learner.counter
        else:
            task, runner, lock = build_nav(cfg)
            runner.load_checkpoint(os.path.join(run.path, "checkpoints", "runner.pt"))
            counter = runner.counter
        print(f"resuming {run.path} at lockstep step {counter}")
    else:
        cfg = resolve(args)
        name = args.name or f"{cfg['env'].replace('/', '-').replace(':', '')}-{cfg['config']}"
        if cfg["kind"] == "tabular":
            task, learner = build_tabular(cfg)  # errors before any folder is made
            cfg["resolved_backend"] = learner.backend
        else:
            task, runner, lock = build_nav(cfg)
        run = RunDir.create(name, args.out)
        run.write_config(cfg)
    if cfg["kind"] == "tabular":
        print(f"{cfg['learners']} learners x {cfg['episodes']} episodes of {cfg['config']} on {cfg['env']} "
              f"({learner.backend} backend)")
        final = run_tabular(run, cfg, learner, args, resumed=bool(args.resume))
        if not bool(learner.state["finished"].all()):
            print(f"stopped at lockstep step {learner.counter} (--max-steps); continue with: qirl train --resume {run.path}")
    else:
        print(f"{cfg['learners']} learners x {cfg['robots']} robots, {cfg['frames']} frames per learner of "
              f"{cfg['config']} on {cfg['env']}")
        final = run_nav(run, cfg, runner, lock, args)
        if runner.counter < lock and not bool(runner.state["finished"].bool().all()):
            print(f"stopped at lockstep step {runner.counter} (--max-steps); continue with: qirl train --resume {run.path}")
    summary(run, cfg, final)
    return 0


def summary(run, cfg, final: dict) -> None:
    import json

    from .plot import plot_runs

    with open(run.file("metrics", "summary.json"), "w") as fh:
        json.dump(final, fh, indent=1)
    if any(f.endswith(".csv") for f in run.metric_files()):  # qirl plot reads the CSV logger's files
        plot_runs([run.path], run.file("figures", "curves.png"))
    text = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in final.items())
    print(f"final (means over learners, last {cfg.get('window', WINDOW)} episodes each): {text}")
    run.announce()
