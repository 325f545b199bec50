"""The tabular QiRL algorithm of Fig. 1 (Dong et al. 2012) for B independent learners.

Tables (a dict of tensors, updated in place): ``amplitudes`` complex ``[B, S, A]``, one |qa> per
learner and state (eq. 6), uniform over A(s) at the start; ``values`` real ``[B, S]``, V = 0.
Each step, for every learner:

1. measure |qa(s)>: action x with probability |alpha_x|^2 (eq. 7);
2. take it, observe s', r;
3. (i) TD(0): V(s) <- V(s) + eta (r + gamma V(s') - V(s)) (eq. 13), V(terminal) = 0;
   (ii) amplify the chosen action: |qa(s)> <- Q(U, chi, phi1, phi2)^L |qa(s)>, L = F(r, V(s'))
        (Sec. III-B), with V(s') read after step (i), in the paper's order.

The per-step functions ``act`` and ``update`` are what the batched learner, the TorchRL update
module and the navigation examples call; the tables they touch are plain tensors.
"""

from __future__ import annotations

from typing import Callable

import torch

from .amplitudes import most_probable_action, probabilities, sample_categorical, uniform_amplitudes
from .hyperparameters import Hyperparameters
from .operator import _amplify
from .rng import STREAM_ACTION
from .schedules import PaperSchedule
from .value import bootstrap_value, td0_update_

Draw = Callable[[int], torch.Tensor]  # stream id -> uniforms [B] for the current step


class QiRL:
    """QiRL with an iteration schedule L = F(r, V(s')) and the phases of each learner's hyperparameters.

    Args:
        schedule: callable ``(reward, next_value, prob, k) -> int64 L`` (qirl_torch.schedules);
            default the paper's ceil(k (r + V(s'))).
        dtype: complex dtype of the amplitude table.
    """

    name = "qirl"

    def __init__(self, schedule=None, dtype: torch.dtype = torch.complex64):
        self.schedule = schedule if schedule is not None else PaperSchedule()
        self.dtype = dtype

    def __repr__(self) -> str:
        return f"QiRL(schedule={self.schedule!r}, dtype={self.dtype})"

    def init_tables(self, action_mask: torch.Tensor, batch_size: int, value_dtype=torch.float32) -> dict:
        """Uniform amplitudes over A(s) and V = 0: ``action_mask`` bool ``[S, A]`` -> tables ``[B, ...]``.

        States without actions (terminal) get an all-zero row; nothing is ever measured there."""
        amplitudes = uniform_amplitudes(action_mask, self.dtype, allow_empty=True).expand(batch_size, -1, -1).clone()
        values = torch.zeros(batch_size, action_mask.shape[0], dtype=value_dtype, device=action_mask.device)
        return {"amplitudes": amplitudes, "values": values}

    def act(self, tables: dict, hp: Hyperparameters, obs: torch.Tensor, draw: Draw) -> torch.Tensor:
        """Measurement (eq. 7) of each learner's row |qa(obs_b)>: int64 ``[B]``."""
        rows = torch.arange(obs.shape[0], device=obs.device)
        probs = probabilities(tables["amplitudes"][rows, obs])
        return sample_categorical(probs, draw(STREAM_ACTION))

    def action_probabilities(self, tables: dict, obs: torch.Tensor, hp=None) -> torch.Tensor:
        """pi(a | obs) = |alpha_a|^2, real ``[B, A]``."""
        rows = torch.arange(obs.shape[0], device=obs.device)
        return probabilities(tables["amplitudes"][rows, obs])

    def greedy_actions(self, tables: dict, hp=None) -> torch.Tensor:
        """The most probable action of every learner and state, int64 ``[B, S]``."""
        return most_probable_action(tables["amplitudes"])

    def update(self, tables, hp: Hyperparameters, obs, action, reward, next_obs, terminated, active=None) -> dict:
        """Fig. 1 step 2 for every learner, in place: TD(0) on V, then L applications of Q.

        Args: ``obs``, ``action``, ``next_obs`` int64 ``[B]``; ``reward`` ``[B]``; ``terminated``
        bool ``[B]``; ``active`` bool ``[B]`` or None. Inactive learners are left untouched.
        Returns ``{"td_error", "delta_v", "iterations", "prob"}``, each ``[B]``.
        """
        values = tables["values"]
        td_error, delta_v = td0_update_(values, obs, reward, next_obs, terminated, hp.eta, hp.gamma, active)
        next_value = bootstrap_value(values, next_obs, terminated)
        rows = torch.arange(obs.shape[0], device=obs.device)
        before = tables["amplitudes"][rows, obs]
        prob = probabilities(before).gather(-1, action.unsqueeze(-1)).squeeze(-1)
        after, iterations = self.reinforce(before, action, reward, next_value, prob, hp)
        if active is not None:
            after = torch.where(active.unsqueeze(-1), after, before)
            iterations = torch.where(active, iterations, 0)
        tables["amplitudes"][rows, obs] = after
        return {"td_error": td_error, "delta_v": delta_v, "iterations": iterations, "prob": prob}

    def reinforce(self, rows, action, reward, next_value, prob, hp: Hyperparameters):
        """The reinforcement strategy (Sec. III-B): Q^L with L = F(r, V(s')). Returns (rows, L)."""
        iterations = self.schedule(reward, next_value, prob, hp.k)
        return _amplify(rows, action, iterations, hp.phi1, hp.phi2), iterations
