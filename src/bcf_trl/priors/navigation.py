"""Navigation controllers: artificial potential fields, a P-controller, random.

Each reads sensor entries only (``("sensors", "laser")`` ranges in metres over
180 degrees, ``("sensors", "goal_polar")`` = (distance m, bearing rad)) and
returns (linear, angular) velocity commands in [-1, 1], batched over any
leading dims (the Monte-Carlo samples of a :class:`ControlPrior` included)
without Python loops.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from bcf_trl.exceptions import ConfigError

LASER_KEY: NestedKey = ("sensors", "laser")
GOAL_KEY: NestedKey = ("sensors", "goal_polar")
PREV_ACTION_KEY: NestedKey = ("sensors", "prev_action")


def _gain(name: str, value: Any, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name}: expected a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{name}: must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return float(value)


def _wrap(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


class APFController:
    """Reactive artificial potential field on a laser scan, with a scripted escape.

    The attractive force is a unit vector toward the goal bearing scaled by
    ``attractive_gain``. Each beam hit within ``influence`` metres of the robot's
    surface (the hit dilated by the robot radius) pushes away with magnitude
    ``repulsive_gain * (1/d - 1/influence) / d**2`` (Khatib's field), averaged
    over the scan. The summed force's direction is the desired heading; angular
    velocity is proportional to the heading error, linear velocity falls with
    the heading error, with the free distance along the robot's swept corridor
    and near the goal.

    Local minima, where attraction and repulsion cancel in front of an
    obstacle, are left by a vortex term (the repulsion rotated by 90 degrees,
    weighted by ``vortex_gain``) and by a scripted rule: when the corridor ahead
    is blocked, the robot turns in place. Both turn to one side, chosen from the
    goal's side of the obstacle, the more open half of the scan and the turn the
    robot is already making (``("sensors", "prev_action")``, the command it
    executed last): the last term is a hysteresis that keeps the robot sliding
    along an obstacle the way it started (a bug-style boundary following)
    instead of chattering between both sides, and keeps a turn in place going
    the same way once the desired heading is behind. The controller holds no
    state of its own; it never plans, so it still oscillates between obstacles
    and takes detours that a planner would not.

    Args:
        beam_angles: [B] beam angles in the robot frame (radians).
        robot_radius: robot disc radius in metres.
        attractive_gain: weight of the goal attraction.
        repulsive_gain: weight of the obstacle repulsion.
        influence: distance from the robot's surface beyond which hits are ignored (m).
        vortex_gain: weight of the tangential (wall-sliding) term.
        heading_gain: angular command per radian of heading error.
        linear_gain: linear command when heading straight at the desired heading.
        stop_distance: free corridor length (m) at which the robot stops moving forward.
        slow_distance: free corridor length (m) over which it ramps back to full speed.
        goal_slow_radius: distance to the goal (m) below which it slows down.
        blocked_margin: the way ahead counts as blocked below ``stop_distance + blocked_margin``;
            the robot then turns toward the chosen side (heading error of 90 degrees).
        goal_side_weight: weight of the goal's side of the obstacle in the side choice.
        open_side_weight: weight of the more open half of the scan in the side choice.
        hysteresis: weight of the previous turn in the side choice; it also keeps a
            turn in place going while the previous angular command exceeds 0.5.
    """

    action_dim = 2

    def __init__(
        self,
        beam_angles: torch.Tensor,
        robot_radius: float = 0.3,
        attractive_gain: float = 1.0,
        repulsive_gain: float = 0.5,
        influence: float = 1.0,
        vortex_gain: float = 1.0,
        heading_gain: float = 1.5,
        linear_gain: float = 1.0,
        stop_distance: float = 0.05,
        slow_distance: float = 0.6,
        goal_slow_radius: float = 0.8,
        blocked_margin: float = 0.15,
        wall_side_weight: float = 2.0,
        goal_side_weight: float = 0.5,
        open_side_weight: float = 0.3,
        hysteresis: float = 0.3,
    ) -> None:
        angles = torch.as_tensor(beam_angles, dtype=torch.float32).reshape(-1)
        if angles.numel() < 2:
            raise ConfigError("beam_angles: the APF needs at least 2 laser beams")
        self.in_keys = [LASER_KEY, GOAL_KEY, PREV_ACTION_KEY]
        self.noise_keys = [LASER_KEY]
        self.cos = torch.cos(angles)
        self.sin = torch.sin(angles)
        self.robot_radius = _gain("robot_radius", robot_radius)
        self.attractive_gain = _gain("attractive_gain", attractive_gain)
        self.repulsive_gain = _gain("repulsive_gain", repulsive_gain, allow_zero=True)
        self.influence = _gain("influence", influence)
        self.vortex_gain = _gain("vortex_gain", vortex_gain, allow_zero=True)
        self.heading_gain = _gain("heading_gain", heading_gain)
        self.linear_gain = _gain("linear_gain", linear_gain)
        self.stop_distance = _gain("stop_distance", stop_distance, allow_zero=True)
        self.slow_distance = _gain("slow_distance", slow_distance)
        self.goal_slow_radius = _gain("goal_slow_radius", goal_slow_radius)
        self.blocked_margin = _gain("blocked_margin", blocked_margin, allow_zero=True)
        self.wall_side_weight = _gain("wall_side_weight", wall_side_weight, allow_zero=True)
        self.goal_side_weight = _gain("goal_side_weight", goal_side_weight, allow_zero=True)
        self.open_side_weight = _gain("open_side_weight", open_side_weight, allow_zero=True)
        self.hysteresis = _gain("hysteresis", hysteresis, allow_zero=True)
        beams = angles.numel()
        # Per-beam constants, folded so that each field is one matrix product over the scan:
        # repulsion = push @ _rep (mean over beams of -push * direction, times the gain);
        # openness = laser @ _open (left half minus right half, mean range).
        self._rep = torch.stack([self.cos, self.sin], -1) * (-1.0 / beams)
        self._open = (torch.sign(self.sin) / beams).unsqueeze(-1)
        # A beam lies in the swept corridor (half width radius + 5 cm) while its range is
        # below half_width / |sin|; beams pointing sideways (cos < 0.05) never do.
        half_width = self.robot_radius + 0.05
        limit = half_width / self.sin.abs().clamp_min(1e-6)
        self._corridor_limit = torch.where(self.cos > 0.05, limit, torch.zeros_like(limit))
        self._cache: dict = {}

    @staticmethod
    def _max_range(laser: torch.Tensor) -> float:
        return 1.5

    def _constants(self, like: torch.Tensor) -> tuple[torch.Tensor, ...]:
        key = (like.dtype, like.device)
        consts = self._cache.get(key)
        if consts is None:
            consts = tuple(t.to(like) for t in (self._rep, self._open, self._corridor_limit, self.cos))
            self._cache[key] = consts
        return consts

    @classmethod
    def from_env(cls, env: Any, **options: Any) -> APFController:
        """Builds the controller from the env's laser geometry and robot radius.

        Args:
            env: a :class:`~bcf_trl.envs.navigation.NavigationEnv`.
            **options: the gains of :class:`APFController`.
        """
        return cls(torch.as_tensor(env.beam_angles), robot_radius=env.robot_radius, **options)

    def __call__(self, sensors: TensorDictBase) -> torch.Tensor:
        laser = sensors.get(LASER_KEY)
        goal = sensors.get(GOAL_KEY)
        prev_turn = sensors.get(PREV_ACTION_KEY)[..., 1]
        rep_dirs, open_dirs, corridor_limit, cos = self._constants(laser)
        # Khatib's field on the clearance of each hit from the robot's surface; a
        # clearance beyond the influence gives a negative (1/d - 1/influence), cut at 0.
        inv = (laser - self.robot_radius).clamp_min(0.02).reciprocal()
        push = (inv - 1.0 / self.influence).clamp_min(0.0) * inv * inv
        rep = push @ rep_dirs
        rep_x, rep_y = rep[..., 0], rep[..., 1]
        magnitude = rep.norm(dim=-1)
        # Unit normal away from the obstacles, and the proximity weight in [0, 1).
        inv_mag = 1.0 / (magnitude + 1e-6)
        n_x, n_y = rep_x * inv_mag, rep_y * inv_mag
        near = magnitude / (magnitude + self.attractive_gain)
        bearing = goal[..., 1]
        goal_x = torch.cos(bearing)
        goal_y = torch.sin(bearing)
        # Side (+1 left, -1 right): the goal's side of the obstacle (sine of the angle from
        # the obstacle's direction, -n, to the goal), the more open half, the current turn.
        goal_side = n_y * goal_x - n_x * goal_y
        openness = (laser @ open_dirs).squeeze(-1) * (1.0 / self._max_range(laser))
        score = (self.wall_side_weight * near * n_y + self.goal_side_weight * goal_side
                 + self.open_side_weight * openness + self.hysteresis * prev_turn)
        side = (score >= 0).to(laser) * 2.0 - 1.0
        # The attraction loses its component into the obstacles (plus a push out) as the
        # robot gets near, and gains a tangential one toward the side: it slides along.
        into = (goal_x * n_x + goal_y * n_y).clamp_max(0.0) * (near * -self.repulsive_gain)
        tangent = near * self.vortex_gain * side
        force_x = goal_x + into * n_x + tangent * n_y
        force_y = goal_y + into * n_y - tangent * n_x
        heading = torch.atan2(force_y, force_x)
        # Free length of the corridor the disc sweeps when driving straight ahead.
        free = (laser * cos + (laser >= corridor_limit) * 1e3).amin(-1) - self.robot_radius
        # Scripted escape: when the way ahead is blocked, turn in place toward the side.
        blocked = (free < self.stop_distance + self.blocked_margin) & (heading.abs() < math.pi / 2)
        heading = torch.where(blocked, side * (math.pi / 2), heading)
        # A heading behind the robot is reached by turning on the spot: keep the turn
        # already under way rather than flip sides as the heading wraps at +-pi.
        flip = (heading.abs() > math.pi / 2) & (heading * prev_turn < 0) & (prev_turn.abs() > 0.5)
        heading = heading + flip * torch.sign(prev_turn) * (2 * math.pi)
        angular = (self.heading_gain * heading).clamp(-1.0, 1.0)
        clear_scale = ((free - self.stop_distance) * (1.0 / self.slow_distance)).clamp(0.0, 1.0)
        goal_scale = (goal[..., 0] * (1.0 / self.goal_slow_radius)).clamp(0.25, 1.0)
        linear = (self.linear_gain * torch.cos(heading).clamp_min(0.0) * clear_scale * goal_scale).clamp_max(1.0)
        action = torch.stack([linear, angular], dim=-1)
        return torch.nan_to_num(action, nan=0.0)


class PController:
    """Proportional control on the goal's polar coordinates, blind to obstacles.

    Args:
        linear_gain: linear command per metre of goal distance (clipped to 1).
        angular_gain: angular command per radian of goal bearing (clipped to 1).
    """

    action_dim = 2

    def __init__(self, linear_gain: float = 0.5, angular_gain: float = 1.5) -> None:
        self.in_keys = [GOAL_KEY]
        self.noise_keys = [GOAL_KEY]
        self.linear_gain = _gain("linear_gain", linear_gain)
        self.angular_gain = _gain("angular_gain", angular_gain)

    @classmethod
    def from_env(cls, env: Any, **options: Any) -> PController:
        """Builds the controller (the env supplies nothing it needs).

        Args:
            env: a navigation env.
            **options: the gains of :class:`PController`.
        """
        return cls(**options)

    def __call__(self, sensors: TensorDictBase) -> torch.Tensor:
        goal = sensors.get(GOAL_KEY)
        distance, bearing = goal[..., 0], _wrap(goal[..., 1])
        # Drive forward only while roughly facing the goal.
        linear = (self.linear_gain * distance).clamp(0.0, 1.0) * torch.cos(bearing).clamp_min(0.0)
        angular = (self.angular_gain * bearing).clamp(-1.0, 1.0)
        return torch.nan_to_num(torch.stack([linear, angular], dim=-1), nan=0.0)


class RandomController:
    """Uniform random actions in [-1, 1], the least competent prior.

    Args:
        seed: seed of its own torch generator (None: nondeterministic).
    """

    action_dim = 2

    def __init__(self, seed: int | None = None) -> None:
        self.in_keys = [GOAL_KEY]
        self.noise_keys: list[NestedKey] = []
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))

    @classmethod
    def from_env(cls, env: Any, **options: Any) -> RandomController:
        """Builds the controller.

        Args:
            env: a navigation env (only its batch shape matters, at call time).
            **options: ``seed``.
        """
        return cls(**options)

    def __call__(self, sensors: TensorDictBase) -> torch.Tensor:
        goal = sensors.get(GOAL_KEY)
        sample = torch.rand(*goal.shape[:-1], 2, generator=self.generator)
        return (2.0 * sample - 1.0).to(goal)


CONTROLLERS = {"apf": APFController, "p": PController, "random": RandomController}

__all__ = ["CONTROLLERS", "APFController", "PController", "RandomController"]
