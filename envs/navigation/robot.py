"""One simulated world: the MuJoCo model and data of a disc robot with a laser.

This is the physics side of the task (dm_control style): it moves the robot,
detects collisions and casts the laser. What is observed and rewarded lives in
:mod:`bcf_trl.envs.navigation.env`.

The robot is kinematic: a (linear, angular) command moves it along the exact
unicycle arc, and MuJoCo's collision detection tells how far it is from every
obstacle. The robot geom carries a sensing margin with an equal gap, so
obstacles closer than the margin produce *inactive* contacts whose ``dist`` is
the signed clearance (negative: penetration), and no constraint force ever acts.
A step advances by conservative advancement: the robot moves at most its known
clearance plus a tolerance before the clearance is measured again, so it can
never go deeper than that tolerance into an obstacle before the contact is
detected, however fast it drives.
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np

from bcf_trl.envs.navigation.arena import Layout
from bcf_trl.envs.navigation.scene import LASER_GROUP, SceneIndex, apply_layout


class RobotWorld:
    """A disc robot commanded by (linear, angular) velocity, with a planar laser.

    Args:
        model: a compiled navigation model (copied: each world owns its obstacles);
            its robot geom's margin is the clearance it senses.
        index: the model's element ids.
        tolerance: longest travel (m) beyond the last measured clearance before the
            clearance is measured again: the deepest a collision can go undetected.
        beam_angles: [B] laser beam angles in the robot frame, radians.
        laser_range: maximum laser range in metres (misses read this value).
        laser_height: height of the laser origin.
        laser_out: optional [B] float64 contiguous buffer the scan writes into.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        index: SceneIndex,
        tolerance: float,
        beam_angles: np.ndarray,
        laser_range: float,
        laser_height: float,
        laser_out: np.ndarray | None = None,
    ) -> None:
        self.model = copy.copy(model)
        self.data = mujoco.MjData(self.model)
        self.index = index
        self.tolerance = float(tolerance)
        self.margin = float(self.model.geom_margin[index.robot_geom])
        self.laser_range = float(laser_range)
        self.laser_height = float(laser_height)
        self._cos = np.cos(beam_angles)
        self._sin = np.sin(beam_angles)
        self._nray = len(beam_angles)
        self._vec = np.zeros((self._nray, 3))
        self._vec_flat = self._vec.reshape(-1)
        self._vx = self._vec[:, 0]
        self._vy = self._vec[:, 1]
        self._dist = np.zeros(self._nray) if laser_out is None else laser_out
        if self._dist.shape != (self._nray,) or self._dist.dtype != np.float64 or not self._dist.flags.c_contiguous:
            raise ValueError("laser_out: expected a contiguous float64 array of one value per beam")
        self._geomid = np.zeros(self._nray, dtype=np.int32)
        self._pnt = np.zeros(3)
        self._pnt[2] = self.laser_height
        self._groups = np.zeros(6, dtype=np.uint8)
        self._groups[LASER_GROUP] = 1
        self._contact_dist = None
        self.clearance = self.margin
        self.x = self.y = self.yaw = 0.0

    def reset(self, layout: Layout, x: float, y: float, yaw: float) -> bool:
        """Places the obstacles and the robot.

        Args:
            layout: the obstacles to write into the model.
            x: robot position x in metres.
            y: robot position y in metres.
            yaw: robot heading in radians.

        Returns:
            Whether the robot starts in collision.
        """
        apply_layout(self.model, self.index, layout)
        mujoco.mj_resetData(self.model, self.data)
        self._set_pose(x, y, yaw)
        return self.clearance < 0.0

    def _set_pose(self, x: float, y: float, yaw: float) -> float:
        self.x, self.y, self.yaw = x, y, yaw
        data = self.data
        data.qpos[0], data.qpos[1], data.qpos[2] = x, y, yaw
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_collision(self.model, data)
        ncon = data.ncon
        # Contacts are reported below the margin only: none means at least the margin is free.
        self.clearance = float(data.contact.dist[:ncon].min()) if ncon else self.margin
        return self.clearance

    def move(self, linear: float, angular: float, duration: float) -> bool:
        """Drives the robot for ``duration`` seconds at the given body velocities.

        The robot follows the unicycle arc exactly; collision checks sample the
        arc so that between two of them it moves at most the measured clearance
        plus ``tolerance`` (turning in place sweeps no new area: a disc).

        Args:
            linear: forward velocity in m/s.
            angular: yaw rate in rad/s.
            duration: seconds.

        Returns:
            Whether the robot collided (it then stays where contact was found).
        """
        length = abs(linear) * duration
        if length == 0.0:
            self.yaw += angular * duration
            self.data.qpos[2] = self.yaw
            return False
        x, y, yaw = self.x, self.y, self.yaw
        turn_per_metre = angular * duration / length
        sign = 1.0 if linear > 0 else -1.0
        done = 0.0
        while done < length:
            h = min(length - done, max(self.clearance, 0.0) + self.tolerance)
            turn = turn_per_metre * h
            half = 0.5 * turn
            chord = sign * h * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
            heading = yaw + half
            x += chord * math.cos(heading)
            y += chord * math.sin(heading)
            yaw += turn
            done += h
            if self._set_pose(x, y, yaw) < 0.0:
                return True
        return False

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) with yaw wrapped to [-pi, pi)."""
        return self.x, self.y, (self.yaw + math.pi) % (2 * math.pi) - math.pi

    def scan(self) -> np.ndarray:
        """Casts the laser from the robot's pose.

        Returns:
            [B] ranges in metres (float64, a view into an internal buffer); a
            beam that hits nothing within range reads ``laser_range``.
        """
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        np.subtract(c * self._cos, s * self._sin, out=self._vx)
        np.add(s * self._cos, c * self._sin, out=self._vy)
        self._pnt[0], self._pnt[1] = self.x, self.y
        dist = self._dist
        mujoco.mj_multiRay(
            self.model,
            self.data,
            self._pnt,
            self._vec_flat,
            self._groups,
            1,
            self.index.robot_body,
            self._geomid,
            dist,
            None,
            self._nray,
            self.laser_range,
        )
        # Misses read -1, and hits past the cutoff may be returned: both read the range.
        np.copyto(dist, self.laser_range, where=dist < 0)
        np.minimum(dist, self.laser_range, out=dist)
        return dist
