r"""Amplification schedules: how many times to apply Q, L = F(r, V) (Sec. III-B).

A schedule is a callable ``schedule(reward, next_value, prob, k) -> iterations`` on tensors of
shape ``[B]``: ``reward`` r, ``next_value`` V(s') (0 at a terminal state), ``prob`` the chosen
action's probability g *before* the update, ``k`` the per-learner coefficient. It returns int64
``[B]``, L >= 0. Schedules compose: :class:`GroverCap` and :class:`MaxClamp` wrap another schedule.

The arithmetic runs in float64 and rounds with a tolerance of 1e-6 (float32 inputs carry relative errors of 6e-8), because the paper's formula
sits exactly on integers: 0.07 * 100 is 7.000000000000001 in float64, whose ceiling is 8.
"""

from __future__ import annotations

import math

import torch

#: Round-off allowance when rounding real-valued counts to integers.
ROUNDING_TOLERANCE = 1e-6

#: Iteration count used where no finite count is defined (g = 0 in the Grover cap).
UNBOUNDED = 2**31 - 1


def _evidence(reward: torch.Tensor, next_value: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    return k.to(torch.float64) * (reward.to(torch.float64) + next_value.to(torch.float64))


class PaperSchedule:
    """L = ceil(k (r + V(s'))), negative values amplify nothing (Dong et al. 2012, Sec. III-B; k = 0.01).

    ``ceil`` is taken with a tolerance: values within 1e-6 above an integer round down to it.
    """

    def __call__(self, reward, next_value, prob, k) -> torch.Tensor:
        x = _evidence(reward, next_value, k)
        return torch.ceil(x - ROUNDING_TOLERANCE).clamp_min(0).to(torch.int64)

    def __repr__(self) -> str:
        return "PaperSchedule()"


class TruncatedSchedule:
    """L = int(k (r + V(s'))), truncated toward zero, negative values give 0.

    The integer variant used by Dong et al.'s earlier QRL (IEEE Trans. SMC-B 38(5), 2008), where
    the count is ``int(k (r + V(s')))``; values within 1e-6 below an integer round up to it (0.01 in float32 times 100 is 0.99999998).
    """

    def __call__(self, reward, next_value, prob, k) -> torch.Tensor:
        x = _evidence(reward, next_value, k)
        return torch.floor(x + ROUNDING_TOLERANCE).clamp_min(0).to(torch.int64)

    def __repr__(self) -> str:
        return "TruncatedSchedule()"


def optimal_grover_iterations(prob: torch.Tensor) -> torch.Tensor:
    r"""The Grover count int(pi/(4 theta) - 1/2), sin^2 theta = g, computed robustly.

    The count that brings g closest to 1 at phi = pi without over-rotating (Dong et al. 2008 cap).
    For g = 1/4 (four uniform actions) the float value of pi/(4 theta) - 1/2 is 0.9999999999999998:
    a plain ``int()`` gives 0, so the count is floored after adding a 1e-6 tolerance. g = 0 gives
    :data:`UNBOUNDED`; g = 1 gives 0. ``prob`` real ``[...]``; returns int64 ``[...]``.
    """
    g = prob.to(torch.float64).clamp(0, 1)
    theta = torch.asin(g.sqrt())
    count = math.pi / (4 * torch.where(theta > 0, theta, 1.0)) - 0.5
    count = torch.floor(count + ROUNDING_TOLERANCE).clamp(0, UNBOUNDED)
    return torch.where(theta > 0, count, float(UNBOUNDED)).to(torch.int64)


class GroverCap:
    """min(inner(...), int(pi/(4 theta) - 1/2)): never rotate past the optimum (Dong et al. 2008)."""

    def __init__(self, inner):
        self.inner = inner

    def __call__(self, reward, next_value, prob, k) -> torch.Tensor:
        return torch.minimum(self.inner(reward, next_value, prob, k), optimal_grover_iterations(prob))

    def __repr__(self) -> str:
        return f"GroverCap({self.inner!r})"


class MaxClamp:
    """min(inner(...), max_iterations): a hard bound on L."""

    def __init__(self, inner, max_iterations: int):
        if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 0:
            raise ValueError(f"max_iterations must be an int >= 0, got {max_iterations!r}")
        self.inner = inner
        self.max_iterations = max_iterations

    def __call__(self, reward, next_value, prob, k) -> torch.Tensor:
        return self.inner(reward, next_value, prob, k).clamp_max(self.max_iterations)

    def __repr__(self) -> str:
        return f"MaxClamp({self.inner!r}, {self.max_iterations})"
