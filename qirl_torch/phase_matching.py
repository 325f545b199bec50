r"""Target-probability amplification by phase matching (Sec. III-A, Lemma 1, of Dong et al. 2012).

Lemma 1 holds for any phases: "we can amplify (or shrink) the amplitude of |Phi_g> ... by suitable
selection of phi1, phi2". This module picks the phases analytically, so that one update takes the
probability g of a good set of actions to a requested target t (G. L. Long, "Grover algorithm with
zero theoretical failure rate", Phys. Rev. A 64, 022307, 2001, uses the same condition with t = 1).
Notation as in :mod:`qirl_torch.operator`: Phi the amplitude row before the update, Phi_g its
projection on the good subspace, Phi_b = Phi - Phi_g, g = <Phi_g|Phi_g>, b = 1 - g.

Derivation of the matched phase (phi1 = phi2 = phi, e = e^{i phi})
-------------------------------------------------------------------
One application of Q maps Phi to c_g Phi_g + c_b Phi_b with (eq. 11, sign corrected)

    c_g = (1 - e)(1 - g + g e) - e,        c_b = g (1 - e)(e - 1) - e.

Since (1 - e)^2 = -4 e sin^2(phi/2),

    c_b = -e (1 - 4 g u),     u = sin^2(phi/2) = (1 - cos phi) / 2,
    c_g = e ((1 - 2g) cos phi - 2(1 - g) - i sin phi) = e (-(s + 2u) - i sin phi)   (s below).

The new probability of the good set is g' = 1 - b |c_b|^2 = 1 - b (1 - 4 g u)^2. Written in
x = cos phi = 1 - 2u this is the quadratic

    g' = g |c_g|^2 = g (-4 g b x^2 - 4 b (1 - 2g) x + 4 b^2 + 1),

a concave parabola in x with its vertex at x* = 1 - 1/(2g), where g' = 1 (check:
b (2g - 1)^2 + g (4 b^2 + 1) = 1). At x = 1 (phi = 0, Q = -I) g' = g.

* g >= 1/4: x* lies in [-1, 1], and on [x*, 1] g' falls monotonically from 1 to g, so every target
  t in [g, 1] is reached by one application. Solving g' = t, the larger root of the quadratic
  (its discriminant is 16 b (1 - t)) is

      cos phi = x* + sqrt((1 - t)/b) / (2g),   i.e.   u = sin^2(phi/2) = (1 - s) / (4g),
      s = sqrt((1 - t) / b) = |c_b|,

  so that 1 - 4 g u = s >= 0 and c_b = -s e. Numerically we use the cancellation-free form
  1 - s = ((t - g)/b) / (1 + s). The other root (1 - 4 g u = -s) exists for t >= 1 - b (4g - 1)^2
  and gives a larger phase; we always take the smaller phase, the one continuous with phi = 0 at
  t = g.
* g < 1/4: x* < -1, g' increases on the whole of [-1, 1] as x decreases, and its maximum is the
  Grover value at phi = pi, g (3 - 4g)^2 = sin^2(3 theta) (sin^2 theta = g). One application
  reaches exactly [g, sin^2(3 theta)].

Several iterations (g < 1/4)
----------------------------
For targets beyond one step, :func:`amplify_to` first applies L Grover iterations
Q(pi, pi)^L about the pre-update Phi (exactly :func:`qirl_torch.amplify` with L, eq. 12), which
gives g_L = sin^2((2L+1) theta), and then one phase-matched application of Q(phi, phi) whose U|1>
is the vector after those L iterations (so the formulas above hold with g -> g_L). The matched
step from g_L reaches sin^2(3 (2L+1) theta) (or 1 once g_L >= 1/4), so a target t,
tau = arcsin(sqrt t), is reached iff 3 (2L+1) theta >= tau, and the least L is the closed form

    L = max(0, ceil((tau / (3 theta) - 1) / 2)),

evaluated per row (no loop at all: Q^L is itself closed form, :func:`amplification_scales`).
The least L also never overshoots: g_L <= t (for L >= 1, g_L <= sin^2(3 (2L-1) theta) < t).
The total number of applications of Q is L + 1 (:func:`iterations_needed`). ``max_iterations``
caps that total; a row that would need more gets L = max_iterations - 1 and the matched step to
its largest reachable probability (phi = pi): best effort, the result falls short of the target.

Shrinking (negative evidence)
-----------------------------
Shrinking an action a from g to t < g is amplifying its complement, the good set
{x != a} (Lemma 1 with chi(x) = 1 for x != a), from 1 - g to 1 - t: :func:`shrink_to`, or
:func:`amplify_to` with ``shrink=True``. :func:`amplify_set` and :func:`amplify_set_to` take any
boolean mask as the good set (eq. 10 with Phi_g the projection on the set).

Conventions and non-smooth points
---------------------------------
* Rows with nothing to do are returned exactly unchanged: g = 0 (nothing to amplify: Q only
  changes a global phase there), and t <= g (t >= g for shrinking).
* Global phase: the matched step is Q(phi, phi) times the global phase -e^{-i phi}, i.e. the
  factors c_g' = -e^{-i phi} c_g = (s + 2u) + i sin(phi) and c_b' = -e^{-i phi} c_b = s. A global
  phase changes no probability and no later update (Q depends on |Phi><Phi| only), and with it the
  step tends to the identity as t -> g (plain Q(0, 0) = -I would flip the row's sign there). The
  Grover iterations are applied as they are (eq. 12). So the output equals
  -e^{-i phi} Q(phi, phi) Q(pi, pi)^L Phi, renormalised.
* Probabilities are continuous in (g, t), and so is the complex output at t = g and at the first
  iteration boundary (L = 0 -> 1, where the matched phase is pi). At the later boundaries
  (g < 1/4, 3 (2L+1) theta = tau, L >= 2) the relative phase of the good and bad components jumps.
* Derivatives do not exist at t = g (phi ~ sqrt(t - g)), at t = 1 (the bad factor s = sqrt(1 - t)
  has an infinite derivative; we return the derivative 0 there instead of inf/NaN), at the L
  boundaries above (g = 1/4 with t -> 1 is the first of them), at g = 0, and where a target is
  capped by ``max_iterations``. Away from these, everything is differentiable with respect to the
  amplitudes and the target (checked with torch.autograd.gradcheck in complex128).
* Precision: t is met to about 1e-15 absolutely in complex128 (the 2-plane algebra always runs in
  float64); shrink targets are handled as 1 - t, so targets far below 1e-16 become 0.
* Masked actions (amplitude exactly zero) stay exactly zero: every component is multiplied by one
  of two factors. A target of 1 sets the other components to exactly zero, and a shrink target of
  0 sets the action to exactly zero; both are then fixed points (g = 0 cannot be amplified), so a
  learner should keep its targets inside (0, 1) if it wants to keep exploring.
"""

from __future__ import annotations

import math

import torch

from ._checks import check_index, check_iterations, check_normalised, check_phases, check_range, check_same_device, check_tensor
from .operator import amplification_scales

__all__ = [
    "amplify_set",
    "amplify_set_to",
    "amplify_to",
    "iterations_needed",
    "matched_phase",
    "shrink_to",
    "ShrinkProbabilitySchedule",
    "SignedTargetSchedule",
    "TargetProbabilitySchedule",
]

#: Default cap on the applications of Q per update. Only rows with g below about 7e-14 need more
#: (L ~ 0.26 / sqrt(g)); the cost does not depend on it (closed form).
DEFAULT_MAX_ITERATIONS = 1_000_000


# ----------------------------------------------------------------------------------------------
# 2-plane scalar maths (float64, no checks)
# ----------------------------------------------------------------------------------------------


def _safe_sqrt(x: torch.Tensor) -> torch.Tensor:
    """sqrt(max(x, 0)) whose derivative at 0 is 0 instead of inf (so no 0 * inf = NaN)."""
    pos = x > 0
    return torch.where(pos, torch.where(pos, x, 1.0).sqrt(), 0.0)


def _one_step_reach(g: torch.Tensor) -> torch.Tensor:
    """The largest probability one application of Q(phi, phi) reaches from g: 1 if g >= 1/4, else
    the Grover value g (3 - 4g)^2 (phi = pi)."""
    return torch.where(g >= 0.25, 1.0, g * (3 - 4 * g).square())


def _grover_steps(g: torch.Tensor, t: torch.Tensor, max_iterations: int) -> torch.Tensor:
    """Least L >= 0 with 3 (2L+1) theta >= tau (see the module docstring), capped at
    max_iterations - 1. g in (0, 1), t in [0, 1], float64 (not differentiated). Returns float64."""
    theta = torch.asin(g.clamp(0, 1).sqrt())
    tau = torch.asin(t.clamp(0, 1).sqrt())
    steps = torch.ceil((tau / (3 * theta) - 1) / 2 - 1e-12).clamp_min(0)
    return steps.clamp_max(max_iterations - 1)


def _matched_step(g: torch.Tensor, b: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(c_g, c_b) of one application of Q(phi, phi) with the matched phase taking g to t, times the
    global phase -e^{-i phi}: c_g = (s + 2u) + i sin(phi), c_b = s (module docstring).

    Needs 0 < g < 1, b = 1 - g and g <= t <= one-step reach of g (float64 ``[...]``).
    Returns complex128 ``[...]``; g |c_g|^2 = t and b |c_b|^2 = 1 - t.
    """
    s = _safe_sqrt((1 - t) / b)
    u = ((t - g) / (b * (1 + s) * 4 * g)).clamp(0, 1)  # sin^2(phi/2) = (1 - s) / (4g)
    sin_phi = 2 * _safe_sqrt(u * (1 - u))
    # c_b = -e s and c_g = e (-(s + 2u) - i sin phi), e = e^{i phi}, times the global phase -1/e
    # so that the step tends to the identity as t -> g (see "Conventions" in the module docstring).
    c_b = torch.complex(s, torch.zeros_like(s))
    c_g = torch.complex(s + 2 * u, sin_phi)
    return c_g, c_b


def _amplify_set_to(
    amplitudes: torch.Tensor, good: torch.Tensor, target: torch.Tensor, max_iterations: int
) -> torch.Tensor:
    """:func:`amplify_set_to` without input checks. ``good`` bool ``[..., A]``, ``target`` real
    broadcastable to ``[...]``."""
    batch = amplitudes.shape[:-1]
    power = amplitudes.real.square() + amplitudes.imag.square()
    total = power.sum(-1).to(torch.float64)
    g_raw = torch.where(good, power, 0).sum(-1).to(torch.float64)
    g = g_raw / total
    b = (total - g_raw).clamp_min(0) / total
    t = torch.as_tensor(target, dtype=torch.float64, device=amplitudes.device).expand(batch)
    active = (g > 0) & (t > g)
    # Safe stand-ins on inactive rows keep NaN/inf out of values and gradients (double-where).
    g_a = torch.where(active, g, 0.5)
    b_a = torch.where(active, b, 0.5)
    t_a = torch.where(active, t, 0.75)

    # L Grover iterations about the pre-update Phi (eq. 12), only on rows that need them (0 < g < 1/4).
    steps = _grover_steps(g_a.detach(), t_a.detach(), max_iterations)
    grover = steps > 0
    pi = torch.full_like(g_a, math.pi)
    f_g, f_b = amplification_scales(
        torch.where(grover, g_a, 0.125), torch.where(grover, b_a, 0.875), steps, pi, pi
    )
    f_g = torch.where(grover, f_g, 1.0)
    f_b = torch.where(grover, f_b, 1.0)
    p_g = g_a * f_g.abs().square()
    p_b = b_a * f_b.abs().square()
    g_l = p_g / (p_g + p_b)
    b_l = p_b / (p_g + p_b)

    # One phase-matched application from g_L, U|1> being the vector after the Grover iterations.
    c_g, c_b = _matched_step(g_l, b_l, torch.minimum(t_a, _one_step_reach(g_l)))
    scale = torch.where(good, (f_g * c_g).unsqueeze(-1), (f_b * c_b).unsqueeze(-1)).to(amplitudes.dtype)
    out = amplitudes * scale
    out = out / (out.real.square() + out.imag.square()).sum(-1, keepdim=True).sqrt()
    return torch.where(active.unsqueeze(-1), out, amplitudes)


def _amplify_set(amplitudes: torch.Tensor, good: torch.Tensor, iterations, phi1, phi2) -> torch.Tensor:
    """:func:`amplify_set` without input checks (the set version of ``operator._amplify``)."""
    batch = amplitudes.shape[:-1]
    f64 = dict(dtype=torch.float64, device=amplitudes.device)
    power = amplitudes.real.square() + amplitudes.imag.square()
    total = power.sum(-1).to(torch.float64)
    g_raw = torch.where(good, power, 0).sum(-1).to(torch.float64)
    g = g_raw / total
    b = (total - g_raw).clamp_min(0) / total
    L = torch.as_tensor(iterations, device=amplitudes.device).expand(batch)
    p1 = torch.as_tensor(phi1, **f64).expand(batch)
    p2 = torch.as_tensor(phi2, **f64).expand(batch)
    f_g, f_b = amplification_scales(g, b, L, p1, p2)
    out = amplitudes * torch.where(good, f_g.unsqueeze(-1), f_b.unsqueeze(-1)).to(amplitudes.dtype)
    return out / (out.real.square() + out.imag.square()).sum(-1, keepdim=True).sqrt()


# ----------------------------------------------------------------------------------------------
# Input checks
# ----------------------------------------------------------------------------------------------


def _check_probability(x, name: str, batch, like: torch.Tensor | None) -> torch.Tensor:
    """A probability: float or real floating tensor broadcastable to ``batch``, finite, in [0, 1]."""
    if isinstance(x, torch.Tensor):
        if not x.is_floating_point():
            raise TypeError(f"{name} must be a real floating tensor or a float, got dtype {x.dtype}")
        if like is not None:
            check_same_device(name, x, "amplitudes", like)
        if batch is not None:
            try:
                torch.broadcast_shapes(x.shape, tuple(batch))
            except RuntimeError:
                raise ValueError(f"{name} of shape {tuple(x.shape)} does not broadcast to {tuple(batch)}") from None
    elif isinstance(x, bool) or not isinstance(x, (int, float)):
        raise TypeError(f"{name} must be a float or a real tensor, got {type(x).__name__}")
    check_range(x.detach() if isinstance(x, torch.Tensor) else x, name, 0.0, 1.0)
    device = like.device if like is not None else (x.device if isinstance(x, torch.Tensor) else None)
    return torch.as_tensor(x, dtype=torch.float64, device=device)


def _check_max_iterations(max_iterations) -> int:
    if max_iterations is None:
        return DEFAULT_MAX_ITERATIONS
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int):
        raise TypeError(f"max_iterations must be an int or None, got {type(max_iterations).__name__}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    return max_iterations


def _check_mask(good_mask, amplitudes: torch.Tensor) -> None:
    check_tensor(good_mask, "good_mask")
    if good_mask.dtype != torch.bool:
        raise TypeError(f"good_mask must be a bool tensor, got dtype {good_mask.dtype}")
    if tuple(good_mask.shape) != tuple(amplitudes.shape):
        raise ValueError(
            f"good_mask must have the shape of amplitudes {tuple(amplitudes.shape)}, got {tuple(good_mask.shape)}"
        )
    check_same_device("good_mask", good_mask, "amplitudes", amplitudes)


def _check_action(action, amplitudes: torch.Tensor) -> torch.Tensor:
    check_index(action, "action", amplitudes.shape[-1], shape=tuple(amplitudes.shape[:-1]))
    check_same_device("action", action, "amplitudes", amplitudes)
    return torch.nn.functional.one_hot(action.to(torch.int64), amplitudes.shape[-1]).bool()


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------


def matched_phase(g, target_prob) -> torch.Tensor:
    """The phase phi = phi1 = phi2 in [0, pi] with which ONE application of Q takes probability g to
    ``target_prob`` (module docstring: sin^2(phi/2) = (1 - s)/(4g), s = sqrt((1 - t)/(1 - g))).

    ``g`` and ``target_prob``: floats or real tensors in [0, 1], broadcast together to ``[...]``.
    Returns float64 ``[...]``. Where t <= g or g = 0 the phase is 0 (nothing to do); where one
    step cannot reach t (g < 1/4 and t > g (3 - 4g)^2) it is pi, the best one step can do.
    """
    g = _check_probability(g, "g", None, None)
    t = _check_probability(target_prob, "target_prob", None, None).to(g.device)
    g, t = torch.broadcast_tensors(g, t)
    active = (g > 0) & (t > g)
    g_a = torch.where(active, g, 0.5)
    t_a = torch.minimum(torch.where(active, t, 0.75), _one_step_reach(g_a))
    s = _safe_sqrt((1 - t_a) / (1 - g_a))
    u = ((t_a - g_a) / ((1 - g_a) * (1 + s) * 4 * g_a)).clamp(0, 1)
    return torch.where(active, 2 * torch.asin(u.sqrt()), 0.0)


def iterations_needed(g, target_prob, max_iterations: int | None = None) -> torch.Tensor:
    """How many applications of Q :func:`amplify_to` uses to take probability g to ``target_prob``:
    0 where t <= g or g = 0, else L + 1 (L Grover iterations, closed form in the module docstring,
    then one matched step), capped at ``max_iterations`` (default :data:`DEFAULT_MAX_ITERATIONS`).

    ``g``, ``target_prob``: floats or real tensors in [0, 1], broadcast to ``[...]``. Returns int64.
    """
    cap = _check_max_iterations(max_iterations)
    g = _check_probability(g, "g", None, None)
    t = _check_probability(target_prob, "target_prob", None, None).to(g.device)
    g, t = torch.broadcast_tensors(g, t)
    active = (g > 0) & (t > g)
    steps = _grover_steps(torch.where(active, g, 0.5), t, cap)
    return torch.where(active, steps + 1, 0).to(torch.int64)


def amplify_set_to(amplitudes: torch.Tensor, good_mask: torch.Tensor, target_prob, *, max_iterations=None) -> torch.Tensor:
    """Amplify the probability of a set of actions to ``target_prob`` with phase-matched Q.

    The good subspace of eq. (8)-(10) is spanned by the actions where ``good_mask`` is True; its
    probability g goes to t by L Grover iterations (only if g < 1/4 and t is beyond one step) and
    one application of Q(phi, phi) with the matched phase (module docstring).

    Args:
        amplitudes: complex64/complex128 ``[..., A]``, normalised rows (the pre-update Phi).
        good_mask: bool ``[..., A]``, the good set of each row.
        target_prob: float or real tensor broadcastable to ``[...]``, in [0, 1].
        max_iterations: cap on the applications of Q per row (int >= 1, default
            :data:`DEFAULT_MAX_ITERATIONS`); rows needing more get as close as the cap allows.

    Returns:
        complex ``[..., A]`` of the input dtype, normalised, out of place, with probability of the
        good set equal to t. Rows with g = 0 or t <= g are returned unchanged. Zero amplitudes
        stay exactly zero. Differentiable in the amplitudes and the target (see the module
        docstring for the non-smooth points).
    """
    check_normalised(amplitudes)
    _check_mask(good_mask, amplitudes)
    t = _check_probability(target_prob, "target_prob", amplitudes.shape[:-1], amplitudes)
    return _amplify_set_to(amplitudes, good_mask, t, _check_max_iterations(max_iterations))


def amplify_to(amplitudes: torch.Tensor, action: torch.Tensor, target_prob, *, max_iterations=None, shrink: bool = False) -> torch.Tensor:
    """Take each row's chosen action to probability ``target_prob`` (phase matching, Lemma 1).

    Args:
        amplitudes: complex64/complex128 ``[..., A]``, normalised rows.
        action: int64 ``[...]``, the chosen action of each row, in [0, A).
        target_prob: float or real tensor broadcastable to ``[...]``, in [0, 1].
        max_iterations: cap on the applications of Q per row (see :func:`amplify_set_to`).
        shrink: if False (default), rows with t below the current probability g are returned
            unchanged; if True they are shrunk to t by amplifying the complement (:func:`shrink_to`).

    Returns:
        complex ``[..., A]`` of the input dtype, normalised, out of place: the chosen action has
        probability t (best effort beyond ``max_iterations``). Rows with g = 0 (nothing to
        amplify) or t = g are returned unchanged; masked (zero) amplitudes stay exactly zero.
        Equal to ``-exp(-i phi) * amplify(amplify(x, a, L, pi, pi), a, 1, phi, phi)`` with
        L = ``iterations_needed(g, t) - 1``, g_L the chosen probability after those L iterations
        and phi = ``matched_phase(g_L, t)`` (the global phase makes t -> g continuous).
    """
    check_normalised(amplitudes)
    chosen = _check_action(action, amplitudes)
    t = _check_probability(target_prob, "target_prob", amplitudes.shape[:-1], amplitudes)
    cap = _check_max_iterations(max_iterations)
    if not shrink:
        return _amplify_set_to(amplitudes, chosen, t, cap)
    return _match_to(amplitudes, chosen, t, cap)


def shrink_to(amplitudes: torch.Tensor, action: torch.Tensor, target_prob, *, max_iterations=None) -> torch.Tensor:
    """De-amplify each row's chosen action to probability ``target_prob`` (negative evidence).

    Amplifies the complement set {x != action} from 1 - g to 1 - t (Lemma 1: "amplify (or
    shrink)"). Shapes and dtypes as :func:`amplify_to`. Rows with t >= g, or g = 1 (the complement
    has probability 0: nothing can be amplified), are returned unchanged. Zero amplitudes stay
    exactly zero; t = 0 makes the action exactly zero (a fixed point of every later update).
    """
    check_normalised(amplitudes)
    chosen = _check_action(action, amplitudes)
    t = _check_probability(target_prob, "target_prob", amplitudes.shape[:-1], amplitudes)
    return _amplify_set_to(amplitudes, ~chosen, 1 - t, _check_max_iterations(max_iterations))


def _match_to(amplitudes: torch.Tensor, chosen: torch.Tensor, t: torch.Tensor, cap: int) -> torch.Tensor:
    """Amplify rows with t > g, shrink rows with t < g, in one batched pass. No checks."""
    power = amplitudes.real.square() + amplitudes.imag.square()
    g = (torch.where(chosen, power, 0).sum(-1) / power.sum(-1)).to(torch.float64)
    t = t.expand(g.shape)
    down = t < g
    good = torch.where(down.unsqueeze(-1), ~chosen, chosen)
    return _amplify_set_to(amplitudes, good, torch.where(down, 1 - t, t), cap)


def amplify_set(amplitudes: torch.Tensor, good_mask: torch.Tensor, iterations, phi1=math.pi, phi2=math.pi) -> torch.Tensor:
    """Apply Q(U, chi, phi1, phi2)^L with the good subspace spanned by a set of actions.

    :func:`qirl_torch.amplify` generalised from one chosen action to ``good_mask`` (eqs. 8-10 with
    chi(x) = good_mask[x]; Phi_g the projection of the row on the set). Closed form, O(A) per row.

    Args:
        amplitudes: complex64/complex128 ``[..., A]``, normalised rows.
        good_mask: bool ``[..., A]``.
        iterations: L >= 0, int or integer tensor broadcastable to ``[...]``.
        phi1, phi2: phases in [0, pi], floats or real tensors broadcastable to ``[...]``.

    Returns:
        complex ``[..., A]`` of the input dtype, normalised, out of place. Zero entries stay zero.
    """
    check_normalised(amplitudes)
    _check_mask(good_mask, amplitudes)
    batch = tuple(amplitudes.shape[:-1])
    check_iterations(iterations, batch, amplitudes)
    check_phases(phi1, phi2, batch, amplitudes)
    return _amplify_set(amplitudes, good_mask, iterations, phi1, phi2)


# ----------------------------------------------------------------------------------------------
# Schedules: evidence r + V(s') -> target probability
# ----------------------------------------------------------------------------------------------


def _evidence(reward, next_value, prob):
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    return f64(reward) + f64(next_value), f64(prob)


class TargetProbabilitySchedule:
    """Positive evidence -> target: g' = g + kappa (1 - g), kappa = clip(k (r + V(s')), 0, kappa_max).

    Source: the probe rule of issue 6 (k = 0.01), built on the evidence r + V(s') that the paper's
    M = ceil(0.01 (r + V(s'))) uses (Sec. III-B); not a rule of the paper. Feed the result to
    :func:`amplify_to`. Negative evidence gives kappa = 0, the target g (no change).

    ``__call__(reward, next_value, prob, k=None)``: floats or tensors broadcast together to
    ``[...]``; ``prob`` the chosen action's current probability. Returns float64 ``[...]`` in
    [prob, 1]. kappa_max = 1 allows the target 1, after which the other actions are exactly zero
    for good (see the module docstring); a value below 1 keeps them alive.
    """

    def __init__(self, k: float = 0.01, kappa_max: float = 1.0):
        check_range(k, "k", 0.0, math.inf)
        check_range(kappa_max, "kappa_max", 0.0, 1.0)
        self.k = float(k)
        self.kappa_max = float(kappa_max)

    def __call__(self, reward, next_value, prob, k: float | None = None) -> torch.Tensor:
        evidence, g = _evidence(reward, next_value, prob)
        kappa = ((self.k if k is None else k) * evidence).clamp(0, self.kappa_max)
        return g + kappa * (1 - g)

    def __repr__(self) -> str:
        return f"TargetProbabilitySchedule(k={self.k}, kappa_max={self.kappa_max})"


class ShrinkProbabilitySchedule:
    """Negative evidence -> target: g' = g (1 - kappa), kappa = clip(-k (r + V(s')), 0, kappa_max).

    The mirror image of :class:`TargetProbabilitySchedule` (same source), for :func:`shrink_to`.
    Positive evidence gives the target g (no change). Same call contract; returns float64 in
    [0, prob]. kappa = 1 sets the action's probability to exactly 0, which no later amplification
    undoes; kappa_max < 1 avoids it.
    """

    def __init__(self, k: float = 0.01, kappa_max: float = 1.0):
        check_range(k, "k", 0.0, math.inf)
        check_range(kappa_max, "kappa_max", 0.0, 1.0)
        self.k = float(k)
        self.kappa_max = float(kappa_max)

    def __call__(self, reward, next_value, prob, k: float | None = None) -> torch.Tensor:
        evidence, g = _evidence(reward, next_value, prob)
        kappa = (-(self.k if k is None else k) * evidence).clamp(0, self.kappa_max)
        return g * (1 - kappa)

    def __repr__(self) -> str:
        return f"ShrinkProbabilitySchedule(k={self.k}, kappa_max={self.kappa_max})"


class SignedTargetSchedule:
    """Both directions: the :class:`TargetProbabilitySchedule` target where r + V(s') > 0 and the
    :class:`ShrinkProbabilitySchedule` target where it is < 0. Use with
    ``amplify_to(..., shrink=True)``. Same call contract; returns float64 in [0, 1]."""

    def __init__(self, k: float = 0.01, kappa_max: float = 1.0, shrink_kappa_max: float = 1.0):
        self.up = TargetProbabilitySchedule(k, kappa_max)
        self.down = ShrinkProbabilitySchedule(k, shrink_kappa_max)

    def __call__(self, reward, next_value, prob, k: float | None = None) -> torch.Tensor:
        evidence, _ = _evidence(reward, next_value, prob)
        return torch.where(evidence >= 0, self.up(reward, next_value, prob, k), self.down(reward, next_value, prob, k))

    def __repr__(self) -> str:
        return f"SignedTargetSchedule(up={self.up!r}, down={self.down!r})"
