"""Trajectory pictures carry a legend (path, start, end or outcomes, goals, target room), and
``save_trajectories_png`` keeps its positional call."""

import numpy as np
import pytest
import torch

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from qirl_envs import Corridor, GridParams, GridWorld, generate_map  # noqa: E402
from qirl_envs.render import OUTCOMES, draw_trajectories, save_trajectories_png  # noqa: E402


@pytest.fixture(scope="module")
def world():
    return GridWorld([generate_map("sparse", height=60, width=80, seed=0, num_obstacles=8)], GridParams(max_steps=50))


PATHS = [np.array([[10, 10], [20, 15], [30, 30]]), np.array([[50, 40], [55, 45]]), np.array([[5, 50]])]


def test_grid_png_legend_without_outcomes(world, tmp_path):
    path = tmp_path / "g.png"
    labels = save_trajectories_png(path, world, PATHS, [[30, 30]], "title", 0)  # the old positional call
    assert labels == ["path", "start", "end of the trajectory", "goal"]
    assert path.stat().st_size > 1000
    assert save_trajectories_png(tmp_path / "n.png", world, PATHS) == ["path", "start", "end of the trajectory"]


def test_legend_is_drawn_with_outcome_counts(world):
    fig, ax = plt.subplots()
    try:
        handles = draw_trajectories(ax, world, PATHS, goals=[[30, 30]], outcomes=["goal", "collision", "collision"])
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
    finally:
        plt.close(fig)
    assert texts == [h.get_label() for h in handles]
    assert texts == ["path", "start", "reached the goal (1)", "collision (2)", "time limit (0)", "goal"]


def test_unknown_outcomes_are_counted_and_no_legend_on_request(world):
    fig, ax = plt.subplots()
    try:
        handles = draw_trajectories(ax, world, PATHS, outcomes=[None, "timeout", None], legend=False)
        assert ax.get_legend() is None
    finally:
        plt.close(fig)
    assert [h.get_label() for h in handles] == [
        "path", "start", "end, outcome not known (2)", "reached the goal (0)", "collision (0)", "time limit (1)"]


def test_corridor_legend_names_the_target_room(tmp_path):
    c = Corridor()
    s, _ = c.reset(2, torch.Generator().manual_seed(0))
    labels = save_trajectories_png(tmp_path / "c.png", c, [s.pose[:, :2]], outcomes=["collision"])
    assert "collision (1)" in labels and "target room" in labels and labels[0] == "path"
    assert (tmp_path / "c.png").stat().st_size > 1000


def test_bad_outcomes_and_trajectories(world, tmp_path):
    p = tmp_path / "x.png"
    with pytest.raises(ValueError, match="one entry per trajectory"):
        save_trajectories_png(p, world, PATHS, outcomes=["goal"])
    with pytest.raises(ValueError, match="one entry per trajectory"):
        save_trajectories_png(p, world, PATHS[:1], outcomes="goal")
    with pytest.raises(ValueError, match="valid outcomes"):
        save_trajectories_png(p, world, PATHS, outcomes=["goal", "crash", None])
    with pytest.raises(ValueError, match="empty"):
        save_trajectories_png(p, world, [np.zeros((0, 2))])
    with pytest.raises(TypeError, match="list"):
        save_trajectories_png(p, world, PATHS[0])
    with pytest.raises(TypeError, match="GridWorld or Corridor"):
        save_trajectories_png(p, object(), PATHS)
    with pytest.raises(ValueError, match="legend"):
        fig, ax = plt.subplots()
        try:
            draw_trajectories(ax, world, PATHS, legend="top")
        finally:
            plt.close(fig)
    assert not p.exists()
    assert set(OUTCOMES) == {"goal", "collision", "timeout"}


def test_no_trajectories_and_no_goals(world, tmp_path):
    assert save_trajectories_png(tmp_path / "e.png", world, [], goals=[]) == []
    assert save_trajectories_png(tmp_path / "c.png", Corridor(), []) == ["target room", "room centre (odometry goal)"]
