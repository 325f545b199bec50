"""Seeded random state-transition graphs like the 58-state example of Sec. IV-B (Fig. 2).

The generator places every non-goal state s on a *level* d(s) >= 1, its intended distance to the
goal, and gives it n_s in 1..4 actions (n_s drawn from ``action_size_probs``), each a deterministic
transition to a distinct other state:

- one *progress* action to a state of level d(s) - 1 (the goal has level 0);
- n_s - 1 *detour* actions to states of level d(s) - 1 .. d(s) + max_back.

No edge lowers the level by more than one, so the level of a state is exactly its shortest path
length to the goal, and every state reaches the goal (no trap states). Start states get distinct
levels in ``distance_range`` and at least two actions. A few *isolated* states (not starts, not
the goal) are never the target of an edge from a non-isolated state: no start can reach them.
Detours that go sideways or back (``max_back = 1`` by default) give paths of many lengths while a
uniform random walk still drifts towards the goal (its expected length stays short).

Each candidate graph is checked (:func:`chain_graph_violations`); a graph that breaks a property is
rejected and the next one drawn from the same stream. Only ``numpy.random.Generator.random`` is
used (choices and shuffles are written on top of it), so a seed gives the same graph on every
platform.

Rewards follow Sec. IV-B: -1 per transition, +100 (instead of -1) on entering the goal.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import torch

from .tabular import TabularMDP, mdp_from_edges

#: Default action-set size distribution P(n_s = 1), ..., P(n_s = 4).
ACTION_SIZE_PROBS = (0.12, 0.38, 0.30, 0.20)


def random_chain_edges(
    num_states: int = 58,
    seed: int = 0,
    starts=(0, 14, 18, 23),
    goal: int = 37,
    *,
    start_distances=None,
    distance_range: tuple[int, int] = (6, 15),
    action_size_probs=ACTION_SIZE_PROBS,
    num_isolated: int | None = None,
    max_back: int = 1,
    max_tries: int = 1000,
) -> list[tuple[int, int, int]]:
    """The edge list ``[(source, action, target), ...]`` of :func:`random_chain_graph` (same arguments)."""
    S = int(num_states)
    starts = tuple(int(s) for s in starts)
    goal = int(goal)
    if not starts or len(set(starts)) != len(starts):
        raise ValueError(f"starts must be distinct state indices, got {starts}")
    for s in (*starts, goal):
        if not 0 <= s < S:
            raise ValueError(f"state {s} (a start or the goal) outside [0, {S})")
    if goal in starts:
        raise ValueError(f"the goal {goal} must not be a start state {starts}")
    probs = np.asarray(action_size_probs, dtype=np.float64)
    if probs.shape != (4,) or (probs < 0).any() or not math.isclose(probs.sum(), 1.0, abs_tol=1e-9):
        raise ValueError(f"action_size_probs must be 4 non-negative numbers summing to 1, got {action_size_probs}")
    lo, hi = distance_range
    if start_distances is not None:
        start_distances = tuple(int(d) for d in start_distances)
        if len(start_distances) != len(starts) or min(start_distances) < 1:
            raise ValueError(f"start_distances must be one positive int per start, got {start_distances}")
    elif not 1 <= lo <= hi or hi - lo + 1 < len(starts):
        raise ValueError(f"distance_range {distance_range} cannot hold {len(starts)} distinct lengths >= 1")
    if num_isolated is None:
        num_isolated = max(1, S // 10)
    if max_back < 0:
        raise ValueError(f"max_back must be >= 0, got {max_back}")

    rng = np.random.default_rng(seed)
    for _ in range(int(max_tries)):
        edges = _draw(rng, S, starts, goal, start_distances, (lo, hi), probs, int(num_isolated), int(max_back))
        if edges is not None and not chain_graph_violations(S, edges, starts, goal, distance_range=(lo, hi) if start_distances is None else None):
            return edges
    raise RuntimeError(f"no graph with the required properties in {max_tries} tries (seed {seed}); relax the constraints")


def random_chain_graph(
    num_states: int = 58,
    seed: int = 0,
    starts=(0, 14, 18, 23),
    goal: int = 37,
    *,
    step_reward: float = -1.0,
    goal_reward: float = 100.0,
    device=None,
    dtype: torch.dtype = torch.float32,
    **kwargs,
) -> TabularMDP:
    """A seeded random graph with the properties of the Sec. IV-B example, as a deterministic MDP.

    Properties (checked for every returned graph, see :func:`chain_graph_violations`): action-set
    sizes in 1..4, at most 20% of the non-goal states with one action and at least a third with
    3 or 4, every size present; goal terminal without actions; every start reaches the goal, with
    distinct shortest path lengths inside ``distance_range``; every state reaches the goal; each
    start leaves some states unreachable; from each start the goal is reached by walks of at least
    three different lengths within shortest + 4. Same arguments, same graph.

    Args:
        num_states, starts, goal: S, the start states and the goal (0-based indices).
        seed: seeds ``numpy.random.default_rng``.
        step_reward, goal_reward: -1 per transition, +100 on entering the goal (replacing the -1).
        kwargs: ``start_distances``, ``distance_range``, ``action_size_probs``, ``num_isolated``,
            ``max_back``, ``max_tries`` (see the module docstring).

    Returns:
        a :class:`TabularMDP` with K = 1 and A = 4 (A = the largest action set).
    """
    edges = random_chain_edges(num_states, seed, starts, goal, **kwargs)
    return chain_mdp_from_edges(num_states, edges, goal, step_reward, goal_reward, device=device, dtype=dtype)


def chain_mdp_from_edges(num_states, edges, goal, step_reward=-1.0, goal_reward=100.0, *, device=None, dtype=torch.float32):
    """The MDP of a state-transition graph with the Sec. IV-B rewards (-1, +100 on entering ``goal``)."""
    return mdp_from_edges(
        num_states,
        edges,
        terminal=[goal],
        reward_fn=lambda s, a, t: goal_reward if t == goal else step_reward,
        device=device,
        dtype=dtype,
    )


def chain_graph_violations(num_states: int, edges, starts, goal: int, distance_range=(6, 15), extra_lengths: int = 4) -> list[str]:
    """The properties of :func:`random_chain_graph` that ``edges`` break (empty list: none).

    ``distance_range=None`` skips the range check of the start distances (they must still be
    distinct). Plain Python graph code, independent of the tensor functions.
    """
    S = num_states
    succ: dict[int, list[int]] = {s: [] for s in range(S)}
    for s, a, t in sorted(edges):
        succ[s].append(t)
    problems = []
    sizes = [len(succ[s]) for s in range(S) if s != goal]
    if succ[goal]:
        problems.append(f"the goal {goal} has actions")
    if any(not 1 <= n <= 4 for n in sizes):
        problems.append("an action-set size outside 1..4")
    if sum(n == 1 for n in sizes) > 0.2 * len(sizes):
        problems.append("more than 20% of the states have a single action")
    if sum(n >= 3 for n in sizes) < len(sizes) / 3:
        problems.append("fewer than a third of the states have 3 or 4 actions")
    if set(sizes) != {1, 2, 3, 4}:
        problems.append(f"action-set sizes {sorted(set(sizes))} do not cover 1..4")
    for s in range(S):
        if len(set(succ[s])) != len(succ[s]) or s in succ[s]:
            problems.append(f"state {s} has repeated targets or a self-loop")
    # distance to the goal by BFS on reversed edges
    pred: dict[int, list[int]] = {s: [] for s in range(S)}
    for s in range(S):
        for t in succ[s]:
            pred[t].append(s)
    dist = {goal: 0}
    queue = deque([goal])
    while queue:
        t = queue.popleft()
        for s in pred[t]:
            if s not in dist and s != goal:
                dist[s] = dist[t] + 1
                queue.append(s)
    if len(dist) != S:
        problems.append(f"states {sorted(set(range(S)) - set(dist))} cannot reach the goal")
    lengths = [dist.get(s, -1) for s in starts]
    if len(set(lengths)) != len(lengths):
        problems.append(f"start distances {lengths} are not distinct")
    if distance_range is not None and not all(distance_range[0] <= d <= distance_range[1] for d in lengths):
        problems.append(f"start distances {lengths} outside {distance_range}")
    for s0 in starts:
        seen, queue = {s0}, deque([s0])
        while queue:
            s = queue.popleft()
            if s == goal:
                continue
            for t in succ[s]:
                if t not in seen:
                    seen.add(t)
                    queue.append(t)
        if len(seen) == S:
            problems.append(f"every state is reachable from start {s0}")
        if len(succ[s0]) < 2:
            problems.append(f"start {s0} has a single action")
        if s0 in dist:
            hit = _first_passage_lengths(succ, s0, goal, dist[s0] + extra_lengths)
            if len(hit) < 3:
                problems.append(f"from start {s0} the goal is reached with only the lengths {sorted(hit)} up to shortest + {extra_lengths}")
    return problems


def _first_passage_lengths(succ, start, goal, max_len) -> set[int]:
    """Lengths n <= max_len of walks start -> goal that enter the goal first at step n."""
    frontier, found = {start}, set()
    for n in range(1, max_len + 1):
        frontier = {t for s in frontier for t in succ[s]}
        if goal in frontier:
            found.add(n)
            frontier.discard(goal)
    return found


def _draw(rng, S, starts, goal, start_distances, distance_range, probs, num_isolated, max_back):
    """One candidate edge list, or None if the level structure cannot be built."""
    others = [s for s in range(S) if s != goal and s not in starts]
    _shuffle(rng, others)
    isolated, main = others[:num_isolated], others[num_isolated:]
    if start_distances is None:
        lo, hi = distance_range
        pool = list(range(lo, hi + 1))
        _shuffle(rng, pool)
        start_distances = pool[: len(starts)]
    L = max(start_distances)
    if len(main) < L:
        return None
    level = {goal: 0}
    level.update(zip(starts, start_distances))
    for i, s in enumerate(main):  # one state per level 1..L, the rest spread over 1..L+1
        level[s] = i + 1 if i < L else 1 + _below(rng, L + 1)
    for s in isolated:
        level[s] = 1 + _below(rng, L + 1)
    reachable_side = set(main) | set(starts) | {goal}  # targets allowed from non-isolated states
    cdf = np.cumsum(probs)
    edges = []
    for s in range(S):
        if s == goal:
            continue
        n = 1 + int(np.searchsorted(cdf, rng.random() * cdf[-1], side="right"))
        n = min(n, 4)
        if s in starts:
            n = max(n, 2)
        allowed = reachable_side if s in reachable_side else set(range(S))
        d = level[s]
        down = sorted(t for t in allowed if level[t] == d - 1 and t != s)
        if not down:
            return None
        targets = [down[_below(rng, len(down))]]
        side = sorted(t for t in allowed if d - 1 <= level[t] <= d + max_back and t != s and t != targets[0] and t != goal)
        _shuffle(rng, side)
        targets += side[: n - 1]
        _shuffle(rng, targets)
        edges += [(s, a, t) for a, t in enumerate(targets)]
    return edges


def _below(rng, n: int) -> int:
    """A uniform integer in [0, n) from one ``rng.random()`` draw."""
    return min(int(rng.random() * n), n - 1)


def _shuffle(rng, items: list) -> None:
    """Fisher-Yates shuffle in place, driven by ``rng.random()`` only."""
    for i in range(len(items) - 1, 0, -1):
        j = _below(rng, i + 1)
        items[i], items[j] = items[j], items[i]
