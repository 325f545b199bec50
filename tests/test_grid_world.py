"""Grid world (Sec. V-A, Figs. 5-7): maps, batched step vs a per-robot loop, rewards, discretiser."""

import math

import numpy as np
import pytest
import torch

from qirl_envs.discretize import RangeDiscretizer
from qirl_envs.grid_world import GridParams, GridState, GridWorld, move_offsets
from qirl_envs.maps import MAP_DIR, builtin_map, generate_map, inflate, load_map, save_map_png, validate_map
from qirl_envs.render import render_grid, save_trajectories_png
from qirl_envs.sensors import ray_march_reference, sensor_angles


def small_map(seed=0, h=60, w=80):
    return generate_map("sparse", height=h, width=w, seed=seed, num_obstacles=8)


@pytest.fixture(scope="module")
def world():
    return GridWorld([small_map(0), small_map(1)], GridParams(max_range=20.0, robot_radius=2.0, step_size=3, goal_radius=4.0, min_goal_distance=30.0, max_steps=50))


# ------------------------------------------------------------------ maps
def test_builtin_maps_are_small_files_of_paper_size():
    for name in ("sparse", "clustered"):
        m = builtin_map(name)
        assert m.shape == (400, 600) and m.dtype == torch.bool
        assert 0.02 < m.float().mean().item() < 0.2
        assert m[0].all() and m[-1].all() and m[:, 0].all() and m[:, -1].all()  # border wall
        assert (MAP_DIR / f"{name}.png").stat().st_size < 100_000
    assert torch.equal(builtin_map("sparse"), generate_map("sparse", seed=0))
    assert torch.equal(builtin_map("clustered"), generate_map("clustered", seed=1))


def test_generator_is_seeded():
    assert torch.equal(generate_map("clustered", 80, 100, seed=5), generate_map("clustered", 80, 100, seed=5))
    assert not torch.equal(generate_map("sparse", 80, 100, seed=5), generate_map("sparse", 80, 100, seed=6))
    with pytest.raises(ValueError, match="kind"):
        generate_map("maze")


def test_map_file_round_trips(tmp_path):
    m = small_map(3)
    save_map_png(m, tmp_path / "m.png")
    assert torch.equal(load_map(tmp_path / "m.png"), m)
    np.save(tmp_path / "m.npy", m.numpy().astype(np.uint8))
    assert torch.equal(load_map(tmp_path / "m.npy"), m)
    np.savez(tmp_path / "m.npz", map=m.numpy())
    assert torch.equal(load_map(tmp_path / "m.npz"), m)
    (tmp_path / "m.txt").write_text("\n".join("".join("#" if v else "." for v in row) for row in m.numpy()[::-1]))
    assert torch.equal(load_map(tmp_path / "m.txt"), m)


def test_malformed_maps_raise(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.png"):
        load_map(tmp_path / "nope.png")
    np.save(tmp_path / "cube.npy", np.zeros((10, 10, 2)))
    with pytest.raises(ValueError, match="2-D"):
        load_map(tmp_path / "cube.npy")
    np.save(tmp_path / "half.npy", np.full((10, 10), 0.5))
    with pytest.raises(ValueError, match="0/1"):
        load_map(tmp_path / "half.npy")
    with pytest.raises(ValueError, match="NaN"):
        validate_map(np.full((10, 10), np.nan))
    with pytest.raises(ValueError, match="no free cell"):
        validate_map(torch.ones(10, 10, dtype=torch.bool))
    with pytest.raises(ValueError, match="at least"):
        validate_map(torch.zeros(3, 10, dtype=torch.bool))
    (tmp_path / "bad.txt").write_text("#..\n#.\n")
    with pytest.raises(ValueError, match="different lengths"):
        load_map(tmp_path / "bad.txt")
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="could not be read"):
        load_map(tmp_path / "bad.png")
    (tmp_path / "m.csv").write_text("0,1")
    with pytest.raises(ValueError, match="extension"):
        load_map(tmp_path / "m.csv")
    with pytest.raises(TypeError, match="torch.Tensor"):
        validate_map([[0, 1]])


def test_inflate_matches_brute_force():
    m = small_map(4, 30, 40)
    r = 2.5
    got = inflate(m, r)
    ys, xs = m.nonzero(as_tuple=True)
    yy, xx = torch.meshgrid(torch.arange(30), torch.arange(40), indexing="ij")
    d2 = (yy[..., None] - ys) ** 2 + (xx[..., None] - xs) ** 2
    ref = (d2 <= r * r).any(-1)
    ref |= (yy < 2) | (yy > 27) | (xx < 2) | (xx > 37)  # within 2.5 of the outside wall
    assert torch.equal(got, ref)


# ------------------------------------------------------------------ dynamics
def loop_step(world: GridWorld, xy, goal, map_id, t, action):
    """Per-robot plain-Python reference of GridWorld.step for one robot."""
    p = world.params
    mv = move_offsets(p.step_size)[action].tolist()
    n = max(abs(v) for v in move_offsets(p.step_size).flatten().tolist())
    x, y = xy
    end, collided = None, False
    for j in range(1, n + 1):
        cx, cy = x + round(j / n * mv[0]), y + round(j / n * mv[1])
        inside = 0 <= cx < world.width and 0 <= cy < world.height
        blocked = not inside or bool(world.cspace[map_id, min(max(cy, 0), world.height - 1), min(max(cx, 0), world.width - 1)])
        if blocked:
            end, collided = (min(max(cx, 0), world.width - 1), min(max(cy, 0), world.height - 1)), True
            break
        end = (cx, cy)
    ranges = [ray_march_reference(world.grids[map_id], end[0], end[1], a, p.max_range, p.ray_step) for a in sensor_angles(p.num_sensors).tolist()]
    reached = not collided and (end[0] - goal[0]) ** 2 + (end[1] - goal[1]) ** 2 <= p.goal_radius**2
    reward = p.collision_reward if collided else (p.goal_reward if reached else p.step_reward)
    term = collided or reached
    return end, ranges, reward, term, (not term) and t + 1 >= p.max_steps


def test_batched_step_matches_per_robot_loop(world):
    g = torch.Generator().manual_seed(0)
    B = 24
    state, _ = world.reset(B, g)
    for _ in range(6):
        action = torch.randint(0, 8, (B,), generator=g)
        new, obs, reward, term, trunc = world.step(state, action)
        for b in range(B):
            end, ranges, r, te, tr = loop_step(world, state.xy[b].tolist(), state.goal[b].tolist(), int(state.map_id[b]), int(state.t[b]), int(action[b]))
            assert new.xy[b].tolist() == list(end)
            assert obs[b, :16].tolist() == pytest.approx(ranges, abs=1e-6)
            assert (reward[b].item(), bool(term[b]), bool(trunc[b])) == (r, te, tr)
        state, _ = world.reset(B, g, state=new, mask=term | trunc)


def test_reset_samples_free_starts_and_far_goals(world):
    g = torch.Generator().manual_seed(1)
    s, obs = world.reset(256, g)
    assert not world.collides(s.map_id, s.xy).any()
    assert torch.equal(s.map_id, torch.arange(256) % 2)
    far = (s.goal - s.xy).double().norm(dim=-1) >= world.params.min_goal_distance
    assert far.float().mean() > 0.95
    d = (s.goal - s.xy).float()
    assert torch.allclose(obs[:, 18], d.norm(dim=-1))
    assert torch.allclose(obs[:, 16], torch.cos(torch.atan2(d[:, 1], d[:, 0])))
    s2, _ = world.reset(256, torch.Generator().manual_seed(1))
    assert torch.equal(s.xy, s2.xy) and torch.equal(s.goal, s2.goal)


def test_partial_reset_keeps_other_robots(world):
    g = torch.Generator().manual_seed(2)
    s, _ = world.reset(8, g)
    s = GridState(s.xy, s.goal, s.map_id, s.t + 5)
    mask = torch.tensor([1, 0, 1, 0, 0, 0, 0, 1], dtype=torch.bool)
    n, _ = world.reset(8, g, state=s, mask=mask)
    assert torch.equal(n.t, torch.where(mask, 0, 5))
    assert torch.equal(n.xy[~mask], s.xy[~mask])


def test_rewards_goal_collision_truncation():
    grid = torch.zeros(40, 40, dtype=torch.bool)
    grid[:, 30:] = True
    w = GridWorld(grid, GridParams(robot_radius=1.0, step_size=2, max_range=10.0, goal_radius=1.0, max_steps=3))
    s, _ = w.reset(3, None, start=torch.tensor([[10, 10], [27, 10], [10, 20]]), goal=torch.tensor([[12, 10], [5, 5], [2, 2]]))
    s, obs, r, te, tr = w.step(s, torch.tensor([0, 0, 4]))  # east to goal, east into wall, west
    assert r.tolist() == [100.0, -100.0, -1.0] and te.tolist() == [True, True, False] and not tr.any()
    assert s.xy[1].tolist() == [29, 10]  # stopped at the first blocked cell (x = 29 is within r of the wall)
    s, *_ = w.step(s, torch.tensor([4, 4, 4]))
    s, _, r, te, tr = w.step(s, torch.tensor([4, 4, 4]))
    assert tr[2] and not te[2]  # time limit: truncated, not terminated
    wander = GridWorld(grid, GridParams(task="wander", robot_radius=1.0, step_size=2, max_range=10.0))
    s, obs = wander.reset(1, None, start=torch.tensor([[10, 10]]))
    assert obs.shape == (1, 16)
    _, _, r, te, _ = wander.step(s, torch.tensor([2]))
    assert r.tolist() == [1.0] and not te.any()


def test_shaping_is_the_potential_difference():
    """GridParams.shaping: reward + c (d - gamma_s d') (d: goal distance before, d': after), every
    branch (step, goal, collision) by hand; an episode's shaped return telescopes to the paper's
    return + gamma_s-discounted potential difference."""
    grid = torch.zeros(40, 40, dtype=torch.bool)
    grid[:, 30:] = True
    kw = dict(robot_radius=1.0, step_size=2, max_range=10.0, goal_radius=1.0, max_steps=20)
    plain, shaped = GridWorld(grid, GridParams(**kw)), GridWorld(grid, GridParams(**kw, shaping=0.5, shaping_gamma=0.9))
    start, goal = torch.tensor([[10, 10], [27, 10], [10, 20]]), torch.tensor([[12, 10], [5, 5], [2, 2]])
    a = torch.tensor([0, 0, 4])  # east to goal, east into wall, west
    (s0, _), (t0, _) = plain.reset(3, None, start=start, goal=goal), shaped.reset(3, None, start=start, goal=goal)
    s1, _, r, te, _ = plain.step(s0, a)
    t1, _, rs, te_s, _ = shaped.step(t0, a)
    d = lambda xy: [math.dist(p, q) for p, q in zip(xy.tolist(), goal.tolist())]  # noqa: E731
    expected = [ri + 0.5 * (do - 0.9 * dn) for ri, do, dn in zip(r.tolist(), d(s0.xy), d(s1.xy))]
    assert rs.tolist() == pytest.approx(expected, abs=1e-5) and torch.equal(te, te_s)
    assert rs[0] > 0 > rs[1] and rs[2] != -1.0  # a goal stays positive, a collision negative
    # telescoping over a walk west from (10, 20): sum gamma^t F_t = gamma^T Phi(s_T) - Phi(s_0), Phi = -c d
    st, _ = shaped.reset(1, None, start=torch.tensor([[10, 20]]), goal=torch.tensor([[2, 2]]))
    xs, total = [st.xy[0].tolist()], 0.0
    for t in range(3):
        st, _, rt, *_ = shaped.step(st, torch.tensor([4]))
        xs.append(st.xy[0].tolist())
        total += 0.9**t * (float(rt) + 1.0)  # the shaping part of the step reward
    phi = lambda xy: -0.5 * math.dist(xy, (2, 2))  # noqa: E731
    assert total == pytest.approx(0.9**3 * phi(xs[-1]) - phi(xs[0]), abs=1e-4)


def test_shaping_errors():
    for bad in (-0.1, float("nan"), float("inf"), True, "1"):
        with pytest.raises(ValueError, match=f"shaping must be a finite number >= 0, got {bad!r}"):
            GridParams(shaping=bad)
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="shaping_gamma must lie in"):
            GridParams(shaping=0.1, shaping_gamma=bad)
    with pytest.raises(ValueError, match="shaping needs the goal distance"):
        GridParams(task="wander", shaping=0.1)
    # too strong for the map: a collision's reward could turn positive (read as a success)
    with pytest.raises(ValueError, match=r"shaping 30.0 .* too large for this map"):
        GridWorld("sparse", GridParams(shaping=30.0))
    with pytest.raises(ValueError, match=r"too large"):  # a goal's could turn negative
        GridWorld("sparse", GridParams(shaping=5.0, goal_radius=25.0, shaping_gamma=1.0))
    GridWorld("sparse", GridParams(shaping=1.0))  # the largest the examples use: fine


def test_bad_starts_and_params_raise(world):
    with pytest.raises(ValueError, match="outside"):
        world.reset(1, None, start=torch.tensor([[500, 1]]))
    with pytest.raises(ValueError, match="shape"):
        world.reset(2, None, start=torch.tensor([[5, 5]]))
    with pytest.raises(TypeError, match="int64"):
        world.reset(1, None, start=torch.tensor([[5.0, 5.0]]))
    with pytest.raises(ValueError, match="collision"):
        world.reset(1, None, start=torch.tensor([[0, 0]]))
    with pytest.raises(ValueError, match="task"):
        GridParams(task="fly")
    with pytest.raises(ValueError, match="step_size"):
        GridParams(step_size=0)
    with pytest.raises(ValueError, match="one shape"):
        GridWorld([small_map(0), small_map(1, 50, 80)])


# ------------------------------------------------------------------ discretiser
def test_discretizer_sectors_and_bins_by_hand():
    d = RangeDiscretizer(16, sectors=8, edges=(10.0, 30.0))
    assert d.members[0].nonzero().flatten().tolist() == [0, 1, 15]
    assert d.members[3].nonzero().flatten().tolist() == [5, 6, 7]
    r = torch.full((1, 16), 50.0)
    r[0, 1] = 9.0  # sectors 0 and 1 see it
    r[0, 8] = 10.0  # sector 4: bin 1 (edges are inclusive on the left)
    assert d.range_bins(r).tolist() == [[0, 0, 2, 2, 1, 2, 2, 2]]
    assert d(r).item() == 0 + 0 * 3 + 2 * 9 + 2 * 27 + 1 * 81 + 2 * 243 + 2 * 729 + 2 * 2187
    assert d.num_states == 3**8


def test_discretizer_round_trips():
    d = RangeDiscretizer(16, sectors=4, edges=(5.0, 15.0), bearing_sectors=8)
    idx = torch.arange(d.num_states)
    bins, bearing = d.decode(idx)
    assert torch.equal(d.encode_bins(bins, bearing), idx)
    g = torch.Generator().manual_seed(0)
    ranges = torch.rand(500, 16, generator=g) * 20
    b = torch.rand(500, generator=g) * 2 * math.pi - math.pi
    obs = torch.cat([ranges, torch.cos(b)[:, None], torch.sin(b)[:, None]], -1)
    s = d(obs)
    bins2, bearing2 = d.decode(s)
    assert torch.equal(bins2, d.range_bins(ranges))
    ref_bearing = torch.tensor([int(math.floor((v + math.pi / 8) / (math.pi / 4))) % 8 for v in b.tolist()])
    assert torch.equal(bearing2, ref_bearing)


def test_discretizer_errors():
    with pytest.raises(ValueError, match="increasing"):
        RangeDiscretizer(edges=(3.0, 1.0))
    with pytest.raises(ValueError, match="no sensor"):
        RangeDiscretizer(4, sectors=16)
    d = RangeDiscretizer(16, sectors=2, edges=(1.0,))
    with pytest.raises(ValueError, match="index values"):
        d.decode(torch.tensor([4]))
    with pytest.raises(TypeError, match="int64"):
        d.decode(torch.tensor([1.0]))
    with pytest.raises(ValueError, match="columns"):
        d(torch.zeros(2, 8))


# ------------------------------------------------------------------ rendering
def test_render_and_trajectory_png(world, tmp_path):
    s, _ = world.reset(3, torch.Generator().manual_seed(0))
    img = render_grid(world, s)
    assert img.shape == (60, 80, 3) and img.dtype == np.uint8
    x, y = s.xy[s.map_id == 0][0].tolist()
    assert img[59 - y, x].tolist() == [40, 90, 220]  # robot (blue) at its cell, image row flipped
    oy, ox = world.grids[0].nonzero()[0].tolist()
    assert img[59 - oy, ox].sum() < 255 * 3  # obstacles are not white
    path = tmp_path / "traj.png"
    save_trajectories_png(path, world, [np.array([[10, 10], [20, 15], [30, 30]])], goals=[[30, 30]], title="t")
    assert path.stat().st_size > 1000
    with pytest.raises(ValueError, match="shape"):
        save_trajectories_png(path, world, [np.zeros((3, 3))])


@pytest.mark.parametrize("bearing_sectors", [0, 8])
def test_discretizer_distance_bins_against_a_loop(bearing_sectors):
    """Goal-distance bins: the index against a plain loop over the mixed radix, and the round trip."""
    edges = (25.0, 50.0, 100.0)
    d = RangeDiscretizer(16, sectors=4, edges=(5.0, 15.0), bearing_sectors=bearing_sectors, distance_edges=edges)
    G = max(bearing_sectors, 1)
    assert d.num_states == 3**4 * G * 4 and d.distance_bins == 4 and d.distance_column == 18
    g = torch.Generator().manual_seed(1)
    ranges = torch.rand(300, 16, generator=g) * 20
    b = torch.rand(300, generator=g) * 2 * math.pi - math.pi
    dist = torch.rand(300, generator=g) * 130
    dist[:4] = torch.tensor(edges + (float("nan"),))  # on an edge: the upper bin; NaN: the last
    obs = torch.cat([ranges, torch.cos(b)[:, None], torch.sin(b)[:, None], dist[:, None]], -1)
    s = d(obs)
    bins, bearing = d.range_bins(ranges), (d.bearing_bin(obs[:, 16], obs[:, 17]) if bearing_sectors else None)
    for n in range(300):
        v = dist[n].item()
        k = 3 if math.isnan(v) else sum(e <= v for e in edges)
        ref = sum(int(bins[n, j]) * 3**j for j in range(4)) + 81 * ((int(bearing[n]) if bearing_sectors else 0) + G * k)
        assert int(s[n]) == ref, n
    assert d.decode_distance(s)[:4].tolist() == [1, 2, 3, 3]
    assert torch.equal(d.decode(s)[0], bins)
    idx = torch.arange(d.num_states)
    b2, g2 = d.decode(idx)
    assert torch.equal(d.encode_bins(b2, g2, d.decode_distance(idx)), idx)


def test_discretizer_distance_errors():
    with pytest.raises(ValueError, match=r"distance_edges .*\[5.0, 1.0\]"):
        RangeDiscretizer(distance_edges=(5.0, 1.0))
    with pytest.raises(ValueError, match="distance_column must be an int >= 0, got -1"):
        RangeDiscretizer(distance_edges=(5.0,), distance_column=-1)
    d = RangeDiscretizer(16, distance_edges=(5.0,), distance_column=20)
    with pytest.raises(ValueError, match="distance column 20"):
        d(torch.zeros(2, 19))


def test_fixed_start_and_goal():
    """GridParams.start / .goal fix every episode's cells; the generator advances as without them."""
    fixed = GridWorld("sparse", GridParams(start=(30, 200), goal=(570, 200), min_goal_distance=0.0))
    free = GridWorld("sparse", GridParams(min_goal_distance=0.0))
    ga, gb = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    state, obs = fixed.reset(5, ga)
    free.reset(5, gb)
    assert state.xy.tolist() == [[30, 200]] * 5 and state.goal.tolist() == [[570, 200]] * 5
    assert torch.allclose(obs[:, -1], torch.full((5,), 540.0))
    assert torch.equal(torch.rand(3, generator=ga), torch.rand(3, generator=gb))
    # a partial reset keeps the others and puts the masked robots at the start
    moved = GridState(state.xy + 4, state.goal, state.map_id, state.t + 1)
    mask = torch.tensor([True, False, False, True, False])
    again, _ = fixed.reset(5, ga, state=moved, mask=mask)
    assert again.xy[mask].tolist() == [[30, 200]] * 2 and again.xy[~mask].tolist() == [[34, 204]] * 3


def test_fixed_goal_with_exploring_starts():
    """GridParams(goal=) alone: every episode has that goal, and the starts are sampled free cells
    (the exploring starts of benchmarks/neural_corridor_pilot.py's grid-*-es tasks)."""
    w = GridWorld("sparse", GridParams(goal=(570, 200)))
    state, obs = w.reset(64, torch.Generator().manual_seed(0))
    assert state.goal.tolist() == [[570, 200]] * 64
    assert len({tuple(c) for c in state.xy.tolist()}) > 50  # the starts spread over the map
    assert not w.collides(state.map_id, state.xy).any()
    dist = (state.goal - state.xy).to(torch.float32).norm(dim=-1)
    assert torch.allclose(obs[:, -1], dist)


def test_fixed_start_and_goal_errors():
    with pytest.raises(ValueError, match=r"start must be None or a cell \(x, y\) of two ints, got \(1, 2, 3\)"):
        GridParams(start=(1, 2, 3))
    with pytest.raises(ValueError, match="got \\(1.5, 2\\)"):
        GridParams(goal=(1.5, 2))
    with pytest.raises(ValueError, match="fixed goal needs task 'navigation', got task 'wander'"):
        GridParams(task="wander", goal=(10, 10))
    with pytest.raises(ValueError, match=r"params.start \[700, 10\] is outside the 600 x 400 map"):
        GridWorld("sparse", GridParams(start=(700, 10)))
    with pytest.raises(ValueError, match=r"params.start \[0, 0\] is in collision"):
        GridWorld("sparse", GridParams(start=(0, 0)))


def test_last_move_in_the_observation():
    """GridParams.last_move: the last column is the previous move, -1 after a (partial) reset."""
    w = GridWorld("sparse", GridParams(last_move=True))
    assert w.obs_dim == 20 and w.move_column == 19 and w.obs_high[-1] == 7 and w.obs_low[-1] == -1
    g = torch.Generator().manual_seed(2)
    state, obs = w.reset(4, g)
    assert obs[:, 19].tolist() == [-1.0] * 4
    action = torch.tensor([0, 3, 5, 7])
    state, obs, *_ = w.step(state, action)
    assert obs[:, 19].tolist() == [0.0, 3.0, 5.0, 7.0] and torch.equal(state.last_move, action)
    plain = GridWorld("sparse")
    assert torch.equal(obs[:, :19], plain.observe(state))  # the other columns are the plain env's
    mask = torch.tensor([False, True, False, True])
    again, obs2 = w.reset(4, g, state=state, mask=mask, prev_obs=obs)
    assert obs2[:, 19].tolist() == [0.0, -1.0, 5.0, -1.0] and torch.equal(obs2, w.observe(again))
    wander = GridWorld("sparse", GridParams(task="wander", last_move=True))
    assert wander.obs_dim == 17 and wander.move_column == 16
    for params in (GridParams(), GridParams(last_move=True), GridParams(task="wander", last_move=True)):
        world = GridWorld("sparse", params)  # the parameters know the layout before a world is built
        assert params.obs_dim == world.observe(world.reset(2, g)[0]).shape[-1] and params.move_column == world.move_column
    with pytest.raises(ValueError, match="last_move must be a bool, got 1"):
        GridParams(last_move=1)


def test_nearest_flag_by_hand():
    """GridParams.nearest_flag: 1 after a reset and where the goal distance is below every earlier one
    of the episode (strictly), else 0; the last column, after the previous move; partial resets."""
    w = GridWorld("sparse", GridParams(last_move=True, nearest_flag=True, start=(300, 120), goal=(300, 150)))
    assert w.obs_dim == 21 and w.move_column == 19 and w.nearest_column == 20
    assert (w.obs_low[-1], w.obs_high[-1]) == (0.0, 1.0)
    g = torch.Generator().manual_seed(0)
    state, obs = w.reset(2, g)
    assert obs[:, 20].tolist() == [1.0, 1.0] and state.best_d2.tolist() == [900, 900]
    north, south = torch.tensor([2, 2]), torch.tensor([6, 6])
    flags, best = [], []
    for action in (north, south, north, north):  # distances 26, 30, 26, 22
        state, obs, _, term, trunc = w.step(state, action)
        assert not bool((term | trunc).any())
        flags.append(obs[0, 20].item())
        best.append(int(state.best_d2[0]))
    assert flags == [1.0, 0.0, 0.0, 1.0] and best == [676, 676, 676, 484]
    assert obs[0, 19].item() == 2.0  # the previous move is still there
    plain = GridWorld("sparse", GridParams(last_move=True, start=(300, 120), goal=(300, 150)))
    assert torch.equal(obs[:, :20], plain.observe(GridState(state.xy, state.goal, state.map_id, state.t, state.last_move)))
    state, obs, *_ = w.step(state, south)
    assert obs[:, 20].tolist() == [0.0, 0.0]
    mask = torch.tensor([False, True])
    again, obs2 = w.reset(2, g, state=state, mask=mask, prev_obs=obs)
    assert obs2[:, 20].tolist() == [0.0, 1.0] and again.best_d2.tolist() == [484, 900]
    assert torch.equal(obs2, w.observe(again))
    kept = state.where(torch.tensor([False, True]), again)  # where() carries the flag and the distance
    assert kept.best_d2.tolist() == [484, 900] and kept.nearest.tolist() == [False, True]
    d = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, move_column=19, nearest_column=20)
    assert d.num_states == 2**8 * 8 * 9 * 2 and d.decode_nearest(d(obs2)).tolist() == [0, 1]
    assert torch.equal(d(obs2) % (2**8 * 8 * 9), RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8,
                                                                    move_column=19)(obs2[:, :20]))
    for params in (GridParams(nearest_flag=True), GridParams(last_move=True, nearest_flag=True)):
        world = GridWorld("sparse", params)
        assert params.obs_dim == world.observe(world.reset(2, g)[0]).shape[-1] == params.nearest_column + 1
    with pytest.raises(ValueError, match="nearest_flag must be a bool, got 1"):
        GridParams(nearest_flag=1)
    with pytest.raises(ValueError, match="nearest_flag needs the goal: task 'navigation', not 'wander'"):
        GridParams(task="wander", nearest_flag=True)
    with pytest.raises(ValueError, match="nearest_column must be None or an int >= 0, got -1"):
        RangeDiscretizer(nearest_column=-1)
    with pytest.raises(ValueError, match="nearest column 20"):
        d(torch.zeros(2, 20))


def test_discretizer_move_bins_against_a_loop():
    """Move bins: the index against a plain loop over the mixed radix, clamping, and the round trip."""
    d = RangeDiscretizer(16, sectors=4, edges=(5.0, 15.0), bearing_sectors=8, distance_edges=(50.0,), move_column=19)
    assert d.num_states == 3**4 * 8 * 2 * 9 and d.move_bins == 9
    g = torch.Generator().manual_seed(4)
    n = 200
    ranges = torch.rand(n, 16, generator=g) * 20
    b = torch.rand(n, generator=g) * 2 * math.pi - math.pi
    dist = torch.rand(n, generator=g) * 100
    move = torch.randint(-1, 8, (n,), generator=g).to(torch.float32)
    move[:4] = torch.tensor([float("nan"), -3.0, 9.0, 2.4])  # clamped / rounded: bins 0, 0, 8, 3
    obs = torch.cat([ranges, torch.cos(b)[:, None], torch.sin(b)[:, None], dist[:, None], move[:, None]], -1)
    s = d(obs)
    bins, bearing = d.range_bins(ranges), d.bearing_bin(obs[:, 16], obs[:, 17])
    for i in range(n):
        v = move[i].item()
        m = 0 if math.isnan(v) else min(max(round(v), -1), 7) + 1
        k = int(dist[i].item() >= 50.0)
        ref = sum(int(bins[i, j]) * 3**j for j in range(4)) + 81 * (int(bearing[i]) + 8 * (k + 2 * m))
        assert int(s[i]) == ref, i
    assert d.decode_move(s)[:4].tolist() == [0, 0, 8, 3]
    idx = torch.arange(d.num_states)
    b2, g2 = d.decode(idx)
    assert torch.equal(d.encode_bins(b2, g2, d.decode_distance(idx), d.decode_move(idx)), idx)
    with pytest.raises(ValueError, match="move_column must be None or an int >= 0, got -2"):
        RangeDiscretizer(move_column=-2)
    with pytest.raises(ValueError, match="num_moves must be a positive int, got 0"):
        RangeDiscretizer(move_column=3, num_moves=0)
    with pytest.raises(ValueError, match="move column 19"):
        d(torch.zeros(2, 19))


def test_memory_followers_against_a_loop():
    """qirl_envs.grid_policies' hand-written tables (slide keeper, bug follower) against a plain
    per-state loop of their rules, on a random sample of the 36 864 states."""
    from qirl_envs.grid_policies import memory_followers

    d = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, move_column=19, nearest_column=20)
    tables = memory_followers(d)
    assert set(tables) == {"slide keeper", "bug follower"}
    assert memory_followers(RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8)) == {}  # no move: none

    def first_free(free, base, offsets):
        for o in offsets:
            if free[(base + o) % 8]:
                return (base + o) % 8
        return base

    states = torch.randint(0, d.num_states, (3000,), generator=torch.Generator().manual_seed(1))
    bins, bearing = d.decode(states)
    move, nearest = d.decode_move(states) - 1, d.decode_nearest(states)
    for i, s in enumerate(states.tolist()):
        free = [bool(bins[i, j] == 1) for j in range(8)]
        b, m = int(bearing[i]), int(move[i])
        offset = ((max(m, 0) - b + 4) % 8) - 4
        if free[b]:
            keep = b
        elif m >= 0 and free[m] and abs(offset) <= 2:
            keep = m
        else:
            keep = first_free(free, b, (-1, 1, -2, 2, -3, 3, 4))
        assert int(tables["slide keeper"][0, s]) == keep, s
        if nearest[i] == 1 or m < 0:
            bug = keep
        else:
            t = -1 if offset > 0 else 1
            bug = first_free(free, m, (0, t, 2 * t, 3 * t, -t, -2 * t, -3 * t, 4))
        assert int(tables["bug follower"][0, s]) == bug, s


@pytest.mark.parametrize("method", ["judged-action", "q-epsilon-greedy"])
def test_seed_tables_of_the_grid_example_start_the_learners_from_a_hand_written_table(method):
    """examples/grid_navigation.py ``--init-policy``: after seed_tables every learner's greedy policy is the
    hand-written one, Q is 0 / -gap, the amplitudes are the epsilon-greedy rows, and the kernel accepts the
    tables (it validates them) and trains from them."""
    import os
    import sys

    from qirl_envs import GridNavEnv
    from qirl_torch.amplitudes import probabilities
    from qirl_torch.hyperparameters import Hyperparameters
    from qirl_torch.nav_runner import NavRunner

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "examples"))
    from grid_navigation import algorithm, seed_tables

    from qirl_envs.grid_policies import hand_written_tables

    params = GridParams(task="navigation", max_steps=200, last_move=True, nearest_flag=True)
    d = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, move_column=params.move_column,
                         nearest_column=params.nearest_column)
    policy = hand_written_tables(d)["bug follower"]
    hp = Hyperparameters.create(2, eta=0.1, gamma=0.99, epsilon=0.1, seed=[0, 1])
    runner = NavRunner(GridNavEnv(2, "sparse", params=params, seed=0), algorithm(method, d.num_states), hp, 50, d)
    seed_tables(runner, policy, 50.0, 0.1)
    assert torch.equal(runner.greedy_actions(), policy.expand(2, -1))
    q = runner.tables["q"]
    assert set(q.unique().tolist()) == {0.0, -50.0} and torch.equal(q.argmax(-1), policy.expand(2, -1))
    if "amplitudes" in runner.tables:
        p = probabilities(runner.tables["amplitudes"]).double()
        assert torch.allclose(p.sum(-1), torch.ones(2, d.num_states, dtype=torch.float64))
        assert torch.allclose(p.gather(-1, policy.expand(2, -1)[..., None]), torch.tensor(0.9 + 0.1 / 8, dtype=torch.float64))
    seeded = q.clone()
    runner.run(max_steps=300)
    assert runner.counter == 300 and not torch.equal(q, seeded)  # trained from the seeded tables
    with pytest.raises(ValueError, match="masked action"):
        runner.action_mask[0, policy[0, 0]] = False
        seed_tables(runner, policy, 50.0, 0.1)


def test_step_coverage_of_the_grid_example_against_a_loop():
    """examples/grid_navigation.py's step_coverage (the greedy runs' steps in never-updated states, and agreeing
    with the bug follower) and untrained_rows against plain loops over synthetic runs."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "examples"))
    from grid_navigation import step_coverage, untrained_rows

    from qirl_envs.grid_policies import memory_followers

    d = RangeDiscretizer(16, edges=(10.0,), bearing_sectors=8, move_column=19, nearest_column=20)
    gen = torch.Generator().manual_seed(3)
    L, N, T, S = 3, 7, 11, d.num_states
    q0 = torch.randn(L, S, 8, generator=gen)
    q = q0.clone()
    q[:, ::2, 1] += 1.0  # the even states updated
    untrained = untrained_rows({"q": q}, {"q": q0})
    assert torch.equal(untrained, (torch.arange(S) % 2 == 1).expand(L, -1))
    g = {"states": torch.randint(0, S, (N, T), generator=gen), "steps": torch.randint(1, T + 1, (N,), generator=gen),
         "success": torch.rand(N, generator=gen) < 0.5}
    learner = torch.randint(0, L, (N,), generator=gen)
    greedy = torch.randint(0, 8, (L, S), generator=gen)
    bug = memory_followers(d)["bug follower"][0]
    cold, failed_cold, agree, alive, failed = 0, 0, 0, 0, 0
    for n in range(N):
        for t in range(int(g["steps"][n])):
            s, l = int(g["states"][n, t]), int(learner[n])
            alive += 1
            cold += bool(untrained[l, s])
            agree += int(greedy[l, s]) == int(bug[s])
            if not g["success"][n]:
                failed += 1
                failed_cold += bool(untrained[l, s])
    out = step_coverage(greedy, g, learner, untrained, bug)
    assert out["steps_in_untrained_states"] == pytest.approx(cold / alive)
    assert out["learned_is_bug_all_steps"] == pytest.approx(agree / alive)
    assert out["failed_steps_in_untrained_states"] == (pytest.approx(failed_cold / failed) if failed else None)
