"""Batched tabular MDPs as plain tensors, and their step function.

A finite MDP with S states and at most A actions per state. Each (state, action) pair has K outcomes
(K = 1 for a deterministic MDP), each with a probability, a successor and a reward; the transition
model is data, as in Gymnasium's toy_text ``P[s][a] = [(p, s', r, terminated)]``.

Shapes: ``next_state`` int64 ``[S, A, K]``, ``probs`` float ``[S, A, K]`` (rows of valid actions sum
to 1), ``reward`` float ``[S, A, K]``, ``action_mask`` bool ``[S, A]`` (A(s) of the paper),
``terminal`` bool ``[S]``, ``terminated`` bool ``[S, A, K]`` or None.

Termination comes in two forms; :meth:`TabularMDP.transition_terminated` gives ``[S, A, K]`` in both,
and it is what every consumer uses (the learners' reset and their V(s') / Q(s', .) bootstrap, which
is zeroed on a terminating transition; value iteration and policy evaluation; the TorchRL env's
``terminated``; the reachability checks, which stop only at terminating transitions):

* **state form** (``terminated`` is None, the default): entering a terminal state terminates the
  episode, ``terminated[s, a, k] = terminal[next_state[s, a, k]]``. Every MDP built by
  :func:`mdp_from_edges`, and by :func:`mdp_from_gymnasium` where each state is entered either
  always or never with ``terminated=True``.
* **transition form** (``terminated`` given): termination is a property of the outcome, as in
  Gymnasium's ``P``: the same state may be entered by one transition that terminates and by
  another that does not (Taxi: the drop-off at the destination terminates; driving into the same
  state with the passenger already there does not).

In both forms ``terminal[s]`` means **nothing steps from s**: s is never a start state nor a
learner's current state, it needs no valid action, and every transition into it terminates
(:func:`validate_mdp` refuses a valid, positive-probability outcome into a terminal state with
``terminated`` False). In the transition form a state entered both ways is not terminal. Success
(``goal_states`` of the learners) is per transition: the transition terminated and entered a goal
state (default goal: :meth:`TabularMDP.terminating_states`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class TabularMDP:
    """A finite MDP (see the module docstring for the tensor layout and the two termination forms).

    ``terminated`` bool ``[S, A, K]`` (default None: the state form, where a transition terminates
    iff it enters a ``terminal`` state)."""

    next_state: torch.Tensor
    probs: torch.Tensor
    reward: torch.Tensor
    action_mask: torch.Tensor
    terminal: torch.Tensor
    terminated: torch.Tensor | None = None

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

    @property
    def per_transition(self) -> bool:
        """Whether termination is given per transition (``terminated`` is not None)."""
        return self.terminated is not None

    def transition_terminated(self) -> torch.Tensor:
        """Whether each outcome terminates the episode, bool ``[S, A, K]``: ``terminated``, or in the
        state form ``terminal[next_state]`` (a new tensor)."""
        return self.terminal[self.next_state] if self.terminated is None else self.terminated

    def terminating_states(self) -> torch.Tensor:
        """The states where an episode can end by termination, bool ``[S]``: ``terminal`` and every
        state entered by a terminating outcome (valid action, p > 0). The learners' default
        ``goal_states``; equal to ``terminal`` in the state form."""
        if self.terminated is None:
            return self.terminal
        live = self.terminated & self.action_mask.unsqueeze(-1) & (self.probs > 0)
        out = self.terminal.clone()
        out[self.next_state[live]] = True
        return out

    def to(self, device) -> "TabularMDP":
        fields = [getattr(self, f).to(device) for f in ("next_state", "probs", "reward", "action_mask", "terminal")]
        return TabularMDP(*fields, terminated=None if self.terminated is None else self.terminated.to(device))


def step(mdp: TabularMDP, state: torch.Tensor, action: torch.Tensor, u: torch.Tensor | None = None):
    """One transition for a batch of (state, action) pairs. No checks (hot path).

    Args:
        mdp: the MDP.
        state, action: int64 ``[B]``.
        u: uniforms in [0, 1) ``[B]`` that pick the outcome (inverse CDF over K); ignored when
            the MDP is deterministic.

    Returns:
        ``(next_state int64 [B], reward float [B], terminated bool [B])``; ``terminated`` is the
        outcome's (:meth:`TabularMDP.transition_terminated`), in the state form
        ``terminal[next_state]``.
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
    if mdp.terminated is None:
        return next_state, reward, mdp.terminal[next_state]
    return next_state, reward, mdp.terminated[state, action, outcome]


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
    :data:`PROB_TOLERANCE`, a non-terminal state without any valid action; in the transition form
    ``terminated`` not bool ``[S, A, K]`` on the MDP's device, or a valid outcome of positive
    probability that enters a terminal state without terminating). Each message names the field
    and the offending value and index. Entries of masked actions (and of zero-probability
    outcomes, for ``terminated``) are only checked for range (successors) and finiteness. Syncs
    with the device (calls ``.item()``).
    """
    if not isinstance(mdp, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
    for name in _FIELDS:
        value = getattr(mdp, name)
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"mdp.{name} must be a torch.Tensor, got {type(value).__name__}")
    if mdp.terminated is not None and not isinstance(mdp.terminated, torch.Tensor):
        raise TypeError(f"mdp.terminated must be None or a torch.Tensor, got {type(mdp.terminated).__name__}")
    fields = _FIELDS + (() if mdp.terminated is None else ("terminated",))
    if mdp.next_state.dtype != torch.int64:
        raise TypeError(f"mdp.next_state must be int64, got dtype {mdp.next_state.dtype}")
    for name in ("probs", "reward"):
        dtype = getattr(mdp, name).dtype
        if not dtype.is_floating_point:
            raise TypeError(f"mdp.{name} must be a real floating dtype, got dtype {dtype}")
    for name in ("action_mask", "terminal") + fields[len(_FIELDS):]:
        dtype = getattr(mdp, name).dtype
        if dtype != torch.bool:
            raise TypeError(f"mdp.{name} must be bool, got dtype {dtype}")
    devices = {name: getattr(mdp, name).device for name in fields}
    for name, dev in devices.items():
        if dev != devices["next_state"]:
            raise ValueError(f"mdp.{name} is on {dev} but mdp.next_state is on {devices['next_state']}")

    ns = mdp.next_state
    if ns.ndim != 3 or min(ns.shape) < 1:
        raise ValueError(f"mdp.next_state must have shape [S, A, K] with S, A, K >= 1, got {tuple(ns.shape)}")
    S, A, K = ns.shape
    expected = {"probs": (S, A, K), "reward": (S, A, K), "action_mask": (S, A), "terminal": (S,), "terminated": (S, A, K)}
    for name in fields[1:]:
        shape, got = expected[name], tuple(getattr(mdp, name).shape)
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
    if mdp.terminated is not None:  # every live entry into a terminal state terminates (nothing steps from one)
        bad = mdp.action_mask.unsqueeze(-1) & (p > 0) & mdp.terminal[ns] & ~mdp.terminated
        if bad.any():
            idx = _first(bad)
            raise ValueError(
                f"mdp.terminated{list(idx)} is False but that outcome (p = {p[idx].item():.6g}) enters the terminal "
                f"state {ns[idx].item()}, from which nothing steps; set it True or make state {ns[idx].item()} "
                "non-terminal"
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
    outcome. Zero-probability entries of ``P`` are dropped. Actions missing from ``P[s]`` are masked.

    Termination (module docstring): when every state is entered either only with
    ``terminated=True`` or only with ``terminated=False`` (transitions with p > 0), the result is
    in the state form, ``terminal`` = the states entered terminally (CliffWalking's goal is not
    absorbing in ``P``, only entering it terminates; FrozenLake's holes and goal). When some state
    is entered both ways (Taxi-v4: the drop-off terminates, driving within the delivered states
    does not), the result is in the transition form: ``terminated [S, A, K]`` is P's flag of each
    outcome, and ``terminal`` marks the states entered only terminally (for Taxi none).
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
                    merged[key] = [p, t, r, done]
            if not merged:
                raise ValueError(f"P[{s}][{a}] has no outcome with positive probability")
            outcomes[(s, a)] = list(merged.values())
    per_transition = any(len(flags) > 1 for flags in entered.values())
    K = max(len(v) for v in outcomes.values())
    next_state = torch.arange(S, dtype=torch.int64).view(S, 1, 1).repeat(1, A, K)
    probs = torch.zeros(S, A, K, dtype=torch.float64)
    reward = torch.zeros(S, A, K, dtype=torch.float64)
    terminated = torch.zeros(S, A, K, dtype=torch.bool)
    mask = torch.zeros(S, A, dtype=torch.bool)
    for (s, a), outs in outcomes.items():
        mask[s, a] = True
        next_state[s, a, :] = outs[0][1]
        reward[s, a, :] = outs[0][2]
        terminated[s, a, :] = outs[0][3]
        for k, (p, t, r, done) in enumerate(outs):
            probs[s, a, k], next_state[s, a, k], reward[s, a, k], terminated[s, a, k] = p, t, r, done
    terminal = torch.tensor([entered.get(s) == {True} for s in range(S)], dtype=torch.bool)
    mdp = TabularMDP(next_state, probs.to(dtype), reward.to(dtype), mask, terminal,
                     terminated=terminated if per_transition else None)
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

    ``Q(s, a) = sum_k p_k (r_k + gamma (1 - terminated_k) V(s'_k))`` on valid actions (the bootstrap
    is dropped on a terminating outcome, :meth:`TabularMDP.transition_terminated`), ``-inf`` on
    masked ones; ``V(s) = max_a Q(s, a)`` for non-terminal s and ``V(s) = 0`` for terminal s
    (nothing steps from a terminal state, so its valid actions get ``Q = 0``). Iterates in float64
    until ``max |V_new - V| <= tol``; raises ``RuntimeError`` after ``max_iters`` sweeps.

    Returns:
        ``(V float64 [S], Q float64 [S, A])`` on the MDP's device.
    """
    if not 0 < gamma <= 1:
        raise ValueError(f"gamma must lie in (0, 1], got {gamma}")
    ns, p, r = mdp.next_state, mdp.probs.to(torch.float64), mdp.reward.to(torch.float64)
    done = mdp.transition_terminated()
    V = torch.zeros(mdp.num_states, dtype=torch.float64, device=mdp.device)
    neg_inf = torch.tensor(-math.inf, dtype=torch.float64, device=mdp.device)
    for _ in range(int(max_iters)):
        Q = (p * (r + gamma * torch.where(done, 0.0, V[ns]))).sum(-1)
        Q = torch.where(mdp.terminal.unsqueeze(-1), 0.0, Q)
        Q = torch.where(mdp.action_mask, Q, neg_inf)
        V_new = torch.where(mdp.terminal, 0.0, Q.amax(-1))
        delta = (V_new - V).abs().max().item()
        V = V_new
        if delta <= tol:
            return V, Q
    raise RuntimeError(f"value_iteration did not converge in {max_iters} sweeps (last change {delta:.3g} > tol {tol:g})")


def evaluate_policy(mdp: TabularMDP, policy: torch.Tensor, gamma: float) -> torch.Tensor:
    """The exact value of deterministic policies: ``V_pi(s) = E[sum_t gamma^t r_t]`` until termination.

    Solves ``(I - gamma P_pi) V = r_pi`` in float64 for each policy (``torch.linalg.solve``), with
    ``r_pi(s) = sum_k p_k r_k`` and ``P_pi(s, s') = sum_k p_k (1 - terminated_k) [s'_k = s']`` at
    ``a = policy[s]``: a terminating outcome contributes its reward and nothing after it. Terminal
    states have ``V = 0``. With ``gamma = 1`` the value is defined only where the policy terminates
    with probability 1; states from which it may run forever get ``nan`` (the others are exact).

    Args:
        mdp: the MDP (either termination form).
        policy: int64 ``[S]`` or ``[B, S]``, the action taken in each state (e.g.
            :func:`greedy_policy` of ``value_iteration``'s Q, or a learner's ``greedy_actions()``);
            it must be a valid action in every non-terminal state (terminal states' entries are
            ignored, -1 allowed there).
        gamma: discount in (0, 1].

    Returns:
        float64 ``[S]`` or ``[B, S]`` (as ``policy``) on the MDP's device.
    """
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0 < gamma <= 1:
        raise ValueError(f"gamma must be a number in (0, 1], got {gamma!r}")
    S, A = mdp.num_states, mdp.num_actions
    if not isinstance(policy, torch.Tensor) or policy.is_floating_point() or policy.is_complex() or policy.dtype == torch.bool:
        raise TypeError(f"policy must be an integer tensor [S] or [B, S], got {getattr(policy, 'dtype', type(policy).__name__)}")
    if policy.ndim not in (1, 2) or policy.shape[-1] != S:
        raise ValueError(f"policy must have shape [{S}] or [B, {S}], got {tuple(policy.shape)}")
    pol = policy.to(device=mdp.device, dtype=torch.int64).reshape(-1, S)  # [B, S]
    live = ~mdp.terminal
    valid = (pol >= 0) & (pol < A)
    valid = valid & mdp.action_mask[torch.arange(S, device=mdp.device), pol.clamp(0, A - 1)]
    bad = live & ~valid
    if bad.any():
        b, s = (int(i) for i in bad.nonzero()[0])
        raise ValueError(f"policy[{b}, {s}] = {int(pol[b, s])} is not a valid action of the non-terminal state {s}"
                         if policy.ndim == 2 else
                         f"policy[{s}] = {int(pol[b, s])} is not a valid action of the non-terminal state {s}")
    a = torch.where(live, pol, 0).clamp(0, A - 1)
    rows = torch.arange(S, device=mdp.device)
    p = mdp.probs.to(torch.float64)[rows, a]  # [B, S, K]
    r_pi = (p * mdp.reward.to(torch.float64)[rows, a]).sum(-1)  # [B, S]
    done = mdp.transition_terminated()[rows, a]  # [B, S, K]
    cont = torch.where(done, 0.0, p) * live.unsqueeze(-1)
    r_pi = torch.where(live, r_pi, 0.0)
    nxt = mdp.next_state[rows, a]  # [B, S, K]
    exits = (done & (p > 0)).any(-1) | ~live  # [B, S]: terminates with positive probability, or terminal
    out = torch.empty(pol.shape, dtype=torch.float64, device=mdp.device)
    eye = torch.eye(S, dtype=torch.float64, device=mdp.device)
    # One 2-D solve per policy: batched torch.linalg.solve on MKL with more than one thread fails
    # here ("Intel oneMKL ERROR: Parameter 6 was incorrect on entry to DLASWP", torch 2.13).
    for b in range(pol.shape[0]):
        P = torch.zeros(S, S, dtype=torch.float64, device=mdp.device)
        P.scatter_add_(1, nxt[b], cont[b])  # P[s, s'] = sum_k p_k (1 - terminated_k) [s'_k = s']
        rhs = r_pi[b]
        forever = torch.zeros(S, dtype=torch.bool, device=mdp.device)
        if gamma == 1:
            forever = _never_terminates(P > 0, exits[b])
            P = torch.where(forever.unsqueeze(-1), 0.0, P)  # identity rows: solved apart, then nan
            rhs = torch.where(forever, 0.0, rhs)
        V = torch.linalg.solve(eye - gamma * P, rhs)
        out[b] = torch.where(forever, math.nan, V)
    return out.reshape(policy.shape)


def _never_terminates(edge: torch.Tensor, exits: torch.Tensor) -> torch.Tensor:
    """States from which a Markov chain may run forever: bool ``[S]``, from ``edge`` bool ``[S, S]``
    (a non-terminating step s -> s' of positive probability) and ``exits`` bool ``[S]`` (s
    terminates with positive probability, or is terminal). A state terminates with probability 1
    iff every state it can reach can reach an exit; the others may run forever."""
    reach_exit = exits.clone()
    while True:  # states that can reach an exit
        new = reach_exit | (edge & reach_exit).any(-1)
        if torch.equal(new, reach_exit):
            break
        reach_exit = new
    forever = ~reach_exit
    while True:  # ... and those that can reach such a state
        new = forever | (edge & forever).any(-1)
        if torch.equal(new, forever):
            return forever
        forever = new


def greedy_policy(Q: torch.Tensor) -> torch.Tensor:
    """``argmax_a Q[s, a]`` (int64 ``[S]``; ties go to the lowest action; -1 where every entry is -inf)."""
    if not isinstance(Q, torch.Tensor) or Q.ndim != 2:
        raise ValueError(f"Q must be a tensor [S, A], got {getattr(Q, 'shape', type(Q).__name__)}")
    best = Q.argmax(-1)
    return torch.where(torch.isneginf(Q).all(-1), -1, best)


def _single_outcome(mdp: TabularMDP) -> torch.Tensor:
    """The index of the one positive-probability outcome of each pair, int64 ``[S, A, 1]``
    (deterministic MDPs; ``ValueError`` for a valid pair with several)."""
    positive = mdp.probs > 0
    n_pos = positive.sum(-1)
    bad = mdp.action_mask & (n_pos != 1)
    if bad.any():
        idx = _first(bad)
        raise ValueError(
            f"the MDP is stochastic: (state, action) {idx} has {int(n_pos[idx])} outcomes with positive "
            "probability; shortest paths are defined here for deterministic MDPs only"
        )
    return positive.to(torch.int64).argmax(-1, keepdim=True)


def deterministic_successors(mdp: TabularMDP) -> torch.Tensor:
    """The successor of each (state, action) of a deterministic MDP: int64 ``[S, A]``, -1 where masked.

    An MDP with K > 1 counts as deterministic when every valid pair has exactly one outcome with
    positive probability; otherwise ``ValueError``.
    """
    succ = mdp.next_state.gather(-1, _single_outcome(mdp)).squeeze(-1)
    return torch.where(mdp.action_mask, succ, -1)


def deterministic_terminated(mdp: TabularMDP) -> torch.Tensor:
    """Whether each (state, action) of a deterministic MDP terminates: bool ``[S, A]``, False where
    masked (:meth:`TabularMDP.transition_terminated` at the one outcome of positive probability;
    ``terminal[deterministic_successors]`` in the state form). ``ValueError`` if stochastic."""
    done = mdp.transition_terminated().gather(-1, _single_outcome(mdp)).squeeze(-1)
    return mdp.action_mask & done


def shortest_path_lengths(mdp: TabularMDP, starts=None) -> torch.Tensor:
    """Fewest transitions from each start to the end of an episode by termination (deterministic MDPs only).

    Backward breadth-first search, one level per sweep: ``d(s) = 0`` for terminal s, else
    ``d(s) = min_{a in A(s)} (1 if (s, a) terminates else 1 + d(succ(s, a)))``; in the state form,
    where a transition terminates iff it enters a terminal state, this is the distance to the
    nearest terminal state. Stochastic MDPs raise ``ValueError`` (see :func:`deterministic_successors`).

    Args:
        starts: int, sequence of ints or int64 tensor ``[N]``; ``None`` for every state.

    Returns:
        int64 ``[N]`` (``[S]`` when ``starts`` is None, a 0-d tensor for an int): the lengths,
        -1 where no termination is reachable.
    """
    succ = deterministic_successors(mdp)
    done = deterministic_terminated(mdp)
    S = mdp.num_states
    inf = S + 1
    d = torch.where(mdp.terminal, 0, inf).to(torch.int64)
    valid = succ >= 0
    for _ in range(S):
        after = torch.where(done, 0, d[succ.clamp_min(0)])
        via = torch.where(valid, after + 1, inf).amin(-1)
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
        the walk ended by termination (a terminating transition, or a terminal start). Raises
        ``ValueError`` if the walk meets a state whose action is not valid there. Deterministic
        MDPs only.
    """
    succ = deterministic_successors(mdp).cpu()
    done = deterministic_terminated(mdp).cpu()
    acts = action_per_state.cpu().tolist()
    if len(acts) != mdp.num_states:
        raise ValueError(f"action_per_state must have shape [{mdp.num_states}], got {tuple(action_per_state.shape)}")
    terminal = mdp.terminal.cpu().tolist()
    s = int(start)
    if not 0 <= s < mdp.num_states:
        raise ValueError(f"start must lie in [0, {mdp.num_states}), got {start}")
    states = [s]
    ended = terminal[s]
    while not ended and len(states) <= max_len:
        a = acts[s]
        if not 0 <= a < mdp.num_actions or succ[s, a] < 0:
            raise ValueError(f"action_per_state[{s}] = {a} is not a valid action of state {s}")
        ended = bool(done[s, a])
        s = int(succ[s, a])
        states.append(s)
    return torch.tensor(states, dtype=torch.int64, device=mdp.device), bool(ended)


def reachable_states(mdp: TabularMDP, start) -> torch.Tensor:
    """States reachable from ``start`` (an int or several) through valid actions and outcomes with p > 0.

    A state entered by a terminating outcome is reached, but the walk goes on from it only if it
    is also entered without termination (or is a start); nothing is expanded from a terminal
    state. Returns bool ``[S]`` (the starts included).
    """
    S = mdp.num_states
    edge = mdp.action_mask.unsqueeze(-1) & (mdp.probs > 0) & ~mdp.terminal.view(S, 1, 1)  # [S, A, K]
    src = torch.arange(S, device=mdp.device).view(S, 1, 1).expand_as(edge)[edge]
    dst = mdp.next_state[edge]
    ends = mdp.transition_terminated()[edge]
    seen = torch.zeros(S, dtype=torch.bool, device=mdp.device)
    seen[_as_index(start, S, "start", mdp.device)] = True
    live = seen.clone()  # the states a learner can be in: the starts and those entered without termination
    while True:
        from_live = live[src]
        new_seen, new_live = seen.clone(), live.clone()
        new_seen[dst[from_live]] = True
        new_live[dst[from_live & ~ends]] = True
        if torch.equal(new_seen, seen) and torch.equal(new_live, live):
            return seen
        seen, live = new_seen, new_live


def _as_index(x, S: int, name: str, device) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(x)
    if t.is_floating_point() or t.is_complex() or t.dtype == torch.bool:
        raise TypeError(f"{name} must hold integer state indices, got dtype {t.dtype}")
    t = t.to(device=device, dtype=torch.int64)
    if t.numel() and (int(t.min()) < 0 or int(t.max()) >= S):
        bad = int(t.min()) if int(t.min()) < 0 else int(t.max())
        raise ValueError(f"{name} must lie in [0, {S}), got {bad}")
    return t
