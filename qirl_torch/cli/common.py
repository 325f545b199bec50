"""What the subcommands share: environments by name, methods by name, hyperparameter grids from flags.

Heavy imports (torch, gymnasium, the envs) happen inside the functions, so ``qirl --help`` is quick.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field


class UsageError(Exception):
    """Bad input on the command line: printed as ``qirl: error: ...``, exit code 2."""


# ------------------------------------------------------------------ methods
#: the baselines, as the examples name them (examples/standard_tasks.py): (kind, action selection)
BASELINES = {"td-epsilon": ("td", "epsilon_greedy"), "td-boltzmann": ("td", "boltzmann"),
             "q-epsilon": ("q", "epsilon_greedy"), "q-boltzmann": ("q", "boltzmann")}
#: other spellings the examples use
ALIASES = {"td0": "td-epsilon", "td": "td-epsilon", "td-egreedy": "td-epsilon", "q-learning": "q-epsilon",
           "q": "q-epsilon", "q-egreedy": "q-epsilon", "q-epsilon-greedy": "q-epsilon",
           "qirl-paper": "paper", "qirl-matched": "matched", "default": None}


def method_names() -> tuple[str, ...]:
    from ..configs import CONFIGURATIONS

    return tuple(CONFIGURATIONS) + tuple(BASELINES)


def method_help() -> str:
    from ..configs import CONFIGURATIONS, DEFAULT_CONFIGURATION

    return (f"QiRL configurations: {', '.join(CONFIGURATIONS)} (default {DEFAULT_CONFIGURATION!r}; 'paper' is the "
            f"paper's exact rule); baselines: {', '.join(BASELINES)} (TD(0) control needs the model: tabular envs "
            f"only); aliases: td0 = td-epsilon, q-learning = q-epsilon, q-epsilon-greedy = q-epsilon")


def canonical_method(name: str) -> str:
    from ..configs import DEFAULT_CONFIGURATION

    name = name.strip()
    if name in ALIASES:
        name = ALIASES[name] or DEFAULT_CONFIGURATION
    if name not in method_names():
        raise UsageError(f"unknown config {name!r}; choose from {', '.join(method_names())} "
                         f"(or td0, q-learning)")
    return name


def make_algorithm(name: str, mdp=None, num_states: int | None = None, num_actions: int | None = None):
    """The algorithm object of a method name; ``mdp`` for tabular envs, else all actions valid."""
    import torch

    from ..baselines import QLearning, TDControl
    from ..configs import make_qirl

    name = canonical_method(name)
    if name in BASELINES:
        kind, selection = BASELINES[name]
        if kind == "td":
            if mdp is None:
                raise UsageError(f"{name!r} (TD(0) control) needs the transition model; the navigation envs have "
                                 "none: use q-epsilon or q-boltzmann")
            return TDControl(mdp, selection)
        mask = mdp.action_mask if mdp is not None else torch.ones(num_states, num_actions, dtype=torch.bool)
        return QLearning(mask, selection)
    return make_qirl(name)


def method_hyperparameters(name: str) -> dict:
    """Per-learner values a configuration fixes (k, phases), for the QiRL configurations."""
    from ..configs import CONFIGURATIONS, config_hyperparameters

    name = canonical_method(name)
    return config_hyperparameters(name) if name in CONFIGURATIONS else {}


# ------------------------------------------------------------------ hyperparameter flags
#: (flag, Hyperparameters field, type, help)
HP_FLAGS = (
    ("--eta", "eta", float, "learning rate, in (0, 1]"),
    ("--gamma", "gamma", float, "discount factor, in [0, 1]"),
    ("--k", "k", float, "QiRL schedule coefficient of L = F(r, V), >= 0 (the paper's 0.01)"),
    ("--phi1", "phi1", float, "phase phi1 of Q, in [0, pi] (pi, pi: Grover's operator, the paper's)"),
    ("--phi2", "phi2", float, "phase phi2 of Q, in [0, pi]"),
    ("--epsilon", "epsilon", float, "exploration rate of epsilon-greedy and judged configurations, in [0, 1]; "
                                    "judged-action's own default is 0.3"),
    ("--temperature", "temperature", float, "Boltzmann temperature, > 0"),
)


def add_hparam_flags(p: argparse.ArgumentParser, defaults: dict) -> None:
    """``--eta 0.01,0.05`` style flags: a comma-separated list is a grid axis."""
    g = p.add_argument_group("hyperparameters (a comma-separated list is a grid axis: every combination runs, "
                             "all in one batch)")
    for flag, name, _, text in HP_FLAGS:
        shown = "pi" if abs(defaults[name] - math.pi) < 1e-12 else f"{defaults[name]:g}"
        g.add_argument(flag, default=None, metavar="V[,V...]", help=f"{text} (default {shown})")
    g.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="learners per setting, seeds 0..N-1 (default 1; overridden by --seed)")
    g.add_argument("--seed", default=None, metavar="S[,S...]", help="explicit seeds of the learners' random streams")


def parse_list(text: str, kind, flag: str) -> list:
    """``"0.01,0.05"`` -> ``[0.01, 0.05]``; a clear error naming the flag and the bad value."""
    if text is None:
        return None
    items = [t.strip() for t in str(text).split(",")]
    if not items or any(t == "" for t in items):
        raise UsageError(f"{flag}: empty value in {text!r} (give numbers separated by commas)")
    out = []
    for t in items:
        try:
            v = kind(t)
        except ValueError:
            raise UsageError(f"{flag}: {t!r} is not {'an integer' if kind is int else 'a number'}") from None
        if kind is float and not math.isfinite(v):
            raise UsageError(f"{flag}: {t!r} is not a finite number")
        out.append(v)
    return out


def hparam_axes(args, defaults: dict) -> dict:
    """The grid axes the flags give, in flag order, every axis a list (defaults for the rest)."""
    axes = {}
    for flag, name, kind, _ in HP_FLAGS:
        values = parse_list(getattr(args, flag[2:].replace("-", "_")), kind, flag)
        axes[name] = values if values is not None else [defaults[name]]
    if args.seed is not None:
        axes["seed"] = parse_list(args.seed, int, "--seed")
    else:
        n = 1 if args.seeds is None else args.seeds
        if n < 1:
            raise UsageError(f"--seeds: need at least 1, got {n}")
        axes["seed"] = list(range(n))
    return axes


def build_hparams(axes: dict, starts=None):
    """``Hyperparameters.grid(**axes)``; ``starts`` (a list per learner) overrides start_state."""
    import torch

    from ..hyperparameters import Hyperparameters

    try:
        hp = Hyperparameters.grid(**axes)
        if starts is not None:
            values = {k: v for k, v in hp.state_dict().items()}
            values["start_state"] = torch.as_tensor(starts, dtype=torch.int64)
            hp = Hyperparameters(**values)
    except (ValueError, TypeError) as exc:
        raise UsageError(f"bad hyperparameters: {exc}") from None
    return hp


# ------------------------------------------------------------------ environments
NAV_IDS = {
    # id: (kind, GridWorld maps, task, default episode time limit)
    "qirl/GridNav-v0": ("grid", "sparse", "navigation", 1000),
    "qirl/GridNavClustered-v0": ("grid", "clustered", "navigation", 1000),
    "qirl/GridWander-v0": ("grid", "sparse", "wander", 10_000),
    "qirl/Corridor-v0": ("corridor", None, None, 400),
}

ENV_HELP = ("markov58 (the paper's 58-state chain), random-graph:SEED (a random chain like it), a Gymnasium "
            "toy_text id with a transition model (FrozenLake-v1, FrozenLake8x8-v1, Taxi-v4, CliffWalking-v1, "
            "CliffWalkingSlippery-v1), or a navigation id (" + ", ".join(NAV_IDS) + ")")


@dataclass
class TabularTask:
    """A tabular env: the MDP, the start states (fixed list or initial distribution), its time limit."""

    spec: str
    mdp: object
    starts: list | None  # fixed start states (a grid axis), or None: draw from start_probs
    start_probs: object | None
    max_episode_steps: int
    kind: str = "tabular"
    meta: dict = field(default_factory=dict)


@dataclass
class NavTask:
    spec: str
    grid: bool
    maps: str | None
    task: str | None
    max_episode_steps: int
    kind: str = "nav"


def parse_env_kwargs(items) -> dict:
    """``["is_slippery=false", "map_name=8x8"]`` -> ``{"is_slippery": False, "map_name": "8x8"}``."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise UsageError(f"--env-kwarg: {item!r} is not KEY=VALUE")
        key, value = item.split("=", 1)
        low = value.lower()
        if low in ("true", "false"):
            out[key] = low == "true"
        else:
            try:
                out[key] = int(value)
            except ValueError:
                try:
                    out[key] = float(value)
                except ValueError:
                    out[key] = value
    return out


def load_env(spec: str, env_kwargs: dict | None = None, max_episode_steps: int | None = None):
    """A :class:`TabularTask` or :class:`NavTask` from an ENV argument (see :data:`ENV_HELP`)."""
    env_kwargs = dict(env_kwargs or {})
    if spec in NAV_IDS:
        kind, maps, task, limit = NAV_IDS[spec]
        if env_kwargs:
            raise UsageError(f"--env-kwarg is for Gymnasium envs; {spec} takes none")
        return NavTask(spec, kind == "grid", maps, task, max_episode_steps or limit)
    if spec == "markov58" or spec.startswith("random-graph"):
        from qirl_envs import MARKOV58_GOAL, MARKOV58_STARTS, load_markov58, random_chain_graph

        if env_kwargs:
            raise UsageError(f"--env-kwarg is for Gymnasium envs; {spec} takes none")
        if spec == "markov58":
            mdp = load_markov58()
        else:
            head, _, seed = spec.partition(":")
            if head != "random-graph" or not seed.lstrip("-").isdigit():
                raise UsageError(f"env {spec!r}: write random-graph:SEED with an integer SEED, e.g. random-graph:1000")
            try:
                mdp = random_chain_graph(58, seed=int(seed), starts=MARKOV58_STARTS, goal=MARKOV58_GOAL)
            except ValueError as exc:
                raise UsageError(f"env {spec!r}: {exc}") from None
        return TabularTask(spec, mdp, [0], None, max_episode_steps or 100,
                           meta={"start_names": {s: f"S{s + 1}" for s in MARKOV58_STARTS}})
    return _load_gym(spec, env_kwargs, max_episode_steps)


def _load_gym(spec: str, env_kwargs: dict, max_episode_steps):
    import gymnasium as gym
    import numpy as np

    from qirl_envs import mdp_from_gymnasium

    try:
        gspec = gym.spec(spec)
    except gym.error.Error as exc:
        raise UsageError(f"unknown env {spec!r} ({exc}); expected {ENV_HELP}") from None
    try:
        env = gym.make(spec, **env_kwargs).unwrapped
    except TypeError as exc:
        raise UsageError(f"env {spec!r} does not take these --env-kwarg values: {exc}") from None
    if not hasattr(env, "P") or not isinstance(env.observation_space, gym.spaces.Discrete):
        raise UsageError(f"env {spec!r} has no tabular transition model P (Discrete states); tabular envs: "
                         f"{ENV_HELP}")
    S, A = int(env.observation_space.n), int(env.action_space.n)
    mdp = mdp_from_gymnasium(env.P, S, A)
    probs = getattr(env, "initial_state_distrib", None)
    if probs is None:
        probs = np.zeros(S)
        probs[int(env.reset(seed=0)[0])] = 1.0
    limit = max_episode_steps or gspec.max_episode_steps or 200
    return TabularTask(spec, mdp, None, np.asarray(probs, dtype=np.float64), limit, meta={"env_kwargs": env_kwargs})


def draw_starts(task: TabularTask, batch: int, seed: int) -> list[int]:
    """Start states of ``batch`` learners drawn from the task's initial distribution with ``seed``."""
    import numpy as np

    rng = np.random.default_rng(seed)
    return rng.choice(len(task.start_probs), size=batch, p=task.start_probs).tolist()


def goal_states(mdp):
    """States entered by a terminating transition with the largest terminating reward (FrozenLake's goal,
    not its holes; Taxi's drop-off; the chain's goal): what success means for tabular runs."""
    import torch

    term = mdp.transition_terminated() & mdp.action_mask.unsqueeze(-1) & (mdp.probs > 0)
    if not bool(term.any()):
        return mdp.terminating_states()
    best = mdp.reward[term].max()
    hit = term & (mdp.reward == best)
    goal = torch.zeros(mdp.num_states, dtype=torch.bool, device=mdp.device)
    goal[mdp.next_state[hit]] = True
    return goal


def discretizer_for(task: NavTask):
    """The state discretisation the examples use: grid 16 rays x (< 10 cells | free) (+ 8 bearing
    sectors for navigation); corridor 6 fused ranges x 3 bins x 8 bearing sectors."""
    import math as m

    from qirl_envs import RangeDiscretizer

    if task.grid:
        return RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8 if task.task == "navigation" else 0)
    angles = [m.radians(a) for a in (0.0, 45.0, 90.0, 180.0, -90.0, -45.0)]
    return RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=8, sensor_angles=angles)


def make_nav_env(task: NavTask, batch: int, seed: int):
    from qirl_envs import CorridorEnv, GridNavEnv, GridParams
    from qirl_envs.corridor import CorridorParams

    if task.grid:
        return GridNavEnv(batch, task.maps, params=GridParams(task=task.task, max_steps=task.max_episode_steps), seed=seed)
    return CorridorEnv(batch, params=CorridorParams(max_steps=task.max_episode_steps), seed=seed)


def positive_int(text: str) -> int:
    """An argparse ``type`` for counts: a whole number >= 1, written ``300000`` or ``3e5``.

    ``1.5e0`` or ``1e400`` (not whole, or too large for a float) is refused by name, not truncated."""
    try:
        if "e" in text.lower():
            f = float(text)
            if not f.is_integer():
                raise ValueError
            v = int(f)
        else:
            v = int(text)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"need a number >= 1, got {text!r}")
    return v
