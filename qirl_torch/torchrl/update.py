"""The tabular update as a TorchRL ``LossModule``: TD(0) on V (eq. 13) and amplification (Sec. III-B).

:class:`TabularUpdate` takes a collector batch ``[*batch, T]`` (time last, TorchRL's layout) and
applies, **in place on the tables**, the core's per-step ``algorithm.update`` (QiRL: TD(0), then
Q^L on the chosen action with L = F(r, V(s')) read after the TD step; the baselines: TD(0) or
Q-learning). It has no parameters and nothing to back-propagate; it returns a TensorDict of
scalars with TorchRL's ``loss_*`` convention: ``loss_td`` = 0.5 mean(delta^2), the loss of which the
in-place TD step is the semi-gradient step (V(s) += eta delta is SGD with learning rate eta on
0.5 delta^2 with the target held fixed), so ``sum(v for k, v in out.items() if k.startswith("loss"))``
is a finite scalar for logging and early stopping. It is detached (``requires_grad=False``): the
update has already been applied when ``forward`` returns, so there is no ``backward()`` to call,
and an optimizer-driven trainer (``torchrl.trainers.Trainer``, which needs parameters) does not
apply; use it in a collector loop (docs/torchrl.md, "TabularUpdate and the loss convention").

Duplicate-update semantics. Transitions are applied one at a time in time order: for a
per-learner batch ``[L, T]`` (entry b -> learner b) the update loops over t and is vectorised over
the learners (whose tables are disjoint, so nothing collides); for a shared table the batch
``[*N, T]`` is applied in the order (t, n) (time-major, then the flattened env index), one
transition per core call. So two transitions that hit the same state in one batch give exactly
what a step-by-step loop gives: the second reads V and |qa> as left by the first.

Terminated vs truncated (TorchRL): only ``("next", "terminated")`` drops the bootstrap V(s');
at a truncation ``("next", "observation")`` is the real last state and V(s') is used.

Keys read (configurable with :meth:`set_keys`): ``observation`` and ``("next", observation)``,
``action``, ``("next", reward)``, ``("next", terminated)``, optionally ``("collector", "mask")``
(padding of split trajectories: masked steps are skipped). Keys written into the batch by the
value estimator (TorchRL's ``TD0Estimator`` on the *pre-update* table): ``advantage``,
``value_target``, ``state_value``, ``("next", "state_value")``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.objectives import LossModule
from torchrl.objectives.utils import ValueEstimators

from ..hyperparameters import Hyperparameters
from ..amplitudes import probabilities
from .tables import LearnerTables, core_view, decode_observation, module_hparams
from .value import td0_estimator


def _get(td: TensorDictBase, key, what: str) -> torch.Tensor:
    value = td.get(key, None)
    if value is None:
        raise KeyError(f"the batch has no {what} entry {key!r}; keys present: {sorted(map(str, td.keys(True, True)))}")
    return value


class TabularUpdate(LossModule):
    """In-place QiRL / baseline update from a TorchRL batch.

    Args:
        tables: the :class:`LearnerTables` the policy reads.
        hparams: :class:`Hyperparameters` of batch ``L`` (eta, gamma, k, phi1, phi2, ...). Default: all
            defaults, with the configuration's own epsilon (``configs.DEFAULT_EPSILON``).
        observation_encoding: ``"index"`` or ``"one_hot"`` (as the policy's).
        compute_advantage: run the value estimator (TD0 by default) on the batch before the update.
        backend: ``"readable"`` (one ``algorithm.update`` call per transition on a shared table) or
            ``"native"`` (a shared table only: the whole batch in one C call,
            :func:`qirl_torch.backends.native.apply_transitions`, same order and semantics, to float
            rounding; CPU, the native backend's learners and dtypes).

    ``forward(batch)`` returns a TensorDict (batch size ``[]``) with ``loss_td`` (0.5 mean of the
    squared TD errors, detached: the loss whose semi-gradient step the TD update took; 0 when no
    transition was applied), ``td_error`` (mean of
    r + gamma V(s') - V(s), each computed just before its own update), ``abs_td_error``,
    ``iterations`` (mean L, QiRL), ``chosen_prob`` (mean pi(a|s) before the update),
    ``greedy_prob`` (mean max_a pi(a|s) at the visited states after the batch), ``frames``.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the batch. reward/done/terminated/truncated are read under ``"next"``."""

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        truncated: NestedKey = "truncated"
        mask: NestedKey = ("collector", "mask")
        value: NestedKey = "state_value"
        advantage: NestedKey = "advantage"
        value_target: NestedKey = "value_target"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0

    def __init__(self, tables: LearnerTables, hparams: Hyperparameters | None = None, *,
                 observation_encoding: str = "index", compute_advantage: bool = True, backend: str = "readable"):
        super().__init__()
        if not isinstance(tables, LearnerTables):
            raise TypeError(f"tables must be a LearnerTables, got {type(tables).__name__}")
        hparams = module_hparams(tables, hparams)
        if observation_encoding not in ("index", "one_hot"):
            raise ValueError(f"observation_encoding must be 'index' or 'one_hot', got {observation_encoding!r}")
        if backend not in ("readable", "native"):
            raise ValueError(f"backend must be 'readable' or 'native', got {backend!r}")
        if backend == "native":
            from ..backends import native

            if tables.per_learner or tables.action_mask.device.type != "cpu" or not native.supports(tables.algorithm):
                raise ValueError("backend='native' needs one shared table on the CPU and a learner the native kernel "
                                 f"runs, got per_learner={tables.per_learner}, {tables.action_mask.device}, "
                                 f"{tables.algorithm!r}")
        self.backend = backend
        self.tables = tables
        self.algorithm = tables.algorithm
        self.hparams = hparams
        self.observation_encoding = observation_encoding
        self.compute_advantage = bool(compute_advantage)
        self.register_buffer("updates", torch.zeros((), dtype=torch.int64))  # transitions applied so far
        self.make_value_estimator()  # eagerly, so state_dict() has the same entries before and after use

    # -- value estimator --------------------------------------------------------------------------
    def make_value_estimator(self, value_type: ValueEstimators = None, **hyperparams):
        """TD(0) (the default) on the tabular value, through TorchRL's ``TD0Estimator``."""
        if value_type is None:
            value_type = self.default_value_estimator
        if value_type != ValueEstimators.TD0:
            raise NotImplementedError(f"{type(self).__name__} supports the TD0 value estimator only, got {value_type}")
        self.value_type = value_type
        gamma = hyperparams.pop("gamma", self.hparams.gamma)
        hyperparams.pop("device", None)
        est = td0_estimator(self.tables, gamma, in_keys=[self.tensor_keys.observation],
                            observation_encoding=self.observation_encoding, **hyperparams)
        est.set_keys(advantage=self.tensor_keys.advantage, value_target=self.tensor_keys.value_target,
                     value=self.tensor_keys.value, reward=self.tensor_keys.reward, done=self.tensor_keys.done,
                     terminated=self.tensor_keys.terminated)
        self._value_estimator = est
        return self

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        if getattr(self, "hparams", None) is not None:
            self.make_value_estimator(self.value_type)  # rebuilt with the new keys

    # -- reading the batch ------------------------------------------------------------------------
    def _read(self, batch: TensorDictBase):
        k = self.tensor_keys
        S, A = self.tables.num_states, self.tables.num_actions
        if batch.ndim < 1:
            raise ValueError("the batch must have a time dimension (last): [*batch, T]; got batch_size []")
        shape = batch.batch_size
        if self.tables.per_learner and (len(shape) != 2 or shape[0] != self.tables.num_learners):
            raise ValueError(f"per-learner tables have {self.tables.num_learners} learners: the batch must be "
                             f"[{self.tables.num_learners}, T], got {tuple(shape)}")
        obs = decode_observation(_get(batch, k.observation, "observation"), S, self.observation_encoding)
        next_obs = decode_observation(_get(batch, ("next", k.observation), "next observation"), S,
                                      self.observation_encoding)
        action = _get(batch, k.action, "action")
        if action.is_floating_point() or action.is_complex() or action.dtype == torch.bool:
            raise TypeError(f"action must be an integer tensor, got dtype {action.dtype}")
        if action.ndim == len(shape) + 1:
            if action.shape[-1] != A or ((action != 0) & (action != 1)).any() or (action.sum(-1) != 1).any():
                raise ValueError(f"one-hot actions must be [..., {A}] with exactly one 1, got shape {tuple(action.shape)}")
            action = action.argmax(-1)
        elif tuple(action.shape) != tuple(shape):
            raise ValueError(f"action must have shape {tuple(shape)} (index) or {tuple(shape) + (A,)} (one-hot), "
                             f"got {tuple(action.shape)}")
        action = action.to(torch.int64)
        if action.numel() and (int(action.min()) < 0 or int(action.max()) >= A):
            bad = int(action.min()) if int(action.min()) < 0 else int(action.max())
            raise ValueError(f"action {bad} lies outside the table's actions [0, {A})")
        reward = _get(batch, ("next", k.reward), "reward").reshape(shape)
        terminated = _get(batch, ("next", k.terminated), "terminated").reshape(shape).to(torch.bool)
        mask = batch.get(k.mask, None)
        active = None if mask is None else mask.reshape(shape).to(torch.bool)
        valid = self.tables.action_mask[obs, action]
        if active is not None:
            valid = valid | ~active
        if not bool(valid.all()):
            idx = tuple(int(i) for i in (~valid).nonzero()[0])
            raise ValueError(f"action {int(action[idx])} at batch index {idx} is not valid in state {int(obs[idx])}")
        return obs, action, reward, next_obs, terminated, active

    # -- the update -------------------------------------------------------------------------------
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs, action, reward, next_obs, terminated, active = self._read(tensordict)
        if self.compute_advantage:
            self.value_estimator(tensordict)
        tables = self.tables.core_tables()
        hp = self.hparams
        T = obs.shape[-1]
        infos = []
        if self.tables.per_learner:  # [L, T]: loop over time, vectorised over learners
            for t in range(T):
                a_t = None if active is None else active[:, t]
                infos.append(self.algorithm.update(tables, hp, obs[:, t], action[:, t], reward[:, t], next_obs[:, t],
                                                   terminated[:, t], a_t))
            weight = torch.ones_like(obs, dtype=torch.float64) if active is None else active.to(torch.float64)
            stacked = {key: torch.stack([i[key] for i in infos], -1) for key in infos[0]}
        elif self.backend == "native":  # shared table, order (t, n), in one C call
            from ..backends import native

            o, a, r, no, te = (x.reshape(-1, T).t().reshape(-1) for x in (obs, action, reward, next_obs, terminated))
            if active is not None:
                keep = active.reshape(-1, T).t().reshape(-1)
                o, a, r, no, te = (x[keep] for x in (o, a, r, no, te))
            stacked = native.apply_transitions(self.algorithm, tables, hp, self.tables.action_mask, o, a, r, no, te)
            stacked = stacked if o.numel() else {}
            weight = torch.ones(o.numel(), dtype=torch.float64)
        else:  # shared table: one transition at a time, order (t, n)
            o, a, r, no, te = (x.reshape(-1, T) for x in (obs, action, reward, next_obs, terminated))
            act = None if active is None else active.reshape(-1, T)
            for t in range(T):
                for n in range(o.shape[0]):
                    if act is not None and not bool(act[n, t]):
                        continue
                    sl = slice(n, n + 1)
                    infos.append(self.algorithm.update(tables, hp, o[sl, t], a[sl, t], r[sl, t], no[sl, t], te[sl, t]))
            weight = torch.ones(len(infos), dtype=torch.float64)
            stacked = {key: torch.cat([i[key] for i in infos]) for key in infos[0]} if infos else {}
        count = weight.sum().clamp_min(1)
        self.updates.add_(int(weight.sum()))
        out = {"frames": torch.tensor(float(obs.numel()))}

        def wmean(x):
            return ((x.to(torch.float64) * weight).sum() / count).to(torch.float32)

        out["loss_td"] = torch.zeros((), dtype=torch.float32)
        if stacked:
            out["loss_td"] = 0.5 * wmean(stacked["td_error"].to(torch.float64).square())
            out["td_error"] = wmean(stacked["td_error"])
            out["abs_td_error"] = wmean(stacked["td_error"].abs())
            if "iterations" in stacked:
                out["iterations"] = wmean(stacked["iterations"])
            if "prob" in stacked:
                out["chosen_prob"] = wmean(stacked["prob"])
        out["greedy_prob"] = self._greedy_prob(obs)
        return TensorDict(out, batch_size=[])

    @torch.no_grad()
    def _greedy_prob(self, obs: torch.Tensor) -> torch.Tensor:
        tables, hp, flat = core_view(self.tables, self.hparams, obs)
        if "amplitudes" in tables:
            rows = torch.arange(flat.shape[0], device=flat.device)
            probs = probabilities(tables["amplitudes"][rows, flat])
        else:
            probs = self.algorithm.action_probabilities(tables, flat, hp)
        return probs.amax(-1).to(torch.float64).mean().to(torch.float32)
