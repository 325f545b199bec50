"""Readable reference implementations the vectorised code is checked against.

* :func:`dense_q` / :func:`dense_amplify`: Q(U, chi, phi1, phi2) of eqs. (8)-(10) as an A x A complex
  matrix, and its L-th power applied to the row.
* :func:`loop_learner`: one learner of Fig. 1 (or a baseline) as a plain per-step Python loop over
  Python floats and lists, using the dense operator. It draws its uniforms from the same
  counter-based streams as the batched learner, so the two must agree step for step. Termination
  is read per outcome (``terminated[s][a][k]``: the MDP's ``terminated`` in the transition form,
  ``terminal[s'_k]`` in the state form).
* :func:`pending_updates_loop`: the n-step updates of one robot (qirl_torch.n_step) on a Python list.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from qirl_torch import rng


def dense_q(phi_row: np.ndarray, action: int, phi1: float, phi2: float) -> np.ndarray:
    """Q = -(I - (1 - e^{i phi1}) |Phi><Phi|)(I - (1 - e^{i phi2}) |a><a|), eqs. (8)-(10)."""
    a_dim = phi_row.shape[0]
    eye = np.eye(a_dim, dtype=np.complex128)
    phi = phi_row.astype(np.complex128) / np.linalg.norm(phi_row)
    p1 = eye - (1 - np.exp(1j * phi1)) * np.outer(phi, phi.conj())
    good = np.zeros((a_dim, a_dim), dtype=np.complex128)
    good[action, action] = 1
    p2 = eye - (1 - np.exp(1j * phi2)) * good
    return -p1 @ p2


def dense_amplify(row, action: int, iterations: int, phi1: float = math.pi, phi2: float = math.pi) -> np.ndarray:
    """Q^L applied to one amplitude row (U|1> = the row before the update, also for L > 1)."""
    row = np.asarray(row, dtype=np.complex128)
    q = dense_q(row, action, phi1, phi2)
    out = np.linalg.matrix_power(q, iterations) @ (row / np.linalg.norm(row))
    return out / np.linalg.norm(out)


def _u(key, counter) -> float:
    return float(rng.uniform(key, counter)[0])


def _sample(probs, u) -> int:
    total = sum(probs)
    acc = 0.0
    last = max(i for i, p in enumerate(probs) if p > 0)
    for i, p in enumerate(probs):
        acc += p
        if p > 0 and u * total < acc:
            return i
    return last


def loop_learner(mdp, algorithm: str, hp: dict, num_episodes: int, max_episode_steps: int, schedule=None,
                 reinforce=None, goal=None, with_success: bool = False):
    """One learner, plain Python. ``algorithm`` in {"qirl", "td_epsilon_greedy", "q_epsilon_greedy",
    "td_boltzmann", "q_boltzmann"}; ``hp`` a dict of Python scalars (eta, gamma, k, phi1, phi2,
    epsilon, temperature, start_state, seed). QiRL amplifies by ``dense_amplify`` with
    L = ``schedule(r, V(s'), g, k)``, or, given ``reinforce(row, a, r, V(s'), g) -> row`` (complex128
    numpy ``[A]``), by that. Returns (steps, returns, amplitudes, values, q), and with
    ``with_success`` the per-episode success list too (terminated into a ``goal`` state, a list of
    bools ``[S]``; default: every termination)."""
    S, A = mdp.num_states, mdp.num_actions
    nxt = mdp.next_state.tolist()
    probs_k = mdp.probs.double().tolist()
    rew = mdp.reward.double().tolist()
    mask = mdp.action_mask.tolist()
    terminal = mdp.terminal.tolist()
    if mdp.terminated is None:
        ends = [[[terminal[s2] for s2 in nxt[s][a]] for a in range(A)] for s in range(S)]
    else:
        ends = mdp.terminated.tolist()
    goal = [True] * S if goal is None else list(goal)
    seed = torch.tensor([hp["seed"]], dtype=torch.int64)
    keys = {s: rng.stream_key(seed, s) for s in (1, 2, 3, 4)}
    amps = []
    for s in range(S):
        n = sum(mask[s])
        amps.append(np.array([1 / math.sqrt(n) if mask[s][a] else 0.0 for a in range(A)], dtype=np.complex128))
    V = [0.0] * S
    Q = [[0.0] * A for _ in range(S)]
    steps, returns, successes = [], [], []
    counter = 0
    gamma = hp["gamma"]

    def lookahead(s):
        out = []
        for a in range(A):
            out.append(sum(p * (r + gamma * (0.0 if done else V[s2]))
                           for p, s2, r, done in zip(probs_k[s][a], nxt[s][a], rew[s][a], ends[s][a])))
        return out

    def choose(qs, s, u_explore, u_action, selection):
        valid = [a for a in range(A) if mask[s][a]]
        if selection == "boltzmann":
            m = max(qs[a] for a in valid)
            w = [math.exp((qs[a] - m) / hp["temperature"]) if mask[s][a] else 0.0 for a in range(A)]
            return _sample(w, u_explore)
        if u_explore < hp["epsilon"]:
            return _sample([1.0 if mask[s][a] else 0.0 for a in range(A)], u_action)
        best = max(qs[a] for a in valid)
        return _sample([1.0 if mask[s][a] and qs[a] >= best else 0.0 for a in range(A)], u_action)

    for _ in range(num_episodes):
        s = hp["start_state"]
        t, ret, success = 0, 0.0, False
        while True:
            u_act, u_tr = _u(keys[1], counter), _u(keys[2], counter)
            u_ex, u_exa = _u(keys[3], counter), _u(keys[4], counter)
            if algorithm == "qirl":
                a = _sample([abs(x) ** 2 for x in amps[s]], u_act)
            elif algorithm.startswith("td_"):
                a = choose(lookahead(s), s, u_ex, u_exa, algorithm[3:])
            else:
                a = choose(Q[s], s, u_ex, u_exa, algorithm[2:])
            k = _sample(probs_k[s][a], u_tr) if len(probs_k[s][a]) > 1 else 0
            s2, r = nxt[s][a][k], rew[s][a][k]
            term = ends[s][a][k]
            if algorithm.startswith("q_"):
                target = r + (0.0 if term else gamma * max(Q[s2][b] for b in range(A) if mask[s2][b]))
                Q[s][a] += hp["eta"] * (target - Q[s][a])
            else:
                V[s] += hp["eta"] * (r + gamma * (0.0 if term else V[s2]) - V[s])
            if algorithm == "qirl":
                v_next = 0.0 if term else V[s2]
                g = abs(amps[s][a]) ** 2
                if reinforce is not None:
                    amps[s] = reinforce(amps[s], a, r, v_next, g)
                else:
                    L = schedule(r, v_next, g, hp["k"])
                    amps[s] = dense_amplify(amps[s], a, L, hp["phi1"], hp["phi2"])
            counter += 1
            t += 1
            ret += r
            if term or t >= max_episode_steps:
                success = bool(term and goal[s2])
                break
            s = s2
        steps.append(t)
        returns.append(ret)
        successes.append(success)
    out = (steps, returns, np.stack(amps), np.array(V), np.array(Q))
    return out + (successes,) if with_success else out


def pending_updates_loop(pending: list, state: int, action: int, reward: float, terminated: bool, truncated: bool,
                         gamma: float, n: int) -> list[tuple]:
    """One robot's step of n-step returns on a plain list ``pending`` of ``(state, action, reward)``
    (oldest first; changed in place): the transition joins it; when it holds n, its oldest is
    updated (return over the n rewards, discount gamma^n) and leaves; when the episode ends, every
    entry k is, with the rewards to the end (discount gamma^(m - k)), and the list empties. Returns
    ``[(state, action, return as float32, discount)]`` in update order. Returns by Horner's rule
    from the newest reward, discounts by repeated products, in Python floats (float64)."""
    pending.append((state, action, float(np.float32(reward))))
    ended, m = terminated or truncated, len(pending)
    if m < n and not ended:
        return []
    out = []
    for k in range(m if ended else 1):
        ret = pending[m - 1][2]
        for i in range(m - 2, k - 1, -1):
            ret = pending[i][2] + gamma * ret
        discount = 1.0
        for _ in range(m - k):
            discount *= gamma
        out.append((pending[k][0], pending[k][1], float(np.float32(ret)), discount))
    if ended:
        pending.clear()
    else:
        pending.pop(0)
    return out


def paper_schedule(r, v_next, g, k) -> int:
    """ceil(k (r + V(s'))) >= 0, with the same 1e-6 rounding allowance as the library."""
    return max(0, math.ceil(k * (r + v_next) - 1e-6))


def assert_tables_close(actual: dict, expected: dict, atol: float, prob_atol: float | None = None, msg: str = "") -> None:
    """Tables of two implementations that differ in float rounding (the C kernel's libm against
    ATen's transcendentals): real tables to ``atol``; amplitude tables through what a measurement
    sees, the probabilities |alpha|^2 (eq. 7), to ``prob_atol`` (default ``atol``).

    Why not the complex entries: the two paths reach the same target probabilities along phases
    that differ in the last bits (matched phases from acos/sin/cos), and these differences
    accumulate in each row's global phase and in the phase between the chosen action and the rest.
    No measurement and no update rule here reads those phases (each application of Q acts in the
    plane of the row's own good and bad parts), so they are not a disagreement; they reached 5e-2
    in a long run on one CPU while every state, action and reward agreed."""
    assert set(actual) == set(expected), (sorted(actual), sorted(expected))
    for key in expected:
        a, e = actual[key], expected[key]
        if e.is_complex():
            a, e = a.abs().square(), e.abs().square()
            tol = atol if prob_atol is None else prob_atol
        else:
            tol = atol
        torch.testing.assert_close(a, e, atol=tol, rtol=0, msg=f"{msg}{key}")
