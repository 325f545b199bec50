"""The batched tabular learner: B independent learners stepped together on one tabular MDP.

The only Python loop is over time steps. Every learner runs its own episodes from its own start
state (``hp.start_state``) and resets on its own when a transition terminates (termination:
``qirl_envs.tabular.step``'s per-transition flag, entering a terminal state in the MDP's state form,
the outcome's own ``terminated`` in its transition form; V(s') and Q(s', .) are not bootstrapped
there) or at ``max_episode_steps`` (truncation, which is not termination: V(s') is still
bootstrapped). A
learner stops once it has finished ``num_episodes`` episodes, or, with ``stop_tolerance = e``,
after the first episode in which every update had |Delta V(s)| <= e (the stopping rule of Fig. 1).

Randomness: learner b draws the uniforms of step t from a counter-based hash of (seed_b, stream, t)
(:mod:`qirl_torch.rng`), so learner b draws the same numbers in a batch of any size, and a resumed
run continues exactly as an uninterrupted one (records, tables and ``total_steps``). Its results
are bit-for-bit independent of the batch on the native backend and, with complex128 tables, on the
batched ones; at complex64 the batched backends' vectorised kernels may round a row differently at
another batch size, which the paper's rule can amplify into another action (tests/test_learner.py).
The device is the MDP's.

Records, per learner and episode (``[B, num_episodes]``): steps, return, success (the episode ended
by a terminating transition into one of ``goal_states``, default ``mdp.terminating_states()``: every
termination counts); plus the final tables.
"""

from __future__ import annotations

import math
import warnings
import weakref
from dataclasses import dataclass

import torch

from qirl_envs.tabular import step as _mdp_step
from qirl_envs.tabular import validate_mdp

from . import rng
from .backends import native
from .checkpoint_io import (CheckpointError, algorithm_fingerprint, read_checkpoint, require, require_same_algorithm,
                            require_same_hparams, tensor_copies, write_checkpoint)
from .backends.fused import FusedStep, compile_available, supports
from .backends.fused import BACKENDS as _BATCHED_BACKENDS
from .hyperparameters import Hyperparameters
from .validation import (action_set, check_algorithm, check_count, check_finite_result, check_hparams, check_learner,
                         check_reachable_actions, specs)

#: ``backend=`` values: the batched ones of :mod:`qirl_torch.backends.fused` and the learner-major C kernel.
BACKENDS = _BATCHED_BACKENDS + ("native",)

#: Host synchronisations are needed only to know when every learner is done; the loop checks at
#: the start of each run() call and whenever the step counter is a multiple of this, so a run
#: resumed from a checkpoint ends at the same counter (``total_steps``) as an uninterrupted one.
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
    and builds here, :func:`qirl_torch.backends.native.supports_learner`: CPU, default dtypes), at any size,
    since it has no compilation to amortise; otherwise ``"compiled"`` for runs of at least
    ``COMPILE_MIN_WORK`` learner-episodes from ``COMPILE_MIN_BATCH`` learners up when
    ``torch.compile`` works (it pays for its compilation only then), else ``"fused"``, the
    bit-exact fast path. Algorithms the fused step does not know take ``"readable"``."""
    if native_ok:
        return "native"
    if not supports(algorithm):
        return "readable"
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
        goal_states: bool ``[S]``: an episode succeeds when its terminating transition enters one
            of them (``terminated & goal_states[s']``); default ``mdp.terminating_states()``
            (``mdp.terminal`` in the state form), so that every termination counts.
        stop_tolerance: e of the stopping rule, or None to always run ``num_episodes``.
        value_dtype: dtype of V (and Q) tables.
        backend: how :meth:`run` steps: ``"readable"`` (:meth:`step`, the reference), ``"fused"``
            (:class:`qirl_torch.backends.fused.FusedStep`, the same arithmetic in fewer, in-place ops),
            ``"compiled"`` (the fused step under ``torch.compile``; falls back to ``"fused"`` when
            compilation is unavailable), ``"native"`` (:mod:`qirl_torch.backends.native`: each learner's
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
        check_count(num_episodes, "num_episodes")
        check_count(max_episode_steps, "max_episode_steps")
        if stop_tolerance is not None and (isinstance(stop_tolerance, bool) or not isinstance(stop_tolerance, (int, float))
                                           or not 0 <= stop_tolerance < math.inf):
            raise ValueError(f"stop_tolerance must be a finite number >= 0 or None, got {stop_tolerance!r}")
        validate_mdp(mdp)  # once: every successor index, probability and reward the backends will read
        device = mdp.device
        self.mdp, self.algorithm = mdp, algorithm
        self.hp = hparams.to(device)
        check_hparams(self.hp, mdp)
        check_algorithm(algorithm, mdp)
        check_reachable_actions(mdp, self.hp.start_state, action_set(algorithm, mdp), repr(algorithm))
        self.num_episodes, self.max_episode_steps = num_episodes, max_episode_steps
        if goal_states is None:
            goal_states = mdp.terminating_states()
        if not isinstance(goal_states, torch.Tensor) or goal_states.shape != (mdp.num_states,) or goal_states.dtype != torch.bool:
            raise ValueError(f"goal_states must be bool [{mdp.num_states}], got {getattr(goal_states, 'dtype', type(goal_states).__name__)} "
                             f"{tuple(getattr(goal_states, 'shape', ()))}")
        self.goal_states = goal_states.to(device)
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
        # what run() checks the (replaceable) tables and state against
        self._table_specs, self._state_specs = specs(self.tables), specs(self.state)
        self._checked_tables = None  # (weakref, version) per table at its last full check
        self.backend = self._resolve_backend(backend)

    def _resolve_backend(self, backend: str) -> str:
        if backend == "auto":
            native_ok = native.supports_learner(self) and native.available()
            return choose_backend(self.algorithm, self.hp.batch_size, self.mdp.device, self.num_episodes, native_ok)
        if backend == "native":
            if not native.supports_learner(self):
                raise ValueError(f"backend='native' does not support {self.algorithm!r} with these tables/MDP "
                                 "(see qirl_torch.backends.native.supports_learner); use 'fused' or 'auto'")
            if not native.available():
                warnings.warn("the native backend cannot be built here (no C compiler?); running 'fused'", RuntimeWarning)
                return "fused" if supports(self.algorithm) else "readable"
            return "native"
        if not supports(self.algorithm):
            return "readable"
        return backend

    @property
    def counter(self) -> int:
        return int(self.state["counter"])

    def validate(self, table_values: bool = True) -> None:
        """Check everything a backend will read (:func:`qirl_torch.validation.check_learner`):
        hyperparameters, tables and state. :meth:`run` calls it once per call. The pass over the
        tables' values is skipped for tables that are the same tensors, unmodified (PyTorch's
        version counter), since the end of the last run or check: a run in segments pays it once."""
        fresh = table_values and not self._tables_unchanged()
        check_learner(self, table_values=fresh)
        if fresh:
            self._mark_tables_checked()

    def _tables_unchanged(self) -> bool:
        marks = self._checked_tables
        return marks is not None and set(marks) == set(self.tables) and all(
            marks[k][0]() is t and marks[k][1] == t._version for k, t in self.tables.items())

    def _mark_tables_checked(self) -> None:
        self._checked_tables = {k: (weakref.ref(t), t._version) for k, t in self.tables.items()}

    def step(self) -> dict:
        """One transition of every active learner (readable); returns the algorithm's update info
        (``[B]`` each). Checks the hyperparameters, the state's indices and the tables' layout
        every call (O(B)); the tables' values are checked by :meth:`run`."""
        self.validate(table_values=False)
        return self._step()

    def _step(self) -> dict:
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
        Everything the backend reads is checked first (:meth:`validate`), and the tables after
        (``FloatingPointError`` if the run made one non-finite, e.g. by float32 overflow).
        """
        if max_steps is not None:
            check_count(max_steps, "max_steps", minimum=0)
        check_count(checkpoint_every, "checkpoint_every")
        self.validate()
        if self.backend == "native":
            try:
                result = self._run_native(max_steps, checkpoint_path, checkpoint_every)
            except ValueError:  # the kernel stopped a learner: overflowed tables are the cause it can meet
                check_finite_result(self.tables, "learner.tables")
                raise
        else:
            result = self._run_batched(max_steps, checkpoint_path, checkpoint_every)
        check_finite_result(self.tables, "learner.tables")
        self._mark_tables_checked()  # the backends keep rows normalised and zero off A(s)
        return result

    def _run_batched(self, max_steps, checkpoint_path, checkpoint_every) -> LearnerResult:
        step = self._step
        if self.backend != "readable":
            if self._fused is None:
                self._fused = FusedStep(self, compiled=self.backend == "compiled")
            step = self._fused
        start = counter = self.counter  # a host-side copy of state["counter"], so the loop never syncs
        while max_steps is None or counter - start < max_steps:
            if (counter == start or counter % DONE_CHECK_EVERY == 0) and bool(self.state["finished"].all()):
                break
            step()
            counter += 1
            if checkpoint_path is not None and (counter - start) % checkpoint_every == 0:
                self.save_checkpoint(checkpoint_path)
        if checkpoint_path is not None:
            self.save_checkpoint(checkpoint_path)
        return self.result()

    def _run_native(self, max_steps, checkpoint_path, checkpoint_every) -> LearnerResult:
        """:meth:`run` with the C kernel (:mod:`qirl_torch.backends.native`): each learner runs its own steps,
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
                end = start + done + busiest  # the lockstep loop notices at the next check
                if end > start:
                    end = -(-end // DONE_CHECK_EVERY) * DONE_CHECK_EVERY
                done = min(limit, end - start)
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
                "algorithm_repr": algorithm_fingerprint(self.algorithm),
                "num_episodes": self.num_episodes, "max_episode_steps": self.max_episode_steps,
                "tables": dict(self.tables), "state": dict(self.state), "hparams": self.hp.state_dict()}

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; the learner must have been built with the same set-up.

        All or nothing: the set-up, every table and state entry's layout and values (indices in
        range, counters within bounds, amplitudes finite and normalised, values finite) are checked
        on copies (:meth:`validate`'s checks) before anything is assigned. Raises
        :class:`~qirl_torch.checkpoint_io.CheckpointError` (a ``ValueError``) for a file of another
        kind or set-up, ``ValueError``/``TypeError`` naming the bad entry and value otherwise."""
        what = "checkpoint"
        if not isinstance(sd, dict):
            raise CheckpointError(f"a learner checkpoint must be a dict, got {type(sd).__name__}")
        if sd.get("version") != CHECKPOINT_VERSION:
            raise CheckpointError(f"checkpoint version {sd.get('version')!r} is not {CHECKPOINT_VERSION} "
                                  "(not a TabularLearner checkpoint?)")
        if require(sd, "algorithm", str, what) != self.algorithm.name:
            raise CheckpointError(f"checkpoint is for algorithm {sd['algorithm']!r}, this learner runs {self.algorithm.name!r}")
        require_same_algorithm(sd, self.algorithm, what, "learner")
        for name, mine in (("num_episodes", self.num_episodes), ("max_episode_steps", self.max_episode_steps)):
            if require(sd, name, int, what) != mine:
                raise CheckpointError(f"checkpoint has {name}={sd[name]}, this learner {mine}")
        copies = {group: tensor_copies(sd, group, self.mdp.device, what) for group in ("tables", "state")}
        check_learner(self, copies["tables"], copies["state"], where=what)
        require_same_hparams(sd, self.hp, what, "learner")
        for group, target in (("tables", self.tables), ("state", self.state)):
            for key, value in copies[group].items():
                _assign(target, key, value)

    def save_checkpoint(self, path: str) -> None:
        """Write :meth:`state_dict` to ``path`` atomically and durably
        (:func:`qirl_torch.checkpoint_io.write_checkpoint`)."""
        write_checkpoint(self.state_dict(), path)

    def load_checkpoint(self, path: str) -> None:
        """Resume from a file written by :meth:`save_checkpoint` (``torch.load(weights_only=True)``,
        then :meth:`load_state_dict`: nothing changes unless the whole file is valid)."""
        self.load_state_dict(read_checkpoint(path, map_location=self.mdp.device, kind="TabularLearner"))


def _assign(group: dict, key: str, value: torch.Tensor) -> None:
    """Copy a checked ``value`` into the tensor in place (what compiled steps and runners hold), or
    put it there when the current one was replaced by another layout."""
    current = group.get(key)
    if isinstance(current, torch.Tensor) and current.shape == value.shape and current.dtype == value.dtype \
            and current.device == value.device and current.is_contiguous():
        current.copy_(value)
    else:
        group[key] = value


def train(mdp, algorithm, hparams: Hyperparameters, num_episodes: int, **kwargs) -> LearnerResult:
    """Build a :class:`TabularLearner` and run it to the end: ``train(mdp, QiRL(), hp, 2000)``."""
    return TabularLearner(mdp, algorithm, hparams, num_episodes, **kwargs).run()
