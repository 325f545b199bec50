"""Tabular TD(0) on the state value, eq. (2)/(13): V(s) <- V(s) + eta (r + gamma V(s') - V(s)).

Shapes: ``values`` ``[B, S]`` (one table per learner), transitions ``[B]``. V(terminal) = 0:
the bootstrap term is dropped when the transition terminated (truncation keeps it).
"""

from __future__ import annotations

import torch


def td0_update_(
    values: torch.Tensor,
    obs: torch.Tensor,
    reward: torch.Tensor,
    next_obs: torch.Tensor,
    terminated: torch.Tensor,
    eta: torch.Tensor,
    gamma: torch.Tensor,
    active: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Apply one TD(0) step per learner in place; inactive learners are left untouched.

    Args:
        values: float ``[B, S]``, updated in place.
        obs, next_obs: int64 ``[B]``; reward float ``[B]``; terminated bool ``[B]``.
        eta, gamma: ``[B]``. active: bool ``[B]`` or None (all active).

    Returns:
        ``(td_error [B], delta_v [B])``: r + gamma V(s') - V(s), and the change made to V(s)
        (zero for inactive learners), for the stopping rule |Delta V| <= e of Fig. 1.
    """
    rows = torch.arange(values.shape[0], device=values.device)
    v = values[rows, obs]
    v_next = torch.where(terminated, 0.0, values[rows, next_obs])
    td_error = reward.to(values.dtype) + gamma.to(values.dtype) * v_next - v
    delta = eta.to(values.dtype) * td_error
    if active is not None:
        delta = torch.where(active, delta, 0.0)
    values[rows, obs] = v + delta
    return td_error, delta


def bootstrap_value(values: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
    """V(s') per learner with V(terminal) = 0: ``values`` ``[B, S]``, returns ``[B]``."""
    rows = torch.arange(values.shape[0], device=values.device)
    return torch.where(terminated, 0.0, values[rows, next_obs])
