"""The fast env-learning path (qirl_torch.nav_runner.NavRunner, nav_kernel.c) against its oracles:
EnvRunner step by step (same seeds -> same states, actions, rewards, records; tables to float
rounding) on the grid world (wander, navigation) and the corridor, and, for R robots per table, a
plain loop over robots with the readable algorithm and the torch env core. No timing here
(benchmarks/env_learning.py)."""

import dataclasses
import math

import pytest
import torch

from qirl_envs import CorridorEnv, GridNavEnv, RangeDiscretizer
from oracles import assert_tables_close, pending_updates_loop
from qirl_torch import rng
from qirl_torch.baselines import QLearning, TDControl
from qirl_torch.configs import make_qirl
from qirl_torch.env_runner import EnvRunner
from qirl_torch.hyperparameters import Hyperparameters
from qirl_torch.nav_runner import NavRunner, robot_keys

pytestmark = pytest.mark.skipif(not __import__("qirl_torch.backends.native", fromlist=["available"]).available(),
                                reason="no C compiler for the native kernel")

ANGLES = [math.radians(a) for a in (0.0, 45.0, 90.0, 180.0, -90.0, -45.0)]
WANDER = RangeDiscretizer(16, edges=(10.0,))
NAV = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8)
CORRIDOR = RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=8, sensor_angles=ANGLES)
# goal-distance bins too (edges chosen so that the short test's robots cross them)
NAV_DIST = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, distance_edges=(100.0, 200.0, 300.0))
CORRIDOR_DIST = RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), bearing_sectors=8, sensor_angles=ANGLES,
                                 distance_edges=(12.0, 13.0, 13.4))

ENVS = {
    "wander": (lambda B, seed: GridNavEnv(B, maps="clustered", task="wander", max_steps=40, seed=seed), WANDER),
    # a near goal and a wide goal disc, so that goals are reached in a short test
    "navigation": (lambda B, seed: GridNavEnv(B, task="navigation", max_steps=30, min_goal_distance=0.0,
                                              goal_radius=60.0, seed=seed), NAV),
    "corridor": (lambda B, seed: CorridorEnv(B, max_steps=60, seed=seed), CORRIDOR),
    "corridor-odometry": (lambda B, seed: CorridorEnv(B, max_steps=60, odometry_noise=0.05, seed=seed), CORRIDOR),
}
ALGORITHMS = ("matched+shrink", "judged-action", "q")
# goal-distance bins and a fixed start and goal: one algorithm each (the discretiser and the reset
# are the algorithm's inputs; the algorithms are crossed with the envs above)
ENVS_DISTANCE = {
    "navigation-distance": (lambda B, seed: GridNavEnv(B, task="navigation", max_steps=30, min_goal_distance=0.0,
                                                       goal_radius=60.0, seed=seed), NAV_DIST),
    "corridor-distance": (lambda B, seed: CorridorEnv(B, max_steps=60, seed=seed), CORRIDOR_DIST),
    # a fixed start and goal (GridParams.start, .goal), 30 cells apart
    "navigation-fixed": (lambda B, seed: GridNavEnv(B, task="navigation", max_steps=30, goal_radius=15.0,
                                                    start=(300, 120), goal=(300, 150), seed=seed),
                         RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, distance_edges=(20.0, 28.0))),
    # the previous move in the observation and the state (GridParams.last_move), with and without a goal
    "navigation-move": (lambda B, seed: GridNavEnv(B, task="navigation", max_steps=30, min_goal_distance=0.0,
                                                   goal_radius=60.0, last_move=True, seed=seed),
                        RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, distance_edges=(100.0, 200.0),
                                         move_column=19)),
    # shaping on the goal distance (GridParams.shaping): the rewards agree to 1e-4 (ATen's sqrt rounds differently)
    "navigation-shaping": (lambda B, seed: GridNavEnv(B, task="navigation", max_steps=30, min_goal_distance=0.0,
                                                      goal_radius=60.0, shaping=0.25, seed=seed), NAV_DIST),
    # the nearest flag (GridParams.nearest_flag) beside the previous move: the env's best distance and flag
    "navigation-nearest": (lambda B, seed: GridNavEnv(B, task="navigation", max_steps=30, min_goal_distance=0.0,
                                                      goal_radius=60.0, last_move=True, nearest_flag=True, seed=seed),
                           RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, move_column=19, nearest_column=20)),
    "wander-move": (lambda B, seed: GridNavEnv(B, maps="clustered", task="wander", max_steps=40, last_move=True,
                                               seed=seed), RangeDiscretizer(16, edges=(10.0,), move_column=16)),
    # shaping on the room-centre distance (CorridorParams.shaping), gamma_s < 1 so that turns on the spot shape too
    "corridor-shaping": (lambda B, seed: CorridorEnv(B, max_steps=60, shaping=2.0, shaping_gamma=0.9, seed=seed),
                         CORRIDOR_DIST),
}
SHAPED = ("navigation-shaping", "corridor-shaping")  # rewards to 1e-4: ATen's float32 sqrt rounds differently


def algorithm(name, S, A):
    return QLearning(torch.ones(S, A, dtype=torch.bool)) if name == "q" else make_qirl(name)


def hparams(n):
    return Hyperparameters.create(n, eta=0.2, gamma=0.99, epsilon=0.2, seed=[7 * i + 1 for i in range(n)])


@pytest.mark.parametrize("env_name,alg", [(e, a) for a in ALGORITHMS for e in ENVS]
                         + [(e, "judged-boltzmann") for e in ENVS_DISTANCE])
def test_matches_env_runner_step_by_step(env_name, alg):
    compare_step_by_step(env_name, alg, 1)


# n-step returns (qirl_torch.n_step): n = 40 exceeds the 30- and 60-step time limits (every update at an episode's end)
@pytest.mark.parametrize("env_name,alg,n", [("navigation", "q", 4), ("navigation-nearest", "judged-action", 5),
                                            ("corridor", "judged-boltzmann", 3), ("navigation-shaping", "judged-action", 40),
                                            ("wander", "q", 40)])
def test_n_step_matches_env_runner_step_by_step(env_name, alg, n):
    compare_step_by_step(env_name, alg, n)


def compare_step_by_step(env_name, alg, n_step):
    make_env, disc = {**ENVS, **ENVS_DISTANCE}[env_name]
    B, T, E = 6, 150, 40
    env_a, env_b = make_env(B, 3), make_env(B, 3)
    A = env_a.core.num_actions
    oracle = EnvRunner(env_a, algorithm(alg, disc.num_states, A), hparams(B), E, discretizer=disc, n_step=n_step)
    fast = NavRunner(env_b, algorithm(alg, disc.num_states, A), hparams(B), E, disc, n_step=n_step)
    seen, rewards_seen = [], []
    for t in range(T):
        a, b = oracle.step(), fast.step()
        seen.append(a["state"])
        rewards_seen.append(a["reward"])
        for key in ("state", "action", "reward", "terminated", "truncated", "next_state"):
            if key == "reward" and env_name in SHAPED:
                # the shaping's square roots: ATen's float32 sqrt is not always correctly rounded here
                # (MKL), libm's sqrtf is; the distances differ by at most an ulp
                torch.testing.assert_close(a[key], b[key], rtol=0, atol=1e-4)
                continue
            assert torch.equal(a[key], b[key]), f"{key} differs at step {t}: {a[key].tolist()} vs {b[key].tolist()}"
    ra, rb = oracle.result(), fast.result()
    assert int(ra.episodes_done.sum()) > 2 * B  # episodes ended, robots were reset
    if env_name.startswith("navigation"):
        assert bool(ra.success.any())  # the goal branch ran
    if env_name == "navigation-fixed":  # every episode starts at the start, with the goal
        assert torch.equal(fast.env_state["goal"], torch.tensor([[300, 150]] * B))
        assert bool((oracle.env.state.goal == torch.tensor([300, 150])).all())
    if disc.distance_edges is not None:  # the robots crossed distance edges
        assert disc.decode_distance(torch.cat(seen)).unique().numel() > 1
    if env_name in SHAPED:  # shaped: step rewards other than -1, collisions kept their sign (goals: above)
        rewards = torch.cat([r.reshape(-1) for r in rewards_seen])
        assert bool((rewards != -1).all()) and bool((ra.terminated & ~ra.success).any())
    if disc.move_column is not None:  # every move bin, "none" (after a reset) included, was entered
        assert disc.decode_move(torch.cat(seen)).unique().numel() == 9
    if disc.nearest_column is not None:  # both flag values were entered, and the kernel tracks the env's distance
        assert disc.decode_nearest(torch.cat(seen)).unique().numel() == 2
        assert torch.equal(fast.env_state["best_d2"], oracle.env.state.best_d2)
        assert torch.equal(fast.env_state["nearest"].bool(), oracle.env.state.nearest)
    for key in ("steps", "returns", "success", "terminated", "episodes_done"):
        if key == "returns" and env_name in SHAPED:
            torch.testing.assert_close(ra.returns, rb.returns, rtol=0, atol=1e-3)
            continue
        assert torch.equal(getattr(ra, key), getattr(rb, key)), key
    assert ra.total_steps == rb.total_steps == T
    assert_tables_close(rb.tables, ra.tables, atol=1e-5, prob_atol=1e-4)
    if n_step > 1:  # the robots' pending transitions, as the oracle's
        for key in ("state", "action", "count"):
            assert torch.equal(fast.state[f"pending_{key}"], oracle.pending[key]), key
        torch.testing.assert_close(fast.state["pending_reward"], oracle.pending["reward"],
                                   rtol=0, atol=1e-4 if env_name in SHAPED else 0)


def test_set_hyperparameters_matches_env_runner():
    """NavRunner.set_hyperparameters mid-run (a step-size, discount and exploration change) against
    EnvRunner given the same hyperparameters at the same step; the caller's tensors are not
    written; seeds and phases are refused; a checkpoint carries the new values."""
    make_env, disc = ENVS["corridor"]
    B, E, alg = 6, 40, "judged-action"
    env_a, env_b, env_c = make_env(B, 3), make_env(B, 3), make_env(B, 3)
    A, S = env_a.core.num_actions, disc.num_states
    first = hparams(B)
    before = {k: v.clone() for k, v in first.state_dict().items()}
    later = Hyperparameters.create(B, eta=[0.02 + 0.01 * i for i in range(B)], gamma=0.9, k=0.05, epsilon=0.05,
                                   temperature=0.5, seed=[7 * i + 1 for i in range(B)])
    oracle = EnvRunner(env_a, algorithm(alg, S, A), first, E, discretizer=disc)
    fast = NavRunner(env_b, algorithm(alg, S, A), first, E, disc)
    unchanged = NavRunner(env_c, algorithm(alg, S, A), first, E, disc)
    for t in range(150):
        if t == 60:
            oracle.hp = later
            fast.set_hyperparameters(later)
        a, b = oracle.step(), fast.step()
        unchanged.step()
        for key in ("state", "action", "reward", "terminated", "truncated", "next_state"):
            assert torch.equal(a[key], b[key]), f"{key} differs at step {t}"
    assert_tables_close(fast.result().tables, oracle.result().tables, atol=1e-5, prob_atol=1e-4)
    assert not torch.allclose(fast.tables["q"], unchanged.tables["q"])  # the change took effect
    assert all(torch.equal(v, before[k]) for k, v in first.state_dict().items())
    for name, value in (("seed", [3] * B), ("phi1", [1.0] * B)):
        bad = Hyperparameters.create(B, **{**{k: v for k, v in later.state_dict().items()}, name: value})
        with pytest.raises(ValueError, match=f"cannot change '{name}'"):
            fast.set_hyperparameters(bad)
    with pytest.raises(ValueError, match="has 2 learners, this runner 6"):
        fast.set_hyperparameters(Hyperparameters.create(2))
    with pytest.raises(TypeError, match="must be Hyperparameters"):
        fast.set_hyperparameters({"eta": 0.1})
    sd = fast.state_dict()
    resumed = NavRunner(make_env(B, 3), algorithm(alg, S, A), first, E, disc)
    with pytest.raises(ValueError, match="hyperparameter 'eta' differs"):
        resumed.load_state_dict(sd)
    resumed.set_hyperparameters(later)
    resumed.load_state_dict(sd)
    assert torch.equal(resumed.step()["action"], fast.step()["action"])


def test_run_finishes_like_env_runner():
    """run() until every learner has its episodes: same records, same stopping counter."""
    make_env, disc = ENVS["wander"]
    B, E = 4, 6
    a = EnvRunner(make_env(B, 5), make_qirl("matched+shrink"), hparams(B), E, discretizer=disc).run()
    b = NavRunner(make_env(B, 5), make_qirl("matched+shrink"), hparams(B), E, disc).run()
    assert bool((b.episodes_done == E).all())
    assert a.total_steps == b.total_steps
    for key in ("steps", "returns", "terminated"):
        assert torch.equal(getattr(a, key), getattr(b, key))


# ------------------------------------------------------------------ many robots per table
def loop_oracle(env, alg, hp, E, disc, R, T, n_step=1):
    """R robots per learner by a plain loop: the torch env core for the dynamics (drawing from the
    env's generator as the TorchRL env does), the readable algorithm on one-learner views of the
    tables; all robots act on the table as it is at the start of the step, then robot 0, 1, ...
    update it in order (with ``n_step`` > 1, each robot's due n-step updates in order, from a plain
    list per robot: oracles.pending_updates_loop). Returns (records per learner as lists of (steps, return, success,
    terminated), tables)."""
    core, g = env.core, env.generator
    B = env.batch_size[0]
    L = B // R
    S, A = disc.num_states, core.num_actions
    tables = alg.init_tables(torch.ones(S, A, dtype=torch.bool), L)
    keys = {}
    for stream in (rng.STREAM_ACTION, rng.STREAM_TRANSITION, rng.STREAM_EXPLORE, rng.STREAM_EXPLORE_ACTION):
        k = rng.stream_key(hp.seed, stream)
        keys[stream] = torch.tensor([int(k[b // R]) if b % R == 0 else
                                     int(rng.mix32(k[b // R] ^ rng.mix32(torch.tensor((b % R) * 0x9E3779B9 & 0xFFFFFFFF))))
                                     for b in range(B)])
    state, obs = core.reset(B, g)
    s = disc(obs)
    records = [[] for _ in range(L)]
    ep_steps, ep_return = [0] * B, [0.0] * B
    finished = [False] * L
    pending = [[] for _ in range(B)]
    for t in range(T):
        view = lambda l: {k: v[l:l + 1] for k, v in tables.items()}  # noqa: E731
        action = torch.zeros(B, dtype=torch.int64)
        for b in range(B):
            l = b // R
            action[b] = alg.act(view(l), hp.select([l]), s[b:b + 1],
                                lambda stream, b=b: rng.uniform(keys[stream][b:b + 1], t))[0]
        if isinstance(env, CorridorEnv):
            state, obs, reward, term, trunc = core.step(state, action, g)
        else:
            state, obs, reward, term, trunc = core.step(state, action)
        nxt = disc(obs)
        for l in range(L):
            active = not finished[l]
            for r in range(R):
                b = l * R + r
                if not active:
                    continue
                if n_step == 1:
                    alg.update(view(l), hp.select([l]), s[b:b + 1], action[b:b + 1], reward[b:b + 1], nxt[b:b + 1],
                               term[b:b + 1], None)
                for sk, ak, ret, discount in [] if n_step == 1 else pending_updates_loop(
                        pending[b], int(s[b]), int(action[b]), float(reward[b]), bool(term[b]), bool(trunc[b]),
                        float(hp.gamma[l]), n_step):
                    alg.update(view(l), dataclasses.replace(hp.select([l]), gamma=torch.tensor([discount], dtype=torch.float64)),
                               torch.tensor([sk]), torch.tensor([ak]), torch.tensor([ret]), nxt[b:b + 1], term[b:b + 1], None)
                ep_steps[b] += 1
                ep_return[b] = float(torch.tensor(ep_return[b], dtype=torch.float32) + reward[b])
                if bool(term[b] | trunc[b]):
                    if len(records[l]) < E:
                        records[l].append((ep_steps[b], ep_return[b], bool(term[b]) and float(reward[b]) > 0, bool(term[b])))
                    else:
                        records[l].append(None)
                    ep_steps[b], ep_return[b] = 0, 0.0
            finished[l] = finished[l] or len(records[l]) >= E
        done = term | trunc
        s = nxt
        if bool(done.any()):
            if isinstance(env, CorridorEnv):
                state, obs2 = core.reset(B, g, state=state, mask=done)
            else:
                state, obs2 = core.reset(B, g, state=state, mask=done, prev_obs=obs)
            s = torch.where(done, disc(obs2), nxt)
    return [[x for x in rec if x is not None] for rec in records], tables


@pytest.mark.parametrize("env_name,alg,n", [("wander", "matched+shrink", 1), ("navigation", "judged-action", 1),
                                            ("corridor", "q", 1), ("navigation", "judged-action", 6), ("corridor", "q", 3)])
def test_robots_per_learner_match_a_loop(env_name, alg, n):
    make_env, disc = ENVS[env_name]
    # T = 40: whole runs of two implementations agree only while no sample lands between their
    # roundings (probabilities agree to ~5e-7 here); on an AMD EPYC the wander run met such a
    # sample between steps 40 and 50 (on an Intel Xeon, not within 60). Step-synchronised checks:
    # test_matches_env_runner_step_by_step.
    B, R, T, E = 8, 4, 40, 12
    A = make_env(1, 0).core.num_actions
    fast = NavRunner(make_env(B, 11), algorithm(alg, disc.num_states, A), hparams(B // R), E, disc, robots_per_learner=R,
                     n_step=n)
    res = fast.run(max_steps=T)
    records, tables = loop_oracle(make_env(B, 11), algorithm(alg, disc.num_states, A), hparams(B // R), E, disc, R, T, n)
    assert any(len(rec) >= 4 for rec in records)
    for l, rec in enumerate(records):
        n = len(rec)
        assert int(res.episodes_done[l]) == n
        assert res.steps[l, :n].tolist() == [x[0] for x in rec]
        torch.testing.assert_close(res.returns[l, :n], torch.tensor([x[1] for x in rec], dtype=torch.float32))
        assert res.success[l, :n].tolist() == [x[2] for x in rec]
        assert res.terminated[l, :n].tolist() == [x[3] for x in rec]
    assert_tables_close(res.tables, tables, atol=1e-5, prob_atol=1e-4)


def test_robot_keys():
    keys = rng.stream_key(torch.arange(5), rng.STREAM_ACTION)
    assert torch.equal(robot_keys(keys, 1), keys)
    k = robot_keys(keys, 3).view(5, 3)
    assert torch.equal(k[:, 0], keys)
    assert k.unique().numel() == 15


# ------------------------------------------------------------------ bad input
def test_bad_input_is_refused_with_the_value():
    env = GridNavEnv(4, task="wander", seed=0)
    mq = make_qirl("matched+shrink")
    with pytest.raises(ValueError, match="robots_per_learner 3 does not divide the env's 4 robots"):
        NavRunner(env, mq, hparams(1), 5, WANDER, robots_per_learner=3)
    with pytest.raises(ValueError, match="hparams has 3 learners but 4 robots / 2 per learner make 2"):
        NavRunner(env, mq, hparams(3), 5, WANDER, robots_per_learner=2)
    with pytest.raises(ValueError, match="reads 6 ranges but the env has 16"):
        NavRunner(env, mq, hparams(4), 5, CORRIDOR)
    with pytest.raises(ValueError, match="'navigation' task, not 'wander'"):
        NavRunner(env, mq, hparams(4), 5, NAV)
    with pytest.raises(ValueError, match="bearing from columns"):
        NavRunner(GridNavEnv(4, task="navigation"), mq, hparams(4), 5,
                  RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, bearing_columns=(17, 18)))
    td = TDControl.__new__(TDControl)  # a model-based learner: no model of a navigation env
    td.selection = "epsilon_greedy"
    with pytest.raises(ValueError, match="does not run TDControl"):
        NavRunner(env, td, hparams(4), 5, WANDER)
    with pytest.raises(TypeError, match="GridNavEnv or CorridorEnv"):
        NavRunner(object(), mq, hparams(4), 5, WANDER)
    with pytest.raises(TypeError, match="RangeDiscretizer"):
        NavRunner(env, mq, hparams(4), 5, lambda obs: obs)
    with pytest.raises(ValueError, match=r"action_mask must be bool \[256, 8\]"):
        NavRunner(env, mq, hparams(4), 5, WANDER, action_mask=torch.ones(256, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="num_episodes"):
        NavRunner(env, mq, hparams(4), 0, WANDER)


def test_tables_are_checked_before_a_run():
    r = NavRunner(GridNavEnv(2, task="wander", seed=0), make_qirl("matched+shrink"), hparams(2), 5, WANDER)
    r.tables["amplitudes"][1, 7, 0] = float("nan")
    with pytest.raises(ValueError, match="finite|NaN|non-finite"):
        r.run(max_steps=3)
    r.tables["values"] = torch.zeros(2, WANDER.num_states)
    with pytest.raises(ValueError, match="replaced"):
        r.run(max_steps=3)


def test_kernel_refuses_a_bad_state_index():
    """An index the kernel would read out of range (here a corrupted robot state) is refused with the value."""
    r = NavRunner(GridNavEnv(2, task="wander", seed=0), QLearning(torch.ones(256, 8, dtype=torch.bool)), hparams(2), 5,
                  WANDER)
    r.step()
    r.state["state"][1] = 999
    with pytest.raises(ValueError, match=r"learner 1: .*outside \[0, S\) \(ERR_OBS: value 999\)"):
        r.step()
    with pytest.raises(RuntimeError, match="cannot go on"):
        r.step()


# ------------------------------------------------------------------ TorchRL TabularUpdate on a shared table
@pytest.mark.parametrize("name", ["matched+shrink", "judged-action", "q", "paper"])
def test_tabular_update_native_equals_the_transition_loop(name):
    """backend='native' applies a [N, T] batch to a shared table in one C call, in the order (t, n)
    of the readable loop: same tables to float rounding, same statistics."""
    from tensordict import TensorDict

    from qirl_torch.torchrl import LearnerTables, TabularUpdate

    S, A, N, T = 64, 4, 5, 30  # a few updates per row: rounding differences stay at float level
    g = torch.Generator().manual_seed(0)
    mask = torch.ones(S, A, dtype=torch.bool)
    mask[3, 1:] = False  # a state with one action
    alg = (lambda: QLearning(mask)) if name == "q" else (lambda: make_qirl(name))
    if name == "paper":
        from qirl_torch.qirl import QiRL

        alg = QiRL
    obs = torch.randint(0, S, (N, T), generator=g)
    action = torch.where(obs == 3, 0, torch.randint(0, A, (N, T), generator=g))
    nxt = torch.randint(0, S, (N, T), generator=g)
    reward = torch.randint(-3, 4, (N, T, 1), generator=g).float() * 40
    term = torch.rand(N, T, 1, generator=g) < 0.2
    mask_t = torch.rand(N, T, generator=g) < 0.9
    batch = TensorDict({"observation": obs, "action": action, ("collector", "mask"): mask_t,
                        "next": TensorDict({"observation": nxt, "reward": reward, "terminated": term, "done": term},
                                           batch_size=[N, T])}, batch_size=[N, T])
    hp = Hyperparameters.create(1, eta=0.3, gamma=0.9, epsilon=0.2)
    out = {}
    for backend in ("readable", "native"):
        tables = LearnerTables(alg(), mask)
        update = TabularUpdate(tables, hp, compute_advantage=False, backend=backend)
        stats = [update(batch.clone()) for _ in range(2)]
        out[backend] = (tables.core_tables(), stats, int(update.updates))
    (ta, sa, ua), (tb, sb, ub) = out["readable"], out["native"]
    assert ua == ub == 2 * int(mask_t.sum())
    assert_tables_close(tb, ta, atol=1e-5, prob_atol=1e-4)
    for a, b in zip(sa, sb):
        assert set(a.keys()) == set(b.keys())
        for key in a.keys():
            torch.testing.assert_close(b[key], a[key], atol=1e-5, rtol=1e-5)


def test_tabular_update_native_refuses_what_it_cannot_run():
    from qirl_torch.torchrl import LearnerTables, TabularUpdate

    mask = torch.ones(4, 2, dtype=torch.bool)
    with pytest.raises(ValueError, match="one shared table"):
        TabularUpdate(LearnerTables(make_qirl("matched"), mask, num_learners=2), backend="native")
    with pytest.raises(ValueError, match="backend must be"):
        TabularUpdate(LearnerTables(make_qirl("matched"), mask), backend="fast")


def test_move_bins_need_the_move_column():
    disc = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, move_column=19)
    hp = hparams(2)
    with pytest.raises(ValueError, match=r"GridParams\(last_move=True\)"):
        NavRunner(GridNavEnv(2, task="navigation", seed=0), make_qirl("judged-action"), hp, 5, disc)
    wrong = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, move_column=18)
    with pytest.raises(ValueError, match="reads 8 moves from column 18, the env writes 8 moves to column 19"):
        NavRunner(GridNavEnv(2, task="navigation", last_move=True, seed=0), make_qirl("judged-action"), hp, 5, wrong)
    with pytest.raises(ValueError, match="a grid env with"):
        NavRunner(CorridorEnv(2, seed=0), make_qirl("judged-action"), hp, 5,
                  RangeDiscretizer(6, sectors=None, edges=(0.5, 1.5), sensor_angles=ANGLES, move_column=6))



def test_nearest_bins_need_the_nearest_column():
    disc = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, nearest_column=19)
    hp = hparams(2)
    with pytest.raises(ValueError, match=r"GridParams\(nearest_flag=True\)"):
        NavRunner(GridNavEnv(2, task="navigation", seed=0), make_qirl("judged-action"), hp, 5, disc)
    wrong = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, move_column=19, nearest_column=19)
    with pytest.raises(ValueError, match="reads the nearest flag from column 19, the env writes it to column 20"):
        NavRunner(GridNavEnv(2, task="navigation", last_move=True, nearest_flag=True, seed=0), make_qirl("judged-action"),
                  hp, 5, wrong)
    # the env tracks the flag when the discretiser does not read it: same states as the plain env's
    plain = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8)
    a = NavRunner(GridNavEnv(2, task="navigation", seed=0), make_qirl("judged-action"), hp, 5, plain)
    b = NavRunner(GridNavEnv(2, task="navigation", nearest_flag=True, seed=0), make_qirl("judged-action"), hp, 5, plain)
    for _ in range(20):
        sa, sb = a.step(), b.step()
        assert torch.equal(sa["state"], sb["state"]) and torch.equal(sa["reward"], sb["reward"])

def test_step_size_schedule():
    """The examples' step-size schedule: eta for the first half of the parts, then geometric down to
    eta_final in the last part (a plain loop of the formula); constant without eta_final; errors."""
    from qirl_torch.hyperparameters import step_size_schedule

    assert step_size_schedule(0.1, None, 3) == [0.1, 0.1, 0.1]
    got = step_size_schedule(0.1, 0.01, 8)
    want = [0.1] * 4 + [0.1 * 0.1 ** (j / 4) for j in (1, 2, 3, 4)]
    assert got == pytest.approx(want, rel=1e-12) and got[-1] == pytest.approx(0.01, rel=1e-12)
    assert step_size_schedule(0.1, 0.01, 1) == pytest.approx([0.01])  # one part: the final value
    for bad, match in (((0.1, 0.01, 0), "parts"), ((0.0, 0.01, 4), "eta must"), ((0.1, float("nan"), 4), "eta_final"),
                       ((0.1, 2.0, 4), "eta_final")):
        with pytest.raises(ValueError, match=match):
            step_size_schedule(*bad)


def test_scheduled_hyperparameters():
    """Per-learner schedules of eta, epsilon and temperature between parts of a run: each learner's
    own value, then geometric to the final value (a plain loop of the formula, learner by learner);
    fields without a final untouched; errors name the bad value."""
    from qirl_torch.hyperparameters import scheduled_hyperparameters, step_size_schedule

    hp = Hyperparameters.create(3, eta=[0.1, 0.2, 0.05], epsilon=[0.1, 0.3, 0.2], temperature=[1.0, 2.0, 0.5])
    parts = 6
    for c in range(parts):
        got = scheduled_hyperparameters(hp, c, parts, eta=0.01, epsilon=0.02, temperature=None)
        for b in range(3):
            eta_b = step_size_schedule(float(hp.eta[b]), 0.01, parts)[c]
            eps_b = step_size_schedule(float(hp.epsilon[b]), 0.02, parts)[c]
            assert float(got.eta[b]) == pytest.approx(eta_b, rel=1e-12)
            assert float(got.epsilon[b]) == pytest.approx(eps_b, rel=1e-12)
        assert torch.equal(got.temperature, hp.temperature) and torch.equal(got.gamma, hp.gamma)
        assert torch.equal(got.seed, hp.seed)
    first = scheduled_hyperparameters(hp, 0, parts, eta=0.01)
    assert torch.equal(first.eta, hp.eta)  # the first half runs at the learners' own values, exactly
    assert scheduled_hyperparameters(hp, 5, parts) is hp  # nothing scheduled
    last = scheduled_hyperparameters(hp, parts - 1, parts, temperature=0.1)
    assert torch.allclose(last.temperature, torch.full((3,), 0.1, dtype=last.temperature.dtype))
    for kwargs, match in ((dict(eta=0.0), "final eta"), (dict(epsilon=float("nan")), "final epsilon"),
                          (dict(gamma=0.5), "cannot schedule 'gamma'"), (dict(epsilon=2.0), "epsilon")):
        with pytest.raises(ValueError, match=match):
            scheduled_hyperparameters(hp, parts - 1, parts, **kwargs)
    for part, n in ((6, 6), (-1, 6), (0, 0)):
        with pytest.raises(ValueError, match="part must be"):
            scheduled_hyperparameters(hp, part, n, eta=0.01)
    zero = Hyperparameters.create(2, epsilon=[0.0, 0.1])
    with pytest.raises(ValueError, match=r"every learner's epsilon > 0, got \[0.0, 0.1\]"):
        scheduled_hyperparameters(zero, 5, 6, epsilon=0.01)
