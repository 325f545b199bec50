"""``qirl eval``: the greedy policies of a trained run, evaluated."""

from __future__ import annotations

import argparse
import json
import os

from . import common
from .common import UsageError

DESCRIPTION = """\
Evaluate the greedy (QiRL: most probable; baselines: argmax) policy of every learner of a run.

Tabular runs: exact, on the model: the greedy policy's value at the learner's start state
(a linear solve), the optimal value (value iteration), whether it is optimal, and the probability
of success within the episode time limit (termination with the task's largest terminal reward:
FrozenLake's goal, not a hole). Navigation runs: --episodes greedy episodes per learner from fresh
resets (success, collision, timeout) and a trajectory picture (figures/eval_trajectories.png).

Writes RUN_DIR/metrics/eval.json (and the picture) and lists them.

Example:
  qirl eval outputs/markov58-judged-action-20261217-010203
"""


def add_parser(sub) -> None:
    p = sub.add_parser("eval", help="greedy success and value of a trained run",
                       description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", metavar="RUN_DIR", help="a run directory written by qirl train")
    p.add_argument("--episodes", type=common.positive_int, default=20,
                   help="navigation: greedy episodes per learner (default 20)")
    p.add_argument("--seed", type=int, default=10_000, help="navigation: seed of the evaluation resets (default 10000)")
    p.add_argument("--trajectories", type=int, default=8, help="navigation: paths drawn (default 8, of learner 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def success_within(mdp, greedy, starts, goal, horizon: int):
    """P(the episode ends by a terminating transition into ``goal`` within ``horizon`` steps) under
    the deterministic policies ``greedy`` ``[B, S]`` from ``starts`` ``[B]``, float64 ``[B]``."""
    import torch

    B, S = greedy.shape
    rows = torch.arange(S, device=greedy.device)
    a = greedy.clamp_min(0)
    p = mdp.probs[rows[None, :], a].double()  # [B, S, K]
    nxt = mdp.next_state[rows[None, :], a]
    term = mdp.transition_terminated()[rows[None, :], a]
    hit = (term & goal[nxt]).double()
    cont = (~term).double()
    dist = torch.zeros(B, S, dtype=torch.float64, device=greedy.device)
    dist[torch.arange(B), starts] = 1.0
    live = (~mdp.terminal).double()[None, :]
    reached = torch.zeros(B, dtype=torch.float64, device=greedy.device)
    for _ in range(horizon):
        flow = dist.unsqueeze(-1) * p * live.unsqueeze(-1)  # terminal states are absorbing: no flow out
        reached += (flow * hit).sum((1, 2))
        dist = torch.zeros_like(dist).scatter_add_(1, nxt.reshape(B, -1), (flow * cont).reshape(B, -1))
    return reached


def eval_tabular(run, cfg) -> dict:
    from .train import build_tabular, greedy_values

    _, learner = build_tabular(cfg)
    learner.load_checkpoint(os.path.join(run.path, "checkpoints", "learner.pt"))
    v, v_star = greedy_values(learner)
    optimal = (v_star - v) <= 1e-6 * v_star.abs().clamp_min(1e-9)
    success = success_within(learner.mdp, learner.greedy_actions(), learner.hp.start_state,
                             common.goal_states(learner.mdp), cfg["max_episode_steps"])
    from ..evaluation import mean_ci, proportion_ci

    B = v.shape[0]
    out = {"learners": B, "lockstep_steps": learner.counter,
           "episodes_done": float(learner.state["episode"].clamp_max(learner.num_episodes).double().mean()),
           "greedy_value": mean_ci(v.cpu().numpy()), "optimal_value": mean_ci(v_star.cpu().numpy()),
           "fraction_optimal": proportion_ci(int(optimal.sum()), B),
           "greedy_success_probability": mean_ci(success.cpu().numpy()),
           "per_learner": {"greedy_value": v.tolist(), "optimal_value": v_star.tolist(),
                           "optimal": optimal.tolist(), "success_probability": success.tolist(),
                           **{k: cfg["hyperparameters"][k] for k in ("eta", "gamma", "epsilon", "start_state", "seed")}}}
    print(f"{cfg['config']} on {cfg['env']}: {B} learners after {out['episodes_done']:.0f} episodes (mean)")
    _print("greedy value at the start", out["greedy_value"])
    _print("optimal value at the start", out["optimal_value"])
    _print("fraction with an optimal greedy policy (Wilson 95 %)", out["fraction_optimal"])
    _print(f"P(success within {cfg['max_episode_steps']} steps), greedy", out["greedy_success_probability"])
    return out


def _print(what, ci) -> None:
    print(f"  {what:55s} {ci[0]:.4g}  [{ci[1]:.4g}, {ci[2]:.4g}]")


def rollouts(core, greedy, disc, learner, gen, max_steps: int, grid: bool, quiet: bool = True) -> dict:
    """Greedy episodes in the torch core: robot n follows ``greedy[learner[n]]``; returns success,
    collision bool ``[N]``, steps ``[N]``, paths (list of ``[T_n, 2]``) and goals ``[N, 2]``."""
    import torch

    N = learner.shape[0]
    state, obs = core.reset(N, gen)
    xy = (lambda s: s.xy.clone()) if grid else (lambda s: s.pose[:, :2].clone())
    goals = state.goal.clone() if grid else None
    alive = torch.ones(N, dtype=torch.bool)
    success, collided = torch.zeros(N, dtype=torch.bool), torch.zeros(N, dtype=torch.bool)
    steps = torch.full((N,), max_steps, dtype=torch.int64)
    paths = [xy(state)]
    from ..run_dir import progress

    bar = progress(total=max_steps, desc="greedy episodes", quiet=quiet, unit="step")
    for t in range(max_steps):
        bar.update(1)
        action = greedy[learner, disc(obs)]
        if grid:
            new, obs2, reward, term, _ = core.step(state, action)
            state = state.where(alive, new)  # robots that are done stay put
            obs = torch.where(alive[:, None], obs2, obs)
        else:
            state, obs, reward, term, _ = core.step(state, action, gen)
        success |= alive & term & (reward > 0)
        collided |= alive & term & (reward <= 0)
        steps = torch.where(alive & term, t + 1, steps)
        alive &= ~term
        paths.append(xy(state))
        if not bool(alive.any()):
            break
    bar.close()
    p = torch.stack(paths, 1)
    return {"success": success, "collided": collided, "steps": steps, "goals": goals,
            "paths": [p[n, : min(int(steps[n]), p.shape[1] - 1) + 1] for n in range(N)]}


def eval_nav(run, cfg, args) -> dict:
    import torch

    from ..checkpoint_io import read_checkpoint
    from ..evaluation import mean_ci
    from .train import hparams_of

    task = common.load_env(cfg["env"], {}, cfg["max_episode_steps"])
    disc = common.discretizer_for(task)
    hp = hparams_of(cfg)
    env = common.make_nav_env(task, 1, 0)
    algorithm = common.make_algorithm(cfg["config"], None, disc.num_states, env.core.num_actions)
    sd = read_checkpoint(os.path.join(run.path, "checkpoints", "tables.pt"), kind="qirl navigation run")
    greedy = algorithm.greedy_actions(sd["tables"], hp)
    L, n = greedy.shape[0], args.episodes
    learner = torch.arange(L).repeat_interleave(n)
    g = rollouts(env.core, greedy, disc, learner, torch.Generator().manual_seed(args.seed), cfg["max_episode_steps"],
                 task.grid, quiet=args.quiet)
    per = lambda x: x.reshape(L, n).double().mean(1).numpy()  # noqa: E731
    timeout = ~g["success"] & ~g["collided"]
    out = {"learners": L, "episodes_per_learner": n, "frames": sd["counter"] * cfg["robots"],
           "greedy_success": mean_ci(per(g["success"])), "greedy_collision": mean_ci(per(g["collided"])),
           "greedy_timeout": mean_ci(per(timeout)),
           "per_learner": {"success": per(g["success"]).tolist(), "collision": per(g["collided"]).tolist()}}
    print(f"{cfg['config']} on {cfg['env']}: {L} learners x {n} greedy episodes, after {out['frames']} frames per learner")
    _print("greedy success (mean over learners, bootstrap 95 %)", out["greedy_success"])
    _print("greedy collision", out["greedy_collision"])
    _print(f"greedy timeout ({cfg['max_episode_steps']} steps)", out["greedy_timeout"])
    k = min(args.trajectories, n)
    if k > 0:
        from qirl_envs.render import save_trajectories_png

        path = run.file("figures", "eval_trajectories.png")
        goals = g["goals"][:k] if g["goals"] is not None else None
        save_trajectories_png(path, env.core, g["paths"][:k], goals=goals,
                              title=f"{cfg['config']} on {cfg['env']}: greedy paths of learner 0, "
                                    f"{int(g['success'][:k].sum())}/{k} reach the goal")
    return out


def main(args) -> int:
    from ..run_dir import RunDir

    run = RunDir.open(args.run)
    cfg = run.read_config()
    if cfg.get("kind") == "tabular":
        out = eval_tabular(run, cfg)
    elif cfg.get("kind") == "nav":
        out = eval_nav(run, cfg, args)
    else:
        raise UsageError(f"{args.run}: not a `qirl train` run (config kind {cfg.get('kind')!r}); "
                         "`qirl reproduce` runs hold their evaluation in metrics/ already")
    with open(run.file("metrics", "eval.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    for f in run.written:
        print(f"wrote {f}")
    return 0
