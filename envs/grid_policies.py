"""Hand-written tables over the grid robot's discretised states (not learned): what a memoryless table over a
:class:`~qirl_envs.discretize.RangeDiscretizer`'s states can reach on ``GridWorld`` navigation, the reference rows of
docs/results-navigation.md and the starts of ``examples/grid_navigation.py --init-policy``.

Each is int64 ``[1, S]`` (one table, broadcast over learners): the move (0-7, the compass moves of
``GridWorld``, sector ``j`` = move ``j``) in every state, for a discretiser of the 16 ranges in 8 sectors. The slide
keeper needs 8 bearing sectors and the previous move in the state (``move_column``), the bug follower also the
nearest flag (``nearest_column``).
"""

from __future__ import annotations

import torch

from .discretize import RangeDiscretizer


def bearing_follower(disc: RangeDiscretizer, order=(0, -1, 1, -2, 2, -3, 3, 4)) -> torch.Tensor:
    """A hand-written policy over the learners' own states, int64 ``[1, S]``: move towards the goal's
    bearing sector if that sector reads free, else to the first free sector in ``order`` (offsets
    from the bearing sector; clockwise first), else the bearing sector. Not learned: it shows what
    a memoryless policy over this discretisation can reach."""
    bins, bearing = disc.decode(torch.arange(disc.num_states))
    free = bins == disc.num_bins - 1  # [S, 8]
    bearing = bearing * 8 // disc.bearing_sectors  # the compass move of the bearing sector (8 moves)
    return _free_first(free, bearing, order)[None]


def _free_first(free: torch.Tensor, base: torch.Tensor, order) -> torch.Tensor:
    """Per state, the first move ``(base + o) % 8`` over ``o`` in ``order`` whose sector reads free
    (``free`` bool ``[S, 8]``; ``order`` ints, or int64 ``[S]`` tensors per state), else ``base``."""
    action = base.clone()
    for o in reversed(order):
        k = (base + o) % 8
        action = torch.where(free.gather(1, k[:, None]).squeeze(1), k, action)
    return action


def memory_followers(disc: RangeDiscretizer) -> dict:
    """Hand-written policies that read the previous move (``--last-move``) and the nearest flag
    (``--nearest``), int64 ``[1, S]`` each, over the learners' own states (8 bearing sectors):

    * ``slide keeper`` (needs the move): the bearing sector's move if it reads free; else the
      previous move if it reads free and points within 90 degrees of the bearing (keep sliding
      along the obstacle); else the first free sector next to the bearing (clockwise first).
    * ``bug follower`` (needs both): the slide keeper while the robot is nearer the goal than ever
      before (the flag set); else follow the obstacle: the previous move if free, else the free
      move nearest to it, turning towards the goal's side first (a Bug algorithm's wall following
      with its leave condition).
    Not learned: they show what memoryless tables over these states can reach."""
    out = {}
    if disc.move_column is None or disc.bearing_sectors != 8:
        return out
    S = torch.arange(disc.num_states)
    bins, bearing = disc.decode(S)
    move = disc.decode_move(S) - 1  # -1: none (after a reset)
    free = bins == disc.num_bins - 1
    free_at = lambda k: free.gather(1, (k % 8)[:, None]).squeeze(1)  # noqa: E731
    m = move.clamp_min(0)
    offset = ((m - bearing + 4) % 8) - 4  # the previous move, in sectors from the bearing
    slide = (move >= 0) & free_at(m) & (offset.abs() <= 2)
    keeper = torch.where(free_at(bearing), bearing,
                         torch.where(slide, m, _free_first(free, bearing, (-1, 1, -2, 2, -3, 3, 4))))
    out["slide keeper"] = keeper[None]
    if disc.nearest_column is not None:
        turn = torch.where(offset > 0, -1, 1)  # towards the goal's side of the previous move
        follow = _free_first(free, m, [0 * turn, turn, 2 * turn, 3 * turn, -turn, -2 * turn, -3 * turn, 4 + 0 * turn])
        nearest = disc.decode_nearest(S) == 1
        out["bug follower"] = torch.where(nearest | (move < 0), keeper, follow)[None]
    return out


def hand_written_tables(disc: RangeDiscretizer) -> dict:
    """The hand-written tables over ``disc``'s states, int64 ``[1, S]`` each: the bearing follower, and
    the slide keeper and bug follower where ``disc`` has the move (and the nearest flag)."""
    return {"bearing follower": bearing_follower(disc), **memory_followers(disc)}
