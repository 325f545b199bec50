"""Baselines on the same batched substrate: TD(0) control and Q-learning (Sec. IV-B's "TD algorithm").

Both expose the QiRL interface (``init_tables``, ``act``, ``update``, ``greedy_actions``,
``action_probabilities``), so the batched learner and the TorchRL modules run them unchanged.

* :class:`TDControl` learns V by TD(0) (eq. 2) and acts on the one-step lookahead
  q(s, a) = sum_k p_k (r_k + gamma (1 - terminated_k) V(s'_k)) through the MDP's successor table
  and its per-transition termination (``mdp.transition_terminated()``) (model-based
  selection, as a tabular "TD algorithm" must be to choose actions from V alone).
* :class:`QLearning` is Watkins' model-free Q-learning (Watkins and Dayan 1992):
  Q(s, a) <- Q(s, a) + eta (r + gamma max_a' Q(s', a') - Q(s, a)).

Selection, per learner: ``"epsilon_greedy"`` (random valid action with probability epsilon, else a
greedy one, ties broken uniformly at random) or ``"boltzmann"`` (softmax of q / temperature over
the valid actions).
"""

from __future__ import annotations

import torch

from .amplitudes import sample_categorical
from .hyperparameters import Hyperparameters
from .rng import STREAM_EXPLORE, STREAM_EXPLORE_ACTION
from .value import td0_update_

SELECTIONS = ("epsilon_greedy", "boltzmann")


def _check_selection(selection: str) -> str:
    if selection not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
    return selection


def selection_probabilities(q: torch.Tensor, mask: torch.Tensor, selection: str, hp: Hyperparameters) -> torch.Tensor:
    """pi(a | s) of epsilon-greedy or Boltzmann selection: ``q`` ``[B, A]``, ``mask`` bool ``[B, A]``."""
    q = q.to(torch.float64)
    if selection == "boltzmann":
        logits = torch.where(mask, q / hp.temperature.to(torch.float64).unsqueeze(-1), -torch.inf)
        return torch.softmax(logits, -1)
    best = _greedy_set(q, mask).to(torch.float64)
    uniform = mask.to(torch.float64) / mask.sum(-1, keepdim=True)
    eps = hp.epsilon.to(torch.float64).unsqueeze(-1)
    return eps * uniform + (1 - eps) * best / best.sum(-1, keepdim=True)


def _greedy_set(q: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    masked = torch.where(mask, q, -torch.inf)
    return mask & (masked >= masked.amax(-1, keepdim=True))


def select(q: torch.Tensor, mask: torch.Tensor, selection: str, hp: Hyperparameters, draw) -> torch.Tensor:
    """Sample an action per row of ``q`` ``[B, A]`` restricted to ``mask``; int64 ``[B]``."""
    if selection == "boltzmann":
        return sample_categorical(selection_probabilities(q, mask, selection, hp), draw(STREAM_EXPLORE))
    explore = draw(STREAM_EXPLORE) < hp.epsilon.to(torch.float64)
    candidates = torch.where(explore.unsqueeze(-1), mask, _greedy_set(q.to(torch.float64), mask))
    return sample_categorical(candidates.to(torch.float64), draw(STREAM_EXPLORE_ACTION))


class TDControl:
    """TD(0) on V with epsilon-greedy or Boltzmann selection over the one-step lookahead.

    Args:
        mdp: a ``qirl_envs.TabularMDP`` (its successor table gives the lookahead).
        selection: ``"epsilon_greedy"`` or ``"boltzmann"``.
    """

    def __init__(self, mdp, selection: str = "epsilon_greedy"):
        self.mdp = mdp
        self.selection = _check_selection(selection)
        self.name = f"td_{selection}"

    def __repr__(self) -> str:
        return f"TDControl(selection={self.selection!r})"

    def init_tables(self, action_mask: torch.Tensor, batch_size: int, value_dtype=torch.float32) -> dict:
        return {"values": torch.zeros(batch_size, action_mask.shape[0], dtype=value_dtype, device=action_mask.device)}

    def lookahead(self, tables: dict, hp: Hyperparameters, obs: torch.Tensor | None = None) -> torch.Tensor:
        """q(s, a) = sum_k p_k (r_k + gamma (1 - terminated_k) V(s'_k)) (the bootstrap dropped on a
        terminating outcome of the model): ``[B, A]`` at ``obs`` ``[B]``, else ``[B, S, A]``."""
        m = self.mdp
        values = tables["values"]
        batch = values.shape[0]
        if obs is None:
            nxt, probs, reward = m.next_state.expand(batch, -1, -1, -1), m.probs, m.reward
            done = m.terminal[nxt] if m.terminated is None else m.terminated
        else:
            nxt, probs, reward = m.next_state[obs], m.probs[obs], m.reward[obs]
            done = m.terminal[nxt] if m.terminated is None else m.terminated[obs]
        v_next = values.gather(1, nxt.reshape(batch, -1)).reshape(nxt.shape)
        v_next = torch.where(done, 0.0, v_next)
        gamma = hp.gamma.to(values.dtype).reshape((batch,) + (1,) * (nxt.ndim - 1))
        return (probs * (reward + gamma * v_next)).sum(-1)

    def _mask(self, obs):
        return self.mdp.action_mask[obs]

    def act(self, tables, hp, obs, draw):
        return select(self.lookahead(tables, hp, obs), self._mask(obs), self.selection, hp, draw)

    def action_probabilities(self, tables, obs, hp=None):
        return selection_probabilities(self.lookahead(tables, hp, obs), self._mask(obs), self.selection, hp)

    def greedy_actions(self, tables, hp=None) -> torch.Tensor:
        """argmax_a q(s, a) over A(s), lowest index on ties: int64 ``[B, S]``."""
        if hp is None:
            raise ValueError("TDControl.greedy_actions needs the hyperparameters (gamma) for its lookahead")
        q = self.lookahead(tables, hp)
        return torch.where(self.mdp.action_mask, q, -torch.inf).argmax(-1)

    def update(self, tables, hp, obs, action, reward, next_obs, terminated, active=None) -> dict:
        td_error, delta_v = td0_update_(tables["values"], obs, reward, next_obs, terminated, hp.eta, hp.gamma, active)
        return {"td_error": td_error, "delta_v": delta_v}


class QLearning:
    """Model-free Q-learning with epsilon-greedy or Boltzmann selection over Q(s, .).

    Args:
        action_mask: bool ``[S, A]`` (A(s)); masked entries are never selected nor maximised over.
        selection: ``"epsilon_greedy"`` or ``"boltzmann"``.
    """

    def __init__(self, action_mask: torch.Tensor, selection: str = "epsilon_greedy"):
        self.action_mask = action_mask
        self.selection = _check_selection(selection)
        self.name = f"q_{selection}"

    def __repr__(self) -> str:
        return f"QLearning(selection={self.selection!r})"

    def init_tables(self, action_mask: torch.Tensor, batch_size: int, value_dtype=torch.float32) -> dict:
        q = torch.zeros(batch_size, *action_mask.shape, dtype=value_dtype, device=action_mask.device)
        return {"q": q}

    def act(self, tables, hp, obs, draw):
        rows = torch.arange(obs.shape[0], device=obs.device)
        return select(tables["q"][rows, obs], self.action_mask[obs], self.selection, hp, draw)

    def action_probabilities(self, tables, obs, hp=None):
        rows = torch.arange(obs.shape[0], device=obs.device)
        return selection_probabilities(tables["q"][rows, obs], self.action_mask[obs], self.selection, hp)

    def greedy_actions(self, tables, hp=None) -> torch.Tensor:
        return torch.where(self.action_mask, tables["q"], -torch.inf).argmax(-1)

    def update(self, tables, hp, obs, action, reward, next_obs, terminated, active=None) -> dict:
        td_error, delta = q_learning_update_(tables["q"], self.action_mask, hp, obs, action, reward, next_obs,
                                             terminated, active)
        return {"td_error": td_error, "delta_v": delta}


def q_learning_update_(q, action_mask, hp, obs, action, reward, next_obs, terminated, active=None):
    """Watkins' update of ``q`` ``[B, S, A]`` in place, max over ``action_mask`` ``[S, A]``, 0 after a
    terminated transition; ``obs``, ``action``, ``next_obs`` int64 ``[B]``, ``reward`` ``[B]``,
    ``terminated``/``active`` bool ``[B]``. Returns ``(td_error, delta)``, each ``[B]``."""
    rows = torch.arange(obs.shape[0], device=obs.device)
    q_next = torch.where(action_mask[next_obs], q[rows, next_obs], -torch.inf).amax(-1)
    q_next = torch.where(terminated, 0.0, q_next)
    q_sa = q[rows, obs, action]
    td_error = reward.to(q.dtype) + hp.gamma.to(q.dtype) * q_next - q_sa
    delta = hp.eta.to(q.dtype) * td_error
    if active is not None:
        delta = torch.where(active, delta, 0.0)
    q[rows, obs, action] = q_sa + delta
    return td_error, delta
