"""The native backend (qirl_torch.native: whole learners in C) against the readable path."""

import dataclasses
import math

import pytest
import torch

from conftest import random_mdp, small_chain
from qirl_envs import load_markov58
from qirl_torch import Hyperparameters, QiRL, TabularLearner
from qirl_torch import native
from qirl_torch.configs import make_qirl
from qirl_torch.learner import choose_backend
from test_fast import GRID, assert_same_run, hparams, make

pytestmark = pytest.mark.skipif(not native.available(), reason="the native backend needs a C compiler (cc)")


def pair(mdp, name, hp, episodes=12, max_steps=20, **kw):
    ref = TabularLearner(mdp, make(name, mdp), hp, episodes, max_steps, backend="readable", **kw)
    nat = TabularLearner(mdp, make(name, mdp), hp, episodes, max_steps, backend="native", **kw)
    return ref, nat


#: Every algorithm with the per-learner phases of test_fast.hparams; QiRL also at phases pi.
CASES = [(name, "per-learner") for name in GRID] + [(name, "pi") for name in GRID if ":" not in name]


@pytest.mark.parametrize("name,phases", CASES)
def test_native_run_equals_readable(name, phases):
    """Short runs, every algorithm and schedule, on a deterministic and a stochastic MDP: records
    equal, tables to 1e-6 (libm's transcendentals, not ATen's, so not bit for bit)."""
    hp = hparams(8)
    if phases == "pi":
        hp = Hyperparameters.create(8, eta=torch.linspace(0.05, 0.5, 8), seed=torch.arange(8) + 3, k=0.2,
                                    start_state=torch.arange(8) % 3, phi1=math.pi, phi2=math.pi)
    for mdp in (small_chain(), random_mdp()):
        ref, nat = pair(mdp, name, hp)
        assert nat.backend == "native"
        if phases == "pi":  # Grover factors by recurrence (L <= 16) or eq. (12), not the 2x2 algebra
            assert_every_step_agrees(ref, nat, 240)
            continue
        assert_same_run(ref.run(), nat.run(), exact=False)
        assert ref.counter == nat.counter


def assert_every_step_agrees(ref, nat, steps):
    """Lockstep oracle: from the readable learner's state, one native step equals one readable step
    (state and records exactly, tables to 1e-6). Step by step, because the paper's rule amplifies
    last-bit differences over a run (on the random MDP with k = 0.2: 5e-16 per step grows to 1e-3
    in 80 steps, measured), so whole runs of it agree only while no sample lands in between."""
    for _ in range(steps):
        nat.load_state_dict(ref.state_dict())
        ref.run(max_steps=1)
        nat.run(max_steps=1)
        for key in ("obs", "episode", "episode_steps", "steps", "returns", "success", "finished", "counter"):
            assert torch.equal(ref.state[key], nat.state[key]), key
        for key in ref.tables:
            torch.testing.assert_close(ref.tables[key], nat.tables[key], atol=1e-6, rtol=0, msg=key)


@pytest.mark.parametrize("config", ["paper", "matched+shrink"])
def test_every_step_agrees_on_the_chain(config):
    """300 lockstep steps on the 58-state chain, 24 learners, each from the readable state."""
    mdp = load_markov58()
    hp = Hyperparameters.grid(eta=[0.01, 0.06, 0.12], start_state=[1, 15, 19, 24], seed=range(2))
    ref = TabularLearner(mdp, make_qirl(config), hp, 50, 100, backend="readable")
    nat = TabularLearner(mdp, make_qirl(config), hp, 50, 100, backend="native")
    assert_every_step_agrees(ref, nat, 300)


def test_learner_in_any_batch_and_any_threads_is_the_same():
    """Learner b of a batch equals learner b run alone, bit for bit, with 1 or 2 threads."""
    mdp = load_markov58()
    hp = Hyperparameters.grid(eta=[0.02, 0.1], start_state=[1, 24], seed=range(20))
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        full = TabularLearner(mdp, make_qirl("paper"), hp, 30, 200, backend="native").run()
        torch.set_num_threads(1)
        again = TabularLearner(mdp, make_qirl("paper"), hp, 30, 200, backend="native").run()
    finally:
        torch.set_num_threads(threads)
    assert_same_run(full, again)
    for b in (0, 37, 79):
        one = TabularLearner(mdp, make_qirl("paper"), hp.select(slice(b, b + 1)), 30, 200, backend="native").run()
        assert torch.equal(one.steps[0], full.steps[b]) and torch.equal(one.returns[0], full.returns[b])
        for key in one.tables:
            assert torch.equal(one.tables[key][0], full.tables[key][b]), key


def test_segments_and_checkpoints_resume_exactly(tmp_path):
    mdp = small_chain()
    hp = hparams(8)
    whole = TabularLearner(mdp, make("matched+shrink", mdp), hp, 40, 20, backend="native").run()
    pieces = TabularLearner(mdp, make("matched+shrink", mdp), hp, 40, 20, backend="native")
    for _ in range(7):
        pieces.run(max_steps=13)
    assert_same_run(whole, pieces.run(), total_steps=False)  # total_steps counts from each run() call
    path = str(tmp_path / "native.pt")
    first = TabularLearner(mdp, make("matched+shrink", mdp), hp, 40, 20, backend="native")
    first.run(max_steps=50, checkpoint_path=path, checkpoint_every=16)
    resumed = TabularLearner(mdp, make("matched+shrink", mdp), hp, 40, 20, backend="native")
    resumed.load_checkpoint(path)
    assert resumed.counter == 50
    assert_same_run(whole, resumed.run(), total_steps=False)


def test_stopping_rule():
    mdp = small_chain()
    hp = hparams(8)
    ref, nat = pair(mdp, "td:epsilon_greedy", hp, episodes=200, stop_tolerance=0.05)
    a, b = ref.run(), nat.run()
    assert (a.converged_episode >= 0).any()
    assert_same_run(a, b, exact=False)


def test_unsupported_learners_are_refused_with_the_reason():
    mdp = small_chain()
    hp = Hyperparameters.create(2)

    class MyRule(QiRL):
        def reinforce(self, *args):
            return super().reinforce(*args)

    for alg in (QiRL(dtype=torch.complex128), MyRule()):
        with pytest.raises(ValueError, match="native"):
            TabularLearner(mdp, alg, hp, 3, backend="native")
    with pytest.raises(ValueError, match="native"):
        TabularLearner(mdp, QiRL(), hp, 3, backend="native", value_dtype=torch.float64)
    assert not native.supports(QiRL(schedule=lambda r, v, p, k: torch.zeros_like(r, dtype=torch.int64)))


def test_auto_takes_native_where_supported():
    mdp = small_chain()
    assert choose_backend(QiRL(), 4, mdp.device, 10, native_ok=True) == "native"
    assert choose_backend(QiRL(), 4, mdp.device, 10, native_ok=False) == "fused"
    hp = Hyperparameters.create(4)
    assert TabularLearner(mdp, make_qirl(), hp, 10).backend == "native"
    assert TabularLearner(mdp, QiRL(dtype=torch.complex128), hp, 10).backend == "fused"  # not native: complex128


@pytest.mark.parametrize("phases", ["pi", "random"])
def test_native_amplify_equals_the_operator(phases):
    """native.amplify against operator.amplify (itself checked against the dense oracle), L up to 40
    (both the recurrence, L <= 16, and the closed form), masked entries, g = 0 and g = 1 rows."""
    from qirl_torch import amplify
    from qirl_torch.operator import _amplify
    from test_fast import _random_rows

    g = torch.Generator().manual_seed(5)
    n, a = 3000, 5
    rows, action = _random_rows(n, a, torch.complex64, g)
    L = torch.randint(0, 41, (n,), generator=g)
    if phases == "pi":
        phi1 = phi2 = math.pi
    else:
        phi1 = torch.rand(n, generator=g, dtype=torch.float64) * math.pi
        phi2 = torch.rand(n, generator=g, dtype=torch.float64) * math.pi
    ref = amplify(rows, action, L, phi1, phi2)
    out = native.amplify(rows, action, L, phi1, phi2)
    small = L <= 6
    torch.testing.assert_close(out[small], ref[small], atol=3e-6, rtol=0)
    # larger L at g near 1 is ill-conditioned in float32 (a last-bit change of b grows ~L / b): there
    # the native rows must be as close to the complex128 result as the readable complex64 rows are
    truth = _amplify(rows.to(torch.complex128), action, L, phi1, phi2)
    for lo, hi in ((7, 16), (17, 40)):
        m = (L >= lo) & (L <= hi)
        err_native = (out[m] - truth[m]).abs().max()
        err_readable = (ref[m] - truth[m]).abs().max()
        assert err_native <= 1.5 * err_readable + 1e-6, (lo, hi, float(err_native), float(err_readable))
    assert (out[rows == 0] == 0).all()  # masked actions stay exactly zero
    with pytest.raises(ValueError, match="complex64"):
        native.amplify(rows.to(torch.complex128), action, L)


def test_chunked_study_merges_exactly():
    """qirl_torch.distributed in chunks (local executor) equals one native run, bit for bit."""
    from qirl_torch.distributed import run_study

    mdp = load_markov58()
    hp = Hyperparameters.grid(eta=[0.03, 0.09], start_state=[1, 19], seed=range(40))  # 160 learners
    one = TabularLearner(mdp, make_qirl("paper"), hp, 25, 300, backend="native").run()
    chunked = run_study(mdp, make_qirl("paper"), hp, 25, chunk_size=64, executor="local", max_episode_steps=300,
                        backend="native")
    assert_same_run(one, chunked)


def test_baselines_use_their_own_action_sets():
    """QLearning selects over its own mask (here narrower than the MDP's), as the readable path does;
    a TDControl whose model is another MDP is not run natively."""
    from qirl_torch import QLearning, TDControl

    mdp = small_chain()
    mask = mdp.action_mask.clone()
    mask[1:4, 1] = False  # never step back in the middle of the corridor
    hp = hparams(8)
    a = TabularLearner(mdp, QLearning(mask), hp, 15, 20, backend="readable").run()
    b = TabularLearner(mdp, QLearning(mask), hp, 15, 20, backend="native").run()
    assert_same_run(a, b, exact=False)
    model = dataclasses.replace(small_chain(), reward=small_chain().reward * 2)  # same shape, another MDP
    with pytest.raises(ValueError, match="native"):
        TabularLearner(mdp, TDControl(model), Hyperparameters.create(2), 3, backend="native")
    with pytest.raises(ValueError, match=r"TDControl's model has \(7, 3\)"):  # a model of another size: never run
        TabularLearner(mdp, TDControl(small_chain(7)), Hyperparameters.create(2), 3, backend="readable")


def test_unbuildable_kernel_falls_back_to_fused_with_a_warning(monkeypatch, tmp_path):
    """No compiler (or an unwritable cache): backend='native' runs 'fused' and says so."""
    monkeypatch.setattr(native, "_lib", None)
    monkeypatch.setattr(native, "_lib_error", None)
    monkeypatch.setattr(native, "_compiler", lambda: None)
    monkeypatch.setenv("QIRL_NATIVE_CACHE", str(tmp_path / "empty"))
    assert not native.available()
    with pytest.warns(RuntimeWarning, match="native backend cannot be built"):
        learner = TabularLearner(small_chain(), QiRL(), Hyperparameters.create(2), 3, backend="native")
    assert learner.backend == "fused"
    assert TabularLearner(small_chain(), QiRL(), Hyperparameters.create(2), 3).backend == "fused"  # auto


# ---------------------------------------------------------------- the kernel defends itself
# TabularLearner.run validates everything first; these drive NativeRunner directly, past that
# check, to show the C kernel refuses an out-of-range index itself (an error code per learner).

def _runner(mdp, name, corrupt, B=6):
    """A native learner (state, tables and MDP valid at construction), ``corrupt(learner)`` applied,
    its NativeRunner, and a snapshot of its state and tables."""
    lr = TabularLearner(mdp, make(name, mdp), Hyperparameters.create(B, seed=torch.arange(B), eta=0.1), 4, 20,
                        backend="native")
    lr.run(max_steps=3)
    corrupt(lr)
    snapshot = {k: v.clone() for k, v in {**lr.state, **lr.tables}.items()}
    return lr, native.NativeRunner(lr), snapshot


def _set(group, key, index, value):
    def corrupt(lr):
        getattr(lr, group)[key][index] = value
    return corrupt


def _amplitudes_at_obs(row):
    def corrupt(lr):
        lr.tables["amplitudes"][3, int(lr.state["obs"][3])] = torch.tensor(row, dtype=torch.complex64)
    return corrupt


def _masked_action(lr):  # state 0 of the chain has no action 2: put all the amplitude there
    lr.state["obs"][3] = 0
    lr.tables["amplitudes"][3, 0] = torch.tensor([0, 0, 1], dtype=torch.complex64)


#: (name, corruption of learner 3, error name, offending value)
ONE_LEARNER = {
    "obs-too-large": ("paper", _set("state", "obs", 3, 99), "ERR_OBS", 99),
    "obs-negative": ("td:epsilon_greedy", _set("state", "obs", 3, -1), "ERR_OBS", -1),
    "start_state": ("matched+shrink", lambda lr: lr.hp.start_state.__setitem__(3, 6), "ERR_START_STATE", 6),
    "episode": ("q:boltzmann", _set("state", "episode", 3, -2), "ERR_EPISODE", -2),
    "episode_steps": ("paper", _set("state", "episode_steps", 3, -5), "ERR_EPISODE_STEPS", -5),
    "all-zero-row": ("paper", _amplitudes_at_obs([0, 0, 0]), "ERR_NO_ACTION", -1),
    "masked-action": ("matched+shrink", _masked_action, "ERR_ACTION_MASKED", 2),
    "nan-row": ("paper", _amplitudes_at_obs([float("nan"), 1, 0]), "ERR_ZERO_ROW", None),
}


@pytest.mark.parametrize("case", list(ONE_LEARNER))
def test_kernel_refuses_a_bad_learner_and_runs_the_others(case):
    """ValueError naming learner 3, the kind and the value; learner 3 stopped before the failing
    step (its state and tables as they were), the other learners ran."""
    name, corrupt, error, value = ONE_LEARNER[case]
    lr, runner, before = _runner(small_chain(), name, corrupt)
    value = int(before["obs"][3]) if value is None else value  # ERR_ZERO_ROW reports the state
    with pytest.raises(ValueError, match=rf"stopped learner 3: .*\({error}: value {value}\b"):
        runner.run(max_steps=10)
    after, others = {**lr.state, **lr.tables}, [0, 1, 2, 4, 5]
    for key, t in before.items():
        if key != "counter":
            torch.testing.assert_close(after[key][3], t[3], rtol=0, atol=0, equal_nan=True, msg=key)
    assert any(not torch.equal(after[k][others], before[k][others]) for k in before if k != "counter")


def _next_state_out_of_range(lr):
    lr.mdp.next_state[:, :, :] = 99


@pytest.mark.parametrize("name", ["paper", "td:epsilon_greedy"])  # TD reads every successor (lookahead)
def test_kernel_refuses_a_successor_out_of_range(name):
    lr, runner, before = _runner(small_chain(), name, _next_state_out_of_range)
    with pytest.raises(ValueError, match=r"stopped learner 0: a next_state entry is outside \[0, S\) "
                                         r"\(ERR_NEXT_STATE: value 99 in state \d+\); 5 more learners failed"):
        runner.run()
    for key, t in before.items():
        assert torch.equal({**lr.state, **lr.tables}[key], t), key


def test_kernel_refuses_a_transition_without_outcomes():
    lr, runner, _ = _runner(random_mdp(), "q:epsilon_greedy", lambda lr: lr.mdp.probs.zero_())
    with pytest.raises(ValueError, match=r"no outcome .* \(ERR_NO_OUTCOME: value -1"):
        runner.run()


def test_kernel_refuses_a_job_of_invalid_sizes():
    lr, runner, _ = _runner(small_chain(), "paper", lambda lr: None)
    runner.job.A = native.MAX_ACTIONS + 1
    with pytest.raises(ValueError, match=r"stopped learner 0: invalid job sizes .*ERR_JOB.*5 more learners failed"):
        runner.run()


def test_native_amplify_refuses_bad_input_naming_the_value():
    rows = torch.nn.functional.normalize(torch.randn(8, 5, dtype=torch.complex64), dim=-1)
    action, L = torch.zeros(8, dtype=torch.int64), torch.full((8,), 3)
    for bad_action, message in ((5, r"action must lie in \[0, 5\), got 5"), (-1, r"got -1")):
        with pytest.raises(ValueError, match=message):
            native.amplify(rows, torch.full((8,), bad_action), L)
    with pytest.raises(ValueError, match="iterations must be >= 0, got -2"):
        native.amplify(rows, action, torch.tensor([3] * 7 + [-2]))
    with pytest.raises(ValueError, match="iterations must be >= 0, got -1"):
        native.amplify(rows, action, -1)
    with pytest.raises(ValueError, match=r"action of shape \(9,\) does not broadcast to \(8,\)"):
        native.amplify(rows, torch.zeros(9, dtype=torch.int64), L)
    with pytest.raises(ValueError, match=r"iterations of shape \(2, 8\) does not broadcast to \(8,\)"):
        native.amplify(rows, action, torch.zeros(2, 8, dtype=torch.int64))
    with pytest.raises(TypeError, match="action must be an integer tensor"):
        native.amplify(rows, action.float(), L)
    with pytest.raises(ValueError, match="phi1"):
        native.amplify(rows, action, L, torch.full((8,), 4.0), 1.0)
    with pytest.raises(ValueError, match="1 <= A <= 64"):
        native.amplify(torch.zeros(3, 0, dtype=torch.complex64), torch.zeros(3, dtype=torch.int64), 1)


@pytest.mark.parametrize("phases,L", [("pi", 3), ("pi", 40), ("general", 3)])  # blocked, closed form, 2x2
@pytest.mark.parametrize("row", ["zero", "nan"])
def test_native_amplify_refuses_a_row_of_zero_norm(phases, L, row):
    """Not NaN rows silently: a ValueError naming the row."""
    rows = torch.nn.functional.normalize(torch.randn(40, 4, dtype=torch.complex64), dim=-1)
    rows[21] = 0 if row == "zero" else float("nan")
    phi = math.pi if phases == "pi" else 1.0
    with pytest.raises(ValueError, match=r"row \(21,\): an amplitude row has zero or non-finite norm \(ERR_ZERO_ROW\)"):
        native.amplify(rows, torch.ones(40, dtype=torch.int64), L, phi, phi)


@pytest.mark.parametrize("phases", [1, 0])
def test_kernel_amplify_checks_indices_itself(phases):
    """qirl_native_amplify refuses an action outside [0, A) or a negative L before it reads that row."""
    import ctypes

    lib = native.library()
    rows = torch.view_as_real(torch.nn.functional.normalize(torch.randn(4, 3, dtype=torch.complex64), dim=-1))
    out = torch.zeros_like(rows)
    phi = torch.ones(4, dtype=torch.float64)
    for action, L, error, row, value in (([0, 1, 3, 0], [1, 1, 1, 1], "ERR_ACTION", 2, 3),
                                         ([0, -4, 0, 0], [1, 1, 1, 1], "ERR_ACTION", 1, -4),
                                         ([0, 1, 2, 0], [1, 1, 1, -7], "ERR_ITERATIONS", 3, -7)):
        act, it, info = torch.tensor(action), torch.tensor(L), (ctypes.c_int64 * 2)()
        out.zero_()
        code = lib.qirl_native_amplify(rows.data_ptr(), out.data_ptr(), act.data_ptr(), it.data_ptr(), 3, phases,
                                       phi.data_ptr(), phi.data_ptr(), 0, 4, info)
        assert lib.qirl_native_error_name(code).decode() == error and tuple(info) == (row, value)
        assert (out[row:] == 0).all()


def _forked_child(queue):
    queue.put(_fork_run())


def _fork_run():
    mdp = load_markov58()
    hp = Hyperparameters.grid(eta=[0.03, 0.09], start_state=[1, 15, 19, 24], seed=range(8))  # 64 learners
    result = TabularLearner(mdp, make_qirl("paper"), hp, 4, 200, backend="native").run()
    return result.steps.tolist(), result.returns.tolist()


def test_forked_child_runs_native_learners():
    """After the parent started the thread pool (64 learners, 2 threads), a child made by fork runs
    native learners (the inherited pool has no workers: it used to hang) and gets the parent's result."""
    import multiprocessing
    import queue as queue_module

    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        expected = _fork_run()
        assert native._pool is not None  # the pool the children inherit
        ctx = multiprocessing.get_context("fork")
        for attempt in range(4):
            results = ctx.Queue()
            child = ctx.Process(target=_forked_child, args=(results,))
            child.start()
            try:
                got = results.get(timeout=30)
            except queue_module.Empty:
                got = None
            child.join(timeout=10)
            if child.is_alive():
                child.kill()
                child.join()
            assert got is not None, f"fork {attempt}: the child hung"
            assert child.exitcode == 0 and got == expected, attempt
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize("group,key,bad,message", [
    ("tables", "values", torch.zeros(6, 2), r"table 'values' must be torch.float32 \(6, 6\) .* got torch.float32 \(6, 2\)"),
    ("tables", "amplitudes", torch.zeros(6, 6, 3, dtype=torch.complex128), r"table 'amplitudes' must be torch.complex64"),
    ("state", "obs", torch.zeros(5, dtype=torch.int64), r"learner state 'obs' must be torch.int64 \(6,\)"),
    ("state", "steps", torch.zeros(6, 4, dtype=torch.int32), r"learner state 'steps' must be torch.int64 \(6, 4\)"),
])
def test_native_runner_refuses_buffers_of_another_shape_or_dtype(group, key, bad, message):
    """The kernel trusts its buffers' sizes, so NativeRunner checks each one it binds."""
    lr, runner, _ = _runner(small_chain(), "paper", lambda lr: None)
    getattr(lr, group)[key] = bad  # after the runner was made, as load_state_dict may
    with pytest.raises(ValueError, match=message):
        runner.run()
