"""Evaluating tabular learners: greedy paths, "settling" on the shortest path, and summary statistics.

Definitions used throughout the docs and examples:

* **greedy path**: from a learner's start state, follow its greedy action in every state (the most
  probable action for QiRL, argmax of the lookahead or of Q for the baselines) through the MDP's
  deterministic successors. Its **length** is the number of transitions up to the first one that
  terminates (in the MDP's state form: that enters a terminal state; in its transition form: whose
  own ``terminated`` flag is set), or -1 if none within ``max_len`` transitions.
* **optimal**: the greedy path's length equals the shortest path length from that start (ties
  between equally short paths all count).
* **settled at episode e**: the greedy path is optimal at every evaluation from the first one made
  during episode e to the end of training (evaluations every ``eval_every`` lockstep steps). A
  learner whose greedy path is not optimal at the last evaluation **never settles** (-1).
* **IQM**: the interquartile mean (mean of the middle 50 %, ``scipy.stats.trim_mean(x, 0.25)``),
  with 95 % percentile-bootstrap confidence intervals; across several tasks (graphs) the bootstrap
  resamples runs within each task (stratified), as rliable does (Agarwal et al., NeurIPS 2021).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


def greedy_path_lengths(successors: torch.Tensor, terminal: torch.Tensor, greedy: torch.Tensor,
                        starts: torch.Tensor, max_len: int) -> torch.Tensor:
    """Lengths of the greedy paths of B learners, vectorised over B (loop over path length only).

    Args:
        successors: int64 ``[S, A]``, the deterministic successor table (``qirl_envs.deterministic_successors``).
        terminal: what terminates: bool ``[S]``, entering a terminal state (``mdp.terminal``, the
            state form), or bool ``[S, A]``, taking that action there
            (``qirl_envs.deterministic_terminated(mdp)``, either form).
        greedy: int64 ``[B, S]``, each learner's greedy action per state.
        starts: int64 ``[B]``.
        max_len: longest path followed.

    Returns:
        int64 ``[B]``: transitions up to the first terminating one, -1 if none within ``max_len``.
    """
    if terminal.shape not in ((successors.shape[0],), tuple(successors.shape)):
        raise ValueError(f"terminal must be bool [S] or [S, A] = {tuple(successors.shape)}, got {tuple(terminal.shape)}")
    per_transition = terminal.ndim == 2
    batch = greedy.shape[0]
    rows = torch.arange(batch, device=greedy.device)
    state = starts.clone()
    length = torch.full((batch,), -1, dtype=torch.int64, device=greedy.device)
    for t in range(1, max_len + 1):
        action = greedy[rows, state].clamp_min(0)
        ends = terminal[state, action] if per_transition else None
        state = successors[state, action]
        ends = terminal[state] if ends is None else ends
        length = torch.where((length < 0) & ends, t, length)
    return length


@dataclass
class SettleTracker:
    """Tracks, per learner, the episode since which its greedy path has stayed optimal.

    Call :meth:`update` after each evaluation with the learners' current episode index ``[B]``
    and whether their greedy path is optimal ``[B]``. ``settled_episode`` is -1 while not optimal.
    """

    settled_episode: torch.Tensor

    @classmethod
    def create(cls, batch_size: int, device=None) -> "SettleTracker":
        return cls(torch.full((batch_size,), -1, dtype=torch.int64, device=device))

    def update(self, episode: torch.Tensor, optimal: torch.Tensor) -> None:
        start_now = optimal & (self.settled_episode < 0)
        self.settled_episode = torch.where(optimal, torch.where(start_now, episode, self.settled_episode), -1)


def iqm(x) -> float:
    """Interquartile mean of a 1-D sample (NaN for an empty sample)."""
    from scipy.stats import trim_mean

    x = np.asarray(x, dtype=np.float64).ravel()
    return float(trim_mean(x, 0.25)) if x.size else float("nan")


def _iqm_along(*samples, axis=-1):
    from scipy.stats import trim_mean

    return trim_mean(np.concatenate(samples, axis=axis), 0.25, axis=axis)


def _percentile_ci(groups: list, statistic, point: float, confidence: float, n_resamples: int,
                   seed: int) -> tuple[float, float, float]:
    """(point, low, high): scipy's percentile bootstrap of ``statistic`` over ``groups`` (each
    resampled separately); the point itself where the pooled sample has no spread."""
    from scipy.stats import bootstrap

    pooled = np.concatenate(groups)
    if pooled.size < 2 or np.all(pooled == pooled[0]):
        return point, point, point
    res = bootstrap(tuple(groups), statistic, vectorized=True, n_resamples=n_resamples,
                    confidence_level=confidence, method="percentile", random_state=np.random.default_rng(seed))
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)


def iqm_ci(samples, confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """IQM and its percentile-bootstrap CI. ``samples``: one 1-D array, or a list of arrays, one
    per task (stratified: each task's runs are resampled separately, then pooled)."""
    groups = [np.asarray(samples, dtype=np.float64).ravel()] if np.ndim(samples[0]) == 0 else \
        [np.asarray(s, dtype=np.float64).ravel() for s in samples]
    return _percentile_ci(groups, _iqm_along, iqm(np.concatenate(groups)), confidence, n_resamples, seed)


def mean_ci(samples, confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Mean of a 1-D sample and its percentile-bootstrap CI (scipy.stats.bootstrap)."""
    x = np.asarray(samples, dtype=np.float64).ravel()
    point = float(x.mean()) if x.size else float("nan")
    return _percentile_ci([x], np.mean, point, confidence, n_resamples, seed)


def proportion_ci(successes: int, total: int, confidence: float = 0.95) -> tuple[float, float, float]:
    """A proportion and its Wilson score interval (``scipy.stats.binomtest(...).proportion_ci``)."""
    from scipy.stats import binomtest

    if total == 0:
        return float("nan"), float("nan"), float("nan")
    ci = binomtest(int(successes), int(total)).proportion_ci(confidence_level=confidence, method="wilson")
    return successes / total, float(ci.low), float(ci.high)
