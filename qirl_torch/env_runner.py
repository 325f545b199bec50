"""Batched tabular learning on a batched TorchRL env whose observations are discretised.

The navigation experiments of the paper (Sec. V, Figs. 5-9) run tabular QiRL on robots whose
observations are continuous range readings. :class:`EnvRunner` drives B independent tabular
learners (QiRL, its named configurations, or Q-learning) on one TorchRL env with
``batch_size [B]``: robot b of the env is learner b. The state of learner b is an int64 index,
read from the env (a ``"state"`` entry, e.g. written by ``qirl_envs.DiscretizeObservation``, or a
Discrete Gymnasium observation) or computed by a discretiser callable from ``"observation"``.

It follows the conventions of :class:`qirl_torch.learner.TabularLearner` (the tabular-MDP version):

* the only Python loop is over time steps; per step ``algorithm.act`` (all learners), one
  ``env.step_and_maybe_reset``, ``algorithm.update`` (all learners);
* each learner's episodes end on its own (``terminated`` or ``truncated`` from the env) and its
  robot is reset by the env (TorchRL partial reset); **truncation is not termination**: V(s') (or
  Q(s', .)) is bootstrapped at a truncated step, it is zeroed only at a terminated one;
* a learner stops learning (``active`` False: no table update, no record) once it has finished
  ``num_episodes`` episodes; its robot keeps moving until every learner is done;
* the algorithm's randomness comes from counter-based per-learner streams
  (``rng.uniform(rng.stream_key(hp.seed[b], stream), t)``, t the lockstep step), so it does not
  depend on the batch size; the *env's* randomness (start poses, sensor noise) comes from the env's
  own seed (``env.set_seed``) and is shared by the batch, so learner b's trajectory does depend on
  B through the env — seed the env explicitly for reproducible runs;
* records per learner and episode, ``[B, E]``: ``steps``, ``returns``, ``success`` and
  ``terminated`` (for the navigation envs a termination without success is a collision, and an
  episode that is not terminated was truncated at the time limit).

TDControl needs an MDP model (its one-step lookahead reads the successor table), which a
navigation env does not have; run :class:`qirl_torch.baselines.QLearning` (model-free TD(0)
control on Q) as the paper's "TD algorithm" baseline there.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from . import rng
from .checkpoint_io import (CheckpointError, algorithm_fingerprint, read_checkpoint, require, require_same_algorithm,
                            require_same_hparams, tensor_copies, write_checkpoint)
from .hyperparameters import Hyperparameters
from .n_step import check_n_step, empty_pending, n_step_updates
from .validation import MAX_COUNT, check_learner_state, check_tables, specs

CHECKPOINT_VERSION = 1
STREAMS = (rng.STREAM_ACTION, rng.STREAM_TRANSITION, rng.STREAM_EXPLORE, rng.STREAM_EXPLORE_ACTION)


def reward_is_positive(next_td, reward: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
    """Default success rule: the episode terminated with a positive reward (goal, target room,
    MiniGrid goal), bool ``[B]``."""
    return terminated & (reward > 0)


@dataclass
class RunnerResult:
    """What :meth:`EnvRunner.run` returns. ``steps``, ``returns``, ``success``, ``terminated``:
    ``[B, E]``; ``tables``: the final tables; ``episodes_done`` ``[B]``; ``total_steps``: lockstep
    iterations run (env steps per robot)."""

    steps: torch.Tensor
    returns: torch.Tensor
    success: torch.Tensor
    terminated: torch.Tensor
    tables: dict
    episodes_done: torch.Tensor
    total_steps: int


class EnvRunner:
    """B tabular learners on a batched TorchRL env (see the module docstring).

    Args:
        env: a TorchRL ``EnvBase`` with ``batch_size [B]`` (or ``[]`` for one learner) and a
            discrete action (``Categorical`` or ``OneHot`` spec) under ``"action"``.
        algorithm: ``QiRL(...)``, ``qirl_torch.configs.make_qirl(name)`` or ``QLearning(mask)``.
        hparams: :class:`Hyperparameters` of batch size B (``start_state`` is unused: the env
            chooses the start).
        num_episodes: E >= 1 episodes per learner.
        discretizer: callable ``observation [B, D] -> int64 [B]`` with a ``num_states`` attribute
            (e.g. ``qirl_envs.RangeDiscretizer``), applied to ``observation_key``; or None to read
            the int64 state index from ``state_key``.
        num_states: S; default ``discretizer.num_states`` or the ``state_key`` spec's ``n``.
        action_mask: bool ``[S, A]`` (A(s)); default every action everywhere.
        success: callable ``(next_td, reward [B], terminated [B]) -> bool [B]``; default
            :func:`reward_is_positive`.
        value_dtype: dtype of V (and Q) tables.
        n_step: n >= 1: update each transition with its n-step return (:mod:`qirl_torch.n_step`);
            n > 1 needs a learner with a Q table (``QLearning``, ``JudgedQiRL``). The pending
            transitions are not checkpointed: :meth:`load_state_dict` restarts the episodes.
    """

    def __init__(self, env, algorithm, hparams: Hyperparameters, num_episodes: int, discretizer=None,
                 num_states: int | None = None, action_mask: torch.Tensor | None = None, state_key="state",
                 observation_key="observation", success=reward_is_positive, value_dtype: torch.dtype = torch.float32,
                 n_step: int = 1):
        if not isinstance(hparams, Hyperparameters):
            raise TypeError(f"hparams must be Hyperparameters, got {type(hparams).__name__}")
        if isinstance(num_episodes, bool) or not isinstance(num_episodes, int) or num_episodes < 1:
            raise ValueError(f"num_episodes must be an int >= 1, got {num_episodes!r}")
        if len(env.batch_size) > 1:
            raise ValueError(f"env.batch_size must be [B] or [], got {list(env.batch_size)}")
        B = env.batch_size[0] if len(env.batch_size) else 1
        if hparams.batch_size != B:
            raise ValueError(f"hparams has {hparams.batch_size} learners but the env has batch size {B}")
        device = env.device if env.device is not None else torch.device("cpu")
        self.env, self.algorithm, self.discretizer = env, algorithm, discretizer
        self.state_key, self.observation_key, self.success_fn = state_key, observation_key, success
        self.hp = hparams.to(device)
        self.batch_size, self.num_episodes, self.device = B, num_episodes, device

        spec = env.action_spec
        self.one_hot_actions = type(spec).__name__.startswith("OneHot")
        self.num_actions = int(spec.space.n)
        self.one_hot_states = False
        if discretizer is None:
            if state_key not in env.observation_spec.keys():
                raise ValueError(f"the env has no {state_key!r} observation; pass a discretizer or state_key")
            state_spec = env.observation_spec[state_key]
            self.one_hot_states = type(state_spec).__name__.startswith("OneHot")
            if num_states is None:
                num_states = int(state_spec.space.n)
        elif num_states is None:
            num_states = int(discretizer.num_states)
        if not isinstance(num_states, int) or num_states < 1:
            raise ValueError(f"num_states must be a positive int, got {num_states!r}")
        self.num_states = num_states
        if action_mask is None:
            action_mask = torch.ones(num_states, self.num_actions, dtype=torch.bool, device=device)
        if action_mask.dtype != torch.bool or tuple(action_mask.shape) != (num_states, self.num_actions):
            raise ValueError(f"action_mask must be bool [{num_states}, {self.num_actions}], got "
                             f"{action_mask.dtype} {tuple(action_mask.shape)}")
        self.action_mask = action_mask.to(device)
        self.keys = {s: rng.stream_key(self.hp.seed, s) for s in STREAMS}
        self.tables = algorithm.init_tables(self.action_mask, B, value_dtype)
        E = num_episodes
        i64, f32 = dict(dtype=torch.int64, device=device), dict(dtype=torch.float32, device=device)
        self.state = {
            "episode": torch.zeros(B, **i64),
            "episode_steps": torch.zeros(B, **i64),
            "episode_return": torch.zeros(B, **f32),
            "finished": torch.zeros(B, dtype=torch.bool, device=device),
            "steps": torch.zeros(B, E, **i64),
            "returns": torch.zeros(B, E, **f32),
            "success": torch.zeros(B, E, dtype=torch.bool, device=device),
            "terminated": torch.zeros(B, E, dtype=torch.bool, device=device),
            "counter": torch.zeros((), dtype=torch.int64),
        }
        self._table_specs, self._state_specs = specs(self.tables), specs(self.state)
        self._td = None
        self.n_step = check_n_step(n_step, self.tables, algorithm)
        self.pending = empty_pending(B, n_step, device)

    # ------------------------------------------------------------------ pieces
    def observe_state(self, td) -> torch.Tensor:
        """The state index of every learner in tensordict ``td``: int64 ``[B]`` (checked)."""
        if self.discretizer is not None:
            obs = td.get(self.observation_key)
            s = self.discretizer(obs.reshape(self.batch_size, -1))
        else:
            s = td.get(self.state_key)
            if self.one_hot_states:
                s = s.to(torch.int64).argmax(-1)
        s = s.reshape(self.batch_size).to(torch.int64)
        if s.numel() and (int(s.min()) < 0 or int(s.max()) >= self.num_states):
            raise ValueError(f"state indices must lie in [0, {self.num_states}), got min {int(s.min())}, max {int(s.max())}")
        return s

    def _encode_action(self, action: torch.Tensor) -> torch.Tensor:
        spec = self.env.action_spec
        if self.one_hot_actions:
            return torch.nn.functional.one_hot(action, self.num_actions).to(spec.dtype).reshape(spec.shape)
        return action.to(spec.dtype).reshape(spec.shape)

    def _flag(self, td, key) -> torch.Tensor:
        return td.get(key).reshape(self.batch_size).to(torch.bool)

    @property
    def counter(self) -> int:
        return int(self.state["counter"])

    # ------------------------------------------------------------------ stepping
    def step(self) -> dict:
        """One env step of every robot and one update of every active learner; returns the
        algorithm's update info plus ``action``, ``reward``, ``terminated``, ``truncated``,
        ``active`` (``[B]`` each). With ``n_step`` > 1 the step makes 0 to n updates per learner, and
        the info holds ``updates`` (how many, int64 ``[B]``) instead of the algorithm's."""
        if self._td is None:
            self._td = self.env.reset()
        st, hp, B = self.state, self.hp, self.batch_size
        counter = self.counter
        active = ~st["finished"]
        obs = self.observe_state(self._td)
        action = self.algorithm.act(self.tables, hp, obs, lambda stream: rng.uniform(self.keys[stream], counter))
        self._td.set("action", self._encode_action(action))
        td, self._td = self.env.step_and_maybe_reset(self._td)
        nxt = td.get("next")
        reward = nxt.get("reward").reshape(B).to(torch.float32)
        terminated = self._flag(nxt, "terminated")
        truncated = self._flag(nxt, "truncated") & ~terminated
        next_obs = self.observe_state(nxt)
        if self.n_step == 1:
            info = self.algorithm.update(self.tables, hp, obs, action, reward, next_obs, terminated, active)
        else:  # the n-step updates due, oldest first, each with its return and discount as (reward, gamma)
            updates = n_step_updates(self.pending, obs, action, reward, terminated, truncated, active, hp.gamma)
            for u in updates:
                self.algorithm.update(self.tables, dataclasses.replace(hp, gamma=u["discount"]), u["state"],
                                      u["action"], u["reward"], next_obs, terminated, u["active"])
            info = {"updates": sum((u["active"].to(torch.int64) for u in updates), torch.zeros(B, dtype=torch.int64,
                                                                                                 device=self.device))}

        st["episode_steps"] += active.to(torch.int64)
        st["episode_return"] += torch.where(active, reward, 0.0)
        ended = active & (terminated | truncated)
        self._record(ended, self.success_fn(nxt, reward, terminated).reshape(B) & terminated, terminated)
        st["episode"] += ended.to(torch.int64)
        st["finished"] |= st["episode"] >= self.num_episodes
        for key in ("episode_steps", "episode_return"):
            st[key] = torch.where(ended, 0, st[key])
        st["counter"] += 1
        info.update(action=action, reward=reward, terminated=terminated, truncated=truncated, active=active,
                    state=obs, next_state=next_obs)
        return info

    def _record(self, ended, success, terminated) -> None:
        st, E = self.state, self.num_episodes
        flat = torch.arange(self.batch_size, device=self.device) * E + st["episode"].clamp_max(E - 1)
        for key, value in (("steps", st["episode_steps"]), ("returns", st["episode_return"]),
                           ("success", success), ("terminated", terminated)):
            table = st[key].view(-1)
            table.scatter_(0, flat, torch.where(ended, value.to(table.dtype), table[flat]))

    def run(self, max_steps: int | None = None, check_every: int = 64) -> RunnerResult:
        """Step until every learner has finished its episodes (or ``max_steps`` more steps)."""
        start = counter = self.counter
        while max_steps is None or counter - start < max_steps:
            if (counter - start) % check_every == 0 and bool(self.state["finished"].all()):
                break
            self.step()
            counter += 1
        return self.result()

    def result(self) -> RunnerResult:
        st = self.state
        return RunnerResult(steps=st["steps"], returns=st["returns"], success=st["success"],
                            terminated=st["terminated"], tables=self.tables,
                            episodes_done=st["episode"].clamp_max(self.num_episodes), total_steps=self.counter)

    def greedy_actions(self) -> torch.Tensor:
        """Each learner's greedy (QiRL: most probable) action in every state, int64 ``[B, S]``."""
        return self.algorithm.greedy_actions(self.tables, self.hp)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        """Tables, records and the step counter. The env's state is not included: after
        :meth:`load_state_dict` the env is reset and the episodes in progress start afresh."""
        return {"version": CHECKPOINT_VERSION, "algorithm": self.algorithm.name,
                "algorithm_repr": algorithm_fingerprint(self.algorithm), "num_episodes": self.num_episodes,
                "tables": dict(self.tables), "state": dict(self.state), "hparams": self.hp.state_dict()}

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict` of a runner with the same set-up. All or nothing: layouts
        and values (tables finite and normalised, indices and counters in range) are checked on
        copies (:mod:`qirl_torch.validation`) before anything is assigned."""
        what = "checkpoint"
        if not isinstance(sd, dict):
            raise CheckpointError(f"an EnvRunner checkpoint must be a dict, got {type(sd).__name__}")
        if sd.get("version") != CHECKPOINT_VERSION:
            raise CheckpointError(f"checkpoint version {sd.get('version')!r} is not {CHECKPOINT_VERSION} "
                                  "(not an EnvRunner checkpoint?)")
        if require(sd, "algorithm", str, what) != self.algorithm.name or require(sd, "num_episodes", int, what) != self.num_episodes:
            raise CheckpointError(f"checkpoint is for {sd['algorithm']!r} with {sd['num_episodes']} episodes, this runner "
                                  f"runs {self.algorithm.name!r} with {self.num_episodes}")
        require_same_algorithm(sd, self.algorithm, what, "runner")
        copies = {group: tensor_copies(sd, group, self.device, what) for group in ("tables", "state")}
        check_tables(copies["tables"], self._table_specs, self.action_mask, f"{what}.tables")
        terminal = torch.zeros(self.num_states, dtype=torch.bool, device=self.device)  # the env decides
        check_learner_state(copies["state"], self._state_specs, num_states=self.num_states,
                            num_episodes=self.num_episodes, max_episode_steps=MAX_COUNT, terminal=terminal,
                            where=f"{what}.state")
        require_same_hparams(sd, self.hp, what, "runner")
        for group, target in (("tables", self.tables), ("state", self.state)):
            for key, value in copies[group].items():
                target[key].copy_(value)
        self.state["episode_steps"].zero_()
        self.state["episode_return"].zero_()
        self.pending = empty_pending(self.batch_size, self.n_step, self.device)
        self._td = None

    def save_checkpoint(self, path: str) -> None:
        """Write :meth:`state_dict` to ``path`` atomically and durably
        (:func:`qirl_torch.checkpoint_io.write_checkpoint`)."""
        write_checkpoint(self.state_dict(), path)

    def load_checkpoint(self, path: str) -> None:
        """Resume from :meth:`save_checkpoint`'s file (``weights_only=True``; see :meth:`load_state_dict`)."""
        self.load_state_dict(read_checkpoint(path, map_location=self.device, kind="EnvRunner"))


def train_on_env(env, algorithm, hparams: Hyperparameters, num_episodes: int, **kwargs) -> RunnerResult:
    """Build an :class:`EnvRunner` and run it to the end."""
    return EnvRunner(env, algorithm, hparams, num_episodes, **kwargs).run()
