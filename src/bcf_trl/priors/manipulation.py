"""Reaching controllers for the Panda: resolved-rate motion control and a
manipulability maximiser.

Both read only ``("sensors", "qpos")`` and ``("sensors", "goal_pos")`` and keep
their own copy of the arm model (built by the same builder as the env), so they
run unchanged on a real arm and on Monte-Carlo tiled sensor batches. Both servo
the flange along the straight line to the goal (position-based servoing with
gain ``gain`` in 1/s, the commanded flange speed capped at ``max_ee_speed``),
going around the base column when that line would cut through it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mink
import numpy as np
import qpsolvers
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.envs.panda import kinematics as kin
from bcf_trl.envs.panda.model import EE_SITE, JOINT_NAMES, build_panda_model
from bcf_trl.envs.panda.physics import PandaKinematics

QPOS_KEY: NestedKey = ("sensors", "qpos")
GOAL_KEY: NestedKey = ("sensors", "goal_pos")


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise ConfigError(f"{name}: expected a finite number > 0, got {value!r}")
    return float(value)


def _non_negative(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
        raise ConfigError(f"{name}: expected a finite number >= 0, got {value!r}")
    return float(value)


def servo_error(ee: np.ndarray, goal: np.ndarray, keepout_radius: float) -> np.ndarray:
    """The servo's position error, routed around the robot's base column.

    The error is the straight line to the goal, unless that line passes within
    ``keepout_radius`` of the base's vertical axis (a goal behind the robot seen
    from the front): then the flange follows the arc around the base, the error in
    cylindrical coordinates (radial, r times the wrapped azimuth, vertical).

    Args:
        ee: [B, 3] flange positions (m, base frame).
        goal: [B, 3] goal positions (m, base frame).
        keepout_radius: radius (m) of the vertical keep-out cylinder; 0 disables it.

    Returns:
        [B, 3] error vectors in the base frame.
    """
    error = goal - ee
    if keepout_radius <= 0:
        return error
    e_xy, p_xy = error[:, :2], ee[:, :2]
    t = np.clip(-np.sum(p_xy * e_xy, -1) / np.maximum(np.sum(e_xy * e_xy, -1), 1e-12), 0.0, 1.0)
    closest = np.linalg.norm(p_xy + t[:, None] * e_xy, axis=-1)
    crosses = closest < keepout_radius
    r_ee = np.linalg.norm(p_xy, axis=-1)
    r_goal = np.linalg.norm(goal[:, :2], axis=-1)
    phi_ee = np.arctan2(ee[:, 1], ee[:, 0])
    d_phi = np.angle(np.exp(1j * (np.arctan2(goal[:, 1], goal[:, 0]) - phi_ee)))
    radial = np.stack([np.cos(phi_ee), np.sin(phi_ee)], -1)
    tangent = np.stack([-np.sin(phi_ee), np.cos(phi_ee)], -1)
    # Out to the keep-out radius first when the flange is inside it.
    d_r = np.maximum(r_goal, keepout_radius) - r_ee
    arc_xy = d_r[:, None] * radial + (np.maximum(r_ee, keepout_radius) * d_phi)[:, None] * tangent
    arc = np.concatenate([arc_xy, error[:, 2:]], axis=-1)
    return np.where(crosses[:, None], arc, error)


def servo_displacement(error: np.ndarray, gain: float, max_speed: float, dt: float) -> np.ndarray:
    """Flange displacement over one control period of position-based servoing.

    Args:
        error: [..., 3] position error (m).
        gain: proportional gain (1/s).
        max_speed: cap on the commanded flange speed (m/s).
        dt: control period (s).

    Returns:
        [..., 3] displacement ``dt * v`` with ``v = gain * error`` capped at ``max_speed``.
    """
    velocity = gain * error
    speed = np.linalg.norm(velocity, axis=-1, keepdims=True)
    velocity = velocity * np.minimum(1.0, max_speed / np.maximum(speed, 1e-12))
    return velocity * dt


def manipulability_gradient(jacobian: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yoshikawa's manipulability and its gradient for a serial arm of revolute joints.

    Uses the closed-form kinematic Hessian of Haviland & Corke: with the geometric
    Jacobian columns (v_j; w_j), dJ_j/dq_i = (w_i x v_j; w_i x w_j) for i <= j and
    (w_j x v_i; 0) for i > j; then dm/dq_i = m tr((J J^T)^-1 J H_i^T).

    Args:
        jacobian: [B, 6, n] end-effector Jacobians (linear rows first, base frame).

    Returns:
        ``(m, grad)``: [B] manipulability and [B, n] gradient.
    """
    lin, ang = jacobian[:, :3, :], jacobian[:, 3:, :]
    n = jacobian.shape[-1]
    # cross[b, :, i, j] = w_i x v_j and w_i x w_j
    w_i = ang[:, :, :, None]
    lin_cross = np.cross(w_i, lin[:, :, None, :], axis=1)
    ang_cross = np.cross(w_i, ang[:, :, None, :], axis=1)
    upper = np.triu(np.ones((n, n), dtype=bool))  # i <= j
    d_lin = np.where(upper, lin_cross, np.swapaxes(lin_cross, -1, -2))
    d_ang = np.where(upper, ang_cross, 0.0)
    hessian = np.concatenate([d_lin, d_ang], axis=1)  # [B, 6, i, j] = d J[:, j] / d q_i
    jjt = jacobian @ np.swapaxes(jacobian, -1, -2)
    m = np.sqrt(np.clip(np.linalg.det(jjt), 0.0, None))
    # A tiny ridge keeps exact singularities (m = 0, where the gradient is 0 anyway) solvable.
    weighted = np.linalg.solve(jjt + 1e-12 * np.eye(6), jacobian)  # (J J^T)^-1 J, [B, 6, n]
    grad = m[:, None] * np.einsum("bcj,bcij->bi", weighted, hessian)
    return m, grad


class _ReachController:
    """Shared plumbing: options, sensor reading, the servo step, action scaling."""

    in_keys: list[NestedKey] = [QPOS_KEY, GOAL_KEY]
    action_dim: int = kin.NUM_JOINTS

    def __init__(self, velocity_scale: Sequence[float], dt: float, gain: float, max_ee_speed: float,
                 keepout_radius: float, noise_keys: Sequence[str]) -> None:
        self.velocity_scale = np.asarray(velocity_scale, dtype=np.float64)
        if self.velocity_scale.shape != (kin.NUM_JOINTS,) or not np.all(self.velocity_scale > 0):
            raise ConfigError(f"velocity_scale: expected {kin.NUM_JOINTS} positive values, got {velocity_scale!r}")
        self.dt = _positive("dt", dt)
        self.gain = _positive("gain", gain)
        self.max_ee_speed = _positive("max_ee_speed", max_ee_speed)
        self.keepout_radius = _non_negative("keepout_radius", keepout_radius)
        known = {"qpos": QPOS_KEY, "goal_pos": GOAL_KEY}
        unknown = [k for k in noise_keys if k not in known]
        if unknown:
            raise ConfigError(f"noise_keys: {unknown} are not sensors of this controller; choose from {list(known)}")
        self.noise_keys = [known[k] for k in noise_keys]

    def _servo_step(self, ee: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """[B, 3] flange displacement this period (see :func:`servo_error`)."""
        error = servo_error(ee, goal, self.keepout_radius)
        return servo_displacement(error, self.gain, self.max_ee_speed, self.dt)

    @staticmethod
    def _env_constants(env: EnvBase) -> dict[str, Any]:
        for name in ("velocity_scale", "control_dt"):
            if not hasattr(env, name):
                raise ConfigError(f"env: {type(env).__name__} has no {name!r}; expected a Panda reacher")
        return {"velocity_scale": list(env.velocity_scale), "dt": float(env.control_dt)}

    def _read(self, sensors: TensorDictBase) -> tuple[np.ndarray, np.ndarray, torch.Size]:
        qpos = sensors.get(QPOS_KEY)
        goal = sensors.get(GOAL_KEY)
        batch = qpos.shape[:-1]
        q = qpos.detach().to("cpu", torch.float64).reshape(-1, kin.NUM_JOINTS).numpy()
        g = goal.detach().to("cpu", torch.float64).reshape(-1, 3).numpy()
        return q, g, batch

    def task_weight(self, sensors: TensorDictBase) -> torch.Tensor:
        """``[*batch, 7]`` :meth:`task_weights` at the sensed joint positions: what BCF's ``share_reduce=task``
        asks for, only then (the prior's every step does not pay for it)."""
        q, _, batch = self._read(sensors)
        weights = self.task_weights(q)
        return torch.as_tensor(weights, dtype=torch.float32, device=sensors.get(QPOS_KEY).device).reshape(*batch, kin.NUM_JOINTS)

    def task_weights(self, q: np.ndarray) -> np.ndarray:
        """How far each action dimension moves the end effector: ``||J_p[:, j]||^2 * velocity_scale_j^2``.

        The flange's velocity is ``J_p diag(velocity_scale) a``, so with independent per-joint noise of
        variance ``v_j`` on the action its variance (the trace of ``J Sigma J^T``) is ``sum_j w_j v_j``.

        Args:
            q: [B, 7] joint positions.

        Returns:
            [B, 7] the weights (m^2/s^2 per unit of action variance).
        """
        if not hasattr(self, "_weight_kinematics"):
            self._weight_kinematics = PandaKinematics(build_panda_model())
        q = np.where(np.isfinite(q), q, 0.0)  # a broken sensor's weights are never read (the prior is invalid there)
        configurations, group = np.unique(q, axis=0, return_inverse=True)  # Monte-Carlo copies share a q
        weights = np.zeros((len(configurations), kin.NUM_JOINTS))
        for index, configuration in enumerate(configurations):
            self._weight_kinematics.set_configuration(configuration)
            weights[index] = np.square(self._weight_kinematics.jacobian()[:3]).sum(0)
        return weights[group.reshape(-1)] * np.square(self.velocity_scale)

    def _to_action(self, qdot: np.ndarray, batch: torch.Size, like: torch.Tensor) -> torch.Tensor:
        action = qdot / self.velocity_scale
        action = np.clip(action, -1.0, 1.0)  # NaN stays NaN: ControlPrior flags it, never a silent 0
        return torch.as_tensor(action, dtype=torch.float32, device=like.device).reshape(*batch, kin.NUM_JOINTS)


class RRMCController(_ReachController):
    """Resolved-rate motion control through mink's differential-IK QP.

    A ``mink.FrameTask`` on the flange site (position only) whose target is the
    servo step toward the goal, under ``ConfigurationLimit`` and ``VelocityLimit``
    (the env's velocity scale), solved by ``mink.solve_ik``. When the QP has no
    solution the command is zero and the ``no_solution`` flag is raised.

    With ``closed_form`` (the default) a batch is solved without a QP solver
    wherever the QP reduces to a closed form: the objective is mink's own
    (``H = W^T W + damping I``, ``c = -W^T e`` from the task's weighted residual),
    and when no limit constraint is active the strictly convex QP's minimiser is
    the unconstrained one, ``-H^-1 c``, one batched 7x7 solve for all samples.
    A sample whose closed-form answer violates a configuration or velocity limit
    (``G dq > h + 1e-9``) is re-solved by ``mink.solve_ik``, so every answer is
    the QP's. Samples that share a joint configuration (the Monte-Carlo prior's
    tiled copies of one frame when only the goal is noised) share one forward
    kinematics and one set of limit rows.

    Args:
        velocity_scale: rad/s that action 1 means, per joint (from the env).
        dt: control period (s), the QP's integration step.
        gain: servo gain (1/s).
        max_ee_speed: cap on the commanded flange speed (m/s).
        keepout_radius: radius (m) of the base keep-out cylinder the servo path goes
            around (:func:`servo_error`); 0 gives the plain straight line.
        solver: qpsolvers backend.
        damping: Levenberg-Marquardt damping of the QP (keeps it strictly convex;
            the position task alone constrains only 3 of 7 joints).
        limit_margin: distance (rad) kept from the joint limits.
        noise_keys: the sensors ("qpos", "goal_pos") a Monte-Carlo prior perturbs.
        closed_form: solve unconstrained samples in closed form (same answers
            as the QP); False solves every sample with mink's QP.
    """

    # Slack on G dq <= h before a closed-form answer counts as violating a limit
    # (rad): the QP solver's own feasibility tolerance is of this order.
    LIMIT_TOLERANCE = 1e-9

    def __init__(
        self,
        velocity_scale: Sequence[float],
        dt: float,
        gain: float = 2.0,
        max_ee_speed: float = 0.25,
        keepout_radius: float = 0.25,
        solver: str = "daqp",
        damping: float = 1e-4,
        limit_margin: float = 0.05,
        noise_keys: Sequence[str] = ("goal_pos",),
        closed_form: bool = True,
    ) -> None:
        super().__init__(velocity_scale, dt, gain, max_ee_speed, keepout_radius, noise_keys)
        if not isinstance(closed_form, bool):
            raise ConfigError(f"closed_form: expected true or false, got {closed_form!r}")
        self.closed_form = closed_form
        if solver not in qpsolvers.available_solvers:
            raise ConfigError(f"solver: {solver!r} is not installed; available: {qpsolvers.available_solvers}")
        self.solver = solver
        self.damping = _non_negative("damping", damping)
        self.limit_margin = _non_negative("limit_margin", limit_margin)
        model = build_panda_model()
        self.configuration = mink.Configuration(model)
        self.task = mink.FrameTask(EE_SITE, "site", position_cost=1.0, orientation_cost=0.0, gain=1.0)
        self.limits = [
            mink.ConfigurationLimit(model, min_distance_from_limits=self.limit_margin),
            mink.VelocityLimit(model, dict(zip(JOINT_NAMES, self.velocity_scale))),
        ]

    @classmethod
    def from_env(cls, env: EnvBase, **options: Any) -> RRMCController:
        """Builds the controller for a Panda env (velocity scale, control period) with ``options``."""
        return cls(**cls._env_constants(env), **options)

    def _servo_targets(self, goals: np.ndarray) -> list[mink.SE3]:
        """The frame task's targets at the current configuration: this period's servo steps toward ``goals`` [S, 3]."""
        pose = self.configuration.get_transform_frame_to_world(EE_SITE, "site")
        rotation, position = pose.rotation(), pose.translation()
        steps = self._servo_step(np.broadcast_to(position, goals.shape), goals)
        # Keep the current orientation in the target so the SE(3) error is pure translation.
        return [mink.SE3.from_rotation_and_translation(rotation, position + step) for step in steps]

    def _solve_qp(self, q: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
        """One sample through mink's QP: joint velocities [7], or None when the QP has no solution."""
        self.configuration.update(q)
        self.task.set_target(self._servo_targets(goal[None])[0])
        try:
            return mink.solve_ik(self.configuration, [self.task], self.dt, self.solver, damping=self.damping, limits=self.limits)
        except mink.NoSolutionFound:
            return None

    def _solve_closed_form(self, q: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Samples sharing one configuration ``q`` [7], goals [S, 3]: (joint velocities [S, 7], solved [S]).

        ``solved`` is False where the unconstrained minimiser violates a limit;
        those rows are left for the QP.
        """
        self.configuration.update(q)
        nv = self.configuration.model.nv
        weighted_jacobians, objectives = np.zeros((len(goals), 6, nv)), np.zeros((len(goals), nv))
        mu = np.zeros(len(goals))
        for k, target in enumerate(self._servo_targets(goals)):
            self.task.set_target(target)
            weighted_jacobians[k], weighted_error, mu[k] = self.task.compute_qp_residual(self.configuration)
            objectives[k] = weighted_error @ weighted_jacobians[k]  # -c
        # mink's objective: H = W^T W + (damping + mu) I, c = -W^T e (mink.solve_ik._compute_qp_objective).
        hessians = np.swapaxes(weighted_jacobians, -1, -2) @ weighted_jacobians
        hessians += (self.damping + mu)[:, None, None] * np.eye(nv)
        delta_q = np.linalg.solve(hessians, objectives[..., None])[..., 0]
        rows = [limit.compute_qp_inequalities(self.configuration, self.dt) for limit in self.limits]
        rows = [(g, h) for g, h in rows if g is not None]
        solved = np.all(np.isfinite(delta_q), axis=-1)
        for g, h in rows:
            solved &= np.all(delta_q @ g.T <= h + self.LIMIT_TOLERANCE, axis=-1)
        return delta_q / self.dt, solved

    def joint_velocities(self, q: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The QP's joint velocities for a batch.

        Args:
            q: [B, 7] joint positions.
            goal: [B, 3] goal positions in the base frame.

        Returns:
            ``(qdot, no_solution)``: [B, 7] joint velocities (rad/s, zero where
            the QP has no solution) and the [B] flags of those samples.
        """
        qdot = np.zeros_like(q)
        pending = np.ones(len(q), dtype=bool)
        if self.closed_form and len(q):
            configurations, group = np.unique(q, axis=0, return_inverse=True)
            for index, configuration in enumerate(configurations):
                members = np.flatnonzero(group.reshape(-1) == index)
                velocities, solved = self._solve_closed_form(configuration, goal[members])
                qdot[members[solved]] = velocities[solved]
                pending[members[solved]] = False
        no_solution = np.zeros(len(q), dtype=bool)
        for k in np.flatnonzero(pending):  # a limit is active: mink's QP, one sample at a time
            velocity = self._solve_qp(q[k], goal[k])
            if velocity is None:
                no_solution[k] = True
            else:
                qdot[k] = velocity
        return qdot, no_solution

    def __call__(self, sensors: TensorDictBase) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        q, goal, batch = self._read(sensors)
        qdot, no_solution = self.joint_velocities(q, goal)
        like = sensors.get(QPOS_KEY)
        flags = torch.as_tensor(no_solution, device=like.device).reshape(batch)
        return self._to_action(qdot, batch, like), {"no_solution": flags}


class ManipulabilityController(_ReachController):
    """Resolved rate plus the manipulability gradient in the position task's null space.

    q_dot = J_p^+ v + (I - J_p^+ J_p) (k_m grad m + k_l grad h) with Yoshikawa's m
    (closed-form gradient) and h = -sum(((q - q_mid) / range)^2) / 2 pulling joints
    away from their limits. A joint that would pass ``limit_margin`` short of its
    limit within one period, or its velocity scale, is frozen at that bound and the
    task is re-solved with the other joints (saturation in the null space).

    Args:
        velocity_scale: rad/s that action 1 means, per joint (from the env).
        dt: control period (s).
        gain: servo gain (1/s).
        max_ee_speed: cap on the commanded flange speed (m/s).
        keepout_radius: radius (m) of the base keep-out cylinder the servo path goes
            around (:func:`servo_error`); 0 gives the plain straight line.
        manipulability_gain: k_m (rad/s per unit of dm/dq).
        joint_limit_gain: k_l (rad/s per unit of dh/dq).
        damping: damping of the position pseudo-inverse (m^2).
        limit_margin: distance (rad) kept from the joint limits.
        noise_keys: the sensors ("qpos", "goal_pos") a Monte-Carlo prior perturbs.
    """

    def __init__(
        self,
        velocity_scale: Sequence[float],
        dt: float,
        gain: float = 2.0,
        max_ee_speed: float = 0.25,
        keepout_radius: float = 0.25,
        manipulability_gain: float = 20.0,
        joint_limit_gain: float = 1.0,
        damping: float = 1e-4,
        limit_margin: float = 0.05,
        noise_keys: Sequence[str] = ("goal_pos",),
    ) -> None:
        super().__init__(velocity_scale, dt, gain, max_ee_speed, keepout_radius, noise_keys)
        self.manipulability_gain = _non_negative("manipulability_gain", manipulability_gain)
        self.joint_limit_gain = _non_negative("joint_limit_gain", joint_limit_gain)
        self.damping = _non_negative("damping", damping)
        self.limit_margin = _non_negative("limit_margin", limit_margin)
        self.q_min = np.asarray(kin.Q_MIN) + self.limit_margin
        self.q_max = np.asarray(kin.Q_MAX) - self.limit_margin
        # The controller's own model copy: it never touches the env's MjData.
        self.kinematics = PandaKinematics(build_panda_model())

    @classmethod
    def from_env(cls, env: EnvBase, **options: Any) -> ManipulabilityController:
        """Builds the controller for a Panda env (velocity scale, control period) with ``options``."""
        return cls(**cls._env_constants(env), **options)

    def _jacobians(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ee = np.zeros((len(q), 3))
        jac = np.zeros((len(q), 6, kin.NUM_JOINTS))
        for k in range(len(q)):
            self.kinematics.set_configuration(q[k])
            ee[k] = self.kinematics.ee_position()
            jac[k] = self.kinematics.jacobian()
        return ee, jac

    def joint_velocity(self, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The commanded joint velocities (rad/s).

        Args:
            q: [B, 7] joint positions.
            goal: [B, 3] goal positions in the base frame.

        Returns:
            [B, 7] joint velocities.
        """
        ee, jac = self._jacobians(q)
        velocity = self._servo_step(ee, goal) / self.dt
        jp = jac[:, :3, :]
        _, grad_m = manipulability_gradient(jac)
        q_mid = 0.5 * (self.q_min + self.q_max)
        grad_h = -(q - q_mid) / (self.q_max - self.q_min) ** 2
        secondary = self.manipulability_gain * grad_m + self.joint_limit_gain * grad_h
        # Never step past the limit margin within one period, nor past the velocity scale.
        low = np.maximum((self.q_min - q) / self.dt, -self.velocity_scale)
        high = np.minimum((self.q_max - q) / self.dt, self.velocity_scale)
        low, high = np.minimum(low, 0.0), np.maximum(high, 0.0)
        # Joints that would cross a bound are frozen at it and the task is re-solved
        # on the others (saturation in the null space), so a joint at its limit hands
        # its share of the motion to the rest of the arm instead of stalling it.
        free = np.ones_like(q, dtype=bool)
        fixed = np.zeros_like(q)
        eye3, eye7 = np.eye(3), np.eye(kin.NUM_JOINTS)
        for _ in range(kin.NUM_JOINTS):
            jf = jp * free[:, None, :]
            jft = np.swapaxes(jf, -1, -2)
            pinv = jft @ np.linalg.inv(jf @ jft + self.damping * eye3)  # damped J_p^+ of the free joints
            null = eye7 * free[:, None, :] - pinv @ jf
            residual = velocity - np.einsum("bij,bj->bi", jp, fixed)
            qdot = fixed + np.einsum("bij,bj->bi", pinv, residual) + np.einsum("bij,bj->bi", null, secondary * free)
            over = free & ((qdot < low) | (qdot > high))
            if not over.any():
                break
            fixed = np.where(over, np.clip(qdot, low, high), fixed)
            free &= ~over
        qdot = np.clip(qdot, low, high)
        ratio = np.max(np.abs(qdot) / self.velocity_scale, axis=-1, keepdims=True)
        return qdot / np.maximum(ratio, 1.0)

    def __call__(self, sensors: TensorDictBase) -> torch.Tensor:
        q, goal, batch = self._read(sensors)
        return self._to_action(self.joint_velocity(q, goal), batch, sensors.get(QPOS_KEY))


CONTROLLERS = {"rrmc": RRMCController, "mmc": ManipulabilityController}

__all__ = [
    "CONTROLLERS",
    "ManipulabilityController",
    "RRMCController",
    "manipulability_gradient",
    "servo_displacement",
    "servo_error",
]
