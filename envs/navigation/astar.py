"""Shortest collision-free paths for SPL: A* on an occupancy grid.

The grid marks a cell occupied when its centre is closer than the robot radius
to an obstacle or wall (the configuration space of a disc robot). A* searches
it 8-connected with the octile heuristic; the cell path is then shortened by
line-of-sight string pulling checked against the exact obstacle geometry, so
the length is close to the true shortest path rather than to the grid's
zig-zag. Grids are cached per layout, lengths per (layout, start, goal).
"""

from __future__ import annotations

import heapq
import math
from collections import OrderedDict

import numpy as np

from bcf_trl.envs.navigation.arena import Layout

_SQRT2 = math.sqrt(2.0)
_MOVES = [(-1, -1, _SQRT2), (-1, 0, 1.0), (-1, 1, _SQRT2), (0, -1, 1.0), (0, 1, 1.0), (1, -1, _SQRT2), (1, 0, 1.0), (1, 1, _SQRT2)]


def occupancy_grid(layout: Layout, resolution: float, inflation: float) -> tuple[np.ndarray, np.ndarray]:
    """Rasterises a layout inflated by ``inflation``.

    Args:
        layout: the obstacles.
        resolution: cell size in metres.
        inflation: robot radius in metres.

    Returns:
        (occupied [nx, ny] bool, centres [nx, ny, 2]).
    """
    half = np.asarray(layout.size) / 2.0
    nx, ny = (int(math.ceil(2 * h / resolution)) for h in half)
    xs = -half[0] + (np.arange(nx) + 0.5) * (2 * half[0] / nx)
    ys = -half[1] + (np.arange(ny) + 0.5) * (2 * half[1] / ny)
    centres = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)
    return layout.obstacle_distance(centres) < inflation, centres


def astar(occupied: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """8-connected A* on a boolean grid.

    Args:
        occupied: [nx, ny] True where the robot may not be.
        start: start cell (i, j).
        goal: goal cell (i, j).

    Returns:
        The cells from start to goal, or None when the goal is unreachable.
    """
    nx, ny = occupied.shape
    gi, gj = goal

    def heuristic(i: int, j: int) -> float:
        di, dj = abs(i - gi), abs(j - gj)
        return (di + dj) + (_SQRT2 - 2.0) * min(di, dj)

    best = {start: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    frontier = [(heuristic(*start), 0.0, start)]
    closed = set()
    while frontier:
        _, cost, cell = heapq.heappop(frontier)
        if cell == goal:
            path = [cell]
            while cell in parent:
                cell = parent[cell]
                path.append(cell)
            return path[::-1]
        if cell in closed:
            continue
        closed.add(cell)
        i, j = cell
        for di, dj, step in _MOVES:
            ni, nj = i + di, j + dj
            if not (0 <= ni < nx and 0 <= nj < ny) or occupied[ni, nj]:
                continue
            # No corner cutting: a diagonal move needs both side cells free.
            if di and dj and (occupied[i + di, j] or occupied[i, j + dj]):
                continue
            new_cost = cost + step
            if new_cost < best.get((ni, nj), math.inf):
                best[(ni, nj)] = new_cost
                parent[(ni, nj)] = cell
                heapq.heappush(frontier, (new_cost + heuristic(ni, nj), new_cost, (ni, nj)))
    return None


def segment_is_free(layout: Layout, a: np.ndarray, b: np.ndarray, clearance: float, step: float = 0.02) -> bool:
    """Whether a disc of radius ``clearance`` can slide from ``a`` to ``b``."""
    count = max(2, int(math.ceil(np.linalg.norm(b - a) / step)) + 1)
    points = a + np.linspace(0.0, 1.0, count)[:, None] * (b - a)
    return bool((layout.obstacle_distance(points) >= clearance).all())


def shorten(layout: Layout, points: np.ndarray, clearance: float) -> np.ndarray:
    """Greedy line-of-sight shortcutting of a polyline (string pulling)."""
    kept = [0]
    anchor = 0
    for k in range(2, len(points)):
        if not segment_is_free(layout, points[anchor], points[k], clearance):
            anchor = k - 1
            kept.append(anchor)
    kept.append(len(points) - 1)
    return points[kept]


def polyline_length(points: np.ndarray) -> float:
    """Sum of the segment lengths of [K, 2] points."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


class ShortestPaths:
    """Cached shortest-path lengths between points of layouts.

    Args:
        resolution: A* grid cell size in metres.
        robot_radius: inflation of the obstacles in metres.
        cache_size: how many layouts' grids to keep.
    """

    def __init__(self, resolution: float, robot_radius: float, cache_size: int = 64) -> None:
        self.resolution = resolution
        self.robot_radius = robot_radius
        self.cache_size = cache_size
        self._grids: OrderedDict[tuple, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._lengths: dict[tuple, float] = {}

    def grid(self, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
        """The (occupied, centres) grid of a layout, cached."""
        key = layout.key()
        if key in self._grids:
            self._grids.move_to_end(key)
            return self._grids[key]
        grid = occupancy_grid(layout, self.resolution, self.robot_radius)
        self._grids[key] = grid
        if len(self._grids) > self.cache_size:
            self._grids.popitem(last=False)
        return grid

    def _cell(self, occupied: np.ndarray, centres: np.ndarray, point: np.ndarray) -> tuple[int, int]:
        # The nearest free cell: a start at the edge of free space may fall in an inflated cell.
        free = np.argwhere(~occupied)
        d2 = ((centres[free[:, 0], free[:, 1]] - point) ** 2).sum(-1)
        i, j = free[int(np.argmin(d2))]
        return int(i), int(j)

    def path(self, layout: Layout, start: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
        """The shortened collision-free path from start to goal.

        Args:
            layout: the obstacles.
            start: [2] start position.
            goal: [2] goal position.

        Returns:
            [K, 2] waypoints from start to goal, or None when unreachable.
        """
        occupied, centres = self.grid(layout)
        start = np.asarray(start, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        cells = astar(occupied, self._cell(occupied, centres, start), self._cell(occupied, centres, goal))
        if cells is None:
            return None
        points = np.concatenate([start[None], np.array([centres[i, j] for i, j in cells]), goal[None]])
        return shorten(layout, points, self.robot_radius - 1e-6)

    def length(self, layout: Layout, start: np.ndarray, goal: np.ndarray) -> float:
        """Shortest path length in metres (inf when unreachable), cached."""
        key = (layout.key(), tuple(np.round(start, 4)), tuple(np.round(goal, 4)))
        if key not in self._lengths:
            path = self.path(layout, start, goal)
            self._lengths[key] = math.inf if path is None else polyline_length(path)
        return self._lengths[key]
