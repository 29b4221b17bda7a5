"""Episode metrics of the navigation task: success, SPL, steps, path length.

SPL (success weighted by path length) = success * l / max(p, l), where l is
the shortest collision-free distance from the start to the goal disc (A*
length to the goal centre minus the goal radius) and p the distance the
robot drove until it first entered the goal disc.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import torch
from tensordict import TensorDictBase

if TYPE_CHECKING:
    from bcf_trl.envs.navigation.env import NavigationEnv

METRIC_KEYS = ("success", "spl", "steps_to_goal", "path_length", "collision", "shortest_path_length")


def _flat(rollout: TensorDictBase, key, time: int) -> np.ndarray:
    value = rollout.get(key)
    return value.reshape(-1, time, *value.shape[rollout.ndim :]).cpu().numpy()


def first_episode_metrics(rollout: TensorDictBase, env: NavigationEnv) -> dict[str, torch.Tensor]:
    """Metrics of the first episode of each world of a rollout [*batch, T].

    Args:
        rollout: the rollout, with the env's entries (auto-resets allowed).
        env: the env that produced it (its layouts and shortest paths).

    Returns:
        Float tensors of shape [prod(batch)] under :data:`METRIC_KEYS`.
    """
    time = rollout.shape[-1]
    done = _flat(rollout, ("next", "done"), time)[..., 0]
    reached = _flat(rollout, ("next", "goal_reached"), time)[..., 0]
    collided = _flat(rollout, ("next", "collision"), time)[..., 0]
    path = _flat(rollout, ("next", "path_length"), time)[..., 0]
    start = _flat(rollout, "start_pos", time)[:, 0]
    goal = _flat(rollout, "goal_pos", time)[:, 0]
    layout_id = _flat(rollout, "layout_id", time)[:, 0, 0]

    n = done.shape[0]
    steps = np.arange(time)
    # The first episode runs up to and including its first done step.
    end = np.where(done.any(1), done.argmax(1), time - 1)
    in_first = steps[None, :] <= end[:, None]
    reached &= in_first
    ever_reached = reached.any(1)
    collision = (collided & in_first).any(1)
    success = ever_reached & ~collision
    first_goal = reached.argmax(1)
    steps_to_goal = np.where(ever_reached, first_goal + 1, np.nan)
    path_length = np.where(ever_reached, path[np.arange(n), first_goal], path[np.arange(n), end])

    shortest = np.empty(n)
    for i in range(n):
        geodesic = env.shortest_paths.length(env.layout(int(layout_id[i])), start[i], goal[i])
        shortest[i] = max(geodesic - env.goal_radius, 0.0) if math.isfinite(geodesic) else math.nan
    denominator = np.maximum(path_length, shortest)
    spl = np.where(success & np.isfinite(shortest), shortest / np.where(denominator > 0, denominator, 1.0), 0.0)

    out = {
        "success": success,
        "spl": spl,
        "steps_to_goal": steps_to_goal,
        "path_length": path_length,
        "collision": collision,
        "shortest_path_length": shortest,
    }
    return {k: torch.as_tensor(np.asarray(v, dtype=np.float64), dtype=torch.float32) for k, v in out.items()}


def summarize(metrics: dict[str, torch.Tensor]) -> dict[str, float | None]:
    """Aggregates per-episode metrics.

    Args:
        metrics: per-episode tensors with at least ``success``, ``spl``,
            ``steps_to_goal`` and ``collision``.

    Returns:
        ``success_rate``, ``spl``, ``steps_mean``/``steps_std`` over successful
        episodes (None when none succeeded), ``collision_rate``,
        ``path_length_mean`` and ``episodes``.
    """
    success = metrics["success"].double().reshape(-1)
    steps = metrics["steps_to_goal"].double().reshape(-1)[success > 0]
    episodes = int(success.numel())
    if episodes == 0:
        return {"success_rate": None, "spl": None, "steps_mean": None, "steps_std": None, "collision_rate": None, "episodes": 0}
    return {
        "success_rate": float(success.mean()),
        "spl": float(metrics["spl"].double().mean()),
        "steps_mean": float(steps.mean()) if steps.numel() else None,
        "steps_std": float(steps.std(unbiased=False)) if steps.numel() else None,
        "collision_rate": float(metrics["collision"].double().mean()),
        "path_length_mean": float(metrics["path_length"].double().mean()) if "path_length" in metrics else None,
        "episodes": episodes,
    }
