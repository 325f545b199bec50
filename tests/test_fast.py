"""The fused fast path (qirl_torch.fast) against the readable path (TabularLearner.step) and the operator."""

import math
import os

import pytest
import torch

from conftest import random_mdp, small_chain
from oracles import assert_tables_close
from qirl_torch import GroverCap, Hyperparameters, MaxClamp, PaperSchedule, QiRL, QLearning, TabularLearner, TDControl
from qirl_torch import TruncatedSchedule
from qirl_torch.configs import MatchedQiRL, make_qirl
from qirl_torch.amplitudes import sample_categorical
from qirl_torch.fast import (FusedStep, amplify_real, compile_available, grover_real, grover_scales, matched_real,
                             phase_constants, sample_columns, supports)
from qirl_torch.learner import COMPILE_MIN_WORK, choose_backend
from qirl_torch.operator import _amplify, amplification_scales
from qirl_torch.phase_matching import ShrinkProbabilitySchedule, SignedTargetSchedule, TargetProbabilitySchedule

SCHEDULES = {"paper": PaperSchedule(), "truncated": TruncatedSchedule(), "grover_cap": GroverCap(TruncatedSchedule()),
             "max_clamp": MaxClamp(PaperSchedule(), 2)}


MATCHED = ("matched", "matched+shrink", "matched-soft")


def make(name, mdp, dtype=torch.complex64):
    if name in SCHEDULES:
        return QiRL(SCHEDULES[name], dtype=dtype)
    if name in MATCHED:
        return make_qirl(name, dtype=dtype)
    kind, selection = name.split(":")
    return TDControl(mdp, selection) if kind == "td" else QLearning(mdp.action_mask, selection)


def hparams(n=6):
    return Hyperparameters.create(n, eta=torch.linspace(0.05, 0.5, n), seed=torch.arange(n) + 11,
                                  start_state=torch.arange(n) % 3, phi1=torch.linspace(0.2, 3.1, n),
                                  phi2=torch.linspace(3.1, 0.5, n), k=0.2, epsilon=0.2, temperature=1.5)


def assert_same_run(a, b, exact=True, atol=1e-6, total_steps=True, prob_atol=1e-4):
    """Records equal; tables bit for bit (``exact``) or as :func:`oracles.assert_tables_close`."""
    for key in ("steps", "returns", "success", "episodes_done", "converged_episode"):
        assert torch.equal(getattr(a, key), getattr(b, key)), key
    if total_steps:  # the finished-check runs every DONE_CHECK_EVERY steps of a run() call
        assert a.total_steps == b.total_steps
    if exact:
        for key in a.tables:
            assert torch.equal(a.tables[key], b.tables[key]), key
    else:
        assert_tables_close(b.tables, a.tables, atol=atol, prob_atol=prob_atol)


NAMES = list(SCHEDULES) + list(MATCHED) + ["td:epsilon_greedy", "td:boltzmann", "q:epsilon_greedy", "q:boltzmann"]


#: Each algorithm/schedule on one MDP (alternating, so both kinds meet QiRL, MatchedQiRL and the baselines).
GRID = {name: ("chain", "stochastic")[i % 2] for i, name in enumerate(NAMES)}


@pytest.mark.parametrize("name", NAMES)
def test_fused_equals_readable_bit_for_bit(name):
    mdp_kind = GRID[name]
    mdp = small_chain() if mdp_kind == "chain" else random_mdp(seed=5)
    hp = hparams()
    episodes = 12 if mdp_kind == "chain" else 30  # the stochastic MDP's episodes are short
    learners = [TabularLearner(mdp, make(name, mdp), hp, episodes, 25, backend=be) for be in ("readable", "fused")]
    assert learners[1].backend == "fused"
    runs = [learner.run() for learner in learners]
    assert runs[0].total_steps > 100
    assert_same_run(*runs)


def test_matched_schedules_and_shrink_flags_bit_for_bit():
    """MatchedQiRL with each supported schedule type and shrink on/off, one learner set each."""
    mdp = random_mdp(seed=3)
    hp = hparams(6)
    for alg in (MatchedQiRL(SignedTargetSchedule(k=0.3, kappa_max=0.9, shrink_kappa_max=0.7), shrink=False),
                MatchedQiRL(TargetProbabilitySchedule(kappa_max=0.8), shrink=True)):
        runs = [TabularLearner(mdp, alg, hp, 10, 25, backend=be).run() for be in ("readable", "fused")]
        assert_same_run(*runs)


def test_support_rule_is_explicit():
    """Only exactly MatchedQiRL with a known schedule type is fused; anything else stays readable."""
    class Other(MatchedQiRL):
        def reinforce(self, rows, action, reward, next_value, prob, hp):
            return rows, torch.zeros_like(action)

    assert supports(make_qirl("matched")) and supports(make_qirl("matched+shrink"))
    for alg in (Other(), MatchedQiRL(ShrinkProbabilitySchedule()), MatchedQiRL(lambda r, v, p, k: p)):
        assert not supports(alg)
        assert TabularLearner(small_chain(), alg, Hyperparameters.create(2), 3, backend="fused").backend == "readable"


def test_fused_equals_readable_complex128_float64_and_stopping_rule():
    mdp = random_mdp(seed=2)
    hp = hparams(5)
    kw = dict(value_dtype=torch.float64, stop_tolerance=0.05)
    for alg in (QiRL(dtype=torch.complex128), make_qirl("matched+shrink", dtype=torch.complex128)):
        runs = [TabularLearner(mdp, alg, hp, 40, 20, backend=be, **kw).run() for be in ("readable", "fused")]
        assert_same_run(*runs, exact=False, atol=1e-12)  # records exact; complex128 rows to 1e-12


def test_readable_then_fused_continues_exactly():
    """Mixing paths on one learner (state is shared and updated in place) changes nothing."""
    mdp = random_mdp(seed=1)
    hp = hparams(4)
    full = TabularLearner(mdp, QiRL(GroverCap(PaperSchedule())), hp, 20, 30, backend="readable").run()
    mixed = TabularLearner(mdp, QiRL(GroverCap(PaperSchedule())), hp, 20, 30, backend="fused")
    for _ in range(37):
        mixed.step()
    res = mixed.run()
    assert_same_run(full, res, total_steps=False)


@pytest.mark.parametrize("dtype", [torch.complex64, torch.complex128])
def test_amplify_real_equals_amplify(dtype):
    g = torch.Generator().manual_seed(0)
    n, a = 3000, 5
    rows = torch.randn(n, a, dtype=dtype, generator=g)
    rows = torch.where(torch.rand(n, a, generator=g) < 0.2, 0, rows)
    rows[:, 0] += 0.1
    rows[: n // 3, 1] *= 50  # chosen probability close to one
    rows = rows / rows.abs().square().sum(-1, keepdim=True).sqrt()
    action = torch.randint(0, a, (n,), generator=g)
    action[: n // 3] = 1
    L = torch.randint(0, 12, (n,), generator=g)
    phi1 = torch.rand(n, generator=g, dtype=torch.float64) * math.pi
    phi2 = torch.rand(n, generator=g, dtype=torch.float64) * math.pi
    phi1[::4], phi2[::4] = math.pi, math.pi
    ref = _amplify(rows, action, L, phi1, phi2)
    r = torch.view_as_real(rows)
    out = torch.view_as_complex(amplify_real(r, r[..., 0].square() + r[..., 1].square(), action, L,
                                             phase_constants(phi1, phi2)).contiguous())
    torch.testing.assert_close(out, ref, atol=1e-6 if dtype == torch.complex64 else 1e-13, rtol=0)
    if dtype == torch.complex64:  # the same float32 operations: the same bits in all but rare rows
        assert (out == ref).all(-1).float().mean() > 0.99


def _random_rows(n, a, dtype, g):
    """Normalised rows with zeros, chosen probabilities near 1 and near 0, and exact g = 0 / g = 1 rows."""
    rows = torch.randn(n, a, dtype=dtype, generator=g)
    rows = torch.where(torch.rand(n, a, generator=g) < 0.2, 0, rows)
    rows[:, 0] += 0.1
    rows[: n // 3, 1] *= 50
    rows[n // 3: n // 2, 1] *= 1e-3
    rows[-10:, 2:] = 0
    rows[-5:, 1] = 0
    rows = rows / rows.abs().square().sum(-1, keepdim=True).sqrt()
    action = torch.randint(0, a, (n,), generator=g)
    action[: n // 2] = 1
    action[-10:] = 0  # g = 1 exactly (rows[-10:-5]) or close
    action[-5:] = 1  # g = 0 exactly
    return rows, action


def test_grover_scales_limits_and_closed_form():
    """eq. (12) against the general 2x2 algebra at phi1 = phi2 = pi, including g = 0 and g = 1."""
    g = torch.tensor([0.0, 1e-12, 0.1, 0.25, 0.5, 0.9, 1 - 1e-12, 1.0], dtype=torch.float64).repeat_interleave(4)
    L = torch.tensor([0, 1, 2, 7], dtype=torch.int64).repeat(8)
    pi = torch.full_like(g, math.pi)
    ref_g, ref_b = amplification_scales(g, 1 - g, L, pi, pi)
    f_g, f_b = grover_scales(g, 1 - g, L)
    # the limits at g = 0 and g = 1 too: float32 rows can give b = 0 with tiny nonzero other entries
    torch.testing.assert_close(f_g, ref_g.real, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(f_b, ref_b.real, rtol=1e-9, atol=1e-9)
    assert ref_g.imag.abs().max() < 1e-9 and ref_b.imag.abs().max() < 1e-9
    assert torch.equal(f_g[g == 1], (-1.0) ** L[g == 1].double())
    assert torch.equal(f_b[g == 1], (-1.0) ** L[g == 1].double() * (2 * L[g == 1] + 1))


@pytest.mark.parametrize("dtype", [torch.complex64, torch.complex128])
def test_real_layout_grover_and_matched_equal_complex_code(dtype):
    """grover_real / matched_real (the compiled step's forms, run eagerly) against the readable rules."""
    g = torch.Generator().manual_seed(1)
    n, a = 3000, 5
    rows, action = _random_rows(n, a, dtype, g)
    # complex128: rows with g ~ 1e-8 take L ~ 10^3 Grover iterations, which scale the float64 rounding of
    # the angle (the two codes compute it by different formulas) by ~L, and at g = 1/4, t = 1 (a
    # documented phase discontinuity of phase_matching) the relative phase differs by 6e-7 while the
    # probabilities agree to 1e-15: the amplitudes are checked at 1e-6, their moduli at 1e-12
    atol = 1e-6
    rows[5] = torch.tensor([1.0, 1.7e-4, 0, 0, 0], dtype=dtype)  # g = 1 - 3e-8: b = 0 in float32 sums
    rows[5] /= rows[5].abs().square().sum().sqrt()
    action[5] = 0
    r = torch.view_as_real(rows)
    power = r[..., 0].square() + r[..., 1].square()
    L = torch.randint(0, 12, (n,), generator=g)
    pi = torch.full((n,), math.pi, dtype=torch.float64)
    out = torch.view_as_complex(grover_real(r, power, action, L).contiguous())
    torch.testing.assert_close(out, _amplify(rows, action, L, pi, pi), atol=1e-6 if dtype == torch.complex64 else 1e-13,
                               rtol=0)
    hp = Hyperparameters.create(n, k=torch.rand(n, generator=g) * 0.5)
    reward, next_value = torch.randn(n, generator=g) * 30, torch.randn(n, generator=g) * 10
    prob = power.gather(-1, action.unsqueeze(-1)).squeeze(-1)
    for name in MATCHED:
        alg = make_qirl(name, dtype=dtype)
        ref, changed = alg.reinforce(rows, action, reward, next_value, prob, hp)
        assert changed.float().mean() > 0.3  # many rows amplified or shrunk, some with Grover iterations
        target = alg.target_schedule(reward, next_value, prob.double().clamp(0, 1), hp.k).double().clamp(0, 1)
        out = torch.view_as_complex(matched_real(r, power, action, target, alg.shrink).contiguous())
        torch.testing.assert_close(out, ref, atol=atol, rtol=0, msg=name)
        torch.testing.assert_close(out.abs(), ref.abs(), atol=1e-6 if dtype == torch.complex64 else 1e-12, rtol=0)


def test_backend_choice_and_errors():
    mdp = small_chain()
    assert choose_backend(QiRL(), 8, mdp.device) == "fused"
    assert choose_backend(make_qirl("matched"), 8, mdp.device) == "fused"
    assert choose_backend(object(), 8, mdp.device) == "readable"
    big = 4 * COMPILE_MIN_WORK // 3000  # a Fig. 4-sized run: thousands of learners x 3000 episodes
    assert choose_backend(QiRL(), big, mdp.device, num_episodes=1) == "fused"  # short: no compile by default
    expected = "compiled" if compile_available() else "fused"
    assert choose_backend(QiRL(), big, mdp.device, num_episodes=3000) == expected
    with pytest.raises(ValueError, match="backend must be one of"):
        TabularLearner(mdp, QiRL(), Hyperparameters.create(1), 5, backend="fast")
    with pytest.raises(TypeError, match="does not support"):
        FusedStep(_FakeLearner())
    hp = Hyperparameters.create(2, phi1=math.pi, phi2=math.pi)
    from qirl_torch import native

    expected = "native" if native.available() else "fused"  # auto: the C kernel wherever it applies
    assert TabularLearner(mdp, QiRL(), hp, 5).backend == expected
    # the default configuration (judged-action): the kernel, or the readable path, which the fused step is not
    assert TabularLearner(mdp, make_qirl(), hp, 5).backend == ("native" if native.available() else "readable")


class _FakeLearner:
    algorithm = object()


def test_compile_only_branches_run_eagerly(monkeypatch):
    """The branches the fused step takes only under torch.compile (hypot for |z|, cos/sin for polar,
    the unrolled sampler and scaling), run eagerly by pretending to compile, against the readable code."""
    g = torch.Generator().manual_seed(2)
    n, a = 2000, 4
    rows, action = _random_rows(n, a, torch.complex64, g)
    power = rows.real.square() + rows.imag.square()
    u = torch.rand(n, generator=g, dtype=torch.float64)
    assert torch.equal(sample_columns(power, u), sample_categorical(power, u))
    L = torch.randint(0, 6, (n,), generator=g)
    phi1 = torch.rand(n, generator=g, dtype=torch.float64) * math.pi
    phi2 = torch.rand(n, generator=g, dtype=torch.float64) * math.pi
    ref = _amplify(rows, action, L, phi1, phi2)
    monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)
    r = torch.view_as_real(rows)
    out = torch.view_as_complex(amplify_real(r, power, action, L, phase_constants(phi1, phi2)).contiguous())
    torch.testing.assert_close(out, ref, atol=1e-6, rtol=0)


#: Each case compiles once: 6 s with a warm Inductor cache, 30 s cold on 2 loaded cores. The default
#: run compiles the default configuration's family (matched + shrink: matched_real, the unrolled
#: sampler and scaling, the bookkeeping); QIRL_SLOW_TESTS=1 adds the paper's rule with per-learner
#: phases (the general 2x2 algebra) and at phases pi (grover_real). Their compile-only Python
#: branches are also covered eagerly by test_compile_only_branches_run_eagerly.
COMPILED_CASES = {
    "matched+shrink": (lambda: make_qirl("matched+shrink"), "pi", False),
    "paper+cap, per-learner phases": (lambda: QiRL(GroverCap(PaperSchedule())), "general", True),
    "paper, phases pi": (lambda: QiRL(PaperSchedule()), "pi", True),
}
SLOW = os.environ.get("QIRL_SLOW_TESTS") == "1"


@pytest.mark.skipif(not compile_available(), reason="torch.compile needs a C++ compiler (g++/clang++) for Inductor")
@pytest.mark.parametrize("case", list(COMPILED_CASES))
def test_compiled_step_matches_readable(case):
    make_alg, phases, slow = COMPILED_CASES[case]
    if slow and not SLOW:
        pytest.skip("one more compilation (20-30 s): set QIRL_SLOW_TESTS=1")
    mdp = small_chain()
    hp = hparams(8) if phases == "general" else Hyperparameters.create(8, eta=0.3, k=0.3, seed=torch.arange(8) + 3,
                                                                       start_state=torch.arange(8) % 3)
    ref = TabularLearner(mdp, make_alg(), hp, 12, 20, backend="readable").run()
    learner = TabularLearner(mdp, make_alg(), hp, 12, 20, backend="compiled")
    res = learner.run()
    assert learner._fused.compiled and learner._fused.grover == (phases == "pi")
    assert_same_run(ref, res, exact=False)
