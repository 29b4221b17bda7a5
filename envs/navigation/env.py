"""PointGoal navigation as a batched TorchRL environment.

The task (what is observed, rewarded and measured) lives here; the physics of
each world is a :class:`~bcf_trl.envs.navigation.robot.RobotWorld`.

Entries (reset and step): ``observation`` [*, 19] = 15 laser bins / range,
goal distance / 10 m, goal angle / pi, previous action; ``("sensors",
"laser")`` [*, beams] ranges in metres; ``("sensors", "goal_polar")`` [*, 2]
(distance m, angle rad); ``pose`` [*, 3]; ``start_pos``/``goal_pos`` [*, 2];
``layout_id`` [*, 1]; ``path_length`` [*, 1]; ``step_count`` [*, 1];
``collision``/``goal_reached`` [*, 1]; done flags; ``reward`` after a step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from bcf_trl.envs.navigation.arena import (
    SAMPLING_CLEARANCE,
    TRAINING_ARENAS,
    Arena,
    Layout,
    load_arena,
    sample_free_point,
)
from bcf_trl.envs.navigation.astar import ShortestPaths
from bcf_trl.envs.navigation.robot import RobotWorld
from bcf_trl.envs.navigation.scene import build_model
from bcf_trl.exceptions import ConfigError

GOAL_DISTANCE_SCALE = 10.0  # metres; keeps the observation's distance near [0, 1]


def _positive(name: str, value: Any, integer: bool = False) -> float | int:
    kind = int if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind) or not math.isfinite(value) or value <= 0:
        expected = "a positive integer" if integer else "a positive number"
        raise ConfigError(f"{name}: expected {expected}, got {value!r}")
    return value


class NavigationEnv(EnvBase):
    """A disc robot with a 180 degree laser drives to a goal in a walled arena.

    Args:
        arena_file: a path or shipped arena name, or a list of them (one is drawn
            per world at each reset); ``None`` uses the five training arenas.
        batch_size: ``()`` for one world, ``[n]`` for n worlds stepped together.
        device: torch device of the outputs.
        max_episode_steps: fixed episode length (truncation).
        control_dt: seconds per control step.
        max_linear_velocity: m/s at action 1.
        max_angular_velocity: rad/s at action 1.
        robot_radius: robot disc radius in metres.
        goal_radius: distance to the goal that counts as reached, metres.
        laser_beams: number of beams over 180 degrees.
        laser_range: maximum laser range in metres.
        laser_noise: std of the Gaussian range noise in metres (0 turns it off).
        laser_bins: number of bins (min over beams) in the observation.
        laser_height: height of the laser plane in metres.
        max_substep_travel: longest robot travel per physics substep in metres;
            it bounds how deep a collision can be before it is detected.
        grid_resolution: cell size in metres of the A* grid used by the metrics.
    """

    env_name = "nav"
    batch_locked = True

    def __init__(
        self,
        arena_file: str | Sequence[str] | None = None,
        batch_size: Sequence[int] | torch.Size = (),
        device: str | torch.device = "cpu",
        max_episode_steps: int = 500,
        control_dt: float = 0.1,
        max_linear_velocity: float = 0.5,
        max_angular_velocity: float = 1.5,
        robot_radius: float = 0.3,
        goal_radius: float = 0.5,
        laser_beams: int = 60,
        laser_range: float = 1.5,
        laser_noise: float = 0.01,
        laser_bins: int = 15,
        laser_height: float = 0.15,
        max_substep_travel: float = 0.008,
        grid_resolution: float = 0.1,
    ) -> None:
        batch_size = torch.Size(batch_size)
        super().__init__(device=device, batch_size=batch_size)
        self.max_episode_steps = int(_positive("max_episode_steps", max_episode_steps, integer=True))
        self.control_dt = float(_positive("control_dt", control_dt))
        self.max_linear_velocity = float(_positive("max_linear_velocity", max_linear_velocity))
        self.max_angular_velocity = float(_positive("max_angular_velocity", max_angular_velocity))
        self.robot_radius = float(_positive("robot_radius", robot_radius))
        self.goal_radius = float(_positive("goal_radius", goal_radius))
        self.laser_beams = int(_positive("laser_beams", laser_beams, integer=True))
        self.laser_range = float(_positive("laser_range", laser_range))
        self.laser_bins = int(_positive("laser_bins", laser_bins, integer=True))
        self.laser_height = float(_positive("laser_height", laser_height))
        if isinstance(laser_noise, bool) or not isinstance(laser_noise, (int, float)) or not laser_noise >= 0:
            raise ConfigError(f"laser_noise: expected a number >= 0, got {laser_noise!r}")
        self.laser_noise = float(laser_noise)
        if self.laser_beams < self.laser_bins:
            raise ConfigError(f"laser_beams: needs at least laser_bins={self.laser_bins} beams, got {self.laser_beams}")
        travel = float(_positive("max_substep_travel", max_substep_travel))
        self.grid_resolution = float(_positive("grid_resolution", grid_resolution))

        names = list(TRAINING_ARENAS) if arena_file is None else arena_file
        names = [names] if isinstance(names, str) else names
        if not isinstance(names, (list, tuple)) or not names or not all(isinstance(n, str) for n in names):
            raise ConfigError(f"arena_file: expected a path, a shipped arena name or a list of them, got {arena_file!r}")
        self.arenas: list[Arena] = [load_arena(n, robot_radius=self.robot_radius) for n in names]

        # Unicycle commands turn into joint velocities every substep (Euler).
        self.substeps = max(1, math.ceil(self.max_linear_velocity * self.control_dt / travel))
        model, index = build_model(self.robot_radius, self.laser_height, self.control_dt / self.substeps)
        # Beam i of B covers [-90, 90] degrees evenly, from the robot's right to its left.
        self.beam_angles = np.linspace(-math.pi / 2, math.pi / 2, self.laser_beams)
        self._bin_starts = np.linspace(0, self.laser_beams, self.laser_bins + 1).astype(int)[:-1]
        self._n = int(np.prod(batch_size)) if len(batch_size) else 1
        self.worlds = [
            RobotWorld(model, index, self.substeps, self.beam_angles, self.laser_range, self.laser_height)
            for _ in range(self._n)
        ]
        self.model = model
        self.shortest_paths = ShortestPaths(self.grid_resolution, self.robot_radius)
        self._layouts: dict[int, Layout] = {}
        self._layout_ids: dict[tuple, int] = {}
        self._rng = np.random.default_rng()
        self._make_specs()
        self._alloc_state()

    # ------------------------------------------------------------------ specs

    def _make_specs(self) -> None:
        b = self.batch_size
        f32 = torch.float32
        self.action_spec = Bounded(-1.0, 1.0, shape=(*b, 2), dtype=f32, device=self.device)
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*b, self.laser_bins + 4), dtype=f32, device=self.device),
            sensors=Composite(
                laser=Bounded(0.0, self.laser_range, shape=(*b, self.laser_beams), dtype=f32, device=self.device),
                goal_polar=Unbounded(shape=(*b, 2), dtype=f32, device=self.device),
                shape=b,
                device=self.device,
            ),
            pose=Unbounded(shape=(*b, 3), dtype=f32, device=self.device),
            start_pos=Unbounded(shape=(*b, 2), dtype=f32, device=self.device),
            goal_pos=Unbounded(shape=(*b, 2), dtype=f32, device=self.device),
            layout_id=Unbounded(shape=(*b, 1), dtype=torch.int64, device=self.device),
            path_length=Unbounded(shape=(*b, 1), dtype=f32, device=self.device),
            step_count=Unbounded(shape=(*b, 1), dtype=torch.int64, device=self.device),
            collision=Categorical(2, shape=(*b, 1), dtype=torch.bool, device=self.device),
            goal_reached=Categorical(2, shape=(*b, 1), dtype=torch.bool, device=self.device),
            shape=b,
            device=self.device,
        )
        self.reward_spec = Unbounded(shape=(*b, 1), dtype=f32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(*b, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, shape=(*b, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, shape=(*b, 1), dtype=torch.bool, device=self.device),
            shape=b,
            device=self.device,
        )

    def _alloc_state(self) -> None:
        n = self._n
        self._pose = np.zeros((n, 3))
        self._start = np.zeros((n, 2))
        self._goal = np.zeros((n, 2))
        self._prev_action = np.zeros((n, 2))
        self._laser = np.full((n, self.laser_beams), self.laser_range)
        self._steps = np.zeros(n, dtype=np.int64)
        self._path = np.zeros(n)
        self._collision = np.zeros(n, dtype=bool)
        self._layout = np.zeros(n, dtype=np.int64)

    # ------------------------------------------------------------------ episode

    def _register_layout(self, layout: Layout) -> int:
        key = layout.key()
        layout_id = self._layout_ids.get(key)
        if layout_id is None:
            layout_id = len(self._layout_ids)
            self._layout_ids[key] = layout_id
            self._layouts[layout_id] = layout
        return layout_id

    def layout(self, layout_id: int) -> Layout:
        """The obstacle layout recorded under ``layout_id`` (see the ``layout_id`` entry)."""
        return self._layouts[int(layout_id)]

    def _reset_world(self, i: int) -> None:
        rng = self._rng
        arena = self.arenas[int(rng.integers(len(self.arenas)))] if len(self.arenas) > 1 else self.arenas[0]
        clearance = self.robot_radius + SAMPLING_CLEARANCE
        for _ in range(100):
            layout = arena.sample_layout(rng)
            try:
                start = sample_free_point(arena.start_region, layout, clearance, rng, max_tries=20)
                goal = sample_free_point(arena.goal_region, layout, clearance, rng, max_tries=20)
            except ConfigError:
                continue  # this jitter draw covered a region; draw again
            break
        else:
            raise ConfigError(f"arena_file: {arena.name!r} leaves no free start or goal position")
        if arena.swap and rng.random() < 0.5:
            start, goal = goal, start
        yaw = float(rng.uniform(-math.pi, math.pi))
        self.worlds[i].reset(layout, float(start[0]), float(start[1]), yaw)
        self._layout[i] = self._register_layout(layout)
        self._start[i] = start
        self._goal[i] = goal
        self._pose[i] = self.worlds[i].pose
        self._prev_action[i] = 0.0
        self._steps[i] = 0
        self._path[i] = 0.0
        self._collision[i] = False
        self._laser[i] = self.worlds[i].scan()

    def _outputs(self, reward: bool) -> TensorDictBase:
        b = self.batch_size
        laser = self._laser
        if self.laser_noise > 0:
            laser = np.clip(laser + self._rng.normal(0.0, self.laser_noise, laser.shape), 0.0, self.laser_range)
        bins = np.minimum.reduceat(laser, self._bin_starts, axis=1)
        delta = self._goal - self._pose[:, :2]
        distance = np.hypot(delta[:, 0], delta[:, 1])
        angle = np.arctan2(delta[:, 1], delta[:, 0]) - self._pose[:, 2]
        angle = (angle + math.pi) % (2 * math.pi) - math.pi
        observation = np.concatenate(
            [bins / self.laser_range, (distance / GOAL_DISTANCE_SCALE)[:, None], (angle / math.pi)[:, None], self._prev_action],
            axis=1,
        )
        reached = distance < self.goal_radius
        truncated = self._steps >= self.max_episode_steps
        # One fresh buffer per dtype, sliced into entries: a rollout keeps every
        # step's tensors, so nothing may alias the state arrays updated in place.
        floats = torch.from_numpy(
            np.concatenate(
                [observation, laser, distance[:, None], angle[:, None], self._pose, self._start, self._goal,
                 self._path[:, None], reached[:, None]],
                axis=1,
                dtype=np.float32,
            )
        ).reshape(*b, -1)
        flags = torch.from_numpy(
            np.stack([self._collision, reached, self._collision, truncated, self._collision | truncated], axis=1)
        ).reshape(*b, 5)
        counters = torch.from_numpy(np.stack([self._layout, self._steps], axis=1)).reshape(*b, 2)
        nobs, nbeam = observation.shape[1], self.laser_beams
        o = nobs + nbeam
        sensors = TensorDict._new_unsafe(
            {"laser": floats[..., nobs:o], "goal_polar": floats[..., o : o + 2]}, batch_size=b
        )
        source = {
            "observation": floats[..., :nobs],
            "sensors": sensors,
            "pose": floats[..., o + 2 : o + 5],
            "start_pos": floats[..., o + 5 : o + 7],
            "goal_pos": floats[..., o + 7 : o + 9],
            "path_length": floats[..., o + 9 : o + 10],
            "layout_id": counters[..., 0:1],
            "step_count": counters[..., 1:2],
            "collision": flags[..., 0:1],
            "goal_reached": flags[..., 1:2],
            "terminated": flags[..., 2:3],
            "truncated": flags[..., 3:4],
            "done": flags[..., 4:5],
        }
        if reward:
            source["reward"] = floats[..., o + 10 : o + 11]
        out = TensorDict._new_unsafe(source, batch_size=b)
        return out if self.device == torch.device("cpu") else out.to(self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            indices = range(self._n)
        else:
            indices = np.flatnonzero(mask.reshape(self._n, -1).any(-1).cpu().numpy())
        for i in indices:
            self._reset_world(int(i))
        return self._outputs(reward=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().cpu().numpy().reshape(self._n, 2).astype(np.float64)
        action = np.clip(np.nan_to_num(action, nan=0.0, posinf=1.0, neginf=-1.0), -1.0, 1.0)
        linear = action[:, 0] * self.max_linear_velocity
        angular = action[:, 1] * self.max_angular_velocity
        for i, world in enumerate(self.worlds):
            if not self._collision[i]:  # a collided robot stays where it touched
                if world.move(float(linear[i]), float(angular[i])):
                    self._collision[i] = True
                pose = world.pose
                self._path[i] += math.hypot(pose[0] - self._pose[i, 0], pose[1] - self._pose[i, 1])
                self._pose[i] = pose
                self._laser[i] = world.scan()
        self._prev_action[:] = action
        self._steps += 1
        return self._outputs(reward=True)

    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------ metrics

    def episode_metrics(self, rollout: TensorDictBase) -> dict[str, torch.Tensor]:
        """Per-world metrics of the first episode of each world in a rollout.

        Args:
            rollout: ``env.rollout(max_episode_steps, policy, break_when_any_done=False)``
                of shape [*batch, T].

        Returns:
            ``success``, ``spl``, ``steps_to_goal`` (first step within the goal
            radius, NaN if never), ``path_length`` (up to the goal when reached,
            else the whole episode), ``collision`` and ``shortest_path_length``,
            each a float tensor of shape [prod(batch)].
        """
        from bcf_trl.envs.navigation.metrics import first_episode_metrics

        return first_episode_metrics(rollout, self)

    def summarize(self, metrics: dict[str, torch.Tensor]) -> dict[str, float | None]:
        """Aggregates per-episode metrics (several ``episode_metrics`` calls concatenated).

        Args:
            metrics: the output of :meth:`episode_metrics`.

        Returns:
            ``success_rate``, ``spl``, ``steps_mean`` and ``steps_std`` (over
            successful episodes; None if none), ``collision_rate``, ``episodes``.
        """
        from bcf_trl.envs.navigation.metrics import summarize

        return summarize(metrics)
