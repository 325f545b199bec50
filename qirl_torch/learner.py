"""The batched tabular learner: B independent learners stepped together on one tabular MDP.

The only Python loop is over time steps. Every learner runs its own episodes from its own start
state (``hp.start_state``) and resets on its own when it reaches a terminal state (termination) or
``max_episode_steps`` (truncation, which is not termination: V(s') is still bootstrapped). A
learner stops once it has finished ``num_episodes`` episodes, or, with ``stop_tolerance = e``,
after the first episode in which every update had |Delta V(s)| <= e (the stopping rule of Fig. 1).

Randomness: learner b draws the uniforms of step t from a counter-based hash of (seed_b, stream, t)
(:mod:`qirl_torch.rng`), so learner b does exactly the same thing in a batch of any size, and a
resumed run continues exactly as an uninterrupted one. The device is the MDP's.

Records, per learner and episode (``[B, num_episodes]``): steps, return, success (ended in one of
``goal_states``, default the MDP's terminal states); plus the final tables.
"""

from __future__ import annotations

import math
import os
import tempfile
import warnings
from dataclasses import dataclass

import torch

from qirl_envs.tabular import step as _mdp_step

from . import rng
from ._checks import check_index
from . import native
from .fast import FusedStep, compile_available, supports
from .fast import BACKENDS as _BATCHED_BACKENDS
from .hyperparameters import Hyperparameters

#: ``backend=`` values: the batched ones of :mod:`qirl_torch.fast` and the learner-major C kernel.
BACKENDS = _BATCHED_BACKENDS + ("native",)

#: Host synchronisations are needed only to know when every learner is done; check this often.
DONE_CHECK_EVERY = 64

CHECKPOINT_VERSION = 1

#: Where the native C kernel does not apply (GPU, complex128, ...), ``backend="auto"`` compiles the
#: fused step only for runs of at least this many learner-episodes
#: (B * num_episodes): compilation costs 20-65 s on 2 cores and the compiled step saves roughly
#: 0.5 us per learner-step over the eager fused one (docs/benchmarks.md), so it pays for itself
#: only after ~5e7 learner-steps; at >= 10 steps per episode that is 5e6 learner-episodes.
COMPILE_MIN_WORK = 5_000_000

#: ... and only from this many learners up (below it the per-step Python overhead dominates both).
COMPILE_MIN_BATCH = 256


def choose_backend(algorithm, batch_size: int, device, num_episodes: int = 1, native_ok: bool = False) -> str:
    """The ``"auto"`` backend: ``"native"`` where ``native_ok`` (the C kernel supports the learner
    and builds here, :func:`qirl_torch.native.supports_learner`: CPU, default dtypes), at any size,
    since it has no compilation to amortise; otherwise ``"compiled"`` for runs of at least
    ``COMPILE_MIN_WORK`` learner-episodes from ``COMPILE_MIN_BATCH`` learners up when
    ``torch.compile`` works (it pays for its compilation only then), else ``"fused"``, the
    bit-exact fast path. Algorithms the fused step does not know take ``"readable"``."""
    if not supports(algorithm):
        return "readable"
    if native_ok:
        return "native"
    if batch_size * num_episodes >= COMPILE_MIN_WORK and batch_size >= COMPILE_MIN_BATCH and compile_available():
        return "compiled"
    return "fused"


@dataclass
class LearnerResult:
    """What a run returns. ``steps``, ``returns``, ``success``: ``[B, E]``; ``tables``: final tables
    (e.g. ``amplitudes`` ``[B, S, A]``, ``values`` ``[B, S]``); ``episodes_done`` ``[B]``;
    ``converged_episode`` ``[B]`` (-1 where the stopping rule never fired); ``total_steps``: the
    number of lockstep iterations run."""

    steps: torch.Tensor
    returns: torch.Tensor
    success: torch.Tensor
    tables: dict
    episodes_done: torch.Tensor
    converged_episode: torch.Tensor
    total_steps: int


class TabularLearner:
    """B learners of one algorithm (QiRL or a baseline) on a ``qirl_envs.TabularMDP``.

    Args:
        mdp: the environment (deterministic or stochastic); its device is used throughout.
        algorithm: ``QiRL(...)``, ``TDControl(mdp, ...)`` or ``QLearning(mask, ...)``.
        hparams: :class:`Hyperparameters` of batch size B (moved to the MDP's device).
        num_episodes: episodes per learner, E >= 1.
        max_episode_steps: time limit of an episode (truncation).
        goal_states: bool ``[S]`` counted as success; default ``mdp.terminal``.
        stop_tolerance: e of the stopping rule, or None to always run ``num_episodes``.
        value_dtype: dtype of V (and Q) tables.
        backend: how :meth:`run` steps: ``"readable"`` (:meth:`step`, the reference), ``"fused"``
            (:class:`qirl_torch.fast.FusedStep`, the same arithmetic in fewer, in-place ops),
            ``"compiled"`` (the fused step under ``torch.compile``; falls back to ``"fused"`` when
            compilation is unavailable), ``"native"`` (:mod:`qirl_torch.native`: each learner's
            whole run in C, learner after learner, on a thread pool; CPU, default dtypes; to float
            rounding per step, like "compiled"; ValueError for a learner it does not support) or
            ``"auto"`` (see :func:`choose_backend`). Algorithms the fused step does not know always
            run ``"readable"``. :meth:`step` is always readable.
    """

    def __init__(self, mdp, algorithm, hparams: Hyperparameters, num_episodes: int, max_episode_steps: int = 1000,
                 goal_states: torch.Tensor | None = None, stop_tolerance: float | None = None,
                 value_dtype: torch.dtype = torch.float32, backend: str = "auto"):
        if not isinstance(hparams, Hyperparameters):
            raise TypeError(f"hparams must be Hyperparameters, got {type(hparams).__name__}")
        for name, v in (("num_episodes", num_episodes), ("max_episode_steps", max_episode_steps)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if stop_tolerance is not None and not stop_tolerance >= 0:
            raise ValueError(f"stop_tolerance must be >= 0 or None, got {stop_tolerance!r}")
        device = mdp.device
        self.mdp, self.algorithm = mdp, algorithm
        self.hp = hparams.to(device)
        check_index(self.hp.start_state, "start_state", mdp.num_states)
        if mdp.terminal[self.hp.start_state].any():
            bad = int(self.hp.start_state[mdp.terminal[self.hp.start_state]][0])
            raise ValueError(f"start_state {bad} is a terminal state")
        self.num_episodes, self.max_episode_steps = num_episodes, max_episode_steps
        self.goal_states = mdp.terminal if goal_states is None else goal_states.to(device)
        if self.goal_states.shape != (mdp.num_states,) or self.goal_states.dtype != torch.bool:
            raise ValueError(f"goal_states must be bool [{mdp.num_states}], got {self.goal_states.dtype} {tuple(self.goal_states.shape)}")
        self.stop_tolerance = stop_tolerance
        if backend not in BACKENDS + ("auto",):
            raise ValueError(f"backend must be one of {BACKENDS + ('auto',)}, got {backend!r}")
        self._fused = self._native = None
        B, E = self.hp.batch_size, num_episodes
        self.keys = {s: rng.stream_key(self.hp.seed, s) for s in
                     (rng.STREAM_ACTION, rng.STREAM_TRANSITION, rng.STREAM_EXPLORE, rng.STREAM_EXPLORE_ACTION)}
        self.tables = algorithm.init_tables(mdp.action_mask, B, value_dtype)
        f32 = dict(device=device, dtype=torch.float32)
        self.state = {
            "obs": self.hp.start_state.clone(),
            "episode": torch.zeros(B, dtype=torch.int64, device=device),
            "episode_steps": torch.zeros(B, dtype=torch.int64, device=device),
            "episode_return": torch.zeros(B, **f32),
            "episode_max_dv": torch.zeros(B, **f32),
            "finished": torch.zeros(B, dtype=torch.bool, device=device),
            "converged_episode": torch.full((B,), -1, dtype=torch.int64, device=device),
            "steps": torch.zeros(B, E, dtype=torch.int64, device=device),
            "returns": torch.zeros(B, E, **f32),
            "success": torch.zeros(B, E, dtype=torch.bool, device=device),
            "counter": torch.zeros((), dtype=torch.int64),
        }
        self.backend = self._resolve_backend(backend)

    def _resolve_backend(self, backend: str) -> str:
        if backend == "auto":
            native_ok = native.supports_learner(self) and native.available()
            return choose_backend(self.algorithm, self.hp.batch_size, self.mdp.device, self.num_episodes, native_ok)
        if backend == "native":
            if not native.supports_learner(self):
                raise ValueError(f"backend='native' does not support {self.algorithm!r} with these tables/MDP "
                                 "(see qirl_torch.native.supports_learner); use 'fused' or 'auto'")
            if not native.available():
                warnings.warn("the native backend cannot be built here (no C compiler?); running 'fused'", RuntimeWarning)
                return "fused"
        if not supports(self.algorithm):
            return "readable"
        return backend

    @property
    def counter(self) -> int:
        return int(self.state["counter"])

    def step(self) -> dict:
        """One transition of every active learner; returns the algorithm's update info (``[B]`` each)."""
        st, hp, mdp = self.state, self.hp, self.mdp
        counter = self.counter
        active = ~st["finished"]
        obs = st["obs"]
        draw = lambda stream: rng.uniform(self.keys[stream], counter)  # noqa: E731
        action = self.algorithm.act(self.tables, hp, obs, draw)
        next_obs, reward, terminated = _mdp_step(mdp, obs, action, draw(rng.STREAM_TRANSITION))
        info = self.algorithm.update(self.tables, hp, obs, action, reward, next_obs, terminated, active)

        st["episode_steps"] += active.to(torch.int64)
        st["episode_return"] += torch.where(active, reward, 0.0).to(torch.float32)
        st["episode_max_dv"] = torch.maximum(st["episode_max_dv"], info["delta_v"].abs().to(torch.float32))
        truncated = st["episode_steps"] >= self.max_episode_steps
        ended = active & (terminated | truncated)
        self._record(ended, terminated & self.goal_states[next_obs])

        if self.stop_tolerance is not None:
            converged = ended & (st["episode_max_dv"] <= self.stop_tolerance)
            st["converged_episode"] = torch.where(converged & (st["converged_episode"] < 0), st["episode"],
                                                  st["converged_episode"])
            st["finished"] |= converged
        st["episode"] += ended.to(torch.int64)
        st["finished"] |= st["episode"] >= self.num_episodes
        st["obs"] = torch.where(ended, hp.start_state, torch.where(active, next_obs, obs))
        for key in ("episode_steps", "episode_return", "episode_max_dv"):
            st[key] = torch.where(ended, 0, st[key])
        st["counter"] += 1
        info.update(action=action, reward=reward, next_obs=next_obs, terminated=terminated, truncated=truncated & ~terminated,
                    active=active)
        return info

    def _record(self, ended: torch.Tensor, success: torch.Tensor) -> None:
        st = self.state
        E = self.num_episodes
        flat = torch.arange(ended.shape[0], device=ended.device) * E + st["episode"].clamp_max(E - 1)
        for key, value in (("steps", st["episode_steps"]), ("returns", st["episode_return"]), ("success", success)):
            table = st[key].view(-1)
            table.scatter_(0, flat, torch.where(ended, value.to(table.dtype), table[flat]))

    def run(self, max_steps: int | None = None, checkpoint_path: str | None = None,
            checkpoint_every: int = 10_000) -> LearnerResult:
        """Step until every learner is finished (or ``max_steps`` more lockstep iterations).

        With ``checkpoint_path``, the full learner state is written there atomically every
        ``checkpoint_every`` steps and at the end; :meth:`load_checkpoint` resumes it exactly.
        """
        if self.backend == "native":
            return self._run_native(max_steps, checkpoint_path, checkpoint_every)
        step = self.step
        if self.backend != "readable":
            if self._fused is None:
                self._fused = FusedStep(self, compiled=self.backend == "compiled")
            step = self._fused
        start = counter = self.counter  # a host-side copy of state["counter"], so the loop never syncs
        while max_steps is None or counter - start < max_steps:
            if (counter - start) % DONE_CHECK_EVERY == 0 and bool(self.state["finished"].all()):
                break
            step()
            counter += 1
            if checkpoint_path is not None and (counter - start) % checkpoint_every == 0:
                self.save_checkpoint(checkpoint_path)
        if checkpoint_path is not None:
            self.save_checkpoint(checkpoint_path)
        return self.result()

    def _run_native(self, max_steps, checkpoint_path, checkpoint_every) -> LearnerResult:
        """:meth:`run` with the C kernel (:mod:`qirl_torch.native`): each learner runs its own steps,
        in segments of ``checkpoint_every`` steps when checkpointing. The counter ends where the
        lockstep loop would end it (it checks for the end every :data:`DONE_CHECK_EVERY` steps)."""
        if self._native is None:
            self._native = native.NativeRunner(self)
        limit = math.inf if max_steps is None else max_steps
        start, done = self.counter, 0  # done: lockstep steps since the start of this call
        while done < limit:
            segment = limit - done if checkpoint_path is None else min(limit - done, checkpoint_every)
            busiest = self._native.run(None if segment == math.inf else int(segment))
            if busiest < segment:  # every learner finished inside this segment
                done = min(limit, -(-(done + busiest) // DONE_CHECK_EVERY) * DONE_CHECK_EVERY)
                break
            done += int(segment)
            self.state["counter"].fill_(start + done)
            if checkpoint_path is not None and done < limit:
                self.save_checkpoint(checkpoint_path)
        self.state["counter"].fill_(start + done)
        if checkpoint_path is not None:
            self.save_checkpoint(checkpoint_path)
        return self.result()

    def result(self) -> LearnerResult:
        st = self.state
        return LearnerResult(steps=st["steps"], returns=st["returns"], success=st["success"], tables=self.tables,
                             episodes_done=st["episode"].clamp_max(self.num_episodes),
                             converged_episode=st["converged_episode"], total_steps=self.counter)

    def greedy_actions(self) -> torch.Tensor:
        """Each learner's greedy (most probable) action in every state, int64 ``[B, S]``."""
        return self.algorithm.greedy_actions(self.tables, self.hp)

    # -- checkpoints ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"version": CHECKPOINT_VERSION, "algorithm": self.algorithm.name,
                "num_episodes": self.num_episodes, "max_episode_steps": self.max_episode_steps,
                "tables": dict(self.tables), "state": dict(self.state), "hparams": self.hp.state_dict()}

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; the learner must have been built with the same set-up."""
        if sd.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"checkpoint version {sd.get('version')!r} is not {CHECKPOINT_VERSION}")
        if sd["algorithm"] != self.algorithm.name:
            raise ValueError(f"checkpoint is for algorithm {sd['algorithm']!r}, this learner runs {self.algorithm.name!r}")
        for name, mine in (("num_episodes", self.num_episodes), ("max_episode_steps", self.max_episode_steps)):
            if sd[name] != mine:
                raise ValueError(f"checkpoint has {name}={sd[name]}, this learner {mine}")
        for group, target in (("tables", self.tables), ("state", self.state)):
            for key, value in target.items():
                if key not in sd[group] or sd[group][key].shape != value.shape or sd[group][key].dtype != value.dtype:
                    got = sd[group].get(key)
                    raise ValueError(f"checkpoint {group}[{key!r}] is {None if got is None else (got.dtype, tuple(got.shape))}, "
                                     f"expected {(value.dtype, tuple(value.shape))}")
        for key, value in self.hp.state_dict().items():
            if not torch.equal(sd["hparams"][key].to(value.device), value):
                raise ValueError(f"checkpoint hyperparameter {key!r} differs from this learner's")
        for group, target in (("tables", self.tables), ("state", self.state)):
            for key, value in target.items():
                value.copy_(sd[group][key])

    def save_checkpoint(self, path: str) -> None:
        """Write :meth:`state_dict` to ``path`` atomically (temporary file, then rename)."""
        directory = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".ckpt-")
        try:
            with os.fdopen(fd, "wb") as fh:
                torch.save(self.state_dict(), fh)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    def load_checkpoint(self, path: str) -> None:
        """Resume from a file written by :meth:`save_checkpoint` (loaded with ``weights_only=True``)."""
        if not os.path.exists(path):
            raise FileNotFoundError(f"no checkpoint at {path!r}")
        try:
            sd = torch.load(path, weights_only=True, map_location=self.mdp.device)
        except Exception as exc:  # truncated or corrupted file
            raise ValueError(f"checkpoint {path!r} could not be read: {exc}") from exc
        self.load_state_dict(sd)


def train(mdp, algorithm, hparams: Hyperparameters, num_episodes: int, **kwargs) -> LearnerResult:
    """Build a :class:`TabularLearner` and run it to the end: ``train(mdp, QiRL(), hp, 2000)``."""
    return TabularLearner(mdp, algorithm, hparams, num_episodes, **kwargs).run()
