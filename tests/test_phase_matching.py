"""Tests of qirl_torch.phase_matching against a dense-matrix oracle of eqs. (8)-(10), a numeric search
over phases and iteration counts, gradcheck and hypothesis properties."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qirl_torch import (
    ShrinkProbabilitySchedule,
    SignedTargetSchedule,
    TargetProbabilitySchedule,
    amplify,
    amplify_set,
    amplify_set_to,
    amplify_to,
    iterations_needed,
    matched_phase,
    shrink_to,
)

C128 = torch.complex128


# ----------------------------------------------------------------------------------------------
# Oracle: eqs. (8)-(10) as dense A x A complex128 matrices
# ----------------------------------------------------------------------------------------------


def dense_q(phi: torch.Tensor, good: torch.Tensor, phi1, phi2) -> torch.Tensor:
    """Q = -U P_1^{phi1} U^{-1} P_chi^{phi2} (eq. 8), U a unitary with U|1> = Phi, P_1 from eq. (9),
    P_chi from eq. (10) (with |Phi_g><Phi_g| / g). ``phi`` complex128 [A] normalised, good bool [A];
    phases floats (returns [A, A]) or float64 tensors [P] (returns [P, A, A])."""
    a = phi.shape[0]
    gen = torch.Generator().manual_seed(123)
    cols = torch.randn(a, a, dtype=C128, generator=gen)
    cols[:, 0] = phi
    u, r = torch.linalg.qr(cols)
    u[:, 0] = u[:, 0] * r[0, 0]  # |r00| = 1, so U stays unitary and U e_1 = Phi
    assert torch.allclose(u[:, 0], phi, atol=1e-12)
    phi1 = torch.as_tensor(phi1, dtype=torch.float64)
    phi2 = torch.as_tensor(phi2, dtype=torch.float64)
    e1 = torch.polar(torch.ones_like(phi1), phi1)[..., None, None]
    e2 = torch.polar(torch.ones_like(phi2), phi2)[..., None, None]
    eye = torch.eye(a, dtype=C128)
    one = torch.zeros(a, a, dtype=C128)
    one[0, 0] = 1
    p1 = eye - (1 - e1) * one  # I - (1 - e1)|1><1|
    phi_g = torch.where(good, phi, 0)
    g = phi_g.abs().square().sum()
    p_chi = eye - (1 - e2) / g * torch.outer(phi_g, phi_g.conj())
    return -u @ p1 @ u.conj().T @ p_chi


def oracle_amplify_to(x: torch.Tensor, good: torch.Tensor, grover_steps: int, phase_fn) -> torch.Tensor:
    """Q(pi, pi)^L about x (matrix power), then one Q(phi, phi) about the result, with phi given
    by ``phase_fn(g_L)``, times the global phase -e^{-i phi} that amplify_to documents."""
    y = torch.linalg.matrix_power(dense_q(x, good, math.pi, math.pi), grover_steps) @ x
    g_l = y[good].abs().square().sum().item()
    phi = phase_fn(g_l)
    return -complex(math.cos(phi), -math.sin(phi)) * (dense_q(y, good, phi, phi) @ y)


def random_rows(batch, a, dtype=C128, seed=0, masked=None):
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(*batch, a, dtype=C128, generator=gen)
    if masked is not None:
        x = torch.where(masked, 0, x)
    x = x / x.abs().square().sum(-1, keepdim=True).sqrt()
    return x.to(dtype)


def row_with_prob(g: float, a: int, action: int, seed: int) -> torch.Tensor:
    """A normalised complex128 row of length a with |x[action]|^2 = g and random phases elsewhere."""
    x = random_rows((), a, seed=seed)
    rest = x.clone()
    rest[action] = 0
    rest = rest / rest.norm() * math.sqrt(1 - g)
    rest[action] = math.sqrt(g) * x[action] / x[action].abs()
    return rest


def prob(x: torch.Tensor, action) -> torch.Tensor:
    return x.abs().square().gather(-1, torch.as_tensor(action).unsqueeze(-1)).squeeze(-1).to(torch.float64)


# ----------------------------------------------------------------------------------------------
# Oracle checks
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("g", [0.01, 0.04, 0.1, 0.2, 0.26, 0.5, 0.9])
@pytest.mark.parametrize("t", [0.05, 0.3, 0.61, 0.97, 1.0])
def test_amplify_to_matches_dense_oracle(g, t):
    a, action = 5, 2
    x = row_with_prob(g, a, action, seed=int(g * 1000))
    good = torch.zeros(a, dtype=torch.bool)
    good[action] = True
    out = amplify_to(x, torch.tensor(action), t)
    n = int(iterations_needed(g, t))
    if t <= g:
        assert n == 0
        assert torch.equal(out, x)
        return
    ref = oracle_amplify_to(x, good, n - 1, lambda g_l: float(matched_phase(g_l, t)))
    torch.testing.assert_close(out, ref, atol=1e-12, rtol=0)
    assert abs(prob(out, action).item() - t) < 1e-12


def test_one_matched_step_reaches_every_target_when_g_at_least_quarter():
    """g >= 1/4: one dense Q(phi, phi) with the matched phase lands on t, for t on a grid in [g, 1]."""
    a, action = 4, 1
    good = torch.zeros(a, dtype=torch.bool)
    good[action] = True
    for g in (0.25, 0.3, 0.5, 0.75, 0.99):
        x = row_with_prob(g, a, action, seed=7)
        for t in torch.linspace(g, 1, 9).tolist():
            assert int(iterations_needed(g, t)) == (1 if t > g else 0)
            phi = float(matched_phase(g, t))
            y = dense_q(x, good, phi, phi) @ x
            assert abs(y[action].abs().square().item() - t) < 1e-12


def test_matched_phase_endpoints():
    # t = 1 from g >= 1/4: cos phi = 1 - 1/(2g) (the vertex of the quadratic).
    for g in (0.25, 0.4, 0.8):
        assert math.isclose(float(matched_phase(g, 1.0)), math.acos(1 - 1 / (2 * g)), abs_tol=1e-7)
    assert float(matched_phase(0.25, 1.0)) == pytest.approx(math.pi, abs=1e-7)
    # t = g, t < g, g = 0: phase 0; g < 1/4 beyond one step: pi (Grover, best one step).
    assert float(matched_phase(0.3, 0.3)) == 0.0
    assert float(matched_phase(0.3, 0.1)) == 0.0
    assert float(matched_phase(0.0, 0.5)) == 0.0
    assert float(matched_phase(0.1, 0.9)) == pytest.approx(math.pi)
    # Exactly at the Grover value g (3 - 4g)^2 the phase is pi.
    assert float(matched_phase(0.1, 0.1 * 2.6**2)) == pytest.approx(math.pi, abs=1e-6)


def test_amplify_set_matches_dense_oracle():
    gen = torch.Generator().manual_seed(5)
    for trial in range(20):
        a = 2 + trial % 6
        x = random_rows((), a, seed=100 + trial)
        good = torch.rand(a, generator=gen) < 0.5
        good[trial % a] = True
        phi1, phi2 = (torch.rand(2, generator=gen) * math.pi).tolist()
        iters = trial % 4
        out = amplify_set(x, good, iters, phi1, phi2)
        ref = torch.linalg.matrix_power(dense_q(x, good, phi1, phi2), iters) @ x
        torch.testing.assert_close(out, ref, atol=1e-12, rtol=0)


def test_amplify_set_single_action_equals_amplify():
    x = random_rows((6,), 5, seed=3)
    action = torch.tensor([0, 1, 2, 3, 4, 0])
    good = torch.nn.functional.one_hot(action, 5).bool()
    phi1 = torch.linspace(0.1, 3.0, 6, dtype=torch.float64)
    torch.testing.assert_close(amplify_set(x, good, 3, phi1, 2.0), amplify(x, action, 3, phi1, 2.0), atol=1e-13, rtol=0)


@pytest.mark.parametrize("g", [0.3, 0.6, 0.8, 0.95, 0.99])
@pytest.mark.parametrize("t", [0.0, 0.01, 0.2, 0.5, 0.7])
def test_shrink_to_matches_dense_oracle_on_complement(g, t):
    a, action = 6, 3
    x = row_with_prob(g, a, action, seed=int(g * 100))
    out = shrink_to(x, torch.tensor(action), t)
    if t >= g:
        assert torch.equal(out, x)
        return
    bad = torch.ones(a, dtype=torch.bool)
    bad[action] = False
    n = int(iterations_needed(1 - g, 1 - t))
    assert n >= 1
    ref = oracle_amplify_to(x, bad, n - 1, lambda g_l: float(matched_phase(g_l, 1 - t)))
    torch.testing.assert_close(out, ref, atol=1e-12, rtol=0)
    assert abs(prob(out, action).item() - t) < 1e-12
    # Through amplify_to(shrink=True): the same result.
    torch.testing.assert_close(amplify_to(x, torch.tensor(action), t, shrink=True), out, atol=0, rtol=0)


# ----------------------------------------------------------------------------------------------
# Numeric search over phases and iteration counts
# ----------------------------------------------------------------------------------------------


def _search_ranges(x, good, max_grover, n_phi=2001):
    """For L = 0..max_grover Grover steps about x followed by one Q(phi, phi) about the result,
    phi on a grid over [0, pi]: the [min, max] of the good set's probability over the grid."""
    phis = torch.linspace(0, math.pi, n_phi, dtype=torch.float64)
    ranges = []
    for steps in range(max_grover + 1):
        y = torch.linalg.matrix_power(dense_q(x, good, math.pi, math.pi), steps) @ x
        z = dense_q(y, good, phis, phis) @ y  # [n_phi, A]
        probs = z[:, good].abs().square().sum(-1)
        ranges.append((probs.min().item(), probs.max().item()))
    return ranges


@pytest.mark.parametrize("g", [0.02, 0.07, 0.15, 0.3, 0.7])
def test_closed_form_against_phase_search(g):
    a, action = 4, 0
    x = row_with_prob(g, a, action, seed=11)
    good = torch.zeros(a, dtype=torch.bool)
    good[action] = True
    ranges = _search_ranges(x, good, max_grover=3)
    # One step: the search never exceeds the claimed one-step reach (1, or the Grover value).
    reach = 1.0 if g >= 0.25 else g * (3 - 4 * g) ** 2
    assert ranges[0][1] <= reach + 1e-12
    assert ranges[0][1] >= reach - 1e-5
    checked = 0
    for t in torch.linspace(0.005, 1, 100, dtype=torch.float64).tolist():
        if t <= g:
            continue
        reachable = [L for L, (lo, hi) in enumerate(ranges) if lo <= t <= hi]
        if not reachable:
            continue
        l_search = reachable[0]
        out = amplify_to(x, torch.tensor(action), t)
        assert abs(prob(out, action).item() - t) < 1e-6
        l_closed = int(iterations_needed(g, t)) - 1
        assert l_closed <= l_search
        near_boundary = l_search > 0 and abs(t - ranges[l_search - 1][1]) < 1e-3
        if not near_boundary:
            assert l_closed == l_search
        checked += 1
    assert checked >= 25


def test_best_effort_under_max_iterations_matches_search():
    g, a, action = 0.01, 4, 2  # g_1 = sin^2(3 theta) < 1/4: two applications reach about 0.61
    x = row_with_prob(g, a, action, seed=2)
    good = torch.zeros(a, dtype=torch.bool)
    good[action] = True
    ranges = _search_ranges(x, good, max_grover=1)
    for cap, best in ((1, ranges[0][1]), (2, ranges[1][1])):
        out = amplify_to(x, torch.tensor(action), 1.0, max_iterations=cap)
        assert int(iterations_needed(g, 1.0, max_iterations=cap)) == cap
        assert abs(prob(out, action).item() - best) < 1e-6
        assert prob(out, action).item() < 1.0 - 1e-3


def test_iterations_needed_closed_form_vs_loop():
    """The closed form L = ceil((tau/(3 theta) - 1)/2) is the least L with reach(g_L) >= t."""
    gen = torch.Generator().manual_seed(9)
    g = torch.rand(400, generator=gen, dtype=torch.float64) ** 4 * 0.3 + 1e-6
    t = g + torch.rand(400, generator=gen, dtype=torch.float64) * (1 - g)
    n = iterations_needed(g, t)
    for gi, ti, ni in zip(g.tolist(), t.tolist(), n.tolist()):
        theta = math.asin(math.sqrt(gi))
        steps = 0
        while True:
            g_l = math.sin((2 * steps + 1) * theta) ** 2
            if g_l >= 0.25 or g_l * (3 - 4 * g_l) ** 2 >= ti:
                break
            steps += 1
        assert ni == steps + 1


# ----------------------------------------------------------------------------------------------
# Special values
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.complex64, torch.complex128])
def test_masked_actions_stay_exactly_zero(dtype):
    gen = torch.Generator().manual_seed(4)
    masked = torch.rand(16, 7, generator=gen) < 0.4
    masked[:, 0] = False
    x = random_rows((16,), 7, dtype=dtype, seed=4, masked=masked)
    action = torch.zeros(16, dtype=torch.int64)
    t = torch.rand(16, generator=gen, dtype=torch.float64)
    good = ~masked & (torch.rand(16, 7, generator=gen) < 0.5)
    good[:, 0] = True
    outs = [
        amplify_to(x, action, t),
        amplify_to(x, action, t, shrink=True),
        shrink_to(x, action, t * prob(x, action)),
        amplify_to(x, action, 1.0),
        amplify_set_to(x, good, t),
        amplify_set(x, good, 2, 1.0, 2.5),
    ]
    for out in outs:
        assert out.dtype == dtype
        assert (out.real[masked] == 0).all() and (out.imag[masked] == 0).all()


def test_g_zero_and_g_one_returned_unchanged():
    x = torch.tensor([[0, 0.6, 0.8j], [1, 0, 0], [0.6, 0, -0.8]], dtype=C128)
    action = torch.tensor([0, 0, 1])
    for t in (0.0, 0.5, 1.0):
        out = amplify_to(x, action, t)
        assert torch.equal(out, x)  # g = 0 (rows 0, 2) and g = 1 (row 1)
    # Shrinking an action of probability 1: the complement has probability 0, nothing to amplify.
    assert torch.equal(shrink_to(x[1:2], action[1:2], 0.3), x[1:2])
    # Shrinking an action of probability 0 to 0: unchanged.
    assert torch.equal(shrink_to(x[0:1], action[0:1], 0.0), x[0:1])


def test_target_equal_or_below_g_is_identity():
    x = random_rows((5,), 4, seed=6)
    action = torch.tensor([0, 1, 2, 3, 0])
    g = prob(x, action)
    # t = g up to round-off in g: the output is continuous there (phase sqrt(t - g) ~ 1e-8).
    torch.testing.assert_close(amplify_to(x, action, g), x, atol=1e-6, rtol=0)
    torch.testing.assert_close(shrink_to(x, action, g), x, atol=1e-6, rtol=0)
    torch.testing.assert_close(amplify_to(x, action, g + 1e-9), x, atol=1e-3, rtol=0)
    assert torch.equal(amplify_to(x, action, g * 0.5), x)
    assert torch.equal(shrink_to(x, action, (g + 1) / 2), x)
    assert torch.equal(iterations_needed(g, g), torch.zeros(5, dtype=torch.int64))


def test_target_one_sets_the_rest_exactly_to_zero():
    x = random_rows((6,), 5, seed=8)
    action = torch.tensor([0, 1, 2, 3, 4, 0])
    out = amplify_to(x, action, 1.0)
    chosen = torch.nn.functional.one_hot(action, 5).bool()
    assert (out[~chosen] == 0).all()
    assert torch.allclose(prob(out, action), torch.ones(6, dtype=torch.float64), atol=1e-14, rtol=0)
    # And shrinking to 0 sets the action exactly to zero.
    out = shrink_to(x, action, 0.0)
    assert (out[chosen] == 0).all()


def test_two_action_uniform_state_now_changes():
    """At phi = pi a 2-action uniform state never changes (notes); phase matching moves it."""
    x = torch.tensor([1, 1], dtype=C128) / math.sqrt(2)
    assert torch.allclose(amplify(x, torch.tensor(0), 1).abs().square(), torch.tensor([0.5, 0.5], dtype=torch.float64))
    out = amplify_to(x, torch.tensor(0), 0.8)
    assert abs(out[0].abs().square().item() - 0.8) < 1e-14


def test_small_g_needs_several_iterations_and_reaches_target():
    x = row_with_prob(1e-4, 3, 1, seed=1)
    out = amplify_to(x, torch.tensor(1), 0.999)
    assert int(iterations_needed(1e-4, 0.999)) > 20
    assert abs(prob(out, 1).item() - 0.999) < 1e-12


# ----------------------------------------------------------------------------------------------
# Batching, dtypes, gradients
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.complex64, torch.complex128])
def test_batched_equals_per_row_loop(dtype):
    gen = torch.Generator().manual_seed(10)
    masked = torch.rand(3, 8, 6, generator=gen) < 0.3
    masked[..., 2] = False
    x = random_rows((3, 8), 6, dtype=dtype, seed=10, masked=masked)
    action = torch.full((3, 8), 2, dtype=torch.int64)
    t = torch.rand(3, 8, generator=gen, dtype=torch.float64)
    for shrink in (False, True):
        batched = amplify_to(x, action, t, shrink=shrink)
        for i in range(3):
            for j in range(8):
                row = amplify_to(x[i, j], action[i, j], t[i, j], shrink=shrink)
                # Identical up to a few ulps (reductions may vectorise differently).
                torch.testing.assert_close(batched[i, j], row, atol=4 * torch.finfo(dtype).eps, rtol=0)
    # Rows need different iteration counts in one call.
    assert len(set(iterations_needed(prob(x, action), t).flatten().tolist())) > 1


@pytest.mark.parametrize("dtype, tol", [(torch.complex64, 1e-5), (torch.complex128, 1e-13)])
def test_dtypes_preserved_and_targets_met(dtype, tol):
    x = random_rows((50,), 6, dtype=dtype, seed=12)
    gen = torch.Generator().manual_seed(12)
    action = torch.randint(0, 6, (50,), generator=gen)
    t = torch.rand(50, generator=gen, dtype=torch.float64)
    out = amplify_to(x, action, t, shrink=True)
    assert out.dtype == dtype and out.shape == x.shape
    assert (prob(out, action) - t).abs().max() < tol
    assert (out.abs().square().sum(-1).double() - 1).abs().max() < tol
    assert not x.data_ptr() == out.data_ptr()


def _normalised(x):
    return x / x.abs().square().sum(-1, keepdim=True).sqrt()


def test_gradcheck_amplify_to():
    # Rows: g < 1/4 needing Grover steps, g < 1/4 one step, g > 1/4; a masked entry. Away from
    # t = g, t = 1 and the iteration-count boundaries.
    x = torch.stack(
        [
            row_with_prob(0.005, 4, 0, 0),
            row_with_prob(0.02, 4, 0, 1),
            row_with_prob(0.1, 4, 1, 2),
            row_with_prob(0.4, 4, 2, 3),
        ]
    )
    x[2, 3] = 0
    x = _normalised(x)
    action = torch.tensor([0, 0, 1, 2])
    t = torch.tensor([0.9, 0.9, 0.35, 0.8], dtype=torch.float64)
    assert iterations_needed(prob(x, action), t).tolist() == [4, 2, 1, 1]
    fn = lambda x, t: amplify_to(_normalised(x), action, t)  # noqa: E731
    assert torch.autograd.gradcheck(fn, (x.clone().requires_grad_(), t.clone().requires_grad_()))


def test_gradcheck_shrink_and_set():
    x = torch.stack([row_with_prob(0.9, 5, 0, 4), row_with_prob(0.5, 5, 3, 5)])
    action = torch.tensor([0, 3])
    t = torch.tensor([0.2, 0.3], dtype=torch.float64)
    fn = lambda x, t: shrink_to(_normalised(x), action, t)  # noqa: E731
    assert torch.autograd.gradcheck(fn, (x.clone().requires_grad_(), t.clone().requires_grad_()))
    good = torch.tensor([[True, False, True, False, False], [False, True, False, False, True]])
    fn = lambda x, t: amplify_set_to(_normalised(x), good, t)  # noqa: E731
    t = torch.tensor([0.97, 0.9], dtype=torch.float64)
    assert torch.autograd.gradcheck(fn, (x.clone().requires_grad_(), t.clone().requires_grad_()))


def test_gradients_finite_at_special_points():
    x = torch.stack([row_with_prob(0.3, 4, 0, 1), row_with_prob(0.3, 4, 0, 2), torch.tensor([0, 1, 0, 0], dtype=C128)])
    x = x.clone().requires_grad_()
    t = torch.tensor([1.0, 0.3, 0.5], dtype=torch.float64, requires_grad=True)
    out = amplify_to(x, torch.zeros(3, dtype=torch.int64), t)
    (out.abs().square()[:, 0].sum() + out.real.sum()).backward()
    assert torch.isfinite(x.grad.real).all() and torch.isfinite(x.grad.imag).all()
    assert torch.isfinite(t.grad).all()


# ----------------------------------------------------------------------------------------------
# Property-based tests
# ----------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    batch=st.integers(1, 4),
    a=st.integers(1, 8),
    dtype=st.sampled_from([torch.complex64, torch.complex128]),
    shrink=st.booleans(),
    target=st.floats(0.0, 1.0),
)
def test_property_valid_inputs(seed, batch, a, dtype, shrink, target):
    gen = torch.Generator().manual_seed(seed)
    masked = torch.rand(batch, a, generator=gen) < 0.3
    action = torch.randint(0, a, (batch,), generator=gen)
    masked[torch.arange(batch), (action + 1) % a] = False  # at least one valid action per row
    x = random_rows((batch,), a, dtype=dtype, seed=seed, masked=masked)
    t = torch.full((batch,), target, dtype=torch.float64)
    t[0] = torch.rand((), generator=gen, dtype=torch.float64)
    g = prob(x, action)
    chosen = torch.nn.functional.one_hot(action, a).bool()
    g_zero = (x[chosen] == 0)
    others_zero = torch.where(chosen, 0, x).abs().sum(-1) == 0  # g = 1 exactly
    out = amplify_to(x, action, t, shrink=shrink)
    tol = 2e-5 if dtype == torch.complex64 else 1e-12
    assert out.dtype == dtype
    assert torch.isfinite(torch.view_as_real(out)).all()
    assert (out.abs().square().sum(-1).double() - 1).abs().max() < tol
    assert (out[masked] == 0).all()
    up = (t > g) & ~g_zero  # amplify the action
    down = (t < g) & ~others_zero & shrink  # amplify the complement
    expected = torch.where(up | down, t, g)
    assert (prob(out, action) - expected).abs().max() < tol


@settings(max_examples=40, deadline=None)
@given(
    bad=st.one_of(
        st.floats(max_value=-1e-9, allow_infinity=True, allow_nan=False),
        st.floats(min_value=1 + 1e-9, allow_infinity=True, allow_nan=False),
        st.just(float("nan")),
    ),
    as_tensor=st.booleans(),
)
def test_property_invalid_targets_raise_clear_errors(bad, as_tensor):
    x = random_rows((3,), 4, seed=0)
    action = torch.tensor([0, 1, 2])
    target = torch.tensor([0.5, bad, 0.2], dtype=torch.float64) if as_tensor else bad
    for fn in (amplify_to, shrink_to):
        with pytest.raises(ValueError, match="target_prob must lie in \\[0, 1\\]") as err:
            fn(x, action, target)
        assert ("nan" if math.isnan(bad) else f"{bad:g}") in str(err.value)


def test_invalid_inputs_raise_clear_errors():
    x = random_rows((3,), 4, seed=0)
    action = torch.tensor([0, 1, 2])
    with pytest.raises(TypeError, match="complex64 or complex128"):
        amplify_to(x.real, action, 0.5)
    with pytest.raises(ValueError, match="normalised"):
        amplify_to(x * 1.1, action, 0.5)
    bad = x.clone()
    bad[1, 2] = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        amplify_to(bad, action, 0.5)
    with pytest.raises(ValueError, match=r"action must have shape \(3,\)"):
        amplify_to(x, action[:2], 0.5)
    with pytest.raises(ValueError, match=r"action must lie in \[0, 4\), got 4"):
        amplify_to(x, torch.tensor([0, 4, 1]), 0.5)
    with pytest.raises(TypeError, match="action must be an integer tensor"):
        amplify_to(x, action.float(), 0.5)
    with pytest.raises(ValueError, match="does not broadcast"):
        amplify_to(x, action, torch.full((2,), 0.5, dtype=torch.float64))
    with pytest.raises(TypeError, match="target_prob must be a real floating tensor"):
        amplify_to(x, action, torch.tensor([1, 0, 1]))
    with pytest.raises(TypeError, match="target_prob must be a float"):
        amplify_to(x, action, "0.5")
    with pytest.raises(ValueError, match="max_iterations must be >= 1, got 0"):
        amplify_to(x, action, 0.5, max_iterations=0)
    with pytest.raises(TypeError, match="good_mask must be a bool tensor"):
        amplify_set_to(x, torch.ones(3, 4), 0.5)
    with pytest.raises(ValueError, match="good_mask must have the shape"):
        amplify_set_to(x, torch.ones(3, 3, dtype=torch.bool), 0.5)
    with pytest.raises(ValueError, match="phi1 must lie in"):
        amplify_set(x, torch.ones(3, 4, dtype=torch.bool), 1, phi1=4.0)
    with pytest.raises(ValueError, match="iterations must be >= 0, got -1"):
        amplify_set(x, torch.ones(3, 4, dtype=torch.bool), -1)
    with pytest.raises(ValueError, match="g must lie in"):
        matched_phase(1.5, 0.5)
    if torch.cuda.is_available():
        with pytest.raises(ValueError, match="target_prob is on"):
            amplify_to(x, action, torch.full((3,), 0.5, dtype=torch.float64, device="cuda"))


# ----------------------------------------------------------------------------------------------
# Schedules
# ----------------------------------------------------------------------------------------------


def test_target_schedule_formula_and_clipping():
    sched = TargetProbabilitySchedule(k=0.01)
    r = torch.tensor([-1.0, 100.0, 50.0, -1.0, 300.0])
    v = torch.tensor([0.0, 0.0, 20.0, -5.0, 0.0])
    g = torch.tensor([0.2, 0.5, 0.1, 0.4, 0.3], dtype=torch.float64)
    out = sched(r, v, g)
    expected = torch.tensor([0.2, 1.0, 0.1 + 0.7 * 0.9, 0.4, 1.0], dtype=torch.float64)
    torch.testing.assert_close(out, expected)
    assert out.dtype == torch.float64
    torch.testing.assert_close(sched(r, v, g, k=0.001)[2], torch.tensor(0.1 + 0.07 * 0.9, dtype=torch.float64))
    capped = TargetProbabilitySchedule(k=0.01, kappa_max=0.5)
    assert capped(100.0, 0.0, 0.5).item() == pytest.approx(0.75)
    with pytest.raises(ValueError, match="kappa_max must lie in"):
        TargetProbabilitySchedule(kappa_max=1.5)
    with pytest.raises(ValueError, match="k must lie in"):
        TargetProbabilitySchedule(k=-0.1)


def test_shrink_and_signed_schedules():
    down = ShrinkProbabilitySchedule(k=0.01)
    assert down(-50.0, 0.0, 0.4).item() == pytest.approx(0.2)
    assert down(-500.0, 0.0, 0.4).item() == 0.0
    assert down(10.0, 0.0, 0.4).item() == pytest.approx(0.4)
    signed = SignedTargetSchedule(k=0.01)
    r = torch.tensor([50.0, -50.0, 0.0])
    g = torch.tensor([0.4, 0.4, 0.4], dtype=torch.float64)
    torch.testing.assert_close(signed(r, 0.0, g), torch.tensor([0.7, 0.2, 0.4], dtype=torch.float64))


def test_signed_schedule_with_amplify_to_moves_probabilities_both_ways():
    x = torch.full((3, 4), 0.5, dtype=C128)
    action = torch.tensor([0, 1, 2])
    g = prob(x, action)
    target = SignedTargetSchedule(k=0.01)(torch.tensor([60.0, -60.0, 0.0]), torch.zeros(3), g)
    out = amplify_to(x, action, target, shrink=True)
    torch.testing.assert_close(prob(out, action), torch.tensor([0.25 + 0.6 * 0.75, 0.25 * 0.4, 0.25], dtype=torch.float64))
    assert torch.equal(out[2], x[2])


def test_operator_scales_regular_at_g_zero_and_one():
    """Regression for the fix in operator.amplification_scales: at g = 0 and g = 1 with phi1 = phi2
    (sin w = 0) the factors equal their limits (Grover: f_g -> 2L+1 at g -> 0) and gradients of
    amplify are finite, not NaN."""
    from qirl_torch import amplification_scales

    pi = torch.tensor(math.pi, dtype=torch.float64)
    for steps in range(4):
        for g, near in ((0.0, 1e-13), (1.0, 1 - 1e-13)):
            g0, g1 = torch.tensor(g, dtype=torch.float64), torch.tensor(near, dtype=torch.float64)
            exact = torch.stack(amplification_scales(g0, 1 - g0, torch.tensor(steps), pi, pi))
            limit = torch.stack(amplification_scales(g1, 1 - g1, torch.tensor(steps), pi, pi))
            torch.testing.assert_close(exact, limit, atol=1e-6, rtol=0)
    x = torch.tensor([0, 0.6, 0.8j], dtype=C128, requires_grad=True)
    amplify(x, torch.tensor(0), 2).real.sum().backward()
    assert torch.isfinite(torch.view_as_real(x.grad)).all()
