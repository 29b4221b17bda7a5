"""One simulated world: the MuJoCo model and data of a disc robot with a laser.

This is the physics side of the task (dm_control style): it moves the robot,
detects collisions and casts the laser. What is observed and rewarded lives in
:mod:`bcf_trl.envs.navigation.env`.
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
        model: a compiled navigation model (copied: each world owns its obstacles).
        index: the model's element ids.
        substeps: physics steps per control step.
        beam_angles: [B] laser beam angles in the robot frame, radians.
        laser_range: maximum laser range in metres (misses read this value).
        laser_height: height of the laser origin.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        index: SceneIndex,
        substeps: int,
        beam_angles: np.ndarray,
        laser_range: float,
        laser_height: float,
    ) -> None:
        self.model = copy.copy(model)
        self.data = mujoco.MjData(self.model)
        self.index = index
        self.substeps = substeps
        self.laser_range = float(laser_range)
        self.laser_height = float(laser_height)
        self._cos = np.cos(beam_angles)
        self._sin = np.sin(beam_angles)
        self._nray = len(beam_angles)
        self._vec = np.zeros((self._nray, 3))
        self._dist = np.zeros(self._nray)
        self._geomid = np.zeros(self._nray, dtype=np.int32)
        self._pnt = np.zeros(3)
        self._groups = np.zeros(6, dtype=np.uint8)
        self._groups[LASER_GROUP] = 1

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
        self.data.qpos[:] = (x, y, yaw)
        mujoco.mj_forward(self.model, self.data)
        return self.data.ncon > 0

    def move(self, linear: float, angular: float) -> bool:
        """Drives the robot for one control step at the given body velocities.

        The step is split into substeps short enough that the robot cannot go
        deeper than one substep's travel into an obstacle before it is stopped.

        Args:
            linear: forward velocity in m/s.
            angular: yaw rate in rad/s.

        Returns:
            Whether the robot collided (it then stays where contact was found).
        """
        model, data = self.model, self.data
        qvel, qpos = data.qvel, data.qpos
        for _ in range(self.substeps):
            yaw = qpos[2]
            qvel[0] = linear * math.cos(yaw)
            qvel[1] = linear * math.sin(yaw)
            qvel[2] = angular
            # step2 integrates from the state analysed by the last step1; step1
            # then runs collision detection at the new pose, before any
            # constraint force could act on it.
            mujoco.mj_step2(model, data)
            mujoco.mj_step1(model, data)
            if data.ncon:
                qvel[:] = 0.0
                return True
        return False

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) with yaw wrapped to [-pi, pi)."""
        x, y, yaw = self.data.qpos
        return float(x), float(y), (float(yaw) + math.pi) % (2 * math.pi) - math.pi

    def scan(self) -> np.ndarray:
        """Casts the laser from the robot's pose.

        Returns:
            [B] ranges in metres (float64, a view into an internal buffer); a
            beam that hits nothing within range reads ``laser_range``.
        """
        x, y, yaw = self.data.qpos
        c, s = math.cos(yaw), math.sin(yaw)
        self._vec[:, 0] = c * self._cos - s * self._sin
        self._vec[:, 1] = s * self._cos + c * self._sin
        self._pnt[0], self._pnt[1], self._pnt[2] = x, y, self.laser_height
        mujoco.mj_multiRay(
            self.model,
            self.data,
            self._pnt,
            self._vec.reshape(-1),
            self._groups,
            1,
            self.index.robot_body,
            self._geomid,
            self._dist,
            None,
            self._nray,
            self.laser_range,
        )
        dist = self._dist
        dist[(dist < 0) | (dist > self.laser_range)] = self.laser_range
        return dist
