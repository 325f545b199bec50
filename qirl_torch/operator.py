r"""The amplitude-amplification operator Q(U, chi, phi1, phi2) of Sec. III (eqs. 8-12).

With |Phi> = U|1> the amplitude row *before* the update and the good subspace spanned by the chosen
action a (chi(x) = 1 iff x = a),

    Q = -U P_1^{phi1} U^{-1} P_chi^{phi2}
      = -(I - (1 - e^{i phi1}) |Phi><Phi|) (I - (1 - e^{i phi2}) P_good)            (eqs. 8-10)

Q maps the plane span{Phi_g, Phi_b} into itself (Phi_g: the chosen component, Phi_b: the rest).
In the orthonormal basis u_g = Phi_g / sqrt(g), u_b = Phi_b / sqrt(b) (g = |alpha_a|^2, b = 1 - g),
Phi = (sqrt g, sqrt b) and Q is the 2x2 unitary

    M = -[[ (1 - (1 - e1) g) e2,   -(1 - e1) sqrt(gb) ],
          [ -(1 - e1) sqrt(gb) e2,  1 - (1 - e1) b    ]],      e1 = e^{i phi1}, e2 = e^{i phi2}.

One application gives Q Phi = c_g Phi_g + c_b Phi_b (Lemma 1, eq. 11 *corrected*):

    c_g = (1 - e1)(1 - g + g e2) - e2,        c_b = g (1 - e1)(e2 - 1) - e1.

The printed eq. (11) has ``1 - g - g e2`` in c_g, a sign error: at phi1 = phi2 = pi it gives 3 where
the Grover factor is 3 - 4g = sin(3 theta) / sin(theta) (docs/algorithm.md). Eq. (12) is correct:
at phi1 = phi2 = pi, Q^L Phi = sin((2L+1) theta)/sqrt(g) Phi_g + cos((2L+1) theta)/sqrt(b) Phi_b.

Q^L is computed in closed form for any L: det M = e1 e2, so M = e^{i delta} M' with
delta = (phi1 + phi2)/2 and M' in SU(2); M' = cos(w) I + N with |sin w| = ||N||_F / sqrt(2), and
M'^L = cos(L w) I + sin(L w)/sin(w) N. The result is Phi_g and Phi_b rescaled by two complex factors,
so the cost is O(A) per row whatever L is, and no A x A matrix is formed. The 2x2 algebra runs in
float64 (complex128); the result is renormalised, so the norm cannot drift.
"""

from __future__ import annotations

import math

import torch

from ._checks import check_index, check_iterations, check_normalised, check_phases, check_same_device


def amplification_factors(g: torch.Tensor, phi1=math.pi, phi2=math.pi) -> tuple[torch.Tensor, torch.Tensor]:
    """One application of Q: the factors (c_g, c_b) of Lemma 1, eq. (11) with its sign corrected.

    ``g`` real ``[...]`` in [0, 1], the chosen action's probability; phases broadcastable to it.
    Returns two complex128 tensors ``[...]``.
    """
    g = torch.as_tensor(g, dtype=torch.float64)
    e1 = torch.polar(torch.ones_like(g), torch.as_tensor(phi1, dtype=torch.float64, device=g.device).expand_as(g))
    e2 = torch.polar(torch.ones_like(g), torch.as_tensor(phi2, dtype=torch.float64, device=g.device).expand_as(g))
    c_g = (1 - e1) * (1 - g + g * e2) - e2
    c_b = g * (1 - e1) * (e2 - 1) - e1
    return c_g, c_b


def amplification_scales(
    g: torch.Tensor, b: torch.Tensor, iterations: torch.Tensor, phi1: torch.Tensor, phi2: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Q^L in the (Phi_g, Phi_b) plane: Q^L Phi = f_g Phi_g + f_b Phi_b. No checks.

    All inputs float64 (``iterations`` any real or integer dtype) broadcastable to ``[...]``, with
    g + b = 1. Returns complex128 ``(f_g, f_b)``. Differentiable in g, b and the phases.
    Written without any division by sqrt(g) or sqrt(b), so g = 0 and g = 1 are regular points.
    """
    e1 = torch.polar(torch.ones_like(phi1), phi1)
    e2 = torch.polar(torch.ones_like(phi2), phi2)
    k = 1 - e1
    rot = torch.polar(torch.ones_like(phi1), -(phi1 + phi2) / 2)  # e^{-i delta}
    # M' = e^{-i delta} M; the off-diagonal products below are M'_01 sqrt(b/g) and M'_10 sqrt(g/b).
    m00 = -rot * (1 - k * g) * e2
    m11 = -rot * (1 - k * b)
    m01_bg = rot * k * b
    m10_gb = rot * k * g * e2
    cos_w = 0.5 * (m00 + m11).real
    n00 = m00 - cos_w
    n11 = m11 - cos_w
    # ||N||_F^2 = |n00|^2 + |n11|^2 + 2 |1 - e1|^2 g b  (|M'_01| = |M'_10| = |1 - e1| sqrt(gb)).
    sin_w_sq = 0.5 * (n00.abs().square() + n11.abs().square() + 2 * k.abs().square() * g * b)
    # sqrt with derivative 0 (not inf) at 0: sin_w = 0 at g = 0 or g = 1 when phi1 = phi2, and inf
    # times the zero upstream gradient there would make the whole row's gradient NaN.
    sin_w = torch.where(sin_w_sq > 0, torch.where(sin_w_sq > 0, sin_w_sq, 1.0).sqrt(), 0.0)
    w = torch.atan2(sin_w, cos_w)
    L = iterations.to(torch.float64)
    # sin(Lw)/sin(w); where sin w = 0 (w = 0 or pi: g = 0 or 1 with phi1 = phi2) its limit L cos(Lw)/cos(w).
    ratio = torch.where(
        sin_w > 0, torch.sin(L * w) / torch.where(sin_w > 0, sin_w, 1.0), L * torch.cos(L * w) / torch.cos(w)
    )
    phase = torch.polar(torch.ones_like(L * phi1), L * (phi1 + phi2) / 2)  # e^{i L delta}
    cos_lw = torch.cos(L * w)
    f_g = phase * (cos_lw + ratio * (n00 + m01_bg))
    f_b = phase * (cos_lw + ratio * (n11 + m10_gb))
    return f_g, f_b


def _amplify(
    amplitudes: torch.Tensor, action: torch.Tensor, iterations, phi1, phi2
) -> torch.Tensor:
    """:func:`amplify` without input checks (the learner's hot path)."""
    batch = amplitudes.shape[:-1]
    device = amplitudes.device
    f64 = dict(dtype=torch.float64, device=device)
    chosen = torch.nn.functional.one_hot(action, amplitudes.shape[-1]).bool()
    power = amplitudes.real.square() + amplitudes.imag.square()
    total = power.sum(-1).to(torch.float64)
    g_raw = torch.where(chosen, power, 0).sum(-1).to(torch.float64)
    g = g_raw / total
    b = (total - g_raw).clamp_min(0) / total
    L = torch.as_tensor(iterations, device=device).expand(batch)
    p1 = torch.as_tensor(phi1, **f64).expand(batch)
    p2 = torch.as_tensor(phi2, **f64).expand(batch)
    f_g, f_b = amplification_scales(g, b, L, p1, p2)
    scale = torch.where(chosen, f_g.unsqueeze(-1), f_b.unsqueeze(-1)).to(amplitudes.dtype)
    out = amplitudes * scale
    norm = (out.real.square() + out.imag.square()).sum(-1, keepdim=True).sqrt()
    return out / norm


def amplify(amplitudes: torch.Tensor, action: torch.Tensor, iterations, phi1=math.pi, phi2=math.pi) -> torch.Tensor:
    """Apply Q(U, chi, phi1, phi2)^L to each amplitude row, the good subspace being the chosen action.

    Args:
        amplitudes: complex64/complex128 ``[..., A]``, normalised rows; U|1> is this row *before*
            the update (eqs. 8-10), also for L > 1.
        action: int64 ``[...]``, the chosen action of each row, in [0, A).
        iterations: L >= 0, a Python int or an integer tensor broadcastable to ``[...]``.
        phi1, phi2: phases in [0, pi], floats or real tensors broadcastable to ``[...]``.
            phi1 = phi2 = pi is Grover's operator (eq. 12).

    Returns:
        The new amplitudes, complex ``[..., A]`` of the input dtype, normalised, out of place.
        Zero entries (masked actions) stay exactly zero. A chosen action of probability 0 only
        changes the row's global phase.
    """
    check_normalised(amplitudes)
    batch = tuple(amplitudes.shape[:-1])
    check_index(action, "action", amplitudes.shape[-1], shape=batch)
    check_same_device("action", action, "amplitudes", amplitudes)
    check_iterations(iterations, batch, amplitudes)
    check_phases(phi1, phi2, batch, amplitudes)
    return _amplify(amplitudes, action.to(torch.int64), iterations, phi1, phi2)
