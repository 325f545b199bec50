"""The tabular policy as a TensorDict module: measurement *is* the policy (eq. 7).

:class:`TabularPolicy` follows TorchRL's ``ProbabilisticActor`` conventions (``in_keys``,
``out_keys``, ``spec``, ``return_log_prob``, ``log_prob_key``, ``default_interaction_type``,
``get_dist``) but draws its own samples, so that it can share the native learner's counter-based
random streams (:mod:`qirl_torch.rng`) and reproduce it exactly.

Per call, for the observation ``s`` of every batch entry:

* ``probs`` = pi(. | s): |alpha_a(s)|^2 for QiRL (eq. 7), the epsilon-greedy / Boltzmann
  probabilities for the baselines, real ``[*batch, A]``;
* ``amplitudes`` = |qa(s)> (QiRL only), complex ``[*batch, A]``; it is written to the TensorDict,
  never into an env spec (TorchRL specs cannot hold complex values);
* ``action``: under ``ExplorationType.RANDOM`` (what TorchRL's collectors set, or
  ``with set_exploration_type(ExplorationType.RANDOM)``) the core's ``algorithm.act`` draws it
  from uniforms ``rng.uniform(stream_key(seed_b, stream), counter)``; otherwise, as for TorchRL's
  ``ProbabilisticActor`` (``default_interaction_type=DETERMINISTIC``), the most probable action,
  ties to the lowest index (never a multi-hot vector): ``env.rollout(n, policy)`` outside a
  collector is the greedy policy unless run under ``RANDOM`` or the policy is built with
  ``default_interaction_type=InteractionType.RANDOM``. Written as an index or one-hot as the
  action spec says;
* ``action_log_prob`` = log pi(action | s) when ``return_log_prob``.

Randomness. Entry ``b`` of a per-learner batch uses learner ``b``'s seed ``hparams.seed[b]``;
with a shared table entry ``n`` uses ``hparams.seed[0] + n``. ``counter`` (a buffer) counts the
sampling calls, like ``TabularLearner``'s step counter, and is advanced in place. In a worker
process of a multi-process collector (a process other than the one that built the policy) the
buffer may be shared with other workers, so the policy keeps a process-local counter and salts
its keys with ``torch.initial_seed()`` (set per worker by ``collector.set_seed``): the streams are
then independent between workers, but are not the native learner's.
"""

from __future__ import annotations

import contextlib
import os

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.nn.probabilistic import InteractionType, interaction_type

from .. import rng
from ..hyperparameters import Hyperparameters
from .tables import LearnerTables, core_view, decode_observation, encoding_from_spec, module_hparams

_STREAMS = (rng.STREAM_ACTION, rng.STREAM_EXPLORE, rng.STREAM_EXPLORE_ACTION)
_TORCH_DEFAULT_SEED = 67280421310721


def _action_encoding(spec, num_actions: int, policy: str = "a tabular policy", owner: str = "the table",
                     hint: str = "; use a neural policy for continuous actions") -> str:
    """"index" or "one_hot" from a discrete action spec (None: "index"), checked against ``num_actions``."""
    from torchrl.data import Categorical, OneHot

    if spec is None:
        return "index"
    if isinstance(spec, OneHot):
        n, enc = spec.space.n, "one_hot"
    elif isinstance(spec, Categorical):
        n, enc = spec.space.n, "index"
    else:
        raise TypeError(f"the action spec is {type(spec).__name__}: {policy} needs a Categorical or OneHot "
                        f"action spec (discrete actions){hint}")
    if n != num_actions:
        raise ValueError(f"the action spec has {n} actions but {owner} has {num_actions}")
    return enc


class TabularPolicy(TensorDictModuleBase):
    """A tabular algorithm's action selection as a TensorDict module.

    Args:
        tables: the :class:`LearnerTables` (shared with the update module), read in place.
        hparams: :class:`Hyperparameters` of batch ``L`` (the learners; 1 for a shared table). Gives
            the seeds and the baselines' epsilon / temperature / gamma. Default: all defaults, with the
            configuration's own epsilon (0.3 for the default "judged-action", ``configs.DEFAULT_EPSILON``).
        spec: the env's action spec (``env.action_spec``); decides index vs one-hot actions and
            must have the table's action count. ``None``: index actions.
        observation_spec: the spec of the observation (``env.observation_spec["observation"]``);
            decides index vs one-hot observations and rejects non-discrete ones.
            ``observation_encoding`` (``"index"``/``"one_hot"``) can be given instead.
        in_keys: ``[observation_key]``. out_keys: ``[action, probs, amplitudes]`` (amplitudes only
            for QiRL). log_prob_key: where log pi(action | s) goes.
        check_observations: validate observations (range, one-hot) on every call (a host sync).
        default_interaction_type: the mode outside any ``set_exploration_type`` context:
            ``DETERMINISTIC`` (TorchRL's default: the most probable action) or ``RANDOM`` (sample).
    """

    def __init__(self, tables: LearnerTables, hparams: Hyperparameters | None = None, *, spec=None,
                 observation_spec=None, observation_encoding: str | None = None,
                 in_keys=("observation",), out_keys=None, return_log_prob: bool = True,
                 log_prob_key="action_log_prob", default_interaction_type=InteractionType.DETERMINISTIC,
                 check_observations: bool = True):
        super().__init__()
        if not isinstance(tables, LearnerTables):
            raise TypeError(f"tables must be a LearnerTables, got {type(tables).__name__}")
        self.tables = tables
        self.algorithm = tables.algorithm
        hparams = module_hparams(tables, hparams)
        self.hparams = hparams
        from torchrl.data import Composite

        if isinstance(spec, Composite):
            spec = spec[(out_keys or ["action"])[0]]
        self.action_spec = spec
        self.action_encoding = _action_encoding(spec, tables.num_actions)
        if observation_spec is not None:
            enc = encoding_from_spec(observation_spec, tables.num_states)
            if observation_encoding is not None and observation_encoding != enc:
                raise ValueError(f"observation_encoding={observation_encoding!r} but the spec says {enc!r}")
            observation_encoding = enc
        self.observation_encoding = observation_encoding or "index"
        if self.observation_encoding not in ("index", "one_hot"):
            raise ValueError(f"observation_encoding must be 'index' or 'one_hot', got {observation_encoding!r}")
        has_amp = "amplitudes" in tables.keys_
        if out_keys is None:
            out_keys = ["action", "probs"] + (["amplitudes"] if has_amp else [])
        out_keys = list(out_keys)
        if len(out_keys) != (3 if has_amp else 2):
            raise ValueError(f"out_keys must name [action, probs{', amplitudes' if has_amp else ''}], got {out_keys}")
        self.in_keys = list(in_keys)
        if len(self.in_keys) != 1:
            raise ValueError(f"in_keys must name one observation key, got {self.in_keys}")
        self.return_log_prob = bool(return_log_prob)
        self.log_prob_key = log_prob_key
        self.out_keys = out_keys + ([log_prob_key] if self.return_log_prob else [])
        # ProbabilisticActor convention: ``spec`` is a Composite keyed by the action key (the
        # probabilities and the complex amplitudes have no spec: TorchRL specs cannot hold complex).
        self.spec = None if spec is None else Composite({out_keys[0]: spec}, shape=spec.shape[:len(spec.shape) - (
            1 if self.action_encoding == "one_hot" else 0)])
        self._out = out_keys
        self.default_interaction_type = InteractionType(default_interaction_type)
        self.check_observations = bool(check_observations)
        self.register_buffer("seed", hparams.seed.clone())
        self.register_buffer("counter", torch.zeros((), dtype=torch.int64))
        self._home_pid = os.getpid()
        self._local = None  # (salt, counter) in worker processes

    # -- randomness -------------------------------------------------------------------------------
    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs):
        got = state_dict.get(prefix + "counter")
        if isinstance(got, torch.Tensor) and got.numel() == 1 and not got.is_floating_point() and int(got) < 0:
            raise ValueError(f"{type(self).__name__}: checkpoint counter must be >= 0, got {int(got)}")
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs)

    def _entry_seeds(self, n: int) -> torch.Tensor:
        if self.tables.per_learner:
            return self.seed
        return self.seed[0] + torch.arange(n, device=self.seed.device)

    def _next_counter(self) -> tuple[int, int]:
        """(salt, counter) for this call, advancing the counter."""
        if os.getpid() == self._home_pid:
            c = int(self.counter)
            self.counter.add_(1)
            return 0, c
        pid, seed = os.getpid(), torch.initial_seed()
        if self._local is None or self._local[0] != pid:
            # first call in this process: the torch seed is still the parent's (or torch's default)
            self._local = [pid, None, 0, seed]
        if self._local[1] is None or self._local[1][0] != seed:
            inherited = seed == self._local[3] or seed == _TORCH_DEFAULT_SEED
            salt = seed ^ (pid << 20) if inherited else seed  # no set_seed yet: at least differ by process
            self._local[1] = (seed, (salt * 0x9E3779B97F4A7C15) & 0x7FFFFFFFFFFFFFFF)
            self._local[2] = 0
        salt, c = self._local[1][1], self._local[2]
        self._local[2] += 1
        return salt, c

    def _draw_fn(self, n: int):
        salt, counter = self._next_counter()
        seeds = self._entry_seeds(n) ^ salt
        keys = {}

        def draw(stream: int) -> torch.Tensor:
            if stream not in keys:
                keys[stream] = rng.stream_key(seeds, stream)
            return rng.uniform(keys[stream], counter)

        return draw

    @contextlib.contextmanager
    def frozen_streams(self):
        """Within this context sampling calls do not advance ``counter`` (they reuse its value).

        ``torchrl.collectors.Collector`` calls the policy once while it is built, to discover output
        keys that have no spec (the probabilities, the amplitudes); building it inside this context
        (as :func:`make_collector` does) keeps the streams aligned with the native learner's steps.
        """
        saved = self.counter.clone()
        local = None if self._local is None else list(self._local)
        try:
            yield self
        finally:
            self.counter.copy_(saved)
            self._local = local

    # -- reading the tables ---------------------------------------------------------------------
    def states(self, td: TensorDictBase) -> torch.Tensor:
        """The state index of every batch entry, int64 ``td.batch_size``."""
        key = self.in_keys[0]
        obs = td.get(key, None)
        if obs is None:
            raise KeyError(f"the tensordict has no observation entry {key!r} (keys: {list(td.keys(True, True))})")
        return decode_observation(obs, self.tables.num_states, self.observation_encoding, self.check_observations)

    def _flat(self, state: torch.Tensor):
        """(core tables, hparams, flat states [N]) for a batch of states; N = prod(batch)."""
        return core_view(self.tables, self.hparams, state)

    def action_probabilities(self, td: TensorDictBase) -> torch.Tensor:
        """pi(. | s), real ``[*batch, A]``, through the core's ``action_probabilities``."""
        state = self.states(td)
        tables, hp, flat = self._flat(state)
        probs = self.algorithm.action_probabilities(tables, flat, hp)
        return probs.reshape(*state.shape, -1)

    def get_dist(self, td: TensorDictBase) -> torch.distributions.Categorical:
        """The action distribution (``torch.distributions.Categorical`` over indices)."""
        return torch.distributions.Categorical(probs=self.action_probabilities(td).to(torch.float32))

    # -- forward ----------------------------------------------------------------------------------
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = self.states(tensordict)
        tables, hp, flat = self._flat(state)
        probs = self.algorithm.action_probabilities(tables, flat, hp)
        mode = interaction_type() or self.default_interaction_type
        if mode == InteractionType.RANDOM:
            action = self.algorithm.act(tables, hp, flat, self._draw_fn(flat.shape[0]))
        else:
            action = probs.argmax(-1)  # most probable, lowest index on ties
        batch = state.shape
        A = self.tables.num_actions
        out_action = action.reshape(batch)
        if self.action_encoding == "one_hot":
            out_action = torch.nn.functional.one_hot(out_action, A).to(torch.int64)
        tensordict.set(self._out[0], out_action)
        tensordict.set(self._out[1], probs.reshape(*batch, A).to(torch.float32))
        if len(self._out) == 3:
            rows = torch.arange(flat.shape[0], device=flat.device)
            tensordict.set(self._out[2], tables["amplitudes"][rows, flat].reshape(*batch, A))
        if self.return_log_prob:
            chosen = probs.gather(-1, action.unsqueeze(-1)).squeeze(-1)
            tensordict.set(self.log_prob_key, chosen.log().reshape(batch).to(torch.float32))
        return tensordict

    def extra_repr(self) -> str:
        return (f"algorithm={self.algorithm!r}, in_keys={self.in_keys}, out_keys={self.out_keys}, "
                f"observation_encoding={self.observation_encoding!r}, action_encoding={self.action_encoding!r}")


def qirl_policy(tables: LearnerTables, hparams=None, env=None, **kwargs) -> TabularPolicy:
    """A :class:`TabularPolicy` with ``spec`` and ``observation_spec`` taken from ``env``'s specs."""
    if env is not None:
        kwargs.setdefault("spec", env.action_spec)
        key = kwargs.get("in_keys", ("observation",))[0]
        kwargs.setdefault("observation_spec", env.observation_spec[key])
    return TabularPolicy(tables, hparams, **kwargs)


def make_collector(env, policy: TabularPolicy, *, frames_per_batch: int, total_frames: int = -1, num_workers: int | None = None,
                   **kwargs):
    """Build a TorchRL collector for ``policy`` without spending a random draw on its set-up call.

    ``num_workers=None``: ``torchrl.collectors.Collector(env, policy, ...)`` (``env`` an env or a
    callable). ``num_workers=n``: ``MultiSyncCollector([env] * n, policy, ...)`` (``env`` must then
    be a callable that makes an env). ``auto_register_policy_transforms`` defaults to False.
    ``total_frames=-1`` (the default) collects without end, as in TorchRL; any other value must be >= 1.
    """
    from torchrl.collectors import Collector, MultiSyncCollector

    from ..validation import check_count

    check_count(frames_per_batch, "frames_per_batch")
    if total_frames != -1:  # True == 1 != -1: a bool reaches check_count, which refuses it
        check_count(total_frames, "total_frames (or -1 to collect without end)")

    kwargs.setdefault("auto_register_policy_transforms", False)
    with policy.frozen_streams():
        if num_workers is None:
            return Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=total_frames, **kwargs)
        if not callable(env) or hasattr(env, "batch_size"):
            raise TypeError("with num_workers, env must be a callable that builds an env (one per worker process)")
        return MultiSyncCollector([env] * num_workers, policy, frames_per_batch=frames_per_batch,
                                  total_frames=total_frames, **kwargs)
