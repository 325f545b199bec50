"""Rendering of the navigation envs: RGB arrays (map, robots, sensor rays, goal) and trajectory
pictures saved as PNG (analogues of the paper's Fig. 7 for the grid world and Fig. 9 for the
corridor). Rasterisation is plain tensor work (no loop over robots or rays); images are
``uint8 [H, W, 3]`` with the top image row at the largest y (maps are stored with y up).

Colours: free white, obstacles/walls black, robots blue, rays green, goal red, target room pink.
Trajectory pictures (:func:`draw_trajectories`, :func:`save_trajectories_png`) carry a legend:
path, start, end or outcome (reached the goal, collision, time limit; counted), goals, target room.
"""

from __future__ import annotations

import math
import os

import numpy as np
import torch

from .corridor import Corridor, CorridorState
from .grid_world import GridState, GridWorld

WHITE, BLACK = (255, 255, 255), (0, 0, 0)
BLUE, GREEN, RED, PINK = (40, 90, 220), (0, 170, 60), (220, 30, 30), (255, 215, 215)


def _paint(img: torch.Tensor, x: torch.Tensor, y: torch.Tensor, color) -> None:
    """Set pixels at float image coordinates ``x`` (column), ``y`` (row from the bottom), any shape."""
    H, W, _ = img.shape
    xi, yi = x.reshape(-1).floor().long(), y.reshape(-1).floor().long()
    ok = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
    img[yi[ok], xi[ok]] = torch.tensor(color, dtype=torch.uint8, device=img.device)


def _discs(img, cx, cy, r, color):
    """Filled discs of radius ``r`` pixels at centres ``cx, cy`` ``[K]``."""
    R = int(math.ceil(r))
    d = torch.arange(-R, R + 1, dtype=torch.float32, device=img.device)
    dx, dy = torch.meshgrid(d, d, indexing="xy")
    keep = dx.square() + dy.square() <= r * r + 0.25
    dx, dy = dx[keep], dy[keep]
    _paint(img, cx[:, None] + 0.5 + dx, cy[:, None] + 0.5 + dy, color)


def _segments(img, x0, y0, x1, y1, color, samples: int | None = None):
    """Line segments ``[K]`` (pixel coordinates) drawn by dense sampling."""
    n = samples or int(max(2, float(torch.max((x1 - x0).abs().max(), (y1 - y0).abs().max()).ceil()) * 2 + 1))
    s = torch.linspace(0, 1, n, device=img.device)
    _paint(img, x0[:, None] + s * (x1 - x0)[:, None], y0[:, None] + s * (y1 - y0)[:, None], color)


def _finish(img: torch.Tensor) -> np.ndarray:
    return img.flip(0).cpu().numpy()


def render_grid(world: GridWorld, state: GridState | None, rays: bool = True, map_id: int = 0) -> np.ndarray:
    """RGB ``uint8 [H, W, 3]`` of map ``map_id`` with the robots on it (and their 16 rays, goals)."""
    grid = world.grids[map_id]
    img = torch.where(grid[..., None], torch.tensor(BLACK, dtype=torch.uint8), torch.tensor(WHITE, dtype=torch.uint8)).to(torch.uint8).clone()
    if state is not None:
        on = state.map_id == map_id
        xy = state.xy[on].to(torch.float32)
        if rays and xy.numel():
            r = world.observe(state)[on][:, : world.params.num_sensors]  # [K, N]
            from .sensors import sensor_angles

            a = sensor_angles(world.params.num_sensors, torch.float32).to(img.device)
            cx, cy = xy[:, 0:1] + 0.5, xy[:, 1:2] + 0.5
            ex, ey = cx + r * torch.cos(a), cy + r * torch.sin(a)
            _segments(img, cx.expand_as(ex).reshape(-1), cy.expand_as(ey).reshape(-1), ex.reshape(-1), ey.reshape(-1), GREEN)
        if world.params.task == "navigation" and xy.numel():
            g = state.goal[on].to(torch.float32)
            _discs(img, g[:, 0], g[:, 1], world.params.goal_radius, RED)
        if xy.numel():
            _discs(img, xy[:, 0], xy[:, 1], max(world.params.robot_radius, 1.0), BLUE)
    return _finish(img)


def render_corridor(core: Corridor, state: CorridorState | None, rays: bool = True, px_per_m: float = 25.0) -> np.ndarray:
    """RGB ``uint8`` picture of the floor plan (target room shaded), robots, heading and sensor rays."""
    x0, y0, x1, y1 = core.plan.bounds
    H, W = int(math.ceil((y1 - y0) * px_per_m)) + 1, int(math.ceil((x1 - x0) * px_per_m)) + 1
    img = torch.full((H, W, 3), 255, dtype=torch.uint8)

    def px(x, y):
        return (x - x0) * px_per_m, (y - y0) * px_per_m

    tx0, ty0, tx1, ty1 = core.target_rect.cpu().tolist()
    a, b = px(tx0, ty0)
    c, d = px(tx1, ty1)
    img[int(b) : int(d), int(a) : int(c)] = torch.tensor(PINK, dtype=torch.uint8)
    s = core.segments.cpu()
    sx0, sy0 = px(s[:, 0, 0], s[:, 0, 1])
    sx1, sy1 = px(s[:, 1, 0], s[:, 1, 1])
    _segments(img, sx0, sy0, sx1, sy1, BLACK)
    gx, gy = px(core.goal_xy[0].cpu(), core.goal_xy[1].cpu())
    _discs(img, gx.reshape(1), gy.reshape(1), 3.0, RED)
    if state is not None:
        pose = state.pose.cpu()
        if rays:
            rng = core.true_ranges(state.pose).clamp_max(core.params.ultrasonic.max_range).cpu()  # [K, 6]
            ang = pose[:, 2:3] + core.sensor_angles.cpu()
            ox = pose[:, 0:1] + core.params.robot_radius * torch.cos(ang)
            oy = pose[:, 1:2] + core.params.robot_radius * torch.sin(ang)
            ax, ay = px(ox, oy)
            bx, by = px(ox + rng * torch.cos(ang), oy + rng * torch.sin(ang))
            _segments(img, ax.reshape(-1), ay.reshape(-1), bx.reshape(-1), by.reshape(-1), GREEN)
        cx, cy = px(pose[:, 0], pose[:, 1])
        _discs(img, cx, cy, core.params.robot_radius * px_per_m, BLUE)
        hx, hy = px(pose[:, 0] + core.params.robot_radius * torch.cos(pose[:, 2]), pose[:, 1] + core.params.robot_radius * torch.sin(pose[:, 2]))
        _segments(img, cx, cy, hx, hy, WHITE)
    return _finish(img)


def render(core, state, rays: bool = True) -> np.ndarray:
    """Dispatch to :func:`render_grid` or :func:`render_corridor`."""
    if isinstance(core, GridWorld):
        return render_grid(core, state, rays)
    if isinstance(core, Corridor):
        return render_corridor(core, state, rays)
    raise TypeError(f"core must be a GridWorld or Corridor, got {type(core).__name__}")


#: The outcomes :func:`draw_trajectories` marks at a trajectory's last point, and their legend labels.
OUTCOMES = {"goal": "reached the goal", "collision": "collision", "timeout": "time limit"}

# (marker, colour, size) of each symbol; every marker has a black edge, to stand out on the map.
_STYLE = {
    "start": ("o", "tab:green", 9),  # larger than the end squares: a start under an end shows as a ring
    "goal_mark": ("*", "tab:red", 15),
    "end": ("s", "tab:orange", 5.5),
    "goal": ("D", "gold", 7),
    "collision": ("X", "magenta", 10),
    "timeout": ("s", "tab:orange", 5.5),
}


def _as_points(x) -> np.ndarray:
    return np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x, dtype=np.float64)


def _check_trajectories(trajectories, outcomes) -> tuple[list[np.ndarray], list[str | None]]:
    if not isinstance(trajectories, (list, tuple)):
        raise TypeError(f"trajectories must be a list of [T, 2] arrays, got {type(trajectories).__name__}")
    trajs = [_as_points(t) for t in trajectories]
    for i, t in enumerate(trajs):
        if t.ndim != 2 or t.shape[1] != 2:
            raise ValueError(f"trajectory {i} must have shape [T, 2], got {t.shape}")
        if t.shape[0] == 0:
            raise ValueError(f"trajectory {i} is empty (shape [0, 2]); it needs at least its start")
    if outcomes is None:
        return trajs, [None] * len(trajs)
    if isinstance(outcomes, str) or len(outcomes) != len(trajs):
        raise ValueError(f"outcomes must be a list with one entry per trajectory ({len(trajs)}), got {outcomes!r}")
    outs = list(outcomes)
    for i, o in enumerate(outs):
        if o is not None and o not in OUTCOMES:
            raise ValueError(f"outcome {i} is {o!r}; valid outcomes: {sorted(OUTCOMES)} or None (not known)")
    return trajs, outs


def _marker(ax, x, y, kind: str):
    m, c, ms = _STYLE[kind]
    ax.plot(x, y, m, color=c, ms=ms, mec="black", mew=0.8, ls="", zorder=4)


def draw_trajectories(
    ax,
    core,
    trajectories,
    goals=None,
    outcomes=None,
    title: str | None = None,
    map_id: int = 0,
    legend: str | bool = "below",
) -> list:
    """Draw the map and trajectories on a matplotlib ``ax``, with a legend; return the legend's handles.

    Args:
        ax: a matplotlib ``Axes``.
        core: a :class:`GridWorld` (positions in cells) or a :class:`Corridor` (metres).
        trajectories: a list of ``[T_i, 2]`` arrays/tensors of (x, y) positions, ``T_i >= 1``.
        goals: optional ``[K, 2]`` goal positions, marked with red stars.
        outcomes: optional, one per trajectory: ``"goal"``, ``"collision"``, ``"timeout"`` (see
            :data:`OUTCOMES`) or ``None``; the last point is marked by the outcome, and the legend
            counts each. Without outcomes the last point is marked as the end of the trajectory.
        title: axes title.
        map_id: which of the grid world's maps (ignored for the corridor).
        legend: ``"below"`` (a key under the map, not hiding any path), ``"inside"`` (lower right),
            or ``False`` (none drawn: for several panels sharing one ``fig.legend(handles=...)``).

    Returns:
        The legend's proxy artists (``handle.get_label()`` is the text), in order: path, start,
        the end or outcome entries, the goals, and for the corridor the target room and its
        centre.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    trajs, outs = _check_trajectories(trajectories, outcomes)
    if legend not in ("below", "inside", False):
        raise ValueError(f"legend must be 'below', 'inside' or False, got {legend!r}")
    if isinstance(core, GridWorld):
        bg = render_grid(core, None, map_id=map_id)
        extent = (0, core.width, 0, core.height)
        offset = 0.5  # cell centres
    elif isinstance(core, Corridor):
        bg = render_corridor(core, None, rays=False)
        extent = core.plan.bounds[0], core.plan.bounds[2], core.plan.bounds[1], core.plan.bounds[3]
        offset = 0.0
    else:
        raise TypeError(f"core must be a GridWorld or Corridor, got {type(core).__name__}")
    ax.imshow(bg, extent=extent, origin="upper", interpolation="nearest")
    handles: list = []

    def key(kind: str, label: str):
        m, c, ms = _STYLE[kind]
        handles.append(Line2D([], [], marker=m, color=c, ms=ms, mec="black", mew=0.8, ls="", label=label))

    for t in trajs:
        ax.plot(t[:, 0] + offset, t[:, 1] + offset, "-", color="tab:blue", lw=1.5, alpha=0.85, zorder=3)
    if trajs:
        handles.append(Line2D([], [], color="tab:blue", lw=1.5, label="path"))
        s = np.stack([t[0] for t in trajs]) + offset
        _marker(ax, s[:, 0], s[:, 1], "start")
        key("start", "start")
        ends = np.stack([t[-1] for t in trajs]) + offset
        if all(o is None for o in outs):
            _marker(ax, ends[:, 0], ends[:, 1], "end")
            key("end", "end of the trajectory")
        else:
            known = np.array([o is not None for o in outs])
            if not known.all():
                _marker(ax, ends[~known, 0], ends[~known, 1], "end")
                key("end", f"end, outcome not known ({int((~known).sum())})")
            for o, label in OUTCOMES.items():
                sel = np.array([x == o for x in outs])
                if sel.any():
                    _marker(ax, ends[sel, 0], ends[sel, 1], o)
                key(o, f"{label} ({int(sel.sum())})")
    g = None if goals is None else _as_points(goals).reshape(-1, 2) + offset
    if g is not None and len(g):
        _marker(ax, g[:, 0], g[:, 1], "goal_mark")
        key("goal_mark", "goal")
    if isinstance(core, Corridor):
        handles.append(Patch(facecolor=np.array(PINK) / 255, edgecolor="black", lw=0.5, label="target room"))
        handles.append(Line2D([], [], marker="o", color=np.array(RED) / 255, ms=5, ls="", label="room centre (odometry goal)"))
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    if title:
        ax.set_title(title, fontsize=11)
    ax.set_xticks([])
    ax.set_yticks([])
    if handles and legend == "below":
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=len(handles) if len(handles) <= 5 else -(-len(handles) // 2),
                  fontsize=10, frameon=False, handletextpad=0.4, columnspacing=1.2)
    elif handles and legend == "inside":
        ax.legend(handles=handles, loc="lower right", fontsize=9, framealpha=0.9)
    return handles


def save_trajectories_png(
    path: str | os.PathLike,
    core,
    trajectories,
    goals=None,
    title: str | None = None,
    map_id: int = 0,
    *,
    outcomes=None,
    width: float = 10.0,
    dpi: int = 100,
) -> list[str]:
    """Draw trajectories on the map, with a legend, and save a PNG (Fig. 7 / Fig. 9 analogue).

    ``trajectories``: a list of ``[T_i, 2]`` arrays/tensors of (x, y) positions (cells for the grid
    world, metres for the corridor). ``goals``: optional ``[K, 2]`` positions marked with stars
    (the corridor's target room is always shaded). ``outcomes``: optional, one per trajectory
    (``"goal"``, ``"collision"``, ``"timeout"`` or ``None``), marked at its last point and counted
    in the legend. ``width``: the figure's width in inches (the height follows the map's aspect).
    Returns the legend's labels (the entries of :func:`draw_trajectories`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if isinstance(core, GridWorld):
        aspect = core.height / core.width
    elif isinstance(core, Corridor):
        x0, y0, x1, y1 = core.plan.bounds
        aspect = (y1 - y0) / (x1 - x0)
    else:
        raise TypeError(f"core must be a GridWorld or Corridor, got {type(core).__name__}")
    _check_trajectories(trajectories, outcomes)  # before a figure is opened
    fig, ax = plt.subplots(figsize=(width, width * aspect + 1.2), dpi=dpi)
    try:
        handles = draw_trajectories(ax, core, trajectories, goals=goals, outcomes=outcomes, title=title, map_id=map_id)
        fig.tight_layout()
        fig.savefig(path, bbox_inches="tight", pad_inches=0.1)
    finally:
        plt.close(fig)
    return [h.get_label() for h in handles]
