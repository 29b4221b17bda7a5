"""A* shortest paths and SPL against closed-form geometry."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
import yaml

from bcf_trl.envs import make_env
from bcf_trl.envs.navigation.arena import Layout
from bcf_trl.envs.navigation.astar import ShortestPaths, polyline_length

EMPTY = Layout((12.0, 6.0), np.zeros((0, 5)), np.zeros((0, 3)))


def test_astar_empty_arena_is_the_straight_line() -> None:
    paths = ShortestPaths(resolution=0.1, robot_radius=0.3)
    for start, goal in [((-5.0, -2.0), (5.0, 2.0)), ((-4.3, 1.1), (4.9, -0.7)), ((-1.0, 0.0), (1.0, 0.0))]:
        length = paths.length(EMPTY, np.array(start), np.array(goal))
        straight = math.dist(start, goal)
        assert straight - 1e-9 <= length <= straight + 0.1  # one cell of grid error


def test_astar_goes_through_the_gap() -> None:
    # A wall at x = 0 from y = -3 to y = 1.5 leaves a gap 1.5 m wide at the top.
    wall = Layout((12.0, 6.0), np.array([[0.0, -0.75, 0.1, 2.25, 0.0]]), np.zeros((0, 3)))
    paths = ShortestPaths(resolution=0.1, robot_radius=0.3)
    start, goal = np.array([-3.0, -2.0]), np.array([3.0, -2.0])
    path = paths.path(wall, start, goal)
    crossing = np.interp(0.0, path[:, 0], path[:, 1])
    assert 1.5 + 0.3 - 0.02 <= crossing <= 3.0 - 0.3
    # Closed form: the disc's shortest path wraps the two top corners of the wall
    # (circles of radius r around (-0.1, 1.5) and (0.1, 1.5)): tangent, arc, 0.2 m across, arc, tangent.
    r = 0.3
    d = math.dist(start, (-0.1, 1.5))
    arc = math.atan2(1.5 - start[1], -0.1 - start[0]) + math.asin(r / d)
    exact = 2 * (math.sqrt(d * d - r * r) + r * arc) + 0.2
    length = polyline_length(path)
    assert exact - 1e-3 <= length <= exact + 0.25  # grid error of a 0.1 m grid around two corners
    assert paths.length(wall, start, goal) == length


def test_straight_line_oracle_scores_full_spl(tmp_path: Path) -> None:
    path = tmp_path / "empty.yaml"
    path.write_text(
        yaml.safe_dump(
            {"name": "empty", "size": [12.0, 6.0], "obstacles": [], "start_region": [[-5.5, -2.5], [-4.0, 2.5]],
             "goal_region": [[4.0, -2.5], [5.5, 2.5]], "swap": True}
        )
    )
    env = make_env("nav", arena_file=str(path), batch_size=[4])
    env.set_seed(0)

    def oracle(td):
        # Turn on the spot toward the goal, then drive straight at it.
        bearing = td["sensors", "goal_polar"][..., 1]
        linear = (bearing.abs() < 0.05).float()
        td.set("action", torch.stack([linear, (3.0 * bearing).clamp(-1, 1)], -1))
        return td

    rollout = env.rollout(env.max_episode_steps, oracle, break_when_any_done=False)
    metrics = env.episode_metrics(rollout)
    assert metrics["success"].tolist() == [1.0] * 4
    assert (metrics["spl"] >= 0.95).all()
    start, goal = rollout["start_pos"][:, 0], rollout["goal_pos"][:, 0]
    torch.testing.assert_close(
        metrics["shortest_path_length"], (goal - start).norm(dim=-1) - env.goal_radius, atol=0.1, rtol=0
    )
    summary = env.summarize(metrics)
    assert summary["success_rate"] == 1.0 and summary["collision_rate"] == 0.0
    steps = metrics["steps_to_goal"]
    assert summary["steps_mean"] == float(steps.double().mean())


def test_metrics_use_the_first_episode_only(tmp_path: Path) -> None:
    # Driving into the +x wall: collision ends the first episode; later episodes do not count.
    path = tmp_path / "wall.yaml"
    path.write_text(
        yaml.safe_dump(
            {"name": "wall", "size": [12.0, 6.0], "obstacles": [], "start_region": [[4.5, -1.0], [5.0, 1.0]],
             "goal_region": [[-5.5, -2.5], [-4.0, 2.5]], "swap": False}
        )
    )
    env = make_env("nav", arena_file=str(path), batch_size=[2], max_episode_steps=60)
    env.set_seed(0)

    def policy(td):
        yaw = td["pose"][..., 2]
        td.set("action", torch.stack([(yaw.abs() < 0.05).float(), (-2.0 * yaw).clamp(-1, 1)], -1))
        return td

    rollout = env.rollout(60, policy, break_when_any_done=False)
    metrics = env.episode_metrics(rollout)
    assert metrics["collision"].tolist() == [1.0, 1.0]
    assert metrics["success"].tolist() == [0.0, 0.0]
    assert torch.isnan(metrics["steps_to_goal"]).all()
    summary = env.summarize(metrics)
    assert summary["steps_mean"] is None and summary["steps_std"] is None and summary["collision_rate"] == 1.0
