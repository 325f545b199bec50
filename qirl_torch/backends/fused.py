r"""The fast path of :class:`~qirl_torch.learner.TabularLearner`: one fused lockstep step.

The readable path (``TabularLearner.step``: ``algorithm.act``, ``qirl_envs.tabular.step``,
``algorithm.update`` and the bookkeeping, one small tensor op at a time) stays the reference; this
module does the same arithmetic with fewer, larger operations so that it can be fused:

* amplitudes are handled in a real ``[B * S, A, 2]`` layout (``torch.view_as_real`` of the complex
  table, a view: no copy), because Inductor generates no code for complex operators. The complex
  2x2 algebra of :func:`qirl_torch.operator.amplification_scales` is written out on (re, im) pairs
  in float64, with the phase-only parts (e^{i phi1}, e^{i phi2}, e^{-i delta}) computed once per
  learner instead of once per step;
* the amplitude row of the current state is gathered once and serves both the measurement and the
  update (the TD step does not touch it);
* every state tensor is updated in place (``copy_``, ``index_put_``, ``scatter_``); the step
  counter is a 0-d tensor, so the step never synchronises with the host;
* random numbers: the counter-based uniforms of :mod:`qirl_torch.rng` are computed for a block of
  steps at once (eager) or inline inside the fused kernel (compiled) — the same numbers either way;
* ``backend="compiled"`` wraps the step in ``torch.compile(dynamic=False)`` (one compilation per
  learner set-up); when compilation is not available it falls back to the eager fused step.

TD(0) control and Q-learning are real-valued already: their ``act`` and ``update`` are called as
they are, inside the fused step.

``configs.MatchedQiRL`` (the "matched" configurations) is supported explicitly: exactly that
class (not a subclass) with a :data:`MATCHED_SCHEDULES` target schedule, shrink on or off
(:func:`is_matched`). Any other QiRL subclass that overrides ``act``, ``update`` or ``reinforce``
runs on the readable path, so the fused step never runs another rule silently.

The compiled step uses cheaper forms than the eager one (:meth:`FusedStep._reinforce`):

* phi1 = phi2 = pi for every learner (the paper's Grover operator): the closed form of eq. (12),
  :func:`grover_scales` (one atan2, sin, cos per row, real factors) instead of the general 2x2
  algebra;
* MatchedQiRL: :func:`matched_real`, the phase-matched update on the real layout (its Grover
  iterations by the same closed form);
* the small action dimension unrolled (:func:`_scale_columns`, :func:`sample_columns`): on
  ``[B, A]`` broadcasts Inductor recomputed the per-row float64 factors for every entry in scalar
  code (measured 9x slower for ``amplify`` at A = 4); ``cumsum`` is not generated code either.

Equality with the readable path (tests/test_fast.py checks each against ``backend="readable"``):

* ``"fused"`` (eager) is **bit-for-bit** equal (``torch.equal`` on records and tables) for QiRL with
  every schedule and per-learner phases, MatchedQiRL (all configurations; it calls
  ``MatchedQiRL.reinforce`` itself on the complex view of the gathered rows), TDControl and
  QLearning: the same kernels as the complex code where ATen's rounding is kernel-specific
  (``polar``, complex ``abs``, complex multiply and divide).
* ``"compiled"`` agrees to 1e-6 (amplitudes; records exact on the short test runs): other float64
  formulas (closed forms), and Inductor may reorder float32 sums. Over long runs QiRL amplifies
  last-bit differences, so the agreement is per step, not per trajectory.
"""

from __future__ import annotations

import math
import shutil

import torch

from qirl_envs.tabular import step as _mdp_step

from .. import rng
from ..amplitudes import sample_categorical
from ..baselines import QLearning, TDControl
from ..configs import MatchedQiRL
from ..phase_matching import (DEFAULT_MAX_ITERATIONS, SignedTargetSchedule, TargetProbabilitySchedule, _grover_steps,
                             _one_step_reach, _safe_sqrt)
from ..qirl import QiRL

#: Steps of uniforms drawn at once by the eager fused step.
RNG_BLOCK = 64

BACKENDS = ("readable", "fused", "compiled")


def _cmul(ar, ai, br, bi):
    """(ar + i ai)(br + i bi) on real tensors."""
    return ar * br - ai * bi, ar * bi + ai * br


def _abs_sq(re: torch.Tensor, im: torch.Tensor) -> torch.Tensor:
    """|re + i im|^2 computed as the complex code does (``z.abs().square()``, whose vectorised
    kernel rounds differently from ``hypot``); under ``torch.compile`` (no complex code) ``hypot``."""
    if torch.compiler.is_compiling():
        return torch.hypot(re, im).square()
    return torch.complex(re, im).abs().square()


def _polar(angle: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """e^{i angle} as (re, im), rounded as ``torch.polar`` rounds it (its kernel is not
    ``cos``/``sin``); under ``torch.compile`` ``cos`` and ``sin``."""
    if torch.compiler.is_compiling():
        return torch.cos(angle), torch.sin(angle)
    z = torch.view_as_real(torch.polar(torch.ones_like(angle), angle))
    return z[..., 0], z[..., 1]


def phase_constants(phi1: torch.Tensor, phi2: torch.Tensor) -> dict:
    """Per-learner phase factors, float64 ``[B]`` (re, im pairs): e2 = e^{i phi2}, k = 1 - e^{i phi1},
    rot = e^{-i delta}, delta = (phi1 + phi2) / 2, and kk = |k|^2 (as ``abs().square()`` computes it)."""
    p1, p2 = phi1.to(torch.float64), phi2.to(torch.float64)
    e1r, e1i = _polar(p1)
    e2r, e2i = _polar(p2)
    rr, ri = _polar(-(p1 + p2) / 2)
    kr, ki = 1 - e1r, -e1i
    return dict(e2r=e2r, e2i=e2i, kr=kr, ki=ki, rr=rr, ri=ri, kk=_abs_sq(kr, ki), delta=(p1 + p2) / 2)


def scales_real(g: torch.Tensor, b: torch.Tensor, iterations: torch.Tensor, c: dict):
    """:func:`qirl_torch.operator.amplification_scales` on real pairs: returns float64
    ``(fg_re, fg_im, fb_re, fb_im)`` ``[B]`` from float64 ``g``, ``b``, integer ``iterations`` ``[B]``
    and :func:`phase_constants` ``c``. The same operations in the same order as the complex code
    (complex products written out, ``|z|`` by :func:`_abs_sq`), so the same bits in eager mode."""
    nrr, nri = -c["rr"], -c["ri"]
    # m00 = -rot (1 - k g) e2,  m11 = -rot (1 - k b)
    m00r, m00i = _cmul(*_cmul(nrr, nri, 1 - c["kr"] * g, -(c["ki"] * g)), c["e2r"], c["e2i"])
    m11r, m11i = _cmul(nrr, nri, 1 - c["kr"] * b, -(c["ki"] * b))
    rkr, rki = _cmul(c["rr"], c["ri"], c["kr"], c["ki"])  # rot k
    m01r, m01i = rkr * b, rki * b  # M'_01 sqrt(b/g)
    m10r, m10i = _cmul(rkr * g, rki * g, c["e2r"], c["e2i"])  # M'_10 sqrt(g/b)
    cos_w = 0.5 * (m00r + m11r)
    n00r, n11r = m00r - cos_w, m11r - cos_w
    sin_w_sq = 0.5 * (_abs_sq(n00r, m00i) + _abs_sq(n11r, m11i) + 2 * c["kk"] * g * b)
    sin_w = torch.where(sin_w_sq > 0, torch.where(sin_w_sq > 0, sin_w_sq, 1.0).sqrt(), 0.0)
    w = torch.atan2(sin_w, cos_w)
    L = iterations.to(torch.float64)
    ratio = torch.where(sin_w > 0, torch.sin(L * w) / torch.where(sin_w > 0, sin_w, 1.0), 0.0)
    pr, pi = _polar(L * c["delta"])
    cos_lw = torch.cos(L * w)
    fg_re, fg_im = _cmul(pr, pi, cos_lw + ratio * (n00r + m01r), ratio * (m00i + m01i))
    fb_re, fb_im = _cmul(pr, pi, cos_lw + ratio * (n11r + m10r), ratio * (m11i + m10i))
    return fg_re, fg_im, fb_re, fb_im


def amplify_real(row: torch.Tensor, power: torch.Tensor, action: torch.Tensor, iterations: torch.Tensor, c: dict):
    """``operator._amplify`` on a real layout: ``row`` float ``[B, A, 2]`` (re, im), ``power`` its
    ``|alpha|^2`` ``[B, A]``, ``action`` int ``[B]``, ``iterations`` int ``[B]``, ``c`` the
    :func:`phase_constants`. Returns the new rows, float ``[B, A, 2]``, normalised."""
    A = row.shape[-2]
    chosen = torch.arange(A, device=row.device) == action.unsqueeze(-1)
    total = power.sum(-1).to(torch.float64)
    g_raw = torch.where(chosen, power, 0).sum(-1).to(torch.float64)
    g = g_raw / total
    b = (total - g_raw).clamp_min(0) / total
    fg_re, fg_im, fb_re, fb_im = scales_real(g, b, iterations, c)
    s_re = torch.where(chosen, fg_re.unsqueeze(-1), fb_re.unsqueeze(-1)).to(row.dtype)
    s_im = torch.where(chosen, fg_im.unsqueeze(-1), fb_im.unsqueeze(-1)).to(row.dtype)
    if not torch.compiler.is_compiling():
        # Eager: the complex kernels of _amplify themselves (their scalar tails round with FMAs, so
        # written-out real products would differ in the last bit now and then).
        out = torch.view_as_complex(row) * torch.complex(s_re, s_im)
        norm = (out.real.square() + out.imag.square()).sum(-1, keepdim=True).sqrt()
        return torch.view_as_real(out / norm)
    hit = [action == a for a in range(A)]
    d = row.dtype
    return _scale_columns(row, hit, (fg_re.to(d), fg_im.to(d)), (fb_re.to(d), fb_im.to(d)))


def sample_columns(power: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """:func:`qirl_torch.amplitudes.sample_categorical` with the action dimension unrolled (for
    ``torch.compile``, where ``cumsum`` is not generated code): ``power`` ``[B, A]``, ``u`` ``[B]``;
    returns int64 ``[B]``. The float64 running sums are added in the order ``cumsum`` adds them,
    so the draws are the same (checked in tests/test_fast.py)."""
    A = power.shape[-1]
    cols = [power[:, a].to(torch.float64) for a in range(A)]
    cdf = [cols[0]]
    for a in range(1, A):
        cdf.append(cdf[-1] + cols[a])
    threshold = u.to(torch.float64) * cdf[-1]
    index = torch.zeros_like(u, dtype=torch.int64)
    last = torch.full_like(index, -1)
    for a in range(A):
        index = index + (cdf[a] <= threshold).to(torch.int64)
        last = torch.where(power[:, a] > 0, a, last)
    return torch.minimum(index, last)


def grover_scales(g: torch.Tensor, b: torch.Tensor, iterations: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Q(pi, pi)^L in the (Phi_g, Phi_b) plane by the closed form of eq. (12): real float64 ``[B]``

        f_g = sin((2L+1) theta) / sin(theta),   f_b = cos((2L+1) theta) / cos(theta),

    sin(theta) = sqrt(g), cos(theta) = sqrt(b), theta = atan2(sqrt g, sqrt b) (no asin, so g near 1
    loses nothing). Equal to :func:`qirl_torch.operator.amplification_scales` at phi1 = phi2 = pi
    (whose factors carry imaginary parts of 1e-16 from e^{i pi}) to float64 rounding. The limits,
    as the general form takes them: g = 0 gives f_g = 2L + 1, f_b = 1; g = 1 gives f_g = (-1)^L and
    f_b = (-1)^L (2L + 1). They matter: g and b come from float32 sums, so b = 0 (or g = 0) is
    computed for rows whose other entries are tiny but not zero. The two divisions are guarded rather than removed: a division-free
    form scaled by sqrt(g b) would underflow the renormalisation for float32 rows with g < 1e-30.
    One atan2, one sin, one cos and two sqrt per row, against atan2, 3 sin/cos, 3 polar and the
    complex 2x2 algebra of the general form. ``g``, ``b`` float64 ``[B]`` (g + b = 1), ``iterations``
    integer ``[B]``."""
    sg, sb = g.sqrt(), b.sqrt()
    odd = 2 * iterations.to(torch.float64) + 1
    angle = odd * torch.atan2(sg, sb)
    f_g = torch.where(sg > 0, torch.sin(angle) / torch.where(sg > 0, sg, 1.0), odd)
    sign = 1 - 2 * torch.remainder(iterations, 2).to(torch.float64)  # (-1)^L
    f_b = torch.where(sb > 0, torch.cos(angle) / torch.where(sb > 0, sb, 1.0), sign * odd)
    return f_g, f_b


def _good_probability(power: torch.Tensor, good: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(g, b) float64 ``[B]`` of a good set ``good`` bool ``[B, A]`` from ``power`` ``[B, A]``, as
    ``operator._amplify`` and ``phase_matching._amplify_set_to`` compute them."""
    total = power.sum(-1).to(torch.float64)
    g_raw = torch.where(good, power, 0).sum(-1).to(torch.float64)
    return g_raw / total, (total - g_raw).clamp_min(0) / total


def _scale_columns(row: torch.Tensor, good: list, f_g: tuple, f_b: tuple) -> torch.Tensor:
    """Each row times f_g on its good entries and f_b on the others, renormalised, with the small
    action dimension unrolled: ``row`` ``[B, A, 2]``; ``good`` A bool columns ``[B]``; ``f_g``, ``f_b``
    (re, im) pairs of per-row factors ``[B]`` in the row's dtype, im None for a real factor. Returns
    ``[B, A, 2]``. Written for ``torch.compile``: on ``[B, A]`` broadcasts Inductor recomputed the
    per-row factors (atan2, sin, cos in float64) for every entry in scalar code, 3-9x slower
    (docs/benchmarks.md); on columns it vectorises over rows and evaluates them once."""
    cols = []
    norm_sq = None
    for a, hit in enumerate(good):
        s_re = torch.where(hit, f_g[0], f_b[0])
        ar, ai = row[:, a, 0], row[:, a, 1]
        if f_g[1] is None and f_b[1] is None:
            re, im = ar * s_re, ai * s_re
        else:
            zero = torch.zeros_like(s_re)
            s_im = torch.where(hit, zero if f_g[1] is None else f_g[1], zero if f_b[1] is None else f_b[1])
            re, im = _cmul(ar, ai, s_re, s_im)
        sq = re.square() + im.square()
        norm_sq = sq if norm_sq is None else norm_sq + sq
        cols.append((re, im))
    inv = 1 / norm_sq.sqrt()  # complex / real in ATen is (re, im) * (1 / norm)
    return torch.stack([torch.stack((re * inv, im * inv), -1) for re, im in cols], 1)


def grover_real(row: torch.Tensor, power: torch.Tensor, action: torch.Tensor, iterations: torch.Tensor) -> torch.Tensor:
    """``operator._amplify(rows, action, L, pi, pi)`` on a real layout with :func:`grover_scales`:
    ``row`` float ``[B, A, 2]``, ``power`` its ``|alpha|^2`` ``[B, A]``, ``action``, ``iterations``
    int ``[B]``. Returns the new rows ``[B, A, 2]``, normalised. Agrees with the complex operator to
    a few float32 ulps (not bit for bit: other float64 formulas). Meant for ``torch.compile``
    (:func:`_scale_columns`)."""
    A = row.shape[-2]
    # g from float32 sums in the operator's order (rows with g near 1 and large L are ill-conditioned:
    # a last-bit change of b is amplified ~L / b times)
    g, b = _good_probability(power, torch.arange(A, device=row.device) == action.unsqueeze(-1))
    f_g, f_b = grover_scales(g, b, iterations)
    hit = [action == a for a in range(A)]
    return _scale_columns(row, hit, (f_g.to(row.dtype), None), (f_b.to(row.dtype), None))


def matched_real(row: torch.Tensor, power: torch.Tensor, action: torch.Tensor, target: torch.Tensor, shrink: bool,
                 max_iterations: int = DEFAULT_MAX_ITERATIONS) -> torch.Tensor:
    """The reinforcement of ``configs.MatchedQiRL`` after its target (``phase_matching._amplify_set_to``,
    or ``_match_to`` with ``shrink``) on a real layout, for ``torch.compile``.

    ``row`` float ``[B, A, 2]``, ``power`` ``[B, A]``, ``action`` int ``[B]``, ``target`` float64
    ``[B]`` in [0, 1]. Returns ``[B, A, 2]``. Same steps as the complex code: L Grover iterations
    (:func:`grover_scales`, closed form) where one matched step cannot reach the target, then one
    phase-matched application c_g = (s + 2u) + i sin(phi), c_b = s; rows with g = 0 or t <= g
    unchanged. The Grover factors are real here (the complex code's carry 1e-16 imaginary parts), so
    the result agrees to a few float32 ulps, not bit for bit.
    """
    chosen = torch.arange(row.shape[-2], device=row.device) == action.unsqueeze(-1)
    good, t = chosen, target
    if shrink:  # _match_to: shrinking a is amplifying its complement to 1 - t
        g0 = (torch.where(chosen, power, 0).sum(-1) / power.sum(-1)).to(torch.float64)
        down = t < g0
        good = torch.where(down.unsqueeze(-1), ~chosen, chosen)
        t = torch.where(down, 1 - t, t)
    g, b = _good_probability(power, good)
    active = (g > 0) & (t > g)
    g_a, b_a, t_a = torch.where(active, g, 0.5), torch.where(active, b, 0.5), torch.where(active, t, 0.75)
    steps = _grover_steps(g_a, t_a, max_iterations)
    grover = steps > 0
    f_g, f_b = grover_scales(g_a, b_a, steps)
    f_g, f_b = torch.where(grover, f_g, 1.0), torch.where(grover, f_b, 1.0)
    p_g, p_b = g_a * f_g.square(), b_a * f_b.square()
    g_l, b_l = p_g / (p_g + p_b), p_b / (p_g + p_b)
    t_l = torch.minimum(t_a, _one_step_reach(g_l))  # phase_matching._matched_step from g_L to t
    s = _safe_sqrt((1 - t_l) / b_l)
    u = ((t_l - g_l) / (b_l * (1 + s) * 4 * g_l)).clamp(0, 1)
    sin_phi = 2 * _safe_sqrt(u * (1 - u))
    d = row.dtype
    good_cols = [good[:, a] for a in range(row.shape[-2])]
    out = _scale_columns(row, good_cols, ((f_g * (s + 2 * u)).to(d), (f_g * sin_phi).to(d)), ((f_b * s).to(d), None))
    return torch.where(active.unsqueeze(-1).unsqueeze(-1), out, row)


#: Target schedules whose MatchedQiRL the fused step supports (pure tensor functions of the step).
MATCHED_SCHEDULES = (TargetProbabilitySchedule, SignedTargetSchedule)


def is_matched(algorithm) -> bool:
    """Exactly ``configs.MatchedQiRL`` (not a subclass) with a schedule of :data:`MATCHED_SCHEDULES`."""
    return type(algorithm) is MatchedQiRL and type(algorithm.target_schedule) in MATCHED_SCHEDULES


def supports(algorithm) -> bool:
    """Whether the fused step knows ``algorithm``: QiRL with any iteration schedule, exactly
    ``configs.MatchedQiRL`` with a schedule of :data:`MATCHED_SCHEDULES` (shrink on or off),
    TDControl, QLearning. Other subclasses that change the reinforcement or the updates are not
    known and run on the readable path: the fused step would silently run another rule."""
    if is_matched(algorithm):
        return True
    if isinstance(algorithm, QiRL):
        cls = type(algorithm)
        return all(getattr(cls, m) is getattr(QiRL, m) for m in ("act", "update", "reinforce"))
    return type(algorithm) in (TDControl, QLearning)


def _streams(algorithm, mdp) -> tuple[int, ...]:
    streams = (rng.STREAM_ACTION,) if isinstance(algorithm, QiRL) else (rng.STREAM_EXPLORE, rng.STREAM_EXPLORE_ACTION)
    return streams + (() if mdp.deterministic else (rng.STREAM_TRANSITION,))


class FusedStep:
    """The fused lockstep step of a :class:`~qirl_torch.learner.TabularLearner`.

    ``FusedStep(learner, compiled=False)``; calling it advances every active learner by one step,
    in place, exactly as ``learner.step()`` does (without building the info dict).
    ``self.compiled`` says whether ``torch.compile`` is in use (False after a fallback).
    """

    def __init__(self, learner, compiled: bool = False):
        self.learner = learner
        self.algorithm = learner.algorithm
        if not supports(self.algorithm):
            raise TypeError(f"the fused step does not support {type(self.algorithm).__name__}")
        hp, mdp = learner.hp, learner.mdp
        B = hp.batch_size
        self.rows = torch.arange(B, device=mdp.device)
        self.streams = _streams(self.algorithm, mdp)
        self.keys = {s: learner.keys[s] for s in self.streams}
        self.matched = is_matched(self.algorithm)
        self.consts = phase_constants(hp.phi1, hp.phi2) if isinstance(self.algorithm, QiRL) else {}
        # Every learner at phi1 = phi2 = pi (the paper's Grover operator): the compiled step uses the
        # closed form of eq. (12) (grover_real); the eager step keeps the general algebra (bit-exact).
        self.grover = isinstance(self.algorithm, QiRL) and bool(((hp.phi1 == math.pi) & (hp.phi2 == math.pi)).all())
        self._block, self._block_start = None, -1
        self.compiled = False
        self._fn = self._step
        if compiled:
            self._fn = _compile(self._step)
            self.compiled = self._fn is not self._step
        self._fallback_checked = not self.compiled

    # -- random numbers ------------------------------------------------------------------------
    def _uniforms_inline(self, counter: torch.Tensor) -> dict:
        return {s: rng.uniform(self.keys[s], counter) for s in self.streams}

    def _uniforms_block(self, counter: int) -> dict:
        """Uniforms of step ``counter`` from a block of :data:`RNG_BLOCK` steps computed at once."""
        start = self._block_start
        if self._block is None or not start <= counter < start + RNG_BLOCK:
            start = counter
            counters = torch.arange(start, start + RNG_BLOCK, dtype=torch.int64, device=self.rows.device)
            self._block = {s: rng.uniform(self.keys[s].unsqueeze(0), counters.unsqueeze(1)) for s in self.streams}
            self._block_start = start
        return {s: u[counter - start] for s, u in self._block.items()}

    # -- the step ------------------------------------------------------------------------------
    def __call__(self) -> None:
        st, tables = self.learner.state, self.learner.tables
        real_tables = dict(tables)
        if "amplitudes" in tables:
            amp = tables["amplitudes"]
            real_tables["amplitudes"] = torch.view_as_real(amp).view(amp.shape[0] * amp.shape[1], amp.shape[2], 2)
        if self.compiled:
            try:
                self._fn(real_tables, st, None)
            except Exception:  # noqa: BLE001 - compiler missing or failing: run eagerly from now on
                if self._fallback_checked:
                    raise
                self._fn, self.compiled = self._step, False
                self._step(real_tables, st, self._uniforms_block(int(st["counter"])))
            self._fallback_checked = True
        else:
            self._step(real_tables, st, self._uniforms_block(int(st["counter"])))

    def _step(self, tables: dict, st: dict, u: dict | None) -> None:
        """One step on real tables, in place. ``u``: stream -> uniforms ``[B]``, or None to hash
        them here from ``st["counter"]`` (the compiled step)."""
        lr = self.learner
        hp, mdp, alg = lr.hp, lr.mdp, self.algorithm
        if u is None:
            u = self._uniforms_inline(st["counter"])
        active = ~st["finished"]
        obs = st["obs"]
        if isinstance(alg, QiRL):
            S = mdp.num_states
            flat = self.rows * S + obs
            amp = tables["amplitudes"]
            row = amp[flat]  # [B, A, 2]
            power = row[..., 0].square() + row[..., 1].square()
            sample = sample_columns if torch.compiler.is_compiling() else sample_categorical
            action = sample(power, u[rng.STREAM_ACTION])
        else:
            action = alg.act(tables, hp, obs, lambda s: u[s])
        next_obs, reward, terminated = _mdp_step(mdp, obs, action, u.get(rng.STREAM_TRANSITION))
        if isinstance(alg, QiRL):
            values = tables["values"]
            v = values[self.rows, obs]
            v_next = torch.where(terminated, 0.0, values[self.rows, next_obs])
            td_error = reward.to(values.dtype) + hp.gamma.to(values.dtype) * v_next - v
            delta_v = torch.where(active, hp.eta.to(values.dtype) * td_error, 0.0)
            values.index_put_((self.rows, obs), v + delta_v)
            next_value = torch.where(terminated, 0.0, values[self.rows, next_obs])
            prob = power.gather(-1, action.unsqueeze(-1)).squeeze(-1)
            after = self._reinforce(row, power, action, reward, next_value, prob)
            amp.index_put_((flat,), torch.where(active.unsqueeze(-1).unsqueeze(-1), after, row))
        else:
            delta_v = alg.update(tables, hp, obs, action, reward, next_obs, terminated, active)["delta_v"]
        self._bookkeeping(st, active, obs, reward, next_obs, terminated, delta_v)

    def _reinforce(self, row, power, action, reward, next_value, prob) -> torch.Tensor:
        """The amplification of the gathered rows ``row`` ``[B, A, 2]`` (before the active mask).

        Eager: the complex kernels of the readable rule (bit-exact); compiled: real-layout forms."""
        alg, hp = self.algorithm, self.learner.hp
        compiling = torch.compiler.is_compiling()
        if self.matched:
            if not compiling:  # MatchedQiRL.reinforce itself, on the complex view of the gathered rows
                return torch.view_as_real(alg.reinforce(torch.view_as_complex(row), action, reward, next_value, prob, hp)[0])
            # MatchedQiRL.reinforce's prologue, then its amplification on the real layout
            prob = prob.to(torch.float64).clamp(0, 1)
            target = alg.target_schedule(reward, next_value, prob, hp.k).to(torch.float64).clamp(0, 1)
            return matched_real(row, power, action, target, alg.shrink)
        iterations = alg.schedule(reward, next_value, prob, hp.k)
        if compiling and self.grover:
            return grover_real(row, power, action, iterations)
        return amplify_real(row, power, action, iterations, self.consts)

    def _bookkeeping(self, st, active, obs, reward, next_obs, terminated, delta_v) -> None:
        """The tail of ``TabularLearner.step``, in place."""
        lr = self.learner
        st["episode_steps"].add_(active.to(torch.int64))
        st["episode_return"].add_(torch.where(active, reward, 0.0).to(torch.float32))
        st["episode_max_dv"].copy_(torch.maximum(st["episode_max_dv"], delta_v.abs().to(torch.float32)))
        truncated = st["episode_steps"] >= lr.max_episode_steps
        ended = active & (terminated | truncated)
        success = terminated & lr.goal_states[next_obs]
        E = lr.num_episodes
        at = (self.rows, st["episode"].clamp_max(E - 1))  # index_put_ on the [B, E] tables themselves,
        for key, value in (("steps", st["episode_steps"]), ("returns", st["episode_return"]), ("success", success)):
            table = st[key]  # not on a view, so that the compiled step updates them in place
            table.index_put_(at, torch.where(ended, value.to(table.dtype), table[at]))
        if lr.stop_tolerance is not None:
            converged = ended & (st["episode_max_dv"] <= lr.stop_tolerance)
            st["converged_episode"].copy_(torch.where(converged & (st["converged_episode"] < 0), st["episode"],
                                                      st["converged_episode"]))
            st["finished"].logical_or_(converged)
        st["episode"].add_(ended.to(torch.int64))
        st["finished"].logical_or_(st["episode"] >= E)
        obs.copy_(torch.where(ended, lr.hp.start_state, torch.where(active, next_obs, obs)))
        for key in ("episode_steps", "episode_return", "episode_max_dv"):
            st[key].masked_fill_(ended, 0)
        st["counter"].add_(1)


def compile_available() -> bool:
    """Whether ``torch.compile`` can be used here (a C++ compiler for Inductor's CPU code)."""
    try:
        import torch._inductor.config  # noqa: F401
    except Exception:  # noqa: BLE001
        return False
    return any(shutil.which(cxx) for cxx in ("g++", "c++", "clang++"))


def _compile(fn, dynamic: bool = False):
    """``torch.compile(fn, dynamic=dynamic)``, or ``fn`` itself when compilation is unavailable."""
    if not compile_available():
        return fn
    try:
        return torch.compile(fn, dynamic=dynamic, fullgraph=False)
    except Exception:  # noqa: BLE001
        return fn


__all__ = ["BACKENDS", "FusedStep", "MATCHED_SCHEDULES", "RNG_BLOCK", "amplify_real", "compile_available", "grover_real",
           "grover_scales", "is_matched", "matched_real", "phase_constants", "sample_columns", "scales_real",
           "supports"]
