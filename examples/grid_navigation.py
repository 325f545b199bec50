"""Tabular QiRL on the 600 x 400 range-sensor grid world (Dong et al. 2012, Sec. V-A, Figs. 6 and 7).

Every run uses the fast env-learning path (:class:`qirl_torch.nav_runner.NavRunner`, one C call per
lockstep step), ``--seeds`` learners per method (seed = learner index), one robot per learner (the
paper's single robot), all methods at the same frames (env steps per learner). Methods: the
library's default QiRL ``make_qirl()`` = "judged-action", "judged-boltzmann" (amplitudes matched to
the Boltzmann probabilities of Q), the paper's rule ``make_qirl("paper")``,
and the paper's "TD algorithm" as Q-learning with epsilon-greedy and with Boltzmann selection.

Parts (``--parts``):

* ``fig6``, obstacle avoidance on both maps (task "wander": +1 per step survived, -100 on a
  collision, which ends the episode; time limit ``--wander-limit``). State: 8 sectors x
  blocked/free = 256 states. Learning curves (steps per episode; the paper's 10000/steps) and the
  greedy policy's survival from 100 random starts.
* ``fig7``, goal navigation with a fixed start and goal per map (:data:`PAIRS`), reward -1 per step,
  +100 at the goal, -100 on a collision, state 256 range states x 8 goal-bearing sectors = 2048.
  Greedy success from the fixed start, measured along training; greedy trajectories drawn.
* ``random``, beyond the paper: random starts and goals (the goal bearing in the state) in training;
  greedy success on held-out start-goal pairs (drawn from another generator); for the judged QiRL
  methods also that of argmax Q of their Q table (:func:`judge_greedy`), beside their most probable action.
* ``reference``: a hand-written memoryless policy over the same 2048 states (:func:`bearing_follower`)
  on the fixed pairs and the held-out pairs: what this discretisation allows, without learning.

``--distance-edges 25,50,...`` adds goal-distance bins to the navigation parts' states (without
them, progress towards the goal through the open field changes no state); their files get the
suffix ``_distN`` (N bins). ``--shaping C`` adds potential-based shaping on the goal distance to
the training reward (``GridParams.shaping``: ``+ C (d - d')``, the goal distance gained; suffix
``_shapeC``; ``--shaping-gamma`` sets ``gamma_s`` in ``C (d - gamma_s d')``); success,
collision and the evaluations are as without it. ``--last-move`` and ``--nearest`` add the previous
move and the nearest flag (nearer the goal than ever before in the episode) to the observation and
the state (``_move``, ``_nearest``); ``--blocked-edge E`` moves the blocked/free edge (``_blockedE``);
``--eta-final E`` decays eta over the second half of the checkpoint parts (``_etatoE``); ``--maps``
picks maps. With ``--last-move`` the reference part also drives hand-written tables that read the
memory (:func:`memory_followers`).

``grid_navigation_<parts>.json`` goes to ``--out`` (default ``outputs/grid_navigation``), the
pictures to ``--figures`` (default ``--out``); ``--figures docs/img`` regenerates the
documentation's figures. Results: docs/results-navigation.md. ``qirl reproduce fig6`` / ``fig7``
runs this script into a run directory.

Run from the repository root: ``OMP_NUM_THREADS=1 python examples/grid_navigation.py [--quick]``
(``--quick``: all four parts in about 4 minutes on 2 cores; ``--parts fig7 --quick`` about a minute;
explicit budget flags win over ``--quick``'s).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from qirl_envs import GridNavEnv, GridParams, GridWorld, RangeDiscretizer  # noqa: E402
from qirl_envs.grid_policies import bearing_follower, hand_written_tables, memory_followers  # noqa: E402
from qirl_envs.render import render_grid  # noqa: E402
from qirl_torch import Hyperparameters, QLearning, probabilities  # noqa: E402
from qirl_torch.baselines import selection_probabilities  # noqa: E402
from qirl_torch.configs import config_hyperparameters, make_qirl  # noqa: E402
from qirl_torch.evaluation import mean_ci, proportion_ci  # noqa: E402
from qirl_torch.hyperparameters import scheduled_hyperparameters  # noqa: E402
from qirl_torch.nav_runner import NavRunner  # noqa: E402
from qirl_torch.cli.common import positive_int  # noqa: E402

METHODS = ("judged-action", "judged-boltzmann", "paper", "q-epsilon-greedy", "q-boltzmann")
LABELS = {"judged-action": "QiRL default (judged-action)", "judged-boltzmann": "QiRL judged-boltzmann",
          "paper": "QiRL paper rule", "q-epsilon-greedy": "Q-learning, epsilon-greedy",
          "q-boltzmann": "Q-learning, Boltzmann"}
COLORS = {"judged-action": "tab:blue", "judged-boltzmann": "tab:purple", "paper": "tab:orange",
          "q-epsilon-greedy": "tab:green", "q-boltzmann": "tab:red"}
MAPS = ("sparse", "clustered")
# Fixed start and goal per map (cells x, y; row 0 at the bottom): 540 and 480 cells apart, the
# straight line between them crosses obstacles (48 obstacle cells on the sparse map, 198 -- three
# clusters -- on the clustered map).
PAIRS = {"sparse": ((30, 200), (570, 200)), "clustered": ((100, 190), (580, 190))}


# ------------------------------------------------------------------ learners
def algorithm(name: str, num_states: int):
    """The algorithm object of a method name (see :data:`METHODS`)."""
    if name.startswith("q-"):
        return QLearning(torch.ones(num_states, 8, dtype=torch.bool), name[2:].replace("-", "_"))
    return make_qirl(name)


def hyperparameters(name: str, L: int, args) -> Hyperparameters:
    """``L`` learners, seeds ``S..S+L-1`` (S = ``--first-seed``, default 0); gamma 0.99 (paper), eta ``--eta``,
    epsilon ``--epsilon``, tau ``--tau``."""
    extra = {} if name.startswith("q-") else config_hyperparameters(name)  # k, phases; --epsilon wins
    return Hyperparameters.create(L, **{**extra, **dict(eta=args.eta, gamma=0.99, epsilon=args.epsilon,
                                                        temperature=args.tau, seed=list(range(args.first_seed, args.first_seed + L)))})


def part_hyperparameters(hp0: Hyperparameters, part: int, parts: int, args) -> Hyperparameters:
    """The learners' hyperparameters in part ``part`` of ``parts``: ``hp0`` with eta decaying to
    ``--eta-final``, epsilon to ``--epsilon-final`` and the temperature to ``--tau-final`` in the second
    half (each constant without its flag)."""
    return scheduled_hyperparameters(hp0, part, parts, eta=args.eta_final, epsilon=args.epsilon_final,
                                     temperature=args.tau_final)


def make_runner(name, map_name, task, L, steps, args, disc, pair=None):
    """A NavRunner of ``L`` one-robot learners; ``pair`` = (start, goal) fixes every episode's cells
    (``GridParams.start``, ``.goal``). ``runner.core`` is the env's ``GridWorld`` (for rollouts)."""
    start, goal = pair if pair is not None else (None, None)
    params = (GridParams(task="wander", max_steps=args.wander_limit, start=start) if task == "wander"
              else nav_params(args, start=start, goal=goal))
    if task != "wander" and args.train_limit is not None:  # a shorter time limit in training only
        params = dataclasses.replace(params, max_steps=args.train_limit)
    env = GridNavEnv(L, map_name, params=params, seed=args.first_seed)
    episodes = steps // 2 + 100 if task == "wander" else steps // 4 + 100  # the record's room
    # n-step returns need a Q table: the paper's rule (values only) runs one-step updates at any --n-step
    n_step = 1 if name == "paper" or task == "wander" else args.n_step
    return NavRunner(env, algorithm(name, disc.num_states), hyperparameters(name, L, args), episodes, disc, n_step=n_step)


def state_tag(args) -> str:
    """Suffix of the navigation parts' file names: "" for 2048 states, "_distN" with N distance bins,
    "_blockedE" with a blocked edge E != 10 cells, "_bearN" with N != 8 bearing sectors, "_move" with the last move, "_nearest" with the nearest flag, "_es" with exploring starts, "_shapeC"
    with shaping C, "_etatoE" with a step-size schedule, "_epstoE" / "_tautoT" with an epsilon / temperature schedule, "_nN" with N-step returns, "_trainT" with a training time limit, "_seedS" / "_pairsP" with other seeds."""
    tag = (f"_dist{len(args.distance_edges) + 1}" if args.distance_edges else "") + (
        f"_blocked{args.blocked_edge:g}" if args.blocked_edge != 10 else "")
    return (tag + (f"_bear{args.bearings}" if args.bearings != 8 else "") + ("_move" if args.last_move else "") + ("_nearest" if args.nearest else "")
            + ("_es" if args.train_starts == "free" else "") + (f"_shape{args.shaping:g}" if args.shaping else "")
            + (f"g{args.shaping_gamma:g}" if args.shaping and args.shaping_gamma != 1 else "")
            + (f"_etato{args.eta_final:g}" if args.eta_final is not None else "")
            + (f"_epsto{args.epsilon_final:g}" if args.epsilon_final is not None else "")
            + (f"_tauto{args.tau_final:g}" if args.tau_final is not None else "")
            + (f"_n{args.n_step}" if args.n_step > 1 else "") + (f"_train{args.train_limit}" if args.train_limit is not None else "")
            + (f"_seed{args.first_seed}" if args.first_seed else "") + (f"_pairs{args.pairs_seed}" if args.pairs_seed != 12345 else "")
            + (f"_{args.pairs}pairs" if args.pairs != 100 else "")
            + (f"_init{args.init_policy}_gap{args.init_gap:g}" if args.init_policy else ""))


def navigation_discretizer(args) -> RangeDiscretizer:
    """8 sectors x blocked/free (edge ``--blocked-edge``, default 10 cells) x ``--bearings`` goal-bearing sectors (default 8), x
    ``--distance-edges`` bins, x 9 previous-move bins with ``--last-move``, x 2 with ``--nearest`` (the nearest flag)."""
    params = nav_params(args)
    return RangeDiscretizer(16, edges=(args.blocked_edge,), bearing_sectors=args.bearings, distance_edges=args.distance_edges or None,
                            move_column=params.move_column, nearest_column=params.nearest_column)


def nav_params(args, **kwargs) -> GridParams:
    """The navigation task's parameters: ``--nav-limit``, ``--last-move``, ``--nearest``, and ``kwargs``."""
    return GridParams(task="navigation", max_steps=args.nav_limit, last_move=args.last_move,
                      nearest_flag=args.nearest, shaping=args.shaping,
                      shaping_gamma=args.shaping_gamma, **kwargs)


# ------------------------------------------------------------------ greedy rollouts (torch env core)
def open_field(disc: RangeDiscretizer, s: torch.Tensor) -> torch.Tensor:
    """bool, per state index in ``s``: every sector reads the top range bin (the aliased "open field")."""
    return s % disc.range_states == disc.range_states - 1


def greedy_rollout(world: GridWorld, greedy: torch.Tensor, disc: RangeDiscretizer, learner: torch.Tensor,
                   gen: torch.Generator, max_steps: int, start=None, goal=None, keep_paths=False) -> dict:
    """Robots ``n`` follow the greedy table ``greedy[learner[n]]`` (int64 ``[L, S]``) from a reset
    (random, or ``start``/``goal`` int64 ``[N, 2]``) for at most ``max_steps`` steps.

    Returns ``success``, ``collided`` bool ``[N]``, ``steps`` int64 ``[N]`` (steps until the episode
    ended, ``max_steps`` if it did not), ``open_fraction`` (the share of the robots' steps spent in
    a state whose sectors all read the top range bin: the aliased "open field", one state per
    bearing sector) and, with ``keep_paths``, ``paths`` (list of ``[T_n, 2]``) and ``states`` (int64
    ``[N, T]``, the state before each step; after a robot's end, what its discretiser then reads).
    """
    N = learner.shape[0]
    state, obs = world.reset(N, gen, start=start, goal=goal)
    alive = torch.ones(N, dtype=torch.bool)
    success, collided = torch.zeros(N, dtype=torch.bool), torch.zeros(N, dtype=torch.bool)
    steps = torch.full((N,), max_steps, dtype=torch.int64)
    paths, states = [state.xy.clone()], []
    open_steps, all_steps = 0, 0
    for t in range(max_steps):
        s = disc(obs)
        if keep_paths:
            states.append(s)
        open_steps += int((alive & open_field(disc, s)).sum())
        all_steps += int(alive.sum())
        if greedy.is_floating_point():  # a stochastic policy [L, S, A]: sample
            action = torch.multinomial(greedy[learner, s], 1, generator=gen).squeeze(1)
        else:
            action = greedy[learner, s]
        state2, obs2, reward, term, _ = world.step(state, action)
        state = state.where(alive, state2)  # robots that are done stay put
        obs = torch.where(alive[:, None], obs2, obs)
        success |= alive & term & (reward > 0)
        collided |= alive & term & (reward <= 0)
        steps = torch.where(alive & term, t + 1, steps)
        alive &= ~term
        if keep_paths:
            paths.append(state.xy.clone())
        if not bool(alive.any()):
            break
    out = {"success": success, "collided": collided, "steps": steps, "open_fraction": open_steps / max(all_steps, 1)}
    if keep_paths:
        p = torch.stack(paths, 1)  # [N, T, 2]
        out["paths"] = [p[n, : min(int(steps[n]), p.shape[1] - 1) + 1] for n in range(N)]
        out["states"] = torch.stack(states, 1)  # [N, T]: the state before each step
        # robots still driving at the end: distinct cells of their last 40 positions (2: a 2-cycle)
        out["loop_cells"] = [len({tuple(c) for c in q[-40:].tolist()}) if not (success[n] or collided[n]) else None
                             for n, q in enumerate(out["paths"])]
    return out


def own_policy(runner) -> torch.Tensor:
    """Each learner's own acting policy after training, float64 ``[L, S, A]``: QiRL's measurement
    probabilities |alpha|^2 (eq. 7: the paper's robot acts by measurement), Q-learning's
    epsilon-greedy or Boltzmann probabilities of its Q table."""
    tables, hp = runner.tables, runner.hp
    if "amplitudes" in tables:
        p = probabilities(tables["amplitudes"]).to(torch.float64)
        return p / p.sum(-1, keepdim=True)
    q = tables["q"].transpose(0, 1)  # [S, L, A]: hp's per-learner [L] broadcast over states
    mask = runner.algorithm.action_mask[:, None, :].expand(q.shape)
    return selection_probabilities(q, mask, runner.algorithm.selection, hp).transpose(0, 1)


def judge_greedy(runner) -> torch.Tensor:
    """argmax Q over A(s) of a judged QiRL learner's Q table (lowest index on ties), int64 ``[L, S]``: the
    deterministic policy of its judge, beside its own greedy policy (the most probable action)."""
    q = runner.tables["q"]
    return torch.where(runner.algorithm.action_mask, q, -torch.inf).argmax(-1)


def seed_tables(runner, policy: torch.Tensor, gap: float, epsilon: float) -> None:
    """Start every learner of ``runner`` from a hand-written table ``policy`` (int64 ``[1, S]``), in place:
    Q = 0 on the policy's move and -``gap`` on the others (QLearning, JudgedQiRL), and amplitudes with the
    epsilon-greedy probabilities of the policy's move (1 - epsilon + epsilon / |A(s)| on it; QiRL). A
    learner's greedy policy is then the hand-written one; training shows whether its updates keep it."""
    mask = runner.action_mask
    if not bool(mask.gather(1, policy[0][:, None]).all()):
        raise ValueError("the hand-written policy picks a masked action")
    chosen = torch.zeros_like(mask).scatter_(1, policy[0][:, None], True)  # [S, A]
    with torch.no_grad():
        if "q" in runner.tables:
            runner.tables["q"].copy_(torch.where(chosen, 0.0, -gap).expand_as(runner.tables["q"]))
        if "amplitudes" in runner.tables:
            n = mask.sum(1, keepdim=True)
            p = torch.where(mask, epsilon / n, 0.0) + torch.where(chosen, 1.0 - epsilon, 0.0)
            runner.tables["amplitudes"].copy_(p.sqrt().to(runner.tables["amplitudes"].dtype).expand_as(runner.tables["amplitudes"]))


# ------------------------------------------------------------------ curves
def frame_edges(frames: int, bins: int) -> np.ndarray:
    """``bins + 1`` log-spaced bin edges from 0 (first edge) over 100 .. ``frames`` frames."""
    return np.concatenate([[0.0], np.geomspace(100, frames, bins)])


def binned(res, l: int, frames: int, bins: int, value: str = "steps") -> np.ndarray:
    """Learner ``l``'s mean ``value`` ("steps" or "success") of the episodes that end in each frame
    bin (:func:`frame_edges`), float64 ``[bins]``; a bin where no episode ends repeats the previous
    bin's value (for steps: the episode still running is longer than the bin). One robot per learner,
    so the episodes' end frames are the cumulative sums of their lengths."""
    e = int(res.episodes_done[l])
    s = res.steps[l, :e].double().numpy()
    v = s if value == "steps" else res.success[l, :e].double().numpy()
    b = np.clip(np.searchsorted(frame_edges(frames, bins), np.cumsum(s), side="left") - 1, 0, bins - 1)
    sums, counts = np.bincount(b, v, bins), np.bincount(b, None, bins)
    out, last = np.zeros(bins), np.nan if value == "steps" else 0.0
    for i in range(bins):
        last = sums[i] / counts[i] if counts[i] else last
        out[i] = last
    return out


def band(y: np.ndarray):
    """Mean over learners and the 95 % bootstrap CI per column: three ``[T]`` arrays (NaN-free columns)."""
    cols = [mean_ci(y[:, i][~np.isnan(y[:, i])]) if np.any(~np.isnan(y[:, i])) else (np.nan,) * 3
            for i in range(y.shape[1])]
    return tuple(np.array(c) for c in zip(*cols))


def fmt_ci(c, digits=1):
    return f"{c[0]:.{digits}f} [{c[1]:.{digits}f}, {c[2]:.{digits}f}]"


def save(fig, path, written):
    fig.savefig(path, dpi=100)
    plt.close(fig)
    written.append(path)


# ------------------------------------------------------------------ Fig. 6
def fig6(args, written) -> dict:
    disc = RangeDiscretizer(16, edges=(10.0,))
    L, T, bins = args.seeds, args.wander_steps, 40
    print(f"Fig. 6, obstacle avoidance: {L} seeds x {T:.0e} steps per method and map, {disc.num_states} states, "
          f"time limit {args.wander_limit}")
    out = {}
    for map_name in args.maps:
        fig, axes = plt.subplots(1, 3, figsize=(15, 3.9))
        for name in args.methods:
            t0 = time.perf_counter()
            runner = make_runner(name, map_name, "wander", L, T, args, disc)
            world = GridWorld(map_name, GridParams(task="wander", max_steps=args.wander_limit))
            # greedy survival along training: 20 random starts per learner, 2000 steps (or the time limit)
            check = min(2000, args.wander_limit)
            ckpts = [f for f in (300, 1000, 3000, 10_000, 30_000, 100_000, 300_000, 1_000_000, 3_000_000) if f < T] + [T]
            learner20, surv_curve, eval_s = torch.arange(L).repeat_interleave(20), [], 0.0
            for f in ckpts:
                runner.run(max_steps=f - runner.counter)
                t1 = time.perf_counter()
                g = greedy_rollout(world, runner.greedy_actions(), disc, learner20, torch.Generator().manual_seed(2000), check)
                surv_curve.append((~g["collided"]).reshape(L, 20).double().mean(1).numpy())
                eval_s += time.perf_counter() - t1
            res = runner.result()
            wall = time.perf_counter() - t0 - eval_s
            surv_curve = np.stack(surv_curve, 1)  # [L, checkpoints]
            if bool((res.episodes_done >= runner.num_episodes).any()):
                raise RuntimeError("a learner ran out of recorded episodes; raise num_episodes")
            curve = np.stack([binned(res, l, T, bins) for l in range(L)])  # [L, bins]
            # final greedy survival: 100 random starts per learner, up to wander_limit steps
            learner = torch.arange(L).repeat_interleave(100)
            g = greedy_rollout(world, runner.greedy_actions(), disc, learner, torch.Generator().manual_seed(1000),
                               args.wander_limit)
            surv = (~g["collided"]).reshape(L, 100).double().mean(1).numpy()
            edges = frame_edges(T, bins)
            at = {f: mean_ci(curve[:, min(int(np.searchsorted(edges, f)) - 1, bins - 1)])
                  for f in (1000, 10_000, 100_000, T) if f <= T}
            r = {"wall_s": wall, "episodes": res.episodes_done.tolist(), "curve": curve.tolist(), "frame_edges": edges.tolist(),
                 "steps_at_frames": {str(f): c for f, c in at.items()}, "greedy_survival": mean_ci(surv),
                 "greedy_steps": mean_ci(g["steps"].reshape(L, 100).double().mean(1).numpy()),
                 "collisions": int(res.terminated.sum()), "greedy_frames": ckpts, "greedy_survival_curve": surv_curve.tolist()}
            out.setdefault(map_name, {})[name] = r
            print(f"  {map_name:9s} {name:17s} episodes/learner {np.mean(r['episodes']):8.0f}  steps/episode at frames "
                  + " -> ".join(f"{f:.0e}: {fmt_ci(c)}" for f, c in at.items()) + "; greedy survival of "
                  f"{args.wander_limit} steps {fmt_ci(r['greedy_survival'], 2)}; survives {check} steps along training "
                  + " ".join(f"{f:.0e}: {v:.2f}" for f, v in zip(ckpts, surv_curve.mean(0))) + f"  ({wall:.0f} s training)",
                  flush=True)
            x = frame_edges(T, bins)[1:]
            m, lo, hi = band(curve)
            axes[0].plot(x, m, color=COLORS[name], label=LABELS[name])
            axes[0].fill_between(x, lo, hi, color=COLORS[name], alpha=0.2)
            m, lo, hi = band(surv_curve)
            axes[2].plot(ckpts, m, "o-", ms=3, color=COLORS[name], label=LABELS[name])
            axes[2].fill_between(ckpts, lo, hi, color=COLORS[name], alpha=0.2)
            # the paper's axis: 10000/steps against the episode number (the episodes every learner ran),
            # per learner averaged over log-spaced bins of episodes
            e = int(res.episodes_done.min())
            inv = 10000.0 / res.steps[:, :e].double().numpy()  # [L, e]
            ep_edges = np.unique(np.geomspace(1, e + 1, 30).astype(np.int64))
            inv_b = np.stack([inv[:, a - 1:b - 1].mean(1) for a, b in zip(ep_edges[:-1], ep_edges[1:])], 1)
            m, lo, hi = band(inv_b)
            xe = ep_edges[:-1]
            axes[1].plot(xe, m, color=COLORS[name], label=LABELS[name])
            axes[1].fill_between(xe, lo, hi, color=COLORS[name], alpha=0.2)
        axes[0].set_xlabel("training frames (env steps per learner)")
        axes[0].set_ylabel("steps per episode (episodes ending in the bin)")
        axes[0].set_yscale("log")
        axes[0].set_xscale("log")
        axes[1].set_xlabel("episode (first episode of a log-spaced bin)")
        axes[1].set_ylabel("10000 / steps (mean over the bin)")
        axes[1].set_xscale("log")
        axes[1].set_yscale("log")
        axes[2].set_xscale("log")
        axes[2].set_xlabel("training frames (env steps per learner)")
        axes[2].set_ylabel(f"greedy policy: survives {min(2000, args.wander_limit)} steps")
        axes[2].set_ylim(-0.03, 1.03)
        axes[0].legend(fontsize=8)
        fig.suptitle(f"Fig. 6 analogue, obstacle avoidance, {map_name} map: mean of {L} seeds, 95 % bootstrap bands",
                     fontsize=10)
        fig.tight_layout()
        save(fig, os.path.join(args.figures, f"gridnav_fig6_{map_name}.png"), written)
    return out


# ------------------------------------------------------------------ Fig. 7
def draw_paths(ax, world, paths, ends, start, goals, title):
    """Map, greedy paths, start (green circle), goal (red star), collisions (black x)."""
    ax.imshow(render_grid(world, None), extent=(0, world.width, 0, world.height), origin="upper",
              interpolation="nearest")
    for i, p in enumerate(paths):
        p = p.numpy() + 0.5
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.0, alpha=0.7, label="greedy path" if i == 0 else None)
    crash = [p[-1].numpy() + 0.5 for p, e in zip(paths, ends) if e == "collision"]
    if crash:
        c = np.stack(crash)
        ax.plot(c[:, 0], c[:, 1], "x", color="black", ms=8, mew=2, label="collision")
    s = np.asarray(start, dtype=np.float64).reshape(-1, 2) + 0.5
    g = np.asarray(goals, dtype=np.float64).reshape(-1, 2) + 0.5
    ax.plot(s[:, 0], s[:, 1], "o", color="tab:green", ms=7, label="start")
    ax.plot(g[:, 0], g[:, 1], "*", color="tab:red", ms=12, label="goal")
    ax.set_xlim(0, world.width)
    ax.set_ylim(0, world.height)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)


def fig7(args, written) -> dict:
    disc = navigation_discretizer(args)
    L, T, checks = args.seeds, args.nav_steps, args.checkpoints
    print(f"Fig. 7, navigation with a fixed start and goal: {L} seeds x {T:.0e} steps per method and map, "
          f"{disc.num_states} states, time limit {args.nav_limit}, eta {args.eta}")
    out = {}
    for map_name in args.maps:
        start, goal = PAIRS[map_name]
        fig_c, ax_c = plt.subplots(1, 2, figsize=(11, 3.8))
        rows = (len(args.methods) + 1) // 2
        fig_t, ax_t = plt.subplots(rows, 2, figsize=(12, 4.6 * rows), squeeze=False)
        for mi, name in enumerate(args.methods):
            t0 = time.perf_counter()
            # --train-starts free: training episodes start anywhere free (exploring starts), the goal stays;
            # every evaluation below starts at the fixed start all the same
            runner = make_runner(name, map_name, "navigation", L, T, args, disc,
                                 pair=(start if args.train_starts == "fixed" else None, goal))
            world, hp0 = runner.core, runner.hp
            at_start = lambda n: torch.tensor([start], dtype=torch.int64).expand(n, 2)  # noqa: E731
            x, greedy_curve = [], []
            for c in range(checks):  # the part up to checkpoint c runs at its scheduled eta and epsilon
                runner.set_hyperparameters(part_hyperparameters(hp0, c, checks, args))
                runner.run(max_steps=T // checks)
                g = greedy_rollout(world, runner.greedy_actions(), disc, torch.arange(L), torch.Generator().manual_seed(0),
                                   args.nav_limit, start=at_start(L))
                x.append(runner.counter)
                greedy_curve.append(g["success"].double().numpy())
            wall = time.perf_counter() - t0
            res = runner.result()
            if bool((res.episodes_done >= runner.num_episodes).any()):
                raise RuntimeError("a learner ran out of recorded episodes; raise num_episodes")
            greedy_curve = np.stack(greedy_curve, 1)  # [L, checks]
            # final greedy policy: from the start exactly, and from 20 starts jittered by up to 20 cells
            learner = torch.arange(L)
            g = greedy_rollout(world, runner.greedy_actions(), disc, learner, torch.Generator().manual_seed(0),
                               args.nav_limit, start=at_start(L), keep_paths=True)
            jit = jittered_starts(world, L * 20, 20, torch.Generator().manual_seed(7), start)
            gj = greedy_rollout(world, runner.greedy_actions(), disc, learner.repeat_interleave(20),
                                torch.Generator().manual_seed(0), args.nav_limit, start=jit)
            go = greedy_rollout(world, own_policy(runner), disc, learner.repeat_interleave(20),
                                torch.Generator().manual_seed(1), args.nav_limit, start=at_start(L * 20))
            n_ok = int(g["success"].sum())
            ok_steps = g["steps"][g["success"]].double().numpy()
            train_success = np.stack([binned(res, l, T, 20, "success") for l in range(L)])  # [L, 20]
            r = {"wall_s": wall, "episodes": res.episodes_done.tolist(), "frames": x, "greedy_curve": greedy_curve.tolist(),
                 "greedy_success": proportion_ci(n_ok, L), "greedy_collisions": int(g["collided"].sum()),
                 "greedy_time_limit": int((~g["success"] & ~g["collided"]).sum()), "open_fraction": g["open_fraction"],
                 "greedy_time_limit_loop_cells": g["loop_cells"],
                 "greedy_steps_when_reached": mean_ci(ok_steps) if ok_steps.size else None,
                 "jittered_success": proportion_ci(int(gj["success"].sum()), L * 20),
                 "jittered_per_seed": mean_ci(gj["success"].reshape(L, 20).double().mean(1).numpy()),
                 "own_policy_success": mean_ci(go["success"].reshape(L, 20).double().mean(1).numpy()),
                 "own_policy_collided": float(go["collided"].double().mean()),
                 "train_success_last": mean_ci(train_success[:, -1]), "train_success": train_success.tolist(),
                 "first_success_frame": first_success_frames(res),
                 "train_ends": {k: int(v) for k, v in episode_ends(res).items()}}
            out.setdefault(map_name, {})[name] = r
            print(f"  {map_name:9s} {name:17s} greedy success from the start {n_ok}/{L} {fmt_ci(r['greedy_success'], 2)}"
                  f" (collisions {r['greedy_collisions']}, time limit {r['greedy_time_limit']}, of which 2-cycles "
                  f"{sum(c is not None and c <= 2 for c in g['loop_cells'])}); first success in training: "
                  f"{sum(f is not None for f in r['first_success_frame'])}/{L} seeds; "
                  f"from jittered starts {fmt_ci(r['jittered_success'], 2)}; own (sampled) policy from the start "
                  f"{fmt_ci(r['own_policy_success'], 2)}; "
                  f"training-episode success, last 5 % of frames {fmt_ci(r['train_success_last'], 2)}  ({wall:.0f} s)",
                  flush=True)
            m, lo, hi = band(greedy_curve)
            ax_c[0].plot(x, m, color=COLORS[name], label=LABELS[name])
            ax_c[0].fill_between(x, lo, hi, color=COLORS[name], alpha=0.2)
            xb = frame_edges(T, 20)[1:]
            m, lo, hi = band(train_success)
            ax_c[1].plot(xb, m, color=COLORS[name], label=LABELS[name])
            ax_c[1].fill_between(xb, lo, hi, color=COLORS[name], alpha=0.2)
            ends = ["goal" if s else ("collision" if c else "time limit") for s, c in zip(g["success"], g["collided"])]
            draw_paths(ax_t.flat[mi], world, g["paths"], ends, start, goal,
                       f"{LABELS[name]}: greedy paths of {L} seeds, {n_ok}/{L} reach the goal")
        ax_c[0].set_ylabel("greedy success from the start")
        ax_c[1].set_ylabel("success of training episodes")
        for ax in ax_c:
            ax.set_xlabel("training frames (env steps per learner)")
            ax.set_ylim(-0.03, 1.03)
        ax_c[0].legend(fontsize=8)
        fig_c.suptitle(f"Fig. 7 setting, {map_name} map, start {start} -> goal {goal}: mean of {L} seeds, 95 % "
                       "bootstrap bands", fontsize=10)
        fig_c.tight_layout()
        save(fig_c, os.path.join(args.figures, f"gridnav_fig7_{map_name}{state_tag(args)}_curves.png"), written)
        for ax in ax_t.flat[len(args.methods):]:
            ax.axis("off")
        handles, labels = ax_t.flat[0].get_legend_handles_labels()
        for ax in ax_t.flat[1:]:
            h, lab = ax.get_legend_handles_labels()
            for hh, ll in zip(h, lab):
                if ll not in labels:
                    handles.append(hh)
                    labels.append(ll)
        fig_t.legend(handles, labels, loc="lower center", ncol=4, fontsize=9)
        fig_t.suptitle(f"Fig. 7 analogue, {map_name} map, after {T:.0e} frames", fontsize=11)
        fig_t.tight_layout(rect=(0, 0.04, 1, 0.97))
        save(fig_t, os.path.join(args.figures, f"gridnav_fig7_{map_name}{state_tag(args)}.png"), written)
    return out


def jittered_starts(world: GridWorld, n: int, radius: int, gen: torch.Generator, start=None) -> torch.Tensor:
    """``n`` free cells within ``radius`` cells (square) of ``start`` (default: the world's fixed
    start), int64 ``[n, 2]``."""
    centre = world.start if start is None else torch.tensor(start, dtype=torch.int64)
    out = []
    while len(out) < n:
        xy = centre + torch.randint(-radius, radius + 1, (2,), generator=gen)
        if 0 <= xy[0] < world.width and 0 <= xy[1] < world.height and not bool(world.cspace[0, xy[1], xy[0]]):
            out.append(xy)
    return torch.stack(out)


def loop_states(disc: RangeDiscretizer, greedy: torch.Tensor, g: dict, learner: torch.Tensor, bug: torch.Tensor | None,
                last: int = 40) -> dict | None:
    """What the greedy policy ``greedy`` (int64 ``[L, S]``) does in the last ``last`` steps of the runs of
    :func:`greedy_rollout` ``g`` (``keep_paths``) that hit the time limit, against the hand-written bug follower
    ``bug`` (int64 ``[S]``, :func:`memory_followers`) in the same states: the shares of those steps with the nearest
    flag set, in an open-field range state (every sector free), whose learned move is the goal bearing's / the
    previous move, the same for the bug follower's move, and the share where the two agree. None without the bug
    follower (the move and the flag)."""
    looping = ~(g["success"] | g["collided"])
    if bug is None or not bool(looping.any()):
        return None
    window = g["states"][looping][:, -last:]  # [N_loop, last]
    s = window.reshape(-1)
    a = greedy[learner[looping].repeat_interleave(window.shape[1]), s]
    bug = bug[s]
    _, bearing = disc.decode(s)
    move = disc.decode_move(s) - 1
    share = lambda m: float(m.double().mean())  # noqa: E731
    return {"steps": int(s.numel()), "nearest_set": share(disc.decode_nearest(s) == 1),
            "open_field": share(open_field(disc, s)),
            "learned_is_bearing": share(a == bearing), "learned_is_previous_move": share(a == move),
            "bug_is_bearing": share(bug == bearing), "bug_is_previous_move": share(bug == move),
            "learned_is_bug": share(a == bug)}


def untrained_rows(tables: dict, start: dict) -> torch.Tensor:
    """bool ``[L, S]``: the states whose row of the learner's Q table (else its amplitudes, else its values) is
    still the row it started with, ``start`` (a clone of ``tables`` before training): never updated."""
    name = next(k for k in ("q", "amplitudes", "values") if k in tables)
    same = tables[name] == start[name]
    return same.all(-1) if same.dim() == 3 else same


def step_coverage(greedy: torch.Tensor, g: dict, learner: torch.Tensor, untrained: torch.Tensor,
                  bug: torch.Tensor | None) -> dict:
    """Over every step of the greedy runs ``g`` (:func:`greedy_rollout` with ``keep_paths``) before their end:
    the share taken in a state the learner never updated (``untrained`` bool ``[L, S]``), the same over the
    failed runs' steps only, and the share whose learned move is the bug follower's (``bug`` int64 ``[S]``;
    None without it)."""
    T = g["states"].shape[1]
    alive = torch.arange(T)[None, :] < g["steps"][:, None]  # [N, T]
    who = learner[:, None].expand(-1, T)
    cold = untrained[who, g["states"]]
    failed = ~g["success"][:, None] & alive
    share = lambda m, w: float(m[w].double().mean()) if bool(w.any()) else None  # noqa: E731
    out = {"steps_in_untrained_states": share(cold, alive), "failed_steps_in_untrained_states": share(cold, failed)}
    out["learned_is_bug_all_steps"] = None if bug is None else share(greedy[who, g["states"]] == bug[g["states"]], alive)
    return out


def loop_histogram(loop_cells: list) -> dict:
    """``{"2": n2, "3-4": n, "5-10": n, "11-40": n}``: greedy runs that hit the time limit, by the distinct
    cells of their last 40 positions (:func:`greedy_rollout`'s ``loop_cells``; None entries ended earlier)."""
    cells = [c for c in loop_cells if c is not None]
    bins = {"2": (1, 2), "3-4": (3, 4), "5-10": (5, 10), "11-40": (11, 40)}
    return {k: sum(lo <= c <= hi for c in cells) for k, (lo, hi) in bins.items()}


def episode_ends(res) -> dict:
    """How the recorded training episodes ended: counts of goal, collision and time limit."""
    e = res.episodes_done
    valid = torch.arange(res.steps.shape[1])[None, :] < e[:, None]  # [L, E]
    goal, term = res.success & valid, res.terminated & valid
    return {"goal": goal.sum(), "collision": (term & ~goal).sum(), "time_limit": (valid & ~term).sum()}


def first_success_frames(res) -> list:
    """Per learner, the frame at which its first successful episode ended (None if none)."""
    out = []
    for l in range(res.steps.shape[0]):
        e = int(res.episodes_done[l])
        ok = res.success[l, :e].nonzero()
        out.append(int(res.steps[l, : int(ok[0]) + 1].sum()) if ok.numel() else None)
    return out


# ------------------------------------------------------------------ random starts and goals
def random_pairs(args, written) -> dict:
    disc = navigation_discretizer(args)
    L, T, checks, P = args.seeds, args.random_steps, max(args.checkpoints // 2, 1), args.pairs
    print(f"Random starts and goals: {L} seeds x {T:.0e} steps per method and map, {disc.num_states} states; greedy "
          f"success on {P} held-out start-goal pairs per map")
    out, tables = {}, hand_written_tables(disc)
    bug = tables["bug follower"][0] if "bug follower" in tables else None  # [S], for the loop and coverage records
    init_table = tables[args.init_policy.replace("-", " ")] if args.init_policy else None  # [1, S]
    for map_name in args.maps:
        params = nav_params(args)
        world = GridWorld(map_name, params)
        # held-out pairs: another generator (--pairs-seed) than the training env's (--first-seed)
        state, _ = world.reset(P, torch.Generator().manual_seed(args.pairs_seed))
        starts, goals = state.xy.clone(), state.goal.clone()
        for name in args.methods:
            t0 = time.perf_counter()
            runner = make_runner(name, map_name, "navigation", L, T, args, disc)
            hp0, x, curve, initial = runner.hp, [], [], None
            learner = torch.arange(L).repeat_interleave(P)
            if init_table is not None:  # start from a hand-written table (--init-policy): does training keep it?
                seed_tables(runner, init_table, args.init_gap, args.epsilon)
                g0 = greedy_rollout(world, runner.greedy_actions(), disc, learner, torch.Generator().manual_seed(0),
                                    args.nav_limit, start=starts.repeat(L, 1), goal=goals.repeat(L, 1))
                initial = mean_ci(g0["success"].reshape(L, P).double().mean(1).numpy())
                print(f"  {map_name:9s} {name:17s} started from the {args.init_policy}: greedy success on held-out "
                      f"pairs {fmt_ci(initial, 3)} before training", flush=True)
            start_tables = {k: v.clone() for k, v in runner.tables.items()}
            for c in range(checks):  # the part up to checkpoint c runs at its scheduled eta and epsilon
                runner.set_hyperparameters(part_hyperparameters(hp0, c, checks, args))
                runner.run(max_steps=T // checks)
                g = greedy_rollout(world, runner.greedy_actions(), disc, learner, torch.Generator().manual_seed(0),
                                   args.nav_limit, start=starts.repeat(L, 1), goal=goals.repeat(L, 1),
                                   keep_paths=c == checks - 1)
                x.append(runner.counter)
                curve.append(g["success"].reshape(L, P).double().mean(1).numpy())
            wall = time.perf_counter() - t0
            curve, greedy = np.stack(curve, 1), runner.greedy_actions()  # [L, checks]; the final greedy table
            go = greedy_rollout(world, own_policy(runner), disc, learner, torch.Generator().manual_seed(1),
                                args.nav_limit, start=starts.repeat(L, 1), goal=goals.repeat(L, 1))
            r = {"wall_s": wall, "frames": x, "curve": curve.tolist(), "held_out_success": mean_ci(curve[:, -1]),
                 "held_out_collisions": float(g["collided"].double().mean()), "open_fraction": g["open_fraction"],
                 # greedy runs that hit the time limit, by the distinct cells of their last 40 positions (2: a 2-cycle)
                 "time_limit_loops": loop_histogram(g["loop_cells"]),
                 # the looping runs' last 40 steps, against the bug follower in the same states (None without the memory)
                 "loop_states": loop_states(disc, greedy, g, learner, bug),
                 # the greedy runs' steps in states the learner never updated, and agreeing with the bug follower
                 "coverage": step_coverage(greedy, g, learner, untrained_rows(runner.tables, start_tables), bug),
                 "own_policy_held_out_success": mean_ci(go["success"].reshape(L, P).double().mean(1).numpy()),
                 "own_policy_held_out_collisions": float(go["collided"].double().mean())}
            if initial is not None:  # --init-policy: the start, and how much of the hand-written table is kept
                keep = greedy == init_table
                r.update(init_policy=args.init_policy, init_gap=args.init_gap, initial_held_out_success=initial,
                         kept_init_policy=float(keep.double().mean()))
            out.setdefault(map_name, {})[name] = r
            print(f"  {map_name:9s} {name:17s} greedy success on held-out pairs {fmt_ci(r['held_out_success'], 3)} "
                  f"(collided {r['held_out_collisions']:.3f}; steps in the open-field state {r['open_fraction']:.2f}); "
                  f"own (sampled) policy {fmt_ci(r['own_policy_held_out_success'], 3)} (collided "
                  f"{r['own_policy_held_out_collisions']:.3f}); time-limit loops by distinct cells {r['time_limit_loops']}  "
                  f"({wall:.0f} s)", flush=True)
            print(f"  {map_name:9s} {name:17s} greedy steps on held-out pairs: " + ", ".join(
                f"{k} {v:.3f}" for k, v in r["coverage"].items() if v is not None), flush=True)
            if r["loop_states"] is not None:
                print(f"  {map_name:9s} {name:17s} last 40 steps of the looping runs: " + ", ".join(
                    f"{k} {v:.3f}" for k, v in r["loop_states"].items() if k != "steps"), flush=True)
            if "q" in runner.tables and "amplitudes" in runner.tables:  # judged QiRL: its judge's argmax Q as well
                judge = judge_greedy(runner)
                gq = greedy_rollout(world, judge, disc, learner, torch.Generator().manual_seed(0),
                                    args.nav_limit, start=starts.repeat(L, 1), goal=goals.repeat(L, 1))
                r["judge_greedy_held_out_success"] = mean_ci(gq["success"].reshape(L, P).double().mean(1).numpy())
                r["judge_differs"] = float((greedy != judge).double().mean())
                print(f"  {map_name:9s} {name:17s} argmax Q of its judge on held-out pairs "
                      f"{fmt_ci(r['judge_greedy_held_out_success'], 3)}; the most probable action differs from it in "
                      f"{r['judge_differs']:.3f} of the states", flush=True)
    plot_random_pairs(out, os.path.join(args.figures, f"gridnav_random_pairs{state_tag(args)}.png"), written)
    return out


def plot_random_pairs(out: dict, path: str, written) -> None:
    """The random-pairs learning curves, one panel per map: ``out[map][method]`` holds ``frames`` and
    ``curve`` ``[L, checkpoints]`` (greedy success per seed on the held-out pairs), as :func:`random_pairs`
    returns them (or ``--merge`` reads them from result files)."""
    maps = list(out)
    fig, axes = plt.subplots(1, len(maps), figsize=(5.5 * len(maps), 3.8), squeeze=False)
    axes = axes[0]
    for k, map_name in enumerate(maps):
        for name, r in out[map_name].items():
            curve = np.asarray(r["curve"])
            m, lo, hi = band(curve)
            axes[k].plot(r["frames"], m, color=COLORS[name], label=LABELS[name])
            if "initial_held_out_success" in r:  # --init-policy: the hand-written start, before training
                axes[k].plot([0, r["frames"][0]], [r["initial_held_out_success"][0], m[0]], ls=":", marker="o",
                             markevery=[0], color=COLORS[name])
            axes[k].fill_between(r["frames"], lo, hi, color=COLORS[name], alpha=0.2)
        if any("initial_held_out_success" in r for r in out[map_name].values()):
            axes[k].plot([], [], ls=":", marker="o", color="grey", label="at frame 0: the hand-written start")
        axes[k].set_title(f"{map_name} map", fontsize=9)
        axes[k].set_xlabel("training frames (env steps per learner)")
        axes[k].set_ylabel("greedy success, held-out pairs")
        axes[k].set_ylim(-0.03, 1.03)
    axes[0].legend(fontsize=8)
    seeds = {np.asarray(r["curve"]).shape[0] for per_map in out.values() for r in per_map.values()}
    fig.suptitle(f"Random starts and goals: mean of {'/'.join(map(str, sorted(seeds)))} seeds, 95 % bootstrap bands",
                 fontsize=10)
    fig.tight_layout()
    save(fig, path, written)


def merge_random_pairs(files: list[str], path: str) -> list[str]:
    """``--merge``: one random-pairs figure from the ``random`` parts of several result files (the
    methods of each, by map, in file order; a method in two files: the later one's)."""
    out = {}
    for f in files:
        with open(f) as fh:
            for map_name, per_method in json.load(fh)["random"].items():
                out.setdefault(map_name, {}).update(per_method)
    written = []
    plot_random_pairs(out, path, written)
    return written


def reference(args, written) -> dict:
    disc = navigation_discretizer(args)
    policy, out = bearing_follower(disc), {}
    print(f"Reference (not learned): the bearing follower over the same {disc.num_states} states")
    for map_name in args.maps:
        start, goal = PAIRS[map_name]
        world = GridWorld(map_name, nav_params(args, start=start, goal=goal))
        g = greedy_rollout(world, policy, disc, torch.zeros(1, dtype=torch.int64), torch.Generator().manual_seed(0),
                           args.nav_limit, keep_paths=True)
        jit = jittered_starts(world, 200, 20, torch.Generator().manual_seed(7))
        gj = greedy_rollout(world, policy, disc, torch.zeros(200, dtype=torch.int64), torch.Generator().manual_seed(0),
                            args.nav_limit, start=jit)
        rw = GridWorld(map_name, nav_params(args))
        state, _ = rw.reset(args.pairs, torch.Generator().manual_seed(args.pairs_seed))  # the held-out pairs of the "random" part
        gr = greedy_rollout(rw, policy, disc, torch.zeros(args.pairs, dtype=torch.int64), torch.Generator().manual_seed(0),
                            args.nav_limit, start=state.xy, goal=state.goal)
        out[map_name] = {"fixed_success": bool(g["success"][0]), "fixed_steps": int(g["steps"][0]),
                         "open_fraction": g["open_fraction"],
                         "jittered_success": proportion_ci(int(gj["success"].sum()), 200),
                         "random_pairs_success": proportion_ci(int(gr["success"].sum()), args.pairs),
                         "random_pairs_collided": float(gr["collided"].double().mean())}
        r = out[map_name]
        print(f"  {map_name:9s} fixed pair: {'goal' if r['fixed_success'] else 'failed'} in {r['fixed_steps']} steps "
              f"({r['open_fraction']:.2f} of them in the open-field state); jittered starts {fmt_ci(r['jittered_success'], 2)}; "
              f"{args.pairs} held-out random pairs {fmt_ci(r['random_pairs_success'], 2)} (collided {r['random_pairs_collided']:.2f})")
        for name, memory_policy in memory_followers(disc).items():  # with --last-move (and --nearest)
            gm = greedy_rollout(rw, memory_policy, disc, torch.zeros(args.pairs, dtype=torch.int64), torch.Generator().manual_seed(0),
                                args.nav_limit, start=state.xy, goal=state.goal, keep_paths=True)
            r.setdefault("memory_policies", {})[name] = {
                "random_pairs_success": proportion_ci(int(gm["success"].sum()), args.pairs),
                "random_pairs_collided": float(gm["collided"].double().mean()),
                "time_limit_loops": loop_histogram(gm["loop_cells"])}
            mr = r["memory_policies"][name]
            print(f"  {map_name:9s} {name} (hand-written, reads the memory): {args.pairs} held-out random pairs "
                  f"{fmt_ci(mr['random_pairs_success'], 2)} (collided {mr['random_pairs_collided']:.2f}; time-limit loops "
                  f"by distinct cells {mr['time_limit_loops']})")
        fig, ax = plt.subplots(figsize=(6, 4.4))
        draw_paths(ax, world, g["paths"], ["goal" if r["fixed_success"] else "time limit"], start, goal,
                   f"bearing follower (hand-written), {map_name} map: {r['fixed_steps']} steps")
        ax.legend(fontsize=8, loc="lower left")
        fig.tight_layout()
        save(fig, os.path.join(args.figures, f"gridnav_reference_{map_name}{state_tag(args)}.png"), written)
    return out


def main(argv=None) -> list[str]:
    """Run the chosen parts; returns the paths written."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", default=["fig6", "fig7", "random", "reference"],
                        choices=["fig6", "fig7", "random", "reference"],
                        help="fig6 (obstacle avoidance), fig7 (fixed start and goal), random (random pairs), "
                             "reference (hand-written policy); default all")
    parser.add_argument("--out", default="outputs/grid_navigation", help="folder for the JSON")
    parser.add_argument("--figures", default=None, help="folder for the PNGs (default: --out)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS,
                        help="any of " + ", ".join(METHODS) + " (default all)")
    parser.add_argument("--quick", action="store_true",
                        help="frames 1e5 (fig6, fig7), 2e5 (random), 5 greedy evaluations, unless given: all parts "
                             "in about 4 minutes on 2 cores")
    parser.add_argument("--seeds", type=positive_int, default=10, help="learners (seeds) per method")
    parser.add_argument("--first-seed", type=int, default=0,
                        help="learner seeds --first-seed .. + --seeds - 1, and the training env's seed (default 0; "
                             "suffix _seedS): fresh seeds for a confirmation run")
    parser.add_argument("--pairs-seed", type=int, default=12345,
                        help="random/reference: the generator seed of the held-out start-goal pairs (default 12345; suffix _pairsP)")
    parser.add_argument("--pairs", type=positive_int, default=100,
                        help="random/reference: the number of held-out start-goal pairs (default 100; suffix _NNNpairs)")
    parser.add_argument("--eta", type=float, default=0.1, help="learning rate (the paper: 0.01)")
    parser.add_argument("--eta-final", type=float, default=None,
                        help="fig7/random: a step-size schedule, --eta in the first half of the checkpoint parts, then "
                             "geometric down to this in the last part (NavRunner.set_hyperparameters; suffix _etatoE; "
                             "default: constant --eta)")
    parser.add_argument("--epsilon", type=float, default=0.1, help="epsilon (epsilon-greedy; judged-action's floor)")
    parser.add_argument("--epsilon-final", type=float, default=None,
                        help="fig7/random: epsilon decays as the step size (--eta-final) to this in the last part "
                             "(suffix _epstoE; default: constant --epsilon)")
    parser.add_argument("--n-step", type=int, default=1,
                        help="fig7/random: update with n-step returns (NavRunner n_step; qirl_torch.n_step) for the "
                             "methods with a Q table; the paper's rule stays one-step (suffix _nN; default 1)")
    parser.add_argument("--tau", type=float, default=1.0, help="Boltzmann temperature")
    parser.add_argument("--tau-final", type=float, default=None,
                        help="fig7/random: the temperature decays as the step size to this in the last part "
                             "(suffix _tautoT; default: constant --tau)")
    parser.add_argument("--wander-steps", type=positive_int, default=None, help="frames per learner, Fig. 6 (default 1e6; quick 1e5)")
    parser.add_argument("--nav-steps", type=positive_int, default=None, help="frames per learner, Fig. 7 (default 2e6; quick 1e5)")
    parser.add_argument("--random-steps", type=positive_int, default=None,
                        help="frames per learner, random pairs (default 2e6; quick 2e5)")
    parser.add_argument("--wander-limit", type=positive_int, default=10_000, help="time limit of a wander episode")
    parser.add_argument("--nav-limit", type=positive_int, default=1000, help="time limit of a navigation episode")
    parser.add_argument("--train-limit", type=positive_int, default=None,
                        help="fig7/random: the navigation episodes' time limit in training only (a truncation, which "
                             "bootstraps; suffix _trainT; default --nav-limit); the evaluations keep --nav-limit")
    parser.add_argument("--distance-edges", type=lambda v: tuple(float(x) for x in v.split(",") if x), default=(),
                        help="goal-distance bin edges in cells, comma-separated, for fig7/random/reference "
                             "(default none: 2048 states; e.g. 25,50,100,150,200,300,400: 8 bins, 16384 states)")
    parser.add_argument("--maps", nargs="+", default=list(MAPS), choices=MAPS, help="maps (default both)")
    parser.add_argument("--blocked-edge", type=float, default=10.0,
                        help="fig7/random/reference: a sector reads blocked below this range in cells (default 10)")
    parser.add_argument("--bearings", type=positive_int, default=8,
                        help="goal-bearing sectors of the discretiser for fig7/random/reference (default 8)")
    parser.add_argument("--last-move", action="store_true",
                        help="fig7/random: the robot's previous move in the observation and the state (x 9 states; "
                             "GridParams(last_move=True))")
    parser.add_argument("--nearest", action="store_true",
                        help="fig7/random: the nearest flag in the observation and the state (x 2 states; 1 where the "
                             "robot is nearer the goal than ever before in the episode, GridParams(nearest_flag=True))")
    parser.add_argument("--shaping", type=float, default=0.0,
                        help="navigation: shaping on the goal distance, reward + C (d - gamma_s d') in training "
                             "(GridParams.shaping; default 0, the paper's rewards)")
    parser.add_argument("--shaping-gamma", type=float, default=1.0,
                        help="gamma_s of --shaping (GridParams.shaping_gamma; default 1: the distance gained)")
    parser.add_argument("--train-starts", choices=["fixed", "free"], default="fixed",
                        help="fig7: training episodes start at the fixed start (default) or at any free cell "
                             "(exploring starts; the goal stays fixed and the evaluations start at the fixed start)")
    parser.add_argument("--init-policy", choices=["bearing-follower", "slide-keeper", "bug-follower"], default=None,
                        help="random: start every learner from this hand-written table (Q 0 on its move, -GAP on the "
                             "others; amplitudes epsilon-greedy on its move) to see whether training keeps it "
                             "(suffix _initNAME_gapGAP)")
    parser.add_argument("--init-gap", type=float, default=50.0, help="--init-policy: the Q gap (default 50)")
    parser.add_argument("--checkpoints", type=positive_int, default=None,
                        help="greedy evaluations along training (default 20; quick 5)")
    parser.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                        help="draw one random-pairs figure from these result files (no training) to "
                             "--figures/--out, named by --merge-name")
    parser.add_argument("--merge-name", default="gridnav_random_pairs_merged.png")
    args = parser.parse_args(argv)
    needs = {"slide-keeper": ("--last-move",), "bug-follower": ("--last-move", "--nearest")}.get(args.init_policy, ())
    if any(not getattr(args, flag[2:].replace("-", "_")) for flag in needs) or (args.init_policy and args.bearings != 8
                                                                                and args.init_policy != "bearing-follower"):
        parser.error(f"--init-policy {args.init_policy} needs {' and '.join(needs)} and 8 bearing sectors")
    if not (args.init_gap >= 0 and args.init_gap < float("inf")):
        parser.error(f"--init-gap must be finite and >= 0, got {args.init_gap}")
    args.figures = args.figures or args.out
    if args.merge:
        os.makedirs(args.figures, exist_ok=True)
        return merge_random_pairs(args.merge, os.path.join(args.figures, args.merge_name))
    # explicit flags win over --quick's budgets
    for name, full, quick in (("wander_steps", 1e6, 1e5), ("nav_steps", 2e6, 1e5), ("random_steps", 2e6, 2e5),
                              ("checkpoints", 20, 5)):
        if getattr(args, name) is None:
            setattr(args, name, quick if args.quick else full)
    args.wander_steps, args.nav_steps, args.random_steps = int(args.wander_steps), int(args.nav_steps), int(args.random_steps)
    torch.set_num_threads(1)
    os.makedirs(args.out, exist_ok=True)
    os.makedirs(args.figures, exist_ok=True)
    written = []
    t0 = time.perf_counter()
    results = {"args": vars(args), "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                                              f"torch {torch.__version__}"}
    parts = {"fig6": fig6, "fig7": fig7, "random": random_pairs, "reference": reference}
    for part in args.parts:
        results[part] = parts[part](args, written)
    results["wall_s"] = time.perf_counter() - t0
    path = os.path.join(args.out, f"grid_navigation_{'_'.join(args.parts)}{state_tag(args)}.json")
    with open(path, "w") as f:
        json.dump(results, f, indent=1)
    written.append(path)
    print(f"total wall time {results['wall_s']:.0f} s")
    return written


if __name__ == "__main__":
    print("wrote:\n" + "\n".join("  " + p for p in main()))
