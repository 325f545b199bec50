"""Office corridor robot (Sec. V-B, Figs. 8-9): floor plan, kinematics, collisions, sensors."""

import math

import numpy as np
import pytest
import torch

from qirl_envs.corridor import Corridor, CorridorParams, diff_drive_step, office_floor_plan, twist_to_wheels, wheels_to_twist
from qirl_envs.render import render_corridor, save_trajectories_png
from qirl_envs.sensors import RangeSensorModel


def test_floor_plan_layout():
    plan = office_floor_plan(corridor_length=20, corridor_width=2, room_width=4, room_depth=4, door_width=1, target_room=("south", 1))
    assert plan.rooms.shape == (10, 4) and plan.segments.shape == (24, 2, 2)
    assert plan.target_rect.tolist() == [4.0, -4.0, 8.0, 0.0]
    c = Corridor(plan)
    # the 1 m door of the target room lets the 0.5 m robot through: the doorway centre is 0.5 m
    # from both jambs; 0.2 m off centre it is 0.3 m away (still free); on a jamb it collides
    assert c.collides(torch.tensor([[6.0, 0.0, 0.0], [6.2, 0.0, 0.0], [5.6, 0.0, 0.0]])).tolist() == [False, False, True]
    door = torch.tensor([[6.0, -0.0, 0.0]])
    from qirl_envs.sensors import point_segment_distance

    assert point_segment_distance(door[:, :2], plan.segments.float()).item() == pytest.approx(0.5)
    with pytest.raises(ValueError, match="target_room"):
        office_floor_plan(target_room=("east", 0))
    with pytest.raises(ValueError, match="door_width"):
        office_floor_plan(door_width=5.0)


def euler(pose, v, om, dt, n=20000):
    x, y, th = pose
    h = dt / n
    for _ in range(n):
        x += v * math.cos(th) * h
        y += v * math.sin(th) * h
        th += om * h
    return x, y, math.atan2(math.sin(th), math.cos(th))


@pytest.mark.parametrize("v,om", [(1.0, 0.0), (0.6, 1.2), (2.0, -3.0), (0.0, 1.6), (0.5, 1e-9)])
def test_diff_drive_matches_integration(v, om):
    pose = torch.tensor([[0.3, -0.2, 0.7]], dtype=torch.float64)
    got = diff_drive_step(pose, torch.tensor([v], dtype=torch.float64), torch.tensor([om], dtype=torch.float64), 0.25)[0]
    assert got.tolist() == pytest.approx(euler((0.3, -0.2, 0.7), v, om, 0.25), abs=1e-4)


def test_diff_drive_closed_form_cases():
    z = torch.zeros(1, 3, dtype=torch.float64)
    one = torch.ones(1, dtype=torch.float64)
    assert diff_drive_step(z, one, 0 * one, 2.0)[0].tolist() == pytest.approx([2.0, 0.0, 0.0])
    quarter = diff_drive_step(z, one, one, math.pi / 2)[0]  # quarter circle of radius 1
    assert quarter.tolist() == pytest.approx([1.0, 1.0, math.pi / 2])
    full = diff_drive_step(z, one, one, 2 * math.pi)[0]
    assert full.tolist() == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    l, r = twist_to_wheels(0.6, 1.2, 0.4)
    assert (l, r) == pytest.approx((0.36, 0.84)) and wheels_to_twist(l, r, 0.4) == pytest.approx((0.6, 1.2))
    with pytest.raises(ValueError, match="max_wheel_speed"):
        CorridorParams(commands=((2.4, 2.0),))


def noiseless(**kw):
    exact_us = RangeSensorModel(0.2, 7.0, 0.0, 0.0, 0.0)
    exact_ir = RangeSensorModel(0.08, 0.8, 0.0, 0.0, 0.0)
    return CorridorParams(ultrasonic=exact_us, infrared=exact_ir, **kw)


def test_sensor_readings_noiseless_geometry():
    c = Corridor(params=noiseless(raw_pairs=True))
    s, obs = c.reset(1, None, start=torch.tensor([[3.5, 1.0, 0.0]]))  # between doors
    fused, us, ir = obs[0, :6], obs[0, 6:12], obs[0, 12:18]
    # left/right walls 1 m from the centre -> 0.75 m from the rim sensors; rear wall 3.5 m -> 3.25
    assert fused[2].item() == pytest.approx(0.75) and fused[4].item() == pytest.approx(0.75)
    assert fused[3].item() == pytest.approx(3.25)
    assert ir[2].item() == pytest.approx(0.75) and ir[3].item() == pytest.approx(0.8)  # IR out of range
    assert us[0].item() == pytest.approx(7.0)  # corridor ahead longer than 7 m
    # goal bearing/distance from odometry = true pose here
    gx, gy = c.goal_xy.tolist()
    assert obs[0, 20].item() == pytest.approx(math.hypot(gx - 3.5, gy - 1.0), rel=1e-5)


def test_sensor_statistics_through_env():
    c = Corridor()  # default noise
    pose = torch.tensor([[3.5, 1.0, 0.0]]).expand(20000, 3).contiguous()
    from qirl_envs.corridor import CorridorState

    s = CorridorState(pose, pose.clone(), torch.zeros(20000, dtype=torch.int64))
    obs = c.observe(s, torch.Generator().manual_seed(0))
    rear = obs[:, 3]  # true 3.25 m: sonar only (IR out of range) -> mean 3.25, sd 0.01 + 0.01 * 3.25
    hit = rear < 7.0
    assert abs(1 - hit.float().mean().item() - 0.05) < 0.01
    assert rear[hit].mean().item() == pytest.approx(3.25, abs=2e-3)
    assert rear[hit].std().item() == pytest.approx(0.0425, rel=0.05)
    left = obs[:, 2]  # true 0.75 m: IR (sd 0.02), sonar when IR misses (2 %)
    assert left.mean().item() == pytest.approx(0.75, abs=0.02)


def test_collision_goal_and_truncation():
    c = Corridor(params=noiseless(max_steps=5))
    # robot 0 faces the north wall, its rim 0.15 m away (one 0.25 m step hits it); robot 1 stands in the target room's doorway facing in
    tx = float(c.goal_xy[0])
    start = torch.tensor([[3.5, 1.6, math.pi / 2], [tx, 1.5, math.pi / 2], [3.5, 1.0, 0.0]])
    s, _ = c.reset(3, None, start=start)
    rewards, terms = [], []
    for _ in range(12):
        s, obs, r, te, tr = c.step(s, torch.tensor([0, 0, 3]))
        rewards.append(r.tolist())
        terms.append(te.tolist())
        if te[1]:
            break
    assert rewards[0][0] == -100.0 and terms[0][0]
    assert rewards[-1][1] == 100.0 and terms[-1][1]
    assert c.in_target(s.pose[1:2]).item()
    c2 = Corridor(params=noiseless(max_steps=3))
    s, _ = c2.reset(1, None, start=torch.tensor([[3.5, 1.0, 0.0]]))
    for k in range(3):
        s, _, r, te, tr = c2.step(s, torch.tensor([3]))  # turn in place
    assert tr.item() and not te.item() and r.item() == -1.0


def test_shaping_is_the_room_distance_gained():
    """CorridorParams.shaping: reward + c (d - gamma_s d') (d: true distance to the target room's
    centre before the step, d': after), every branch (step, turn on the spot, goal, collision) by
    hand; the shaped return of a drive telescopes to the paper's return + c (d_0 - d_T)."""
    kw = dict(max_steps=50)
    plain, shaped = Corridor(params=noiseless(**kw)), Corridor(params=noiseless(**kw, shaping=2.0, shaping_gamma=0.9))
    tx = float(plain.goal_xy[0])
    # north wall ahead; the room's doorway, facing in; turning on the spot; driving east
    start = torch.tensor([[3.5, 1.6, math.pi / 2], [tx, 2.6, math.pi / 2], [3.5, 1.0, 0.0], [5.0, 1.0, 0.0]])
    a = torch.tensor([0, 0, 3, 0])
    (s0, _), (t0, _) = plain.reset(4, None, start=start), shaped.reset(4, None, start=start)
    s1, _, r, te, _ = plain.step(s0, a)
    t1, _, rs, te_s, _ = shaped.step(t0, a)
    goal = plain.goal_xy.tolist()
    d = lambda pose: [math.dist(p[:2], goal) for p in pose.tolist()]  # noqa: E731
    expected = [ri + 2.0 * (do - 0.9 * dn) for ri, do, dn in zip(r.tolist(), d(s0.pose), d(s1.pose))]
    assert rs.tolist() == pytest.approx(expected, abs=1e-4) and torch.equal(te, te_s)
    assert te.tolist() == [True, True, False, False] and r.tolist() == [-100.0, 100.0, -1.0, -1.0]
    assert rs[0] < 0 < rs[1] and rs[3] > -1.0  # a collision stays negative, a goal positive; driving east pays
    # gamma_s = 1: the shaping of a drive east sums to c (d_0 - d_T), whatever the path
    flat = Corridor(params=noiseless(**kw, shaping=2.0))
    st, _ = flat.reset(1, None, start=torch.tensor([[2.0, 1.0, 0.0]]))
    d0, total = d(st.pose)[0], 0.0
    for action in (0, 0, 1, 2, 3, 0):
        st, _, rt, *_ = flat.step(st, torch.tensor([action]))
        total += float(rt) + 1.0
    assert total == pytest.approx(2.0 * (d0 - d(st.pose)[0]), abs=1e-4)


def test_shaping_errors():
    for bad in (-0.1, float("nan"), float("inf"), True, "1"):
        with pytest.raises(ValueError, match=f"shaping must be a finite number >= 0, got {bad!r}"):
            CorridorParams(shaping=bad)
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="shaping_gamma must lie in"):
            CorridorParams(shaping=0.1, shaping_gamma=bad)
    # too strong for the floor plan: a collision's reward could turn positive (read as a success)
    with pytest.raises(ValueError, match=r"shaping 500.0 .* too large for this floor plan"):
        Corridor(params=CorridorParams(shaping=500.0))
    with pytest.raises(ValueError, match=r"too large"):  # a goal's could turn negative (d' up to 2.5 m in the room)
        Corridor(params=CorridorParams(shaping=45.0, goal_reward=100.0, collision_reward=-1000.0))
    Corridor(params=CorridorParams(shaping=10.0))  # far above what the examples use: fine


def test_odometry_noise_and_determinism():
    c = Corridor(params=CorridorParams(odometry_noise=0.05))
    runs = []
    for _ in range(2):
        g = torch.Generator().manual_seed(4)
        s, o = c.reset(8, g)
        obs = [o]
        for _ in range(10):
            s, o, *_ = c.step(s, torch.zeros(8, dtype=torch.int64), g)
            obs.append(o)
        runs.append((s, torch.stack(obs)))
    assert torch.equal(runs[0][1], runs[1][1])
    s = runs[0][0]
    assert not torch.allclose(s.odom, s.pose)  # encoder noise makes odometry drift
    assert (s.odom[:, :2] - s.pose[:, :2]).norm(dim=-1).max() < 0.5
    c0 = Corridor()
    g = torch.Generator().manual_seed(4)
    s, _ = c0.reset(8, g)
    s, *_ = c0.step(s, torch.zeros(8, dtype=torch.int64), g)
    assert torch.allclose(s.odom, s.pose)


def test_start_errors():
    c = Corridor()
    with pytest.raises(ValueError, match="collision"):
        c.reset(1, None, start=torch.tensor([[0.1, 1.0, 0.0]]))
    with pytest.raises(TypeError, match="float"):
        c.reset(1, None, start=torch.tensor([[1, 1, 0]]))


def test_render_and_trajectory(tmp_path):
    c = Corridor()
    s, _ = c.reset(2, torch.Generator().manual_seed(0))
    img = render_corridor(c, s)
    assert img.dtype == np.uint8 and img.shape[2] == 3
    assert (img == np.array([40, 90, 220], dtype=np.uint8)).all(-1).sum() > 50  # robot discs drawn
    save_trajectories_png(tmp_path / "c.png", c, [s.pose[:, :2]])
    assert (tmp_path / "c.png").stat().st_size > 1000


def test_exploring_starts_spread_the_starts_along_the_corridor():
    from qirl_envs.corridor import exploring_starts

    plan = office_floor_plan(target_room=("north", 3))
    train_plan, jitter = exploring_starts(plan)
    # the recipe the studies were run with (examples/corridor.py --train-starts corridor, the neural room study)
    assert train_plan.start == (7.5, plan.start[1], 0.0) and jitter == (6.5, 0.3, math.pi)
    assert train_plan.target == plan.target and torch.equal(train_plan.segments, plan.segments)
    c = Corridor(train_plan, CorridorParams(start_jitter=jitter))
    pose = c.reset(4096, torch.Generator().manual_seed(0))[0].pose
    x, y, theta = pose[:, 0], pose[:, 1], pose[:, 2]
    assert 1.0 <= x.min() < 1.5 and 13.5 < x.max() <= 14.0       # uniform over x in [1, 14] m
    assert (y - plan.start[1]).abs().max() <= 0.3 + 1e-6
    assert theta.min() < -3.0 and theta.max() > 3.0              # any heading
    assert not c.collides(pose).any()


@pytest.mark.parametrize("kwargs, message", [
    (dict(x_range=(14.0, 1.0)), r"x_range \(14.0, 1.0\)"),
    (dict(x_range=(1.0, 30.0)), r"x_range \(1.0, 30.0\) leaves the plan's bounds"),
    (dict(x_range=(float("nan"), 2.0)), "x_range"),
    (dict(y_jitter=-0.1), "y_jitter -0.1"),
])
def test_exploring_starts_refuse_bad_ranges(kwargs, message):
    from qirl_envs.corridor import exploring_starts

    with pytest.raises(ValueError, match=message):
        exploring_starts(office_floor_plan(), **kwargs)
