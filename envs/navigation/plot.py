"""Top-down plots of navigation trajectories (matplotlib, Agg backend)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from bcf_trl.envs.navigation.arena import Arena, Layout  # noqa: E402


def _box_corners(cx: float, cy: float, hx: float, hy: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])


def plot_trajectory(
    ax_or_path: Any,
    arena: Arena | Layout,
    xy: np.ndarray,
    values: np.ndarray | None,
    start: np.ndarray,
    goal: np.ndarray,
    goal_radius: float = 0.5,
    robot_radius: float = 0.3,
    label: str = "policy uncertainty",
    title: str | None = None,
    cmap: str = "viridis",
) -> Any:
    """Draws the arena, start, goal and a trajectory coloured by a per-step value.

    Args:
        ax_or_path: a matplotlib Axes to draw on, or a file path to save a new figure to.
        arena: the arena (nominal obstacles) or the exact layout of the episode.
        xy: [T, 2] robot positions.
        values: [T] per-step scalars for the colour (e.g. the policy's std); None for a plain line.
        start: [2] start position.
        goal: [2] goal position.
        goal_radius: radius of the goal disc drawn.
        robot_radius: radius of the robot drawn at the start.
        label: colourbar label.
        title: axes title.
        cmap: matplotlib colormap name.

    Returns:
        The Axes drawn on.
    """
    layout = arena.nominal_layout() if isinstance(arena, Arena) else arena
    own_figure = not hasattr(ax_or_path, "plot")
    if own_figure:
        fig, ax = plt.subplots(figsize=(8, 4.4))
    else:
        ax, fig = ax_or_path, ax_or_path.figure
    hx, hy = layout.size[0] / 2, layout.size[1] / 2
    ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, fill=False, lw=3, ec="0.2"))
    for cx, cy, bx, by, yaw in layout.boxes:
        ax.add_patch(Polygon(_box_corners(cx, cy, bx, by, yaw), closed=True, fc="0.55", ec="0.3"))
    for cx, cy, radius in layout.cylinders:
        ax.add_patch(Circle((cx, cy), radius, fc="0.55", ec="0.3"))
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) > 1:
        segments = np.stack([xy[:-1], xy[1:]], axis=1)
        if values is None:
            ax.add_collection(LineCollection(segments, colors="tab:blue", linewidths=2))
        else:
            values = np.asarray(values, dtype=float).reshape(-1)[: len(xy)]
            lines = LineCollection(segments, cmap=cmap, linewidths=2.5)
            lines.set_array(values[:-1] if len(values) == len(xy) else values[: len(segments)])
            ax.add_collection(lines)
            fig.colorbar(lines, ax=ax, label=label, fraction=0.03, pad=0.02)
    ax.add_patch(Circle(tuple(np.asarray(start)), robot_radius, fc="tab:green", ec="k", alpha=0.8, label="start"))
    ax.add_patch(Circle(tuple(np.asarray(goal)), goal_radius, fc="tab:red", ec="k", alpha=0.5, label="goal"))
    ax.set_xlim(-hx - 0.2, hx + 0.2)
    ax.set_ylim(-hy - 0.2, hy + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title)
    if own_figure:
        path = Path(ax_or_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100, bbox_inches="tight")
        plt.close(fig)
    return ax
