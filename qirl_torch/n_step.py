"""n-step returns for tabular learners on envs: the readable rule (``EnvRunner(n_step=n)``) that the
navigation kernel (``nav_pending_update`` in ``backends/nav_kernel.c``, ``NavRunner(n_step=n)``) is
tested against.

One-step TD (eq. 13, and Watkins' Q-learning) bootstraps after every step. Where the discretised
state aliases places that need different moves (a POMDP), the successor's value mixes those places,
and the update of a good move can read a bad successor value. An n-step update bootstraps only n
steps later (Sutton and Barto, 2018, Sec. 7.1; Monte-Carlo returns as n reaches the episode length):

    G_t = r_t + gamma r_(t+1) + ... + gamma^(n-1) r_(t+n-1),
    Q(s_t, a_t) <- Q(s_t, a_t) + eta (G_t + gamma^n max_a' Q(s_(t+n), a') - Q(s_t, a_t)),

(Q-learning's target with an n-step return, uncorrected for off-policy actions, as in "n-step
Q-learning" of Mnih et al., 2016.) At the end of an episode the pending transitions are updated with
the rewards to its end: no bootstrap after a termination, a bootstrap from the last state after a
truncation (truncation is not termination, as everywhere in this library). For the QiRL learners
with a Q table (:class:`~qirl_torch.judged.JudgedQiRL`) the amplitude step of state s_t follows its Q
step, at time t + n: the amplitudes still choose every action (eq. 7) at once.

Per learner (robot) the pending transitions of its episode, oldest first:

* ``state``, ``action`` int64 ``[B, n]``, ``reward`` float32 ``[B, n]``; ``count`` int64 ``[B]``,
  in ``[0, n)`` between steps.

Arithmetic, shared with the kernel: returns in float64 by Horner's rule from the newest reward
(G_k = r_k + gamma G_(k+1)), rounded to float32; discounts gamma^i as repeated float64 products,
rounded to the table's dtype by the update.
"""

from __future__ import annotations

import torch

#: the longest n the navigation kernel's fixed buffers take (nav_kernel.c, NAV_MAX_N_STEP)
MAX_N_STEP = 256


def check_n_step(n_step, tables: dict, algorithm) -> int:
    """``n_step`` as an int in [1, MAX_N_STEP], and n > 1 only for a learner whose ``tables`` hold a
    Q table (QLearning, JudgedQiRL): ``ValueError`` naming the value or the algorithm otherwise."""
    if isinstance(n_step, bool) or not isinstance(n_step, int) or not 1 <= n_step <= MAX_N_STEP:
        raise ValueError(f"n_step must be an int in [1, {MAX_N_STEP}], got {n_step!r}")
    if n_step > 1 and "q" not in tables:
        raise ValueError(f"n_step > 1 needs a learner with a Q table (QLearning, JudgedQiRL), got {algorithm!r}")
    return n_step


def empty_pending(batch_size: int, n_step: int, device=None) -> dict[str, torch.Tensor]:
    """No pending transitions: ``state``, ``action`` ``[B, n]`` int64, ``reward`` ``[B, n]`` float32,
    ``count`` ``[B]`` int64 (zeros)."""
    i64 = dict(dtype=torch.int64, device=device)
    return {"state": torch.zeros(batch_size, n_step, **i64), "action": torch.zeros(batch_size, n_step, **i64),
            "reward": torch.zeros(batch_size, n_step, dtype=torch.float32, device=device),
            "count": torch.zeros(batch_size, **i64)}


def n_step_updates(pending: dict, state, action, reward, terminated, truncated, active, gamma) -> list[dict]:
    """Add this step's transitions to ``pending`` (in place) and return the updates they make due,
    in the order to apply them: a list of dicts, the k-th holding each learner's k-th update of this
    step (oldest pending transition first), with ``state``, ``action`` int64 ``[B]``, ``reward``
    (the n-step return) float32 ``[B]``, ``discount`` float64 ``[B]`` (gamma^m, m the steps to the
    bootstrap state, which is this step's next state) and ``active`` bool ``[B]`` (the learners that
    make a k-th update). Then ``pending`` holds what is still pending.

    ``state``, ``action`` int64 ``[B]``; ``reward`` ``[B]``; ``terminated``, ``truncated``, ``active``
    bool ``[B]`` (inactive learners add nothing and update nothing); ``gamma`` float64 ``[B]``."""
    n = pending["state"].shape[1]
    rows = torch.arange(state.shape[0], device=state.device)
    m = pending["count"]
    if bool((active & ((m < 0) | (m >= n))).any()):
        raise ValueError(f"pending counts must lie in [0, {n}), got {m.tolist()}")
    slot = m.clamp(0, n - 1)
    for key, value in (("state", state), ("action", action), ("reward", reward.to(torch.float32))):
        t = pending[key]
        t[rows, slot] = torch.where(active, value, t[rows, slot])
    m = m + active.to(torch.int64)  # pending after the push
    ended = terminated | truncated
    gamma = gamma.to(torch.float64)
    ret = torch.zeros(state.shape[0], n + 1, dtype=torch.float64, device=state.device)
    for k in reversed(range(n)):  # Horner from the newest: G_k = r_k + gamma G_(k+1)
        ret[:, k] = torch.where(k < m, pending["reward"][:, k].to(torch.float64) + gamma * ret[:, k + 1], 0.0)
    powers = [torch.ones_like(gamma)]  # gamma^i by repeated products
    for _ in range(n):
        powers.append(powers[-1] * gamma)
    powers = torch.stack(powers, 1)  # [B, n + 1]
    due = active & (ended | (m == n))
    updates = []
    for k in range(n):
        make = due & (k < m) & (ended | (k == 0))
        if not bool(make.any()):
            break
        updates.append({"state": pending["state"][:, k].clone(), "action": pending["action"][:, k].clone(),
                        "reward": ret[:, k].to(torch.float32), "active": make,
                        "discount": powers[rows, (m - k).clamp(0, n)]})
    shift = due & ~ended  # the oldest left: the rest move down one place
    for key in ("state", "action", "reward"):
        t = pending[key]
        t.copy_(torch.where(shift[:, None], torch.cat([t[:, 1:], t[:, -1:]], 1), t))
    pending["count"].copy_(torch.where(active & ended, 0, torch.where(shift, m - 1, m)))
    return updates


__all__ = ["MAX_N_STEP", "check_n_step", "empty_pending", "n_step_updates"]
