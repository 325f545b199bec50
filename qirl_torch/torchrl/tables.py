"""Tables as ``nn.Module`` buffers: the state a TorchRL policy, value operator and update share.

Layouts. A table is either *shared* (one learner fed by every env of the batch; ``[S, A]``
amplitudes, ``[S]`` values, ``[S, A]`` action values) or *per learner* (``[L, S, A]``, ``[L, S]``,
``[L, S, A]``; env batch entry ``b`` feeds learner ``b``, so ``L`` equals the env batch size).
The core (:mod:`qirl_torch.qirl`, :mod:`qirl_torch.baselines`) always sees the ``[L, ...]`` form;
:meth:`LearnerTables.core_tables` gives it as views of the buffers (a shared table is ``L = 1``),
so every core update lands in the buffers in place.

In place only. Multi-process collectors move CPU buffers to shared memory in place and the
single-process ``Collector`` calls the policy object itself: the buffers are therefore never
reassigned after construction, only written with ``copy_``/indexing.

Complex guard. ``nn.Module.to(torch.float64)`` and ``TensorDict.float()`` silently drop imaginary
parts. :class:`AmplitudeTable` refuses any cast of its amplitudes to a real dtype (``TypeError``),
refuses to load a real or differently shaped tensor, and every read (:meth:`AmplitudeTable.rows`)
re-checks the dtype, so a table that was swapped for a real one (``from_module(...).float()
.to_module(...)``) fails loudly at its next use instead of learning from zeros.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

from ..validation import check_amplitude_values


ENCODINGS = ("index", "one_hot")


# ----------------------------------------------------------------------------------------------
# Observations
# ----------------------------------------------------------------------------------------------

def encoding_from_spec(spec, num_states: int) -> str:
    """``"index"`` for a ``Categorical`` observation spec, ``"one_hot"`` for a ``OneHot`` one.

    Anything else (``Bounded``/``Unbounded`` boxes, multi-discrete, ...) is not a tabular state:
    ``TypeError`` pointing to neural policies. The spec's number of categories must be
    ``num_states`` (``ValueError`` otherwise).
    """
    from torchrl.data import Categorical, OneHot

    if isinstance(spec, OneHot):
        n = spec.space.n
        enc = "one_hot"
    elif isinstance(spec, Categorical):
        n = spec.space.n
        enc = "index"
    else:
        raise TypeError(
            f"the observation spec is {type(spec).__name__}, not a discrete Categorical/OneHot spec: a "
            "tabular QiRL policy needs a finite state index. Discretise the observation first "
            "(qirl_envs.DiscretizeObservation) or use a neural policy (torchrl.modules.ProbabilisticActor "
            "or QValueActor around an MLP)"
        )
    if n != num_states:
        raise ValueError(f"the observation spec has {n} states but the table has {num_states}")
    return enc


def decode_observation(obs: torch.Tensor, num_states: int, encoding: str, check: bool = True) -> torch.Tensor:
    """State indices int64 ``[...]`` from an index ``[...]`` or a one-hot ``[..., S]`` observation.

    With ``check`` the values are validated (a host sync): indices outside ``[0, S)`` and one-hot
    rows that are not exactly one-hot raise ``ValueError``; floating observations ``TypeError``.
    """
    if not isinstance(obs, torch.Tensor):
        raise TypeError(f"observation must be a torch.Tensor, got {type(obs).__name__}")
    if obs.is_floating_point() or obs.is_complex():
        raise TypeError(f"a tabular observation must be an integer or bool tensor, got dtype {obs.dtype}")
    if encoding == "one_hot":
        if obs.ndim < 1 or obs.shape[-1] != num_states:
            raise ValueError(f"one-hot observation must have shape [..., {num_states}], got {tuple(obs.shape)}")
        hot = obs.to(torch.int64)
        if check and hot.numel() and (((hot != 0) & (hot != 1)).any() or (hot.sum(-1) != 1).any()):
            bad = ((hot.sum(-1) != 1) | ((hot != 0) & (hot != 1)).any(-1)).nonzero()[0].tolist()
            raise ValueError(f"observation at batch index {bad} is not one-hot: {hot[tuple(bad)].tolist()}")
        return hot.argmax(-1)
    if encoding != "index":
        raise ValueError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
    if obs.dtype == torch.bool:
        raise TypeError("an index observation must be an integer tensor, got dtype torch.bool")
    index = obs.to(torch.int64)
    if check and index.numel():
        lo, hi = int(index.min()), int(index.max())
        if lo < 0 or hi >= num_states:
            raise ValueError(f"observation {lo if lo < 0 else hi} lies outside the table's states [0, {num_states})")
    return index


# ----------------------------------------------------------------------------------------------
# Table modules
# ----------------------------------------------------------------------------------------------

class _Table(nn.Module):
    """A single buffer ``table`` of shape ``[S, ...]`` (shared) or ``[L, S, ...]`` (per learner)."""

    _rank = 1  # dims of one learner's table (values: [S] -> 1; amplitudes/q: [S, A] -> 2)

    def __init__(self, table: torch.Tensor, per_learner: bool):
        super().__init__()
        if table.ndim != self._rank + 1:
            raise ValueError(f"{type(self).__name__} core table must be [L, ...] of rank {self._rank + 1}, "
                             f"got {tuple(table.shape)}")
        self.per_learner = bool(per_learner)
        if not self.per_learner and table.shape[0] != 1:
            raise ValueError(f"a shared table has one learner, got {table.shape[0]}")
        self.register_buffer("table", table.clone() if self.per_learner else table[0].clone())

    @property
    def num_learners(self) -> int:
        return self.table.shape[0] if self.per_learner else 1

    @property
    def num_states(self) -> int:
        return self.table.shape[1 if self.per_learner else 0]

    def core(self) -> torch.Tensor:
        """The ``[L, S, ...]`` view the core functions update in place."""
        return self.table if self.per_learner else self.table.unsqueeze(0)

    def extra_repr(self) -> str:
        return f"shape={tuple(self.table.shape)}, dtype={self.table.dtype}, per_learner={self.per_learner}"

    def _check_values(self, got: torch.Tensor, state_dict: dict, prefix: str) -> None:
        """A loaded table's values: finite (ValueError naming the entry and value)."""
        bad = ~torch.isfinite(got)
        if bad.any():
            idx = tuple(int(i) for i in bad.nonzero()[0])
            raise ValueError(f"{type(self).__name__}: checkpoint table has a non-finite value {got[idx].item()} at {idx}")

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs):
        key = prefix + "table"
        if key in state_dict:
            got = state_dict[key]
            if tuple(got.shape) != tuple(self.table.shape):
                raise ValueError(f"{type(self).__name__}: checkpoint table has shape {tuple(got.shape)}, "
                                 f"this table {tuple(self.table.shape)}")
            if got.dtype != self.table.dtype:
                raise TypeError(f"{type(self).__name__}: checkpoint table has dtype {got.dtype}, this table {self.table.dtype}")
            self._check_values(got, state_dict, prefix)
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs)


class ValueTable(_Table):
    """The state-value table V (eq. 13): real ``[S]`` (shared) or ``[L, S]`` (per learner).

    ``forward(state)`` with state indices int64 ``[...]`` returns V(state) ``[..., 1]``; with a
    per-learner table the *first* batch dim of ``state`` is the learner (``[L, ...]``). This is the
    module :func:`qirl_torch.torchrl.value.value_operator` wraps for ``TD0Estimator``.
    """

    _rank = 1

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        if self.per_learner:
            rows = torch.arange(self.table.shape[0], device=state.device).reshape((-1,) + (1,) * (state.ndim - 1))
            return self.table[rows, state].unsqueeze(-1)
        return self.table[state].unsqueeze(-1)


class ActionValueTable(_Table):
    """Q(s, a) of the Q-learning baseline: real ``[S, A]`` or ``[L, S, A]``."""

    _rank = 2


class AmplitudeTable(_Table):
    """The complex amplitude table |qa(s)> of eq. (6) and the action mask A(s), as buffers.

    ``table``: complex64/complex128 ``[S, A]`` (shared) or ``[L, S, A]`` (per learner); rows
    normalised over A(s), exactly zero on masked actions. ``action_mask``: bool ``[S, A]``.
    Casting the table to a real dtype raises ``TypeError`` (see the module docstring).
    """

    _rank = 2

    def __init__(self, table: torch.Tensor, per_learner: bool, action_mask: torch.Tensor):
        if not table.is_complex():
            raise TypeError(f"amplitudes must be complex64 or complex128, got dtype {table.dtype}")
        super().__init__(table, per_learner)
        if action_mask.dtype != torch.bool or tuple(action_mask.shape) != tuple(self.core().shape[1:]):
            raise ValueError(f"action_mask must be bool {tuple(self.core().shape[1:])}, got {action_mask.dtype} "
                             f"{tuple(action_mask.shape)}")
        self.register_buffer("action_mask", action_mask.clone())

    @property
    def num_actions(self) -> int:
        return self.table.shape[-1]

    def _check_values(self, got: torch.Tensor, state_dict: dict, prefix: str) -> None:
        """Finite, zero outside the (loaded) action mask, rows normalised."""
        mask = state_dict.get(prefix + "action_mask", self.action_mask)
        if not isinstance(mask, torch.Tensor) or mask.dtype != torch.bool or mask.shape != self.action_mask.shape:
            raise ValueError(f"{type(self).__name__}: checkpoint action_mask must be bool {tuple(self.action_mask.shape)}")
        check_amplitude_values(got, mask.to(got.device), f"{type(self).__name__}: checkpoint table")

    def check_complex(self) -> None:
        if not self.table.is_complex():
            raise TypeError(f"the amplitude table is {self.table.dtype}: it was cast to a real dtype and its "
                            "imaginary parts are lost; rebuild it or load a complex checkpoint")

    def core(self) -> torch.Tensor:
        self.check_complex()
        return super().core()

    def _apply(self, fn, recurse=True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the probe itself may warn about discarding imaginary parts
            probe = fn(torch.zeros(1, dtype=self.table.dtype, device=self.table.device))
        if isinstance(probe, torch.Tensor) and not probe.is_complex():
            raise TypeError(f"casting the amplitude table to {probe.dtype} would drop the imaginary parts of the "
                            "amplitudes; only complex64/complex128 (or a device move) are allowed")
        return super()._apply(fn, recurse)

    def __setattr__(self, name, value):
        if name == "table" and isinstance(value, torch.Tensor) and not value.is_complex():
            raise TypeError(f"the amplitude table must stay complex, got dtype {value.dtype}")
        super().__setattr__(name, value)


# ----------------------------------------------------------------------------------------------
# The set of tables an algorithm needs
# ----------------------------------------------------------------------------------------------

_MODULES = {"amplitudes": "amplitude_table", "values": "value_table", "q": "action_value_table"}


class LearnerTables(nn.Module):
    """The tables of one algorithm (QiRL: amplitudes + values; TD control: values; Q-learning: q).

    Built from the core's own initialisation, ``algorithm.init_tables(action_mask, L)``: uniform
    amplitudes over A(s) (eq. 6), V = 0, Q = 0.

    Args:
        algorithm: ``QiRL(...)``, ``TDControl(mdp, ...)`` or ``QLearning(mask, ...)``.
        action_mask: bool ``[S, A]``, A(s).
        num_learners: ``None`` for one shared table fed by every env; an int ``L`` for per-learner
            tables (then the env batch must be ``[L]``).
        value_dtype: dtype of V / Q.

    Attributes: ``amplitude_table`` (:class:`AmplitudeTable`), ``value_table``
    (:class:`ValueTable`), ``action_value_table`` (:class:`ActionValueTable`), those the
    algorithm uses; ``action_mask`` bool ``[S, A]``.
    """

    def __init__(self, algorithm, action_mask: torch.Tensor, num_learners: int | None = None,
                 value_dtype: torch.dtype = torch.float32):
        super().__init__()
        if not isinstance(action_mask, torch.Tensor) or action_mask.dtype != torch.bool or action_mask.ndim != 2:
            raise ValueError(f"action_mask must be a bool [S, A] tensor, got {getattr(action_mask, 'dtype', type(action_mask))} "
                             f"{tuple(getattr(action_mask, 'shape', ()))}")
        if num_learners is not None and (isinstance(num_learners, bool) or not isinstance(num_learners, int) or num_learners < 1):
            raise ValueError(f"num_learners must be None (shared table) or an int >= 1, got {num_learners!r}")
        self.algorithm = algorithm
        self.per_learner = num_learners is not None
        L = num_learners if self.per_learner else 1
        tables = algorithm.init_tables(action_mask, L, value_dtype)
        unknown = set(tables) - set(_MODULES)
        if unknown:
            raise ValueError(f"algorithm {algorithm!r} has tables {sorted(unknown)} with no TorchRL module")
        self.register_buffer("action_mask", action_mask.clone())
        for key, table in tables.items():
            if key == "amplitudes":
                module = AmplitudeTable(table, self.per_learner, action_mask)
            elif key == "values":
                module = ValueTable(table, self.per_learner)
            else:
                module = ActionValueTable(table, self.per_learner)
            setattr(self, _MODULES[key], module)
        self.keys_ = tuple(tables)

    @property
    def num_learners(self) -> int:
        return getattr(self, _MODULES[self.keys_[0]]).num_learners

    @property
    def num_states(self) -> int:
        return self.action_mask.shape[0]

    @property
    def num_actions(self) -> int:
        return self.action_mask.shape[1]

    def core_tables(self) -> dict:
        """``{"amplitudes": [L, S, A], "values": [L, S], "q": [L, S, A]}`` (those present), views of
        the buffers: the dict the core's ``act``/``update`` read and write in place."""
        return {key: getattr(self, _MODULES[key]).core() for key in self.keys_}

    def load_core_tables(self, tables: dict) -> None:
        """Copy a core tables dict (e.g. ``TabularLearner.tables``) into the buffers, in place."""
        mine = self.core_tables()
        for key, value in mine.items():
            if key not in tables:
                raise KeyError(f"tables has no {key!r} entry (has {sorted(tables)})")
            if tuple(tables[key].shape) != tuple(value.shape) or tables[key].dtype != value.dtype:
                raise ValueError(f"tables[{key!r}] is {tables[key].dtype} {tuple(tables[key].shape)}, "
                                 f"expected {value.dtype} {tuple(value.shape)}")
            value.copy_(tables[key])

    def extra_repr(self) -> str:
        return f"algorithm={self.algorithm!r}, per_learner={self.per_learner}"


def module_hparams(tables: LearnerTables, hparams):
    """The policy's and the update's ``Hyperparameters`` of batch ``L = tables.num_learners``:
    ``hparams`` checked, or when None the defaults with the configuration's own epsilon
    (``configs.DEFAULT_EPSILON``: 0.3 for the default "judged-action")."""
    from ..configs import default_exploration
    from ..hyperparameters import Hyperparameters

    L = tables.num_learners
    if hparams is None:
        hparams = Hyperparameters.create(L, device=tables.action_mask.device, **default_exploration(tables.algorithm))
    if not isinstance(hparams, Hyperparameters):
        raise TypeError(f"hparams must be Hyperparameters, got {type(hparams).__name__}")
    if hparams.batch_size != L:
        raise ValueError(f"hparams has {hparams.batch_size} learners but the tables have {L}")
    return hparams


def core_view(tables: LearnerTables, hparams, state: torch.Tensor):
    """What the core's ``act``/``action_probabilities`` need for a batch of states (read only).

    ``state`` int64 ``[*batch]``. Returns ``(core tables with N rows, Hyperparameters [N], flat
    states [N])``, N = prod(batch), row n being the learner of entry n: per-learner tables need
    ``batch = [L, ...]`` (entry ``(b, ...)`` -> learner b); a shared table is expanded (a view).
    """
    core = tables.core_tables()
    flat = state.reshape(-1)
    n = flat.shape[0]
    if tables.per_learner:
        L = tables.num_learners
        if state.ndim < 1 or state.shape[0] != L:
            raise ValueError(f"per-learner tables have {L} learners: the batch must be [{L}, ...] "
                             f"(env batch entry b -> learner b), got {tuple(state.shape)}")
        if n == L:
            return core, hparams, flat
        rows = torch.arange(L, device=flat.device).repeat_interleave(n // L)
        return {k: v[rows] for k, v in core.items()}, hparams.select(rows), flat
    rows = torch.zeros(n, dtype=torch.int64, device=flat.device)
    return {k: v.expand(n, *v.shape[1:]) for k, v in core.items()}, hparams.select(rows), flat


__all__ = ["AmplitudeTable", "ActionValueTable", "LearnerTables", "ValueTable", "core_view", "decode_observation",
           "encoding_from_spec", "module_hparams"]
