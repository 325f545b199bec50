"""The fused fast path (qirl_torch.fast) against the readable path (TabularLearner.step) and the operator."""

import math

import pytest
import torch

from conftest import random_mdp, small_chain
from qirl_torch import GroverCap, Hyperparameters, MaxClamp, PaperSchedule, QiRL, QLearning, TabularLearner, TDControl
from qirl_torch import TruncatedSchedule
from qirl_torch.fast import FusedStep, amplify_real, compile_available, phase_constants
from qirl_torch.learner import COMPILE_MIN_BATCH, choose_backend
from qirl_torch.operator import _amplify

SCHEDULES = {"paper": PaperSchedule(), "truncated": TruncatedSchedule(), "grover_cap": GroverCap(TruncatedSchedule()),
             "max_clamp": MaxClamp(PaperSchedule(), 2)}


def make(name, mdp, dtype=torch.complex64):
    if name in SCHEDULES:
        return QiRL(SCHEDULES[name], dtype=dtype)
    kind, selection = name.split(":")
    return TDControl(mdp, selection) if kind == "td" else QLearning(mdp.action_mask, selection)


def hparams(n=6):
    return Hyperparameters.create(n, eta=torch.linspace(0.05, 0.5, n), seed=torch.arange(n) + 11,
                                  start_state=torch.arange(n) % 3, phi1=torch.linspace(0.2, 3.1, n),
                                  phi2=torch.linspace(3.1, 0.5, n), k=0.2, epsilon=0.2, temperature=1.5)


def assert_same_run(a, b, exact=True, atol=1e-6, total_steps=True):
    for key in ("steps", "returns", "success", "episodes_done", "converged_episode"):
        assert torch.equal(getattr(a, key), getattr(b, key)), key
    if total_steps:  # the finished-check runs every DONE_CHECK_EVERY steps of a run() call
        assert a.total_steps == b.total_steps
    for key in a.tables:
        if exact:
            assert torch.equal(a.tables[key], b.tables[key]), key
        else:
            torch.testing.assert_close(a.tables[key], b.tables[key], atol=atol, rtol=0, msg=key)


NAMES = list(SCHEDULES) + ["td:epsilon_greedy", "td:boltzmann", "q:epsilon_greedy", "q:boltzmann"]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("mdp_kind", ["chain", "stochastic"])
def test_fused_equals_readable_bit_for_bit(name, mdp_kind):
    mdp = small_chain() if mdp_kind == "chain" else random_mdp(seed=5)
    hp = hparams()
    runs = [TabularLearner(mdp, make(name, mdp), hp, 30, 25, backend=be).run() for be in ("readable", "fused")]
    assert runs[0].total_steps > 100
    assert_same_run(*runs)


def test_fused_equals_readable_complex128_float64_and_stopping_rule():
    mdp = random_mdp(seed=2)
    hp = hparams(5)
    kw = dict(value_dtype=torch.float64, stop_tolerance=0.05)
    runs = [TabularLearner(mdp, QiRL(dtype=torch.complex128), hp, 60, 20, backend=be, **kw).run()
            for be in ("readable", "fused")]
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


def test_backend_choice_and_errors():
    mdp = small_chain()
    assert choose_backend(QiRL(), 8, mdp.device) == "fused"
    assert choose_backend(object(), 8, mdp.device) == "readable"
    expected = "compiled" if compile_available() else "fused"
    assert choose_backend(QiRL(), COMPILE_MIN_BATCH, mdp.device) == expected
    with pytest.raises(ValueError, match="backend must be one of"):
        TabularLearner(mdp, QiRL(), Hyperparameters.create(1), 5, backend="fast")
    with pytest.raises(TypeError, match="does not support"):
        FusedStep(_FakeLearner())
    hp = Hyperparameters.create(2, phi1=math.pi, phi2=math.pi)
    assert TabularLearner(mdp, QiRL(), hp, 5).backend == "fused"


class _FakeLearner:
    algorithm = object()


@pytest.mark.skipif(not compile_available(), reason="torch.compile needs a C++ compiler (g++/clang++) for Inductor")
def test_compiled_step_matches_readable():
    """One small compiled run (compilation takes ~10-40 s on 2 cores): QiRL with per-learner phases."""
    mdp = small_chain()
    hp = hparams(8)
    ref = TabularLearner(mdp, QiRL(GroverCap(PaperSchedule())), hp, 12, 20, backend="readable").run()
    learner = TabularLearner(mdp, QiRL(GroverCap(PaperSchedule())), hp, 12, 20, backend="compiled")
    res = learner.run()
    assert learner._fused.compiled
    assert_same_run(ref, res, exact=False)
