"""The office-corridor robot of the paper's Sec. V-B (MT-R, Figs. 8-9), batched over robots.

A continuous floor plan in metres (walls as line segments, :func:`office_floor_plan`): a straight
corridor along +x with rooms on both sides, each opening on the corridor through a door. A
two-wheel differential-drive robot (MT-R: base diameter 0.5 m, max speed 2.5 m/s) starts at the
west end of the corridor and must enter the target room. Reward -1 per step, +100 when the whole
robot disc is inside the target room, -100 when the disc touches a wall (the paper's values); the
episode is truncated after ``max_steps``. With ``CorridorParams.shaping = c > 0`` each step adds
``c (d - gamma_s d')``, ``d`` the true distance from the robot to the target room's centre in metres
(potential-based shaping, envs/shaping.py; ``c = 0``, the default, is the paper's reward).

Sensors: six ultrasonic (0.2-7 m) + infrared (0.08-0.8 m) pairs on the base rim, pointing at
``SENSOR_ANGLES_DEG`` (front, front-left, left, rear, right, front-right; Fig. 8 is not in the text,
this is our choice). Each pair is fused by :func:`sensors.fuse_pair`.

Observation float32 ``[B, 6 (+ 12) + 3]``: the six fused ranges, optionally the raw pairs (six
ultrasonic then six infrared), then ``cos b, sin b, d``: bearing ``b`` (robot frame) and distance of
the target room's centre computed from odometry (the pose integrated from the wheel speeds, with
optional encoder noise).

gymnax-style: :class:`Corridor` holds the floor plan and parameters; ``reset``/``step`` are pure
functions of a :class:`CorridorState` (randomness from an explicit ``torch.Generator``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch

from .sensors import INFRARED, ULTRASONIC, RangeSensorModel, fuse_pair, point_segment_distance, ray_segment_distance
from .shaping import check_shaping_params, check_terminal_signs, goal_distance, shaped_reward

SENSOR_ANGLES_DEG = (0.0, 45.0, 90.0, 180.0, -90.0, -45.0)

#: Motion commands ``(v m/s, omega rad/s)``: forward, forward-left, forward-right, turn left, turn right.
DEFAULT_COMMANDS = ((1.0, 0.0), (0.6, 1.2), (0.6, -1.2), (0.0, 1.6), (0.0, -1.6))


# ----------------------------------------------------------------------------- floor plan
@dataclass(frozen=True)
class FloorPlan:
    """Walls ``segments`` float64 ``[S, 2, 2]`` (metres), room rectangles ``rooms`` ``[R, 4]``
    (x0, y0, x1, y1), the index of the target room, the nominal start pose (x, y, theta), and the
    bounding box (x0, y0, x1, y1)."""

    segments: torch.Tensor
    rooms: torch.Tensor
    target: int
    start: tuple[float, float, float]
    bounds: tuple[float, float, float, float]

    @property
    def target_rect(self) -> torch.Tensor:
        return self.rooms[self.target]


def office_floor_plan(
    corridor_length: float = 20.0,
    corridor_width: float = 2.0,
    room_width: float = 4.0,
    room_depth: float = 4.0,
    door_width: float = 1.0,
    target_room: tuple[str, int] = ("north", 3),
) -> FloorPlan:
    """A corridor ``[0, L] x [0, w]`` with ``floor(L / room_width)`` rooms on each side.

    North rooms span ``y in [w, w + room_depth]``, south rooms ``[-room_depth, 0]``; room ``i``
    spans ``x in [i room_width, (i + 1) room_width]`` and has a door of ``door_width`` centred on
    its corridor wall. ``target_room = (side, i)``, side ``"north"`` or ``"south"``. The start is
    ``(1, w / 2, 0)``: the west end of the corridor, facing east.
    """
    L, w, rw, rd, dw = map(float, (corridor_length, corridor_width, room_width, room_depth, door_width))
    n = int(math.floor(L / rw + 1e-9))
    if n < 1 or min(w, rw, rd, dw) <= 0:
        raise ValueError(f"need corridor_length >= room_width > 0 and positive sizes, got {L}, {w}, {rw}, {rd}, {dw}")
    if dw >= rw:
        raise ValueError(f"door_width {dw} must be smaller than room_width {rw}")
    side, idx = target_room
    if side not in ("north", "south") or not (0 <= int(idx) < n):
        raise ValueError(f"target_room must be ('north'|'south', 0..{n - 1}), got {target_room!r}")
    segs = []
    top, bot = w + rd, -rd
    segs += [((0, bot), (0, top)), ((L, bot), (L, top)), ((0, top), (L, top)), ((0, bot), (L, bot))]
    for y in (0.0, w):  # corridor walls with doors
        x = 0.0
        for i in range(n):
            c = (i + 0.5) * rw
            segs.append(((x, y), (c - dw / 2, y)))
            x = c + dw / 2
        segs.append(((x, y), (L, y)))
    for i in range(1, n):  # room dividers
        segs += [((i * rw, w), (i * rw, top)), ((i * rw, bot), (i * rw, 0.0))]
    if n * rw < L - 1e-9:  # leftover strip at the east end: close it off
        segs += [((n * rw, w), (n * rw, top)), ((n * rw, bot), (n * rw, 0.0))]
    rooms = [(i * rw, w, (i + 1) * rw, top) for i in range(n)] + [(i * rw, bot, (i + 1) * rw, 0.0) for i in range(n)]
    target = int(idx) + (0 if side == "north" else n)
    return FloorPlan(
        segments=torch.tensor(segs, dtype=torch.float64),
        rooms=torch.tensor(rooms, dtype=torch.float64),
        target=target,
        start=(1.0, w / 2, 0.0),
        bounds=(0.0, bot, L, top),
    )


def exploring_starts(plan: FloorPlan, x_range: tuple[float, float] = (1.0, 14.0),
                     y_jitter: float = 0.3) -> tuple[FloorPlan, tuple[float, float, float]]:
    """Exploring starts along the corridor, as the studies train (docs/results-navigation-corridor.md,
    docs/neural.md): x uniform in ``x_range`` (metres), y the plan's start y +- ``y_jitter``, any heading.

    Returns ``(train_plan, start_jitter)``: the plan with its start at the middle of ``x_range``, heading 0,
    and the uniform +- jitter for ``CorridorParams(start_jitter=...)`` (or ``CorridorEnv(..., start_jitter=)``).
    The default (x in 1-14 m) reaches past the door of the pointed room north 3 (x 12-16 m). Evaluate from
    the original ``plan``'s start."""
    x0, x1 = map(float, x_range)
    if not (math.isfinite(x0) and math.isfinite(x1) and x0 <= x1) or not (math.isfinite(y_jitter) and y_jitter >= 0):
        raise ValueError(f"need a finite x_range (lo <= hi) and y_jitter >= 0, got x_range {x_range}, y_jitter {y_jitter}")
    box_x0, _, box_x1, _ = plan.bounds
    if x0 < box_x0 or x1 > box_x1:
        raise ValueError(f"x_range {x_range} leaves the plan's bounds x in [{box_x0}, {box_x1}]")
    train_plan = dataclasses.replace(plan, start=((x0 + x1) / 2, plan.start[1], 0.0))
    return train_plan, ((x1 - x0) / 2, float(y_jitter), math.pi)


# ----------------------------------------------------------------------------- kinematics
def diff_drive_step(pose: torch.Tensor, v: torch.Tensor, omega: torch.Tensor, dt) -> torch.Tensor:
    """Exact differential-drive motion for constant ``(v, omega)`` over ``dt`` seconds.

    ``pose`` ``[..., 3]`` (x, y, theta), ``v``/``omega`` ``[...]``, ``dt`` a float or a tensor
    broadcastable with ``v`` (all three broadcast together). The robot follows an arc: it
    moves by the chord ``v dt sinc(omega dt / 2)`` in direction ``theta + omega dt / 2`` and turns by
    ``omega dt`` (``sinc(u) = sin u / u``, stable as ``omega -> 0``). Returns ``[..., 3]``; theta
    wrapped to ``(-pi, pi]``.
    """
    half = omega * (dt / 2)
    chord = v * dt * torch.sinc(half / math.pi)
    heading = pose[..., 2] + half
    theta = pose[..., 2] + omega * dt
    theta = torch.atan2(torch.sin(theta), torch.cos(theta))
    return torch.stack([pose[..., 0] + chord * torch.cos(heading), pose[..., 1] + chord * torch.sin(heading), theta], -1)


def twist_to_wheels(v, omega, wheel_base: float):
    """Wheel speeds ``(left, right) = v -/+ omega wheel_base / 2``."""
    return v - omega * wheel_base / 2, v + omega * wheel_base / 2


def wheels_to_twist(left, right, wheel_base: float):
    """``(v, omega) = ((l + r) / 2, (r - l) / wheel_base)``."""
    return (left + right) / 2, (right - left) / wheel_base


# ----------------------------------------------------------------------------- env core
@dataclass(frozen=True)
class CorridorParams:
    """Parameters of the corridor robot; reasons for the defaults in ``docs/envs.md``."""

    robot_radius: float = 0.25  # MT-R base diameter 0.5 m
    wheel_base: float = 0.4  # distance between the wheels (m), inside the 0.5 m base
    max_wheel_speed: float = 2.5  # MT-R max speed (m/s)
    dt: float = 0.25  # control period (s): one sequential firing of six 7 m sonars (6 x 41 ms)
    commands: tuple = DEFAULT_COMMANDS
    collision_substeps: int = 2  # poses checked along each arc (<= r apart at full speed)
    sensor_angles_deg: tuple = SENSOR_ANGLES_DEG
    ultrasonic: RangeSensorModel = ULTRASONIC
    infrared: RangeSensorModel = INFRARED
    raw_pairs: bool = False  # add the 12 raw readings to the observation
    odometry_noise: float = 0.0  # relative sd of each wheel's encoder speed error
    start_jitter: tuple = (0.3, 0.3, 0.2)  # uniform +- on x (m), y (m), theta (rad)
    max_steps: int = 400
    step_reward: float = -1.0
    goal_reward: float = 100.0
    collision_reward: float = -100.0
    shaping: float = 0.0  # potential-based shaping on the room-centre distance, m^-1 (0: the paper's rewards)
    shaping_gamma: float = 1.0  # gamma_s of the shaping term; 1: the distance gained (envs/shaping.py)

    def __post_init__(self):
        check_shaping_params(self.shaping, self.shaping_gamma)
        if not (self.robot_radius > 0 and self.wheel_base > 0 and self.dt > 0 and self.max_wheel_speed > 0):
            raise ValueError("robot_radius, wheel_base, dt and max_wheel_speed must be > 0")
        if not self.commands:
            raise ValueError("commands must not be empty")
        for k, (v, om) in enumerate(self.commands):
            left, right = twist_to_wheels(v, om, self.wheel_base)
            if max(abs(left), abs(right)) > self.max_wheel_speed + 1e-9:
                raise ValueError(
                    f"command {k} (v={v}, omega={om}) needs wheel speeds ({left:g}, {right:g}) m/s "
                    f"beyond max_wheel_speed {self.max_wheel_speed}"
                )
        if self.odometry_noise < 0:
            raise ValueError(f"odometry_noise must be >= 0, got {self.odometry_noise}")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"max_steps must be a positive int, got {self.max_steps!r}")
        if not isinstance(self.collision_substeps, int) or self.collision_substeps < 1:
            raise ValueError(f"collision_substeps must be a positive int, got {self.collision_substeps!r}")


@dataclass
class CorridorState:
    """``pose`` float32 [B, 3] (true x, y, theta), ``odom`` float32 [B, 3] (odometry estimate),
    ``t`` int64 [B]."""

    pose: torch.Tensor
    odom: torch.Tensor
    t: torch.Tensor

    def where(self, mask: torch.Tensor, other: "CorridorState") -> "CorridorState":
        out = {}
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            out[f.name] = torch.where(mask.reshape(-1, *([1] * (a.ndim - 1))), b, a)
        return CorridorState(**out)

    def clone(self) -> "CorridorState":
        return CorridorState(self.pose.clone(), self.odom.clone(), self.t.clone())


class Corridor:
    """Floor plan + robot parameters; pure batched ``reset``/``step`` (see module docstring)."""

    def __init__(self, plan: FloorPlan | None = None, params: CorridorParams | None = None, device=None):
        self.plan = office_floor_plan() if plan is None else plan
        self.params = p = CorridorParams() if params is None else params
        self.device = torch.device("cpu") if device is None else torch.device(device)
        f32 = dict(dtype=torch.float32, device=self.device)
        self.segments = self.plan.segments.to(**f32)
        self.target_rect = self.plan.target_rect.to(**f32)
        self.goal_xy = torch.stack([(self.target_rect[0] + self.target_rect[2]) / 2, (self.target_rect[1] + self.target_rect[3]) / 2])
        self.commands = torch.tensor(p.commands, **f32)  # [A, 2]
        self.sensor_angles = torch.tensor(p.sensor_angles_deg, **f32) * (math.pi / 180)  # [6]
        self.num_actions = len(p.commands)
        self.num_pairs = len(p.sensor_angles_deg)
        self.obs_dim = self.num_pairs * (3 if p.raw_pairs else 1) + 3
        x0, y0, x1, y1 = self.plan.bounds
        diag = math.hypot(x1 - x0, y1 - y0)
        n_r = self.num_pairs * (3 if p.raw_pairs else 1)
        self.obs_low = torch.tensor([0.0] * n_r + [-1.0, -1.0, 0.0], **f32)
        self.obs_high = torch.tensor([p.ultrasonic.max_range] * n_r + [1.0, 1.0, 2 * diag], **f32)
        if p.shaping:  # in the room the disc centre lies in the room shrunk by the radius; a step is one arc
            rx0, ry0, rx1, ry1 = self.plan.target_rect.tolist()
            corner = math.hypot(max(0.0, (rx1 - rx0) / 2 - p.robot_radius), max(0.0, (ry1 - ry0) / 2 - p.robot_radius))
            check_terminal_signs(p.shaping, p.shaping_gamma, p.goal_reward, p.collision_reward, corner,
                                 max(abs(v) for v, _ in p.commands) * p.dt, diag, "this floor plan")

    # ------------------------------------------------------------------ sensing
    def true_ranges(self, pose: torch.Tensor) -> torch.Tensor:
        """Exact distance from each rim-mounted sensor to the first wall along its axis, [B, 6]."""
        ang = pose[:, 2:3] + self.sensor_angles  # [B, 6]
        d = torch.stack([torch.cos(ang), torch.sin(ang)], -1)  # [B, 6, 2]
        origin = pose[:, None, :2] + self.params.robot_radius * d
        return ray_segment_distance(origin, d, self.segments)

    def observe(self, state: CorridorState, generator: torch.Generator | None = None) -> torch.Tensor:
        """Observation float32 ``[B, obs_dim]`` (noisy sensors drawn from ``generator``)."""
        p = self.params
        true = self.true_ranges(state.pose)
        us = p.ultrasonic(true, generator)
        ir = p.infrared(true, generator)
        parts = [fuse_pair(us, ir, p.ultrasonic, p.infrared)]
        if p.raw_pairs:
            parts += [us, ir]
        d = self.goal_xy - state.odom[:, :2]
        bearing = torch.atan2(d[:, 1], d[:, 0]) - state.odom[:, 2]
        parts += [torch.cos(bearing)[:, None], torch.sin(bearing)[:, None], d.norm(dim=-1, keepdim=True)]
        return torch.cat(parts, -1)

    def collides(self, pose: torch.Tensor) -> torch.Tensor:
        """Whether the robot disc at ``pose`` [..., 3] touches a wall, bool [...]."""
        return point_segment_distance(pose[..., :2], self.segments) < self.params.robot_radius

    def in_target(self, pose: torch.Tensor) -> torch.Tensor:
        """Whether the whole robot disc lies inside the target room, bool [...]."""
        r, (x0, y0, x1, y1) = self.params.robot_radius, self.target_rect
        x, y = pose[..., 0], pose[..., 1]
        return (x >= x0 + r) & (x <= x1 - r) & (y >= y0 + r) & (y <= y1 - r)

    # ------------------------------------------------------------------ pure dynamics
    def reset(self, batch_size: int, generator=None, state=None, mask=None, start=None):
        """New episodes for robots in ``mask`` (bool [B]; all when None) -> ``(state, obs)``.

        Start = the plan's start pose plus uniform jitter (``start_jitter``), or ``start`` float
        [B, 3] (checked for collisions). Odometry starts at the true pose.
        """
        B = int(batch_size)
        f32 = dict(dtype=torch.float32, device=self.device)
        u = torch.rand(B, 3, generator=generator, **f32) * 2 - 1
        if start is None:
            pose = torch.tensor(self.plan.start, **f32) + u * torch.tensor(self.params.start_jitter, **f32)
        else:
            if not isinstance(start, torch.Tensor) or not start.is_floating_point():
                raise TypeError(f"start must be a float tensor [B, 3], got {getattr(start, 'dtype', type(start).__name__)}")
            if tuple(start.shape) != (B, 3):
                raise ValueError(f"start must have shape {(B, 3)}, got {tuple(start.shape)}")
            pose = start.to(**f32)
            if not bool(torch.isfinite(pose).all()):
                raise ValueError("start contains a non-finite value")
            if bool(self.collides(pose).any()):
                raise ValueError(f"start pose {pose[self.collides(pose)][0].tolist()} is in collision with a wall")
        new = CorridorState(pose, pose.clone(), torch.zeros(B, dtype=torch.int64, device=self.device))
        if state is not None and mask is not None:
            new = state.where(mask, new)
        return new, self.observe(new, generator)

    def step(self, state: CorridorState, action: torch.Tensor, generator=None):
        """One control period for every robot (int64 ``action`` [B]). No checks (hot path).

        Returns ``(state, obs [B, obs_dim], reward float32 [B], terminated bool [B], truncated bool [B])``.
        """
        p = self.params
        v, om = self.commands[action].unbind(-1)
        n = p.collision_substeps
        frac = torch.arange(1, n + 1, dtype=torch.float32, device=self.device) / n  # [n]
        poses = diff_drive_step(state.pose[:, None, :], v[:, None], om[:, None], p.dt * frac)  # [B, n, 3]
        hit = self.collides(poses)  # [B, n]
        collided = hit.any(1)
        idx = torch.where(collided, hit.to(torch.int64).argmax(1), n - 1)
        pose = poses[torch.arange(poses.shape[0], device=self.device), idx]
        if p.odometry_noise > 0:
            left, right = twist_to_wheels(v, om, p.wheel_base)
            e = torch.randn(v.shape[0], 2, generator=generator, dtype=torch.float32, device=self.device)
            vo, omo = wheels_to_twist(left * (1 + p.odometry_noise * e[:, 0]), right * (1 + p.odometry_noise * e[:, 1]), p.wheel_base)
        else:
            vo, omo = v, om
        odom = diff_drive_step(state.odom, vo, omo, p.dt * (idx + 1).to(torch.float32) / n)
        t = state.t + 1
        new = CorridorState(pose, odom, t)
        reached = ~collided & self.in_target(pose)
        reward = torch.where(collided, p.collision_reward, torch.where(reached, p.goal_reward, p.step_reward))
        if p.shaping:  # F = c (d - gamma_s d'), d: the true distance to the room's centre (envs/shaping.py)
            (ox, oy), (nx, ny) = (self.goal_xy - state.pose[:, :2]).unbind(-1), (self.goal_xy - pose[:, :2]).unbind(-1)
            reward = shaped_reward(reward, p.shaping, p.shaping_gamma, goal_distance(ox, oy), goal_distance(nx, ny))
        terminated = collided | reached
        truncated = ~terminated & (t >= p.max_steps)
        return new, self.observe(new, generator), reward.to(torch.float32), terminated, truncated
