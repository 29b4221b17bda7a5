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


def _gain(name: str, value: Any, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name}: expected a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{name}: must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return float(value)


def _wrap(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


class APFController:
    """Reactive artificial potential field on a laser scan.

    The attractive force is a unit vector toward the goal bearing scaled by
    ``attractive_gain``. Each beam hit within ``influence`` metres of the robot's
    surface (the hit dilated by the robot radius) pushes away with magnitude
    ``repulsive_gain * (1/d - 1/influence) / d**2`` (Khatib's field), averaged
    over the scan. The summed force's direction is the desired heading; angular
    velocity is proportional to the heading error, linear velocity falls with
    the heading error, with the free distance along the robot's swept corridor
    and near the goal.

    Local minima, where attraction and repulsion cancel in front of an
    obstacle, are left by a vortex term: the repulsion rotated by 90 degrees
    toward the half of the scan with more free space, weighted by
    ``vortex_gain``, and by a scripted rule: when the corridor ahead is
    blocked, the robot turns in place toward that open side. Both make it slide
    along obstacles instead of stalling; neither plans, so the robot still
    oscillates in narrow passages and takes detours that a planner would not.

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
            the robot then turns toward the open side (heading error of 90 degrees).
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
    ) -> None:
        angles = torch.as_tensor(beam_angles, dtype=torch.float32).reshape(-1)
        if angles.numel() < 2:
            raise ConfigError("beam_angles: the APF needs at least 2 laser beams")
        self.in_keys = [LASER_KEY, GOAL_KEY]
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
        cos, sin = self.cos.to(laser), self.sin.to(laser)
        # Clearance of each hit from the robot's surface (hits dilated by the radius).
        clearance = (laser - self.robot_radius).clamp_min(0.02)
        push = self.repulsive_gain * (1.0 / clearance - 1.0 / self.influence) / clearance.square()
        push = torch.where(clearance < self.influence, push, torch.zeros_like(push))
        # Mean over beams so the gain does not depend on the beam count.
        rep_x = -(push * cos).mean(-1)
        rep_y = -(push * sin).mean(-1)
        bearing = goal[..., 1]
        att_x = self.attractive_gain * torch.cos(bearing)
        att_y = self.attractive_gain * torch.sin(bearing)
        # Vortex: the repulsion turned by 90 degrees toward the more open half of the scan.
        openness = (laser * (sin > 0)).sum(-1) - (laser * (sin < 0)).sum(-1)
        side = torch.where(openness >= 0, 1.0, -1.0).to(laser)
        force_x = att_x + rep_x + self.vortex_gain * side * rep_y
        force_y = att_y + rep_y - self.vortex_gain * side * rep_x
        heading = torch.atan2(force_y, force_x)
        # Free length of the corridor the disc sweeps when driving straight ahead.
        lateral = (laser * sin).abs()
        ahead = laser * cos
        in_corridor = (lateral < self.robot_radius + 0.05) & (ahead > 0)
        free = torch.where(in_corridor, ahead, torch.full_like(ahead, float("inf"))).amin(-1)
        free = free - self.robot_radius
        # Scripted escape: when the way ahead is blocked, turn toward the open side.
        blocked = free < self.stop_distance + self.blocked_margin
        heading = torch.where(blocked & (heading.abs() < math.pi / 2), side * (math.pi / 2), heading)

        angular = (self.heading_gain * heading).clamp(-1.0, 1.0)
        clear_scale = ((free - self.stop_distance) / self.slow_distance).clamp(0.0, 1.0)
        goal_scale = (goal[..., 0] / self.goal_slow_radius).clamp(0.25, 1.0)
        linear = self.linear_gain * torch.cos(heading).clamp_min(0.0) * clear_scale * goal_scale
        action = torch.stack([linear.clamp(-1.0, 1.0), angular], dim=-1)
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
