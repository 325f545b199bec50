"""Potential-based shaping on the goal distance, shared by the grid world and the office corridor.

Ng, Harada and Russell (1999): with the potential ``Phi = -c d`` (``d`` the distance from the robot
to its goal: cells on the grid, metres in the corridor) each step's reward gets
``F = gamma_s Phi(s') - Phi(s) = c (d - gamma_s d')``. The potential is kept at terminal states (not
set to 0). ``gamma_s = 1`` (the default) makes ``F`` the distance gained: a loop earns nothing and an
episode's shaping sums to ``c (d_0 - d_T)``; under the learner's discount it is then not exactly
potential-based, so it rewards approaching early. With ``gamma_s`` equal to the learner's gamma it is
Ng et al.'s policy-invariant form (up to the terminal potential, which they set to 0), but a loop
``A -> B -> A`` earns ``c (1 - gamma_s) (d_A + d_B)``, more than its step costs far from the goal, and
the grid's tables learned to collect it (docs/results-navigation.md). ``c = 0`` is the paper's reward.

The envs compute ``d`` in float32 as ``sqrt(dx^2 + dy^2)``, and so does the C nav kernel, which
takes libm's ``sqrtf``; ATen's float32 ``sqrt`` is not always correctly rounded, so the two agree
to about 1e-5, not bit for bit.
"""

from __future__ import annotations

import math

import torch


def check_shaping_params(shaping, shaping_gamma) -> None:
    """Raise ``ValueError`` naming the value unless ``shaping`` is a finite number >= 0 and
    ``shaping_gamma`` a number in (0, 1]."""
    if isinstance(shaping, bool) or not isinstance(shaping, (int, float)) or not (math.isfinite(shaping) and shaping >= 0):
        raise ValueError(f"shaping must be a finite number >= 0, got {shaping!r}")
    if isinstance(shaping_gamma, bool) or not isinstance(shaping_gamma, (int, float)) or not (0 < shaping_gamma <= 1):
        raise ValueError(f"shaping_gamma must lie in (0, 1], got {shaping_gamma!r}")


def check_terminal_signs(shaping: float, shaping_gamma: float, goal_reward: float, collision_reward: float,
                         goal_distance_max: float, step_max: float, diagonal: float, where: str) -> None:
    """The shaping term must not flip a terminal reward's sign: a success stays a positive
    termination and a collision a negative one (``env_runner.reward_is_positive`` counts successes
    by sign).

    At the goal ``d' <= goal_distance_max``, so ``F >= -c gamma_s goal_distance_max``; one step
    moves at most ``step_max``, so ``F <= c (step_max + (1 - gamma_s) diagonal)``. Raises
    ``ValueError`` naming ``shaping``, ``shaping_gamma`` and the bounds when either sign could flip.
    """
    worst_goal = goal_reward - shaping * shaping_gamma * goal_distance_max
    worst_collision = collision_reward + shaping * (step_max + (1 - shaping_gamma) * diagonal)
    if not (worst_goal > 0 and worst_collision < 0):
        raise ValueError(f"shaping {shaping} (shaping_gamma {shaping_gamma}) is too large for {where}: a goal "
                         f"reward could fall to {worst_goal:.3g} and a collision's rise to {worst_collision:.3g}; a "
                         "success must stay a positive termination and a collision a negative one")


def goal_distance(dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
    """``sqrt(dx^2 + dy^2)`` in float32, [B] (the kernel's expression, operation by operation)."""
    dx, dy = dx.to(torch.float32), dy.to(torch.float32)
    return (dx * dx + dy * dy).sqrt()


def shaped_reward(reward: torch.Tensor, shaping: float, shaping_gamma: float, d_old: torch.Tensor,
                  d_new: torch.Tensor) -> torch.Tensor:
    """``reward + c (d - gamma_s d')`` in float32, [B] (the envs call it only when ``c > 0``)."""
    return reward.to(torch.float32) + shaping * (d_old - shaping_gamma * d_new)
