"""The tabular value as TorchRL's value network: ``ValueOperator`` around the value table.

``TD0Estimator(gamma=..., value_network=value_operator(tables))`` then computes, with TorchRL's own
code, ``advantage = r + gamma (1 - terminated) V(s') - V(s)`` (the TD error of eq. 13) and
``value_target = r + gamma (1 - terminated) V(s')`` for a ``[B, T]`` batch; only ``terminated``
stops the bootstrap, as in the core (:func:`qirl_torch.value.td0_update_`).

For Q-learning the "value" is V(s) = max over A(s) of Q(s, a).
"""

from __future__ import annotations

import torch
from torch import nn

from .tables import LearnerTables, decode_observation


class TableValueNetwork(nn.Module):
    """observation ``[*batch]`` (index) or ``[*batch, S]`` (one-hot) -> V(s) ``[*batch, 1]``.

    Per-learner tables: the first batch dim is the learner. Reads ``tables`` in place (no copy),
    so the estimator always sees the current table. Observations are not range-checked here (the
    estimator may call this under ``vmap``); the update module checks them first.
    """

    def __init__(self, tables: LearnerTables, observation_encoding: str = "index"):
        super().__init__()
        if not isinstance(tables, LearnerTables):
            raise TypeError(f"tables must be a LearnerTables, got {type(tables).__name__}")
        if not hasattr(tables, "value_table") and not hasattr(tables, "action_value_table"):
            raise ValueError(f"{tables.algorithm!r} has neither a value table nor an action-value table")
        self.tables = tables
        self.observation_encoding = observation_encoding

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        state = decode_observation(observation, self.tables.num_states, self.observation_encoding, check=False)
        if hasattr(self.tables, "value_table"):
            return self.tables.value_table(state)
        q = self.tables.action_value_table.core()  # [L, S, A]
        v = torch.where(self.tables.action_mask, q, -torch.inf).amax(-1)  # [L, S]
        if self.tables.per_learner:
            rows = torch.arange(v.shape[0], device=state.device).reshape((-1,) + (1,) * (state.ndim - 1))
            return v[rows, state].unsqueeze(-1)
        return v[0][state].unsqueeze(-1)


def value_operator(tables: LearnerTables, in_keys=("observation",), out_keys=("state_value",),
                   observation_encoding: str = "index"):
    """``torchrl.modules.ValueOperator`` reading V from ``tables``: the ``value_network`` of ``TD0Estimator``."""
    from torchrl.modules import ValueOperator

    return ValueOperator(TableValueNetwork(tables, observation_encoding), in_keys=list(in_keys), out_keys=list(out_keys))


def td0_estimator(tables: LearnerTables, gamma, in_keys=("observation",), observation_encoding: str = "index",
                  **kwargs):
    """``TD0Estimator`` on the tabular value. ``gamma``: a float, or per-learner ``[L]`` (broadcast to ``[L, 1, 1]``)."""
    from torchrl.objectives.value import TD0Estimator

    g = torch.as_tensor(gamma, dtype=torch.float32)
    if g.ndim == 1:
        if tables.per_learner and g.shape[0] == tables.num_learners and not bool((g == g[0]).all()):
            g = g.reshape(-1, 1, 1)
        elif bool((g == g[0]).all()):
            g = g[0]
        else:
            raise ValueError(f"gamma has {g.shape[0]} different entries but the tables have {tables.num_learners} learners")
    gamma = float(g) if g.ndim == 0 else g
    return TD0Estimator(gamma=gamma, value_network=value_operator(tables, in_keys, observation_encoding=observation_encoding),
                        **kwargs)
