"""Neural QiRL vs amplitude-PPO vs PPO vs DQN on CartPole-v1: a search, fresh seeds, robustness rows.

Every method gets the same frames, the same on-policy loop where it applies (TorchRL ``Collector``
on Gymnasium's own CartPole-v1 through ``GymWrapper``, ``GAE``, epochs of minibatches, Adam with a
linearly decayed learning rate, gradient-norm clip 0.5), the same two-layer tanh networks of 64
units and the same 4-setting search (two learning rates x one method-specific knob, fixed before
the search ran). Methods:

* ``qirl``: :class:`qirl_torch.neural.AmplificationLoss`, amplitude network, GAE advantages
  normalised per minibatch, targets amplified/shrunk from the collected rows (eq. N3); knob k.
* ``amp-ppo``: the same amplitude network and actor trained by TorchRL's ``ClipPPOLoss`` unchanged;
  knob: entropy coefficient.
* ``ppo``: TorchRL's ``ProbabilisticActor`` (Categorical logits) + ``ClipPPOLoss``; knob: entropy.
* ``dqn``: TorchRL's ``QValueActor`` + ``EGreedyModule`` + ``DQNLoss`` (double DQN, soft target
  update), replay buffer; knob: the target update rate tau.

Evaluation: 100 episodes of the greedy policy (DETERMINISTIC: most probable action / argmax Q) on
env seed 10 000 + run seed, mean return; during training, 20 greedy episodes every 10 batches (the
learning curve and the first frame count at which 475 was reached).

Stages (each appends one JSON line per run to ``<out>/runs.jsonl``; existing runs are skipped, so a
stage can be split over processes with ``--shard i/n`` and resumed)::

    python examples/neural_cartpole.py search --shard 0/2    # and --shard 1/2 beside it
    python examples/neural_cartpole.py final  --shard 0/2    # best setting of each, 10 fresh seeds
    python examples/neural_cartpole.py robust --shard 0/2    # lr x0.3 / x3 of the best
    python examples/neural_cartpole.py probe --methods ppo --setting '{"lr": 0.002, "ent": 0.0}' --lr-scales 0.3
                                                             # a grid setting the search did not choose
    python examples/neural_cartpole.py report                # tables.md + cartpole_curves.png
    python examples/neural_cartpole.py --quick               # all stages at 4096 frames, 1 seed: a smoke run

Run with ``OMP_NUM_THREADS=1`` (one core per process). Results of the docs: docs/neural.md.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch
from torch import nn

from qirl_torch.evaluation import iqm_ci, mean_ci
from qirl_torch.cli.common import positive_int

FRAMES = 100_000
N_ENVS, STEPS = 8, 128            # 1024 frames per batch
EPOCHS, MINIBATCHES = 4, 4
SEARCH_SEEDS = (100, 101)  # a third seed (102) was dropped for time after 1 run; that run is kept, unused
FINAL_SEEDS = tuple(range(1000, 1010))
ROBUST_SEEDS = FINAL_SEEDS[:5]  # cut from 10 for time after 19 qirl runs; those extra runs are kept, unused
GRID = {  # fixed before the search: lr x method knob
    "qirl": [{"lr": lr, "k": k} for lr in (5e-4, 2e-3) for k in (0.5, 2.0)],
    "amp-ppo": [{"lr": lr, "ent": e} for lr in (5e-4, 2e-3) for e in (0.0, 0.01)],
    "ppo": [{"lr": lr, "ent": e} for lr in (5e-4, 2e-3) for e in (0.0, 0.01)],
    "dqn": [{"lr": lr, "tau": t} for lr in (5e-4, 2e-3) for t in (0.01, 0.05)],
}
METHODS = tuple(GRID)
SOLVED = 475.0
RUN_STAGES = ("search", "final", "robust", "probe")  # stages that append runs, in the order of the report's tables
STAGES = RUN_STAGES + ("report",)


def make_env(n: int, seed: int):
    import gymnasium as gym
    from torchrl.envs import GymWrapper

    venv = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    env = GymWrapper(venv, categorical_action_encoding=True)
    env.set_seed(seed)
    return env


def mlp(i: int, o: int, h: int = 64, last_gain: float = 0.01) -> nn.Sequential:
    net = nn.Sequential(nn.Linear(i, h), nn.Tanh(), nn.Linear(h, h), nn.Tanh(), nn.Linear(h, o))
    for m in net:
        if isinstance(m, nn.Linear):
            nn.init.orthogonal_(m.weight, 2 ** 0.5)
            nn.init.zeros_(m.bias)
    nn.init.orthogonal_(net[-1].weight, last_gain)
    return net


@torch.no_grad()
def evaluate(policy, episodes: int, seed: int) -> float:
    """Mean return of the first episode of ``episodes`` parallel envs, greedy actions."""
    from tensordict.nn import InteractionType, set_interaction_type

    env = make_env(episodes, seed)
    td = env.reset()
    ret = torch.zeros(episodes)
    finished = torch.zeros(episodes, dtype=torch.bool)
    with set_interaction_type(InteractionType.DETERMINISTIC):
        while not bool(finished.all()):
            td = policy(td)
            td, nxt = env.step_and_maybe_reset(td)
            ret += td["next", "reward"].reshape(-1) * (~finished)
            finished |= td["next", "done"].reshape(-1)
            td = nxt
    env.close()
    return float(ret.mean())


def _train_returns(batch, ep_ret: torch.Tensor, out: list) -> None:
    r = batch["next", "reward"].reshape(N_ENVS, -1)
    d = batch["next", "done"].reshape(N_ENVS, -1)
    for t in range(r.shape[1]):
        ep_ret += r[:, t]
        for j in torch.nonzero(d[:, t]).flatten().tolist():
            out.append(float(ep_ret[j]))
            ep_ret[j] = 0


def run_on_policy(method: str, seed: int, lr: float, frames: int, k: float = 1.0, ent: float = 0.0,
                  eval_every: int = 10) -> dict:
    """One run of qirl / amp-ppo / ppo on the library's loop, ``qirl_torch.neural.train_on_policy``."""
    import qirl_torch.neural as qn
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ProbabilisticActor, ValueOperator
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.utils import ValueEstimators

    torch.manual_seed(seed)
    env = make_env(N_ENVS, seed)
    if method == "ppo":
        logits = TensorDictModule(mlp(4, 2), ["observation"], ["logits"])
        actor = ProbabilisticActor(logits, in_keys=["logits"], distribution_class=torch.distributions.Categorical,
                                   spec=env.action_spec, return_log_prob=True)
    else:
        actor = qn.AmplitudeActor(qn.AmplitudeNetwork(4, 2, hidden=(64, 64)), spec=env.action_spec, seed=seed)
    critic = ValueOperator(mlp(4, 1, last_gain=1.0), in_keys=["observation"])
    if method == "qirl":
        loss = qn.AmplificationLoss(actor, critic, k=k, kappa_max=0.95)
    else:
        loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=ent, normalize_advantage=True)
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95, average_gae=False)
    opt = torch.optim.Adam(loss.parameters(), lr=lr, eps=1e-5)
    fpb = N_ENVS * STEPS
    n_batches = frames // fpb
    curve, train_returns, ep_ret, seen = [], [], torch.zeros(N_ENVS), [0]
    eval_s = [0.0]

    def record(i, batch, losses):  # training returns every batch, a greedy curve point every eval_every
        seen[0] += batch.numel()
        _train_returns(batch, ep_ret, train_returns)
        if (i + 1) % eval_every == 0 or i + 1 == n_batches:
            te = time.time()
            recent = train_returns[-20:]
            curve.append({"frames": seen[0], "eval_return": evaluate(actor, 20, 20_000 + seed + i),
                          "train_return": sum(recent) / max(len(recent), 1)})
            eval_s[0] += time.time() - te

    t0 = time.time()
    qn.train_on_policy(env, actor, loss, opt, total_frames=n_batches * fpb, frames_per_batch=fpb, epochs=EPOCHS,
                       minibatches=MINIBATCHES, max_grad_norm=0.5, generator=torch.Generator().manual_seed(seed),
                       callback=record)
    train_s = time.time() - t0 - eval_s[0]
    return {"final_return": evaluate(actor, 100, 10_000 + seed), "train_s": train_s, "curve": curve}


def dqn_updates(loss, opt, target, rb, n: int) -> None:
    """``n`` DQN updates, each on a batch sampled from the replay buffer ``rb``: one Adam step on
    ``loss`` with the gradient norm clipped at 10, then a soft target update."""
    for _ in range(n):
        out = loss(rb.sample())
        opt.zero_grad()
        out["loss"].backward()
        nn.utils.clip_grad_norm_(loss.parameters(), 10.0)
        opt.step()
        target.step()


def run_dqn(seed: int, lr: float, frames: int, tau: float = 0.01, eval_every: int = 80) -> dict:
    from tensordict.nn import TensorDictSequential
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.modules import EGreedyModule, QValueActor
    from torchrl.objectives import DQNLoss, SoftUpdate

    torch.manual_seed(seed)
    env = make_env(N_ENVS, seed)
    qnet = QValueActor(mlp(4, 2, last_gain=1.0), in_keys=["observation"], spec=env.action_spec_unbatched)
    explore = EGreedyModule(env.action_spec_unbatched, eps_init=1.0, eps_end=0.05, annealing_num_steps=frames // 2)
    policy = TensorDictSequential(qnet, explore)
    loss = DQNLoss(qnet, action_space=env.action_spec_unbatched, delay_value=True, double_dqn=True)
    loss.make_value_estimator(gamma=0.99)
    target = SoftUpdate(loss, tau=tau)
    opt = torch.optim.Adam(loss.parameters(), lr=lr)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=128)
    fpb = N_ENVS * 16                 # 128 frames per batch, 16 updates: one update per 8 frames
    n_batches = frames // fpb
    collector = Collector(env, policy, frames_per_batch=fpb, total_frames=n_batches * fpb,
                          auto_register_policy_transforms=False)
    curve, train_returns, ep_ret, seen, t0, eval_s = [], [], torch.zeros(N_ENVS), 0, time.time(), 0.0
    for i, batch in enumerate(collector):
        seen += batch.numel()
        _train_returns(batch, ep_ret, train_returns)
        rb.extend(batch.reshape(-1))
        explore.step(batch.numel())
        if len(rb) >= 1000:
            dqn_updates(loss, opt, target, rb, 16)
        if (i + 1) % eval_every == 0 or i + 1 == n_batches:
            te = time.time()
            recent = train_returns[-20:]
            curve.append({"frames": seen, "eval_return": evaluate(qnet, 20, 20_000 + seed + i),
                          "train_return": sum(recent) / max(len(recent), 1)})
            eval_s += time.time() - te
    collector.shutdown()
    return {"final_return": evaluate(qnet, 100, 10_000 + seed), "train_s": time.time() - t0 - eval_s, "curve": curve}


def run(method: str, setting: dict, seed: int, frames: int = FRAMES, lr_scale: float = 1.0) -> dict:
    lr = setting["lr"] * lr_scale
    if method == "dqn":
        res = run_dqn(seed, lr, frames, tau=setting["tau"])
    else:
        res = run_on_policy(method, seed, lr, frames, k=setting.get("k", 1.0), ent=setting.get("ent", 0.0))
    solved_at = next((c["frames"] for c in res["curve"] if c["eval_return"] >= SOLVED), None)
    return {"method": method, "setting": setting, "seed": seed, "frames": frames, "lr_scale": lr_scale,
            "solved_at_frames": solved_at, **res}


# -- stages ---------------------------------------------------------------------------------------
def _key(method, setting, seed, lr_scale, stage):
    return json.dumps([stage, method, setting, seed, lr_scale], sort_keys=True)


def load(path: str) -> list[dict]:
    """The rows of ``runs.jsonl`` (none if it does not exist yet); a line that is not JSON is refused by number."""
    if not os.path.exists(path):
        return []
    rows = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if line.strip():
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError as e:
                    raise ValueError(f"{path}:{n} is not a JSON row ({e}); fix or remove that line to resume") from None
    return rows


def search_scores(rows: list[dict], quick: bool = False) -> dict:
    """Per method with a complete search: [(mean final return, mean greedy curve, setting)] in grid order."""
    seeds = SEARCH_SEEDS[:1] if quick else SEARCH_SEEDS
    out = {}
    for m in METHODS:
        scores = []
        for s in GRID[m][:1] if quick else GRID[m]:
            runs = [r for r in rows if r["stage"] == "search" and r["method"] == m
                    and r["setting"] == s and r["seed"] in seeds]
            if len(runs) == len(seeds):
                scores.append((float(np.mean([r["final_return"] for r in runs])),
                               float(np.mean([c["eval_return"] for r in runs for c in r["curve"]])), s))
        if len(scores) == (1 if quick else len(GRID[m])):
            out[m] = scores
    return out


def _choice(scores: list[tuple]) -> tuple:
    """The rule on one method's scores: highest mean final return, then mean greedy curve, then grid order."""
    return max(enumerate(scores), key=lambda x: (x[1][0], x[1][1], -x[0]))[1]


def best_settings(rows: list[dict], quick: bool = False) -> dict:
    """Per method, the search setting with the highest mean final return over the search seeds.

    Exact ties (several settings at the 500 cap, as at 3e5 frames) go to the higher mean greedy curve
    over the seeds (the faster learner), then to the earlier setting in the grid.
    """
    return {m: _choice(scores)[2] for m, scores in search_scores(rows, quick).items()}


def selection(rows: list[dict]) -> str:
    """The search's choice per method with the two keys of the rule, for the report ("" before a complete search)."""
    lines = []
    for m, scores in search_scores(rows).items():
        final, area, s = _choice(scores)
        ties = sum(x[0] == final for x in scores) - 1
        lines.append(f"* {m}: {_setting(s)} (mean final return {final:.1f}, mean greedy curve {area:.1f}"
                     + (f"; {ties} other setting(s) tied on the final return)" if ties else ")"))
    return "\n".join(lines)


def jobs(stage: str, rows: list[dict], methods, quick: bool = False, robust_seeds: int = len(ROBUST_SEEDS),
         lr_scales: tuple = (0.3, 3.0), setting: dict | None = None) -> list[tuple]:
    """(method, setting, seed, lr scale) of every run of ``stage``.

    search: every grid setting on the search seeds; final: the search's choice on the final seeds; robust: the
    choice at ``lr_scales`` on the first ``robust_seeds`` final seeds; probe: ``setting`` (a grid setting not
    chosen by the search) at ``lr_scales`` on those seeds, for a question the other stages raise.
    """
    search_seeds, final_seeds = (SEARCH_SEEDS[:1], FINAL_SEEDS[:1]) if quick else (SEARCH_SEEDS, FINAL_SEEDS)
    if stage == "search":
        return [(m, s, seed, 1.0) for m in methods for s in (GRID[m][:1] if quick else GRID[m]) for seed in search_seeds]
    seeds = final_seeds if stage == "final" or quick else FINAL_SEEDS[:robust_seeds]
    if stage == "probe":
        bad = [m for m in methods if setting not in GRID[m]]
        if setting is None or bad:
            raise SystemExit(f"the probe stage needs --setting, a setting of the grid of each method; {setting!r} "
                             f"is not in the grid of {bad or list(methods)}")
        return [(m, setting, seed, sc) for m in methods for sc in lr_scales for seed in seeds]
    best = best_settings(rows, quick)
    missing = [m for m in methods if m not in best]
    if missing:
        raise SystemExit(f"the search is not complete for {missing}: run the 'search' stage first")
    scales = (1.0,) if stage == "final" else lr_scales
    return [(m, best[m], seed, sc) for m in methods for sc in scales for seed in seeds]


# -- report ---------------------------------------------------------------------------------------
def _fmt(ci: tuple[float, float, float], digits: int = 1) -> str:
    return f"{ci[0]:.{digits}f} [{ci[1]:.{digits}f}, {ci[2]:.{digits}f}]"


def _setting(s: dict) -> str:
    return ", ".join(f"{k} {v:g}" for k, v in s.items())


def _group(rows, stage):
    groups: dict = {}
    for r in rows:
        if r["stage"] == stage:
            groups.setdefault((r["method"], _setting(r["setting"]), r["lr_scale"]), []).append(r)
    return groups


def table(rows, stage: str) -> str:
    lines = ["| method | setting | lr x | seeds | mean return | IQM return | seeds >= 475 | first curve point >= 475 (median frames, n seeds) | train s/run |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (method, setting, scale), rs in sorted(_group(rows, stage).items()):
        ret = np.array([r["final_return"] for r in rs])
        solved = [r["solved_at_frames"] for r in rs if r["solved_at_frames"] is not None]
        frames = f"{int(np.median(solved))} (n={len(solved)})" if solved else "-"
        lines.append(f"| {method} | {setting} | {scale:g} | {len(rs)} | {_fmt(mean_ci(ret))} | {_fmt(iqm_ci(ret))} | "
                     f"{int((ret >= SOLVED).sum())}/{len(rs)} | {frames} | {np.mean([r['train_s'] for r in rs]):.0f} |")
    return "\n".join(lines)


def curves(rows, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for (method, setting, scale), rs in sorted(_group(rows, "final").items()):
        frames = [c["frames"] for c in rs[0]["curve"]]
        n = min(len(r["curve"]) for r in rs)
        y = np.array([[c["eval_return"] for c in r["curve"][:n]] for r in rs])
        lo, hi = np.percentile(y, [25, 75], axis=0)
        ax.plot(frames[:n], y.mean(0), label=f"{method} ({setting}; {len(rs)} seeds)")
        ax.fill_between(frames[:n], lo, hi, alpha=0.2)
    ax.axhline(SOLVED, color="k", lw=0.8, ls="--", label="475")
    ax.set_xlabel("frames")
    ax.set_ylabel("greedy return (20 episodes)")
    ax.set_title("CartPole-v1: mean over seeds, band = interquartile range")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(rows: list[dict], out_dir: str, figures: str) -> list[str]:
    """Write ``out_dir/tables.md`` and ``figures/cartpole_curves.png``; return the paths."""
    parts = []
    for stage in RUN_STAGES:
        if any(r["stage"] == stage for r in rows):
            title = "probe (grid settings the search did not choose)" if stage == "probe" else stage
            parts.append(f"### {title}\n\n{table(rows, stage)}\n")
            chosen = selection(rows) if stage == "search" else ""
            if chosen:
                parts.append(f"Chosen (highest mean final return, ties to the higher mean greedy curve):\n\n{chosen}\n")
    md = os.path.join(out_dir, "tables.md")
    with open(md, "w") as f:
        f.write("\n".join(parts))
    written = [md]
    if any(r["stage"] == "final" for r in rows):
        os.makedirs(figures, exist_ok=True)
        png = os.path.join(figures, "cartpole_curves.png")
        curves(rows, png)
        written.append(png)
    print("\n".join(parts))
    return written


def main(argv=None) -> list[str]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("stages", nargs="*", default=["search", "final", "robust", "report"],
                   help=f"stages to run, in order: {', '.join(STAGES)} (default: all but probe)")
    p.add_argument("--out", default="outputs/neural_cartpole",
                   help="folder of runs.jsonl (appended, resumed) and tables.md (default outputs/neural_cartpole)")
    p.add_argument("--figures", default=None, help="folder for cartpole_curves.png (default: --out)")
    p.add_argument("--methods", default=",".join(METHODS), help=f"comma list of {', '.join(METHODS)} (default: all)")
    p.add_argument("--shard", default="0/1", help="i/n: run every n-th job of a stage starting at i (default 0/1)")
    p.add_argument("--frames", type=positive_int, default=None, help=f"frames per run (default {FRAMES}; --quick 4096)")
    p.add_argument("--robust-seeds", type=int, default=len(ROBUST_SEEDS),
                   help=f"robust and probe stages (and the report): the first N final seeds (default {len(ROBUST_SEEDS)})")
    p.add_argument("--lr-scales", default="0.3,3", help="robust and probe stages: learning-rate factors (default 0.3,3)")
    p.add_argument("--setting", default=None,
                   help='probe stage: a grid setting as JSON, e.g. \'{"lr": 0.002, "ent": 0.01}\'')
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 4096 frames, the first setting of each grid, one search and one final seed")
    a = p.parse_args(argv)
    for st in a.stages:
        if st not in STAGES:
            p.error(f"unknown stage {st!r}; valid: {', '.join(STAGES)}")
    methods = [m for m in a.methods.split(",") if m]
    for m in methods:
        if m not in METHODS:
            p.error(f"unknown method {m!r}; valid: {', '.join(METHODS)}")
    try:
        i, n = (int(x) for x in a.shard.split("/"))
    except ValueError:
        i, n = -1, 0
    if not 0 <= i < n:
        p.error(f"--shard must be i/n with 0 <= i < n, got {a.shard!r}")
    if not 1 <= a.robust_seeds <= len(FINAL_SEEDS):
        p.error(f"--robust-seeds must be in 1..{len(FINAL_SEEDS)}, got {a.robust_seeds}")
    try:
        lr_scales = tuple(float(x) for x in a.lr_scales.split(","))
    except ValueError:
        lr_scales = ()
    if not lr_scales or not all(x > 0 and np.isfinite(x) for x in lr_scales):
        p.error(f"--lr-scales must be a comma list of positive numbers, got {a.lr_scales!r}")
    if a.setting is not None and "probe" not in a.stages:
        p.error("--setting is read by the probe stage only; add 'probe' to the stages or leave --setting out")
    try:
        probe_setting = None if a.setting is None else json.loads(a.setting)
    except json.JSONDecodeError as e:
        p.error(f"--setting must be JSON, got {a.setting!r} ({e})")
    frames = a.frames or (4096 if a.quick else FRAMES)
    robust_seeds = FINAL_SEEDS[:a.robust_seeds]
    torch.set_num_threads(1)
    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, "runs.jsonl")
    written = []
    for stage in a.stages:
        try:
            rows = load(path)
        except ValueError as e:
            p.error(str(e))
        if stage == "report":
            seeds = SEARCH_SEEDS[:1] if a.quick else SEARCH_SEEDS
            used = [r for r in rows if (r["stage"] != "search" or r["seed"] in seeds)
                    and (r["stage"] not in ("robust", "probe") or a.quick or r["seed"] in robust_seeds)]
            if len(used) < len(rows):
                print(f"({len(rows) - len(used)} run(s) on search seeds outside {seeds} or robust seeds outside "
                      f"{robust_seeds} left out)")
            written += report(used, a.out, a.figures or a.out)
            continue
        done = {_key(r["method"], r["setting"], r["seed"], r["lr_scale"], r["stage"]) for r in rows}
        todo = [j for j in jobs(stage, rows, methods, a.quick, a.robust_seeds, lr_scales, probe_setting)
                if _key(*j, stage) not in done][i::n]
        print(f"{stage}: {len(todo)} runs to do (shard {a.shard})", flush=True)
        for method, setting, seed, scale in todo:
            res = run(method, setting, seed, frames, scale)
            res["stage"] = stage
            with open(path, "a") as f:
                f.write(json.dumps(res) + "\n")
            print(f"{method} {setting} seed {seed} lr x{scale}: return {res['final_return']:.1f}, "
                  f"first 475 at {res['solved_at_frames']} frames, {res['train_s']:.0f} s", flush=True)
        if path not in written:
            written.append(path)
    print("wrote " + ", ".join(written))
    return written


if __name__ == "__main__":
    main()
