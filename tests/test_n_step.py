"""n-step returns (qirl_torch.n_step): the batched rule against a per-robot loop on Python lists
(tests/oracles.py), a case by hand, EnvRunner's use of it, and bad input. The navigation kernel's
n-step path is checked against EnvRunner in tests/test_fast_env_path.py."""

import pytest
import torch

from oracles import pending_updates_loop
from qirl_envs import GridNavEnv, RangeDiscretizer
from qirl_torch.configs import make_qirl
from qirl_torch.env_runner import EnvRunner
from qirl_torch.hyperparameters import Hyperparameters
from qirl_torch.n_step import MAX_N_STEP, check_n_step, empty_pending, n_step_updates


@pytest.mark.parametrize("n", [1, 2, 4, 7])
def test_batched_rule_matches_a_loop_per_robot(n):
    """Random transitions with terminations, truncations and inactive learners: the same updates
    in the same order, and the same pending transitions after every step."""
    g = torch.Generator().manual_seed(n)
    B, T = 6, 120
    gamma = torch.tensor([0.99, 0.9, 0.5, 1.0, 0.99, 0.7], dtype=torch.float64)
    pending, loops = empty_pending(B, n), [[] for _ in range(B)]
    made = 0
    for t in range(T):
        state = torch.randint(0, 50, (B,), generator=g)
        action = torch.randint(0, 8, (B,), generator=g)
        reward = torch.randn(B, generator=g).to(torch.float32)
        terminated = torch.rand(B, generator=g) < 0.08
        truncated = ~terminated & (torch.rand(B, generator=g) < 0.05)
        active = torch.rand(B, generator=g) > 0.1
        updates = n_step_updates(pending, state, action, reward, terminated, truncated, active, gamma)
        for b in range(B):
            want = [] if not active[b] else pending_updates_loop(
                loops[b], int(state[b]), int(action[b]), float(reward[b]), bool(terminated[b]), bool(truncated[b]),
                float(gamma[b]), n)
            got = [(int(u["state"][b]), int(u["action"][b]), float(u["reward"][b]), float(u["discount"][b]))
                   for u in updates if u["active"][b]]
            assert got == want, f"step {t}, robot {b}"  # exact: the same float64 operations
            made += len(want)
            assert int(pending["count"][b]) == len(loops[b]) < n
            for k, (s, a, r) in enumerate(loops[b]):
                assert (int(pending["state"][b, k]), int(pending["action"][b, k]), float(pending["reward"][b, k])) == (s, a, r)
    assert made > T  # updates were made (and flushed at episode ends)


def test_by_hand():
    """n = 3, rewards 1, 2, 3, 4, then a termination: the first update after three steps with
    G = 1 + 2 g + 3 g^2 and discount g^3; at the end the three pending ones with the rewards to the end."""
    gam = 0.5
    gamma = torch.tensor([gam], dtype=torch.float64)
    pending = empty_pending(1, 3)
    one = lambda x, dtype=torch.int64: torch.tensor([x], dtype=dtype)  # noqa: E731
    f, t = one(False, torch.bool), one(True, torch.bool)
    for step, r in enumerate((1.0, 2.0)):
        assert n_step_updates(pending, one(10 + step), one(step), one(r, torch.float32), f, f, t, gamma) == []
    (u,) = n_step_updates(pending, one(12), one(2), one(3.0, torch.float32), f, f, t, gamma)
    assert (int(u["state"]), int(u["action"]), float(u["reward"]), float(u["discount"])) == (10, 0, 1 + 2 * gam + 3 * gam**2, gam**3)
    ups = n_step_updates(pending, one(13), one(3), one(4.0, torch.float32), t, f, t, gamma)
    got = [(int(u["state"]), float(u["reward"]), float(u["discount"])) for u in ups]
    assert got == [(11, 2 + 3 * gam + 4 * gam**2, gam**3), (12, 3 + 4 * gam, gam**2), (13, 4.0, gam)]
    assert int(pending["count"]) == 0


def test_env_runner_n_step_one_is_the_one_step_runner():
    """n_step = 1 (given or default) takes the one-step path; n_step = 3 changes the tables."""
    disc = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8)
    hp = Hyperparameters.create(3, eta=0.2, epsilon=0.2, seed=[1, 2, 3])

    def make(**kw):
        return EnvRunner(GridNavEnv(3, task="navigation", max_steps=30, seed=0), make_qirl("judged-action"), hp, 20,
                         discretizer=disc, **kw)

    a, b, c = make(n_step=1), make(), make(n_step=3)
    for _ in range(60):
        a.step(), b.step()
        info = c.step()
        assert info["updates"].dtype == torch.int64 and "td_error" not in info
    for key in a.tables:
        assert torch.equal(a.tables[key], b.tables[key])
    assert not torch.equal(a.tables["q"], c.tables["q"])


def test_bad_input_is_refused():
    for bad in (0, MAX_N_STEP + 1, True, 2.0, None):
        with pytest.raises(ValueError, match="n_step must be an int"):
            check_n_step(bad, {"q": None}, "QLearning")
    hp = Hyperparameters.create(2, seed=[0, 1])
    disc = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8)
    with pytest.raises(ValueError, match="needs a learner with a Q table"):
        EnvRunner(GridNavEnv(2, task="navigation", seed=0), make_qirl("paper"), hp, 5, discretizer=disc, n_step=4)
    pending = empty_pending(2, 3)
    pending["count"][1] = 3
    z = torch.zeros(2, dtype=torch.int64)
    no = torch.zeros(2, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"pending counts must lie in \[0, 3\), got \[0, 3\]"):
        n_step_updates(pending, z, z, z.float(), no, no, ~no, torch.full((2,), 0.9, dtype=torch.float64))
