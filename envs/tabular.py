"""Batched tabular MDPs as plain tensors, and their step function.

A finite MDP with S states and at most A actions per state. Each (state, action) pair has K outcomes
(K = 1 for a deterministic MDP), each with a probability, a successor and a reward; the transition
model is data, as in Gymnasium's toy_text ``P[s][a] = [(p, s', r, terminated)]``.

Shapes: ``next_state`` int64 ``[S, A, K]``, ``probs`` float ``[S, A, K]`` (rows of valid actions sum
to 1), ``reward`` float ``[S, A, K]``, ``action_mask`` bool ``[S, A]`` (A(s) of the paper),
``terminal`` bool ``[S]``. Entering a terminal state terminates the episode; nothing steps from one.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class TabularMDP:
    """A finite MDP (see the module docstring for the tensor layout)."""

    next_state: torch.Tensor
    probs: torch.Tensor
    reward: torch.Tensor
    action_mask: torch.Tensor
    terminal: torch.Tensor

    @property
    def num_states(self) -> int:
        return self.next_state.shape[0]

    @property
    def num_actions(self) -> int:
        return self.next_state.shape[1]

    @property
    def num_outcomes(self) -> int:
        return self.next_state.shape[2]

    @property
    def device(self) -> torch.device:
        return self.next_state.device

    @property
    def deterministic(self) -> bool:
        return self.num_outcomes == 1

    def to(self, device) -> "TabularMDP":
        return TabularMDP(*(getattr(self, f).to(device) for f in ("next_state", "probs", "reward", "action_mask", "terminal")))


def step(mdp: TabularMDP, state: torch.Tensor, action: torch.Tensor, u: torch.Tensor | None = None):
    """One transition for a batch of (state, action) pairs. No checks (hot path).

    Args:
        mdp: the MDP.
        state, action: int64 ``[B]``.
        u: uniforms in [0, 1) ``[B]`` that pick the outcome (inverse CDF over K); ignored when
            the MDP is deterministic.

    Returns:
        ``(next_state int64 [B], reward float [B], terminated bool [B])``.
    """
    if mdp.num_outcomes == 1:
        outcome = torch.zeros_like(state)
    else:
        p = mdp.probs[state, action]  # [B, K]
        cdf = p.to(torch.float64).cumsum(-1)
        outcome = (cdf <= u.to(torch.float64).unsqueeze(-1) * cdf[..., -1:]).sum(-1)
        outcome = outcome.clamp_max(mdp.num_outcomes - 1)
        # Never land on a zero-probability outcome (round-off at the top of the CDF).
        last = torch.where(p > 0, torch.arange(mdp.num_outcomes, device=p.device), -1).amax(-1)
        outcome = torch.minimum(outcome, last)
    next_state = mdp.next_state[state, action, outcome]
    reward = mdp.reward[state, action, outcome]
    return next_state, reward, mdp.terminal[next_state]
