"""Batched studies on deterministic tabular MDPs: train B learners and track their greedy paths.

``run_study`` trains one algorithm for every learner of a :class:`Hyperparameters` batch (seeds x
learning rates x start states in one run), evaluates every learner's greedy path every
``eval_every`` lockstep steps, and returns per-learner records plus the quantities the docs report
(definitions in :mod:`qirl_torch.evaluation`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from .evaluation import SettleTracker, greedy_path_lengths
from .hyperparameters import Hyperparameters
from .learner import TabularLearner


@dataclass
class StudyResult:
    """Per-learner outcome of :func:`run_study` (B learners, E episodes).

    steps, returns, success: ``[B, E]``; shortest: ``[B]`` shortest path length from each start;
    final_length: ``[B]`` greedy path length after training (-1: goal not reached);
    final_optimal: ``[B]`` bool; settled_episode: ``[B]`` (-1: never settled);
    optimal_by_episode: ``[B, len(episode_grid)]`` bool, whether the greedy path was optimal at
    the last evaluation made at or before each episode of ``episode_grid``; seconds: wall time.
    """

    steps: torch.Tensor
    returns: torch.Tensor
    success: torch.Tensor
    shortest: torch.Tensor
    final_length: torch.Tensor
    final_optimal: torch.Tensor
    settled_episode: torch.Tensor
    episode_grid: torch.Tensor
    optimal_by_episode: torch.Tensor
    total_steps: int
    seconds: float


def run_study(mdp, algorithm, hp: Hyperparameters, num_episodes: int, max_episode_steps: int = 1000,
              eval_every: int = 200, episode_grid=None, **learner_kwargs) -> StudyResult:
    """Train ``algorithm`` for the B learners of ``hp`` on the deterministic ``mdp`` and evaluate.

    ``episode_grid``: episodes at which ``optimal_by_episode`` is reported (default 20 points).
    """
    from qirl_envs import deterministic_successors, deterministic_terminated, shortest_path_lengths

    t0 = time.perf_counter()
    learner = TabularLearner(mdp, algorithm, hp, num_episodes, max_episode_steps, **learner_kwargs)
    successors = deterministic_successors(mdp)
    ends = deterministic_terminated(mdp) if mdp.per_transition else mdp.terminal  # what ends a greedy path
    starts = learner.hp.start_state
    unique = torch.unique(starts)
    table = dict(zip(unique.tolist(), shortest_path_lengths(mdp, unique.tolist()).tolist()))
    shortest = torch.tensor([table[s] for s in starts.tolist()], device=starts.device)
    max_len = max(2 * int(shortest.max()), int(shortest.max()) + 10)
    if episode_grid is None:
        episode_grid = torch.linspace(0, num_episodes, 21).round().long()[1:] - 1
    episode_grid = torch.as_tensor(episode_grid, dtype=torch.int64, device=starts.device)
    optimal_by_episode = torch.zeros(hp.batch_size, episode_grid.numel(), dtype=torch.bool, device=starts.device)
    tracker = SettleTracker.create(hp.batch_size, starts.device)

    def evaluate():
        lengths = greedy_path_lengths(successors, ends, learner.greedy_actions(), starts, max_len)
        optimal = lengths == shortest
        episode = learner.state["episode"].clamp_max(num_episodes - 1)
        tracker.update(episode, optimal)
        reached = episode.unsqueeze(-1) <= episode_grid  # this snapshot is the latest for later grid points
        optimal_by_episode.copy_(torch.where(reached, optimal.unsqueeze(-1), optimal_by_episode))
        return lengths, optimal

    while True:
        learner.run(max_steps=eval_every)
        lengths, optimal = evaluate()
        if bool(learner.state["finished"].all()):
            break
    res = learner.result()
    return StudyResult(steps=res.steps, returns=res.returns, success=res.success, shortest=shortest,
                       final_length=lengths, final_optimal=optimal, settled_episode=tracker.settled_episode,
                       episode_grid=episode_grid, optimal_by_episode=optimal_by_episode,
                       total_steps=res.total_steps, seconds=time.perf_counter() - t0)
