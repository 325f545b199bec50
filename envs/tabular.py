"""Batched tabular MDPs as plain tensors, and their step function.

A finite MDP with S states and at most A actions per state. Each (state, action) pair has K outcomes
(K = 1 for a deterministic MDP), each with a probability, a successor and a reward; the transition
model is data, as in Gymnasium's toy_text ``P[s][a] = [(p, s', r, terminated)]``.

Shapes: ``next_state`` int64 ``[S, A, K]``, ``probs`` float ``[S, A, K]`` (rows of valid actions sum
to 1), ``reward`` float ``[S, A, K]``, ``action_mask`` bool ``[S, A]`` (A(s) of the paper),
``terminal`` bool ``[S]``. Entering a terminal state terminates the episode; nothing steps from one.
"""

from __future__ import annotations

import math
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


# ----------------------------------------------------------------------------------------------
# Validation
# ----------------------------------------------------------------------------------------------

#: Rows of ``probs`` on valid actions must satisfy | sum_k p - 1 | <= PROB_TOLERANCE[dtype].
PROB_TOLERANCE = {torch.float16: 1e-2, torch.bfloat16: 1e-2, torch.float32: 1e-5, torch.float64: 1e-10}

_FIELDS = ("next_state", "probs", "reward", "action_mask", "terminal")


def validate_mdp(mdp: TabularMDP) -> TabularMDP:
    """Check every invariant of the layout in the module docstring; return ``mdp`` unchanged.

    Raises ``TypeError`` (not a TabularMDP, a field not a tensor, wrong dtype) or ``ValueError``
    (shapes, devices, successor indices outside ``[0, S)``, NaN/inf in ``probs`` or ``reward``,
    negative probabilities, a valid action whose outcome probabilities do not sum to 1 within
    :data:`PROB_TOLERANCE`, a non-terminal state without any valid action). Each message names
    the field and the offending value and index. Entries of masked actions are only checked for
    range (successors) and finiteness. Syncs with the device (calls ``.item()``).
    """
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
    for name in _FIELDS:
        value = getattr(mdp, name)
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"mdp.{name} must be a torch.Tensor, got {type(value).__name__}")
    if mdp.next_state.dtype != torch.int64:
        raise TypeError(f"mdp.next_state must be int64, got dtype {mdp.next_state.dtype}")
    for name in ("probs", "reward"):
        dtype = getattr(mdp, name).dtype
        if not dtype.is_floating_point:
            raise TypeError(f"mdp.{name} must be a real floating dtype, got dtype {dtype}")
    for name in ("action_mask", "terminal"):
        dtype = getattr(mdp, name).dtype
        if dtype != torch.bool:
            raise TypeError(f"mdp.{name} must be bool, got dtype {dtype}")
    devices = {name: getattr(mdp, name).device for name in _FIELDS}
    for name, dev in devices.items():
        if dev != devices["next_state"]:
            raise ValueError(f"mdp.{name} is on {dev} but mdp.next_state is on {devices['next_state']}")

    ns = mdp.next_state
    if ns.ndim != 3 or min(ns.shape) < 1:
        raise ValueError(f"mdp.next_state must have shape [S, A, K] with S, A, K >= 1, got {tuple(ns.shape)}")
    S, A, K = ns.shape
    expected = {"probs": (S, A, K), "reward": (S, A, K), "action_mask": (S, A), "terminal": (S,)}
    for name, shape in expected.items():
        got = tuple(getattr(mdp, name).shape)
        if got != shape:
            raise ValueError(f"mdp.{name} must have shape {shape} (from next_state [S, A, K]), got {got}")

    bad = (ns < 0) | (ns >= S)
    if bad.any():
        idx = _first(bad)
        raise ValueError(f"mdp.next_state must lie in [0, {S}), got {ns[idx].item()} at (state, action, outcome) {idx}")
    for name in ("probs", "reward"):
        x = getattr(mdp, name)
        bad = ~torch.isfinite(x)
        if bad.any():
            idx = _first(bad)
            raise ValueError(f"mdp.{name} contains a non-finite value {x[idx].item()} at (state, action, outcome) {idx}")
    p = mdp.probs
    bad = p < 0
    if bad.any():
        idx = _first(bad)
        raise ValueError(f"mdp.probs must be >= 0, got {p[idx].item()} at (state, action, outcome) {idx}")
    tol = PROB_TOLERANCE[p.dtype]
    err = (p.to(torch.float64).sum(-1) - 1).abs()
    bad = mdp.action_mask & (err > tol)
    if bad.any():
        idx = _first(bad)
        raise ValueError(
            f"mdp.probs of a valid action must sum to 1 (within {tol}); (state, action) {idx} sums to "
            f"{p[idx].to(torch.float64).sum().item():.10g}"
        )
    stuck = ~mdp.terminal & ~mdp.action_mask.any(-1)
    if stuck.any():
        s = int(stuck.nonzero()[0])
        raise ValueError(f"state {s} is not terminal but has no valid action (mdp.action_mask[{s}] is all False)")
    return mdp


def _first(mask: torch.Tensor) -> tuple[int, ...]:
    return tuple(int(i) for i in mask.nonzero()[0])


# ----------------------------------------------------------------------------------------------
# Constructors
# ----------------------------------------------------------------------------------------------


def mdp_from_edges(
    num_states: int,
    edges,
    terminal,
    rewards=None,
    reward_fn=None,
    *,
    num_actions: int | None = None,
    device=None,
    dtype: torch.dtype = torch.float32,
) -> TabularMDP:
    """A deterministic MDP (K = 1) from a directed graph with labelled edges.

    Args:
        num_states: S.
        edges: ``(source, action, target)`` triples (an iterable, or an int tensor ``[E, 3]``).
            The actions of each state must be exactly ``0 .. n_s - 1`` (contiguous, no repeats),
            so that ``action_mask[s] = [True] * n_s + [False] * (A - n_s)`` is the paper's A(s).
        terminal: the terminal states, as an iterable of indices or a bool tensor ``[S]``.
        rewards: one reward per edge (length E), or
        reward_fn: ``reward_fn(source, action, target) -> float``; give exactly one of the two.
        num_actions: A (default: the largest action set).
        device, dtype: of the result (``dtype`` for ``probs`` and ``reward``).

    Masked entries get ``next_state = s``, ``probs = 0``, ``reward = 0``. The result is checked
    with :func:`validate_mdp`.
    """
    if (rewards is None) == (reward_fn is None):
        raise ValueError("give exactly one of rewards (one per edge) or reward_fn(source, action, target)")
    if isinstance(edges, torch.Tensor):
        if edges.ndim != 2 or edges.shape[-1] != 3 or edges.is_floating_point() or edges.is_complex():
            raise ValueError(f"edges must be an integer tensor [E, 3], got {tuple(edges.shape)} {edges.dtype}")
        edge_list = [tuple(int(v) for v in row) for row in edges.tolist()]
    else:
        edge_list = []
        for i, e in enumerate(edges):
            if len(e) != 3:
                raise ValueError(f"edge {i} must be (source, action, target), got {e!r}")
            if any(isinstance(v, float) or isinstance(v, bool) for v in e) or not all(_is_int(v) for v in e):
                raise TypeError(f"edge {i} must hold integers (source, action, target), got {e!r}")
            edge_list.append(tuple(int(v) for v in e))
    if rewards is not None:
        rewards = [float(r) for r in (rewards.tolist() if isinstance(rewards, torch.Tensor) else rewards)]
        if len(rewards) != len(edge_list):
            raise ValueError(f"rewards must have one value per edge ({len(edge_list)}), got {len(rewards)}")
    S = int(num_states)
    if S < 1:
        raise ValueError(f"num_states must be >= 1, got {num_states}")
    actions_of: dict[int, dict[int, int]] = {}
    for i, (s, a, t) in enumerate(edge_list):
        for name, v in (("source", s), ("target", t)):
            if not 0 <= v < S:
                raise ValueError(f"edge {i} {edge_list[i]}: {name} {v} outside [0, {S})")
        if a < 0:
            raise ValueError(f"edge {i} {edge_list[i]}: action {a} is negative")
        if a in actions_of.setdefault(s, {}):
            raise ValueError(f"edge {i} {edge_list[i]}: state {s} already has action {a} (edge {actions_of[s][a]})")
        actions_of[s][a] = i
    for s, acts in actions_of.items():
        if sorted(acts) != list(range(len(acts))):
            raise ValueError(f"the actions of state {s} must be 0..{len(acts) - 1} (contiguous), got {sorted(acts)}")
    widest = max((len(a) for a in actions_of.values()), default=1)
    A = widest if num_actions is None else int(num_actions)
    if A < widest:
        raise ValueError(f"num_actions = {num_actions} is smaller than the largest action set ({widest})")
    term = _terminal_mask(terminal, S)

    next_state = torch.arange(S, dtype=torch.int64).view(S, 1, 1).repeat(1, A, 1)
    probs = torch.zeros(S, A, 1, dtype=torch.float64)
    reward = torch.zeros(S, A, 1, dtype=torch.float64)
    mask = torch.zeros(S, A, dtype=torch.bool)
    for i, (s, a, t) in enumerate(edge_list):
        next_state[s, a, 0] = t
        probs[s, a, 0] = 1.0
        reward[s, a, 0] = rewards[i] if rewards is not None else float(reward_fn(s, a, t))
        mask[s, a] = True
    mdp = TabularMDP(next_state, probs.to(dtype), reward.to(dtype), mask, term)
    return validate_mdp(mdp.to(device) if device is not None else mdp)


def mdp_from_gymnasium(P, num_states: int, num_actions: int, *, device=None, dtype=torch.float32) -> TabularMDP:
    """Convert a Gymnasium toy_text transition model ``P[s][a] = [(p, s', r, terminated), ...]``.

    Outcomes with the same ``(s', r, terminated)`` are merged and their probabilities added
    (FrozenLake lists the same successor several times); K is the largest number of distinct
    outcomes of a pair, shorter lists are padded with zero-probability copies of their first
    outcome. Zero-probability entries of ``P`` are dropped. A state is terminal when some
    transition with p > 0 into it has ``terminated=True`` (CliffWalking's goal is not absorbing in
    ``P``, only entering it terminates); a state entered both with and without termination is an
    error, since here ``terminated = terminal[s']``. Actions missing from ``P[s]`` are masked.
    """
    S, A = int(num_states), int(num_actions)
    outcomes: dict[tuple[int, int], list[list]] = {}
    entered: dict[int, set[bool]] = {}
    for s in range(S):
        if s not in P:
            raise ValueError(f"P has no entry for state {s} (num_states = {S})")
        for a, transitions in P[s].items():
            a = int(a)
            if not 0 <= a < A:
                raise ValueError(f"P[{s}] has action {a} outside [0, {A})")
            merged: dict[tuple, list] = {}
            for j, tr in enumerate(transitions):
                if len(tr) != 4:
                    raise ValueError(f"P[{s}][{a}][{j}] must be (p, next_state, reward, terminated), got {tr!r}")
                p, t, r, done = float(tr[0]), int(tr[1]), float(tr[2]), bool(tr[3])
                if not 0 <= t < S:
                    raise ValueError(f"P[{s}][{a}][{j}] has next_state {t} outside [0, {S})")
                if not p > 0:
                    if p < 0 or p != p:
                        raise ValueError(f"P[{s}][{a}][{j}] has probability {p}")
                    continue
                entered.setdefault(t, set()).add(done)
                key = (t, r, done)
                if key in merged:
                    merged[key][0] += p
                else:
                    merged[key] = [p, t, r]
            if not merged:
                raise ValueError(f"P[{s}][{a}] has no outcome with positive probability")
            outcomes[(s, a)] = list(merged.values())
    for t, flags in entered.items():
        if len(flags) > 1:
            raise ValueError(f"state {t} is entered both with terminated=True and terminated=False in P")
    K = max(len(v) for v in outcomes.values())
    next_state = torch.arange(S, dtype=torch.int64).view(S, 1, 1).repeat(1, A, K)
    probs = torch.zeros(S, A, K, dtype=torch.float64)
    reward = torch.zeros(S, A, K, dtype=torch.float64)
    mask = torch.zeros(S, A, dtype=torch.bool)
    for (s, a), outs in outcomes.items():
        mask[s, a] = True
        next_state[s, a, :] = outs[0][1]
        reward[s, a, :] = outs[0][2]
        for k, (p, t, r) in enumerate(outs):
            probs[s, a, k], next_state[s, a, k], reward[s, a, k] = p, t, r
    terminal = torch.tensor([True in entered.get(s, ()) for s in range(S)], dtype=torch.bool)
    mdp = TabularMDP(next_state, probs.to(dtype), reward.to(dtype), mask, terminal)
    return validate_mdp(mdp.to(device) if device is not None else mdp)


def _is_int(v) -> bool:
    try:
        return int(v) == v
    except (TypeError, ValueError):
        return False


def _terminal_mask(terminal, S: int) -> torch.Tensor:
    if isinstance(terminal, torch.Tensor) and terminal.dtype == torch.bool:
        if tuple(terminal.shape) != (S,):
            raise ValueError(f"terminal as a bool mask must have shape ({S},), got {tuple(terminal.shape)}")
        return terminal.cpu().clone()
    items = terminal.tolist() if isinstance(terminal, torch.Tensor) else list(terminal)
    if items and all(isinstance(t, bool) for t in items):
        raise TypeError(f"terminal must be state indices or a bool tensor [{S}], got a list of bools")
    idx = [int(t) for t in items]
    mask = torch.zeros(S, dtype=torch.bool)
    for t in idx:
        if not 0 <= t < S:
            raise ValueError(f"terminal state {t} outside [0, {S})")
        mask[t] = True
    return mask


# ----------------------------------------------------------------------------------------------
# Planning and graph queries (ground truth for tests and baselines)
# ----------------------------------------------------------------------------------------------


def value_iteration(mdp: TabularMDP, gamma: float, tol: float = 1e-10, max_iters: int = 100_000):
    """Optimal values by value iteration (Bellman optimality; the V* of Proposition 2, Sec. IV-A).

    ``Q(s, a) = sum_k p_k (r_k + gamma V(s'_k))`` on valid actions, ``-inf`` on masked ones;
    ``V(s) = max_a Q(s, a)`` for non-terminal s and ``V(s) = 0`` for terminal s (nothing steps
    from a terminal state, so its valid actions get ``Q = 0``). Iterates in float64 until
    ``max |V_new - V| <= tol``; raises ``RuntimeError`` after ``max_iters`` sweeps.

    Returns:
        ``(V float64 [S], Q float64 [S, A])`` on the MDP's device.
    """
    if not 0 < gamma <= 1:
        raise ValueError(f"gamma must lie in (0, 1], got {gamma}")
    ns, p, r = mdp.next_state, mdp.probs.to(torch.float64), mdp.reward.to(torch.float64)
    V = torch.zeros(mdp.num_states, dtype=torch.float64, device=mdp.device)
    neg_inf = torch.tensor(-math.inf, dtype=torch.float64, device=mdp.device)
    for _ in range(int(max_iters)):
        Q = (p * (r + gamma * V[ns])).sum(-1)
        Q = torch.where(mdp.terminal.unsqueeze(-1), 0.0, Q)
        Q = torch.where(mdp.action_mask, Q, neg_inf)
        V_new = torch.where(mdp.terminal, 0.0, Q.amax(-1))
        delta = (V_new - V).abs().max().item()
        V = V_new
        if delta <= tol:
            return V, Q
    raise RuntimeError(f"value_iteration did not converge in {max_iters} sweeps (last change {delta:.3g} > tol {tol:g})")


def greedy_policy(Q: torch.Tensor) -> torch.Tensor:
    """``argmax_a Q[s, a]`` (int64 ``[S]``; ties go to the lowest action; -1 where every entry is -inf)."""
    if not isinstance(Q, torch.Tensor) or Q.ndim != 2:
        raise ValueError(f"Q must be a tensor [S, A], got {getattr(Q, 'shape', type(Q).__name__)}")
    best = Q.argmax(-1)
    return torch.where(torch.isneginf(Q).all(-1), -1, best)


def deterministic_successors(mdp: TabularMDP) -> torch.Tensor:
    """The successor of each (state, action) of a deterministic MDP: int64 ``[S, A]``, -1 where masked.

    An MDP with K > 1 counts as deterministic when every valid pair has exactly one outcome with
    positive probability; otherwise ``ValueError``.
    """
    positive = mdp.probs > 0
    n_pos = positive.sum(-1)
    bad = mdp.action_mask & (n_pos != 1)
    if bad.any():
        idx = _first(bad)
        raise ValueError(
            f"the MDP is stochastic: (state, action) {idx} has {int(n_pos[idx])} outcomes with positive "
            "probability; shortest paths are defined here for deterministic MDPs only"
        )
    outcome = positive.to(torch.int64).argmax(-1, keepdim=True)
    succ = mdp.next_state.gather(-1, outcome).squeeze(-1)
    return torch.where(mdp.action_mask, succ, -1)


def shortest_path_lengths(mdp: TabularMDP, starts=None) -> torch.Tensor:
    """Fewest transitions from each start to any terminal state (deterministic MDPs only).

    Breadth-first search backwards from the terminal states, one level per sweep
    (``d(s) = 1 + min_{a in A(s)} d(succ(s, a))``, ``d(terminal) = 0``). Stochastic MDPs raise
    ``ValueError`` (see :func:`deterministic_successors`).

    Args:
        starts: int, sequence of ints or int64 tensor ``[N]``; ``None`` for every state.

    Returns:
        int64 ``[N]`` (``[S]`` when ``starts`` is None, a 0-d tensor for an int): the lengths,
        -1 where no terminal state is reachable.
    """
    succ = deterministic_successors(mdp)
    S = mdp.num_states
    inf = S + 1
    d = torch.where(mdp.terminal, 0, inf).to(torch.int64)
    valid = succ >= 0
    for _ in range(S):
        via = torch.where(valid, d[succ.clamp_min(0)] + 1, inf).amin(-1)
        new = torch.where(mdp.terminal, 0, torch.minimum(d, via.clamp_max(inf)))
        if torch.equal(new, d):
            break
        d = new
    d = torch.where(d >= inf, -1, d)
    if starts is None:
        return d
    return d[_as_index(starts, S, "starts", mdp.device)]


def greedy_path(mdp: TabularMDP, action_per_state: torch.Tensor, start: int, max_len: int):
    """Follow a deterministic policy from ``start`` for at most ``max_len`` transitions.

    Args:
        action_per_state: int64 ``[S]``, the action taken in each state (e.g. :func:`greedy_policy`).

    Returns:
        ``(states int64 [n + 1], reached bool)``: the visited states, start included, and whether
        the walk ended in a terminal state. Raises ``ValueError`` if the walk meets a state whose
        action is not valid there. Deterministic MDPs only.
    """
    succ = deterministic_successors(mdp).cpu()
    acts = action_per_state.cpu().tolist()
    if len(acts) != mdp.num_states:
        raise ValueError(f"action_per_state must have shape [{mdp.num_states}], got {tuple(action_per_state.shape)}")
    terminal = mdp.terminal.cpu().tolist()
    s = int(start)
    if not 0 <= s < mdp.num_states:
        raise ValueError(f"start must lie in [0, {mdp.num_states}), got {start}")
    states = [s]
    while not terminal[s] and len(states) <= max_len:
        a = acts[s]
        if not 0 <= a < mdp.num_actions or succ[s, a] < 0:
            raise ValueError(f"action_per_state[{s}] = {a} is not a valid action of state {s}")
        s = int(succ[s, a])
        states.append(s)
    return torch.tensor(states, dtype=torch.int64, device=mdp.device), bool(terminal[s])


def reachable_states(mdp: TabularMDP, start) -> torch.Tensor:
    """States reachable from ``start`` (an int or several) through valid actions and outcomes with p > 0.

    Nothing is expanded from a terminal state. Returns bool ``[S]`` (the starts included).
    """
    S = mdp.num_states
    edge = mdp.action_mask.unsqueeze(-1) & (mdp.probs > 0) & ~mdp.terminal.view(S, 1, 1)  # [S, A, K]
    src = torch.arange(S, device=mdp.device).view(S, 1, 1).expand_as(edge)[edge]
    dst = mdp.next_state[edge]
    seen = torch.zeros(S, dtype=torch.bool, device=mdp.device)
    seen[_as_index(start, S, "start", mdp.device)] = True
    while True:
        new = seen.clone()
        new[dst[seen[src]]] = True
        if torch.equal(new, seen):
            return seen
        seen = new


def _as_index(x, S: int, name: str, device) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(x)
    if t.is_floating_point() or t.is_complex() or t.dtype == torch.bool:
        raise TypeError(f"{name} must hold integer state indices, got dtype {t.dtype}")
    t = t.to(device=device, dtype=torch.int64)
    if t.numel() and (int(t.min()) < 0 or int(t.max()) >= S):
        bad = int(t.min()) if int(t.min()) < 0 else int(t.max())
        raise ValueError(f"{name} must lie in [0, {S}), got {bad}")
    return t
