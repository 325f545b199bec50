"""Tabular QiRL on the office-corridor robot (Dong et al. 2012, Sec. V-B, Figs. 8 and 9), on the fast path.

The MT-R-like robot starts at the west end of the corridor and must enter the pointed room (default
the 4th on the north side, ``--room 3``; reward -1 per step, +100 in the room, -100 on collision,
time limit 400 steps). State: the six fused sensor readings in three bins (< 0.5 m, 0.5-1.5 m,
>= 1.5 m) and eight odometry goal-bearing sectors, 3^6 x 8 = 5832 states (``--bearings`` changes
the number of sectors; ``--distance-edges`` adds goal-distance bins). Methods, all at the same
frames: the library's default QiRL ("judged-action"), "judged-boltzmann" (amplitudes matched to the
Boltzmann probabilities of Q), the paper's rule ("paper"), Q-learning epsilon-greedy and Boltzmann.

Each method trains ``--learners`` independent learners (seeds N..N+L-1, ``--seed N``, default 0; the
training env's seed is N too), each fed by ``--robots``
robots (``NavRunner(robots_per_learner=R)``, one C kernel call per lockstep step), for ``--steps``
robot-steps per learner. At ``--checkpoints`` points the greedy policy of every learner (QiRL: the
most probable action; Q-learning: argmax Q) is evaluated on ``--eval-episodes`` fresh episodes
(first episode of one robot each, own env seed; ``--final-episodes`` at the last): success (in the room), collision, timeout.
``--noise`` scales both sensors' noise (sigma_abs, sigma_rel, dropout) by the given factors.
``--train-starts corridor`` starts the training episodes anywhere along the corridor (exploring
starts, not the paper's protocol; evaluation stays at the paper's start). ``--eta-final E``: a
step-size schedule, ``--eta`` in the first half of the training parts (between checkpoints), then
geometric down to E in the last (suffix ``_etatoE``). ``--shaping C`` adds
shaping on the distance to the room's centre to the training reward (``CorridorParams.shaping``:
``+ C (d - d')``, the distance gained in metres; suffix ``_shapeC``). ``--merge A.json B.json``
only redraws one curves figure from runs at the same frames (e.g. one process per method).

Writes, under ``--out`` (default ``outputs/corridor``; PNGs under ``--figures``, default ``--out``),
per noise factor f: ``corridor_room{r}_noise{f}.json`` (every number), ``..._curves.png`` (greedy success and training success vs robot-steps per learner,
mean and 95 % bootstrap band over learners) and ``..._traj.png`` (greedy trajectories of the default
QiRL learner with the median final success, legend start / goal room / path / collision), and
prints what it wrote. ``--out docs/img`` regenerates the committed figures on purpose.
``qirl reproduce fig9`` runs this script into a run directory; ``--quick`` is a smoke run (under a minute on 2 cores).

Run from the repository root, e.g. ``OMP_NUM_THREADS=1 python examples/corridor.py --noise 1``.
"""

import argparse
import dataclasses
import json
import math
import os
import platform
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from qirl_envs import Corridor, CorridorEnv, CorridorParams, RangeDiscretizer, exploring_starts, office_floor_plan  # noqa: E402
from qirl_envs.render import render_corridor  # noqa: E402
from qirl_envs.sensors import INFRARED, ULTRASONIC  # noqa: E402
from qirl_torch import Hyperparameters, QLearning  # noqa: E402
from qirl_torch.configs import config_hyperparameters, make_qirl  # noqa: E402
from qirl_torch.evaluation import mean_ci, proportion_ci  # noqa: E402
from qirl_torch.hyperparameters import scheduled_hyperparameters, step_size_schedule  # noqa: E402
from qirl_torch.nav_runner import NavRunner  # noqa: E402
from qirl_torch.cli.common import positive_int  # noqa: E402

METHODS = ("judged-action", "judged-boltzmann", "paper", "q-epsilon-greedy", "q-boltzmann")
SENSOR_ANGLES = [math.radians(a) for a in (0.0, 45.0, 90.0, 180.0, -90.0, -45.0)]  # corridor.SENSOR_ANGLES_DEG


def corridor_params(noise: float, max_steps: int, collision_reward: float = -100.0) -> CorridorParams:
    """Default corridor parameters with both sensors' noise (sigma_abs, sigma_rel, dropout) x ``noise``."""
    return CorridorParams(ultrasonic=ULTRASONIC.scaled(noise), infrared=INFRARED.scaled(noise), max_steps=max_steps,
                          collision_reward=collision_reward)


def make_algorithm(name: str, S: int, A: int):
    if name.startswith("q-"):
        return QLearning(torch.ones(S, A, dtype=torch.bool), name[2:].replace("-", "_"))
    return make_qirl(name)


def greedy_eval(greedy: torch.Tensor, episodes: int, seed: int, plan, params, disc) -> dict:
    """Greedy policies ``greedy`` int64 ``[L, S]`` -> per learner success, collision, timeout
    fractions and mean steps, float ``[L]``, over ``episodes`` first episodes (one robot each).

    Runs on NavRunner with a frozen Q-learner (Q = one-hot of the greedy action, epsilon 0, eta
    1e-30: the argmax never changes), one robot per (learner, episode), env seed ``seed``."""
    L, S = greedy.shape
    A = len(params.commands)
    n = L * episodes
    runner = NavRunner(CorridorEnv(n, plan=plan, params=params, seed=seed), QLearning(torch.ones(S, A, dtype=torch.bool)),
                       Hyperparameters.create(n, eta=1e-30, epsilon=0.0, seed=list(range(n))), 1, disc)
    runner.tables["q"].copy_(torch.nn.functional.one_hot(greedy, A).float().repeat_interleave(episodes, 0))
    res = runner.run()
    success = res.success[:, 0].view(L, episodes).float()
    collision = (res.terminated[:, 0] & ~res.success[:, 0]).view(L, episodes).float()
    return {"success": success.mean(1), "collision": collision.mean(1), "timeout": (1 - success - collision).mean(1),
            "steps": res.steps[:, 0].view(L, episodes).float().mean(1)}


def rollouts(greedy_row: torch.Tensor, n: int, seed: int, plan, params, disc):
    """``n`` greedy episodes of one policy ``[S]`` in the torch core -> list of (path ``[T, 2]``, outcome)."""
    core = Corridor(plan, params)
    g = torch.Generator().manual_seed(seed)
    state, obs = core.reset(n, g)
    paths, alive = [state.pose[:, :2].clone()], torch.ones(n, dtype=torch.bool)
    end, outcome = torch.full((n,), params.max_steps), ["timeout"] * n
    for t in range(params.max_steps):
        state, obs, reward, term, trunc = core.step(state, greedy_row[disc(obs)], g)
        for i in (alive & term).nonzero().flatten().tolist():
            outcome[i] = "goal" if reward[i] > 0 else "collision"
        end = torch.where(alive & (term | trunc), t + 1, end)
        alive &= ~(term | trunc)
        paths.append(state.pose[:, :2].clone())
        if not bool(alive.any()):
            break
    traj = torch.stack(paths, 1)
    return [(traj[i, : int(end[i]) + 1].numpy(), outcome[i]) for i in range(n)]


def draw_trajectories(path: str, plan, params, runs, title: str) -> None:
    """Fig. 9 analogue: floor plan, target room, greedy paths, starts, collisions, legend."""
    core = Corridor(plan, params)
    x0, y0, x1, y1 = plan.bounds
    fig, ax = plt.subplots(figsize=(10, 5.4))
    ax.imshow(render_corridor(core, None, rays=False), extent=(x0, x1, y0, y1), origin="upper", interpolation="nearest")
    for p, outcome in runs:
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.0, alpha=0.8)
        ax.plot(p[0, 0], p[0, 1], "o", color="tab:green", ms=5)
        if outcome == "collision":
            ax.plot(p[-1, 0], p[-1, 1], "x", color="red", ms=8, mew=2)
        elif outcome == "goal":
            ax.plot(p[-1, 0], p[-1, 1], "*", color="gold", ms=9, mec="k")
    handles = [Line2D([], [], marker="o", color="tab:green", ls="", label="start"),
               Patch(color=(1.0, 0.78, 0.78), label="goal room"), Line2D([], [], color="tab:blue", label="path"),
               Line2D([], [], marker="x", color="red", ls="", mew=2, label="collision"),
               Line2D([], [], marker="*", color="gold", mec="k", ls="", label="reached the room")]
    ax.legend(handles=handles, loc="lower right", fontsize=8, framealpha=0.9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def draw_curves(path: str, out: dict, title: str) -> None:
    """Greedy success and training-episode success vs robot-steps per learner, one line per method
    (mean over learners, 95 % bootstrap band); ``out`` as written to the JSON."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    frames = out["frames"]
    for name, m in out["methods"].items():
        for ax, series in ((axes[0], [c["success"] for c in m["curve"]]), (axes[1], m["train_success"])):
            stats = np.array([mean_ci(x) for x in series])
            ax.plot(frames, stats[:, 0], label=name)
            ax.fill_between(frames, stats[:, 1], stats[:, 2], alpha=0.2)
    axes[0].set_ylabel("greedy success (from the start)")
    axes[1].set_ylabel("training-episode success")
    for ax in axes:
        ax.set_xlabel("robot-steps per learner")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=8)
    learners = len(next(iter(out["methods"].values()))["curve"][0]["success"])
    fig.suptitle(f"{title}: {learners} learners per method (mean, 95 % bootstrap band)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> list[str]:
    """Train and evaluate (or ``--merge``); returns the paths written."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="outputs/corridor", help="folder for the JSON (default outputs/corridor)")
    parser.add_argument("--figures", default=None, help="folder for the PNGs (default: --out)")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: 2 learners x 32 robots, 32000 robot-steps, 2 checkpoints, 5/10 greedy episodes")
    parser.add_argument("--room", type=int, default=3, help="target room on the north side (paper's task: 3)")
    parser.add_argument("--noise", type=float, nargs="+", default=[1.0], help="sensor-noise factors (default 1)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS,
                        help="any of " + ", ".join(METHODS) + " (default all)")
    parser.add_argument("--learners", type=positive_int, default=10, help="independent learners (seeds) per method (default 10)")
    parser.add_argument("--seed", type=int, default=0,
                        help="first learner seed N: learners N..N+L-1, training env seed N (default 0; fresh seeds: e.g. 100)")
    parser.add_argument("--robots", type=positive_int, default=128, help="robots per learner (one table; default 128)")
    parser.add_argument("--steps", type=positive_int, default=1_000_000, help="robot-steps per learner (default 1e6)")
    parser.add_argument("--checkpoints", type=positive_int, default=10, help="greedy evaluations along training (default 10)")
    parser.add_argument("--eval-episodes", type=positive_int, default=20, help="greedy episodes per learner at a checkpoint")
    parser.add_argument("--final-episodes", type=positive_int, default=100, help="greedy episodes per learner at the end")
    parser.add_argument("--bearings", type=positive_int, default=8, help="goal-bearing sectors of the discretiser")
    parser.add_argument("--distance-edges", type=lambda v: tuple(float(x) for x in v.split(",") if x), default=(),
                        help="goal-distance bin edges in metres, comma-separated (default none)")
    parser.add_argument("--eta", type=float, default=0.1, help="learning rate (default 0.1)")
    parser.add_argument("--eta-final", type=float, default=None,
                        help="a step-size schedule: --eta in the first half of the checkpoint parts, then geometric "
                             "down to this in the last part (NavRunner.set_hyperparameters; default: constant --eta)")
    parser.add_argument("--epsilon", type=float, default=0.1,
                        help="epsilon-greedy rate and judged-action's floor (default 0.1)")
    parser.add_argument("--temperature", type=float, default=1.0, help="Boltzmann temperature")
    parser.add_argument("--max-steps", type=positive_int, default=400, help="episode time limit")
    parser.add_argument("--collision-reward", type=float, default=-100.0, help="paper: -100")
    parser.add_argument("--shaping", type=float, default=0.0,
                        help="shaping on the room-centre distance in training, reward + C (d - gamma_s d'), d in metres "
                             "(CorridorParams.shaping; default 0, the paper's rewards); evaluation counts success and collision only")
    parser.add_argument("--shaping-gamma", type=float, default=1.0,
                        help="gamma_s of --shaping (CorridorParams.shaping_gamma; default 1: the distance gained)")
    parser.add_argument("--train-starts", choices=("start", "corridor"), default="start",
                        help="training episodes start at the paper's start (default) or anywhere along the corridor "
                             "(x 1-14 m, any heading: exploring starts); evaluation always from the paper's start")
    parser.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                        help="only draw one curves figure (--out/--merge-name) from JSONs of runs at the same frames")
    parser.add_argument("--merge-name", default="corridor_merged_curves.png", help="file name of the --merge figure")
    args = parser.parse_args(argv)
    if args.quick:
        args.learners, args.robots, args.steps, args.checkpoints = 2, 32, 32_000, 2
        args.eval_episodes, args.final_episodes = 5, 10
    torch.set_num_threads(1)
    figures = args.figures or args.out
    os.makedirs(args.out, exist_ok=True)
    os.makedirs(figures, exist_ok=True)
    if args.merge:
        runs = [json.load(open(p)) for p in args.merge]
        merged = {**runs[0], "methods": {k: v for r in runs for k, v in r["methods"].items()}}
        if any(r["frames"] != runs[0]["frames"] for r in runs):
            raise SystemExit("--merge: the runs have different frames")
        path = os.path.join(figures, args.merge_name)
        draw_curves(path, merged, f"Office corridor, room north {runs[0]['room']}, sensor noise x{runs[0]['noise']:g}")
        return [path]
    plan = office_floor_plan(target_room=("north", args.room))
    etas = step_size_schedule(args.eta, args.eta_final, args.checkpoints)  # constant without --eta-final

    disc = RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=args.bearings, sensor_angles=SENSOR_ANGLES,
                            distance_edges=args.distance_edges or None)
    S, A, L, R = disc.num_states, 5, args.learners, args.robots
    lock_steps = math.ceil(args.steps / R / args.checkpoints)  # lockstep steps per checkpoint
    frames = [lock_steps * R * (c + 1) for c in range(args.checkpoints)]
    print(f"Corridor, target room north {args.room}: {len(args.methods)} methods x {L} learners x {R} robots, "
          f"{frames[-1]} robot-steps per learner, {S} states; eta {args.eta}, gamma 0.99, epsilon {args.epsilon}, "
          f"temperature {args.temperature}", flush=True)
    written = []
    for noise in args.noise:
        params = corridor_params(noise, args.max_steps, args.collision_reward)
        tag = (f"corridor_room{args.room}_noise{noise:g}" + ("" if args.collision_reward == -100 else f"_coll{-args.collision_reward:g}")
               + (f"_dist{len(args.distance_edges) + 1}" if args.distance_edges else "") + (f"_seed{args.seed}" if args.seed else "")
               + (f"_etato{args.eta_final:g}" if args.eta_final is not None else ""))
        train_plan, train_params = plan, dataclasses.replace(params, shaping=args.shaping, shaping_gamma=args.shaping_gamma)
        if args.shaping:
            tag += f"_shape{args.shaping:g}" + (f"g{args.shaping_gamma:g}" if args.shaping_gamma != 1 else "")
        if args.train_starts == "corridor":  # exploring starts: uniform x in [1, 14] m, y 1 +- 0.3 m, any heading
            train_plan, start_jitter = exploring_starts(plan)
            train_params = dataclasses.replace(train_params, start_jitter=start_jitter)
            tag += "_corridorstarts"
        out = {"command": "python examples/corridor.py " + " ".join(os.sys.argv[1:] if argv is None else argv), "room": args.room, "noise": noise,
               "learners": L, "robots_per_learner": R, "frames": frames, "states": S, "machine": platform.processor() or platform.machine(),
               "torch": torch.__version__, "first_seed": args.seed, "eta": args.eta, "eta_final": args.eta_final,
               "eta_per_part": etas if args.eta_final is not None else None, "shaping": args.shaping, "shaping_gamma": args.shaping_gamma, "methods": {}}
        for name in args.methods:
            t0 = time.perf_counter()
            extra = {} if name.startswith("q-") else config_hyperparameters(name)  # k, phases; --epsilon wins
            hp = Hyperparameters.create(L, **{**extra, **dict(eta=args.eta, gamma=0.99, epsilon=args.epsilon,
                                                              temperature=args.temperature, seed=list(range(args.seed, args.seed + L)))})
            # episode records: more than the robots can end (a collision takes >= 1 step)
            runner = NavRunner(CorridorEnv(L * R, plan=train_plan, params=train_params, seed=args.seed), make_algorithm(name, S, A), hp,
                               lock_steps * args.checkpoints * R // 4 + R, disc, robots_per_learner=R)
            curve, train, prev_e, prev_s, eval_s = [], [], torch.zeros(L), torch.zeros(L), 0.0
            for c in range(args.checkpoints):
                # a step-size schedule (constant without --eta-final): the part up to checkpoint c runs at eta_c
                runner.set_hyperparameters(scheduled_hyperparameters(hp, c, args.checkpoints, eta=args.eta_final))
                res = runner.run(max_steps=lock_steps)
                e, s = res.episodes_done.float(), res.success.float().sum(1)
                train.append(((s - prev_s) / (e - prev_e).clamp_min(1)).tolist())
                prev_e, prev_s = e, s
                t1 = time.perf_counter()
                n_ep = args.final_episodes if c == args.checkpoints - 1 else args.eval_episodes
                ev = greedy_eval(runner.greedy_actions(), n_ep, 10_000 + c, plan, params, disc)
                eval_s += time.perf_counter() - t1
                curve.append({k: v.tolist() for k, v in ev.items()})
            wall = time.perf_counter() - t0
            if bool(runner.state["finished"].any()):  # a learner that used up its episode records stopped learning
                raise RuntimeError(f"{name}: a learner ran out of episode records; raise the record count")
            final = curve[-1]
            succ = mean_ci(final["success"])
            pooled = proportion_ci(int(round(sum(final["success"]) * args.final_episodes)), L * args.final_episodes)
            coll = mean_ci(final["collision"])
            out["methods"][name] = {"curve": curve, "train_success": train, "wall_s": wall, "eval_s": eval_s,
                                    "episodes": res.episodes_done.tolist(), "greedy": runner.greedy_actions().tolist(),
                                    "final": {"success": succ, "success_pooled": pooled, "collision": coll,
                                              "timeout": mean_ci(final["timeout"]), "steps": mean_ci(final["steps"])}}
            print(f"  noise x{noise:g} {name:17s} greedy success {succ[0]:.3f} [{succ[1]:.3f}, {succ[2]:.3f}]  "
                  f"collisions {coll[0]:.3f} [{coll[1]:.3f}, {coll[2]:.3f}]  timeouts {mean_ci(final['timeout'])[0]:.3f}  "
                  f"training success (last part) {np.mean(train[-1]):.3f}  episodes/learner {float(e.mean()):.0f}  "
                  f"{wall:.0f} s ({eval_s:.0f} s evaluating)", flush=True)
        path = os.path.join(args.out, tag + ".json")
        with open(path, "w") as f:
            json.dump(out, f)
        written.append(path)
        path = os.path.join(figures, tag + "_curves.png")
        draw_curves(path, out, f"Office corridor, room north {args.room}, sensor noise x{noise:g}")
        written.append(path)
        # trajectories of the default QiRL learner with the median final greedy success
        name = args.methods[0]
        m = out["methods"][name]
        order = np.argsort(m["curve"][-1]["success"], kind="stable")
        learner = int(order[len(order) // 2])
        runs = rollouts(torch.tensor(m["greedy"][learner]), 12, 123, plan, params, disc)
        k = sum(o == "goal" for _, o in runs)
        c = sum(o == "collision" for _, o in runs)
        path = os.path.join(figures, tag + "_traj.png")
        draw_trajectories(path, plan, params, runs, f"{name}, learner {learner} (median), {frames[-1]} robot-steps, noise "
                          f"x{noise:g}: greedy, 12 episodes: {k} reached the room, {c} collided, {12 - k - c} timed out")
        written.append(path)
    return written


if __name__ == "__main__":
    print("wrote:\n" + "\n".join("  " + p for p in main()))
